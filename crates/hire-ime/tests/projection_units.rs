//! The projection's small pieces against values worked out by hand (written against the
//! mutants `cargo mutants` found surviving in `projection/{boxed,mod}.rs`, docs/testing.md):
//! `polish` and `satisfies` at and just past each bound, `BoxProjector::begin` with non-finite
//! entries, the measured ρ as the monotone floor, the previous command of the wrong dimension,
//! and `ManifoldProjector`'s dispatch, `begin` and failure count.

mod common;

use common::{monotone_rotation, table};
use hire_core::{
    FrictionCone, ImeCommand, InteractionManifold, Limits, ManifoldConstraints, Projector,
};
use hire_ime::manifolds::{Cartesian, CartesianParams, Surface, SurfaceParams};
use hire_ime::projection::{
    polish, satisfies, BoxProjector, ManifoldProjector, QpConfig, QpProjector, TickBounds,
};
use nalgebra::{DVector, Isometry3, Vector6};

const TOL: f64 = 1e-3;

fn cmd(rho: f64, d: &[f64], w: [f64; 6], s: [bool; 6]) -> ImeCommand {
    ImeCommand {
        rho,
        delta_perp: DVector::from_row_slice(d),
        w_ref: Vector6::from_row_slice(&w),
        s,
    }
}

/// ρ ∈ [0.1, 0.5], ‖δ⊥‖ ≤ 0.25, |W_i| ≤ 1, 2, 3, 4, 5, 6.
fn bounds() -> TickBounds {
    TickBounds {
        rho_lo: 0.1,
        rho_hi: 0.5,
        r_max: 0.25,
        w_max: Vector6::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0),
    }
}

/// A friction cone with μ = 0.5 on the force, normal along z (axis 2), when `friction`.
fn constraints(friction: bool) -> ManifoldConstraints {
    ManifoldConstraints {
        rho_min: 0.0,
        rho_max: 1.0,
        monotone: false,
        max_rho_rate: 1.0,
        max_delta_perp: 0.25,
        friction: friction.then_some(FrictionCone {
            mu: 0.5,
            normal_axis: 2,
            tangential_axes: [0, 1],
        }),
    }
}

const ALL: [bool; 6] = [true; 6];

#[test]
fn polish_clamps_rho_and_each_wrench_axis() {
    let (b, c) = (bounds(), constraints(false));
    let mut x = cmd(0.7, &[0.0, 0.0], [-2.0, 0.5, 9.0, -1.0, 0.0, -7.0], ALL);
    polish(&mut x, &b, &c, false);
    assert_eq!(x.rho, 0.5);
    assert_eq!(
        x.w_ref,
        Vector6::new(-1.0, 0.5, 3.0, -1.0, 0.0, -6.0),
        "each axis into ±its bound, inside values kept"
    );
    let mut x = cmd(-3.0, &[0.0, 0.0], [0.0; 6], ALL);
    polish(&mut x, &b, &c, false);
    assert_eq!(x.rho, 0.1);
}

#[test]
fn polish_shrinks_delta_perp_radially_or_clamps_it_per_component() {
    let (b, c) = (bounds(), constraints(false));
    // ‖(0.3, 0.4)‖ = 0.5 > 0.25: scaled by 0.5.
    let mut x = cmd(0.2, &[0.3, -0.4], [0.0; 6], ALL);
    polish(&mut x, &b, &c, false);
    assert!((x.delta_perp[0] - 0.15).abs() < 1e-15 && (x.delta_perp[1] + 0.2).abs() < 1e-15);
    // Inside the ball: unchanged.
    let mut x = cmd(0.2, &[0.03, -0.04], [0.0; 6], ALL);
    polish(&mut x, &b, &c, false);
    assert_eq!(x.delta_perp.as_slice(), &[0.03, -0.04]);
    // An infinite norm: no direction to keep, δ⊥ = 0.
    let mut x = cmd(0.2, &[f64::INFINITY, 0.1], [0.0; 6], ALL);
    polish(&mut x, &b, &c, false);
    assert_eq!(x.delta_perp.as_slice(), &[0.0, 0.0]);
    // The box: each component into ±0.25, the others kept.
    let mut x = cmd(0.2, &[0.3, -0.4, -0.1, 0.2], [0.0; 6], ALL);
    polish(&mut x, &b, &c, true);
    assert_eq!(x.delta_perp.as_slice(), &[0.25, -0.25, -0.1, 0.2]);
}

#[test]
fn polish_scales_the_tangential_force_into_the_friction_cone() {
    let (b, c) = (
        TickBounds {
            w_max: Vector6::from_element(10.0),
            ..bounds()
        },
        constraints(true),
    );
    // W_n = 4: cap μ W_n = 2; ‖(3, 4)‖ = 5 → scaled by 0.4.
    let mut x = cmd(0.2, &[0.0, 0.0], [3.0, -4.0, 4.0, 1.0, 0.0, 0.0], ALL);
    polish(&mut x, &b, &c, false);
    assert!((x.w_ref[0] - 1.2).abs() < 1e-12 && (x.w_ref[1] + 1.6).abs() < 1e-12);
    assert_eq!((x.w_ref[2], x.w_ref[3]), (4.0, 1.0));
    // Inside the cone: unchanged.
    let mut x = cmd(0.2, &[0.0, 0.0], [1.2, -1.5, 4.0, 0.0, 0.0, 0.0], ALL);
    polish(&mut x, &b, &c, false);
    assert_eq!((x.w_ref[0], x.w_ref[1], x.w_ref[2]), (1.2, -1.5, 4.0));
    // A pulling normal force becomes 0, and with it the tangential force.
    let mut x = cmd(0.2, &[0.0, 0.0], [1.0, 1.0, -3.0, 0.0, 0.0, 0.0], ALL);
    polish(&mut x, &b, &c, false);
    assert_eq!((x.w_ref[0], x.w_ref[1], x.w_ref[2]), (0.0, 0.0, 0.0));
}

#[test]
fn satisfies_accepts_a_feasible_command_and_the_slack_of_tol() {
    let (b, c) = (bounds(), constraints(false));
    let ok = cmd(
        0.3,
        &[0.1, -0.1],
        [0.5, -1.0, 0.0, 0.0, 0.0, 0.0],
        [true, true, false, false, false, false],
    );
    assert!(satisfies(&ok, &b, &c, false, TOL));
    let h = 0.5 * TOL;
    // Just outside each bound by less than tol.
    let edge = [
        cmd(0.1 - h, &[0.0, 0.0], [0.0; 6], ALL),
        cmd(0.5 + h, &[0.0, 0.0], [0.0; 6], ALL),
        cmd(0.3, &[0.25 + h, 0.0], [0.0; 6], ALL),
        cmd(0.3, &[0.0; 2], [0.0, 2.0 + h, 0.0, 0.0, 0.0, 0.0], ALL),
        cmd(0.3, &[0.0; 2], [0.0, 0.0, 0.0, 0.0, 0.0, -6.0 - h], ALL),
    ];
    for x in &edge {
        assert!(satisfies(x, &b, &c, false, TOL), "{x:?}");
    }
    let x = cmd(0.3, &[0.25 + h, -0.25 - h], [0.0; 6], ALL);
    assert!(satisfies(&x, &b, &c, true, TOL), "the box, per component");
}

#[test]
fn satisfies_refuses_each_violation_alone() {
    let (b, c) = (bounds(), constraints(false));
    let t = 2.0 * TOL;
    let bad = [
        ("rho low", cmd(0.1 - t, &[0.0, 0.0], [0.0; 6], ALL)),
        ("rho high", cmd(0.5 + t, &[0.0, 0.0], [0.0; 6], ALL)),
        ("disc", cmd(0.3, &[0.2, 0.2], [0.0; 6], ALL)),
        ("disc edge", cmd(0.3, &[0.25 + t, 0.0], [0.0; 6], ALL)),
        (
            "wrench",
            cmd(0.3, &[0.0; 2], [0.0, 2.0 + t, 0.0, 0.0, 0.0, 0.0], ALL),
        ),
        (
            "wrench low",
            cmd(0.3, &[0.0; 2], [0.0, 0.0, 0.0, 0.0, 0.0, -6.0 - t], ALL),
        ),
        (
            "unselected",
            cmd(
                0.3,
                &[0.0; 2],
                [0.0, 0.0, 0.0, 1e-6, 0.0, 0.0],
                [true, true, true, false, true, true],
            ),
        ),
        ("rho NaN", cmd(f64::NAN, &[0.0, 0.0], [0.0; 6], ALL)),
    ];
    for (what, x) in &bad {
        assert!(!satisfies(x, &b, &c, false, TOL), "{what}: {x:?}");
    }
    // The box: one component past r_max + tol is refused, while the disc check of the same
    // point would be its norm.
    let x = cmd(0.3, &[0.25 + t, 0.0], [0.0; 6], ALL);
    assert!(!satisfies(&x, &b, &c, true, TOL));
    let inside_box = cmd(0.3, &[0.2, 0.2], [0.0; 6], ALL);
    assert!(satisfies(&inside_box, &b, &c, true, TOL));
}

#[test]
fn satisfies_checks_the_friction_cone_at_its_edge() {
    let b = TickBounds {
        w_max: Vector6::from_element(10.0),
        ..bounds()
    };
    let c = constraints(true);
    // W_n = 4, μ = 0.5: ‖W_t‖ ≤ 2 (+ tol).
    let w = |wt: f64| {
        cmd(
            0.3,
            &[0.0, 0.0],
            [0.6 * wt, 0.8 * wt, 4.0, 0.0, 0.0, 0.0],
            ALL,
        )
    };
    assert!(satisfies(&w(2.0), &b, &c, false, TOL));
    assert!(satisfies(&w(2.0 + 0.5 * TOL), &b, &c, false, TOL));
    assert!(!satisfies(&w(2.0 + 2.0 * TOL), &b, &c, false, TOL));
    assert!(!satisfies(&w(3.0), &b, &c, false, TOL));
    // Without the cone the same force is feasible.
    assert!(satisfies(&w(3.0), &b, &constraints(false), false, TOL));
}

#[test]
fn satisfies_refuses_non_finite_entries_even_under_infinite_bounds() {
    let b = TickBounds {
        rho_lo: f64::NEG_INFINITY,
        rho_hi: f64::INFINITY,
        r_max: f64::INFINITY,
        w_max: Vector6::from_element(f64::INFINITY),
    };
    let c = constraints(false);
    let huge = cmd(1e300, &[1e300, 0.0], [1e300; 6], ALL);
    assert!(satisfies(&huge, &b, &c, false, TOL));
    for x in [
        cmd(f64::INFINITY, &[0.0, 0.0], [0.0; 6], ALL),
        cmd(0.0, &[0.0, f64::INFINITY], [0.0; 6], ALL),
        cmd(
            0.0,
            &[0.0, 0.0],
            [0.0, 0.0, f64::NEG_INFINITY, 0.0, 0.0, 0.0],
            ALL,
        ),
    ] {
        assert!(!satisfies(&x, &b, &c, false, TOL), "{x:?}");
        assert!(!satisfies(&x, &b, &c, true, TOL), "{x:?}");
    }
}

fn cartesian() -> Cartesian {
    let params = CartesianParams {
        max_delta_perp: 0.01,
        ..Default::default()
    };
    Cartesian::new(&Isometry3::identity(), &params).unwrap()
}

fn surface() -> Surface {
    table(&SurfaceParams::default())
}

/// `Limits::max_delta_perp` (a disc for the QP) far below the manifolds' own bounds (a box for
/// the box projector), so the two projectors give different δ⊥.
fn limits() -> Limits {
    Limits {
        max_delta_perp: 0.001,
        ..Limits::default()
    }
}

#[test]
fn box_projector_begin_keeps_finite_entries_and_zeroes_the_others() {
    let m = cartesian();
    let mut p = BoxProjector::new();
    p.begin(&cmd(
        0.01,
        &[0.004, f64::NAN],
        [5.0, f64::INFINITY, 0.0, 0.0, 0.0, 0.0],
        [true, true, false, false, false, false],
    ));
    // A raw command of NaNs takes every value from the previous (begun) command.
    let raw = cmd(
        f64::NAN,
        &[f64::NAN, f64::NAN],
        [f64::NAN, f64::NAN, 0.0, 0.0, 0.0, 0.0],
        [true, true, false, false, false, false],
    );
    let out = p.project(&raw, &m, &limits(), None, 0.02);
    assert!(!out.fell_back);
    assert_eq!(out.command.rho, 0.01);
    assert_eq!(out.command.delta_perp.as_slice(), &[0.004, 0.0]);
    assert_eq!((out.command.w_ref[0], out.command.w_ref[1]), (5.0, 0.0));
    assert_eq!(p.failures(), 0);
}

#[test]
fn the_measured_rho_is_the_monotone_floor() {
    let (m, limits) = monotone_rotation();
    assert_eq!(limits.max_rho_rate, 0.5);
    // The target leads the handle (0.7 vs 0.65) and the network asks for ρ = 0: the target
    // comes back to the handle, not to the rate bound (0.7 − 0.5·0.2 = 0.6) nor to 0.
    let measured = m.embed(0.65, &DVector::zeros(1));
    let floor = m.chart(&measured).0;
    assert!((floor - 0.65).abs() < 1e-9);
    let ask = cmd(0.0, &[0.0], [0.0; 6], [false; 6]);
    let mut qp = QpProjector::new(QpConfig::default());
    let mut bp = BoxProjector::new();
    for p in [&mut qp as &mut dyn Projector, &mut bp] {
        p.begin(&cmd(0.7, &[0.0], [0.0; 6], [false; 6]));
        let out = p.project(&ask, &m, &limits, Some(&measured), 0.2);
        assert!(!out.fell_back);
        assert!(
            (out.command.rho - floor).abs() < 1e-6,
            "{}",
            out.command.rho
        );
    }
}

/// A QP that always stops at its iteration limit: every tick falls back.
fn failing() -> QpConfig {
    QpConfig {
        tol: 1e-14,
        max_iter: 1,
        ..QpConfig::default()
    }
}

#[test]
fn a_fallback_without_a_usable_previous_command_is_the_initial_command() {
    let m = surface();
    let raw = cmd(0.02, &[0.1, -0.2], [4.0, 1.0, 5.0, 0.1, 0.0, 0.0], ALL);
    let initial = cmd(0.0, &[0.0, 0.0], [0.0; 6], [false; 6]);
    // No `begin`.
    let mut p = QpProjector::new(failing());
    let out = p.project(&raw, &m, &limits(), None, 0.02);
    assert!(out.fell_back);
    assert_eq!(out.command, initial);
    // A previous command of the wrong transverse dimension (1, the surface's is 2) is not used.
    let mut p = QpProjector::new(failing());
    p.begin(&cmd(0.01, &[0.001], [0.0; 6], [false; 6]));
    let out = p.project(&raw, &m, &limits(), None, 0.02);
    assert!(out.fell_back);
    assert_eq!(out.command, initial);
}

#[test]
fn manifold_projector_dispatches_per_manifold_or_always_to_the_box() {
    let raw = cmd(
        0.01,
        &[0.02, 0.02],
        [1.0, 0.0, 2.0, 0.0, 0.0, 0.0],
        [true, false, true, false, false, false],
    );
    let cart = cartesian();
    let surf = surface();
    let manifolds: [&dyn InteractionManifold; 2] = [&cart, &surf];
    for m in manifolds {
        let start = cmd(0.0, &[0.0, 0.0], [0.0; 6], [false; 6]);
        let run = |p: &mut dyn Projector| {
            p.begin(&start);
            p.project(&raw, m, &limits(), None, 0.02)
        };
        let by_box = run(&mut BoxProjector::new());
        let by_qp = run(&mut QpProjector::new(QpConfig::default()));
        assert_ne!(
            by_box.command.delta_perp,
            by_qp.command.delta_perp,
            "{}: the test needs the two projectors to differ",
            m.name()
        );
        let expected = if m.name() == "cartesian" {
            &by_box
        } else {
            &by_qp
        };
        let per_manifold = run(&mut ManifoldProjector::new(QpConfig::default()));
        assert_eq!(&per_manifold, expected, "{}", m.name());
        let boxed = run(&mut ManifoldProjector::boxed());
        assert_eq!(boxed, by_box, "{}: box-clamp", m.name());
    }
}

#[test]
fn manifold_projector_begins_both_projectors_and_counts_the_qp_failures() {
    let m = surface();
    let safe = cmd(0.002, &[0.0005, 0.0], [0.0; 6], [false; 6]);
    let raw = cmd(0.5, &[0.1, -0.2], [4.0, 1.0, 5.0, 0.1, 0.0, 0.0], ALL);
    let mut p = ManifoldProjector::new(failing());
    p.begin(&safe);
    let out = p.project(&raw, &m, &limits(), None, 0.02);
    assert!(out.fell_back);
    assert_eq!(out.command, safe);
    assert_eq!(p.failures(), 1);
    p.project(&raw, &m, &limits(), None, 0.02);
    assert_eq!(p.failures(), 2);
    // The box projector is begun too: a raw ρ of NaN keeps the begun ρ.
    let mut p = ManifoldProjector::boxed();
    p.begin(&safe);
    let nan = cmd(f64::NAN, &[0.0, 0.0], [0.0; 6], [false; 6]);
    let out = p.project(&nan, &m, &limits(), None, 0.02);
    assert_eq!(out.command.rho, 0.002);
    assert_eq!(p.failures(), 0);
}

#[test]
fn the_qp_projector_counts_solves_iterations_and_fallbacks_and_keeps_the_last_safe_command() {
    let m = surface();
    // Infeasible in δ⊥ (the 1 mm disc of `limits`) and in the wrench: every tick projects.
    let raw = cmd(0.02, &[0.1, -0.2], [4.0, 1.0, 5.0, 0.1, 0.0, 0.0], ALL);
    let mut p = QpProjector::new(QpConfig::default());
    p.begin(&cmd(0.0, &[0.0, 0.0], [0.0; 6], [false; 6]));
    assert!(p.last_safe().is_some(), "begin sets the last safe command");
    let mut last = None;
    for _ in 0..3 {
        let out = p.project(&raw, &m, &limits(), None, 0.02);
        assert!(!out.fell_back);
        last = Some(out.command);
    }
    assert_eq!(p.solves(), 3);
    assert_eq!(p.fallbacks(), 0);
    // An interior-point solve takes several iterations; one each would be a miscount.
    assert!(p.iterations() >= 6, "{} iterations", p.iterations());
    assert_eq!(p.last_safe(), last.as_ref());
    // The solver's answer is checked against the exact projection: they agree closely, but
    // not bit for bit (an interior-point solution), so the recorded gap is above 0.
    let st = p.stats();
    assert!(st.max_gap > 0.0 && st.max_gap < 1e-3, "{st:?}");
    let dbg = format!("{p:?}");
    assert!(
        dbg.contains("QpProjector") && dbg.contains("cached_structures"),
        "{dbg}"
    );
    // Every tick of a solver stopped at its iteration limit falls back, and is counted.
    let mut f = QpProjector::new(failing());
    f.begin(&cmd(0.0, &[0.0, 0.0], [0.0; 6], [false; 6]));
    for _ in 0..2 {
        assert!(f.project(&raw, &m, &limits(), None, 0.02).fell_back);
    }
    assert_eq!((f.solves(), f.fallbacks(), f.stats().fallbacks), (2, 2, 2));
}

/// A surface whose friction cone names invalid axes (the shipped manifolds refuse such axes at
/// construction, so only a user's manifold can hand them to the projection).
struct BadAxes(Surface, [usize; 2]);

impl InteractionManifold for BadAxes {
    fn name(&self) -> &str {
        "bad-axes"
    }
    fn transverse_dim(&self) -> usize {
        self.0.transverse_dim()
    }
    fn chart(&self, pose: &hire_core::Pose) -> (f64, DVector<f64>) {
        self.0.chart(pose)
    }
    fn embed(&self, rho: f64, delta_perp: &DVector<f64>) -> hire_core::Pose {
        self.0.embed(rho, delta_perp)
    }
    fn task_frame(&self, rho: f64) -> Isometry3<f64> {
        self.0.task_frame(rho)
    }
    fn constraints(&self) -> ManifoldConstraints {
        let mut c = self.0.constraints();
        let f = c
            .friction
            .as_mut()
            .expect("the surface has a friction cone");
        f.tangential_axes = self.1;
        c
    }
}

#[test]
fn one_qp_projector_serves_manifolds_of_other_transverse_dimensions_without_falling_back() {
    // Cartesian (δ⊥ of 2) and rotation (δ⊥ of 1) have the same QP structure (no friction
    // cone, no zero wrench axis), so only the manifold's signature tells their solvers apart.
    let cart = cartesian();
    let (rot, rot_limits) = monotone_rotation();
    let mut p = QpProjector::new(QpConfig::default());
    let mut ticks = 0;
    for round in 0..2 {
        p.begin(&cmd(0.0, &[0.0, 0.0], [0.0; 6], [false; 6]));
        let raw = cmd(0.002, &[0.1, -0.2], [4.0, 1.0, 5.0, 0.1, 0.0, 0.0], ALL);
        for _ in 0..2 {
            let out = p.project(&raw, &cart, &limits(), None, 0.02);
            assert!(!out.fell_back, "cartesian, round {round}");
            assert_eq!(out.command.delta_perp.len(), 2);
            ticks += 1;
        }
        p.begin(&cmd(0.0, &[0.0], [0.0; 6], [false; 6]));
        let raw = cmd(0.002, &[0.3], [40.0, 1.0, 5.0, 0.1, 0.0, 0.0], ALL);
        for _ in 0..2 {
            let out = p.project(&raw, &rot, &rot_limits, None, 0.02);
            assert!(!out.fell_back, "rotation, round {round}");
            assert_eq!(out.command.delta_perp.len(), 1);
            assert!(out.command.delta_perp[0].abs() <= rot_limits.max_delta_perp + 1e-9);
            ticks += 1;
        }
    }
    assert_eq!((p.solves(), p.fallbacks()), (ticks, 0));
    assert!(p.stats().max_gap < 1e-3, "{:?}", p.stats());
}

#[test]
fn a_friction_cone_with_invalid_axes_allows_no_force_and_the_qp_agrees_with_the_exact_projection() {
    // A repeated axis and an axis that is not a force axis: no cone can be built, so no force
    // is allowed at all (as the exact projection does), and the QP's answer must not be
    // rejected against it.
    for axes in [[2, 1], [0, 4]] {
        let m = BadAxes(surface(), axes);
        let mut p = QpProjector::new(QpConfig::default());
        p.begin(&cmd(0.0, &[0.0, 0.0], [0.0; 6], [false; 6]));
        let raw = cmd(0.002, &[0.0005, 0.0], [0.5, -0.4, 3.0, 0.1, 0.0, 0.0], ALL);
        for _ in 0..2 {
            let out = p.project(&raw, &m, &limits(), None, 0.02);
            assert!(!out.fell_back, "axes {axes:?}");
            for i in 0..3 {
                assert!(
                    out.command.w_ref[i].abs() < 1e-6,
                    "axes {axes:?}: {:?}",
                    out.command
                );
            }
            assert!(
                (out.command.w_ref[3] - 0.1).abs() < 1e-4,
                "{:?}",
                out.command
            );
        }
        assert_eq!(p.fallbacks(), 0);
    }
}
