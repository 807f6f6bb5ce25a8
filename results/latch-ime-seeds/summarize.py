#!/usr/bin/env python3
"""Per variant and IME seed: stage counts, Table II means over the rollouts that touched the
handle, overloads; then the mean ± sd over seeds. Run from this directory."""
import collections, glob, json, statistics as st

KEYS = [("latch.angular_rmse_deg", "ang. RMSE °"), ("latch.radial_rmse_mm", "rad. RMSE mm"),
        ("latch.normal_force_rmse_n", "F_n RMSE N"), ("latch.radial_force_p95_n", "F_r P95 N"),
        ("latch.contact_retention_pct", "retention %")]

def cell(path):
    r = json.load(open(path))
    cnt = collections.Counter()
    over = 0
    for e in r["episodes"]:
        for s in e["stages"]:
            cnt[s["name"]] += int(s["success"])
        if e["metrics"].get("peak_force_n", 0) > 15.0:
            over += 1
    vals = []
    for k, _ in KEYS:
        xs = [e["metrics"][k] for e in r["episodes"] if k in e["metrics"] and e["metrics"][k] == e["metrics"][k]]
        vals.append(sum(xs) / len(xs) if xs else float("nan"))
    return cnt, over, vals

print("| variant | IME seed | contact | end-stop | return | peak > 15 N | " + " | ".join(n for _, n in KEYS) + " |")
print("|---" * (6 + len(KEYS)) + "|")
for variant in sorted(glob.glob("*/")):
    rows = []
    for d in sorted(glob.glob(variant + "s*/")):
        for f in glob.glob(d + "*.json"):
            rows.append((d.rstrip("/").split("/")[-1], *cell(f)))
    for seed, cnt, over, vals in rows:
        print(f"| {variant.rstrip('/')} | {seed[1:]} | {cnt['contact']} | {cnt['end-stop']} | {cnt['return']} | {over} | "
              + " | ".join(f"{v:.2f}" for v in vals) + " |")
    if len(rows) > 1:
        m = lambda xs: f"{st.mean(xs):.2f} ± {st.stdev(xs):.2f}"
        cols = list(zip(*[r[3] for r in rows]))
        print(f"| **{variant.rstrip('/')}** | mean ± sd ({len(rows)}) | {m([r[1]['contact'] for r in rows])} | "
              f"{m([r[1]['end-stop'] for r in rows])} | {m([r[1]['return'] for r in rows])} | {m([r[2] for r in rows])} | "
              + " | ".join(m(c) for c in cols) + " |")
