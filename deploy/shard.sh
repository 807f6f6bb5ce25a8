#!/usr/bin/env bash
# Run one shard of the hire-bench matrix. The shard index comes from the scheduler:
#   Slurm job array:        SLURM_ARRAY_TASK_ID (of SLURM_ARRAY_TASK_COUNT)
#   Kubernetes Indexed Job: JOB_COMPLETION_INDEX (of HIRE_SHARD_COUNT = the Job's completions)
# Each shard writes its own dir $HIRE_OUT/shards/<index>/; a rerun of the same shard (requeue,
# preemption, backoff retry) skips the cells it already finished. deploy/merge.sh joins them.
#
# Knobs (environment): HIRE_BIN, HIRE_PROFILE (paper), HIRE_OUT (results/<profile>),
# HIRE_JOBS (cells in parallel; default SLURM_CPUS_PER_TASK, else all cores), HIRE_RUNNER
# (pipeline), HIRE_CONFIGS (configs), HIRE_MATRIX_ARGS (extra `matrix` flags, e.g.
# "--methods hire,rdp --seeds 0").
set -euo pipefail

BIN=${HIRE_BIN:-$(command -v hire-bench || echo target/release/hire-bench)}
PROFILE=${HIRE_PROFILE:-paper}
OUT=${HIRE_OUT:-results/$PROFILE}
JOBS=${HIRE_JOBS:-${SLURM_CPUS_PER_TASK:-0}}
RUNNER=${HIRE_RUNNER:-pipeline}
CONFIGS=${HIRE_CONFIGS:-configs}

if [[ -n "${SLURM_ARRAY_TASK_ID:-}" ]]; then
  INDEX=$(( SLURM_ARRAY_TASK_ID - ${SLURM_ARRAY_TASK_MIN:-0} ))
elif [[ -n "${JOB_COMPLETION_INDEX:-}" ]]; then
  INDEX=$JOB_COMPLETION_INDEX
  : "${HIRE_SHARD_COUNT:?set HIRE_SHARD_COUNT to the number of completions of the Job}"
else
  echo "shard.sh: neither SLURM_ARRAY_TASK_ID nor JOB_COMPLETION_INDEX is set" >&2
  exit 2
fi

# shellcheck disable=SC2086 # HIRE_MATRIX_ARGS is a list of flags
exec "$BIN" --profile "$PROFILE" --configs "$CONFIGS" --jobs "$JOBS" --no-progress \
  --out "$OUT/shards/$INDEX" matrix --runner "$RUNNER" ${HIRE_MATRIX_ARGS:-}
