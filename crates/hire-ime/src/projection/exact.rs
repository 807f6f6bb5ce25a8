//! Exact projections onto the blocks of one tick's feasible set.
//!
//! The Q-norm of the projection is isotropic inside each block that a constraint couples (δ⊥,
//! the force under a friction cone) and the constraints never couple two blocks, so the
//! projection splits into one Euclidean projection per block:
//! - ρ onto its interval, and each wrench axis outside the friction cone onto its box
//!   (`[-W_max,i, W_max,i]`, `{0}` where S_i = 0): a clamp;
//! - δ⊥ onto the ball of radius r_max: a radial shrink (a per-component clamp for the
//!   cartesian box);
//! - the force `(W_a, W_b, W_n)` onto the friction cone `‖(W_a, W_b)‖ ≤ μ W_n` intersected
//!   with its box: [`friction_box`], a 1-D search over the normal force with a closed-form
//!   disc ∩ rectangle step ([`disc_box`]).
//!
//! Every function returns a feasible point that is a raw point itself when that is feasible
//! (bit for bit), works in units normalized by the block's magnitude (so raw values of 1e12 N
//! and bounds of 1e-6 N are handled alike) and never panics.
//!
//! ```
//! use hire_ime::projection::friction_box;
//! // μ = 1, |W_a|, |W_b| ≤ 15 N, 0 ≤ W_n ≤ 15 N: a huge tangential pull is pulled back onto
//! // the disc of radius μ·W_n = 15 N at the top face, in its own direction.
//! let w = friction_box([-3.0e4, 4.0e4, 1.0], 1.0, [15.0, 15.0, 15.0]);
//! assert!((w[0] + 9.0).abs() < 1e-9 && (w[1] - 12.0).abs() < 1e-9 && w[2] == 15.0);
//! ```

use super::TickBounds;
use hire_core::{FrictionCone, ImeCommand, ManifoldConstraints};

/// The axes `(a, b, n)` of a friction cone when they are valid (distinct force axes 0..3).
pub(crate) fn friction_axes(f: &FrictionCone) -> Option<(usize, usize, usize)> {
    let [a, b] = f.tangential_axes;
    let n = f.normal_axis;
    (a < 3 && b < 3 && n < 3 && a != b && a != n && b != n).then_some((a, b, n))
}

/// μ as the projection uses it: a NaN or non-positive μ is 0 (no tangential force), an
/// infinite one the largest finite number.
pub(crate) fn effective_mu(mu: f64) -> f64 {
    if mu.is_nan() || mu <= 0.0 {
        0.0
    } else {
        mu.min(f64::MAX)
    }
}

/// Euclidean norm without overflow or underflow for any finite entries.
pub(crate) fn safe_norm<'a>(xs: impl Iterator<Item = &'a f64> + Clone) -> f64 {
    let m = xs.clone().fold(0.0f64, |m, x| m.max(x.abs()));
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    m * xs.map(|x| (x / m) * (x / m)).sum::<f64>().sqrt()
}

/// Projection of `p` onto `{q ∈ ℝ² : ‖q‖ ≤ r, |q_0| ≤ b_0, |q_1| ≤ b_1}` (`r, b_i ≥ 0`), and
/// the multiplier λ ≥ 0 of the disc constraint: the squared distance from `p` to the set,
/// as a function of `r`, has derivative `−λ` (`+∞` where the set is a single point in the
/// direction that matters).
///
/// Cases (the set is convex and symmetric in each axis, so the projection lies in `p`'s
/// quadrant): the rectangle's clamp when it is inside the disc; else the disc's radial shrink
/// when it is inside the rectangle; else a point where the circle meets an edge. `p` must be
/// finite; a NaN or negative `r` or `b_i` counts as 0.
pub fn disc_box(p: [f64; 2], r: f64, b: [f64; 2]) -> ([f64; 2], f64) {
    let nonneg = |x: f64| if x > 0.0 { x } else { 0.0 };
    let (r, b) = (nonneg(r), b.map(nonneg));
    let c = [p[0].clamp(-b[0], b[0]), p[1].clamp(-b[1], b[1])];
    if c[0].hypot(c[1]) <= r {
        return (c, 0.0);
    }
    // Here ‖p‖ ≥ ‖c‖ > r ≥ 0.
    let np = p[0].hypot(p[1]);
    let k = r / np;
    let d = [p[0] * k, p[1] * k];
    if d[0].abs() <= b[0] && d[1].abs() <= b[1] {
        return (d, 2.0 * (np - r));
    }
    let sign = |x: f64| if x < 0.0 { -1.0 } else { 1.0 };
    let mut best: Option<([f64; 2], f64, f64)> = None;
    for e in 0..2 {
        let o = 1 - e;
        if r < b[e] {
            continue;
        }
        // The circle meets the edge |q_e| = b_e at |q_o| = s.
        let s = ((r - b[e]) * (r + b[e])).sqrt();
        if s > b[o] {
            continue;
        }
        let mut q = [0.0; 2];
        q[e] = sign(p[e]) * b[e];
        q[o] = sign(p[o]) * s;
        let dist = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
        let lam = if s > 0.0 {
            (2.0 * r * (p[o].abs() - s) / s).max(0.0)
        } else if p[o] != 0.0 {
            f64::INFINITY
        } else {
            0.0
        };
        if best.is_none_or(|(_, bd, _)| dist < bd) {
            best = Some((q, dist, lam));
        }
    }
    match best {
        Some((q, _, lam)) => (q, lam),
        // Only by rounding at a corner that lies on the circle: the corner, shrunk into the
        // disc.
        None => {
            let nc = c[0].hypot(c[1]);
            let k = if nc > 0.0 { r / nc } else { 0.0 };
            ([c[0] * k, c[1] * k], 0.0)
        }
    }
}

/// Whether `w = (W_a, W_b, W_n)` lies in the friction cone of slope `mu` and the box `bound`.
fn friction_feasible(w: [f64; 3], mu: f64, bound: [f64; 3]) -> bool {
    (0..3).all(|i| w[i].abs() <= bound[i]) && w[2] >= 0.0 && w[0].hypot(w[1]) <= mu * w[2]
}

/// Euclidean projection of the force `p = (W_a, W_b, W_n)` onto the friction cone
/// `‖(W_a, W_b)‖ ≤ μ W_n` intersected with the box `|W_i| ≤ bound_i`.
///
/// The squared distance to the set at a fixed normal force `n` is
/// `h(n) = (n − p_n)² + dist²((p_a, p_b), disc(μ n) ∩ rectangle)`, a strongly convex function
/// of `n ∈ [0, bound_n]` whose derivative `2(n − p_n) − μ λ(μ n)` comes with the disc step
/// ([`disc_box`]); its root is found by bisection after the closed-form cases (the box clamp
/// inside the cone, the cone projection inside the box, the top or bottom face). A feasible
/// `p` is returned unchanged; non-finite input gives zero force.
pub fn friction_box(p: [f64; 3], mu: f64, bound: [f64; 3]) -> [f64; 3] {
    let mu = effective_mu(mu);
    let bound = bound.map(|b| if b.is_finite() && b > 0.0 { b } else { 0.0 });
    if friction_feasible(p, mu, bound) {
        return p;
    }
    if !p.iter().all(|x| x.is_finite()) {
        return [0.0; 3];
    }
    let k = p
        .iter()
        .chain(&bound)
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(f64::MIN_POSITIVE);
    let q = p.map(|x| x / k);
    let bb = bound.map(|x| x / k);
    let out = friction_box_normalized(q, mu, bb);
    let mut w = out.map(|x| x * k);
    // Undo the rounding of the rescaling exactly.
    for i in 0..3 {
        w[i] = w[i].clamp(-bound[i], bound[i]);
    }
    w[2] = w[2].max(0.0);
    let wt = w[0].hypot(w[1]);
    let cap = mu * w[2];
    if wt > cap {
        let s = if wt > 0.0 { cap / wt } else { 0.0 };
        w[0] *= s;
        w[1] *= s;
        // Rounding may leave the tangential force an ulp outside: step inward until the
        // output passes the feasibility test itself (so projecting it again is the identity).
        for _ in 0..8 {
            if w[0].hypot(w[1]) <= cap {
                break;
            }
            w[0] *= 1.0 - f64::EPSILON;
            w[1] *= 1.0 - f64::EPSILON;
        }
    }
    w
}

/// [`friction_box`] on normalized data (every entry of `q` and `b` at most 1 in magnitude).
fn friction_box_normalized(q: [f64; 3], mu: f64, b: [f64; 3]) -> [f64; 3] {
    let (bn, bt) = (b[2], [b[0], b[1]]);
    if mu == 0.0 || bn == 0.0 {
        return [0.0, 0.0, q[2].clamp(0.0, bn)];
    }
    // 1. The box clamp, if it lies in the cone.
    let c = [
        q[0].clamp(-bt[0], bt[0]),
        q[1].clamp(-bt[1], bt[1]),
        q[2].clamp(0.0, bn),
    ];
    if c[0].hypot(c[1]) <= mu * c[2] {
        return c;
    }
    // 2. The cone projection, if it lies in the box.
    let s = q[0].hypot(q[1]);
    let n_cone = (q[2] + mu * s) / (1.0 + mu * mu);
    if n_cone <= 0.0 {
        // The polar cone: the apex is the projection onto the cone, and it is in the box.
        return [0.0; 3];
    }
    if s > 0.0 {
        let k = mu * n_cone / s;
        let t = [q[0] * k, q[1] * k];
        if n_cone <= bn && t[0].abs() <= bt[0] && t[1].abs() <= bt[1] {
            return [t[0], t[1], n_cone];
        }
    }
    // 3. The 1-D search over the normal force.
    let pt = [q[0], q[1]];
    let slope = |n: f64| 2.0 * (n - q[2]) - mu * disc_box(pt, mu * n, bt).1;
    let n = if slope(bn) <= 0.0 {
        bn
    } else if slope(0.0) >= 0.0 {
        0.0
    } else {
        let (mut lo, mut hi) = (0.0f64, bn);
        for _ in 0..1100 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if slope(mid) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    };
    let (t, _) = disc_box(pt, mu * n, bt);
    [t[0], t[1], n]
}

/// The exact projection of a sanitized command `x` onto the constraints of one tick: ρ
/// clamped into its interval, δ⊥ shrunk radially into the ball (clamped per component into the
/// box when `boxed`), each wrench axis clamped into its bound, the force under a friction cone
/// projected by [`friction_box`]. `x.s` is kept; a point already feasible comes back
/// unchanged. With invalid friction axes (a custom manifold naming a moment axis or one axis
/// twice) the force is set to zero.
pub fn exact_projection(
    x: &ImeCommand,
    b: &TickBounds,
    c: &ManifoldConstraints,
    boxed: bool,
) -> ImeCommand {
    let mut y = x.clone();
    // `max`/`min` rather than `clamp`: no panic whatever the bounds.
    y.rho = x.rho.max(b.rho_lo).min(b.rho_hi);
    let r = b.r_max;
    if boxed {
        for d in y.delta_perp.iter_mut() {
            *d = if d.is_nan() { 0.0 } else { d.max(-r).min(r) };
        }
    } else {
        let n = safe_norm(x.delta_perp.iter());
        if n.is_nan() || n > r {
            if n.is_finite() && n > 0.0 {
                // Scale by the largest entry first so the shrink never overflows.
                let m = x.delta_perp.iter().fold(0.0f64, |m, d| m.max(d.abs()));
                let k = r / (n / m);
                for (d, &v) in y.delta_perp.iter_mut().zip(x.delta_perp.iter()) {
                    *d = (v / m) * k;
                }
                // Rounding may leave the norm an ulp above r.
                for _ in 0..8 {
                    if safe_norm(y.delta_perp.iter()) <= r {
                        break;
                    }
                    y.delta_perp *= 1.0 - f64::EPSILON;
                }
            } else {
                y.delta_perp.fill(0.0);
            }
        }
    }
    for i in 0..6 {
        let wm = b.w_max[i];
        y.w_ref[i] = if x.w_ref[i].is_nan() {
            0.0
        } else {
            x.w_ref[i].max(-wm).min(wm)
        };
    }
    if let Some(f) = &c.friction {
        match friction_axes(f) {
            Some((a, t, n)) => {
                let w = friction_box(
                    [x.w_ref[a], x.w_ref[t], x.w_ref[n]],
                    f.mu,
                    [b.w_max[a], b.w_max[t], b.w_max[n]],
                );
                y.w_ref[a] = w[0];
                y.w_ref[t] = w[1];
                y.w_ref[n] = w[2];
            }
            None => {
                for i in 0..3 {
                    y.w_ref[i] = 0.0;
                }
            }
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cone(a: usize, b: usize, n: usize) -> FrictionCone {
        FrictionCone {
            mu: 0.5,
            normal_axis: n,
            tangential_axes: [a, b],
        }
    }

    #[test]
    fn friction_axes_are_three_distinct_force_axes() {
        assert_eq!(friction_axes(&cone(0, 1, 2)), Some((0, 1, 2)));
        assert_eq!(friction_axes(&cone(2, 0, 1)), Some((2, 0, 1)));
        // Each axis alone at 3 (a moment axis), and each pair equal.
        for (a, b, n) in [
            (3, 1, 2),
            (0, 3, 2),
            (0, 1, 3),
            (0, 0, 2),
            (0, 1, 0),
            (0, 1, 1),
        ] {
            assert_eq!(friction_axes(&cone(a, b, n)), None, "({a}, {b}, {n})");
        }
    }

    #[test]
    fn effective_mu_maps_nan_and_non_positive_to_zero_and_caps_infinity() {
        assert_eq!(effective_mu(f64::NAN), 0.0);
        assert_eq!(effective_mu(-0.5), 0.0);
        assert_eq!(effective_mu(0.0), 0.0);
        assert_eq!(effective_mu(0.7), 0.7);
        assert_eq!(effective_mu(f64::INFINITY), f64::MAX);
    }
}
