//! `Limits::clamp` never lets a command past the limits, whatever the input (NaN included).

use hire_core::{Action, ActionChunk, BackendCommand, HoldCause, Instant, Limits, Pose};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3, Vector6};
use proptest::prelude::*;

fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1e9f64..1e9,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        2 => -20.0f64..20.0,
    ]
}

fn command() -> impl Strategy<Value = BackendCommand> {
    (
        prop::array::uniform6(wild()),
        prop::array::uniform6(wild()),
        prop::array::uniform6(any::<bool>()),
        prop::array::uniform4(wild()),
        wild(),
    )
        .prop_map(|(w, tw, s, caps, g)| BackendCommand {
            pose_target: Isometry3::from_parts(
                Translation3::new(0.4, 0.0, 0.2),
                UnitQuaternion::new_unchecked(Quaternion::new(caps[3].min(2.0), 0.0, 0.0, 0.3)),
            ),
            twist_target: Vector6::from(tw),
            wrench_target: Vector6::from(w),
            force_axes: s,
            force_frame: Isometry3::identity(),
            max_vel: [caps[0], caps[1]],
            max_acc: [caps[2], caps[0]],
            gripper: g,
            hold: false,
        })
}

proptest! {
    #[test]
    fn clamp_is_admitted_or_a_hold(cmd in command()) {
        let limits = Limits::default();
        match limits.clamp(&cmd) {
            Ok(out) => {
                prop_assert!(limits.admits(&out), "{out:?}");
                prop_assert!((out.pose_target.rotation.norm() - 1.0).abs() < 1e-9);
                for i in 0..6 {
                    if !cmd.force_axes[i] { prop_assert_eq!(out.wrench_target[i], 0.0); }
                }
            }
            Err(cause) => {
                prop_assert_eq!(cause, HoldCause::NonFiniteCommand);
                let hold = limits.hold(&cmd.pose_target, cmd.gripper);
                prop_assert!(limits.admits(&hold) && hold.hold);
            }
        }
    }
}

#[test]
fn finite_in_range_commands_pass_unchanged() {
    let limits = Limits::default();
    let mut cmd = limits.hold(&Pose::translation(0.1, 0.2, 0.3), 0.4);
    cmd.hold = false;
    cmd.force_axes[2] = true;
    cmd.wrench_target[2] = -3.0;
    cmd.twist_target[0] = 0.1;
    assert_eq!(limits.clamp(&cmd).unwrap(), cmd);
    cmd.wrench_target[2] = -300.0;
    assert_eq!(limits.clamp(&cmd).unwrap().wrench_target[2], -15.0);
    assert!(Limits {
        max_delta_perp: -1.0,
        ..Limits::default()
    }
    .validate()
    .is_err());
}

#[test]
fn chunk_sampling_interpolates_and_holds_at_the_ends() {
    let a = |x: f64| Action {
        tcp_target: Pose::translation(x, 0.0, 0.0),
        gripper: x,
    };
    let chunk = ActionChunk {
        t0: Instant::from_secs_f64(1.0),
        dt: 0.1,
        actions: vec![a(0.0), a(1.0), a(3.0)],
    };
    let at = |s: f64| {
        chunk
            .sample(Instant::from_secs_f64(s))
            .unwrap()
            .tcp_target
            .translation
            .vector
    };
    assert!((at(0.5) - Vector3::zeros()).norm() < 1e-12);
    assert!((at(1.05) - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-9);
    assert!((at(1.15) - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-9);
    assert!((at(9.0) - Vector3::new(3.0, 0.0, 0.0)).norm() < 1e-12);
    assert_eq!(chunk.t_end(), Instant::from_secs_f64(1.2));
}
