"""The tables of this folder's README, computed from the committed Parquet files with DuckDB.

Run from the repository root:  python3 results/reference/long-sections/summary.py [RESULTS]
(RESULTS: another tree of the same pipeline, e.g. the full one it was published from).
Needs: duckdb (the Python package registry).  Prints Markdown.
"""
import pathlib
import sys
import tomllib

import duckdb

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from markdown import table  # noqa: E402  (results/reference/markdown.py)

HERE = pathlib.Path(__file__).resolve().parent
LINE = HERE.parents[2] / "pipelines" / "lines" / "chengdu-line17.toml"
MARGIN_S = 30.0  # the paper's schedule margin (section IV.B)

schedule = {s["id"]: s["scheduled_time_s"] for s in tomllib.loads(LINE.read_text())["section"]}
con = duckdb.connect()
con.execute("create table schedule (section varchar, schedule_s double)")
con.executemany("insert into schedule values (?, ?)", list(schedule.items()))
TREE = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else HERE
con.execute(
    f"""create view episodes as select * from read_parquet('{TREE}/**/episodes.parquet',
        hive_partitioning = true, union_by_name = true)"""
)


def markdown(title, query):
    table(con, title, query)


markdown(
    "Execution (deterministic: the 10 execution episodes of a cell are identical; one row per cell)",
    f"""
    select e.section, e.algo, e.seed, e.training_reward_scale as reward_scale,
           s.schedule_s, avg(e.running_time_s) as running_time_s,
           avg(e.running_time_s) - s.schedule_s as late_s,
           bool_and(e.stopped and e.running_time_s <= s.schedule_s + {MARGIN_S}) as within_30_s,
           avg(e.return) as return, avg(e.energy_net_kwh) as energy_net_kwh,
           avg(e.interventions) as protects,
           any_value(e.deployed_policy) as deployed
    from episodes e join schedule s using (section)
    where e.phase = 'execution'
    group by e.section, e.algo, e.seed, e.training_reward_scale, s.schedule_s
    order by e.section, e.algo, e.seed, reward_scale desc""",
)

markdown(
    "Training, last 50 episodes: what the critic believes against what the episodes return",
    """
    select section, algo, seed, training_reward_scale as reward_scale,
           avg(running_time_s) as running_time_s, avg(interventions) as protects,
           avg(q_start) as q_start, avg(discounted_return) as discounted_return,
           avg(reward_time_steps) / avg(reward_energy + reward_time_steps + reward_time_terminal
               + reward_comfort) * 100 as time_term_pct,
           avg(critic_loss) as critic_loss
    from episodes e
    where phase = 'training'
      and episode >= (select max(episode) from episodes f where f.phase = 'training'
                      and f.section = e.section and f.algo = e.algo and f.seed = e.seed
                      and f.training_reward_scale = e.training_reward_scale) - 49
    group by section, algo, seed, training_reward_scale
    order by section, algo, seed, reward_scale desc""",
)

markdown(
    "The rule for the default (pipelines/long-sections.toml), over the pairs with both scales done",
    f"""
    with cells as (
        select e.section, e.algo, e.seed, e.training_reward_scale as scale,
               avg(e.return) as ret,
               bool_and(e.stopped and e.running_time_s <= s.schedule_s + {MARGIN_S}) as within
        from episodes e join schedule s using (section)
        where e.phase = 'execution'
        group by e.section, e.algo, e.seed, e.training_reward_scale),
    pairs as (
        select a.ret as return_1, b.ret as return_001, a.within as within_1, b.within as within_001
        from cells a join cells b
          on a.section = b.section and a.algo = b.algo and a.seed = b.seed
         and a.scale::double > 0.5 and b.scale::double < 0.5)
    select count(*) as pairs,
           count(*) filter (where return_001 > return_1) as higher_return_at_0_01,
           count(*) filter (where return_1 > return_001) as higher_return_at_1,
           count(*) filter (where within_001) as within_30_s_at_0_01,
           count(*) filter (where within_1) as within_30_s_at_1
    from pairs""",
)

markdown(
    "At the default reward scale (0.01), every seed: within the schedule + 30 s per section",
    f"""
    with cells as (
        select e.section, e.algo, e.seed, avg(e.running_time_s) - s.schedule_s as late_s,
               bool_and(e.stopped and e.running_time_s <= s.schedule_s + {MARGIN_S}) as within
        from episodes e join schedule s using (section)
        where e.phase = 'execution' and e.training_reward_scale::double < 0.5
        group by e.section, e.algo, e.seed, s.schedule_s)
    select section,
           string_agg(case when algo = 'sac' then format('{{}}: {{:+.1f}} s', seed, late_s) end,
                      ', ' order by seed) as sac_late_by_seed,
           string_agg(case when algo = 'ddpg' then format('{{}}: {{:+.1f}} s', seed, late_s) end,
                      ', ' order by seed) as ddpg_late_by_seed,
           count(distinct seed) as seeds,
           count(distinct seed) filter (where within) as seeds_with_an_algorithm_within,
           count(*) filter (where within) as cells_within, count(*) as cells
    from cells
    group by section
    order by section""",
)
