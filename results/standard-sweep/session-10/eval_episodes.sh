#!/usr/bin/env bash
# usage: eval_episodes.sh BIN CONFIGS CHECKPOINT TASK OUT FIRST N [PROFILE]
bin=$1; cfg=$2; ck=$3; task=$4; out=$5; first=$6; n=$7; prof=${8:-/work/main/results/standard-sweep/profile-dagger3.toml}
mkdir -p $(dirname $out)
: > $out
for ((s=first; s<first+n; s++)); do
  CANDLE_NUM_THREADS=1 nice -n 1 $bin episode --backend sim:$task --profile $prof --configs $cfg --checkpoint $ck --seed $s --out /tmp/evalout-$$ --no-progress 2>&1 | grep -v "^\s*$" | tr "\n" " " >> $out; echo >> $out
done
echo done >> $out
