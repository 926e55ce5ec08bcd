"""Beyond the paper: each execution against the goal (within 5 s of the schedule, net energy
within 10 % of the DP optimum at the running time it achieved, 0 overspeed, fewer protects than
Shield-DRL of the same configuration), computed from results trees with DuckDB and the DP
baseline (`ssa-drl optimal --objective energy` at each cell's achieved running time).

Run from the repository root:
    python3 results/reference/beyond/summary.py LABEL=TREE [LABEL=TREE ...]
e.g. `paper-lr=results/beyond-screen own-lr=results/beyond-screen-lr`. SSA_DRL (default
target/release/ssa-drl) is the binary that solves the DP. Needs: duckdb. Prints Markdown.
"""
import functools
import os
import pathlib
import subprocess
import sys
import tempfile
import tomllib

import duckdb

ROOT = pathlib.Path(__file__).resolve().parents[3]
LINE = ROOT / "pipelines" / "lines" / "chengdu-line17.toml"
BIN = os.environ.get("SSA_DRL", str(ROOT / "target" / "release" / "ssa-drl"))
ON_TIME_S = 5.0  # the goal's punctuality margin
ENERGY_FACTOR = 1.10  # the goal's energy margin over the DP optimum

schedule = {s["id"]: s["scheduled_time_s"] for s in tomllib.loads(LINE.read_text())["section"]}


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


def executions(label, tree):
    """One row per cell (its folder): the execution episodes are deterministic, so their mean is
    any one of them. `sweep` is the cell's partitions after `seed=` (its swept keys)."""
    return duckdb.sql(
        f"""select '{label}' as config, any_value(section), any_value(algo),
                   any_value(variant), any_value(seed),
                   coalesce(nullif(regexp_extract(parse_dirpath(filename), 'seed=[0-9]+/(.*)$', 1),
                                   ''), '-') as sweep,
                   avg(running_time_s), avg(energy_net_kwh), avg(interventions),
                   sum(overspeed_steps), bool_and(stopped), any_value(deployed_policy)
            from read_parquet('{tree}/**/episodes.parquet', hive_partitioning = true,
                              union_by_name = true, filename = true)
            where phase = 'execution'
            group by parse_dirpath(filename) order by all"""
    ).fetchall()


def verdict(goal, shield_protects):
    if not goal:
        return "no"
    return "yes" if shield_protects is not None else "yes, but no Shield-DRL cell to compare"


def main(args):
    rows = []
    for arg in args:
        label, _, tree = arg.partition("=")
        rows += executions(label, tree)
    shield_protects = {
        (c, sec, a, seed, sp): p
        for c, sec, a, v, seed, sp, _, _, p, _, _, _ in rows
        if v == "shield"
    }
    print(
        "| config | section | algo | variant | seed | sweep | late (s) | net kWh | DP optimum"
        " kWh | energy / optimum | protects | Shield-DRL protects | overspeed | deployed | goal |"
    )
    print("|" + "---|" * 15)
    met = {}
    for c, sec, a, v, seed, sp, t, kwh, p, over, stopped, deployed in rows:
        late = t - schedule[sec]
        opt = optimum_kwh(sec, t) if stopped else None
        ratio = kwh / opt if opt else None
        shield = shield_protects.get((c, sec, a, seed, sp))
        goal = (
            stopped
            and abs(late) <= ON_TIME_S
            and ratio is not None
            and ratio <= ENERGY_FACTOR
            and over == 0
            and (shield is None or p < shield)
        )
        if v == "ssa":
            met.setdefault((c, a, sp), []).append(verdict(goal, shield))
        fmt = lambda x, f="{:.2f}": "-" if x is None else f.format(x)
        print(
            f"| {c} | {sec} | {a} | {v} | {seed} | {sp} | {late:+.1f} | {kwh:.2f} | {fmt(opt)} |"
            f" {fmt(ratio)} | {p:.0f} | {fmt(shield, '{:.0f}')} | {over} | {deployed} |"
            f" {verdict(goal, shield)} |"
        )
    print()
    for (c, a, sp), verdicts in sorted(met.items()):
        met_n = sum(v != "no" for v in verdicts)
        unchecked = sum(v.startswith("yes,") for v in verdicts)
        note = f" ({unchecked} without a Shield-DRL cell to compare)" if unchecked else ""
        print(f"{c} {a} {sp}: SSA-DRL meets the goal in {met_n} of {len(verdicts)} cells{note}")


if __name__ == "__main__":
    main(sys.argv[1:])
