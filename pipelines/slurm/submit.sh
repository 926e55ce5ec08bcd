#!/usr/bin/env bash
# Runs a pipeline, or the paper's whole evaluation, on a Slurm cluster: an array job of SHARDS
# tasks, then an aggregate job that starts when every task succeeded. Prints both job ids.
#   pipelines/slurm/submit.sh pipelines/paper.toml results/paper 8
#   pipelines/slurm/submit.sh --reproduce-all paper results/reproduce-paper 8
set -euo pipefail
usage="usage: submit.sh PIPELINE RESULTS_DIR SHARDS | submit.sh --reproduce-all PROFILE RESULTS_DIR SHARDS"
mode=()
if [ "${1:-}" = --reproduce-all ]; then
  mode=(--reproduce-all)
  shift
fi
what=${1:?$usage}
results=${2:?$usage}
shards=${3:?$usage}
here=$(dirname "$0")
array=$(sbatch --parsable --array=0-$((shards - 1)) "$here/run.sbatch" "${mode[@]}" "$what" "$results")
aggregate=$(sbatch --parsable --dependency=afterok:"$array" "$here/aggregate.sbatch" "${mode[@]}" "$what" "$results")
echo "$array $aggregate"
