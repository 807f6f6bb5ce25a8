//! Commands at each level of the stack, and the [`Limits`] every path to a robot is clamped to.
//!
//! 1. A reasoner emits an [`ActionChunk`] (5 Hz, free space); an executor emits an
//!    [`ImeCommand`] in a manifold's chart (50 Hz, in contact).
//! 2. Either becomes a [`HybridCommand`]: pose target + wrench target + force axes in a frame.
//! 3. The 1 kHz `HybridController` turns that into a [`BackendCommand`], the fields of the Flexiv
//!    motion–force command, which [`Limits::clamp`] bounds before any backend sees it.

use crate::{Instant, Pose, Selection};
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// One waypoint of an action chunk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// TCP target pose, world ← tcp.
    pub tcp_target: Pose,
    /// Gripper opening target in [0, 1] (0 = closed).
    pub gripper: f64,
}

/// A chunk of `H` actions starting at `t0`, spaced `dt` seconds apart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionChunk {
    /// Time of the first action.
    pub t0: Instant,
    /// Spacing between actions (s); 0.1 s by default (10 Hz).
    pub dt: f64,
    /// The waypoints, in time order.
    pub actions: Vec<Action>,
}

impl ActionChunk {
    /// The end time of the chunk (time of its last action).
    pub fn t_end(&self) -> Instant {
        let n = self.actions.len().saturating_sub(1) as f64;
        Instant::from_secs_f64(self.t0.as_secs_f64() + n * self.dt)
    }

    /// The TCP target position of the last waypoint (m, world); `None` for an empty chunk.
    pub fn end_position(&self) -> Option<Vector3<f64>> {
        self.actions.last().map(|a| a.tcp_target.translation.vector)
    }

    /// The action at time `t`, linearly interpolated between waypoints (positions linearly,
    /// rotations by slerp), held at the ends. `None` for an empty chunk.
    pub fn sample(&self, t: Instant) -> Option<Action> {
        let first = self.actions.first()?;
        if self.actions.len() == 1 || self.dt.is_nan() || self.dt <= 0.0 {
            return Some(first.clone());
        }
        let u = (self.t0.secs_until(t) / self.dt).max(0.0);
        let i = u.floor() as usize;
        if i + 1 >= self.actions.len() {
            return self.actions.last().cloned();
        }
        let a = &self.actions[i];
        let b = &self.actions[i + 1];
        let s = u - i as f64;
        Some(Action {
            tcp_target: interpolate_pose(&a.tcp_target, &b.tcp_target, s),
            gripper: a.gripper + (b.gripper - a.gripper) * s,
        })
    }
}

/// Interpolate between two poses: translation linearly, rotation by slerp; `s ∈ [0, 1]`.
pub fn interpolate_pose(a: &Pose, b: &Pose, s: f64) -> Pose {
    let s = s.clamp(0.0, 1.0);
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    let r = a
        .rotation
        .try_slerp(&b.rotation, s, 1e-12)
        .unwrap_or(if s < 0.5 { a.rotation } else { b.rotation });
    Isometry3::from_parts(Translation3::from(t), r)
}

/// The executor's structured command `U = (ρ, δ⊥, W_ref, S)`, in a manifold's chart and task
/// frame (see `InteractionManifold`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImeCommand {
    /// Progress along the manifold (m for surface/insertion, rad for rotation).
    pub rho: f64,
    /// Transverse correction (m); its length is the manifold's transverse dimension.
    pub delta_perp: DVector<f64>,
    /// Reference wrench in the task frame (N, N·m).
    pub w_ref: Vector6<f64>,
    /// Force/motion selection in the task frame (`true` = wrench-regulated).
    pub s: Selection,
}

/// What a policy asks for at its own rate: a pose to move to and a wrench to regulate, per axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HybridCommand {
    /// Motion target, world ← tcp.
    pub pose_target: Pose,
    /// Target wrench in the force frame `frame` (N, N·m), as exerted on the environment.
    pub wrench_target: Vector6<f64>,
    /// Axes of `frame` that are wrench-regulated; the others follow `pose_target`.
    pub force_axes: Selection,
    /// The force frame, world ← task (m). Its axes define `force_axes` and `wrench_target`.
    pub frame: Isometry3<f64>,
    /// Gripper opening target in [0, 1].
    pub gripper: f64,
}

impl HybridCommand {
    /// Pure motion toward `pose` (no force axes), force frame = world.
    pub fn motion(pose: Pose, gripper: f64) -> Self {
        HybridCommand {
            pose_target: pose,
            wrench_target: Vector6::zeros(),
            force_axes: [false; 6],
            frame: Isometry3::identity(),
            gripper,
        }
    }
}

/// What the 1 kHz controller sends to a backend: the fields of the Flexiv motion–force command
/// (`SendCartesianMotionForce` in `NRT/RT_CARTESIAN_MOTION_FORCE`), which the simulated arm
/// executes identically.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BackendCommand {
    /// Motion target, world ← tcp.
    pub pose_target: Pose,
    /// Feed-forward twist at the target in [`Frame::World`] (m/s, rad/s).
    pub twist_target: Vector6<f64>,
    /// Target wrench in the force-control frame (N, N·m), as exerted on the environment
    /// (backends convert to their own sign convention).
    pub wrench_target: Vector6<f64>,
    /// Force-controlled axes of the force-control frame.
    pub force_axes: Selection,
    /// The force-control frame, world ← force frame.
    pub force_frame: Isometry3<f64>,
    /// Linear velocity cap (m/s) and angular velocity cap (rad/s).
    pub max_vel: [f64; 2],
    /// Linear acceleration cap (m/s²) and angular acceleration cap (rad/s²).
    pub max_acc: [f64; 2],
    /// Gripper opening target in [0, 1].
    pub gripper: f64,
    /// `true` for a safe hold: stay at `pose_target` with zero wrench (see [`Limits::hold`]).
    pub hold: bool,
}

/// Bounds on everything a policy may command (SI units). Every path to a backend clamps to
/// these; non-finite values turn the command into a safe hold, never into motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Per-axis wrench magnitude bound `[N, N, N, N·m, N·m, N·m]`.
    pub max_wrench: [f64; 6],
    /// Per-axis twist bound `[m/s ×3, rad/s ×3]`.
    pub max_twist: [f64; 6],
    /// Largest transverse correction ‖δ⊥‖ (m).
    pub max_delta_perp: f64,
    /// Largest rate of ρ (m/s, or rad/s on rotation manifolds).
    pub max_rho_rate: f64,
    /// Acceleration caps `[m/s², rad/s²]` passed to the backend.
    pub max_acc: [f64; 2],
    /// Tracking-error bound in free space `[m, rad]`: how far a commanded pose target may be
    /// from the measured TCP pose — the translation distance (m, world) and the rotation angle
    /// (rad). The runtime applies it every control tick after the controller and before the
    /// backend (`hire_robot::TrackingGuard`, which also makes a force → motion switch of an
    /// axis bumpless); in contact [`Limits::max_contact_tracking_error`] applies instead.
    ///
    /// Default `[0.025, 0.15]`: it must not slow free-space motion at the twist caps. An arm
    /// interpolator with time constant τ and acceleration cap a lags a target moving at v by
    /// up to max(v·τ, v²/2a): hire-sim's (τ = 0.05 s, 2 m/s², 5 rad/s²) by 15.6 mm and 0.1 rad
    /// at the default 0.25 m/s and 1 rad/s (measured: 14.6 mm and 0.091 rad behind a
    /// step-limited target, 12.3 mm behind the built-in controllers' shaped setpoint), the
    /// spring-wall double (τ = 0.02 s) 5 mm and 0.02 rad; the default leaves a 1.5× margin.
    /// Missing in a config or checkpoint → this default.
    #[serde(default = "default_max_tracking_error")]
    pub max_tracking_error: [f64; 2],
    /// Tracking-error bound in contact `[m, rad]`: replaces `max_tracking_error` while the
    /// latest F/T sample's force exceeds [`Limits::contact_force_n`]. It caps what the arm's
    /// impedance can press with through a motion target behind a surface (a target that kept
    /// running while the axis was force-controlled, say) at about stiffness × bound.
    ///
    /// Default `[0.005, 0.04]`: hire-sim's arm stiffness (2000 N/m, 30 N·m/rad) turns it into
    /// at most 10 N and 1.2 N·m, under the default wrench bound (15 N, 1.5 N·m). Missing →
    /// this default.
    #[serde(default = "default_max_contact_tracking_error")]
    pub max_contact_tracking_error: [f64; 2],
    /// Sensed force (N, norm of the latest F/T sample) from which the arm counts as in contact
    /// for [`Limits::max_contact_tracking_error`]. Default 1 N: well above hire-sim's sensor
    /// noise (0.05 N) and below the 2 N contact onset of the default arbiter, so the contact
    /// bound is in force before an executor takes over. Missing → this default.
    #[serde(default = "default_contact_force_n")]
    pub contact_force_n: f64,
}

fn default_max_tracking_error() -> [f64; 2] {
    [0.025, 0.15]
}

fn default_max_contact_tracking_error() -> [f64; 2] {
    [0.005, 0.04]
}

fn default_contact_force_n() -> f64 {
    1.0
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_wrench: [15.0, 15.0, 15.0, 1.5, 1.5, 1.5],
            max_twist: [0.25, 0.25, 0.25, 1.0, 1.0, 1.0],
            max_delta_perp: 0.005,
            max_rho_rate: 0.05,
            max_acc: [2.0, 5.0],
            max_tracking_error: default_max_tracking_error(),
            max_contact_tracking_error: default_max_contact_tracking_error(),
            contact_force_n: default_contact_force_n(),
        }
    }
}

/// Why a command became a safe hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HoldCause {
    /// A command field was NaN or infinite.
    NonFiniteCommand,
    /// Sensor data was NaN or infinite.
    NonFiniteSensor,
    /// No fresh sensor sample arrived in time.
    StaleSensor,
    /// A loop missed its deadline.
    DeadlineMiss,
    /// The sensed wrench exceeded the limit.
    WrenchOverLimit,
    /// A policy component failed.
    PolicyError,
    /// A backend call failed (an exception from the robot's SDK, a robot fault, a lost
    /// connection).
    BackendFault,
}

impl Limits {
    /// Check the limits themselves: every bound finite and positive.
    pub fn validate(&self) -> crate::Result<()> {
        let all = self
            .max_wrench
            .iter()
            .chain(&self.max_twist)
            .chain(&self.max_acc)
            .chain(&self.max_tracking_error)
            .chain(&self.max_contact_tracking_error)
            .chain([
                &self.max_delta_perp,
                &self.max_rho_rate,
                &self.contact_force_n,
            ]);
        if all.into_iter().all(|x| x.is_finite() && *x > 0.0) {
            Ok(())
        } else {
            Err(crate::Error::invalid(
                "limits",
                "every bound in [limits] must be a finite positive number (N, N·m, m/s, rad/s, m, rad)",
            ))
        }
    }

    /// `cmd` as a backend command under these limits' speed and acceleration caps: its pose,
    /// wrench, force axes, frame and gripper, zero twist feed-forward, not a hold. Not clamped
    /// yet ([`Limits::clamp`] does that); a controller replaces the fields it computes.
    pub fn command(&self, cmd: &HybridCommand) -> BackendCommand {
        BackendCommand {
            pose_target: cmd.pose_target,
            twist_target: Vector6::zeros(),
            wrench_target: cmd.wrench_target,
            force_axes: cmd.force_axes,
            force_frame: cmd.frame,
            max_vel: [self.linear_speed_cap(), self.angular_speed_cap()],
            max_acc: self.max_acc,
            gripper: cmd.gripper,
            hold: false,
        }
    }

    /// A safe hold at `pose`: zero twist, zero wrench, no force axes, velocity caps kept.
    pub fn hold(&self, pose: &Pose, gripper: f64) -> BackendCommand {
        BackendCommand {
            pose_target: *pose,
            twist_target: Vector6::zeros(),
            wrench_target: Vector6::zeros(),
            force_axes: [false; 6],
            force_frame: Isometry3::identity(),
            max_vel: [self.linear_speed_cap(), self.angular_speed_cap()],
            max_acc: self.max_acc,
            gripper: if gripper.is_finite() {
                gripper.clamp(0.0, 1.0)
            } else {
                1.0
            },
            hold: true,
        }
    }

    /// The linear speed cap (m/s): the smallest per-axis linear twist bound.
    pub fn linear_speed_cap(&self) -> f64 {
        self.max_twist[..3]
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min)
    }

    /// The angular speed cap (rad/s): the smallest per-axis angular twist bound.
    pub fn angular_speed_cap(&self) -> f64 {
        self.max_twist[3..]
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min)
    }

    /// Clamp a command into the limits.
    ///
    /// Non-finite fields (or a rotation that cannot be normalized, such as a zero quaternion)
    /// give `Err(HoldCause::NonFiniteCommand)`: the caller sends
    /// [`Limits::hold`] at the last safe pose instead. Wrench and twist are clamped per axis,
    /// unselected wrench axes are zeroed, velocity and acceleration caps are bounded by the
    /// limits, the gripper is clamped to [0, 1]. The rotation is renormalized.
    pub fn clamp(&self, cmd: &BackendCommand) -> Result<BackendCommand, HoldCause> {
        let finite_iso = |p: &Isometry3<f64>| {
            p.translation.vector.iter().all(|x| x.is_finite())
                && p.rotation.coords.iter().all(|x| x.is_finite())
        };
        let finite = finite_iso(&cmd.pose_target)
            && finite_iso(&cmd.force_frame)
            && cmd.twist_target.iter().all(|x| x.is_finite())
            && cmd.wrench_target.iter().all(|x| x.is_finite())
            && cmd.max_vel.iter().all(|x| x.is_finite())
            && cmd.max_acc.iter().all(|x| x.is_finite())
            && cmd.gripper.is_finite();
        if !finite {
            return Err(HoldCause::NonFiniteCommand);
        }
        let mut out = cmd.clone();
        out.pose_target.rotation =
            UnitQuaternion::new_normalize(cmd.pose_target.rotation.into_inner());
        out.force_frame.rotation =
            UnitQuaternion::new_normalize(cmd.force_frame.rotation.into_inner());
        // A zero (or denormal) quaternion is finite but normalizes to NaN.
        if !(finite_iso(&out.pose_target) && finite_iso(&out.force_frame)) {
            return Err(HoldCause::NonFiniteCommand);
        }
        for i in 0..6 {
            out.wrench_target[i] = if cmd.force_axes[i] {
                cmd.wrench_target[i].clamp(-self.max_wrench[i], self.max_wrench[i])
            } else {
                0.0
            };
            out.twist_target[i] = cmd.twist_target[i].clamp(-self.max_twist[i], self.max_twist[i]);
        }
        out.max_vel = [
            cmd.max_vel[0].clamp(0.0, self.linear_speed_cap()),
            cmd.max_vel[1].clamp(0.0, self.angular_speed_cap()),
        ];
        out.max_acc = [
            cmd.max_acc[0].clamp(0.0, self.max_acc[0]),
            cmd.max_acc[1].clamp(0.0, self.max_acc[1]),
        ];
        out.gripper = cmd.gripper.clamp(0.0, 1.0);
        Ok(out)
    }

    /// Whether `cmd` lies within these limits (what [`Limits::clamp`] guarantees).
    pub fn admits(&self, cmd: &BackendCommand) -> bool {
        (0..6).all(|i| {
            cmd.wrench_target[i].abs() <= self.max_wrench[i]
                && cmd.twist_target[i].abs() <= self.max_twist[i]
                && (cmd.force_axes[i] || cmd.wrench_target[i] == 0.0)
        }) && cmd.max_vel[0] <= self.linear_speed_cap()
            && cmd.max_vel[1] <= self.angular_speed_cap()
            && cmd.max_acc[0] <= self.max_acc[0]
            && cmd.max_acc[1] <= self.max_acc[1]
            && (0.0..=1.0).contains(&cmd.gripper)
    }
}

/// Translation of a pose as a vector (m).
pub fn position(p: &Pose) -> Vector3<f64> {
    p.translation.vector
}
