#!/bin/bash
# The script that made these runs, as run (its paths are the machine's it ran on).
# usage: run.sh <name> <seed> <window> <ablations> [extra executor line]
# IME-only retrains over the ISR checkpoints of ../latch-gap10-cce (copied from its run dir,
# /work/runs/gap10-rs); configs/ copied with `ime_seed = <seed>` (and the extra line) added
# to [policy.executor] and release_window_s set to <window>. Note: `hire-bench matrix` always
# runs the base `hire` cell beside the named ablations, so name `none` to give it the ISR.
set -e
name=$1; seed=$2; win=$3; abl=$4
out=/work/runs/sw-$name-s$seed
cfg=/tmp/cfgs/$name-s$seed
rm -rf $cfg; mkdir -p /tmp/cfgs; cp -r /work/main/configs $cfg
python3 - "$cfg/hire.toml" "$seed" "$win" "${5:-}" <<'PY'
import sys
p,seed,win,extra=sys.argv[1:]
s=open(p).read()
s=s.replace('type = "ime"\n', f'type = "ime"\nime_seed = {seed}\n{extra}\n',1)
s=s.replace('release_window_s = 0.2', f'release_window_s = {win}',1)
open(p,'w').write(s)
PY
mkdir -p $out/work/checkpoints $out/work/demos
for a in $(echo $abl | tr , ' '); do
  if [ "$a" = none ]; then c=hire__latch__s0; src=hire__latch__s0; else c="hire+${a}__latch__s0"; src=hire__latch__s0; [ "$a" = no-manifold ] && src="$c"; fi
  mkdir -p "$out/work/checkpoints/$c"; cp -r "/work/runs/gap10-rs/work/checkpoints/$src/isr" "$out/work/checkpoints/$c/"
done
ln -sfn /work/runs/gap10/work/demos/latch $out/work/demos/latch
cp /work/runs/gap10-rs/profile.toml $out/
cd /work/main && nice -n 10 ./target/release/hire-bench matrix --profile $out/profile.toml --configs $cfg --methods hire --tasks latch --ablations $abl --jobs 2 --out $out --no-progress > $out.log 2>&1
python3 /work/notes/summ.py $out/cells/*.json | grep -v "^   " | sed "s|^|$name s$seed: |"
