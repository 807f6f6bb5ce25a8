#!/usr/bin/env bash
# Run the Rust ISR benchmark and the PyTorch eager reference back to back on this machine,
# twice, interleaved (the machine is shared, so each number is the better of two runs).
# Usage: bench/reference/compare.sh [python]   (python defaults to /tmp/venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${1:-/tmp/venv/bin/python}
BIN=target/release/examples/isr_perf
[ -x "$BIN" ] || cargo build --release -p hire-isr --example isr_perf
# glibc: keep freed memory instead of returning it to the kernel (page clearing was 25 % of
# a training step); PyTorch gets the same setting.
export GLIBC_TUNABLES=glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=17179869184:glibc.malloc.top_pad=268435456
for round in 1 2; do
  echo "--- round $round"
  "$BIN" 300 20 2
  "$PY" bench/reference/isr_reference.py 1 2 300
  "$PY" bench/reference/isr_reference.py 1 1 20
done
