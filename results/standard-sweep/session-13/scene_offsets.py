#!/usr/bin/env python3
"""Connector cells: the held-out scenes each completed or failed, by the socket's distance from
its nominal position (mm). The sockets: `cargo run --release -p hire-sim --example latch_truth
-- 1000000 40 connector` (connector-sockets-1000000-1000039.txt). Usage: scene_offsets.py CELL.json..."""
import json, math, os, re, sys
sock={}
for line in open(os.path.join(os.path.dirname(os.path.abspath(__file__)), 'connector-sockets-1000000-1000039.txt')):
    m=re.match(r'(\d+) socket=\(([-\d.]+),([-\d.]+)\)',line)
    if m: sock[int(m.group(1))]=math.hypot(float(m.group(2)),float(m.group(3)))*1e3
for f in sys.argv[1:]:
    d=json.load(open(f))
    ok=[];bad=[]
    for e in d['episodes']:
        if e.get('split','seen')!='seen': continue
        (ok if e['stages'][-1]['success'] else bad).append(round(sock.get(e['seed'],float('nan')),1))
    print(f.split('/')[-2]+'/'+f.split('/')[-1], 'ok r(mm):', sorted(ok), ' FAIL r(mm):', sorted(bad))
