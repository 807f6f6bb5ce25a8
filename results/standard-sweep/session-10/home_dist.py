#!/usr/bin/env python3
"""home_dist.py TRACE [release_t]: the TCP's distance from home (its start pose) after the release."""
import re, sys
pts = []
for l in open(sys.argv[1]):
    m = re.match(r't=([\d.]+) p=\(([-\d.]+),([-\d.]+),([-\d.]+)\)', l)
    if m:
        pts.append(tuple(float(x) for x in m.groups()))
home = pts[0][1:]
t0 = float(sys.argv[2]) if len(sys.argv) > 2 else 0
best = min((sum((a - b) ** 2 for a, b in zip(p[1:], home)) ** 0.5, p[0]) for p in pts if p[0] > t0)
print(f"home {tuple(round(h,4) for h in home)}; closest after {t0} s: {best[0]*1000:.1f} mm at {best[1]:.2f} s; end {tuple(round(x,4) for x in pts[-1][1:])}")
for t in range(int(t0) + 1, int(pts[-1][0]) + 1):
    p = min(pts, key=lambda q: abs(q[0] - t))
    print(f"  t={t} p=({p[1]:.3f},{p[2]:.3f},{p[3]:.3f}) d_home={1000*sum((a-b)**2 for a,b in zip(p[1:],home))**0.5:.0f} mm")
