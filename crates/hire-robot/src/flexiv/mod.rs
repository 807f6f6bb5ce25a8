//! The Flexiv backend: a Flexiv arm through the RDK v2.x, via the C-ABI shim in `shim/`
//! (feature `flexiv`, built against `FLEXIV_RDK_DIR`), or through a C test double of the same
//! ABI (feature `flexiv-test-double`, a first-order robot model for CI).
//!
//! # Mapping of a [`BackendCommand`] to the RDK ([`map_command`])
//! | BackendCommand | RDK call, field | conversion |
//! |---|---|---|
//! | `force_frame` (world ← force) | `SetForceControlFrame(ARMS, WORLD, T_in_root)` | `[x, y, z, qw, qx, qy, qz]` |
//! | `force_axes` | `SetForceControlAxis(ARMS, enabled_axes, max_linear_vel)` | 1:1; `max_linear_vel` = linear cap clamped to [0.005, 2.0] m/s on all three axes |
//! | `pose_target` | `NrtCartesianCmd::pose_d` | `[x, y, z, qw, qx, qy, qz]`, world |
//! | `wrench_target` (exerted) | `NrtCartesianCmd::wrench_d` (sensed) | **negated**: commanding +5 N sensed moves the tool toward −z |
//! | `twist_target` | `twist_d` | 1:1, world |
//! | `max_vel`, `max_acc` | `max_linear_vel`, `max_angular_vel`, `max_linear_acc`, `max_angular_acc` | 1:1, floored at 1e-3 (the RDK rejects 0) |
//! | `gripper` ∈ [0, 1] | `Gripper::Move(width)` | `width = min + opening · (max − min)` |
//!
//! `SetForceControlFrame`/`SetForceControlAxis` are blocking: they are called only when the
//! frame or the axes change (at authority transitions), never per tick. In NRT mode the
//! backend forwards every `nrt_decimation`-th command (100 Hz at a 1 kHz runtime; the RDK's NRT
//! modes take 1–100 Hz) plus every change into or out of a hold; in RT mode it streams each.
//! Measured state: `tcp_pose`, `tcp_twist`, and the external wrench on the TCP in the TCP frame
//! (`tcp_wrench_local`), which is already the *sensed* convention of [`RobotState`].

mod ffi;

use crate::backend::{ClockKind, ControlMode, RobotBackend, TaskMonitor, TaskStatus};
use crate::{Error, Result};
use hire_core::{
    BackendCommand, Frame, Image, Instant, Limits, Pose, RobotState, Twist, Wrench, WrenchSample,
};
use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector6};
use serde::{Deserialize, Serialize};
use std::ffi::CString;
use std::ptr::NonNull;

/// The RDK's accepted range of `SetForceControlAxis` `max_linear_vel` (m/s).
pub const FORCE_AXIS_VEL_RANGE: [f64; 2] = [0.005, 2.0];

/// Smallest velocity/acceleration cap sent (the RDK rejects non-positive caps).
pub const MIN_CAP: f64 = 1e-3;

/// A pose as the RDK writes it: `[x, y, z, qw, qx, qy, qz]` (m).
pub fn pose_to_rdk(p: &Pose) -> [f64; 7] {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
}

/// A pose from the RDK's `[x, y, z, qw, qx, qy, qz]` (the quaternion is renormalized).
pub fn pose_from_rdk(a: &[f64; 7]) -> Pose {
    let q = UnitQuaternion::new_normalize(Quaternion::new(a[3], a[4], a[5], a[6]));
    Pose::from_parts(Translation3::new(a[0], a[1], a[2]), q)
}

/// What one [`BackendCommand`] becomes on the RDK side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RdkCommand {
    /// `SetForceControlFrame(ARMS, WORLD, frame)`.
    pub force_frame: [f64; 7],
    /// `SetForceControlAxis(ARMS, axes, axis_max_linear_vel)`.
    pub axes: [bool; 6],
    /// `SetForceControlAxis` velocity protection (m/s), per linear axis.
    pub axis_max_linear_vel: [f64; 3],
    /// `NrtCartesianCmd::pose_d`, `[x, y, z, qw, qx, qy, qz]`.
    pub pose: [f64; 7],
    /// `wrench_d`: the wrench *sensed* at the TCP in the force frame (= −exerted).
    pub wrench: [f64; 6],
    /// `twist_d` (world).
    pub twist: [f64; 6],
    /// `max_linear_vel` (m/s).
    pub max_linear_vel: f64,
    /// `max_angular_vel` (rad/s).
    pub max_angular_vel: f64,
    /// `max_linear_acc` (m/s²).
    pub max_linear_acc: f64,
    /// `max_angular_acc` (rad/s²).
    pub max_angular_acc: f64,
}

/// Map a (clamped) backend command to the RDK calls (see the module table).
pub fn map_command(cmd: &BackendCommand) -> RdkCommand {
    let v = cmd.max_vel[0].clamp(FORCE_AXIS_VEL_RANGE[0], FORCE_AXIS_VEL_RANGE[1]);
    let mut wrench = [0.0; 6];
    let mut twist = [0.0; 6];
    for i in 0..6 {
        // Exerted on the environment → sensed at the TCP.
        wrench[i] = if cmd.force_axes[i] {
            -cmd.wrench_target[i]
        } else {
            0.0
        };
        twist[i] = cmd.twist_target[i];
    }
    RdkCommand {
        force_frame: pose_to_rdk(&cmd.force_frame),
        axes: cmd.force_axes,
        axis_max_linear_vel: [v; 3],
        pose: pose_to_rdk(&cmd.pose_target),
        wrench,
        twist,
        max_linear_vel: cmd.max_vel[0].max(MIN_CAP),
        max_angular_vel: cmd.max_vel[1].max(MIN_CAP),
        max_linear_acc: cmd.max_acc[0].max(MIN_CAP),
        max_angular_acc: cmd.max_acc[1].max(MIN_CAP),
    }
}

/// Connection and streaming settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlexivConfig {
    /// Robot serial number, e.g. `Rizon4s-123456`.
    pub serial: String,
    /// Gripper device name to enable (e.g. `Flexiv-GN01`); `None`: no gripper.
    pub gripper: Option<String>,
    /// Use `RT_CARTESIAN_MOTION_FORCE` (1 kHz streaming) instead of the NRT mode.
    pub realtime: bool,
    /// In NRT mode, forward every n-th command (10 = 100 Hz at a 1 kHz runtime).
    pub nrt_decimation: u32,
    /// How long to wait for the robot to become operational (s).
    pub connect_timeout_s: f64,
    /// Gripper velocity (m/s) and force limit (N).
    pub gripper_velocity: f64,
    /// Gripper force limit (N).
    pub gripper_force: f64,
}

impl Default for FlexivConfig {
    fn default() -> Self {
        FlexivConfig {
            serial: String::new(),
            gripper: None,
            realtime: false,
            nrt_decimation: 10,
            connect_timeout_s: 30.0,
            gripper_velocity: 0.05,
            gripper_force: 20.0,
        }
    }
}

fn kind_of(code: i32) -> &'static str {
    match code {
        1 => "null argument",
        2 => "invalid_argument",
        3 => "logic_error",
        4 => "runtime_error",
        6 => "timeout",
        _ => "exception",
    }
}

fn check(call: &'static str, code: i32, err: &ffi::hire_flexiv_error) -> Result<()> {
    if code == 0 {
        Ok(())
    } else {
        Err(Error::Flexiv {
            call,
            kind: kind_of(code),
            message: err.message(),
        })
    }
}

/// A Flexiv arm as a [`RobotBackend`].
pub struct FlexivBackend {
    h: NonNull<ffi::hire_flexiv_robot>,
    cfg: FlexivConfig,
    name: String,
    start: std::time::Instant,
    sim_t: f64,
    frame: Option<[f64; 7]>,
    axes: Option<([bool; 6], [f64; 3])>,
    sends: u64,
    last_hold: Option<bool>,
    last_ts: Option<i64>,
    gripper_range: Option<(f64, f64)>,
    gripper_sent: Option<f64>,
    gripper_cmd: f64,
    last_state: Option<RobotState>,
    last_cmd: Option<BackendCommand>,
    monitor: Option<Box<dyn TaskMonitor>>,
    limits: Limits,
}

// SAFETY: the handle is owned by this value and only used through `&mut self`; the RDK's
// `Robot` may be used from any thread as long as calls are not concurrent.
unsafe impl Send for FlexivBackend {}

impl FlexivBackend {
    /// Connect to the robot (blocking: the RDK enables it and waits until operational).
    pub fn connect(cfg: FlexivConfig, limits: Limits) -> Result<Self> {
        // SAFETY: a plain C function without arguments.
        let abi = unsafe { ffi::hire_flexiv_abi_version() };
        if abi != ffi::HIRE_FLEXIV_ABI_VERSION {
            return Err(Error::backend(
                "flexiv",
                format!(
                    "shim ABI version {abi}, expected {}",
                    ffi::HIRE_FLEXIV_ABI_VERSION
                ),
            ));
        }
        let serial = CString::new(cfg.serial.clone())
            .map_err(|_| Error::backend("flexiv", "serial number contains a NUL byte"))?;
        let gripper = cfg
            .gripper
            .as_ref()
            .map(|g| CString::new(g.clone()))
            .transpose()
            .map_err(|_| Error::backend("flexiv", "gripper name contains a NUL byte"))?;
        let mut err = ffi::hire_flexiv_error::new();
        // SAFETY: valid NUL-terminated strings (or null) and a valid error struct.
        let raw = unsafe {
            ffi::hire_flexiv_connect(
                serial.as_ptr(),
                gripper.as_ref().map_or(std::ptr::null(), |g| g.as_ptr()),
                cfg.connect_timeout_s,
                &mut err,
            )
        };
        let h = NonNull::new(raw).ok_or_else(|| Error::Flexiv {
            call: "hire_flexiv_connect",
            kind: kind_of(err.code),
            message: err.message(),
        })?;
        let mut b = FlexivBackend {
            h,
            name: format!("flexiv:{}", cfg.serial),
            cfg,
            start: std::time::Instant::now(),
            sim_t: 0.0,
            frame: None,
            axes: None,
            sends: 0,
            last_hold: None,
            last_ts: None,
            gripper_range: None,
            gripper_sent: None,
            gripper_cmd: 1.0,
            last_state: None,
            last_cmd: None,
            monitor: None,
            limits,
        };
        if b.cfg.gripper.is_some() {
            let (mut lo, mut hi) = (0.0, 0.0);
            let mut err = ffi::hire_flexiv_error::new();
            // SAFETY: valid handle and out-pointers.
            let code = unsafe {
                ffi::hire_flexiv_gripper_params(b.h.as_ptr(), &mut lo, &mut hi, &mut err)
            };
            check("hire_flexiv_gripper_params", code, &err)?;
            b.gripper_range = Some((lo, hi));
        }
        Ok(b)
    }

    /// Report stage outcomes through `monitor` (on hardware the task is outside the robot).
    pub fn with_task_monitor(mut self, monitor: Box<dyn TaskMonitor>) -> Self {
        self.monitor = Some(monitor);
        self
    }

    fn now(&self) -> Instant {
        if cfg!(feature = "flexiv-test-double") {
            Instant::from_secs_f64(self.sim_t)
        } else {
            Instant::from_secs_f64(self.start.elapsed().as_secs_f64())
        }
    }

    fn read(&mut self) -> Result<ffi::hire_flexiv_states> {
        let mut s = ffi::hire_flexiv_states::default();
        let mut err = ffi::hire_flexiv_error::new();
        // SAFETY: valid handle, out-struct and error struct.
        let code = unsafe { ffi::hire_flexiv_read_states(self.h.as_ptr(), &mut s, &mut err) };
        check("hire_flexiv_read_states", code, &err)?;
        if s.fault != 0 {
            return Err(Error::backend(
                &self.name,
                "the robot reports a fault (it has stopped; clear the fault before reconnecting)",
            ));
        }
        if s.operational == 0 {
            return Err(Error::backend(
                &self.name,
                "the robot is not operational (emergency stop engaged, or no longer enabled)",
            ));
        }
        Ok(s)
    }

    fn apply_settings(&mut self, rdk: &RdkCommand) -> Result<()> {
        let mut err = ffi::hire_flexiv_error::new();
        let frame_changed = self.frame.is_none_or(|f| {
            f.iter()
                .zip(&rdk.force_frame)
                .any(|(a, b)| (a - b).abs() > 1e-9)
        });
        if frame_changed {
            // SAFETY: valid handle, 7 doubles, error struct.
            let code = unsafe {
                ffi::hire_flexiv_set_force_control_frame(
                    self.h.as_ptr(),
                    ffi::COORD_WORLD,
                    rdk.force_frame.as_ptr(),
                    &mut err,
                )
            };
            check("hire_flexiv_set_force_control_frame", code, &err)?;
            self.frame = Some(rdk.force_frame);
        }
        if self.axes != Some((rdk.axes, rdk.axis_max_linear_vel)) {
            let enabled: [u8; 6] = rdk.axes.map(u8::from);
            // SAFETY: valid handle, 6 bytes, 3 doubles, error struct.
            let code = unsafe {
                ffi::hire_flexiv_set_force_control_axis(
                    self.h.as_ptr(),
                    enabled.as_ptr(),
                    rdk.axis_max_linear_vel.as_ptr(),
                    &mut err,
                )
            };
            check("hire_flexiv_set_force_control_axis", code, &err)?;
            self.axes = Some((rdk.axes, rdk.axis_max_linear_vel));
        }
        Ok(())
    }

    fn move_gripper(&mut self, opening: f64) -> Result<()> {
        let Some((lo, hi)) = self.gripper_range else {
            return Ok(());
        };
        if self
            .gripper_sent
            .is_some_and(|g| (g - opening).abs() < 0.02)
        {
            return Ok(());
        }
        let width = lo + opening.clamp(0.0, 1.0) * (hi - lo);
        let mut err = ffi::hire_flexiv_error::new();
        // SAFETY: valid handle and error struct.
        let code = unsafe {
            ffi::hire_flexiv_gripper_move(
                self.h.as_ptr(),
                width,
                self.cfg.gripper_velocity,
                self.cfg.gripper_force,
                &mut err,
            )
        };
        check("hire_flexiv_gripper_move", code, &err)?;
        self.gripper_sent = Some(opening);
        Ok(())
    }
}

impl Drop for FlexivBackend {
    fn drop(&mut self) {
        // SAFETY: the handle came from hire_flexiv_connect and is released exactly once.
        unsafe { ffi::hire_flexiv_disconnect(self.h.as_ptr()) }
    }
}

impl RobotBackend for FlexivBackend {
    fn name(&self) -> &str {
        &self.name
    }

    fn clock(&self) -> ClockKind {
        if cfg!(feature = "flexiv-test-double") {
            ClockKind::Simulated
        } else {
            ClockKind::Wall
        }
    }

    fn reset(&mut self, _seed: u64) -> Result<RobotState> {
        self.start = std::time::Instant::now();
        self.sim_t = 0.0;
        self.sends = 0;
        self.last_hold = None;
        self.last_ts = None;
        self.state()
    }

    fn state(&mut self) -> Result<RobotState> {
        let s = self.read()?;
        let state = RobotState {
            t: self.now(),
            tcp_pose: pose_from_rdk(&s.tcp_pose),
            tcp_twist: Twist::from_vector(Frame::World, Vector6::from_row_slice(&s.tcp_twist)),
            wrench_tcp: Wrench::from_vector(Frame::Tcp, Vector6::from_row_slice(&s.ext_wrench_tcp)),
            gripper: self.gripper_cmd,
        };
        self.last_state = Some(state.clone());
        Ok(state)
    }

    fn poll_wrench(&mut self) -> Result<Option<WrenchSample>> {
        let s = self.read()?;
        if self.last_ts == Some(s.timestamp_ns) {
            return Ok(None);
        }
        self.last_ts = Some(s.timestamp_ns);
        Ok(Some(WrenchSample {
            t: self.now(),
            wrench: Wrench::from_vector(Frame::Tcp, Vector6::from_row_slice(&s.ext_wrench_tcp)),
        }))
    }

    fn send(&mut self, cmd: &BackendCommand) -> Result<()> {
        // Defence in depth: the runtime clamps already; never forward anything else.
        let cmd = match self.limits.clamp(cmd) {
            Ok(c) => c,
            Err(_) => {
                let pose = self
                    .last_state
                    .as_ref()
                    .map(|s| s.tcp_pose)
                    .unwrap_or(cmd.pose_target);
                self.limits.hold(&pose, self.gripper_cmd)
            }
        };
        let rdk = map_command(&cmd);
        self.apply_settings(&rdk)?;
        let hold_changed = self.last_hold != Some(cmd.hold);
        let due = self.cfg.realtime
            || hold_changed
            || self
                .sends
                .is_multiple_of(u64::from(self.cfg.nrt_decimation.max(1)));
        self.sends += 1;
        self.last_hold = Some(cmd.hold);
        self.gripper_cmd = cmd.gripper;
        self.last_cmd = Some(cmd.clone());
        if due {
            let mf = ffi::hire_flexiv_motion_force {
                pose: rdk.pose,
                wrench: rdk.wrench,
                twist: rdk.twist,
                acc: [0.0; 6],
                max_linear_vel: rdk.max_linear_vel,
                max_angular_vel: rdk.max_angular_vel,
                max_linear_acc: rdk.max_linear_acc,
                max_angular_acc: rdk.max_angular_acc,
            };
            let mut err = ffi::hire_flexiv_error::new();
            if self.cfg.realtime {
                // SAFETY: valid handle, command and error struct.
                let code = unsafe {
                    ffi::hire_flexiv_stream_cartesian_motion_force(self.h.as_ptr(), &mf, &mut err)
                };
                check("hire_flexiv_stream_cartesian_motion_force", code, &err)?;
            } else {
                // SAFETY: valid handle, command and error struct.
                let code = unsafe {
                    ffi::hire_flexiv_send_cartesian_motion_force(self.h.as_ptr(), &mf, &mut err)
                };
                check("hire_flexiv_send_cartesian_motion_force", code, &err)?;
            }
        }
        self.move_gripper(cmd.gripper)
    }

    fn set_mode(&mut self, mode: ControlMode) -> Result<()> {
        let m = match mode {
            ControlMode::Idle => ffi::MODE_IDLE,
            ControlMode::MotionForce { realtime } if realtime || self.cfg.realtime => {
                ffi::MODE_RT_CARTESIAN_MOTION_FORCE
            }
            ControlMode::MotionForce { .. } => ffi::MODE_NRT_CARTESIAN_MOTION_FORCE,
        };
        let mut err = ffi::hire_flexiv_error::new();
        // SAFETY: valid handle and error struct.
        let code = unsafe { ffi::hire_flexiv_switch_mode(self.h.as_ptr(), m, &mut err) };
        check("hire_flexiv_switch_mode", code, &err)?;
        // Entering a mode resets the force-control frame and axes on the robot.
        self.frame = None;
        self.axes = None;
        self.last_hold = None;
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        let mut err = ffi::hire_flexiv_error::new();
        // SAFETY: valid handle and error struct.
        let code = unsafe { ffi::hire_flexiv_stop(self.h.as_ptr(), &mut err) };
        check("hire_flexiv_stop", code, &err)
    }

    /// The RDK has no cameras: views come from elsewhere (none here).
    fn render(&mut self, _view: &str) -> Result<Option<Image>> {
        Ok(None)
    }

    fn advance(&mut self, dt: f64) -> Result<()> {
        #[cfg(feature = "flexiv-test-double")]
        {
            // SAFETY: valid handle.
            unsafe { ffi::hire_flexiv_double_advance(self.h.as_ptr(), dt) };
            self.sim_t += dt;
        }
        let _ = dt;
        Ok(())
    }

    fn task_status(&mut self) -> TaskStatus {
        match (&mut self.monitor, &self.last_state, &self.last_cmd) {
            (Some(m), Some(s), Some(c)) => m.update(s.t, s, c),
            _ => TaskStatus::default(),
        }
    }
}

/// Inspection of, and fault injection into, the C test double (feature `flexiv-test-double`).
///
/// | armed with | what the RDK would do | what reaches Rust |
/// |---|---|---|
/// | [`DoubleFault::Throw`] | a call throws `std::invalid_argument` / `logic_error` / `runtime_error` / another exception | [`crate::Error::Flexiv`] with that `kind` and the call's name |
/// | [`DoubleFault::RobotFault`] | the robot faults and stops; `fault()` is true | [`crate::Error::Backend`] "reports a fault" from the next state read |
/// | [`DoubleFault::NotOperational`] | emergency stop: the robot stops, `operational()` is false | [`crate::Error::Backend`] "not operational" |
/// | [`DoubleFault::LostConnection`] | every call throws `runtime_error` | [`crate::Error::Flexiv`] `runtime_error`, every call |
/// | [`ConnectFault::NeverOperational`] | `Enable()` never makes it operational | [`crate::Error::Flexiv`] `timeout` from connect, after `connect_timeout_s` |
/// | [`ConnectFault::UnclearableFault`] | in fault, `ClearFault()` fails | [`crate::Error::Flexiv`] `runtime_error` from connect |
/// | [`ConnectFault::Unreachable`] | no robot answers | [`crate::Error::Flexiv`] `runtime_error` from connect |
#[cfg(feature = "flexiv-test-double")]
pub mod double;
