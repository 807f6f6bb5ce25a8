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

// ---- fault injection: each RDK failure mode reaches Rust as its error and holds the runtime ----

use hire_core::HoldCause;
use hire_robot::flexiv::double::{ConnectFault, DoubleFault, Exception, ShimCall};
use hire_robot::EndReason;

fn throw(call: ShimCall, exception: Exception, message: &str) -> DoubleFault {
    DoubleFault::Throw {
        call: Some(call),
        exception,
        count: Some(1),
        message: message.into(),
    }
}

#[test]
fn each_armed_fault_reaches_rust_as_its_error() {
    let exceptions = [
        Exception::InvalidArgument,
        Exception::Logic,
        Exception::Runtime,
        Exception::Other,
    ];
    for exception in exceptions {
        for call in [ShimCall::ReadStates, ShimCall::SendCartesian] {
            let mut b = connect(config());
            b.reset(0).unwrap();
            b.set_mode(ControlMode::MotionForce { realtime: false })
                .unwrap();
            b.double_arm_fault(0.01, &throw(call, exception, "injected"));
            // Before the armed time nothing fails.
            b.state().unwrap();
            b.send(&command()).unwrap();
            for _ in 0..10 {
                b.advance(1e-3).unwrap();
            }
            // NRT sends are decimated: the fault strikes the first one forwarded.
            let err = match call {
                ShimCall::ReadStates => b.state().unwrap_err(),
                _ => (0..10)
                    .find_map(|_| b.send(&command()).err())
                    .expect("a send reached the shim"),
            };
            let want_call = match call {
                ShimCall::ReadStates => "hire_flexiv_read_states",
                _ => "hire_flexiv_send_cartesian_motion_force",
            };
            match &err {
                Error::Flexiv {
                    call: c,
                    kind,
                    message,
                } => {
                    assert_eq!(*c, want_call, "{err}");
                    assert_eq!(*kind, exception.kind(), "{err}");
                    assert_eq!(message, "injected");
                }
                other => panic!("{exception:?} from {call:?}: {other}"),
            }
            // count = 1: the next call works again.
            b.state().unwrap();
        }
    }
    assert_eq!(Exception::InvalidArgument.kind(), "invalid_argument");
    assert_eq!(Exception::Logic.kind(), "logic_error");
    assert_eq!(Exception::Runtime.kind(), "runtime_error");

    // A fault: the robot stops; every state read reports it; commands are rejected.
    let mut b = connect(config());
    b.reset(0).unwrap();
    b.set_mode(ControlMode::MotionForce { realtime: false })
        .unwrap();
    b.double_arm_fault(0.0, &DoubleFault::RobotFault);
    for _ in 0..2 {
        let err = b.state().unwrap_err();
        assert!(
            matches!(&err, Error::Backend { message, .. } if message.contains("reports a fault")),
            "{err}"
        );
    }
    assert_eq!(b.double_log().mode, 0, "the faulted robot is idle");
    let err = b
        .set_mode(ControlMode::MotionForce { realtime: false })
        .unwrap_err();
    assert!(err.to_string().contains("logic_error"), "{err}");

    // Emergency stop: not operational.
    let mut b = connect(config());
    b.reset(0).unwrap();
    b.double_arm_fault(0.0, &DoubleFault::NotOperational);
    let err = b.poll_wrench().unwrap_err();
    assert!(
        matches!(&err, Error::Backend { message, .. } if message.contains("not operational")),
        "{err}"
    );

    // A lost connection: every call throws runtime_error from then on.
    let mut b = connect(config());
    b.reset(0).unwrap();
    b.double_arm_fault(0.0, &DoubleFault::LostConnection);
    for _ in 0..3 {
        let err = b.state().unwrap_err();
        assert!(
            matches!(&err, Error::Flexiv { kind: "runtime_error", message, .. } if message.contains("lost connection")),
            "{err}"
        );
    }
    let err = b.stop().unwrap_err();
    assert!(
        matches!(
            err,
            Error::Flexiv {
                call: "hire_flexiv_stop",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn connect_failures_reach_rust_as_their_errors() {
    // A robot that never becomes operational: a timeout, after the configured wait.
    FlexivBackend::double_arm_connect(ConnectFault::NeverOperational);
    let mut cfg = config();
    cfg.connect_timeout_s = 0.05;
    let t0 = std::time::Instant::now();
    let err = FlexivBackend::connect(cfg, Limits::default())
        .err()
        .unwrap();
    assert!(
        t0.elapsed().as_secs_f64() >= 0.05,
        "waited connect_timeout_s"
    );
    assert!(
        matches!(&err, Error::Flexiv { call: "hire_flexiv_connect", kind: "timeout", message } if message.contains("operational")),
        "{err}"
    );
    FlexivBackend::double_arm_connect(ConnectFault::UnclearableFault);
    let err = FlexivBackend::connect(config(), Limits::default())
        .err()
        .unwrap();
    assert!(
        matches!(&err, Error::Flexiv { kind: "runtime_error", message, .. } if message.contains("ClearFault")),
        "{err}"
    );
    FlexivBackend::double_arm_connect(ConnectFault::Unreachable);
    let err = FlexivBackend::connect(config(), Limits::default())
        .err()
        .unwrap();
    assert!(
        matches!(
            &err,
            Error::Flexiv {
                kind: "runtime_error",
                ..
            }
        ),
        "{err}"
    );
    // Armed once: the next connect works.
    assert!(FlexivBackend::connect(config(), Limits::default()).is_ok());
}

/// What a fault mid-episode must produce.
struct Expect {
    /// In the error message.
    message: &'static [&'static str],
    /// The hold command reached the robot.
    hold_sent: bool,
    /// The final stop reached the robot.
    stopped: bool,
}

#[test]
fn each_rdk_failure_mid_episode_puts_the_runtime_in_a_recorded_hold() {
    let cases: Vec<(DoubleFault, Expect)> = vec![
        (
            throw(
                ShimCall::SendCartesian,
                Exception::InvalidArgument,
                "bad pose",
            ),
            Expect {
                message: &[
                    "hire_flexiv_send_cartesian_motion_force",
                    "(invalid_argument)",
                    "bad pose",
                ],
                hold_sent: true,
                stopped: true,
            },
        ),
        (
            throw(ShimCall::SendCartesian, Exception::Logic, "wrong mode"),
            Expect {
                message: &["(logic_error)", "wrong mode"],
                hold_sent: true,
                stopped: true,
            },
        ),
        (
            throw(ShimCall::ReadStates, Exception::Runtime, "comms hiccup"),
            Expect {
                message: &["hire_flexiv_read_states", "(runtime_error)", "comms hiccup"],
                hold_sent: true,
                stopped: true,
            },
        ),
        (
            throw(ShimCall::ReadStates, Exception::Other, "bad_alloc"),
            Expect {
                message: &["(exception)", "bad_alloc"],
                hold_sent: true,
                stopped: true,
            },
        ),
        (
            DoubleFault::RobotFault,
            Expect {
                message: &[
                    "reports a fault",
                    "the hold command failed too",
                    "logic_error",
                ],
                hold_sent: false,
                stopped: true,
            },
        ),
        (
            DoubleFault::NotOperational,
            Expect {
                message: &["not operational", "the hold command failed too"],
                hold_sent: false,
                stopped: true,
            },
        ),
        (
            DoubleFault::LostConnection,
            Expect {
                message: &["lost connection", "the hold command failed too"],
                hold_sent: false,
                stopped: false,
            },
        ),
    ];
    for (fault, expect) in cases {
        let limits = Limits::default();
        let mut b = Recorder::new(connect(config()));
        // Move down at the speed limit: the arm is moving when the fault strikes.
        let reasoner = ScriptReasoner::new(|_k, obs| {
            let mut p = obs.tcp_pose;
            p.translation.z -= 0.2;
            p
        });
        let mut p = policy(reasoner, None, &limits);
        b.inner.double_arm_fault(0.5, &fault);
        let mut cfg = RuntimeConfig::default();
        cfg.episode.max_duration_s = 1.0;
        let rec = run_episode(&mut p, &mut b, &cfg, 0).unwrap();
        let what = format!("{fault:?}");
        let EndReason::BackendError { message } = &rec.end else {
            panic!("{what}: ended {:?}", rec.end);
        };
        for m in expect.message {
            assert!(message.contains(m), "{what}: {m:?} not in {message:?}");
        }
        assert_eq!(rec.holds.len(), 1, "{what}: {:?}", rec.holds);
        let h = &rec.holds[0];
        assert_eq!(h.cause, HoldCause::BackendFault, "{what}");
        assert!(
            h.detail.contains(expect.message[0]),
            "{what}: {:?}",
            h.detail
        );
        let t = h.t.as_secs_f64();
        assert!((0.5..0.511).contains(&t), "{what}: at {t}");
        assert_eq!(h.end, Some(h.t), "{what}: the episode ends at the fault");
        // The hold is at the last pose measured before the failure, and it is the last
        // command (no motion after the fault).
        let (n, last) = b.sent.last().cloned().unwrap();
        assert!(last.hold, "{what}: {last:?}");
        assert_eq!(last.pose_target, b.states[n - 1].tcp_pose, "{what}");
        assert_eq!(h.pose, b.states[n - 1].tcp_pose, "{what}");
        assert!(
            b.sent[..b.sent.len() - 1].iter().all(|(_, c)| !c.hold),
            "{what}"
        );
        let z0 = b.init.as_ref().unwrap().tcp_pose.translation.z;
        assert!(
            h.pose.translation.z < z0 - 0.03,
            "{what}: the arm had moved"
        );
        let log = b.inner.double_log();
        let at_robot = pose_from_rdk(&log.pose);
        if expect.hold_sent {
            assert!(
                (at_robot.translation.vector - h.pose.translation.vector).norm() < 1e-12,
                "{what}: the robot's last command is the hold"
            );
            assert!(log.wrench.iter().all(|w| *w == 0.0), "{what}");
        } else {
            assert!(
                (at_robot.translation.vector - h.pose.translation.vector).norm() > 1e-6,
                "{what}: the hold could not reach the robot"
            );
        }
        assert_eq!(log.counts[5], u64::from(expect.stopped), "{what}: stop");
        assert_eq!(b.stops, 1, "{what}: the runtime tried to stop");
    }
}
