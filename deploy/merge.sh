#!/usr/bin/env bash
# Join the shard dirs written by deploy/shard.sh into $HIRE_OUT/merged and write the report
# ($HIRE_OUT/merged/report/: report.md, CSVs, report.json, fig3.png, fig5.png).
# Merging is idempotent and refuses two different results for one cell.
set -euo pipefail

BIN=${HIRE_BIN:-$(command -v hire-bench || echo target/release/hire-bench)}
PROFILE=${HIRE_PROFILE:-paper}
OUT=${HIRE_OUT:-results/$PROFILE}
CONFIGS=${HIRE_CONFIGS:-configs}

shopt -s nullglob
shards=("$OUT"/shards/*/)
if (( ${#shards[@]} == 0 )); then
  echo "merge.sh: no shard dirs under $OUT/shards/" >&2
  exit 2
fi
"$BIN" --profile "$PROFILE" --configs "$CONFIGS" --out "$OUT/merged" merge "${shards[@]}"
"$BIN" --profile "$PROFILE" --configs "$CONFIGS" --out "$OUT/merged" report
