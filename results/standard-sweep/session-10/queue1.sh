#!/bin/bash
D=/work/runs/mono-w64/work; R=$D/dagger/hire__latch__s0/n10-s1000-b0; DM=$D/demos/latch/s0-n150
export CANDLE_NUM_THREADS=1 IME_RETRAIN_CONFIGS=/work/main/results/standard-sweep/configs-w64-s9
cd /work/runs/probe-s10
/work/bin/ime_retrain latch $R/round-3 inc 9100 $DM > inc-0.log 2>&1
/work/bin/ime_retrain latch $R/round-3 inc 10500 $DM $R/labels-1 > inc-1.log 2>&1
/work/bin/ime_retrain latch $R/round-3 inc 11900 $DM $R/labels-1 $R/labels-2 > inc-2.log 2>&1
/work/bin/ime_retrain latch $R/round-3 inc 13300 $DM $R/labels-1 $R/labels-2 $R/labels-3 > inc-3.log 2>&1
/work/runs/eval_episodes.sh /work/bin/hire-bench-bb4b986 $IME_RETRAIN_CONFIGS /work/runs/probe-s10/inc latch ep-inc.txt 1000000 20
for s in 1 2; do
IME_RETRAIN_SEED=$s /work/bin/ime_retrain latch $R/round-3 ctl-12000-s$s 12000 $DM $R/labels-1 $R/labels-2 $R/labels-3 > ctl-12000-s$s.log 2>&1
/work/runs/eval_episodes.sh /work/bin/hire-bench-bb4b986 $IME_RETRAIN_CONFIGS /work/runs/probe-s10/ctl-12000-s$s latch ep-ctl-12000-s$s.txt 1000000 20
done
echo queue1 done
