#!/usr/bin/env python3
"""conn-summary.py EPISODES.txt...: per connector rollout its stage string (contact, acquisition,
insertion, extraction-return; 1 = done) and peak force, from the records the lines name."""
import json, re, sys
for f in sys.argv[1:]:
    print("==", f)
    for l in open(f):
        m = re.search(r'episode record: (\S+)', l)
        if m:
            r = json.load(open(m.group(1)))
            print(r['seed'], ''.join('1' if s['success'] else '0' for s in r['stages']),
                  f"peak {r['metrics'].get('peak_force_n', 0):.1f} N", f"{r['duration_s']:.1f} s")
