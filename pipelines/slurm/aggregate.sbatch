#!/usr/bin/env bash
# The dependent job after the array: fails unless every cell of the pipeline is done, then
# prints per-cell status (the plan) for the job log. Reports read the Parquet tree directly.
#SBATCH --job-name=ssa-drl-aggregate
#SBATCH --output=slurm-%j-aggregate.out
# With --reproduce-all PROFILE: runs reproduce-all unsharded, which finds every cell done and
# writes the report over the whole tree (paper-vs-ours included).
set -euo pipefail
# Not a shard of the array: look at every cell.
unset SLURM_ARRAY_TASK_ID SLURM_ARRAY_TASK_COUNT SLURM_ARRAY_TASK_MIN
if [ "${1:-}" = --reproduce-all ]; then
  profile=${2:?usage: aggregate.sbatch --reproduce-all PROFILE RESULTS_DIR}
  results=${3:?usage: aggregate.sbatch --reproduce-all PROFILE RESULTS_DIR}
  exec "${SSA_DRL:-ssa-drl}" reproduce-all --profile "$profile" --results "$results" \
    --jobs "${SLURM_CPUS_PER_TASK:-1}" --quiet
fi
pipeline=${1:?usage: aggregate.sbatch PIPELINE RESULTS_DIR}
results=${2:?usage: aggregate.sbatch PIPELINE RESULTS_DIR}
exec "${SSA_DRL:-ssa-drl}" plan "$pipeline" --results "$results" --check
