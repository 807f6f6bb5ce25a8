//! The 1 kHz hybrid controllers: shaping what the arm's own motion–force controller executes.
//!
//! # Semantics of the output
//! A [`BackendCommand`] is the target of the arm's *internal* motion–force controller, as in
//! Flexiv's `NRT/RT_CARTESIAN_MOTION_FORCE` (`SendCartesianMotionForce`), emulated identically
//! by the simulated arm: impedance toward `pose_target` on the motion axes, the arm's force
//! loop toward `wrench_target` on `force_axes` of `force_frame`, under the velocity and
//! acceleration caps. These controllers do not compute joint torques; they shape the target:
//! - motion axes: a setpoint that moves toward the commanded pose at most at the twist caps,
//!   with acceleration-limited, braking-aware speed (no steps, no overshoot of the setpoint),
//!   plus its velocity as the feed-forward `twist_target`;
//! - force axes (`selection-hybrid` only): the commanded `W_ref` as feed-forward, ramped at
//!   `max_wrench_rate`, plus an outer PI correction on the measured wrench error (so a biased
//!   or soft inner force loop still converges to `W_ref`), with a clamped, conditionally
//!   integrating integrator (anti-windup).
//!
//! Every output passes [`Limits::clamp`]; a non-finite command, state or result becomes
//! [`Limits::hold`] at the last pose sent (`hold = true`), never motion.
//!
//! Wrench sign: `wrench_target` and `W_ref` are the wrench *exerted on the environment* in the
//! force frame; the measured one is the negated sensed external wrench
//! ([`RobotState::wrench_tcp`]) expressed in the force frame.
//!
//! ```
//! use hire_core::{HybridCommand, HybridController, Instant, Limits, RobotState};
//! use hire_ime::controller::{Impedance, ImpedanceParams};
//! use nalgebra::Isometry3;
//! let limits = Limits::default();
//! let mut c = Impedance::new(ImpedanceParams::default(), limits.clone()).unwrap();
//! let state = RobotState::at_rest(Instant::ZERO, Isometry3::identity());
//! let cmd = HybridCommand::motion(Isometry3::translation(0.1, 0.0, 0.0), 1.0);
//! let out = c.step(&cmd, &state, 1e-3);
//! // The setpoint moves toward the target but never faster than the twist cap allows.
//! assert!(out.pose_target.translation.x > 0.0);
//! assert!(out.pose_target.translation.x <= limits.linear_speed_cap() * 1e-3 + 1e-12);
//! assert!(limits.admits(&out) && !out.hold);
//! ```

use crate::geometry::{finite3, finite_quat};
use crate::{Error, Result};
use hire_core::config::PartConfig;
use hire_core::{BackendCommand, Frame, HybridCommand, HybridController, Limits, Pose, RobotState};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

fn finite_pose(p: &Isometry3<f64>) -> bool {
    finite3(&p.translation.vector) && finite_quat(&p.rotation)
}

/// Parameters of the motion shaping shared by both controllers.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MotionGains {
    gain: f64,
    speed_scale: f64,
}

/// The rate-limited pose setpoint of the motion axes.
#[derive(Debug, Clone, Default)]
struct MotionShaper {
    pos: Option<Vector3<f64>>,
    rot: UnitQuaternion<f64>,
    v: Vector3<f64>,
    w: Vector3<f64>,
}

/// One axis group (linear or angular) of the shaper: returns the step to take and updates the
/// velocity `v` (units/s) toward the braking-aware desired velocity along `err`.
fn shape(
    err: Vector3<f64>,
    v: &mut Vector3<f64>,
    vmax: f64,
    amax: f64,
    gain: f64,
    dt: f64,
) -> (Vector3<f64>, bool) {
    let d = err.norm();
    if d.is_nan() || d <= 1e-15 {
        *v = Vector3::zeros();
        return (Vector3::zeros(), true);
    }
    let speed = vmax.min(gain * d).min((2.0 * amax * d).sqrt());
    let v_des = err * (speed / d);
    let dv = v_des - *v;
    let dv_max = amax * dt;
    let dvn = dv.norm();
    *v += if dvn > dv_max {
        dv * (dv_max / dvn)
    } else {
        dv
    };
    let step = *v * dt;
    if step.dot(&err) >= d * d {
        // Reaching the target this tick: land on it.
        *v = err / dt;
        (err, true)
    } else {
        (step, false)
    }
}

/// `x` (world) without its components along the `selected` axes of `frame`.
fn without_axes(x: Vector3<f64>, frame: &UnitQuaternion<f64>, selected: &[bool]) -> Vector3<f64> {
    let mut t = frame.inverse() * x;
    for (c, &s) in t.iter_mut().zip(selected) {
        if s {
            *c = 0.0;
        }
    }
    frame * t
}

/// `pose` with its components along the selected axes of `frame` (translations 0–2, rotations
/// 3–5, small-angle composition) replaced by those of `measured`; `pose` itself when
/// `measured` is not finite.
fn on_measured(
    pose: &Pose,
    frame: &UnitQuaternion<f64>,
    axes: &[bool; 6],
    measured: &Pose,
) -> Pose {
    if !finite_pose(measured) {
        return *pose;
    }
    let keep = |x: Vector3<f64>, off: usize| without_axes(x, frame, &axes[off..off + 3]);
    let mut out = *pose;
    if axes[..3].iter().any(|&a| a) {
        let e = keep(pose.translation.vector - measured.translation.vector, 0);
        out.translation.vector = measured.translation.vector + e;
    }
    if axes[3..].iter().any(|&a| a) {
        let e = keep(
            (pose.rotation * measured.rotation.inverse()).scaled_axis(),
            3,
        );
        out.rotation = UnitQuaternion::from_scaled_axis(e) * measured.rotation;
    }
    out
}

impl MotionShaper {
    fn reset(&mut self) {
        *self = MotionShaper::default();
    }

    /// Put the setpoint on the measured pose along the force-controlled axes of `frame` (the
    /// motion axes keep theirs), and stop its motion there. The arm ignores the pose target
    /// along a force axis, so a setpoint left to run toward the commanded pose there ends up
    /// inside the surface the tool presses on; when the axis switches back to motion, that
    /// offset would become an impedance force at once (2 000 N/m × 11.6 mm ≈ 23 N, seen on the
    /// connector).
    fn follow(&mut self, frame: &UnitQuaternion<f64>, axes: &[bool; 6], measured: &Pose) {
        let Some(pos) = self.pos else {
            return;
        };
        let here = Isometry3::from_parts(Translation3::from(pos), self.rot);
        let p = on_measured(&here, frame, axes, measured);
        self.pos = Some(p.translation.vector);
        self.rot = p.rotation;
        self.v = without_axes(self.v, frame, &axes[..3]);
        self.w = without_axes(self.w, frame, &axes[3..]);
    }

    /// Advance the setpoint toward `target`; `None` if it cannot be initialized from `state`.
    fn step(
        &mut self,
        target: &Pose,
        state: &RobotState,
        limits: &Limits,
        g: MotionGains,
        dt: f64,
    ) -> Option<(Pose, Vector6<f64>)> {
        let vmax = limits.linear_speed_cap() * g.speed_scale;
        let wmax = limits.angular_speed_cap() * g.speed_scale;
        if self.pos.is_none() {
            if !finite_pose(&state.tcp_pose) {
                return None;
            }
            self.pos = Some(state.tcp_pose.translation.vector);
            self.rot = state.tcp_pose.rotation;
            let tw = state.tcp_twist.as_vector();
            let clip = |x: Vector3<f64>, m: f64| {
                let n = x.norm();
                if !n.is_finite() {
                    Vector3::zeros()
                } else if n > m {
                    x * (m / n)
                } else {
                    x
                }
            };
            self.v = clip(tw.fixed_rows::<3>(0).into_owned(), vmax);
            self.w = clip(tw.fixed_rows::<3>(3).into_owned(), wmax);
        }
        let mut pos = self.pos?;
        let mut twist = Vector6::zeros();
        if dt.is_finite() && dt > 0.0 {
            let (dp, _) = shape(
                target.translation.vector - pos,
                &mut self.v,
                vmax,
                limits.max_acc[0],
                g.gain,
                dt,
            );
            pos += dp;
            let err_rot = (target.rotation * self.rot.inverse()).scaled_axis();
            let (dr, landed) = shape(err_rot, &mut self.w, wmax, limits.max_acc[1], g.gain, dt);
            self.rot = if landed {
                target.rotation
            } else {
                UnitQuaternion::from_scaled_axis(dr) * self.rot
            };
            twist.fixed_rows_mut::<3>(0).copy_from(&self.v);
            twist.fixed_rows_mut::<3>(3).copy_from(&self.w);
        }
        self.pos = Some(pos);
        Some((
            Isometry3::from_parts(Translation3::from(pos), self.rot),
            twist,
        ))
    }
}

fn check_motion(what: &str, gain: f64, speed_scale: f64) -> Result<()> {
    if !(gain.is_finite() && gain > 0.0) {
        return Err(Error::invalid(
            format!("{what}.approach_gain"),
            "must be a finite positive rate (1/s), e.g. 20",
        ));
    }
    if !(speed_scale > 0.0 && speed_scale <= 1.0) {
        return Err(Error::invalid(
            format!("{what}.speed_scale"),
            "must be in (0, 1]: the fraction of the twist caps the setpoint may use",
        ));
    }
    Ok(())
}

/// Parameters of the `impedance` controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImpedanceParams {
    /// Approach rate of the setpoint toward the target near it (1/s): speed = gain × distance,
    /// capped by the twist caps and the braking distance.
    pub approach_gain: f64,
    /// Fraction of the `Limits` twist caps the setpoint may use, in (0, 1].
    pub speed_scale: f64,
}

impl Default for ImpedanceParams {
    fn default() -> Self {
        ImpedanceParams {
            approach_gain: 20.0,
            speed_scale: 1.0,
        }
    }
}

fn finish(
    limits: &Limits,
    cmd: BackendCommand,
    last: &mut Option<Pose>,
    state: &RobotState,
) -> BackendCommand {
    match limits.clamp(&cmd) {
        Ok(c) => {
            *last = Some(c.pose_target);
            c
        }
        Err(_) => hold(limits, last, state, cmd.gripper),
    }
}

fn hold(limits: &Limits, last: &Option<Pose>, state: &RobotState, gripper: f64) -> BackendCommand {
    let pose = match last {
        Some(p) => *p,
        None if finite_pose(&state.tcp_pose) => state.tcp_pose,
        None => Pose::identity(),
    };
    limits.hold(&pose, gripper)
}

/// Pure motion control (baselines without force regulation): the rate-limited setpoint toward
/// the commanded pose, no force axes, zero wrench target.
#[derive(Debug, Clone)]
pub struct Impedance {
    params: ImpedanceParams,
    limits: Limits,
    shaper: MotionShaper,
    last: Option<Pose>,
}

impl Impedance {
    /// A controller bound to `limits`.
    pub fn new(params: ImpedanceParams, limits: Limits) -> Result<Self> {
        check_motion("impedance", params.approach_gain, params.speed_scale)?;
        limits
            .validate()
            .map_err(|e| Error::invalid("limits", e.to_string()))?;
        Ok(Impedance {
            params,
            limits,
            shaper: MotionShaper::default(),
            last: None,
        })
    }
}

impl HybridController for Impedance {
    fn step(&mut self, cmd: &HybridCommand, state: &RobotState, dt: f64) -> BackendCommand {
        if !finite_pose(&cmd.pose_target) {
            return hold(&self.limits, &self.last, state, cmd.gripper);
        }
        let g = MotionGains {
            gain: self.params.approach_gain,
            speed_scale: self.params.speed_scale,
        };
        let Some((pose, twist)) = self
            .shaper
            .step(&cmd.pose_target, state, &self.limits, g, dt)
        else {
            return hold(&self.limits, &self.last, state, cmd.gripper);
        };
        let out = BackendCommand {
            pose_target: pose,
            twist_target: twist,
            wrench_target: Vector6::zeros(),
            force_axes: [false; 6],
            force_frame: Isometry3::identity(),
            ..self.limits.command(cmd)
        };
        finish(&self.limits, out, &mut self.last, state)
    }

    fn reset(&mut self) {
        self.shaper.reset();
    }
}

/// Parameters of the `selection-hybrid` controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SelectionHybridParams {
    /// Motion axes: approach rate of the setpoint near the target (1/s).
    pub approach_gain: f64,
    /// Motion axes: fraction of the twist caps the setpoint may use, in (0, 1].
    pub speed_scale: f64,
    /// Force axes: proportional gain on the wrench error (dimensionless, N per N).
    pub kp: f64,
    /// Force axes: integral gain on the wrench error (1/s).
    pub ki: f64,
    /// Force axes: the integrator's share of the wrench bound, in [0, 1] (anti-windup clamp).
    pub integral_limit: f64,
    /// Ramp rate of the feed-forward `W_ref`: `[N/s, N·m/s]`.
    pub max_wrench_rate: [f64; 2],
    /// Cut-off of the first-order low-pass on the measured wrench (Hz); 0 disables it.
    pub wrench_filter_hz: f64,
    /// Time constant of the reference model (s): the PI acts on the error to a first-order
    /// response of the feed-forward, so the inner loop's expected lag is not integrated as
    /// error (no windup on steps); 0 uses the feed-forward directly.
    pub reference_tau_s: f64,
}

impl Default for SelectionHybridParams {
    fn default() -> Self {
        SelectionHybridParams {
            approach_gain: 20.0,
            speed_scale: 1.0,
            kp: 0.2,
            ki: 2.0,
            integral_limit: 0.5,
            max_wrench_rate: [40.0, 4.0],
            wrench_filter_hz: 30.0,
            reference_tau_s: 0.2,
        }
    }
}

impl SelectionHybridParams {
    fn validate(&self) -> Result<()> {
        check_motion("selection-hybrid", self.approach_gain, self.speed_scale)?;
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !(nonneg(self.kp) && nonneg(self.ki)) {
            return Err(Error::invalid(
                "selection-hybrid.kp/ki",
                "gains must be finite and ≥ 0",
            ));
        }
        if !(0.0..=1.0).contains(&self.integral_limit) {
            return Err(Error::invalid(
                "selection-hybrid.integral_limit",
                "must be in [0, 1]",
            ));
        }
        if !self
            .max_wrench_rate
            .iter()
            .all(|r| r.is_finite() && *r > 0.0)
        {
            return Err(Error::invalid(
                "selection-hybrid.max_wrench_rate",
                "must be finite positive rates [N/s, N·m/s]",
            ));
        }
        if !nonneg(self.reference_tau_s) {
            return Err(Error::invalid(
                "selection-hybrid.reference_tau_s",
                "must be ≥ 0 (s)",
            ));
        }
        if !nonneg(self.wrench_filter_hz) {
            return Err(Error::invalid(
                "selection-hybrid.wrench_filter_hz",
                "must be ≥ 0 (0 = no filter)",
            ));
        }
        Ok(())
    }
}

/// Hybrid force/motion control with a selection matrix S in the task frame.
///
/// Motion axes follow the rate-limited setpoint toward `pose_target` (the feed-forward twist
/// has its components along the force axes removed); force axes get
/// `W = W_ff + kp·e + I`, `e = W_model − W_meas`, where `W_ff` ramps toward `W_ref` (starting
/// from the measured wrench when an axis switches to force control, so the handover does not
/// step) and `W_model` is its first-order response (`reference_tau_s`, the expected lag of the
/// inner loop),
/// and the integrator `I` is clamped to `±integral_limit·W_max` and frozen while the output
/// saturates in the error's direction (anti-windup). See the module docs for the semantics.
#[derive(Debug, Clone)]
pub struct SelectionHybrid {
    params: SelectionHybridParams,
    limits: Limits,
    shaper: MotionShaper,
    last: Option<Pose>,
    ff: Vector6<f64>,
    model: Vector6<f64>,
    integ: Vector6<f64>,
    filt: Option<Vector6<f64>>,
    prev_sel: [bool; 6],
}

impl SelectionHybrid {
    /// A controller bound to `limits`.
    pub fn new(params: SelectionHybridParams, limits: Limits) -> Result<Self> {
        params.validate()?;
        limits
            .validate()
            .map_err(|e| Error::invalid("limits", e.to_string()))?;
        Ok(SelectionHybrid {
            params,
            limits,
            shaper: MotionShaper::default(),
            last: None,
            ff: Vector6::zeros(),
            model: Vector6::zeros(),
            integ: Vector6::zeros(),
            filt: None,
            prev_sel: [false; 6],
        })
    }

    /// The integrator state per task axis (N, N·m): for tests and telemetry.
    pub fn integrator(&self) -> Vector6<f64> {
        self.integ
    }

    /// The measured wrench exerted on the environment, in the force frame `frame`.
    fn measured(state: &RobotState, frame: &Isometry3<f64>) -> Vector6<f64> {
        let task_from = match state.wrench_tcp.frame {
            Frame::World => frame.inverse(),
            _ => frame.inverse() * state.tcp_pose,
        };
        -state.wrench_tcp.transformed(&task_from, Frame::Task).v
    }
}

impl HybridController for SelectionHybrid {
    fn step(&mut self, cmd: &HybridCommand, state: &RobotState, dt: f64) -> BackendCommand {
        let finite_cmd = finite_pose(&cmd.pose_target)
            && finite_pose(&cmd.frame)
            && cmd.wrench_target.iter().all(|x| x.is_finite());
        let any_force = cmd.force_axes.iter().any(|&s| s);
        if !finite_cmd
            || (any_force && !(state.wrench_tcp.is_finite() && finite_pose(&state.tcp_pose)))
        {
            self.integ = Vector6::zeros();
            return hold(&self.limits, &self.last, state, cmd.gripper);
        }
        let g = MotionGains {
            gain: self.params.approach_gain,
            speed_scale: self.params.speed_scale,
        };
        // Along the force axes the setpoint follows the measured pose and the motion target
        // is the measured pose too, so the setpoint moves along the motion axes only and a
        // switch back to motion starts where the tool is (bumpless).
        let target = if any_force {
            let (r, axes) = (&cmd.frame.rotation, &cmd.force_axes);
            self.shaper.follow(r, axes, &state.tcp_pose);
            on_measured(&cmd.pose_target, r, axes, &state.tcp_pose)
        } else {
            cmd.pose_target
        };
        let Some((pose, mut twist)) = self.shaper.step(&target, state, &self.limits, g, dt) else {
            return hold(&self.limits, &self.last, state, cmd.gripper);
        };
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        let mut wrench = Vector6::zeros();
        if any_force {
            let meas = Self::measured(state, &cmd.frame);
            let filt = match self.filt {
                Some(f) if self.params.wrench_filter_hz > 0.0 => {
                    let a =
                        1.0 - (-std::f64::consts::TAU * self.params.wrench_filter_hz * dt).exp();
                    f + (meas - f) * a
                }
                _ => meas,
            };
            self.filt = Some(filt);
            for i in 0..6 {
                let bound = self.limits.max_wrench[i];
                if !cmd.force_axes[i] {
                    self.ff[i] = 0.0;
                    self.model[i] = 0.0;
                    self.integ[i] = 0.0;
                    continue;
                }
                if !self.prev_sel[i] {
                    self.ff[i] = filt[i].clamp(-bound, bound);
                    self.model[i] = self.ff[i];
                    self.integ[i] = 0.0;
                }
                let rate = self.params.max_wrench_rate[i / 3] * dt;
                let target = cmd.wrench_target[i].clamp(-bound, bound);
                self.ff[i] += (target - self.ff[i]).clamp(-rate, rate);
                let tau = self.params.reference_tau_s;
                self.model[i] = if tau > 0.0 {
                    self.model[i] + (self.ff[i] - self.model[i]) * (1.0 - (-dt / tau).exp())
                } else {
                    self.ff[i]
                };
                let e = self.model[i] - filt[i];
                let ilim = self.params.integral_limit * bound;
                let mut integ = (self.integ[i] + self.params.ki * e * dt).clamp(-ilim, ilim);
                let u = self.ff[i] + self.params.kp * e + integ;
                if (u > bound && e > 0.0) || (u < -bound && e < 0.0) {
                    integ = self.integ[i];
                }
                self.integ[i] = integ;
                wrench[i] = (self.ff[i] + self.params.kp * e + integ).clamp(-bound, bound);
            }
            // No feed-forward motion along force-controlled directions.
            let r = cmd.frame.rotation;
            let mut v = r.inverse() * twist.fixed_rows::<3>(0).into_owned();
            let mut w = r.inverse() * twist.fixed_rows::<3>(3).into_owned();
            for i in 0..3 {
                if cmd.force_axes[i] {
                    v[i] = 0.0;
                }
                if cmd.force_axes[i + 3] {
                    w[i] = 0.0;
                }
            }
            twist.fixed_rows_mut::<3>(0).copy_from(&(r * v));
            twist.fixed_rows_mut::<3>(3).copy_from(&(r * w));
        } else {
            self.ff = Vector6::zeros();
            self.integ = Vector6::zeros();
            self.filt = None;
        }
        self.prev_sel = cmd.force_axes;
        let out = BackendCommand {
            pose_target: pose,
            twist_target: twist,
            wrench_target: wrench,
            ..self.limits.command(cmd)
        };
        finish(&self.limits, out, &mut self.last, state)
    }

    fn reset(&mut self) {
        self.shaper.reset();
        self.ff = Vector6::zeros();
        self.model = Vector6::zeros();
        self.integ = Vector6::zeros();
        self.filt = None;
        self.prev_sel = [false; 6];
    }
}

fn build_impedance(
    part: &PartConfig,
    limits: &Limits,
) -> hire_core::Result<Box<dyn HybridController>> {
    let p: ImpedanceParams = part.params()?;
    Ok(Box::new(
        Impedance::new(p, limits.clone()).map_err(|e| part.error(e.to_string()))?,
    ))
}

fn build_selection(
    part: &PartConfig,
    limits: &Limits,
) -> hire_core::Result<Box<dyn HybridController>> {
    let p: SelectionHybridParams = part.params()?;
    Ok(Box::new(
        SelectionHybrid::new(p, limits.clone()).map_err(|e| part.error(e.to_string()))?,
    ))
}

hire_core::register_controller!(
    "impedance",
    "pure motion: rate-limited pose setpoint toward the target, no force axes",
    build_impedance
);
hire_core::register_controller!(
    "selection-hybrid",
    "force axes by S in the task frame (feed-forward W_ref + PI, anti-windup), motion axes rate-limited",
    build_selection
);
