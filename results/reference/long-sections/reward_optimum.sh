#!/usr/bin/env bash
# Where the paper's reward (`reward`, table1's weights) has its optimum on the six long
# section-directions, independent of any learning: the DP baseline (`ssa-drl optimal`) solved for
# running-time limits of the schedule + 0, 15, 30, 45, 60 and 100 s with two objectives,
# `energy` (the minimum-energy profiles) and `reward` (the reward's own step costs: energy and
# the mid-step time term), each profile replayed in the environment, whose trajectory carries the
# whole reward of every step (terminal and comfort terms included). A limit is an upper bound:
# with `reward`, the DP arrives earlier where the reward prefers it.
#
# Run from the repository root:  results/reference/long-sections/reward_optimum.sh
# Needs: a built binary (SSA_DRL, default target/release/ssa-drl) and duckdb (Python).
# SECTIONS (default: the six long ones) and REWARD (weights other than table1's, e.g.
# REWARD="step_speed=0", passed as `--reward` to every solve) select what is solved;
# EXTRAS the limits (s after the schedule).
set -euo pipefail
bin="${SSA_DRL:-target/release/ssa-drl}"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
sections="${SECTIONS:-up-2 up-3 up-8 down-2 down-3 down-8}"
extras="${EXTRAS:-0 15 30 45 60 100}"
reward_args=()
for w in ${REWARD:-}; do reward_args+=(--reward "$w"); done
for section in $sections; do
  schedule=$(python3 -c "import tomllib, sys; print(next(s['scheduled_time_s'] for s in \
    tomllib.load(open('pipelines/lines/chengdu-line17.toml', 'rb'))['section'] if s['id'] == sys.argv[1]))" "$section")
  for objective in energy reward; do
    for extra in $extras; do
      time=$(python3 -c "print($schedule + $extra)")
      "$bin" optimal --section "$section" --time "$time" --objective "$objective" \
        "${reward_args[@]}" --out "$out/$section~$objective~$extra~$schedule.parquet" >/dev/null \
        || echo "skipped $section $objective +$extra s (below the fastest run)" >&2
    done
  done
done
python3 - "$out" <<'PY'
import sys
import duckdb
rows = duckdb.sql(f"""
    with parts as (
      select string_split(replace(regexp_extract(filename, '[^/]+$'), '.parquet', ''), '~') as p, *
      from read_parquet('{sys.argv[1]}/*.parquet', filename = true)),
    runs as (
      select p[1] as section, p[2] as objective, cast(p[3] as int) as limit_s_after,
             cast(p[4] as double) as schedule_s, max(time_end_s) as time_s,
             sum(reward) as return, sum(energy_traction_kwh - energy_regen_kwh) as net_kwh
      from parts group by 1, 2, 3, 4)
    select section, objective, limit_s_after, time_s - schedule_s, return, net_kwh
    from runs order by section, objective, limit_s_after""").fetchall()
print("| section | objective | limit (s after schedule) | arrives (s after schedule) | return | net energy (kWh) |")
print("|---|---|---|---|---|---|")
best = {}
for section, objective, limit, late, ret, kwh in rows:
    key = (section, objective)
    best[key] = max(best.get(key, (-1e18, 0.0)), (ret, late))
    print(f"| {section} | {objective} | {limit} | {late:.1f} | {ret:.0f} | {kwh:.1f} |")
print()
for (section, objective), (ret, late) in sorted(best.items()):
    print(f"{section} {objective}: best return {ret:.0f}, arriving {late:.1f} s after the schedule")
PY
