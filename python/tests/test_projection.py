"""The IME's projection from Python: on random commands, the Rust result is feasible for the
documented constraints (docs/architecture.md#projection, computed here independently) and no
feasible command is closer (a brute-force search); manifolds' chart and embed invert."""

import numpy as np
import pytest

import hire

ENTRY = [0.40, 0.02, 0.10, 1.0, 0.0, 0.0, 0.0]  # tool z pointing down
MANIFOLDS = {
    "surface": {},
    "insertion": {},
    "rotation": {"pivot_offset": [-0.03, -0.012, 0.0], "rho_max": 2.2},
    "cartesian": {},
}
LIMITS = {"max_rho_rate": 0.6}
DT = 0.02
TOL = 1e-7


def bounds(c, limits, prev, s, boxed):
    rate = min(c["max_rho_rate"], limits["max_rho_rate"])
    p = min(max(prev["rho"], c["rho_min"]), c["rho_max"])
    lo, hi = max(p - rate * DT, c["rho_min"]), min(p + rate * DT, c["rho_max"])
    if c["monotone"]:
        lo = max(lo, p)
    # δ⊥ is a correction bounded by both; on the box (cartesian) chart it is a displacement
    # from the entry pose, bounded by the chart's own box only.
    r = c["max_delta_perp"] if boxed else min(c["max_delta_perp"], limits["max_delta_perp"])
    wmax = np.where(s, limits["max_wrench"], 0.0)
    return lo, hi, r, wmax


def feasible(x, b, c, boxed):
    lo, hi, r, wmax = b
    ok = lo - TOL <= x["rho"] <= hi + TOL
    d = np.asarray(x["delta_perp"])
    ok &= bool(np.all(np.abs(d) <= r + TOL)) if boxed else np.linalg.norm(d) <= r + TOL
    w = np.asarray(x["w_ref"])
    ok &= bool(np.all(np.abs(w) <= wmax + TOL))
    f = c["friction"]
    if f is not None:
        n, (a, t) = f["normal_axis"], f["tangential_axes"]
        ok &= w[n] >= -TOL and np.hypot(w[a], w[t]) <= f["mu"] * w[n] + TOL
    return bool(ok)


def random_command(rng, c, dim):
    return {
        "rho": float(rng.uniform(c["rho_min"] - 0.05, c["rho_max"] + 0.05)),
        "delta_perp": rng.normal(0.0, 0.006, dim),
        "w_ref": np.concatenate([rng.normal(0, 12, 3), rng.normal(0, 1.2, 3)]),
        "s": rng.random(6) < 0.5,
    }


def candidates(rng, out, b, c, boxed, n=400):
    """Feasible commands near the projection and across the set, for the brute-force check."""
    lo, hi, r, wmax = b
    dim = len(out["delta_perp"])
    for k in range(n):
        scale = 10.0 ** rng.uniform(-6, 0)
        d = np.asarray(out["delta_perp"]) + rng.normal(0, scale * max(r, 1e-9), dim)
        if boxed:
            d = np.clip(d, -r, r)
        elif np.linalg.norm(d) > r:
            d *= r / np.linalg.norm(d)
        w = np.asarray(out["w_ref"]) + rng.normal(0, scale, 6) * np.maximum(wmax, 1e-12)
        w = np.clip(w, -wmax, wmax)
        f = c["friction"]
        if f is not None:
            nn, (a, t) = f["normal_axis"], f["tangential_axes"]
            w[nn] = max(w[nn], 0.0)
            cap = f["mu"] * w[nn]
            ht = np.hypot(w[a], w[t])
            if ht > cap:
                w[a], w[t] = w[a] * cap / ht, w[t] * cap / ht
        rho = float(np.clip(out["rho"] + rng.normal(0, scale), lo, hi))
        yield {"rho": rho, "delta_perp": d, "w_ref": w}


def dist2(x, y, block):
    return float(np.sum((np.asarray(x[block]) - np.asarray(y[block])) ** 2))


@pytest.mark.parametrize("name", list(MANIFOLDS))
def test_projection_is_feasible_and_closest_on_random_commands(name):
    rng = np.random.default_rng(20261217)
    m = hire.Manifold(name, ENTRY, MANIFOLDS[name])
    c = m.constraints()
    limits = {**hire.make("latch", images=False).limits, **LIMITS}
    boxed = m.projection == "box"
    assert boxed == (name == "cartesian")
    dim = m.transverse_dim
    for trial in range(60):
        prev = m.chart_command(m.embed(float(rng.uniform(c["rho_min"], c["rho_max"])),
                                       rng.normal(0, 0.001, dim)))
        raw = random_command(rng, c, dim)
        out = hire.project(raw, m, LIMITS, prev, DT)
        assert not out["fell_back"], (name, trial, raw)
        assert out["s"] == [bool(v) for v in raw["s"]]
        b = bounds(c, limits, prev, raw["s"], boxed)
        assert feasible(out, b, c, boxed), (name, trial, raw, out)
        # Each block is projected on its own set: no feasible candidate is closer, block by block.
        for cand in candidates(rng, out, b, c, boxed, n=150):
            assert feasible(cand, b, c, boxed)
            for block in ("rho", "delta_perp", "w_ref"):
                assert dist2(out, raw, block) <= dist2(cand, raw, block) + 1e-9, (name, block)
        # A feasible command comes back unchanged; projecting twice changes nothing.
        again = hire.project({k: out[k] for k in ("rho", "delta_perp", "w_ref", "s")}, m,
                             LIMITS, prev, DT)
        for block in ("rho", "delta_perp", "w_ref"):
            np.testing.assert_allclose(again[block], out[block], atol=1e-9)


@pytest.mark.parametrize("name", list(MANIFOLDS))
def test_chart_inverts_embed(name):
    rng = np.random.default_rng(7)
    m = hire.Manifold(name, ENTRY, MANIFOLDS[name])
    c = m.constraints()
    for _ in range(50):
        rho = float(rng.uniform(c["rho_min"], c["rho_max"]))
        d = rng.uniform(-1, 1, m.transverse_dim) * c["max_delta_perp"] * 0.5
        pose = m.embed(rho, d)
        assert abs(np.linalg.norm(pose[3:]) - 1.0) < 1e-9
        r2, d2 = m.chart(pose)
        assert abs(r2 - rho) < 1e-9 and np.allclose(d2, d, atol=1e-9)
        frame = np.asarray(m.task_frame(rho))
        assert frame.shape == (7,) and np.all(np.isfinite(frame))


def test_manifold_and_projection_errors_carry_the_rust_message():
    with pytest.raises(hire.HireError, match="pivot_offset"):
        hire.Manifold("rotation", ENTRY)
    with pytest.raises(hire.HireError, match="mu"):
        hire.Manifold("surface", ENTRY, {"mu": -1.0})
    with pytest.raises(hire.HireError, match="entry_pose"):
        hire.Manifold("surface", [0.0, 0.0, 0.0])
    m = hire.Manifold("insertion", ENTRY)
    with pytest.raises(hire.HireError, match="transverse"):
        m.embed(0.0, [0.0])
    cmd = {"rho": 0.0, "delta_perp": [0.0, 0.0], "w_ref": np.zeros(6), "s": [0] * 6}
    with pytest.raises(hire.HireError, match="max_wrenh"):
        hire.project(cmd, m, {"max_wrenh": [1] * 6})
    with pytest.raises(hire.HireError, match="missing key `s`"):
        hire.project({k: v for k, v in cmd.items() if k != "s"}, m)


def test_monotone_rho_falls_back_to_the_measured_pose_never_below():
    m = hire.Manifold("rotation", ENTRY, MANIFOLDS["rotation"])
    held, lead = 1.0, 0.08
    measured = m.embed(held, [0.0])
    prev = {"rho": held + lead, "delta_perp": [0.0], "w_ref": np.zeros(6), "s": [0] * 6}
    ask = dict(prev, rho=held - 0.5)  # behind the handle
    # Without a measurement the monotone bound keeps the lead.
    assert abs(hire.project(ask, m, LIMITS, prev)["rho"] - (held + lead)) < 1e-9
    # With it the target comes back by one rate step, and never goes behind the handle.
    out = hire.project(ask, m, LIMITS, prev, measured=measured)
    assert abs(out["rho"] - (held + lead - LIMITS["max_rho_rate"] * DT)) < 1e-6
    near = dict(prev, rho=held + 0.005)
    out = hire.project(ask, m, LIMITS, near, measured=measured)
    assert abs(out["rho"] - held) < 1e-6
