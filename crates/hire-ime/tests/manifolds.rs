//! Chart/embed round trips, task frames and plugin construction of every manifold.

mod common;

use common::*;
use hire_core::config::PartConfig;
use hire_core::registry::ManifoldPlugin;
use hire_core::InteractionManifold;
use hire_ime::manifolds::*;
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

fn pose_close(a: &Isometry3<f64>, b: &Isometry3<f64>, tol: f64) -> bool {
    (a.translation.vector - b.translation.vector).norm() < tol
        && a.rotation.angle_to(&b.rotation) < tol
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// chart(embed(ρ, δ⊥)) == (ρ, δ⊥) for every feasible (ρ, δ⊥) on every manifold.
    #[test]
    fn chart_of_embed_is_identity(m in any_manifold(), u in 0.0f64..1.0, d in vec3(1.0)) {
        let m = m.m();
        let c = m.constraints();
        let rho = c.rho_min + u * (c.rho_max - c.rho_min);
        let dim = m.transverse_dim();
        let mut dp = DVector::from_fn(dim, |i, _| d[i]);
        if dp.norm() > 1.0 { dp /= dp.norm(); }
        dp *= c.max_delta_perp;
        let (rho2, dp2) = m.chart(&m.embed(rho, &dp));
        prop_assert!((rho2 - rho).abs() < 1e-9, "{}: rho {} -> {}", m.name(), rho, rho2);
        prop_assert_eq!(dp2.len(), dim);
        prop_assert!((dp2 - &dp).norm() < 1e-9, "{}: delta_perp changed", m.name());
    }

    /// embed(chart(p)) == p for poses on the manifold, constructed without the manifold's own
    /// embedding: any position with the entry orientation for the flat charts.
    #[test]
    fn embed_of_chart_is_identity_flat(p in pose(), n in unit_vec(), q in vec3(0.02), kind in 0usize..3) {
        let m: Box<dyn InteractionManifold> = match kind {
            0 => Box::new(Surface::new(p.translation.vector, n, p.rotation, &SurfaceParams::default()).unwrap()),
            1 => Box::new(Insertion::new(p.translation.vector, n, p.rotation, &InsertionParams::default()).unwrap()),
            _ => Box::new(Cartesian::new(&p, &CartesianParams::default()).unwrap()),
        };
        let on = Isometry3::from_parts(Translation3::from(p.translation.vector + q), p.rotation);
        let (rho, dp) = m.chart(&on);
        prop_assert!(pose_close(&m.embed(rho, &dp), &on, 1e-9));
    }

    /// embed(chart(p)) == p on the rotation manifold, for poses at the entry height on a circle
    /// near the nominal radius, orientation fixed or turned with the angle.
    #[test]
    fn embed_of_chart_is_identity_rotation(
        p in pose(), n in unit_vec(), r in 0.02f64..0.1, h in -0.05f64..0.05,
        theta in 0.0f64..1.6, dr in -0.003f64..0.003, cw in any::<bool>(), follow in any::<bool>(),
    ) {
        let u = hire_ime_test_orth(&n);
        let pivot = p.translation.vector - u * r - n * h;
        let params = RotationParams {
            orientation: if follow { ToolOrientation::Follow } else { ToolOrientation::Fixed },
            ..RotationParams::default()
        };
        let sigma = if cw { -1.0 } else { 1.0 };
        let m = Rotation::new(pivot, n, if cw { Turn::Cw } else { Turn::Ccw }, &p, &params).unwrap();
        let ang = sigma * theta;
        let radial = u * ang.cos() + n.cross(&u) * ang.sin();
        let pos = pivot + n * h + radial * (r + dr);
        let rot = if follow { UnitQuaternion::from_scaled_axis(n * ang) * p.rotation } else { p.rotation };
        let on = Isometry3::from_parts(Translation3::from(pos), rot);
        let (rho, dp) = m.chart(&on);
        prop_assert!((rho - theta).abs() < 1e-9, "rho {} vs angle {}", rho, theta);
        prop_assert!((dp[0] - dr).abs() < 1e-9);
        prop_assert!(pose_close(&m.embed(rho, &dp), &on, 1e-9));
    }

    /// Task frames are proper rotations, and their origin is the embedded nominal point.
    #[test]
    fn task_frames_are_right_handed(m in any_manifold(), u in 0.0f64..1.0) {
        let m = m.m();
        let c = m.constraints();
        let rho = c.rho_min + u * (c.rho_max - c.rho_min);
        let f = m.task_frame(rho);
        let r = f.rotation.to_rotation_matrix();
        prop_assert!((r.matrix().determinant() - 1.0).abs() < 1e-9);
        prop_assert!((r.matrix().transpose() * r.matrix() - nalgebra::Matrix3::identity()).norm() < 1e-9);
        let nominal = m.embed(rho, &DVector::zeros(m.transverse_dim()));
        prop_assert!((f.translation.vector - nominal.translation.vector).norm() < 1e-9);
    }
}

#[test]
fn surface_task_frame_presses_into_the_surface() {
    let s = Surface::new(
        Vector3::zeros(),
        Vector3::z(),
        UnitQuaternion::identity(),
        &SurfaceParams::default(),
    )
    .unwrap();
    let z = s.task_frame(0.0).rotation * Vector3::z();
    assert!(
        (z + Vector3::z()).norm() < 1e-12,
        "task z must point into the surface"
    );
    let f = s
        .constraints()
        .friction
        .expect("surfaces carry a friction cone");
    assert_eq!(f.normal_axis, 2);
    // Unloading moves away from the surface.
    assert!(s.embed(0.01, &DVector::zeros(2)).translation.z > 0.0);
}

#[test]
fn rotation_task_frame_points_along_increasing_rho() {
    for turn in [Turn::Ccw, Turn::Cw] {
        let entry = Isometry3::translation(0.05, 0.0, 0.0);
        let m = Rotation::new(
            Vector3::zeros(),
            Vector3::z(),
            turn,
            &entry,
            &RotationParams::default(),
        )
        .unwrap();
        let x = m.task_frame(0.3).rotation * Vector3::x();
        let dp = (m.embed(0.301, &DVector::zeros(1)).translation.vector
            - m.embed(0.3, &DVector::zeros(1)).translation.vector)
            .normalize();
        assert!(
            (x - dp).norm() < 1e-3,
            "{turn:?}: x = {x:?}, motion = {dp:?}"
        );
        let z = m.task_frame(0.3).rotation * Vector3::z();
        assert!(
            (z + Vector3::z()).norm() < 1e-12,
            "z presses into the plate"
        );
    }
}

#[test]
fn manifolds_build_from_the_registry() {
    let e = entry(
        Isometry3::translation(0.4, 0.0, 0.2),
        Vector3::new(0.0, 0.0, 3.0),
    );
    for (text, name, dim) in [
        ("type = \"surface\"", "surface", 2),
        (
            "type = \"insertion\"\naxis_source = \"config\"\naxis = [0.0, 0.0, -1.0]",
            "insertion",
            2,
        ),
        (
            "type = \"rotation\"\npivot_offset = [0.03, 0.0, 0.0]",
            "rotation",
            1,
        ),
        ("type = \"cartesian\"", "cartesian", 2),
    ] {
        let m = ManifoldPlugin::build(&PartConfig::parse(text).unwrap(), &e).unwrap();
        assert_eq!(m.name(), name);
        assert_eq!(m.transverse_dim(), dim);
        let (rho, dp) = m.chart(&e.tcp_pose);
        assert!(
            rho.abs() < 1e-12 && dp.norm() < 1e-12,
            "{name}: the entry pose is the chart origin"
        );
    }
}

#[test]
fn surface_normal_comes_from_the_contact_wrench() {
    // Tool pointing down (180° about x): a sensed force along tool -z is a world +z reaction.
    let tool = Isometry3::new(
        Vector3::new(0.3, 0.1, 0.05),
        Vector3::new(std::f64::consts::PI, 0.0, 0.0),
    );
    let tilt = Vector3::new(0.2, 0.0, 1.0).normalize();
    let f_tcp = tool.rotation.inverse() * (tilt * 4.0);
    let s = Surface::from_entry(&entry(tool, f_tcp), &SurfaceParams::default()).unwrap();
    assert!((s.normal() - tilt).norm() < 1e-9);
    // A trace below min_normal_force falls back to the configured normal.
    let s = Surface::from_entry(&entry(tool, f_tcp * 0.01), &SurfaceParams::default()).unwrap();
    assert!((s.normal() - Vector3::z()).norm() < 1e-12);
}

#[test]
fn bad_parameters_are_clear_errors() {
    let e = entry(Isometry3::translation(0.4, 0.0, 0.2), Vector3::zeros());
    let build_error = |toml: &str| {
        ManifoldPlugin::build(&PartConfig::parse(toml).unwrap(), &e)
            .err()
            .unwrap()
            .to_string()
    };
    let err = build_error("type = \"surface\"\nmu_typo = 1.0");
    assert!(err.contains("mu_typo"), "{err}");
    let err = build_error("type = \"rotation\"");
    assert!(err.contains("pivot_offset"), "{err}");
    let err = build_error("type = \"rotation\"\npivot_offset = [0.0, 0.0, 0.01]");
    assert!(err.contains("min_radius"), "{err}");
    let bad = SurfaceParams {
        rho_min: 0.1,
        rho_max: 0.0,
        ..SurfaceParams::default()
    };
    assert!(Surface::new(
        Vector3::zeros(),
        Vector3::z(),
        UnitQuaternion::identity(),
        &bad
    )
    .is_err());
    assert!(Surface::new(
        Vector3::zeros(),
        Vector3::zeros(),
        UnitQuaternion::identity(),
        &SurfaceParams::default()
    )
    .is_err());
}
