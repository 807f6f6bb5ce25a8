//! Conversions between hire-core's nalgebra `f64` types and rapier's glam `f32` types.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose as GPose, Rotation as GRot, Vector as GVec};

/// nalgebra vector (m) → glam vector.
pub fn v_to_g(v: &Vector3<f64>) -> GVec {
    GVec::new(v.x as f32, v.y as f32, v.z as f32)
}

/// glam vector → nalgebra vector.
pub fn v_from_g(v: GVec) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

/// nalgebra unit quaternion → glam quaternion.
pub fn q_to_g(q: &UnitQuaternion<f64>) -> GRot {
    GRot::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize()
}

/// glam quaternion → nalgebra unit quaternion.
pub fn q_from_g(q: GRot) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(
        q.w as f64, q.x as f64, q.y as f64, q.z as f64,
    ))
}

/// nalgebra isometry → glam pose.
pub fn iso_to_g(p: &Isometry3<f64>) -> GPose {
    GPose::from_parts(v_to_g(&p.translation.vector), q_to_g(&p.rotation))
}

/// glam pose → nalgebra isometry.
pub fn iso_from_g(p: &GPose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(v_from_g(p.translation)),
        q_from_g(p.rotation),
    )
}

/// A pose from a position and a rotation vector (axis·angle, rad).
pub fn iso(x: f64, y: f64, z: f64, rx: f64, ry: f64, rz: f64) -> Isometry3<f64> {
    Isometry3::new(Vector3::new(x, y, z), Vector3::new(rx, ry, rz))
}
