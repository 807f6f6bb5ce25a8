//! The Flexiv backend against the C test double of the shim ABI (feature
//! `flexiv-test-double`): the BackendCommand → RDK mapping field by field, the sensed-wrench
//! sign convention end to end, call rates, errors, and a whole episode.
#![cfg(feature = "flexiv-test-double")]

mod common;

use common::*;
use hire_core::{BackendCommand, Limits};
use hire_robot::flexiv::{map_command, pose_from_rdk, pose_to_rdk, FlexivBackend, FlexivConfig};
use hire_robot::{run_episode, ControlMode, Error, RobotBackend, RuntimeConfig};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use std::f64::consts::FRAC_PI_2;

fn connect(cfg: FlexivConfig) -> FlexivBackend {
    FlexivBackend::connect(cfg, Limits::default()).unwrap()
}

fn config() -> FlexivConfig {
    FlexivConfig {
        serial: "Rizon4s-123456".into(),
        ..Default::default()
    }
}

fn command() -> BackendCommand {
    let limits = Limits::default();
    // Tool rotated 90° about world x; force frame rotated 90° about z and offset.
    let pose = Isometry3::from_parts(
        Translation3::new(0.4, -0.1, 0.25),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2),
    );
    let frame = Isometry3::from_parts(
        Translation3::new(0.5, 0.0, 0.02),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2),
    );
    let cmd = BackendCommand {
        pose_target: pose,
        twist_target: Vector6::new(0.01, -0.02, 0.03, 0.1, -0.2, 0.3),
        wrench_target: Vector6::new(1.0, -2.0, -5.0, 0.1, 0.2, -0.3),
        force_axes: [false, false, true, false, false, true],
        force_frame: frame,
        max_vel: [0.2, 0.8],
        max_acc: [1.5, 4.0],
        gripper: 0.5,
        hold: false,
    };
    limits.clamp(&cmd).unwrap()
}

#[test]
fn command_maps_field_by_field_to_the_rdk() {
    let cmd = command();
    let s = std::f64::consts::FRAC_1_SQRT_2;
    // Pure mapping.
    let rdk = map_command(&cmd);
    let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
    assert!(
        close(&rdk.pose, &[0.4, -0.1, 0.25, s, s, 0.0, 0.0]),
        "{:?}",
        rdk.pose
    ); // qw first
    assert!(
        close(&rdk.force_frame, &[0.5, 0.0, 0.02, s, 0.0, 0.0, s]),
        "{:?}",
        rdk.force_frame
    );
    assert_eq!(rdk.axes, [false, false, true, false, false, true]);
    // Exerted → sensed: negated on force axes, zero elsewhere.
    assert!(
        close(&rdk.wrench, &[0.0, 0.0, 5.0, 0.0, 0.0, 0.3]),
        "{:?}",
        rdk.wrench
    );
    assert!(close(&rdk.twist, &[0.01, -0.02, 0.03, 0.1, -0.2, 0.3]));
    assert_eq!(rdk.axis_max_linear_vel, [0.2; 3]);
    assert_eq!(
        [
            rdk.max_linear_vel,
            rdk.max_angular_vel,
            rdk.max_linear_acc,
            rdk.max_angular_acc
        ],
        [0.2, 0.8, 1.5, 4.0]
    );
    let back = pose_from_rdk(&pose_to_rdk(&cmd.pose_target));
    assert!((back.translation.vector - cmd.pose_target.translation.vector).norm() < 1e-15);
    assert!(back.rotation.angle_to(&cmd.pose_target.rotation) < 1e-12);

    // Through the backend, the shim and the double: the same numbers arrive at the "RDK".
    let mut cfg = config();
    cfg.gripper = Some("Flexiv-GN01".into());
    let mut b = connect(cfg);
    b.reset(0).unwrap();
    b.set_mode(ControlMode::MotionForce { realtime: false })
        .unwrap();
    b.send(&cmd).unwrap();
    let log = b.double_log();
    assert_eq!(log.mode, 1, "NRT_CARTESIAN_MOTION_FORCE");
    assert_eq!(log.frame_coord, 0, "force frame given in WORLD");
    assert!(close(&log.frame, &rdk.force_frame));
    assert_eq!(log.axes, rdk.axes);
    assert_eq!(log.axis_max_vel, rdk.axis_max_linear_vel);
    assert!(close(&log.pose, &rdk.pose));
    assert!(close(&log.wrench, &rdk.wrench));
    assert!(close(&log.twist, &rdk.twist));
    assert_eq!(log.caps, [0.2, 0.8, 1.5, 4.0]);
    assert!(
        (log.gripper_width - 0.04).abs() < 1e-12,
        "opening 0.5 of 0.08 m"
    );
    assert_eq!(log.counts[..4], [1, 1, 1, 1]);
}

#[test]
fn velocity_protection_is_clamped_into_the_rdk_range() {
    let mut cmd = command();
    cmd.max_vel = [0.001, 0.5];
    let rdk = map_command(&cmd);
    assert_eq!(rdk.axis_max_linear_vel, [0.005; 3]);
    assert!(rdk.max_linear_vel > 0.0, "the RDK rejects a zero cap");
    let mut b = connect(config());
    b.reset(0).unwrap();
    b.set_mode(ControlMode::MotionForce { realtime: false })
        .unwrap();
    b.send(&cmd).unwrap(); // the double rejects out-of-range values like the RDK
}

#[test]
fn a_commanded_push_is_sensed_with_the_rdk_sign() {
    // Press 5 N down (exerted −z on a table below the tool), force-controlled along world z.
    let mut b = connect(config());
    let s0 = b.reset(0).unwrap();
    b.set_mode(ControlMode::MotionForce { realtime: false })
        .unwrap();
    b.double_set_wall(s0.tcp_pose.translation.z - 0.01, 5000.0);
    let mut cmd = Limits::default().hold(&s0.tcp_pose, 1.0);
    cmd.hold = false;
    cmd.force_axes[2] = true;
    cmd.wrench_target[2] = -5.0;
    for _ in 0..3000 {
        b.send(&cmd).unwrap();
        b.advance(1e-3).unwrap();
    }
    let st = b.state().unwrap();
    let fz = st.wrench_tcp.force().z;
    assert!(
        (fz - 5.0).abs() < 0.3,
        "sensed reaction +5 N along z, got {fz}"
    );
    assert!(
        st.tcp_pose.translation.z < s0.tcp_pose.translation.z - 0.009,
        "moved down onto the wall"
    );
    let w = b.poll_wrench().unwrap().unwrap();
    assert!((w.wrench.v[2] - fz).abs() < 1e-9);
    assert!(
        b.poll_wrench().unwrap().is_none(),
        "no new sample without a new robot timestamp"
    );
}

#[test]
fn blocking_settings_are_sent_only_on_change_and_nrt_is_decimated() {
    let mut b = connect(config());
    b.reset(0).unwrap();
    b.set_mode(ControlMode::MotionForce { realtime: false })
        .unwrap();
    let cmd = command();
    for _ in 0..100 {
        b.send(&cmd).unwrap();
    }
    let log = b.double_log();
    assert_eq!(log.counts[1], 1, "SetForceControlFrame once");
    assert_eq!(log.counts[2], 1, "SetForceControlAxis once");
    assert_eq!(log.counts[3], 10, "NRT at 1/10 of the control rate");
    let mut other = cmd.clone();
    other.force_axes = [false; 6];
    other.wrench_target = Vector6::zeros();
    b.send(&other).unwrap(); // the 101st command: on the 1/10 grid
    assert_eq!(b.double_log().counts[3], 11);
    assert_eq!(b.double_log().counts[2], 2);
    assert_eq!(b.double_log().axes, [false; 6]);
    // A hold is forwarded at once (the 102nd command, off the grid).
    let hold = Limits::default().hold(&cmd.pose_target, 1.0);
    b.send(&hold).unwrap();
    assert_eq!(b.double_log().counts[3], 12);
    // RT mode streams every command.
    let mut cfg = config();
    cfg.realtime = true;
    let mut rt = connect(cfg);
    rt.reset(0).unwrap();
    rt.set_mode(ControlMode::MotionForce { realtime: true })
        .unwrap();
    for _ in 0..20 {
        rt.send(&cmd).unwrap();
    }
    assert_eq!(rt.double_log().mode, 2);
    assert_eq!(rt.double_log().counts[4], 20);
}

#[test]
fn rdk_exceptions_become_errors() {
    let err = FlexivBackend::connect(
        FlexivConfig {
            serial: "bogus".into(),
            ..Default::default()
        },
        Limits::default(),
    )
    .err()
    .unwrap();
    assert!(
        matches!(
            err,
            Error::Flexiv {
                kind: "invalid_argument",
                ..
            }
        ),
        "{err}"
    );
    let mut b = connect(config());
    b.reset(0).unwrap();
    // Commands before the mode switch are a logic_error in the RDK.
    let err = b.send(&command()).unwrap_err();
    assert!(
        matches!(
            err,
            Error::Flexiv {
                kind: "logic_error",
                ..
            }
        ),
        "{err}"
    );
    b.set_mode(ControlMode::MotionForce { realtime: false })
        .unwrap();
    b.double_fail_next(4, "robot is not operational");
    let err = b.state().unwrap_err().to_string();
    assert!(
        err.contains("runtime_error") && err.contains("not operational"),
        "{err}"
    );
    assert!(b.state().is_ok(), "the next call works again");
}

#[test]
fn an_episode_runs_end_to_end_on_the_flexiv_double() {
    let limits = Limits::default();
    let mut b = connect(config());
    // The double's TCP starts at z = 0.3; a table 2 cm below.
    let reasoner = ScriptReasoner::new(|_k, obs| {
        let mut p = obs.tcp_pose;
        p.translation.z = 0.27;
        p
    });
    let calls = reasoner.calls.clone();
    let exec = RecExecutor::new();
    let elog = exec.log.clone();
    let mut p = policy(reasoner, Some(executor_parts(exec)), &limits);
    b.double_set_wall(0.28, 3000.0);
    let mut cfg = RuntimeConfig::default();
    cfg.episode.max_duration_s = 2.0;
    let rec = run_episode(&mut p, &mut b, &cfg, 0).unwrap();
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    assert_eq!(
        rec.telemetry.intervals.len(),
        1,
        "contact with the table hands over authority"
    );
    assert!(!elog.lock().unwrap().steps.is_empty());
    // In contact the executor presses 3 N: the double senses ≈ +3 N (reaction, TCP z).
    let st = b.state().unwrap();
    assert!(
        (st.wrench_tcp.force().z - 3.0).abs() < 0.5,
        "{:?}",
        st.wrench_tcp
    );
    assert!(!calls.lock().unwrap().is_empty());
    let log = b.double_log();
    assert_eq!(log.counts[5], 1, "stopped at the end of the episode");
    assert!(
        log.counts[3] >= 190 && log.counts[3] <= 220,
        "≈100 Hz NRT: {}",
        log.counts[3]
    );
}
