"""A DuckDB query printed as a Markdown table: shared by the scripts of results/reference/."""


def one_decimal(v):
    return f"{v:.1f}" if isinstance(v, float) else str(v)


def table(con, title, query, number=one_decimal):
    """Runs `query` on `con` and prints it under `### title`, each value through `number`."""
    rows = con.execute(query).fetchall()
    names = [d[0] for d in con.description]
    print(f"\n### {title}\n")
    print("| " + " | ".join(names) + " |")
    print("|" + "---|" * len(names))
    for r in rows:
        print("| " + " | ".join(number(v) for v in r) + " |")
