//! Raw declarations of the C ABI in `shim/hire_flexiv_shim.h` (keep the two in sync).

#![allow(non_camel_case_types, dead_code)]

use std::os::raw::c_char;

pub const HIRE_FLEXIV_ABI_VERSION: u32 = 1;

pub const MODE_IDLE: i32 = 0;
pub const MODE_NRT_CARTESIAN_MOTION_FORCE: i32 = 1;
pub const MODE_RT_CARTESIAN_MOTION_FORCE: i32 = 2;
pub const COORD_WORLD: i32 = 0;

#[repr(C)]
pub struct hire_flexiv_error {
    pub code: i32,
    pub message: [c_char; 256],
}

impl hire_flexiv_error {
    pub fn new() -> Self {
        hire_flexiv_error {
            code: 0,
            message: [0; 256],
        }
    }

    pub fn message(&self) -> String {
        let bytes: Vec<u8> = self
            .message
            .iter()
            .take_while(|c| **c != 0)
            .map(|c| *c as u8)
            .collect();
        String::from_utf8_lossy(&bytes).into_owned()
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct hire_flexiv_motion_force {
    pub pose: [f64; 7],
    pub wrench: [f64; 6],
    pub twist: [f64; 6],
    pub acc: [f64; 6],
    pub max_linear_vel: f64,
    pub max_angular_vel: f64,
    pub max_linear_acc: f64,
    pub max_angular_acc: f64,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct hire_flexiv_states {
    pub tcp_pose: [f64; 7],
    pub tcp_twist: [f64; 6],
    pub ext_wrench_tcp: [f64; 6],
    pub ext_wrench_world: [f64; 6],
    pub timestamp_ns: i64,
    pub fault: i32,
    pub operational: i32,
}

#[repr(C)]
pub struct hire_flexiv_robot {
    _private: [u8; 0],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct hire_flexiv_double_log {
    pub mode: i32,
    pub frame_coord: i32,
    pub frame: [f64; 7],
    pub axes: [u8; 6],
    pub axis_max_vel: [f64; 3],
    pub last_cmd: hire_flexiv_motion_force,
    pub n_switch: u64,
    pub n_frame: u64,
    pub n_axis: u64,
    pub n_send: u64,
    pub n_stream: u64,
    pub n_stop: u64,
    pub n_gripper: u64,
    pub gripper_width: f64,
}

extern "C" {
    pub fn hire_flexiv_abi_version() -> u32;
    pub fn hire_flexiv_connect(
        serial: *const c_char,
        gripper_name: *const c_char,
        timeout_s: f64,
        err: *mut hire_flexiv_error,
    ) -> *mut hire_flexiv_robot;
    pub fn hire_flexiv_disconnect(r: *mut hire_flexiv_robot);
    pub fn hire_flexiv_switch_mode(
        r: *mut hire_flexiv_robot,
        mode: i32,
        err: *mut hire_flexiv_error,
    ) -> i32;
    pub fn hire_flexiv_set_force_control_frame(
        r: *mut hire_flexiv_robot,
        root_coord: i32,
        t_in_root: *const f64,
        err: *mut hire_flexiv_error,
    ) -> i32;
    pub fn hire_flexiv_set_force_control_axis(
        r: *mut hire_flexiv_robot,
        enabled: *const u8,
        max_linear_vel: *const f64,
        err: *mut hire_flexiv_error,
    ) -> i32;
    pub fn hire_flexiv_send_cartesian_motion_force(
        r: *mut hire_flexiv_robot,
        cmd: *const hire_flexiv_motion_force,
        err: *mut hire_flexiv_error,
    ) -> i32;
    pub fn hire_flexiv_stream_cartesian_motion_force(
        r: *mut hire_flexiv_robot,
        cmd: *const hire_flexiv_motion_force,
        err: *mut hire_flexiv_error,
    ) -> i32;
    pub fn hire_flexiv_read_states(
        r: *mut hire_flexiv_robot,
        out: *mut hire_flexiv_states,
        err: *mut hire_flexiv_error,
    ) -> i32;
    pub fn hire_flexiv_stop(r: *mut hire_flexiv_robot, err: *mut hire_flexiv_error) -> i32;
    pub fn hire_flexiv_gripper_params(
        r: *mut hire_flexiv_robot,
        min_width: *mut f64,
        max_width: *mut f64,
        err: *mut hire_flexiv_error,
    ) -> i32;
    pub fn hire_flexiv_gripper_move(
        r: *mut hire_flexiv_robot,
        width: f64,
        velocity: f64,
        force_limit: f64,
        err: *mut hire_flexiv_error,
    ) -> i32;
}

#[cfg(feature = "flexiv-test-double")]
extern "C" {
    pub fn hire_flexiv_double_inspect(
        r: *const hire_flexiv_robot,
        out: *mut hire_flexiv_double_log,
    ) -> i32;
    pub fn hire_flexiv_double_set_wall(r: *mut hire_flexiv_robot, wall_z: f64, stiffness: f64);
    pub fn hire_flexiv_double_advance(r: *mut hire_flexiv_robot, dt: f64);
    pub fn hire_flexiv_double_fail_next(
        r: *mut hire_flexiv_robot,
        code: i32,
        message: *const c_char,
    );
    pub fn hire_flexiv_double_arm_fault(
        r: *mut hire_flexiv_robot,
        kind: i32,
        at_s: f64,
        calls: u32,
        code: i32,
        count: i32,
        message: *const c_char,
    );
    pub fn hire_flexiv_double_arm_connect(behavior: i32);
}

// hire_flexiv_double_fault_kind
pub const DOUBLE_FAULT_THROW: i32 = 1;
pub const DOUBLE_FAULT_ROBOT_FAULT: i32 = 2;
pub const DOUBLE_FAULT_NOT_OPERATIONAL: i32 = 3;
pub const DOUBLE_FAULT_LOST_CONNECTION: i32 = 4;

// hire_flexiv_double_connect
pub const DOUBLE_CONNECT_NEVER_OPERATIONAL: i32 = 1;
pub const DOUBLE_CONNECT_UNCLEARABLE_FAULT: i32 = 2;
pub const DOUBLE_CONNECT_UNREACHABLE: i32 = 3;
