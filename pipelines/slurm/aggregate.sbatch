#!/usr/bin/env bash
# The dependent job after the array: fails unless every cell of the pipeline is done, then
# prints per-cell status (the plan) for the job log. Reports read the Parquet tree directly.
#SBATCH --job-name=ssa-drl-aggregate
#SBATCH --output=slurm-%j-aggregate.out
set -euo pipefail
pipeline=${1:?usage: aggregate.sbatch PIPELINE RESULTS_DIR}
results=${2:?usage: aggregate.sbatch PIPELINE RESULTS_DIR}
# Not a shard of the array: look at every cell.
unset SLURM_ARRAY_TASK_ID SLURM_ARRAY_TASK_COUNT SLURM_ARRAY_TASK_MIN
exec "${SSA_DRL:-ssa-drl}" plan "$pipeline" --results "$results" --check
