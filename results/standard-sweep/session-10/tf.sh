#!/bin/bash
# usage: tf.sh CHECKPOINT LABELDIR N [ABLATION]  -> teacher-forced fit on the unload/lift labels (target S_n = motion)
cd /tmp/cfgrun
IME_OFFLINE_TICKS=1 CANDLE_NUM_THREADS=1 /work/bin/ime_offline hire latch $1 $2 ${4:-none} $3 2>&1 | awk '
/^  t\+/ { split($3,w,"/"); split($7,s,"/"); if (s[2]==0) {n0++; wp0+=w[1]; if (s[1]==1) f0++} else {n1++; e1+=(w[1]-w[2])^2} }
END { printf "unload/lift ticks %d: mean pred W_n %.2f N, pred force-axis %.0f%% | pressing ticks %d: W_n RMSE %.2f N\n", n0, wp0/n0, 100*f0/n0, n1, sqrt(e1/n1) }'
