//! The C test double of the RDK shim (feature `flexiv-test-double`): arm faults, exceptions
//! and connect failures from Rust, so tests drive every error path of [`super::FlexivBackend`].

use super::{ffi, FlexivBackend};

/// A shim call that a [`DoubleFault::Throw`] can target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShimCall {
    /// `hire_flexiv_switch_mode`.
    SwitchMode = 1 << 0,
    /// `hire_flexiv_set_force_control_frame`.
    ForceControlFrame = 1 << 1,
    /// `hire_flexiv_set_force_control_axis`.
    ForceControlAxis = 1 << 2,
    /// `hire_flexiv_send_cartesian_motion_force` (NRT).
    SendCartesian = 1 << 3,
    /// `hire_flexiv_stream_cartesian_motion_force` (RT).
    StreamCartesian = 1 << 4,
    /// `hire_flexiv_read_states` (every state read and wrench poll).
    ReadStates = 1 << 5,
    /// `hire_flexiv_stop`.
    Stop = 1 << 6,
    /// `hire_flexiv_gripper_params` and `hire_flexiv_gripper_move`.
    Gripper = 1 << 7,
}

/// The C++ exception a [`DoubleFault::Throw`] stands for (the shim's error codes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exception {
    /// `std::invalid_argument`.
    InvalidArgument = 2,
    /// `std::logic_error` (wrong mode, not enabled).
    Logic = 3,
    /// `std::runtime_error` (not operational, communication).
    Runtime = 4,
    /// Any other exception.
    Other = 5,
}

impl Exception {
    /// The `kind` that [`crate::Error::Flexiv`] reports for it.
    pub fn kind(self) -> &'static str {
        super::kind_of(self as i32)
    }
}

/// A fault the C model strikes with once its time reaches the armed instant.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DoubleFault {
    /// `call` (`None`: every call) throws `exception` with `message`, `count` times
    /// (`None`: every such call from then on).
    Throw {
        /// The targeted call.
        call: Option<ShimCall>,
        /// What it throws.
        exception: Exception,
        /// How many calls fail.
        count: Option<u32>,
        /// The exception's `what()`.
        message: String,
    },
    /// The robot faults and stops (states report `fault`).
    RobotFault,
    /// Emergency stop: the robot stops, states report it not operational.
    NotOperational,
    /// The connection is lost: every call throws `runtime_error`.
    LostConnection,
}

/// What the next [`FlexivBackend::connect`] on the calling thread meets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConnectFault {
    /// The robot never becomes operational: a `timeout` after `connect_timeout_s`.
    NeverOperational,
    /// The robot is in a fault that cannot be cleared.
    UnclearableFault,
    /// No robot answers.
    Unreachable,
}

/// What the test double has received, as the RDK would.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoubleLog {
    /// Current mode (0 idle, 1 NRT motion–force, 2 RT motion–force).
    pub mode: i32,
    /// `SetForceControlFrame` root coordinate (0 = WORLD).
    pub frame_coord: i32,
    /// `SetForceControlFrame` transform `[x, y, z, qw, qx, qy, qz]`.
    pub frame: [f64; 7],
    /// `SetForceControlAxis` flags.
    pub axes: [bool; 6],
    /// `SetForceControlAxis` velocity protection (m/s).
    pub axis_max_vel: [f64; 3],
    /// The last motion–force command: pose `[x, y, z, qw, qx, qy, qz]`.
    pub pose: [f64; 7],
    /// Its wrench (sensed convention).
    pub wrench: [f64; 6],
    /// Its twist.
    pub twist: [f64; 6],
    /// Its caps `[max_linear_vel, max_angular_vel, max_linear_acc, max_angular_acc]`.
    pub caps: [f64; 4],
    /// Call counts: switch, frame, axis, send (NRT), stream (RT), stop, gripper.
    pub counts: [u64; 7],
    /// Last gripper width (m).
    pub gripper_width: f64,
}

impl FlexivBackend {
    /// What the double received.
    pub fn double_log(&self) -> DoubleLog {
        let mut l = super::ffi::hire_flexiv_double_log::default();
        // SAFETY: valid handle and out-struct.
        unsafe { super::ffi::hire_flexiv_double_inspect(self.h.as_ptr(), &mut l) };
        let c = l.last_cmd;
        DoubleLog {
            mode: l.mode,
            frame_coord: l.frame_coord,
            frame: l.frame,
            axes: l.axes.map(|a| a != 0),
            axis_max_vel: l.axis_max_vel,
            pose: c.pose,
            wrench: c.wrench,
            twist: c.twist,
            caps: [
                c.max_linear_vel,
                c.max_angular_vel,
                c.max_linear_acc,
                c.max_angular_acc,
            ],
            counts: [
                l.n_switch,
                l.n_frame,
                l.n_axis,
                l.n_send,
                l.n_stream,
                l.n_stop,
                l.n_gripper,
            ],
            gripper_width: l.gripper_width,
        }
    }

    /// Put a wall at `z = wall_z` (world, m) with `stiffness` (N/m) below the tool.
    pub fn double_set_wall(&mut self, wall_z: f64, stiffness: f64) {
        // SAFETY: valid handle.
        unsafe { super::ffi::hire_flexiv_double_set_wall(self.h.as_ptr(), wall_z, stiffness) }
    }

    /// Make the next shim call fail as if the RDK threw (`code` as in the shim header).
    pub fn double_fail_next(&mut self, code: i32, message: &str) {
        let m = std::ffi::CString::new(message).unwrap_or_default();
        // SAFETY: valid handle and NUL-terminated string.
        unsafe { super::ffi::hire_flexiv_double_fail_next(self.h.as_ptr(), code, m.as_ptr()) }
    }

    /// Arm `fault` to strike at model time `at_s` (s since connect; the model's time
    /// advances with [`crate::RobotBackend::advance`]). One fault is armed at a time.
    pub fn double_arm_fault(&mut self, at_s: f64, fault: &DoubleFault) {
        let (kind, calls, code, count, message) = match fault {
            DoubleFault::Throw {
                call,
                exception,
                count,
                message,
            } => (
                ffi::DOUBLE_FAULT_THROW,
                call.map_or(0, |c| c as u32),
                *exception as i32,
                count.map_or(0, |n| i32::try_from(n.max(1)).unwrap_or(i32::MAX)),
                message.as_str(),
            ),
            DoubleFault::RobotFault => (ffi::DOUBLE_FAULT_ROBOT_FAULT, 0, 0, 0, ""),
            DoubleFault::NotOperational => (ffi::DOUBLE_FAULT_NOT_OPERATIONAL, 0, 0, 0, ""),
            DoubleFault::LostConnection => (ffi::DOUBLE_FAULT_LOST_CONNECTION, 0, 0, 0, ""),
        };
        let m = std::ffi::CString::new(message).unwrap_or_default();
        // SAFETY: valid handle and NUL-terminated string.
        unsafe {
            ffi::hire_flexiv_double_arm_fault(
                self.h.as_ptr(),
                kind,
                at_s,
                calls,
                code,
                count,
                m.as_ptr(),
            )
        }
    }

    /// Make the next [`FlexivBackend::connect`] on this thread meet `fault`.
    pub fn double_arm_connect(fault: ConnectFault) {
        let b = match fault {
            ConnectFault::NeverOperational => ffi::DOUBLE_CONNECT_NEVER_OPERATIONAL,
            ConnectFault::UnclearableFault => ffi::DOUBLE_CONNECT_UNCLEARABLE_FAULT,
            ConnectFault::Unreachable => ffi::DOUBLE_CONNECT_UNREACHABLE,
        };
        // SAFETY: a plain C function setting a thread-local.
        unsafe { ffi::hire_flexiv_double_arm_connect(b) }
    }
}
