#!/usr/bin/env bash
# One chunk of a long reference run: `reproduce-all --profile PROFILE` for at most MINUTES
# (`--drain-after`: no cell starts after that, the running ones finish, so nothing computed is
# lost), then the finished cells published into results/reference/<RUN>/, the report rebuilt
# under figures/reference/<RUN>/, a line appended to that run's README chunk table, and a commit.
#
#   results/reference/chunk.sh paper 50            # from the repository root, in the background:
#   setsid nohup results/reference/chunk.sh paper 50 > chunk.log 2>&1 &
#
# SSA_DRL_BIN (default target/release/ssa-drl) is the binary; build it first. SSA_DRL_JOBS: the
# workers (default: the cores). The full tree stays untracked under results/reproduce-<PROFILE>/.
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
profile="${1:?usage: chunk.sh PROFILE [MINUTES]}"
minutes="${2:-50}"
bin="${SSA_DRL_BIN:-target/release/ssa-drl}"
tree="results/reproduce-$profile"
run="results/reference/$profile"
count() { if [ -d "$1" ]; then find "$1" -name _SUCCESS | wc -l; else echo 0; fi; }

started="$(date -u '+%Y-%m-%d %H:%M')"
before="$(count "$tree")"
command="ssa-drl reproduce-all --profile $profile --results $tree --drain-after $minutes --quiet"
# Non-zero while cells are left: expected for every chunk but the last.
RUST_MIN_STACK="${RUST_MIN_STACK:-67108864}" "$bin" reproduce-all --profile "$profile" \
  --results "$tree" --drain-after "$minutes" --quiet ${SSA_DRL_JOBS:+--jobs "$SSA_DRL_JOBS"} \
  || echo "chunk: cells left (exit $?)"
after="$(count "$tree")"
if [ "$after" -eq "$before" ]; then
  echo "chunk: no cell finished; nothing to publish"
  exit 0
fi

"$bin" publish "$tree" --to "$run"
"$bin" report "$run" --tables "figures/reference/$profile/tables" \
  --figures "figures/reference/$profile"

total="$("$bin" reproduce-all --profile "$profile" --results "$tree" --dry-run \
  | awk '$1 == "total" { print $2 }')"
model="$(grep -h -m1 '^results_model' "$(find "$tree" -name _cell.toml | head -1)" | tr -dc '0-9')"
machine="$(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores, $(
  grep -q avx512f /proc/cpuinfo && echo AVX-512 || echo AVX2+FMA)"
readme="$run/README.md"
if [ ! -f "$readme" ]; then
  cat > "$readme" <<EOF
# The paper's evaluation (\`reproduce-all --profile $profile\`)

A published copy (\`ssa-drl publish\`, see \`results/README.md\`) of the run, in chunks; the
report is under \`figures/reference/$profile/\`. Each chunk was made by
\`results/reference/chunk.sh $profile MINUTES\`.

## Chunks

| finished (UTC) | cells | command | commit | results model | machine |
|---|---|---|---|---|---|
EOF
fi
# The commit the binary was built from: SSA_DRL_COMMIT, else this checkout's.
commit="${SSA_DRL_COMMIT:-$(git rev-parse --short HEAD)}"
echo "| $(date -u '+%Y-%m-%d %H:%M') | $((after - before)) more: $after of $total (started $started) | \`$command\` | $commit | $model | $machine |" >> "$readme"
git add "$run" "figures/reference/$profile"
git commit -q -m "$profile campaign: $after of $total cells"
echo "chunk: committed $after of $total cells"
