#!/usr/bin/env bash
# The paper's reward (`reward`, table1's weights) of the minimum-energy profiles that arrive at
# the schedule + 0, 15, 30, 45, 60 and 100 s, on the six long section-directions: where the
# reward itself puts its optimum, independent of any learning. The DP baseline (`ssa-drl optimal`)
# gives each profile; its trajectory table carries the reward terms of every step.
#
# Run from the repository root:  results/reference/long-sections/reward_optimum.sh
# Needs: a built binary (SSA_DRL, default target/release/ssa-drl) and duckdb (Python).
set -euo pipefail
bin="${SSA_DRL:-target/release/ssa-drl}"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
for section in up-2 up-3 up-8 down-2 down-3 down-8; do
  schedule=$(python3 -c "import tomllib, sys; print(next(s['scheduled_time_s'] for s in \
    tomllib.load(open('pipelines/lines/chengdu-line17.toml', 'rb'))['section'] if s['id'] == sys.argv[1]))" "$section")
  for extra in 0 15 30 45 60 100; do
    time=$(python3 -c "print($schedule + $extra)")
    "$bin" optimal --section "$section" --time "$time" --out "$out/$section+$extra.parquet" >/dev/null
  done
done
python3 - "$out" <<'PY'
import sys
import duckdb
rows = duckdb.sql(f"""
    select regexp_extract(filename, '([a-z]+-[0-9])\\+([0-9]+)', 1) as section,
           cast(regexp_extract(filename, '([a-z]+-[0-9])\\+([0-9]+)', 2) as int) as late_by_s,
           max(time_end_s) as running_time_s, sum(reward) as return,
           sum(reward_time) as time_cost, sum(energy_traction_kwh - energy_regen_kwh) as net_kwh
    from read_parquet('{sys.argv[1]}/*.parquet', filename = true)
    group by all order by section, late_by_s""").fetchall()
print("| section | arrives (s after schedule) | running time (s) | return | time cost | net energy (kWh) |")
print("|---|---|---|---|---|---|")
best = {}
for s, late, t, ret, tc, e in rows:
    best[s] = max(best.get(s, (-1e18, 0)), (ret, late))
    print(f"| {s} | {late} | {t:.1f} | {ret:.0f} | {tc:.0f} | {e:.1f} |")
print()
for s, (ret, late) in best.items():
    print(f"{s}: the highest return of these profiles arrives {late} s after the schedule ({ret:.0f})")
PY
