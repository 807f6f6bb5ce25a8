//! The projection QP (docs/architecture.md#projection): feasibility under hostile input, idempotence, optimality,
//! monotone ρ, selection, fallback.

mod common;

use common::*;
use hire_core::{HybridController, ImeCommand, InteractionManifold, Limits, Projector};
use hire_ime::projection::{polish, satisfies, BoxProjector, QpConfig, QpProjector, TickBounds};
use nalgebra::{DVector, Vector6};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The interior-point solver stops at a duality gap of `tol` = 1e-6 on ½‖y − y_nn‖² in scaled
/// units, so a solution is accurate to about √(2·tol) ≈ 1.4e-3 scaled units (14 µm in ρ,
/// 1.4 µm in δ⊥, 1.4 mN, 0.14 mN·m); the tests allow 2e-3.
const SOLVER_TOL: f64 = 2e-3;

/// A raw number: mostly moderate, sometimes NaN, ±inf or ±1e9.
fn hostile(scale: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -3.0 * scale..3.0 * scale,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e9),
        1 => Just(-1e9),
    ]
}

fn raw_cmd(dim_max: usize, rho_scale: f64, hostile_in: bool) -> impl Strategy<Value = ImeCommand> {
    let num = move |s: f64| {
        if hostile_in {
            hostile(s).boxed()
        } else {
            (-3.0 * s..3.0 * s).boxed()
        }
    };
    (
        num(rho_scale),
        proptest::collection::vec(num(0.01), dim_max),
        proptest::collection::vec(num(20.0), 3),
        proptest::collection::vec(num(2.0), 3),
        any::<[bool; 6]>(),
    )
        .prop_map(|(rho, d, f, m, s)| ImeCommand {
            rho,
            delta_perp: DVector::from_vec(d),
            w_ref: Vector6::new(f[0], f[1], f[2], m[0], m[1], m[2]),
            s,
        })
}

fn projector_for(m: &dyn InteractionManifold) -> (Box<dyn Projector>, bool) {
    let boxed = m.name() == "cartesian";
    (hire_ime::projector_for(m, &QpConfig::default()), boxed)
}

/// A random point satisfying every constraint of the tick.
fn feasible_sample(
    rng: &mut ChaCha8Rng,
    m: &dyn InteractionManifold,
    b: &TickBounds,
    s: [bool; 6],
    boxed: bool,
) -> ImeCommand {
    let c = m.constraints();
    let dim = m.transverse_dim();
    let rho = b.rho_lo + rng.random::<f64>() * (b.rho_hi - b.rho_lo);
    let mut d = DVector::from_fn(dim, |_, _| rng.random::<f64>() * 2.0 - 1.0);
    if !boxed && d.norm() > 1.0 {
        d /= d.norm();
    }
    d *= b.r_max;
    let mut w = Vector6::zeros();
    for i in 0..6 {
        w[i] = (rng.random::<f64>() * 2.0 - 1.0) * b.w_max[i];
    }
    if let Some(f) = &c.friction {
        w[f.normal_axis] = rng.random::<f64>() * b.w_max[f.normal_axis];
        let cap = f.mu * w[f.normal_axis];
        let (ang, rad) = (
            rng.random::<f64>() * std::f64::consts::TAU,
            cap * rng.random::<f64>().sqrt(),
        );
        let [a, t] = f.tangential_axes;
        w[a] = (rad * ang.cos()).clamp(-b.w_max[a], b.w_max[a]);
        w[t] = (rad * ang.sin()).clamp(-b.w_max[t], b.w_max[t]);
    }
    ImeCommand {
        rho,
        delta_perp: d,
        w_ref: w,
        s,
    }
}

fn q_dist(a: &ImeCommand, b: &ImeCommand) -> f64 {
    let q = QpConfig::default();
    let mut s = q.w_rho * (a.rho - b.rho).powi(2)
        + q.w_perp * (&a.delta_perp - &b.delta_perp).norm_squared();
    for i in 0..6 {
        let w = if i < 3 { q.w_force } else { q.w_moment };
        s += w * (a.w_ref[i] - b.w_ref[i]).powi(2);
    }
    s.sqrt()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// Whatever the raw input (NaN, ±inf, 1e9 included), every output satisfies every
    /// constraint of its tick, and what is sent never exceeds the Limits.
    #[test]
    fn output_always_feasible(m in any_manifold(), raws in proptest::collection::vec(raw_cmd(2, 1.0, true), 1..6), dt in 0.0f64..0.05) {
        let m = m.m();
        let limits = Limits::default();
        let (mut p, boxed) = projector_for(m);
        let mut ctl = hire_ime::SelectionHybrid::new(Default::default(), limits.clone()).unwrap();
        let mut prev = start(m);
        p.begin(&prev);
        for raw in &raws {
            let out = p.project(raw, m, &limits, None, dt).command;
            // A fallback returns the previous command with its own selection.
            let mut b = TickBounds::new(&m.constraints(), &limits, prev.rho, None, &out.s, dt);
            if boxed {
                b.r_max = m.constraints().max_delta_perp;
            }
            prop_assert!(satisfies(&out, &b, &m.constraints(), boxed, 1e-9), "{}: {:?} from {:?}", m.name(), out, raw);
            prop_assert!((out.rho - prev.rho).abs() <= limits.max_rho_rate * dt + 1e-12);
            for i in 0..6 {
                prop_assert!(out.w_ref[i].abs() <= limits.max_wrench[i]);
            }
            if !boxed {
                prop_assert!(out.delta_perp.norm() <= limits.max_delta_perp + 1e-12);
            }
            // Through the controller, what reaches a backend stays within the Limits.
            let hybrid = hire_core::ime_to_hybrid(&out, m, 1.0);
            prop_assert!(hybrid.pose_target.translation.vector.iter().all(|x| x.is_finite()));
            let state = hire_core::RobotState::at_rest(hire_core::Instant::ZERO, m.embed(prev.rho, &prev.delta_perp));
            let sent = ctl.step(&hybrid, &state, 1e-3);
            prop_assert!(limits.admits(&sent) && !sent.hold);
            prev = out;
        }
    }

    /// Projecting a feasible point returns it.
    #[test]
    fn projection_is_idempotent(m in any_manifold(), s in any::<[bool; 6]>(), seed in any::<u64>(), dt in 0.005f64..0.05) {
        let m = m.m();
        let limits = Limits::default();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut p, boxed) = projector_for(m);
        let prev = start(m);
        let mut b = TickBounds::new(&m.constraints(), &limits, prev.rho, None, &s, dt);
        if boxed {
            b.r_max = m.constraints().max_delta_perp;
        }
        let x = feasible_sample(&mut rng, m, &b, s, boxed);
        p.begin(&prev);
        let out = p.project(&x, m, &limits, None, dt);
        prop_assert!(!out.fell_back);
        let y = out.command;
        prop_assert!(q_dist(&y, &x) < SOLVER_TOL, "{}: {:?} -> {:?}", m.name(), x, y);
        if boxed {
            prop_assert_eq!(y, x, "box clamping is exact");
        }
    }

    /// No feasible point, sampled at random or near the solution, is closer to the raw input in
    /// the Q-norm than the projection (up to the solver tolerance).
    #[test]
    fn projection_is_optimal(m in any_manifold(), raw in raw_cmd(2, 1.0, false), seed in any::<u64>()) {
        let m = m.m();
        let limits = Limits::default();
        let dt = 0.02;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut p, boxed) = projector_for(m);
        let prev = start(m);
        p.begin(&prev);
        let mut raw = raw;
        raw.delta_perp = DVector::from_fn(m.transverse_dim(), |i, _| raw.delta_perp[i]);
        let out = p.project(&raw, m, &limits, None, dt);
        prop_assert!(!out.fell_back);
        let best = q_dist(&out.command, &raw);
        let mut b = TickBounds::new(&m.constraints(), &limits, prev.rho, None, &raw.s, dt);
        if boxed {
            b.r_max = m.constraints().max_delta_perp;
        }
        let c = m.constraints();
        for k in 0..400 {
            let y = if k % 2 == 0 {
                feasible_sample(&mut rng, m, &b, raw.s, boxed)
            } else {
                // A feasible point near the solution.
                let mut y = out.command.clone();
                let e = 10f64.powi(-(rng.random_range(2..6)));
                y.rho += e * 0.01 * (rng.random::<f64>() - 0.5);
                y.delta_perp.iter_mut().for_each(|d| *d += e * 0.001 * (rng.random::<f64>() - 0.5));
                y.w_ref.iter_mut().for_each(|w| *w += e * (rng.random::<f64>() - 0.5));
                polish(&mut y, &b, &c, boxed);
                y
            };
            prop_assert!(satisfies(&y, &b, &c, boxed, 1e-12));
            let d = q_dist(&y, &raw);
            prop_assert!(best <= d + SOLVER_TOL * (1.0 + d), "{}: projection {} vs sample {} ({:?} vs {:?})", m.name(), best, d, out.command, y);
        }
    }

    /// On the rotation manifold ρ never decreases, whatever the network asks.
    #[test]
    fn monotone_rho_never_decreases(raws in proptest::collection::vec(raw_cmd(1, 1.0, true), 1..30)) {
        let entry = nalgebra::Isometry3::translation(0.05, 0.0, 0.0);
        let m = hire_ime::manifolds::Rotation::new(nalgebra::Vector3::zeros(), nalgebra::Vector3::z(),
            hire_ime::manifolds::Turn::Ccw, &entry, &Default::default()).unwrap();
        let limits = Limits { max_rho_rate: 1.0, ..Limits::default() };
        let mut p = QpProjector::new(QpConfig::default());
        p.begin(&start(&m));
        let mut prev = 0.0;
        for raw in &raws {
            let out = p.project(raw, &m, &limits, None, 0.02).command;
            prop_assert!(out.rho >= prev, "rho went back from {} to {}", prev, out.rho);
            prev = out.rho;
        }
    }

    /// Selected axes carry W_ref (when it is feasible), unselected axes carry zero.
    #[test]
    fn selected_axes_carry_w_ref(m in any_manifold(), s in any::<[bool; 6]>(), w in proptest::collection::vec(-1.0f64..1.0, 6)) {
        let m = m.m();
        let limits = Limits::default();
        let c = m.constraints();
        let mut w_ref = Vector6::from_fn(|i, _| w[i] * limits.max_wrench[i] * 0.9);
        if let Some(f) = &c.friction {
            // Make W_ref respect the friction cone when the normal axis is selected.
            w_ref[f.normal_axis] = w_ref[f.normal_axis].abs();
            let [a, t] = f.tangential_axes;
            let cap = if s[f.normal_axis] { 0.9 * f.mu * w_ref[f.normal_axis] } else { 0.0 };
            let wt = w_ref[a].hypot(w_ref[t]);
            if wt > cap {
                w_ref[a] *= cap / wt;
                w_ref[t] *= cap / wt;
            }
        }
        let (mut p, _) = projector_for(m);
        p.begin(&start(m));
        let raw = ImeCommand { rho: 0.0, delta_perp: DVector::zeros(m.transverse_dim()), w_ref, s };
        let out = p.project(&raw, m, &limits, None, 0.02).command;
        for i in 0..6 {
            let scale = if i < 3 { 1.0 } else { 0.1 };
            if s[i] {
                prop_assert!((out.w_ref[i] - w_ref[i]).abs() < SOLVER_TOL * scale, "axis {}: {} vs {}", i, out.w_ref[i], w_ref[i]);
            } else {
                prop_assert_eq!(out.w_ref[i], 0.0);
            }
        }
        prop_assert_eq!(out.s, s);
    }
}

#[test]
fn solver_structures_are_reused() {
    let m = table(&Default::default());
    let mut p = QpProjector::new(QpConfig::default());
    p.begin(&start(&m));
    let mut raw = start(&m);
    raw.s = [false, false, true, false, false, false];
    for k in 0..50 {
        raw.rho = 0.001 * k as f64;
        raw.w_ref[2] = 3.0 + 0.01 * k as f64;
        assert!(
            !p.project(&raw, &m, &Limits::default(), None, 0.02)
                .fell_back
        );
    }
    assert_eq!(
        p.cached_structures(),
        1,
        "one selection pattern, one solver"
    );
    raw.s = [true, true, true, false, false, false];
    p.project(&raw, &m, &Limits::default(), None, 0.02);
    assert_eq!(p.cached_structures(), 2);
    assert_eq!(p.failures(), 0);
}

#[test]
fn failed_solve_returns_last_safe_command_and_counts() {
    let m = table(&Default::default());
    // One iteration cannot reach a 1e-14 gap: every solve stops at MaxIterations.
    let mut p = QpProjector::new(QpConfig {
        tol: 1e-14,
        max_iter: 1,
        ..QpConfig::default()
    });
    let mut safe = start(&m);
    safe.rho = 0.002;
    p.begin(&safe);
    let raw = ImeCommand {
        rho: 0.5,
        delta_perp: DVector::from_vec(vec![0.1, -0.2]),
        w_ref: Vector6::new(4.0, 1.0, 5.0, 0.1, 0.0, 0.0),
        s: [true, true, true, true, false, false],
    };
    let out = p.project(&raw, &m, &Limits::default(), None, 0.02);
    assert!(out.fell_back);
    assert_eq!(out.command, safe);
    assert_eq!(p.failures(), 1);
    p.project(&raw, &m, &Limits::default(), None, 0.02);
    assert_eq!(p.failures(), 2);
}

#[test]
fn box_projector_clamps_per_axis() {
    let e = nalgebra::Isometry3::identity();
    let params = hire_ime::manifolds::CartesianParams {
        max_delta_perp: 0.01,
        ..Default::default()
    };
    let m = hire_ime::manifolds::Cartesian::new(&e, &params).unwrap();
    let mut p = BoxProjector::new();
    p.begin(&start(&m));
    // Limits::max_delta_perp bounds corrections, not cartesian displacements.
    let limits = Limits {
        max_delta_perp: 0.001,
        ..Limits::default()
    };
    let raw = ImeCommand {
        rho: 1.0,
        delta_perp: DVector::from_vec(vec![0.02, f64::NAN]),
        w_ref: Vector6::new(100.0, 1.0, 0.0, 0.0, 0.0, 0.0),
        s: [true, false, false, false, false, false],
    };
    let out = p.project(&raw, &m, &limits, None, 0.02).command;
    assert!((out.rho - limits.max_rho_rate * 0.02).abs() < 1e-15);
    assert_eq!(
        out.delta_perp[0], 0.01,
        "clamped per component (box, not disc)"
    );
    assert_eq!(out.delta_perp[1], 0.0, "NaN replaced by the previous value");
    assert_eq!(out.w_ref[0], limits.max_wrench[0]);
    assert_eq!(out.w_ref[1], 0.0);
}

/// The latch's failure mode before the measured floor: the handle stops (end-stop) while the ρ
/// target leads it; the network asks for "no lead" (raw ρ = measured ρ). With the measured pose
/// the target comes back to the handle at the rate bound and stops there (never behind it);
/// without it the monotone bound keeps the lead, and the tool keeps pushing the stop.
#[test]
fn monotone_target_falls_back_to_the_measured_rho_never_below() {
    let (m, limits) = monotone_rotation();
    let dt = 0.02;
    let (held, lead) = (1.0, 0.08);
    let measured = m.embed(held, &DVector::zeros(1));
    let cmd = |rho: f64| ImeCommand {
        rho,
        delta_perp: DVector::zeros(1),
        w_ref: Vector6::zeros(),
        s: [false; 6],
    };
    for qp in [true, false] {
        let mut p: Box<dyn Projector> = if qp {
            Box::new(QpProjector::new(QpConfig::default()))
        } else {
            Box::new(BoxProjector::new())
        };
        p.begin(&cmd(held + lead));
        // Without a measurement: the lead stays, whatever the network asks.
        for _ in 0..10 {
            let out = p.project(&cmd(held - 0.5), &m, &limits, None, dt).command;
            assert!(
                (out.rho - (held + lead)).abs() < 1e-9,
                "qp={qp}: {}",
                out.rho
            );
        }
        // With it: back toward the handle at ≤ max_rho_rate, and never below the handle, even
        // when the network asks for ρ behind it.
        let mut prev = held + lead;
        for tick in 0..40 {
            let ask = if tick % 2 == 0 { held } else { held - 0.5 };
            let out = p
                .project(&cmd(ask), &m, &limits, Some(&measured), dt)
                .command;
            assert!(
                out.rho >= held - 1e-6,
                "qp={qp}, tick {tick}: {} behind the handle",
                out.rho
            );
            assert!(
                prev - out.rho <= limits.max_rho_rate * dt + 1e-9,
                "rate bound"
            );
            prev = out.rho;
        }
        assert!(
            (prev - held).abs() < 1e-6,
            "qp={qp}: the lead was taken back ({prev})"
        );
        // The measurement ahead of the target: the floor is the previous target, as before.
        let ahead = m.embed(held + 0.3, &DVector::zeros(1));
        let out = p
            .project(&cmd(held - 0.5), &m, &limits, Some(&ahead), dt)
            .command;
        assert!(
            (out.rho - prev).abs() < 1e-6,
            "qp={qp}: {} below the previous target",
            out.rho
        );
    }
}
