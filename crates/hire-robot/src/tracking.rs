//! The tracking-error stage: the [`TrackingGuard`] keeps every commanded pose target within
//! [`Limits::max_tracking_error`] (in free space) or [`Limits::max_contact_tracking_error`]
//! (in contact) of the measured TCP pose, and makes a force → motion switch of an axis
//! bumpless.
//!
//! # How it works (every control tick, after the step limiter, before `Limits::clamp`)
//! 1. The error of the target against the measured pose is taken in the command's force frame
//!    `F` (world ← force frame): translation `Rᵀ(p_target − p_meas)` (m), rotation
//!    `Rᵀ log(q_target q_measᵀ)` (rad), one component per axis of `F`.
//! 2. Each axis has an allowance. An axis of `F` that was force-controlled on the previous tick
//!    (in the previous command's frame: more than half of its direction lay in the span of
//!    the previous force axes) and is motion-controlled now starts at allowance 0 — its target
//!    is the measured pose on that axis, so the switch makes no step in the commanded pose
//!    error; the allowance then grows by the axis' `max_twist · dt` per tick up to the bound.
//!    Every other axis (force-controlled ones included, whose target the arm's internal
//!    reference still tracks) has the full bound.
//! 3. Each component is clamped to its allowance, then the translation error to the bound's
//!    `[0]` (Euclidean, m) and the rotation error to its `[1]` (angle, rad). The bound is
//!    `max_contact_tracking_error` while the caller reports contact (the runtime: the latest
//!    F/T sample's force above `contact_force_n`), else `max_tracking_error`. Where anything
//!    was clamped, the target is rebuilt from the measured pose and the clamped error, and
//!    feed-forward twist that would push the error further out along a clamped direction is
//!    removed. Otherwise the command is left untouched (bit-identical).
//!
//! A hold or a non-finite command passes through and restarts the guard (`Limits::clamp`
//! turns non-finite commands into holds; a hold targets the measured pose anyway).
//!
//! ```
//! use hire_core::Limits;
//! use hire_robot::TrackingGuard;
//! use nalgebra::Isometry3;
//! // In contact the bound is max_contact_tracking_error = [0.005 m, 0.04 rad].
//! let limits = Limits::default();
//! let (measured, contact) = (Isometry3::identity(), true);
//! let mut cmd = limits.hold(&Isometry3::translation(0.0, 0.0, -0.0116), 1.0);
//! cmd.hold = false;
//! let mut g = TrackingGuard::default();
//! // Force on x, y, z and a target 11.6 mm below the robot: bounded to 5 mm.
//! cmd.force_axes = [true, true, true, false, false, false];
//! assert!(g.limit(&mut cmd, &measured, contact, &limits, 1e-3));
//! assert!((cmd.pose_target.translation.z + 0.005).abs() < 1e-12);
//! // Every axis to motion: the switch tick's target is the measured pose.
//! cmd.force_axes = [false; 6];
//! cmd.pose_target = Isometry3::translation(0.0, 0.0, -0.0116);
//! assert!(g.limit(&mut cmd, &measured, contact, &limits, 1e-3));
//! assert!(cmd.pose_target.translation.vector.norm() < 1e-12);
//! ```

use hire_core::{BackendCommand, Limits, Pose, Selection};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

/// The stateful tracking-error bound with bumpless force → motion transfer (module docs).
#[derive(Debug, Clone)]
pub struct TrackingGuard {
    /// Force axes and frame rotation (world ← force frame) of the last command seen.
    prev: Option<(Selection, UnitQuaternion<f64>)>,
    /// Per-axis allowance of the force frame (m ×3, rad ×3); `∞` = the full bound.
    allow: [f64; 6],
}

impl Default for TrackingGuard {
    fn default() -> Self {
        TrackingGuard {
            prev: None,
            allow: [f64::INFINITY; 6],
        }
    }
}

fn finite_pose(p: &Pose) -> bool {
    p.translation.vector.iter().all(|x| x.is_finite())
        && p.rotation.coords.iter().all(|x| x.is_finite())
}

/// Clamp `e` (one axis group, force-frame components) per component to `allow` and then in
/// norm to `bound`. Returns the clamped error, which components were reduced, and whether the
/// norm bound acted.
fn clamp_group(e: &Vector3<f64>, allow: &[f64], bound: f64) -> (Vector3<f64>, [bool; 3], bool) {
    let mut c = *e;
    let mut hit = [false; 3];
    for j in 0..3 {
        let a = allow[j].min(bound);
        if c[j].abs() > a {
            c[j] = c[j].clamp(-a, a);
            hit[j] = true;
        }
    }
    let n = c.norm();
    let norm_hit = n > bound;
    if norm_hit {
        c *= bound / n;
    }
    (c, hit, norm_hit)
}

/// Remove from `v` (force-frame components) what pushes the error further out along a clamped
/// direction: per reduced axis `j` the part with the sign of `e[j]`; after a norm clamp the
/// outward part along `c`.
fn strip_outward(
    v: &mut Vector3<f64>,
    e: &Vector3<f64>,
    c: &Vector3<f64>,
    hit: [bool; 3],
    norm_hit: bool,
) {
    for j in 0..3 {
        if hit[j] && v[j] * e[j] > 0.0 {
            v[j] = 0.0;
        }
    }
    let n = c.norm();
    if norm_hit && n > 0.0 {
        let u = c / n;
        let out = v.dot(&u);
        if out > 0.0 {
            *v -= u * out;
        }
    }
}

impl TrackingGuard {
    /// Forget the previous command: every axis gets the full bound (episode start, holds).
    pub fn reset(&mut self) {
        *self = TrackingGuard::default();
    }

    /// Bound `cmd`'s pose target against `measured` (world ← tcp, finite) under
    /// `limits.max_contact_tracking_error` if `contact`, else `limits.max_tracking_error`,
    /// `dt` seconds after the previous call. Returns whether the command was changed; an
    /// unchanged command is bit-identical.
    pub fn limit(
        &mut self,
        cmd: &mut BackendCommand,
        measured: &Pose,
        contact: bool,
        limits: &Limits,
        dt: f64,
    ) -> bool {
        let frame = cmd.force_frame.rotation.into_inner();
        if cmd.hold
            || !finite_pose(&cmd.pose_target)
            || !finite_pose(measured)
            || !frame.coords.iter().all(|x| x.is_finite())
            || frame.norm() == 0.0
        {
            self.reset();
            return false;
        }
        let r = UnitQuaternion::new_normalize(frame);
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        for j in 0..6 {
            self.allow[j] = if cmd.force_axes[j] {
                f64::INFINITY
            } else if self.switched(j, &r) {
                0.0
            } else {
                self.allow[j] + limits.max_twist[j] * dt
            };
        }
        self.prev = Some((cmd.force_axes, r));

        let [b_lin, b_rot] = if contact {
            limits.max_contact_tracking_error
        } else {
            limits.max_tracking_error
        };
        let ri = r.inverse();
        let mut changed = false;
        let e = ri * (cmd.pose_target.translation.vector - measured.translation.vector);
        let (c, hit, norm_hit) = clamp_group(&e, &self.allow[..3], b_lin);
        if hit.iter().any(|&h| h) || norm_hit {
            let p = measured.translation.vector + r * c;
            cmd.pose_target.translation = Translation3::from(p);
            let mut v = ri * cmd.twist_target.fixed_rows::<3>(0).into_owned();
            strip_outward(&mut v, &e, &c, hit, norm_hit);
            cmd.twist_target.fixed_rows_mut::<3>(0).copy_from(&(r * v));
            changed = true;
        }
        let e = ri * (cmd.pose_target.rotation * measured.rotation.inverse()).scaled_axis();
        let (c, hit, norm_hit) = clamp_group(&e, &self.allow[3..], b_rot);
        if hit.iter().any(|&h| h) || norm_hit {
            cmd.pose_target.rotation = UnitQuaternion::from_scaled_axis(r * c) * measured.rotation;
            let mut w = ri * cmd.twist_target.fixed_rows::<3>(3).into_owned();
            strip_outward(&mut w, &e, &c, hit, norm_hit);
            cmd.twist_target.fixed_rows_mut::<3>(3).copy_from(&(r * w));
            changed = true;
        }
        changed
    }

    /// Whether axis `j` of the frame `r` (world ← force frame), motion-controlled now, was
    /// force-controlled on the previous tick: more than half of its direction (squared
    /// projection) lies in the span of the previous force axes of its group.
    fn switched(&self, j: usize, r: &UnitQuaternion<f64>) -> bool {
        let Some((sel, rp)) = &self.prev else {
            return false;
        };
        let g = j / 3 * 3;
        let d = r * Vector3::ith(j % 3, 1.0);
        let along: f64 = (0..3)
            .filter(|&i| sel[g + i])
            .map(|i| (rp * Vector3::ith(i, 1.0)).dot(&d).powi(2))
            .sum();
        along > 0.5
    }
}
