"""Why the paper's configuration arrives late: for each SSA-DRL execution in a results tree,
where along the section it loses time against the DP's minimum-energy profile at the schedule
(`ssa-drl optimal`, the same environment), which reward terms its return is made of, and what
the protection's corrections do to the action.

Run from the repository root:
    python3 results/reference/beyond/why_late.py TREE [FILTER]
e.g. `results/reference/long-sections "training_reward_scale = '0.01'"` (FILTER: a DuckDB
condition on the steps' columns and partitions). SSA_DRL (default target/release/ssa-drl) solves
the DP. Needs: duckdb. Prints Markdown.
"""
import functools
import os
import pathlib
import subprocess
import sys
import tempfile

import duckdb

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from markdown import table  # noqa: E402  (results/reference/markdown.py)

ROOT = pathlib.Path(__file__).resolve().parents[3]
BIN = os.environ.get("SSA_DRL", str(ROOT / "target" / "release" / "ssa-drl"))
SCRATCH = pathlib.Path(tempfile.mkdtemp())
QUARTERS = 4  # the section cut by distance into this many equal parts


@functools.cache
def on_time_profile(section):
    """The DP's minimum-energy profile at the scheduled time, one row per step (Parquet)."""
    out = SCRATCH / f"{section}.parquet"
    subprocess.run(
        [BIN, "optimal", "--section", section, "--extra-time", "0", "--out", str(out)],
        check=True,
        capture_output=True,
    )
    return out


def main(tree, condition="true"):
    con = duckdb.connect()
    con.execute(
        f"""create view steps as select * from read_parquet('{tree}/**/steps.parquet',
            hive_partitioning = true, union_by_name = true, filename = true)
            where phase = 'execution' and episode = 0 and variant = 'ssa' and ({condition})"""
    )
    # A cell is its folder; `sweep` names it by its partitions after `seed=`.
    con.execute(
        r"""create view cells as select *, coalesce(nullif(regexp_extract(parse_dirpath(filename),
            'seed=[0-9]+/(.*)$', 1), ''), '-') as sweep from steps"""
    )
    sections = [r[0] for r in con.execute("select distinct section from steps order by 1").fetchall()]
    parts = ", ".join(f"'{s}'" for s in sections)
    con.execute(
        f"""create view dp as select *, regexp_extract(filename, '([^/]+)\\.parquet$', 1) as section
            from read_parquet([{", ".join(f"'{on_time_profile(s)}'" for s in sections)}],
                              filename = true)"""
    )
    con.execute(
        f"""create view lost as
            with ours as (
              select parse_dirpath(filename) as cell, section, algo, seed, sweep, step, x_end_m,
                     dt_s, max(x_end_m) over (partition by parse_dirpath(filename)) as length_m
              from cells),
            both_ as (
              select o.*, o.dt_s - d.dt_s as lost_s
              from ours o join dp d on d.section = o.section and d.step = o.step)
            select cell, section, algo, seed, sweep,
                   least({QUARTERS - 1}, floor({QUARTERS} * (x_end_m - 1e-9) / length_m))::int as quarter,
                   sum(lost_s) as lost_s
            from both_ group by all"""
    )
    quarter_cols = ", ".join(
        f"sum(lost_s) filter (where quarter = {q}) as q{q + 1}_s" for q in range(QUARTERS)
    )
    show(
        con,
        "Time lost against the DP's on-time minimum-energy profile, by quarter of the section (s)",
        f"""select section, algo, seed, sweep, {quarter_cols}, sum(lost_s) as total_s
            from lost group by section, algo, seed, sweep order by all""",
    )
    show(
        con,
        "The return's terms over the execution episode (costs, reward units), and the protection's corrections (action units)",
        """select section, algo, seed, sweep, sum(reward_energy) as energy_cost,
                  sum(reward_time) filter (where not terminal) as time_cost_mid_steps,
                  sum(reward_time) filter (where terminal) as time_cost_terminal,
                  sum(reward_comfort) as comfort_cost, sum(reward) as return,
                  count(*) filter (where protected) as protects,
                  avg(action - proposed_action) filter (where protected) as mean_correction,
                  avg(abs(action - proposed_action)) filter (where protected) as mean_abs_correction
           from cells group by section, algo, seed, sweep order by all""",
    )
    show(
        con,
        "Speed against the static limit (m/s below it, distance-weighted), ours and the DP's",
        f"""with o as (select section, algo, seed, sweep,
                              sum((limit_kmh - v_end_kmh) / 3.6 * (x_end_m - x_start_m))
                              / sum(x_end_m - x_start_m) as ours_below_limit_mps
                       from cells group by all),
                 d as (select section, sum((limit_kmh - v_end_kmh) / 3.6 * (x_end_m - x_start_m))
                              / sum(x_end_m - x_start_m) as dp_below_limit_mps
                       from dp group by all)
            select * from o join d using (section) order by all""",
    )


def number(v):
    if not isinstance(v, float):
        return str(v)
    return f"{v:.3f}" if abs(v) < 1 else f"{v:.1f}"


def show(con, title, query):
    table(con, title, query, number)


if __name__ == "__main__":
    main(*sys.argv[1:])
