#!/usr/bin/env bash
# Build once, submit the sharded matrix and a merge job that runs when every shard succeeded.
#   HIRE_PROFILE=paper SHARDS=16 bash deploy/slurm/submit.sh
# A failed or preempted shard can be resubmitted alone (sbatch --array=<i> ...): it resumes.
set -euo pipefail
cd "$(dirname "$0")/../.."
SHARDS=${SHARDS:-16}
mkdir -p logs
cargo build --release -p hire-bench
export HIRE_BIN=${HIRE_BIN:-$PWD/target/release/hire-bench}
export HIRE_GIT_COMMIT=${HIRE_GIT_COMMIT:-$(git rev-parse HEAD 2>/dev/null || echo unknown)}
jid=$(sbatch --parsable --export=ALL --array="0-$((SHARDS - 1))" deploy/slurm/matrix.sbatch)
echo "matrix: job array $jid (${SHARDS} shards)"
mid=$(sbatch --parsable --export=ALL --dependency="afterok:${jid}" deploy/slurm/merge.sbatch)
echo "merge + report: job $mid (after $jid)"
