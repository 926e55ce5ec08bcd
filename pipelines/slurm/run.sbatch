#!/usr/bin/env bash
# One shard of a pipeline per array task. `ssa-drl run` reads SLURM_ARRAY_TASK_ID /
# SLURM_ARRAY_TASK_COUNT itself and runs every COUNT-th cell from the task's index; cells already
# done (by any task, in any earlier run) are skipped, so resubmitting resumes.
#
# Submit with pipelines/slurm/submit.sh (array job + dependent aggregate job), or by hand:
#   sbatch --array=0-7 pipelines/slurm/run.sbatch pipelines/paper.toml results/paper
#SBATCH --job-name=ssa-drl-cells
#SBATCH --cpus-per-task=2
#SBATCH --output=slurm-%A_%a.out
#   sbatch --array=0-7 pipelines/slurm/run.sbatch --reproduce-all paper results/reproduce-paper
set -euo pipefail
if [ "${1:-}" = --reproduce-all ]; then
  profile=${2:?usage: run.sbatch --reproduce-all PROFILE RESULTS_DIR}
  results=${3:?usage: run.sbatch --reproduce-all PROFILE RESULTS_DIR}
  exec "${SSA_DRL:-ssa-drl}" reproduce-all --profile "$profile" --results "$results" \
    --jobs "${SLURM_CPUS_PER_TASK:-1}" --quiet
fi
pipeline=${1:?usage: run.sbatch PIPELINE RESULTS_DIR}
results=${2:?usage: run.sbatch PIPELINE RESULTS_DIR}
exec "${SSA_DRL:-ssa-drl}" run "$pipeline" --results "$results" \
  --jobs "${SLURM_CPUS_PER_TASK:-1}" --quiet
