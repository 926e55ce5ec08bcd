#!/usr/bin/env bash
# One chunk of a long reference run, for at most MINUTES (`--drain-after`: no cell starts after
# that, the running ones finish, so nothing computed is lost): `reproduce-all --profile PROFILE`,
# or `run PIPELINE.toml`. Then the finished cells published into results/reference/<RUN>/
# (<RUN>: the profile, or PUBLISHED for a pipeline, default its name), the report rebuilt under
# figures/reference/<RUN>/, a line appended to that run's README chunk table, and a commit.
#
#   results/reference/chunk.sh paper 50            # from the repository root, in the background:
#   setsid nohup results/reference/chunk.sh paper 50 > chunk.log 2>&1 &
#   results/reference/chunk.sh pipelines/beyond.toml 50 beyond/all-sections
#   SSA_DRL_TREE=results/reproduce-paper results/reference/chunk.sh pipelines/transfer.toml 50 paper
#
# SSA_DRL_BIN (default target/release/ssa-drl) is the binary; build it first. SSA_DRL_JOBS: the
# workers (default: the cores). SSA_DRL_MODELS: see publish below. SSA_DRL_FIGURES=1: commit
# the figures too (see the commit below). The full tree stays untracked under
# results/reproduce-<PROFILE>/ (results/<pipeline name>/ for a pipeline, or SSA_DRL_TREE: one
# experiment of a campaign as a chunk of its own, into the campaign's tree, as the third example;
# `run` keys its cells as `reproduce-all` does).
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
target="${1:?usage: chunk.sh PROFILE|PIPELINE.toml [MINUTES] [PUBLISHED]}"
minutes="${2:-50}"
bin="${SSA_DRL_BIN:-target/release/ssa-drl}"
if [[ "$target" == *.toml ]]; then
  name="$(sed -n 's/^name = "\(.*\)"$/\1/p' "$target" | head -1)"
  tree="${SSA_DRL_TREE:-results/$name}"
  run="results/reference/${3:-$name}"
  figures="figures/reference/${3:-$name}"
  label="$name"
  what="\`ssa-drl run $target\`"
  command="ssa-drl run $target --results $tree --drain-after $minutes --quiet"
  cells() { "$bin" run "$target" --results "$tree" "$@"; }
  # Cells of the pipeline done in the tree (other cells a tree may hold do not count).
  done_cells() { "$bin" plan "$target" --results "$tree" | grep -c '^skip  done' || true; }
  total_cells() { "$bin" plan "$target" --results "$tree" | awk '/cells would run$/ { print $3 }'; }
else
  tree="results/reproduce-$target"
  run="results/reference/$target"
  figures="figures/reference/$target"
  label="$target campaign"
  what="The paper's evaluation (\`reproduce-all --profile $target\`)"
  command="ssa-drl reproduce-all --profile $target --results $tree --drain-after $minutes --quiet"
  cells() { "$bin" reproduce-all --profile "$target" --results "$tree" "$@"; }
  done_cells() { cells --dry-run | awk '$1 == "total" { print $3 }'; }
  total_cells() { cells --dry-run | awk '$1 == "total" { print $2 }'; }
fi

started="$(date -u '+%Y-%m-%d %H:%M')"
# A fresh checkout has the published run but not the untracked tree: start the tree from the
# published cells (their `_cell.toml` and `_SUCCESS` keys make `run` skip them, and the saved
# models the transfer and robustness experiments deploy are published), so the chunk resumes
# where the last one stopped instead of rerunning every cell.
if [ -d "$run" ] && [ -z "$(find "$tree" -name _cell.toml -print -quit 2>/dev/null)" ]; then
  mkdir -p "$tree"
  cp -a "$run/." "$tree/"
  rm -f "$tree/README.md"
  echo "chunk: $tree started from the published $run"
fi
before="$(done_cells)"
# Non-zero while cells are left: expected for every chunk but the last.
RUST_MIN_STACK="${RUST_MIN_STACK:-67108864}" cells --drain-after "$minutes" --quiet \
  ${SSA_DRL_JOBS:+--jobs "$SSA_DRL_JOBS"} || echo "chunk: cells left (exit $?)"
after="$(done_cells)"
if [ "$after" -eq "$before" ]; then
  echo "chunk: no cell finished; nothing to publish"
  exit 0
fi

# SSA_DRL_MODELS, when set, is publish's --models (which sections' SSA cells keep their saved
# model; "" keeps none): the default keeps the transfer and robustness sources.
"$bin" publish "$tree" --to "$run" ${SSA_DRL_MODELS+--models "$SSA_DRL_MODELS"}
"$bin" report "$run" --tables "$figures/tables" --figures "$figures"

total="$(total_cells)"
model="$(grep -h -m1 '^results_model' "$(find "$tree" -name _cell.toml | head -1)" | tr -dc '0-9')"
machine="$(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores, $(
  grep -q avx512f /proc/cpuinfo && echo AVX-512 || echo AVX2+FMA)"
readme="$run/README.md"
if [ ! -f "$readme" ]; then
  cat > "$readme" <<EOF
# $what

A published copy (\`ssa-drl publish\`, see \`results/README.md\`) of the run, in chunks; the
report is under \`$figures/\`. Each chunk was made by
\`results/reference/chunk.sh $target MINUTES${3:+ $3}\`.

## Chunks

| finished (UTC) | cells | command | commit | results model | machine |
|---|---|---|---|---|---|
EOF
fi
# The commit the binary was built from: SSA_DRL_COMMIT, else this checkout's.
commit="${SSA_DRL_COMMIT:-$(git rev-parse --short HEAD)}"
echo "| $(date -u '+%Y-%m-%d %H:%M') | $((after - before)) more: $after of $total (started $started) | \`$command\` | $commit | $model | $machine |" >> "$readme"
# The figures (PNG and SVG, megabytes each that git cannot delta) are committed with the last
# chunk of a run, or where SSA_DRL_FIGURES=1 (e.g. a session's last chunk); every other chunk
# commits the tables (which the `reference_results` test rebuilds) and puts the committed
# figures back in the working tree.
# One pipeline into a campaign's tree (SSA_DRL_TREE) completes that pipeline, not the campaign.
figures_too=0
if { [ "$after" -eq "$total" ] && [ -z "${SSA_DRL_TREE:-}" ]; } || [ "${SSA_DRL_FIGURES:-0}" = 1 ]; then
  figures_too=1
fi
# Two chunks (e.g. the paper campaign and a pipeline, one worker each) may finish together: one
# commit at a time, so neither fails on git's index lock.
(
  flock 9
  if [ "$figures_too" = 1 ]; then
    git add "$run" "$figures"
  else
    git add "$run" "$figures/tables"
  fi
  git commit -q -m "$label: $after of $total cells"
  if [ "$figures_too" = 0 ]; then
    git checkout -q -- "$figures"
    git clean -fq -- "$figures"
  fi
) 9> "$(git rev-parse --git-dir)/chunk-commit.lock"
echo "chunk: committed $after of $total cells$([ "$figures_too" = 1 ] && echo ", figures too")"
