//! Small geometric helpers shared by manifolds, fitting and the controller (SI units).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Whether all three components are finite.
pub(crate) fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// `v / ‖v‖`, or `None` when `v` is (nearly) zero or non-finite.
pub(crate) fn unit(v: &Vector3<f64>) -> Option<Vector3<f64>> {
    let n = v.norm();
    (n.is_finite() && n > 1e-12).then(|| v / n)
}

/// A unit vector orthogonal to the unit vector `z`, as close as possible to `hint` (then to the
/// world x and y axes when `hint` is nearly parallel to `z`).
pub(crate) fn orthogonal_to(z: &Vector3<f64>, hint: &Vector3<f64>) -> Vector3<f64> {
    for h in [*hint, Vector3::x(), Vector3::y(), Vector3::z()] {
        let p = h - z * z.dot(&h);
        if p.norm() > 1e-3 {
            return p.normalize();
        }
    }
    // Unreachable for a unit z: one of x, y, z has a component orthogonal to it.
    Vector3::x()
}

/// The rotation whose columns are the right-handed orthonormal axes `x`, `y = z × x`, `z`.
pub(crate) fn frame_from_zx(z: &Vector3<f64>, x: &Vector3<f64>) -> UnitQuaternion<f64> {
    let y = z.cross(x);
    let m = Matrix3::from_columns(&[*x, y, *z]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// Whether a unit quaternion is finite.
pub(crate) fn finite_quat(q: &UnitQuaternion<f64>) -> bool {
    q.coords.iter().all(|x| x.is_finite())
}
