#!/usr/bin/env python3
import json,sys,statistics as st
for f in sys.argv[1:]:
    d=json.load(open(f))
    eps=[e for e in d['episodes'] if e.get('split','seen')=='seen']
    n=len(eps); names=[s['name'] for s in eps[0]['stages']]
    cnt=[sum(e['stages'][i]['success'] for e in eps) for i in range(len(names))]
    ov=sum(1 for e in eps if e['metrics'].get('peak_force_n',0)>15)
    tl=[e['metrics'].get('connector.touch_lateral_mm') for e in eps if 'connector.touch_lateral_mm' in e['metrics']]
    tn=[e['metrics'].get('connector.touch_toward_nominal_mm') for e in eps if 'connector.touch_toward_nominal_mm' in e['metrics']]
    extra=''
    if tl: extra=f" touch lateral median {st.median(tl):.2f} mm (max {max(tl):.1f}), toward nominal median {st.median(tn):+.2f} mm"
    print(f"{f}: n={n} "+' '.join(f"{a}={b}" for a,b in zip(names,cnt))+f" overload={ov} wall={d.get('wall_time_s',0):.0f}s"+extra)
