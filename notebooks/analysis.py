"""Loading ssa-drl pipeline results in Python: polars and DuckDB over the hive-partitioned
Parquet tree, rebuilding the simulation-time columns of table4.

    pip install polars duckdb
    python3 notebooks/analysis.py results/quick

Prints the table (section, algorithm variant, mean and std of the running time and net energy of
the execution episodes) and checks that polars and DuckDB agree. With a second argument, the
`table4.csv` that `ssa-drl report` wrote, it also checks the rebuilt numbers against it.
Plain Python (no notebook runtime needed); paste the cells into Jupyter to explore.
"""

import csv
import sys

import duckdb
import polars as pl


def label(algo: str, variant: str) -> str:
    """The paper's names: SSA-SAC, Sh-SAC, SAC; fixed policies as named."""
    prefix = {"ssa": "SSA-", "shield": "Sh-", "drl": ""}.get(variant)
    return algo if prefix is None else prefix + algo.upper()


def load_episodes(root: str) -> pl.DataFrame:
    # The partitions (algo, variant, section, seed) come from the folder names. One experiment
    # at a time: other experiments nest further partitions (epsilon_r, learner, ...), and one
    # polars hive scan needs the same partition keys in every path.
    return (
        pl.scan_parquet(f"{root}/experiment=basic/**/episodes.parquet", hive_partitioning=True)
        .with_columns(pl.lit("basic").alias("experiment"))
        .collect()
    )


def table4_polars(episodes: pl.DataFrame) -> pl.DataFrame:
    return (
        episodes.filter(
            (pl.col("experiment") == "basic") & (pl.col("phase") == "execution")
        )
        .group_by("section", "algo", "variant")
        .agg(
            pl.col("running_time_s").mean().alias("time_mean_s"),
            pl.col("running_time_s").std().alias("time_std_s"),
            pl.col("energy_net_kwh").mean().alias("energy_mean_kwh"),
            pl.col("overspeed_steps").sum().alias("overspeed"),
        )
        .sort("section", "algo", "variant")
    )


def table4_duckdb(root: str):
    return duckdb.sql(
        f"""
        select section, algo, variant,
               avg(running_time_s) as time_mean_s,
               avg(energy_net_kwh) as energy_mean_kwh
        from read_parquet('{root}/experiment=basic/**/episodes.parquet', hive_partitioning = true)
        where experiment = 'basic' and phase = 'execution'
        group by all order by section, algo, variant
        """
    ).fetchall()


def main() -> None:
    root = sys.argv[1]
    table = table4_polars(load_episodes(root))
    print(table)
    rows = table.rows(named=True)
    duck = table4_duckdb(root)
    assert len(duck) == len(rows), (len(duck), len(rows))
    for r, (s, a, v, t, e) in zip(rows, duck):
        assert (r["section"], r["algo"], r["variant"]) == (s, a, v)
        assert abs(r["time_mean_s"] - t) < 1e-9 and abs(r["energy_mean_kwh"] - e) < 1e-9
    if len(sys.argv) > 2:
        with open(sys.argv[2], newline="") as f:
            report = list(csv.DictReader(f))
        for r in rows:
            number, direction = r["section"].split("-")[1], r["section"].split("-")[0].capitalize()
            line = next(x for x in report if x["Section"] == number and x["Direction"] == direction)
            if r["algo"] == "optimal":  # a reference column: its energy only
                cell, value = line["Optimal energy (kWh)"], r["energy_mean_kwh"]
            else:
                cell = line[f"Simulation time (s) {label(r['algo'], r['variant'])}"]
                value = r["time_mean_s"]
            assert cell.startswith(f"{value:.2f}"), (cell, r)
    print(f"analysis ok: {len(rows)} rows, polars and DuckDB agree")


if __name__ == "__main__":
    main()
