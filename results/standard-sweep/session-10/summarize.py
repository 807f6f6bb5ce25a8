#!/usr/bin/env python3
"""summarize.py EPISODES.txt: stage counts, overloads, and for end-stop rollouts whether the
executor released (its last interval ended before the episode did)."""
import json, re, sys
rows = [l for l in open(sys.argv[1]) if 'episode record:' in l]
n = len(rows); c = e = r = o = rel = 0; detail = []
for l in rows:
    path = re.search(r'episode record: (\S+)', l).group(1)
    rec = json.load(open(path))
    st = {s['name']: s['success'] for s in rec['stages']}
    pk = rec['metrics'].get('peak_force_n', 0)
    c += st.get('contact', False); e += st.get('end-stop', False); r += st.get('return', False)
    o += pk > 15
    iv = rec['telemetry']['intervals']
    released = bool(iv) and iv[-1].get('end') is not None
    if st.get('end-stop'):
        rel += released
    detail.append(f"{rec['seed']}: {'C' if st.get('contact') else '-'}{'E' if st.get('end-stop') else '-'}{'R' if st.get('return') else '-'} peak {pk:.1f} N, intervals "
                  + ", ".join(f"{i['start']/1e6:.2f}-{(i['end'] or 0)/1e6:.2f}" for i in iv))
print(f"{n} rollouts: contact {c}, end-stop {e} (released {rel}), return {r}, overload {o}")
if '-v' in sys.argv:
    print("\n".join(detail))
