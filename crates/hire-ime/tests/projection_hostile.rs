//! The projection is the true projection for every input (issue 22): property tests over
//! hostile inputs against an independent reference, the two regression cases of the issue,
//! and (ignored) the measurement over ≥ 2 000 random hostile cases.
//!
//! # The reference
//! Written here, independently of `hire_ime::projection`: it shares only the problem's
//! definition (`sanitize` and `TickBounds`, which say what the raw point and the bounds of a
//! tick are), never the projection code.
//! - ρ, every wrench axis outside the friction cone: a clamp; δ⊥: a radial shrink (a clamp per
//!   component for the cartesian box).
//! - The force under the friction cone: a golden-section search (derivative-free) over the
//!   normal force `n` of `‖y(n)‖² − 2 p·y(n)` (the squared distance minus the constant ‖p‖²,
//!   so huge raw values keep their resolution), where `y(n)` is the projection of the
//!   tangential force onto disc(μ n) ∩ rectangle found by *angles*: the rectangle's clamp if
//!   inside the disc, else the feasible angle on the circle nearest to the raw direction. The
//!   library instead bisects on a derivative built from KKT multipliers, with a Cartesian
//!   candidate enumeration for the disc step.
//! - A brute-force grid checks the disc step, and every friction case is checked against
//!   random feasible points by the projection's variational inequality.
//!
//! # "Relative"
//! Errors are measured relative to each block's scale, the larger of its bound and its raw
//! magnitude: a raw value of 1e12 N is itself known only to its ulp (1.2e-4 N), and the
//! projection is 1-Lipschitz, so no method can do better than that scale allows. Feasibility
//! is checked relative to each bound (`|W_i| ≤ B_i (1 + 1e-9)`, …).

mod common;

use common::{socket_below, start, table};
use hire_core::{ImeCommand, InteractionManifold, Limits, ManifoldConstraints, Projector};
use hire_ime::manifolds::*;
use hire_ime::projection::{
    disc_box, friction_box, sanitize, BoxProjector, QpConfig, QpProjector, TickBounds,
};
use nalgebra::{DVector, Vector6};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

// ---------------------------------------------------------------------------------------------
// The independent reference.

/// Projection onto disc(r) ∩ [−b0, b0] × [−b1, b1] by angles.
fn ref_disc_rect(p: [f64; 2], r: f64, b: [f64; 2]) -> [f64; 2] {
    let c = [p[0].max(-b[0]).min(b[0]), p[1].max(-b[1]).min(b[1])];
    if (c[0] * c[0] + c[1] * c[1]).sqrt() <= r {
        return c;
    }
    // The disc constraint is active: the answer is the feasible point of the circle whose
    // angle is nearest to p's. Feasible angles form arcs whose ends are where the circle
    // crosses an edge.
    let th_p = p[1].atan2(p[0]);
    let ok = |th: f64| {
        let (s, co) = th.sin_cos();
        (r * co).abs() <= b[0] + 1e-12 * r && (r * s).abs() <= b[1] + 1e-12 * r
    };
    let mut cands = vec![th_p];
    if b[0] < r {
        let a = (b[0] / r).acos();
        cands.extend([a, -a, PI - a, a - PI]);
    }
    if b[1] < r {
        let a = (b[1] / r).asin();
        cands.extend([a, -a, PI - a, a - PI]);
    }
    let wrap = |d: f64| {
        let d = d.rem_euclid(2.0 * PI);
        d.min(2.0 * PI - d)
    };
    let th = cands
        .into_iter()
        .filter(|&t| ok(t))
        .min_by(|x, y| wrap(x - th_p).total_cmp(&wrap(y - th_p)))
        .expect("a non-empty feasible arc");
    let q = [r * th.cos(), r * th.sin()];
    [q[0].max(-b[0]).min(b[0]), q[1].max(-b[1]).min(b[1])]
}

/// Projection of the force `(a, t, n)` onto the friction cone of slope μ ∩ the box `b`.
fn ref_friction(p: [f64; 3], mu: f64, b: [f64; 3]) -> [f64; 3] {
    let feasible = (0..3).all(|i| p[i].abs() <= b[i])
        && p[2] >= 0.0
        && (p[0] * p[0] + p[1] * p[1]).sqrt() <= mu * p[2];
    if feasible {
        return p;
    }
    let k = p.iter().chain(&b).fold(0.0f64, |m, x| m.max(x.abs()));
    if k == 0.0 {
        return [0.0; 3];
    }
    let q = p.map(|x| x / k);
    let bb = b.map(|x| x / k);
    let y = |n: f64| {
        let t = ref_disc_rect([q[0], q[1]], mu * n, [bb[0], bb[1]]);
        [t[0], t[1], n]
    };
    let g = |n: f64| {
        let v = y(n);
        (0..3).map(|i| v[i] * v[i] - 2.0 * q[i] * v[i]).sum::<f64>()
    };
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (0.0, bb[2]);
    let mut x1 = hi - phi * (hi - lo);
    let mut x2 = lo + phi * (hi - lo);
    let (mut g1, mut g2) = (g(x1), g(x2));
    for _ in 0..300 {
        if g1 <= g2 {
            hi = x2;
            x2 = x1;
            g2 = g1;
            x1 = hi - phi * (hi - lo);
            g1 = g(x1);
        } else {
            lo = x1;
            x1 = x2;
            g1 = g2;
            x2 = lo + phi * (hi - lo);
            g2 = g(x2);
        }
    }
    let best = [0.0, bb[2], 0.5 * (lo + hi)]
        .into_iter()
        .min_by(|a, c| g(*a).total_cmp(&g(*c)))
        .unwrap();
    y(best).map(|v| v * k)
}

/// The reference projection of a sanitized command onto a tick's constraints.
fn ref_project(x: &ImeCommand, b: &TickBounds, c: &ManifoldConstraints, boxed: bool) -> ImeCommand {
    let mut y = x.clone();
    y.rho = x.rho.max(b.rho_lo).min(b.rho_hi);
    if boxed {
        y.delta_perp = x.delta_perp.map(|d| d.max(-b.r_max).min(b.r_max));
    } else {
        let n = x.delta_perp.norm();
        if n > b.r_max {
            y.delta_perp = &x.delta_perp * (b.r_max / n);
        }
    }
    for i in 0..6 {
        y.w_ref[i] = x.w_ref[i].max(-b.w_max[i]).min(b.w_max[i]);
    }
    if let Some(f) = &c.friction {
        let ([a, t], n) = (f.tangential_axes, f.normal_axis);
        let w = ref_friction(
            [x.w_ref[a], x.w_ref[t], x.w_ref[n]],
            f.mu,
            [b.w_max[a], b.w_max[t], b.w_max[n]],
        );
        (y.w_ref[a], y.w_ref[t], y.w_ref[n]) = (w[0], w[1], w[2]);
    }
    y
}

/// Largest per-block differences `[ρ, δ⊥, W]` between `a` and `b`, relative to the scales of
/// the blocks of the raw point `x` under bounds `bd` (see the module docs), and absolute.
fn block_diffs(
    a: &ImeCommand,
    b: &ImeCommand,
    x: &ImeCommand,
    bd: &TickBounds,
    c: &ManifoldConstraints,
) -> ([f64; 3], [f64; 3]) {
    let tiny = f64::MIN_POSITIVE;
    let rs = x
        .rho
        .abs()
        .max(bd.rho_lo.abs())
        .max(bd.rho_hi.abs())
        .max(tiny);
    let dr = (a.rho - b.rho).abs();
    let ds = x.delta_perp.norm().max(bd.r_max).max(tiny);
    let dd = (&a.delta_perp - &b.delta_perp).amax();
    let mut ws = Vector6::from_fn(|i, _| x.w_ref[i].abs().max(bd.w_max[i]).max(tiny));
    if let Some(f) = &c.friction {
        let ax = [f.tangential_axes[0], f.tangential_axes[1], f.normal_axis];
        let s = ax.iter().fold(tiny, |m, &i| m.max(ws[i]));
        ax.iter().for_each(|&i| ws[i] = s);
    }
    let (mut wr, mut wa) = (0.0f64, 0.0f64);
    for i in 0..6 {
        let d = (a.w_ref[i] - b.w_ref[i]).abs();
        wr = wr.max(d / ws[i]);
        wa = wa.max(d);
    }
    ([dr / rs, dd / ds, wr], [dr, dd, wa])
}

/// Every constraint of the tick, each relative to its own bound (`rel`), plus the selection.
fn feasible_rel(
    cmd: &ImeCommand,
    b: &TickBounds,
    c: &ManifoldConstraints,
    boxed: bool,
    rel: f64,
) -> Result<(), String> {
    let finite = cmd.rho.is_finite()
        && cmd.delta_perp.iter().all(|x| x.is_finite())
        && cmd.w_ref.iter().all(|x| x.is_finite());
    if !finite {
        return Err("non-finite".into());
    }
    let rt = rel * b.rho_lo.abs().max(b.rho_hi.abs());
    if cmd.rho < b.rho_lo - rt || cmd.rho > b.rho_hi + rt {
        return Err(format!(
            "rho {} outside [{}, {}]",
            cmd.rho, b.rho_lo, b.rho_hi
        ));
    }
    let dn = if boxed {
        cmd.delta_perp.amax()
    } else {
        cmd.delta_perp.norm()
    };
    if dn > b.r_max * (1.0 + rel) {
        return Err(format!("delta_perp {dn} > {}", b.r_max));
    }
    for i in 0..6 {
        if cmd.w_ref[i].abs() > b.w_max[i] * (1.0 + rel) {
            return Err(format!("W[{i}] = {} > {}", cmd.w_ref[i], b.w_max[i]));
        }
        if !cmd.s[i] && cmd.w_ref[i] != 0.0 {
            return Err(format!("W[{i}] = {} on a motion axis", cmd.w_ref[i]));
        }
    }
    if let Some(f) = &c.friction {
        let ([a, t], n) = (f.tangential_axes, f.normal_axis);
        let wt = cmd.w_ref[a].hypot(cmd.w_ref[t]);
        let scale = b.w_max[a].max(b.w_max[t]).max(f.mu * b.w_max[n]);
        if cmd.w_ref[n] < 0.0 || wt > f.mu * cmd.w_ref[n] + rel * scale {
            return Err(format!(
                "friction: |W_t| = {wt} > mu W_n = {}",
                f.mu * cmd.w_ref[n]
            ));
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Hostile inputs.

/// A raw number: sign × 10^U(−9, 12), sometimes moderate, zero, NaN or ±∞.
fn hostile() -> impl Strategy<Value = f64> {
    prop_oneof![
        12 => (any::<bool>(), -9.0f64..12.0).prop_map(|(neg, e)| if neg { -10f64.powf(e) } else { 10f64.powf(e) }),
        3 => -2.0f64..2.0,
        1 => Just(0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
    ]
}

/// A bound: 10^U(lo, hi), sometimes exactly the default.
fn bound(lo: f64, hi: f64, default: f64) -> impl Strategy<Value = f64> {
    prop_oneof![4 => (lo..hi).prop_map(|e| 10f64.powf(e)), 1 => Just(default)]
}

/// Limits from tiny to 10 kN (and 10 kN·m), tiny to 0.1 m, tiny to 10 m/s.
fn hostile_limits() -> impl Strategy<Value = Limits> {
    let d = Limits::default();
    (
        proptest::collection::vec(bound(-6.0, 4.0, 15.0), 3),
        proptest::collection::vec(bound(-6.0, 4.0, 1.5), 3),
        bound(-7.0, -1.0, d.max_delta_perp),
        bound(-6.0, 1.0, d.max_rho_rate),
    )
        .prop_map(move |(f, m, dp, rate)| Limits {
            max_wrench: [f[0], f[1], f[2], m[0], m[1], m[2]],
            max_delta_perp: dp,
            max_rho_rate: rate,
            ..d.clone()
        })
}

fn hostile_dt() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => 1e-3f64..0.05,
        1 => 0.05f64..2.0,
        1 => Just(0.0),
        1 => Just(-0.02),
        1 => Just(1e-12),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
    ]
}

fn hostile_raw(dim: usize) -> impl Strategy<Value = ImeCommand> {
    (
        hostile(),
        proptest::collection::vec(hostile(), dim),
        proptest::collection::vec(hostile(), 6),
        any::<[bool; 6]>(),
    )
        .prop_map(|(rho, d, w, s)| ImeCommand {
            rho,
            delta_perp: DVector::from_vec(d),
            w_ref: Vector6::from_column_slice(&w),
            s,
        })
}

/// Every manifold of hire-ime: surfaces with μ from 0.01 to 10, insertion, rotation (both
/// turns), cartesian.
#[derive(Debug, Clone)]
enum M {
    S(Surface),
    I(Insertion),
    R(Rotation),
    C(Cartesian),
}

impl M {
    fn m(&self) -> &dyn InteractionManifold {
        match self {
            M::S(m) => m,
            M::I(m) => m,
            M::R(m) => m,
            M::C(m) => m,
        }
    }
}

fn manifold() -> impl Strategy<Value = M> {
    (
        0usize..4,
        common::pose(),
        common::unit_vec(),
        -2.0f64..1.0,
        any::<bool>(),
    )
        .prop_map(|(kind, p, n, log_mu, cw)| match kind {
            0 => M::S(
                Surface::new(
                    p.translation.vector,
                    n,
                    p.rotation,
                    &SurfaceParams {
                        mu: 10f64.powf(log_mu),
                        ..SurfaceParams::default()
                    },
                )
                .unwrap(),
            ),
            1 => M::I(
                Insertion::new(
                    p.translation.vector,
                    n,
                    p.rotation,
                    &InsertionParams::default(),
                )
                .unwrap(),
            ),
            2 => {
                let u = common::hire_ime_test_orth(&n);
                let turn = if cw { Turn::Cw } else { Turn::Ccw };
                M::R(
                    Rotation::new(
                        p.translation.vector - u * 0.05,
                        n,
                        turn,
                        &p,
                        &RotationParams::default(),
                    )
                    .unwrap(),
                )
            }
            _ => M::C(Cartesian::new(&p, &CartesianParams::default()).unwrap()),
        })
}

/// The bounds a projector uses for `m` this tick (the cartesian box ignores
/// `Limits::max_delta_perp`, see `BoxProjector`).
fn tick_bounds(
    m: &dyn InteractionManifold,
    limits: &Limits,
    prev_rho: f64,
    s: &[bool; 6],
    dt: f64,
) -> TickBounds {
    let c = m.constraints();
    let mut b = TickBounds::new(&c, limits, prev_rho, None, s, dt);
    if m.name() == "cartesian" {
        b.r_max = c.max_delta_perp;
    }
    b
}

/// Outcome of one hostile tick.
#[derive(Debug, Default, Clone, Copy)]
struct Tally {
    ticks: u64,
    fallbacks: u64,
    /// QP solves, solver failures, rejected solves, largest normalized solver gap.
    solves: u64,
    solver_failures: u64,
    rejected: u64,
    max_gap: f64,
    rel: [f64; 3],
    abs: [f64; 3],
}

/// Run one projector over a sequence of hostile ticks; check feasibility, agreement with the
/// reference and the fallback rule at every tick. Returns the tally.
fn run_sequence(
    m: &dyn InteractionManifold,
    limits: &Limits,
    raws: &[ImeCommand],
    dts: &[f64],
    tally: &mut Tally,
) -> Result<(), TestCaseError> {
    let boxed = m.name() == "cartesian";
    let c = m.constraints();
    let dim = m.transverse_dim();
    let mut qp = QpProjector::new(QpConfig::default());
    let mut bp = BoxProjector::new();
    let p: &mut dyn Projector = if boxed { &mut bp } else { &mut qp };
    let mut prev = start(m);
    p.begin(&prev);
    for (raw, &dt) in raws.iter().zip(dts) {
        let mut raw = raw.clone();
        raw.delta_perp =
            DVector::from_fn(dim, |i, _| raw.delta_perp.get(i).copied().unwrap_or(0.0));
        let out = p.project(&raw, m, limits, None, dt);
        let x = sanitize(&raw, &prev, dim);
        let b = tick_bounds(m, limits, prev.rho, &x.s, dt);
        tally.ticks += 1;
        // Feasible for this tick, whatever happened.
        feasible_rel(&out.command, &b, &c, boxed, 1e-9).map_err(|e| {
            TestCaseError::fail(format!(
                "{}: {e}: {:?} from {:?}",
                m.name(),
                out.command,
                raw
            ))
        })?;
        for i in 0..6 {
            prop_assert!(out.command.w_ref[i].abs() <= limits.max_wrench[i] * (1.0 + 1e-9));
        }
        let expected = if out.fell_back {
            tally.fallbacks += 1;
            // The previous command, with its selection, projected onto this tick's bounds.
            let both: [bool; 6] = std::array::from_fn(|i| prev.s[i] && x.s[i]);
            let bf = tick_bounds(m, limits, prev.rho, &both, dt);
            let e = ref_project(&prev, &bf, &c, boxed);
            prop_assert_eq!(out.command.s, prev.s);
            e
        } else {
            prop_assert_eq!(out.command.s, x.s);
            ref_project(&x, &b, &c, boxed)
        };
        let src = if out.fell_back { &prev } else { &x };
        let bd = if out.fell_back {
            let both: [bool; 6] = std::array::from_fn(|i| prev.s[i] && x.s[i]);
            tick_bounds(m, limits, prev.rho, &both, dt)
        } else {
            b.clone()
        };
        let (rel, abs) = block_diffs(&out.command, &expected, src, &bd, &c);
        for k in 0..3 {
            tally.rel[k] = tally.rel[k].max(rel[k]);
            tally.abs[k] = tally.abs[k].max(abs[k]);
        }
        prop_assert!(
            rel.iter().all(|&r| r <= 1e-6),
            "{}: relative differences {:?} to the reference: {:?} vs {:?} (raw {:?}, bounds {:?})",
            m.name(),
            rel,
            out.command,
            expected,
            x,
            b
        );
        prev = out.command;
    }
    if !boxed {
        let st = qp.stats();
        prop_assert_eq!(
            st.rejected,
            0,
            "a solve the solver reported as solved was rejected: {:?}",
            st
        );
        prop_assert_eq!(st.fallbacks, st.solver_failures);
        prop_assert_eq!(qp.failures(), st.fallbacks);
        tally.solves += st.solves;
        tally.solver_failures += st.solver_failures;
        tally.rejected += st.rejected;
        tally.max_gap = tally.max_gap.max(st.max_gap);
    }
    Ok(())
}

/// How far `(p − y)·(z − y)` may rise above 0 for a feasible `z` when `y` is the computed
/// projection of `p` (`gn = ‖p − y‖`, `dzn = ‖z − y‖`, `scale` the block's scale): 1e-9
/// relative to the two lengths, plus rounding. `friction_box` rescales the block by its scale
/// and back, so `y` is known only to a few ulps of `scale` per component, an error `e` with
/// `(p − y)·(z − y) ≤ ‖e‖ (gn + dzn) + ‖e‖²` even for the exact projection (issue 20: `y_n`
/// 2 ulps off `p_n` with `scale` = 310 broke an absolute slack of 8e-16 by 1.4e-15).
fn vi_slack(gn: f64, dzn: f64, scale: f64) -> f64 {
    let rounding = 8.0 * f64::EPSILON * scale;
    1e-9 * gn * dzn.max(1e-9 * scale) + rounding * (gn + dzn + rounding)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1024))]

    /// The friction block against the reference, on hostile forces, μ and bounds: feasible to
    /// 1e-9 relative, within 1e-6 (relative to the block's scale) of the reference, unchanged
    /// when feasible, and no random feasible point breaks the variational inequality.
    #[test]
    fn friction_block_matches_reference(
        p in proptest::collection::vec(hostile().prop_filter("finite", |x| x.is_finite()), 3),
        log_mu in -3.0f64..1.0,
        b in proptest::collection::vec(prop_oneof![8 => (-9.0f64..4.0).prop_map(|e| 10f64.powf(e)), 1 => Just(0.0)], 3),
        seed in any::<u64>(),
    ) {
        let mu = 10f64.powf(log_mu);
        let (p, b) = ([p[0], p[1], p[2]], [b[0], b[1], b[2]]);
        let y = friction_box(p, mu, b);
        let r = ref_friction(p, mu, b);
        let scale = p.iter().chain(&b).fold(f64::MIN_POSITIVE, |m, x| m.max(x.abs()));
        for i in 0..3 {
            prop_assert!(y[i].abs() <= b[i] * (1.0 + 1e-9), "box {}: {:?}", i, y);
            prop_assert!((y[i] - r[i]).abs() <= 1e-6 * scale, "{:?} vs reference {:?} for p {:?}, mu {}, b {:?}", y, r, p, mu, b);
        }
        let tscale = b[0].max(b[1]).max(mu * b[2]);
        prop_assert!(y[2] >= 0.0 && y[0].hypot(y[1]) <= mu * y[2] + 1e-9 * tscale, "cone: {:?}", y);
        // Idempotent, bit for bit.
        prop_assert_eq!(friction_box(y, mu, b), y);
        // Variational inequality: (p − y)·(z − y) ≤ 0 for every feasible z.
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let g = [p[0] - y[0], p[1] - y[1], p[2] - y[2]];
        let gn = g.iter().map(|v| v * v).sum::<f64>().sqrt();
        for _ in 0..64 {
            let n = rng.random::<f64>() * b[2];
            let (ang, rad) = (rng.random::<f64>() * 2.0 * PI, mu * n * rng.random::<f64>().sqrt());
            let z = [(rad * ang.cos()).max(-b[0]).min(b[0]), (rad * ang.sin()).max(-b[1]).min(b[1]), n];
            let dz = [z[0] - y[0], z[1] - y[1], z[2] - y[2]];
            let dzn = dz.iter().map(|v| v * v).sum::<f64>().sqrt();
            let ip: f64 = (0..3).map(|i| g[i] * dz[i]).sum();
            prop_assert!(ip <= vi_slack(gn, dzn, scale), "VI broken: {} for z {:?}, y {:?}, p {:?}", ip, z, y, p);
        }
    }

    /// Every manifold, hostile raws (1e-9 … 1e12, NaN, ±∞), hostile limits (tiny … 10 kN) and
    /// dt (0, negative, NaN, ∞): a sequence of ticks, each feasible, each the reference
    /// projection (or, on a fallback, the reference projection of the previous command), and
    /// no fallback while the solver reports success.
    #[test]
    fn hostile_ticks_match_reference(
        m in manifold(),
        limits in hostile_limits(),
        raws in proptest::collection::vec(hostile_raw(2), 1..5),
        dts in proptest::collection::vec(hostile_dt(), 5),
    ) {
        let mut t = Tally::default();
        run_sequence(m.m(), &limits, &raws, &dts, &mut t)?;
    }

    /// A feasible raw command comes back unchanged (bit for bit) and never falls back, under
    /// hostile limits and raw magnitudes.
    #[test]
    fn feasible_raw_comes_back_unchanged(
        m in manifold(),
        limits in hostile_limits(),
        s in any::<[bool; 6]>(),
        seed in any::<u64>(),
        dt in 1e-3f64..1.0,
    ) {
        let m = m.m();
        let boxed = m.name() == "cartesian";
        let c = m.constraints();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let prev = start(m);
        let b = tick_bounds(m, &limits, prev.rho, &s, dt);
        let u = |rng: &mut ChaCha8Rng| rng.random::<f64>() * 2.0 - 1.0;
        let mut d = DVector::from_fn(m.transverse_dim(), |_, _| u(&mut rng));
        if !boxed && d.norm() > 1.0 {
            d /= d.norm();
        }
        d *= b.r_max * 0.999;
        let mut w = Vector6::from_fn(|i, _| u(&mut rng) * b.w_max[i]);
        if let Some(f) = &c.friction {
            let ([a, t], n) = (f.tangential_axes, f.normal_axis);
            w[n] = w[n].abs();
            let cap = f.mu * w[n] * 0.999;
            let wt = w[a].hypot(w[t]);
            if wt > cap {
                w[a] *= cap / wt;
                w[t] *= cap / wt;
            }
        }
        let rho = (b.rho_lo + rng.random::<f64>() * (b.rho_hi - b.rho_lo)).min(b.rho_hi);
        let x = ImeCommand { rho, delta_perp: d, w_ref: w, s };
        let mut p: Box<dyn Projector> = hire_ime::projector_for(m, &QpConfig::default());
        p.begin(&prev);
        let out = p.project(&x, m, &limits, None, dt);
        prop_assert!(!out.fell_back, "{}: fell back on a feasible raw {:?} (limits {:?})", m.name(), x, limits);
        prop_assert_eq!(out.command, x);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The disc ∩ rectangle step against brute force on a 401 × 401 grid of the rectangle.
    #[test]
    fn disc_step_matches_grid(
        p in proptest::collection::vec(-3.0f64..3.0, 2),
        r in 0.0f64..2.0,
        b in proptest::collection::vec(0.0f64..1.5, 2),
    ) {
        let (p, b) = ([p[0], p[1]], [b[0], b[1]]);
        let (q, _) = disc_box(p, r, b);
        let d = |z: [f64; 2]| (z[0] - p[0]).hypot(z[1] - p[1]);
        prop_assert!(q[0].abs() <= b[0] && q[1].abs() <= b[1] && q[0].hypot(q[1]) <= r * (1.0 + 1e-12));
        let n = 400;
        let h = [2.0 * b[0] / n as f64, 2.0 * b[1] / n as f64];
        let mut best = f64::INFINITY;
        for i in 0..=n {
            for j in 0..=n {
                let z = [-b[0] + i as f64 * h[0], -b[1] + j as f64 * h[1]];
                if z[0].hypot(z[1]) <= r {
                    best = best.min(d(z));
                }
            }
        }
        // No grid point is closer; the projection is within a grid cell of the best one.
        prop_assert!(d(q) <= best + 1e-12, "{:?} at {} vs grid {}", q, d(q), best);
        prop_assert!(best <= d(q) + 2.0 * h[0].hypot(h[1]) + 1e-12);
    }
}

/// Issue 20's case: the tangential force clamped to a 3 nN box and the normal force kept, 2 ulps
/// off p's (the block is rescaled by 310 and back). A feasible `z` 0.77 N below breaks the VI
/// by 1.4e-15, above the relative slack alone (7.6e-16) but within the rounding term; the same
/// `y` moved by 1e-10 of the block's scale along the normal is still rejected.
#[test]
fn friction_rounding_is_within_the_vi_slack_and_a_real_error_is_not() {
    let (p, mu, b) = (
        [0.0, 6.027e-7, 13.038999999999653],
        1.0,
        [1.0, 3.088e-9, 310.19],
    );
    let scale = 310.19;
    let y = friction_box(p, mu, b);
    assert_eq!([y[0], y[1]], [0.0, b[1]]);
    assert!((y[2] - p[2]).abs() <= 4.0 * f64::EPSILON * scale, "{y:?}");
    let vi = |y: [f64; 3], z: [f64; 3]| {
        let (g, dz) = (
            [0, 1, 2].map(|i| p[i] - y[i]),
            [0, 1, 2].map(|i| z[i] - y[i]),
        );
        let norm = |v: [f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let ip: f64 = (0..3).map(|i| g[i] * dz[i]).sum();
        (ip, vi_slack(norm(g), norm(dz), scale))
    };
    let (ip, slack) = vi(y, [-1.0, b[1], 12.27]);
    assert!(ip <= slack, "{ip} > {slack}");
    let off = [y[0], y[1], y[2] - 1e-10 * scale];
    let (ip, slack) = vi(off, [0.0, b[1], b[2]]);
    assert!(
        ip > slack,
        "an error of 1e-10 · scale passes: {ip} ≤ {slack}"
    );
}

// ---------------------------------------------------------------------------------------------
// The two examples of issue 22.

/// Surface, default limits, μ = 1.0907, dt = 1 s, every axis force-controlled: a tangential
/// pull of 19 kN with a negative normal force. The exact projection keeps the pull's direction
/// on the top face (W_n = 15 N); clipping each component to ±1000 first gave
/// (−11.569, 11.569, 15), 5.8 N away.
#[test]
fn regression_surface_force_is_not_rotated() {
    let m = table(&SurfaceParams {
        mu: 1.0907,
        ..SurfaceParams::default()
    });
    let limits = Limits::default();
    let mut p = QpProjector::new(QpConfig::default());
    p.begin(&start(&m));
    let raw = ImeCommand {
        rho: 0.0,
        delta_perp: DVector::zeros(2),
        w_ref: Vector6::new(-17338.77, 7958.14, -5.415, 0.00357, 1.2416, -4.5130),
        s: [true; 6],
    };
    let out = p.project(&raw, &m, &limits, None, 1.0);
    assert!(!out.fell_back);
    let w = out.command.w_ref;
    for (got, want) in [(w[0], -14.870), (w[1], 6.825), (w[2], 15.000)] {
        assert!((got - want).abs() < 1e-3, "{w:?}");
    }
    assert_eq!([w[3], w[4], w[5]], [0.00357, 1.2416, -1.5]);
    // The reference agrees to rounding.
    let r = ref_friction(
        [raw.w_ref[0], raw.w_ref[1], raw.w_ref[2]],
        1.0907,
        [15.0; 3],
    );
    for i in 0..3 {
        assert!((w[i] - r[i]).abs() < 1e-9, "{w:?} vs {r:?}");
    }
    // With limits above 1000 N the normal force is no longer capped at 1000 N.
    let big = Limits {
        max_wrench: [5000.0, 5000.0, 5000.0, 1.5, 1.5, 1.5],
        ..Limits::default()
    };
    let raw2 = ImeCommand {
        w_ref: Vector6::new(100.0, 0.0, 4000.0, 0.0, 0.0, 0.0),
        ..raw
    };
    let out2 = p.project(&raw2, &m, &big, None, 1.0);
    assert!(!out2.fell_back);
    assert_eq!(out2.command.w_ref, raw2.w_ref, "feasible: unchanged");
}

/// Insertion with large, uneven limits: a raw wrench that is feasible comes back unchanged
/// (the fixed absolute acceptance test used to reject this correct solve and fall back).
#[test]
fn regression_insertion_feasible_raw_is_kept() {
    let m = socket_below();
    let limits = Limits {
        max_wrench: [27.60, 1523.25, 36.84, 4.83, 0.111, 4.65],
        ..Limits::default()
    };
    let mut p = QpProjector::new(QpConfig::default());
    p.begin(&start(&m));
    let raw = ImeCommand {
        rho: 0.0,
        delta_perp: DVector::zeros(2),
        w_ref: Vector6::new(-25.23, 1391.63, 0.640, 0.0, 0.0, 0.0),
        s: [true, true, true, false, false, false],
    };
    let out = p.project(&raw, &m, &limits, None, 0.02);
    assert!(!out.fell_back);
    assert_eq!(out.command, raw);
    assert_eq!(p.fallbacks(), 0);
}

/// A fallback never breaks this tick's constraints: the previous command carries −2.15 N·m on
/// an axis this tick makes a motion axis, and the solver is forced to fail.
#[test]
fn fallback_is_feasible_this_tick() {
    let m = socket_below();
    let limits = Limits::default();
    // One iteration cannot reach a 1e-14 gap: every solve stops at MaxIterations.
    let mut p = QpProjector::new(QpConfig {
        tol: 1e-14,
        max_iter: 1,
        ..QpConfig::default()
    });
    let prev = ImeCommand {
        rho: 0.001,
        delta_perp: DVector::from_vec(vec![0.001, 0.0]),
        w_ref: Vector6::new(0.0, 0.0, 20.0, -2.15, 0.0, 0.0),
        s: [false, false, true, true, false, false],
    };
    p.begin(&prev);
    let raw = ImeCommand {
        rho: 0.002,
        delta_perp: DVector::from_vec(vec![0.0, 0.0]),
        w_ref: Vector6::new(0.0, 0.0, 3.0, 0.0, 0.0, 0.0),
        s: [false, false, true, false, false, false],
    };
    let out = p.project(&raw, &m, &limits, None, 0.02);
    assert!(out.fell_back);
    let b = TickBounds::new(&m.constraints(), &limits, prev.rho, None, &raw.s, 0.02);
    feasible_rel(&out.command, &b, &m.constraints(), false, 0.0).unwrap();
    assert_eq!(
        out.command.w_ref,
        Vector6::new(0.0, 0.0, 15.0, 0.0, 0.0, 0.0)
    );
    assert_eq!(out.command.s, prev.s);
    assert_eq!(out.command.rho, prev.rho);
    let st = p.stats();
    assert_eq!((st.fallbacks, st.solver_failures, st.rejected), (1, 1, 0));
    assert_eq!(p.failures(), 1);
}

// ---------------------------------------------------------------------------------------------
// The measurement for the note.

/// ≥ 2 000 random hostile cases (sequences of ticks over every manifold): the largest
/// difference to the reference for ρ, δ⊥ and W and the fallback count. Run with
/// `cargo test -p hire-ime --test projection_hostile -- --ignored --nocapture measure`.
#[test]
#[ignore = "measurement for the note; prints numbers"]
fn measure_hostile_cases() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    let cases = 2500;
    let mut runner = TestRunner::new_with_rng(
        Config::default(),
        TestRng::from_seed(RngAlgorithm::ChaCha, &[22; 32]),
    );
    let strat = (
        manifold(),
        hostile_limits(),
        proptest::collection::vec(hostile_raw(2), 1..5),
        proptest::collection::vec(hostile_dt(), 5),
    );
    let mut total = Tally::default();
    let mut per = std::collections::BTreeMap::<String, (u64, u64)>::new();
    let (mut solves, mut fails, mut rejected, mut gap) = (0u64, 0u64, 0u64, 0.0f64);
    for _ in 0..cases {
        let (m, limits, raws, dts) = strat.new_tree(&mut runner).unwrap().current();
        let mut t = Tally::default();
        run_sequence(m.m(), &limits, &raws, &dts, &mut t).unwrap();
        solves += t.solves;
        fails += t.solver_failures;
        rejected += t.rejected;
        gap = gap.max(t.max_gap);
        let e = per.entry(m.m().name().to_string()).or_default();
        e.0 += t.ticks;
        e.1 += t.fallbacks;
        total.ticks += t.ticks;
        total.fallbacks += t.fallbacks;
        for k in 0..3 {
            total.rel[k] = total.rel[k].max(t.rel[k]);
            total.abs[k] = total.abs[k].max(t.abs[k]);
        }
    }
    println!("hostile cases: {cases} sequences, {} ticks", total.ticks);
    for (name, (ticks, fb)) in &per {
        println!("  {name}: {ticks} ticks, {fb} fallbacks");
    }
    println!(
        "max relative difference to the reference: rho {:.3e}, delta_perp {:.3e}, W {:.3e}",
        total.rel[0], total.rel[1], total.rel[2]
    );
    println!("max absolute difference to the reference: rho {:.3e} (m or rad), delta_perp {:.3e} m, W {:.3e} (N or N m)", total.abs[0], total.abs[1], total.abs[2]);
    println!("fallbacks: {} of {} ticks", total.fallbacks, total.ticks);
    println!("QP solves {solves}: solver failures {fails}, rejected solves {rejected}, max normalized solver gap to the exact projection {gap:.3e}");
    assert_eq!(rejected, 0);
}
