#!/usr/bin/env bash
# Runs a pipeline on a Slurm cluster: an array job of SHARDS tasks, then an aggregate job that
# starts when every task succeeded. Prints both job ids.
#   pipelines/slurm/submit.sh pipelines/paper.toml results/paper 8
set -euo pipefail
pipeline=${1:?usage: submit.sh PIPELINE RESULTS_DIR SHARDS}
results=${2:?usage: submit.sh PIPELINE RESULTS_DIR SHARDS}
shards=${3:?usage: submit.sh PIPELINE RESULTS_DIR SHARDS}
here=$(dirname "$0")
array=$(sbatch --parsable --array=0-$((shards - 1)) "$here/run.sbatch" "$pipeline" "$results")
aggregate=$(sbatch --parsable --dependency=afterok:"$array" "$here/aggregate.sbatch" "$pipeline" "$results")
echo "$array $aggregate"
