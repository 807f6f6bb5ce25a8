//! The interaction frame: an instantaneous local basis whose axes split force regulation from
//! motion (Force Policy's central object), as a rotation relative to the TCP frame.
//!
//! The network predicts it in the continuous 6-D representation (the first two columns of the
//! rotation matrix, Zhou et al. 2019), decoded by Gram–Schmidt ([`rot_from_6d`]); the frame's
//! origin is the TCP (Force Policy recovers the interaction *orientation*, not the contact
//! point).
//!
//! Targets from demonstrations ([`interaction_frame_target`]): where the expert regulates a
//! wrench (some selection axis set), its command frame *is* the interaction frame; in pure
//! motion contact, the frame is recovered from the contact geometry: `z` along the sensed
//! contact force (TCP frame), `x` the TCP `x` axis made orthogonal to it; without a measurable
//! contact force the TCP frame itself.
//!
//! ```
//! use hire_baselines::force_policy::frame::{rot_from_6d, rot_to_6d};
//! use nalgebra::{UnitQuaternion, Vector3};
//! let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -1.2, 0.5));
//! let back = rot_from_6d(&rot_to_6d(&r)).unwrap();
//! assert!(r.angle_to(&back) < 1e-9);
//! ```

use hire_core::{HybridCommand, RobotState};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Sensed contact force (N) above which the frame is recovered from its direction.
pub const CONTACT_FORCE_N: f64 = 1.0;

/// The first two columns of `r`'s matrix: `[c0x, c0y, c0z, c1x, c1y, c1z]`.
pub fn rot_to_6d(r: &UnitQuaternion<f64>) -> [f64; 6] {
    let m = r.to_rotation_matrix();
    let m = m.matrix();
    [
        m[(0, 0)],
        m[(1, 0)],
        m[(2, 0)],
        m[(0, 1)],
        m[(1, 1)],
        m[(2, 1)],
    ]
}

/// The rotation of a 6-D vector by Gram–Schmidt; `None` if non-finite or degenerate.
pub fn rot_from_6d(v: &[f64; 6]) -> Option<UnitQuaternion<f64>> {
    if !v.iter().all(|x| x.is_finite()) {
        return None;
    }
    let a = Vector3::new(v[0], v[1], v[2]);
    let b = Vector3::new(v[3], v[4], v[5]);
    let x = a.try_normalize(1e-9)?;
    let y = (b - x * x.dot(&b)).try_normalize(1e-9)?;
    let z = x.cross(&y);
    let m = Matrix3::from_columns(&[x, y, z]);
    Some(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(m),
    ))
}

/// A frame (relative to the TCP) whose `z` axis is `normal` (TCP frame) and whose `x` axis is
/// the TCP `x` made orthogonal to it (the TCP `y` where `x` is parallel).
pub fn frame_from_normal(normal: &Vector3<f64>) -> Option<UnitQuaternion<f64>> {
    let z = normal.try_normalize(1e-9)?;
    let mut x = Vector3::x() - z * z.x;
    if x.norm() < 1e-6 {
        x = Vector3::y() - z * z.y;
    }
    let x = x.try_normalize(1e-9)?;
    let y = z.cross(&x);
    Some(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])),
    ))
}

/// The demonstrated interaction frame at one tick, as a rotation relative to the measured TCP
/// frame (see the module docs for the rule).
pub fn interaction_frame_target(expert: &HybridCommand, state: &RobotState) -> UnitQuaternion<f64> {
    let tcp = state.tcp_pose.rotation;
    if expert.force_axes.iter().any(|s| *s) {
        let r = tcp.inverse() * expert.frame.rotation;
        if r.coords.iter().all(|x| x.is_finite()) {
            return r;
        }
    }
    let f = state.wrench_tcp.force();
    if f.iter().all(|x| x.is_finite()) && f.norm() > CONTACT_FORCE_N {
        if let Some(r) = frame_from_normal(&f) {
            return r;
        }
    }
    UnitQuaternion::identity()
}

#[cfg(test)]
mod tests {
    use super::*;
    use hire_core::{Frame, Instant, Wrench};
    use nalgebra::{Isometry3, Translation3};

    fn state(rot: UnitQuaternion<f64>, force_tcp: Vector3<f64>) -> RobotState {
        let mut s = RobotState::at_rest(
            Instant::from_micros(0),
            Isometry3::from_parts(Translation3::new(0.4, 0.1, 0.2), rot),
        );
        s.wrench_tcp = Wrench::new(Frame::Tcp, force_tcp, Vector3::zeros());
        s
    }

    #[test]
    fn six_d_round_trips_and_rejects_degenerate_vectors() {
        for (i, axis) in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(3.0, 0.0, 0.0),
            Vector3::new(0.2, 2.0, -0.7),
        ]
        .iter()
        .enumerate()
        {
            let r = UnitQuaternion::from_scaled_axis(*axis);
            let back = rot_from_6d(&rot_to_6d(&r)).unwrap();
            assert!(r.angle_to(&back) < 1e-9, "case {i}");
        }
        // Gram–Schmidt fixes a non-orthogonal second column.
        let r = rot_from_6d(&[2.0, 0.0, 0.0, 1.0, 1.0, 0.0]).unwrap();
        assert!(r.angle_to(&UnitQuaternion::identity()) < 1e-9);
        assert!(rot_from_6d(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]).is_none());
        assert!(rot_from_6d(&[f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0]).is_none());
    }

    #[test]
    fn force_regulated_target_is_the_expert_frame_relative_to_the_tcp() {
        // A latch-like command: TCP tilted, force frame about the plate normal, z regulated.
        let tcp = UnitQuaternion::from_scaled_axis(Vector3::new(std::f64::consts::PI, 0.0, 0.3));
        let world_frame = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.2, 1.1));
        let mut cmd = HybridCommand::motion(Isometry3::identity(), 1.0);
        cmd.frame = Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.1), world_frame);
        cmd.force_axes = [false, false, true, false, false, false];
        let s = state(tcp, Vector3::new(0.0, 0.0, 3.0));
        let rel = interaction_frame_target(&cmd, &s);
        // Round trip: through the 6-D code and back to the world frame.
        let decoded = rot_from_6d(&rot_to_6d(&rel)).unwrap();
        assert!((tcp * decoded).angle_to(&world_frame) < 1e-9);
    }

    #[test]
    fn motion_contact_recovers_the_frame_from_the_contact_force() {
        let tcp = UnitQuaternion::from_scaled_axis(Vector3::new(0.4, -0.2, 0.0));
        let f = Vector3::new(0.5, -1.0, 2.5);
        let cmd = HybridCommand::motion(Isometry3::identity(), 1.0);
        let rel = interaction_frame_target(&cmd, &state(tcp, f));
        let z = rel * Vector3::z();
        assert!((z - f.normalize()).norm() < 1e-9);
        // The TCP x axis stays in the x–z plane of the recovered frame.
        assert!((rel * Vector3::y()).dot(&Vector3::x()).abs() < 1e-9);
        // No contact force: the TCP frame.
        let free = interaction_frame_target(&cmd, &state(tcp, Vector3::new(0.1, 0.0, 0.2)));
        assert!(free.angle_to(&UnitQuaternion::identity()) < 1e-12);
    }
}
