//! Shared test helpers (included with `mod common;`).
#![allow(dead_code)]

use hire_core::{
    ContactEntry, Frame, ImeCommand, Instant, InteractionManifold, Limits, Wrench, WrenchSample,
};
use hire_ime::manifolds::*;
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use proptest::prelude::*;

pub fn vec3(r: f64) -> impl Strategy<Value = Vector3<f64>> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

pub fn unit_vec() -> impl Strategy<Value = Vector3<f64>> {
    vec3(1.0)
        .prop_filter("non-zero", |v| v.norm() > 0.1)
        .prop_map(|v| v.normalize())
}

pub fn rotation() -> impl Strategy<Value = UnitQuaternion<f64>> {
    vec3(3.0).prop_map(UnitQuaternion::from_scaled_axis)
}

pub fn pose() -> impl Strategy<Value = Isometry3<f64>> {
    (vec3(1.0), rotation()).prop_map(|(t, r)| Isometry3::from_parts(Translation3::from(t), r))
}

pub fn entry(pose: Isometry3<f64>, force_tcp: Vector3<f64>) -> ContactEntry {
    ContactEntry {
        t: Instant::from_micros(1_000_000),
        tcp_pose: pose,
        trace: (0..5)
            .map(|i| WrenchSample {
                t: Instant::from_micros(960_000 + 10_000 * i),
                wrench: Wrench::new(Frame::Tcp, force_tcp, Vector3::zeros()),
            })
            .collect(),
    }
}

/// One of each manifold, built from random geometry.
#[derive(Debug, Clone)]
pub enum AnyM {
    S(Surface),
    I(Insertion),
    R(Rotation),
    C(Cartesian),
}

impl AnyM {
    pub fn m(&self) -> &dyn hire_core::InteractionManifold {
        match self {
            AnyM::S(m) => m,
            AnyM::I(m) => m,
            AnyM::R(m) => m,
            AnyM::C(m) => m,
        }
    }
}

pub fn any_manifold() -> impl Strategy<Value = AnyM> {
    (
        0usize..5,
        pose(),
        unit_vec(),
        0.02f64..0.1,
        vec3(0.05),
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(|(kind, p, n, r, off, cw, follow)| -> AnyM {
            match kind {
                0 => AnyM::S(
                    Surface::new(
                        p.translation.vector,
                        n,
                        p.rotation,
                        &SurfaceParams::default(),
                    )
                    .unwrap(),
                ),
                1 => AnyM::I(
                    Insertion::new(
                        p.translation.vector,
                        n,
                        p.rotation,
                        &InsertionParams::default(),
                    )
                    .unwrap(),
                ),
                2 | 3 => {
                    // Pivot at distance r from the entry, in the plate plane, plus an axial offset.
                    let u = hire_ime_test_orth(&n);
                    let pivot = p.translation.vector - u * r + n * off.z;
                    let params = RotationParams {
                        orientation: if follow {
                            ToolOrientation::Follow
                        } else {
                            ToolOrientation::Fixed
                        },
                        ..RotationParams::default()
                    };
                    let turn = if cw { Turn::Cw } else { Turn::Ccw };
                    AnyM::R(Rotation::new(pivot, n, turn, &p, &params).unwrap())
                }
                _ => AnyM::C(Cartesian::new(&p, &CartesianParams::default()).unwrap()),
            }
        })
}

pub fn hire_ime_test_orth(n: &Vector3<f64>) -> Vector3<f64> {
    let h = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    (h - n * n.dot(&h)).normalize()
}

/// The measured-floor tests' set-up: a monotone rotation (a counter-clockwise turn about z
/// through the origin, entered 3 cm out on x, default parameters) and limits with
/// `max_rho_rate` = 0.5.
pub fn monotone_rotation() -> (Rotation, Limits) {
    let entry = Isometry3::translation(0.03, 0.0, 0.0);
    let m = Rotation::new(
        Vector3::zeros(),
        Vector3::z(),
        Turn::Ccw,
        &entry,
        &RotationParams::default(),
    )
    .unwrap();
    assert!(m.constraints().monotone);
    let limits = Limits {
        max_rho_rate: 0.5,
        ..Limits::default()
    };
    (m, limits)
}

/// The command at the chart origin of `m` with no force axis (a projector's `begin`).
pub fn start(m: &dyn InteractionManifold) -> ImeCommand {
    ImeCommand {
        rho: 0.0,
        delta_perp: DVector::zeros(m.transverse_dim()),
        w_ref: Vector6::zeros(),
        s: [false; 6],
    }
}

/// A table: a surface touched 10 cm above the world origin, normal up, the tool upright.
pub fn table(params: &SurfaceParams) -> Surface {
    let e = Isometry3::translation(0.0, 0.0, 0.1);
    Surface::new(e.translation.vector, Vector3::z(), e.rotation, params).unwrap()
}

/// A socket entered 10 cm above the world origin, straight down, the tool upright, default
/// parameters.
pub fn socket_below() -> Insertion {
    let e = Isometry3::translation(0.0, 0.0, 0.1);
    Insertion::new(
        e.translation.vector,
        -Vector3::z(),
        e.rotation,
        &InsertionParams::default(),
    )
    .unwrap()
}
