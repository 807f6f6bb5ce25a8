#!/usr/bin/env bash
# Speed of hire (candle) against PyTorch eager on this machine, both sides interleaved in one
# run (the machine may be shared: each number is the best median of the rounds), at the same
# thread counts: the default-size ISR train step (batch 32) at 1 and 2 threads, the ISR decision
# (batch 1, 1 thread), and the default-size IME train step (batch 32) at 1 and 2 threads.
# Prints the raw medians of every run, then the ratios hire / PyTorch (< 1: hire is faster).
# Usage: bench/reference/compare.sh [python] [rounds]   (python defaults to /tmp/venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${1:-/tmp/venv/bin/python}
ROUNDS=${2:-2}
ISR=target/release/examples/isr_perf
IME=target/release/examples/ime_train_perf
[ -x "$ISR" ] || cargo build --release -p hire-isr --example isr_perf
[ -x "$IME" ] || cargo build --release -p hire-ime --example ime_train_perf
# glibc: keep freed memory instead of returning it to the kernel (page clearing was 25 % of
# a training step); PyTorch gets the same setting.
export GLIBC_TUNABLES=glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=17179869184:glibc.malloc.top_pad=268435456
LOG=$(mktemp)
trap 'rm -f "$LOG"' EXIT
echo "machine: $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg)"
for round in $(seq "$ROUNDS"); do
  echo "--- round $round"
  {
    "$ISR" 300 20 1
    "$PY" bench/reference/isr_reference.py 1 1 300
    "$ISR" 0 20 2
    "$PY" bench/reference/isr_reference.py 1 2 0
    "$IME" 1 40
    "$PY" bench/reference/ime_reference.py 1 40
    "$IME" 2 40
    "$PY" bench/reference/ime_reference.py 2 40
  } 2>&1 | tee -a "$LOG"
done
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
if awk -v n="$(nproc)" '{exit !($1 > n)}' /proc/loadavg; then
  echo "warning: the machine was busier than its $(nproc) cores: the 2-thread numbers (PyTorch's"
  echo "OpenMP threads spin under oversubscription) are not comparable; rerun on an idle machine."
fi
"$PY" - "$LOG" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
def best(pattern):
    v = [float(x) for x in re.findall(pattern, text)]
    return min(v) if v else float("nan")
rows = [
    ("ISR train step, batch 32, 1 thread", r"(?m)^train step \(batch 32, 1 threads.*?median ([\d.]+) ms", r"torch train step B=32 threads=1: median=([\d.]+)ms"),
    ("ISR train step, batch 32, 2 threads", r"(?m)^train step \(batch 32, 2 threads.*?median ([\d.]+) ms", r"torch train step B=32 threads=2: median=([\d.]+)ms"),
    ("ISR decision, batch 1, 1 thread", r"decision latency \(1 thread.*?p50 ([\d.]+) ms", r"torch decision B=1 threads=1: median=([\d.]+)ms"),
    ("IME train step, batch 32, 1 thread", r"ime train step \(batch 32, 1 threads.*?median ([\d.]+) ms", r"torch ime train step B=32 threads=1: median=([\d.]+)ms"),
    ("IME train step, batch 32, 2 threads", r"ime train step \(batch 32, 2 threads.*?median ([\d.]+) ms", r"torch ime train step B=32 threads=2: median=([\d.]+)ms"),
]
print("\n%-38s %12s %12s %8s" % ("best median of the rounds", "hire ms", "PyTorch ms", "ratio"))
for name, h, t in rows:
    a, b = best(h), best(t)
    print("%-38s %12.2f %12.2f %7.2fx" % (name, a, b, a / b))
PY
