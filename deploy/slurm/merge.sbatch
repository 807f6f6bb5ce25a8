#!/usr/bin/env bash
# Merge the shards of deploy/slurm/matrix.sbatch and write the report. Submitted by
# deploy/slurm/submit.sh with --dependency=afterok on the array job.
#SBATCH --job-name=hire-merge
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=00:30:00
#SBATCH --output=logs/%x-%j.out
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
exec bash deploy/merge.sh
