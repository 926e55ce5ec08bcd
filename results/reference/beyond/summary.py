"""Beyond the paper: each execution against the goal (within 5 s of the schedule, net energy
within 10 % of the DP optimum at the running time it achieved, 0 overspeed, fewer protects than
Shield-DRL of the same configuration and seed, or none), computed from results trees with DuckDB
and the DP baseline (`ssa-drl optimal --objective energy` at each cell's achieved running time).

Run from the repository root:
    python3 results/reference/beyond/summary.py [--seeds 1,2,3] [--sections] [--twins TREE] LABEL=TREE ...
e.g. `paper-lr=results/beyond-screen own-lr=results/beyond-screen-lr`. Prints one row per cell
(Markdown); `--sections` prints one row per configuration, algorithm and section-direction
instead, with each seed's numbers and how far a run that misses the goal is from it. `--seeds`
keeps those seeds only (e.g. the paper campaign's first three beside a three-seed pipeline).
`--twins TREE` takes the Shield-DRL twins of SSA-DRL cells that have none in their own tree from
TREE's Shield-DRL cells (matched on section, algorithm, seed and the non-`ssa.*` swept keys): a
shield cell reads no `ssa.*` key, so an SSA-only pipeline that differs in `ssa.*` keys alone
shares them (`leaf-sections/` and `kept-sections/`).
DRL cells are left out: the goal is SSA-DRL's, Shield-DRL is its comparison. SSA_DRL (default
target/release/ssa-drl) is the binary that solves the DP. Needs: duckdb.
"""
import argparse
import functools
import os
import pathlib
import re
import subprocess
import tempfile
import tomllib

import duckdb

ROOT = pathlib.Path(__file__).resolve().parents[3]
LINE = ROOT / "pipelines" / "lines" / "chengdu-line17.toml"
BIN = os.environ.get("SSA_DRL", str(ROOT / "target" / "release" / "ssa-drl"))
ON_TIME_S = 5.0  # the goal's punctuality margin
ENERGY_FACTOR = 1.10  # the goal's energy margin over the DP optimum

sections = tomllib.loads(LINE.read_text())["section"]
section_order = {s["id"]: i for i, s in enumerate(sections)}


def pipeline_schedules():
    """The scheduled time each section's reward and demonstration use: the published one, or
    the recorded alternative where the vehicle cannot make it (`ssa-drl line check` says so)."""
    check = subprocess.run([BIN, "line", "check", "--line", str(LINE)], capture_output=True,
                           text=True, check=True).stdout
    times = {s["id"]: s["scheduled_time_s"] for s in sections}
    for row in check.splitlines():
        found = re.search(r"^(\S+) .*the pipeline uses the alternative ([0-9.]+) s", row)
        if found:
            times[found[1]] = float(found[2])
    return times


schedule = pipeline_schedules()


@functools.cache
def optimum_kwh(section, time_s):
    """Net energy (kWh) of the minimum-energy profile within `time_s` (None: faster than the
    fastest run), from a DP solve written to a scratch Parquet file."""
    with tempfile.TemporaryDirectory() as d:
        out = pathlib.Path(d) / "dp.parquet"
        solve = subprocess.run(
            [BIN, "optimal", "--section", section, "--time", f"{time_s:.3f}", "--out", str(out)],
            capture_output=True,
            text=True,
        )
        if solve.returncode != 0:
            return None
        return duckdb.sql(
            f"select sum(energy_traction_kwh - energy_regen_kwh) from read_parquet('{out}')"
        ).fetchall()[0][0]


COLUMNS = "config section algo variant seed sweep time_s kwh protects overspeed stopped deployed"


def executions(label, tree, seeds):
    """One dict per shield or ssa cell (its folder): the execution episodes are deterministic,
    so their mean is any one of them. `sweep` is the cell's partitions after `seed=` (its swept
    keys)."""
    seed_filter = f"and seed in ({', '.join(map(str, seeds))})" if seeds else ""
    rows = duckdb.sql(
        f"""select '{label}', any_value(section), any_value(algo), any_value(variant),
                   any_value(seed),
                   coalesce(nullif(regexp_extract(parse_dirpath(filename), 'seed=[0-9]+/(.*)$', 1),
                                   ''), '-'),
                   avg(running_time_s), avg(energy_net_kwh), avg(interventions),
                   sum(overspeed_steps), bool_and(stopped), any_value(deployed_policy)
            from read_parquet('{tree}/**/episodes.parquet', hive_partitioning = true,
                              union_by_name = true, filename = true)
            where phase = 'execution' and variant in ('shield', 'ssa') {seed_filter}
            group by parse_dirpath(filename) order by all"""
    ).fetchall()
    return [dict(zip(COLUMNS.split(), r)) for r in rows]


def twin(r):
    """What a cell shares with its Shield-DRL twin: section, algorithm, seed and the swept keys
    other than `ssa.*` (a shield cell has no D-hat: its `ssa_*` partitions are defaults).
    `score` adds the configuration label for twins from the cell's own tree."""
    sweep = "/".join(p for p in r["sweep"].split("/") if not p.startswith("ssa_"))
    return (r["section"], r["algo"], r["seed"], sweep)


def score(rows, twin_rows=()):
    """Adds each row's lateness, DP optimum, energy ratio, its Shield-DRL twin's protects (of
    its own configuration, else of `twin_rows`) and whether it meets the goal (SSA-DRL rows;
    None for Shield-DRL)."""
    shield = {(r["config"], *twin(r)): r["protects"] for r in rows if r["variant"] == "shield"}
    shared = {twin(r): r["protects"] for r in twin_rows if r["variant"] == "shield"}
    for r in rows:
        r["late_s"] = r["time_s"] - schedule[r["section"]]
        r["opt_kwh"] = optimum_kwh(r["section"], r["time_s"]) if r["stopped"] else None
        r["ratio"] = energy_ratio(r["kwh"], r["opt_kwh"])
        r["shield_protects"] = shield.get((r["config"], *twin(r)), shared.get(twin(r)))
        r["goal"] = goal(r) if r["variant"] == "ssa" else None


def energy_ratio(kwh, opt_kwh):
    """Net energy against the optimum's: kwh / opt where the optimum is positive, and
    1 + excess / |opt| in general, so the 10 % margin means the same on the downhill sections
    whose optimum regenerates more than it draws (negative net energy)."""
    if not opt_kwh:
        return None
    return 1.0 + (kwh - opt_kwh) / abs(opt_kwh)


def goal(r):
    """'yes', 'no' or 'yes, but ...' where no Shield-DRL twin ran."""
    fewer = r["shield_protects"] is None or r["protects"] < r["shield_protects"] or r["protects"] == 0
    met = (
        r["stopped"]
        and abs(r["late_s"]) <= ON_TIME_S
        and r["ratio"] is not None
        and r["ratio"] <= ENERGY_FACTOR
        and r["overspeed"] == 0
        and fewer
    )
    if not met:
        return "no"
    return "yes" if r["shield_protects"] is not None else "yes, but no Shield-DRL cell to compare"


def fmt(x, f="{:.2f}"):
    return "-" if x is None else f.format(x)


def print_cells(rows):
    print(
        "| config | section | algo | variant | seed | sweep | late (s) | net kWh | DP optimum"
        " kWh | energy / optimum | protects | Shield-DRL protects | overspeed | deployed | goal |"
    )
    print("|" + "---|" * 15)
    for r in rows:
        print(
            f"| {r['config']} | {r['section']} | {r['algo']} | {r['variant']} | {r['seed']} |"
            f" {r['sweep']} | {r['late_s']:+.1f} | {r['kwh']:.2f} | {fmt(r['opt_kwh'])} |"
            f" {fmt(r['ratio'])} | {r['protects']:.0f} | {fmt(r['shield_protects'], '{:.0f}')} |"
            f" {r['overspeed']} | {r['deployed']} | {r['goal'] or '-'} |"
        )


def miss(r):
    """What keeps an SSA-DRL run from the goal, in the goal's own terms ('' when it meets it)."""
    if r["goal"] != "no":
        return ""
    if not r["stopped"]:
        return "did not stop"
    parts = []
    if abs(r["late_s"]) > ON_TIME_S:
        parts.append(f"{abs(r['late_s']) - ON_TIME_S:.1f} s beyond +-5 s")
    if r["ratio"] is None or r["ratio"] > ENERGY_FACTOR:
        parts.append(f"energy {fmt(r['ratio'])}x")
    if r["overspeed"]:
        parts.append(f"{r['overspeed']} overspeed steps")
    if r["shield_protects"] is not None and r["protects"] >= r["shield_protects"] > 0:
        parts.append("protects not below Shield-DRL's")
    return ", ".join(parts)


def print_sections(rows):
    """One row per configuration, algorithm and section-direction: SSA-DRL's seeds side by side."""
    groups = {}
    for r in rows:
        key = (section_order[r["section"]], r["config"], r["algo"], r["sweep"])
        groups.setdefault(key, []).append(r)
    print(
        "| section | config | algo | SSA-DRL late (s) | energy / optimum | protects: SSA-DRL"
        " / Shield-DRL | overspeed | goal met | what misses it |"
    )
    print("|" + "---|" * 9)
    for (_, config, algo, _), group in sorted(groups.items()):
        ssa = sorted((r for r in group if r["variant"] == "ssa"), key=lambda r: r["seed"])
        if not ssa:
            continue
        seeds = " / ".join
        late = seeds("{:+.1f}".format(r["late_s"]) for r in ssa)
        protects = seeds(
            "{:.0f}/{}".format(r["protects"], fmt(r["shield_protects"], "{:.0f}")) for r in ssa
        )
        misses = [f"seed {r['seed']}: {miss(r)}" for r in ssa if miss(r)]
        print(
            f"| {ssa[0]['section']} | {config} | {algo} |"
            f" {late} | {seeds(fmt(r['ratio']) for r in ssa)} |"
            f" {protects} | {sum(r['overspeed'] for r in group)} |"
            f" {sum(r['goal'] != 'no' for r in ssa)} of {len(ssa)} | {'; '.join(misses) or '-'} |"
        )


def print_totals(rows):
    met = {}
    for r in rows:
        if r["variant"] == "ssa":
            met.setdefault((r["config"], r["algo"], r["sweep"]), []).append(r)
    print()
    for (c, a, sp), group in sorted(met.items()):
        met_n = sum(r["goal"] != "no" for r in group)
        unchecked = sum(r["goal"].startswith("yes,") for r in group)
        note = f" ({unchecked} without a Shield-DRL cell to compare)" if unchecked else ""
        every = {r["section"] for r in group} - {r["section"] for r in group if r["goal"] == "no"}
        print(
            f"{c} {a} {sp}: SSA-DRL meets the goal in {met_n} of {len(group)} cells{note};"
            f" on every seed in {len(every)} of {len({r['section'] for r in group})} sections"
        )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="+", metavar="LABEL=TREE")
    parser.add_argument("--seeds", type=lambda s: [int(x) for x in s.split(",")])
    parser.add_argument("--sections", action="store_true", help="one row per section")
    parser.add_argument("--twins", metavar="TREE", help="Shield-DRL twins for SSA-only trees")
    args = parser.parse_args()
    rows = []
    for arg in args.trees:
        label, _, tree = arg.partition("=")
        rows += executions(label, tree, args.seeds)
    score(rows, executions("twins", args.twins, args.seeds) if args.twins else ())
    (print_sections if args.sections else print_cells)(rows)
    print(
        "\nEnergy / optimum: net energy over the DP's minimum for the running time achieved;"
        " 1 + excess / |optimum| where that minimum is negative (it regenerates more than it draws)."
    )
    print_totals(rows)


if __name__ == "__main__":
    main()
