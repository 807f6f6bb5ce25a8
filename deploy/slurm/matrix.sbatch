#!/usr/bin/env bash
# The hire-bench matrix as a Slurm job array: one array task per shard.
# Submit with deploy/slurm/submit.sh (adds the merge job), or by hand from the repo root:
#   sbatch --array=0-15 deploy/slurm/matrix.sbatch
# The shard count is the array size (SLURM_ARRAY_TASK_COUNT); keep the array contiguous.
#SBATCH --job-name=hire-matrix
#SBATCH --array=0-15
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=24:00:00
#SBATCH --requeue
#SBATCH --output=logs/%x-%A_%a.out
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
exec bash deploy/shard.sh
