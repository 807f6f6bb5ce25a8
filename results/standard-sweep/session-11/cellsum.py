#!/usr/bin/env python3
"""Stage counts of matrix cell JSONs: cellsum.py CELL.json..."""
import json, sys
from collections import Counter
for f in sys.argv[1:]:
    d = json.load(open(f))
    c = Counter(); order = []
    ov = 0
    eps = [e for e in d['episodes'] if e.get('split', 'seen') == 'seen']
    for e in eps:
        for s in e['stages']:
            if s['name'] not in order: order.append(s['name'])
            c[s['name']] += bool(s['success'])
        if e['metrics'].get('peak_force_n', 0) > 15: ov += 1
    un = [e for e in d['episodes'] if e.get('split') == 'unseen']
    extra = ''
    if un:
        cu = Counter()
        for e in un:
            for s in e['stages']: cu[s['name']] += bool(s['success'])
        extra = ' unseen: ' + ', '.join(f"{k} {cu[k]}/{len(un)}" for k in order)
    p = d['provenance']
    print(f"{f}: " + ', '.join(f"{k} {c[k]}" for k in order) + f" of {len(eps)}; overload {ov}; wall {d['wall_time_s']:.0f} s; overlay {p.get('sim_overlay',{}) and p['sim_overlay'].get('name')}{extra}")
