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

/// Limits that differ per axis and from the defaults (positive, finite).
fn any_limits() -> impl Strategy<Value = Limits> {
    (
        prop::array::uniform6(1e-3f64..60.0),
        prop::array::uniform6(1e-3f64..4.0),
        1e-4f64..0.05,
        1e-4f64..0.5,
        prop::array::uniform2(1e-2f64..20.0),
    )
        .prop_map(|(w, tw, dp, rho, acc)| Limits {
            max_wrench: w,
            max_twist: tw,
            max_delta_perp: dp,
            max_rho_rate: rho,
            max_acc: acc,
            max_tracking_error: [0.025, 0.15],
            max_contact_tracking_error: [0.005, 0.04],
            contact_force_n: 1.0,
        })
}

fn all_finite(c: &BackendCommand) -> bool {
    let iso = |p: &Isometry3<f64>| {
        p.translation.vector.iter().all(|x| x.is_finite())
            && p.rotation.coords.iter().all(|x| x.is_finite())
    };
    iso(&c.pose_target)
        && iso(&c.force_frame)
        && c.twist_target.iter().all(|x| x.is_finite())
        && c.wrench_target.iter().all(|x| x.is_finite())
        && c.max_vel.iter().chain(&c.max_acc).all(|x| x.is_finite())
        && c.gripper.is_finite()
}

proptest! {
    /// Field by field, `clamp` applies *these* limits (not the defaults), and fails exactly
    /// when a field is not finite.
    #[test]
    fn clamp_applies_the_given_limits_field_by_field(limits in any_limits(), cmd in command()) {
        prop_assert!(limits.validate().is_ok());
        match limits.clamp(&cmd) {
            Ok(out) => {
                prop_assert!(all_finite(&cmd));
                prop_assert!(limits.admits(&out), "{out:?}");
                for i in 0..6 {
                    let w = if cmd.force_axes[i] {
                        cmd.wrench_target[i].clamp(-limits.max_wrench[i], limits.max_wrench[i])
                    } else {
                        0.0
                    };
                    prop_assert_eq!(out.wrench_target[i], w, "wrench axis {}", i);
                    prop_assert_eq!(
                        out.twist_target[i],
                        cmd.twist_target[i].clamp(-limits.max_twist[i], limits.max_twist[i]),
                        "twist axis {}", i
                    );
                }
                let lin = limits.max_twist[..3].iter().cloned().fold(f64::INFINITY, f64::min);
                let ang = limits.max_twist[3..].iter().cloned().fold(f64::INFINITY, f64::min);
                prop_assert_eq!(out.max_vel, [cmd.max_vel[0].clamp(0.0, lin), cmd.max_vel[1].clamp(0.0, ang)]);
                prop_assert_eq!(
                    out.max_acc,
                    [cmd.max_acc[0].clamp(0.0, limits.max_acc[0]), cmd.max_acc[1].clamp(0.0, limits.max_acc[1])]
                );
                prop_assert_eq!(out.gripper, cmd.gripper.clamp(0.0, 1.0));
                prop_assert_eq!(out.force_axes, cmd.force_axes);
                prop_assert_eq!(out.hold, cmd.hold);
                prop_assert_eq!(out.pose_target.translation, cmd.pose_target.translation);
                prop_assert!((out.pose_target.rotation.norm() - 1.0).abs() < 1e-9);
                prop_assert!(out.pose_target.rotation.angle_to(&UnitQuaternion::new_normalize(cmd.pose_target.rotation.into_inner())) < 1e-12);
            }
            Err(cause) => {
                prop_assert_eq!(cause, HoldCause::NonFiniteCommand);
                prop_assert!(!all_finite(&cmd), "a finite command was refused: {cmd:?}");
                let hold = limits.hold(&cmd.pose_target, cmd.gripper);
                prop_assert!(limits.admits(&hold) && hold.hold);
            }
        }
    }
}

#[test]
fn admits_rejects_each_field_just_outside_the_limits() {
    let limits = Limits {
        max_wrench: [4.0, 5.0, 6.0, 0.2, 0.3, 0.4],
        max_twist: [0.03, 0.04, 0.05, 0.2, 0.3, 0.4],
        max_delta_perp: 0.002,
        max_rho_rate: 0.02,
        max_acc: [0.5, 1.5],
        max_tracking_error: [0.004, 0.05],
        max_contact_tracking_error: [0.002, 0.02],
        contact_force_n: 0.5,
    };
    assert_eq!(limits.linear_speed_cap(), 0.03);
    assert_eq!(limits.angular_speed_cap(), 0.2);
    let mut base = limits.hold(&Pose::translation(0.1, 0.2, 0.3), 0.5);
    base.force_axes = [true; 6];
    base.wrench_target = Vector6::from(limits.max_wrench);
    base.twist_target = -Vector6::from(limits.max_twist);
    assert!(limits.admits(&base), "at the bounds is inside");
    assert_eq!(
        limits.clamp(&base).unwrap().wrench_target,
        base.wrench_target
    );
    let eps = 1e-9;
    let mut outside: Vec<BackendCommand> = Vec::new();
    for i in 0..6 {
        let mut c = base.clone();
        c.wrench_target[i] += eps;
        outside.push(c);
        let mut c = base.clone();
        c.wrench_target[i] = -c.wrench_target[i] - eps;
        outside.push(c);
        let mut c = base.clone();
        c.twist_target[i] -= eps;
        outside.push(c);
        let mut c = base.clone();
        c.force_axes[i] = false; // a wrench on an unselected axis
        outside.push(c);
    }
    for (j, field) in [0.03 + eps, 0.2 + eps].iter().enumerate() {
        let mut c = base.clone();
        c.max_vel[j] = *field;
        outside.push(c);
        let mut c = base.clone();
        c.max_acc[j] = limits.max_acc[j] + eps;
        outside.push(c);
    }
    for g in [-eps, 1.0 + eps] {
        let mut c = base.clone();
        c.gripper = g;
        outside.push(c);
    }
    for (n, c) in outside.iter().enumerate() {
        assert!(!limits.admits(c), "case {n} admitted: {c:?}");
        let back = limits.clamp(c).unwrap();
        assert!(
            limits.admits(&back),
            "case {n}: clamp brings it back inside"
        );
    }
    // The defaults would admit most of these: the test is about *these* limits.
    assert!(
        outside
            .iter()
            .filter(|c| Limits::default().admits(c))
            .count()
            > 20
    );
}

#[test]
fn a_hold_is_still_zero_effort_whatever_the_gripper() {
    let limits = Limits {
        max_twist: [0.03, 0.04, 0.05, 0.2, 0.3, 0.4],
        max_acc: [0.5, 1.5],
        ..Limits::default()
    };
    let pose = Pose::translation(0.1, -0.2, 0.3);
    for (g, want) in [
        (f64::NAN, 1.0),
        (f64::INFINITY, 1.0),
        (-3.0, 0.0),
        (7.0, 1.0),
        (0.25, 0.25),
    ] {
        let h = limits.hold(&pose, g);
        assert!(h.hold && limits.admits(&h));
        assert_eq!(h.pose_target, pose);
        assert_eq!(h.gripper, want, "gripper {g}");
        assert_eq!(h.twist_target, Vector6::zeros());
        assert_eq!(h.wrench_target, Vector6::zeros());
        assert_eq!(h.force_axes, [false; 6]);
        assert_eq!(h.max_vel, [0.03, 0.2]);
        assert_eq!(h.max_acc, [0.5, 1.5]);
    }
}

#[test]
fn the_tracking_error_bounds_are_validated_and_default_when_missing() {
    // A config or checkpoint written before the bounds existed loads with the defaults.
    let old: Limits = toml::from_str(
        "max_wrench = [15.0, 15.0, 15.0, 1.5, 1.5, 1.5]\n\
         max_twist = [0.25, 0.25, 0.25, 1.0, 1.0, 1.0]\n\
         max_delta_perp = 0.005\nmax_rho_rate = 0.05\nmax_acc = [2.0, 5.0]\n",
    )
    .unwrap();
    assert_eq!(old, Limits::default());
    assert_eq!(old.max_tracking_error, [0.025, 0.15]);
    assert_eq!(old.max_contact_tracking_error, [0.005, 0.04]);
    assert_eq!(old.contact_force_n, 1.0);
    let set: Limits = toml::from_str(
        "max_wrench = [15.0, 15.0, 15.0, 1.5, 1.5, 1.5]\n\
         max_twist = [0.25, 0.25, 0.25, 1.0, 1.0, 1.0]\n\
         max_delta_perp = 0.005\nmax_rho_rate = 0.05\nmax_acc = [2.0, 5.0]\n\
         max_tracking_error = [0.002, 0.01]\n\
         max_contact_tracking_error = [0.001, 0.005]\ncontact_force_n = 2.5\n",
    )
    .unwrap();
    assert_eq!(set.max_tracking_error, [0.002, 0.01]);
    assert_eq!(set.max_contact_tracking_error, [0.001, 0.005]);
    assert_eq!(set.contact_force_n, 2.5);
    assert!(set.validate().is_ok());
    for bad in [
        [0.0, 0.04],
        [0.005, -1.0],
        [f64::NAN, 0.04],
        [0.005, f64::INFINITY],
    ] {
        let free = Limits {
            max_tracking_error: bad,
            ..Limits::default()
        };
        let contact = Limits {
            max_contact_tracking_error: bad,
            ..Limits::default()
        };
        let force = Limits {
            contact_force_n: if bad[0] > 0.0 { bad[1] } else { bad[0] },
            ..Limits::default()
        };
        for l in [free, contact, force] {
            let e = l.validate().unwrap_err().to_string();
            assert!(e.contains("limits") && e.contains("rad"), "{bad:?}: {e}");
        }
    }
}

#[test]
fn a_non_finite_translation_or_rotation_alone_is_refused() {
    // Each part of each pose on its own: a finite rotation must not vouch for a NaN
    // translation, nor the other way round.
    let limits = Limits::default();
    let mut ok = limits.hold(&Pose::translation(0.1, 0.2, 0.3), 0.5);
    ok.hold = false;
    assert!(limits.clamp(&ok).is_ok());
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut bad: Vec<BackendCommand> = vec![ok.clone(); 4];
        bad[0].pose_target.translation.y = v;
        bad[1].pose_target.rotation =
            UnitQuaternion::new_unchecked(Quaternion::new(v, 0.0, 0.0, 0.0));
        bad[2].force_frame.translation.z = v;
        bad[3].force_frame.rotation =
            UnitQuaternion::new_unchecked(Quaternion::new(1.0, v, 0.0, 0.0));
        for (i, c) in bad.iter().enumerate() {
            assert_eq!(
                limits.clamp(c),
                Err(HoldCause::NonFiniteCommand),
                "{i}: {v}"
            );
        }
    }
    // A zero quaternion is finite but has no rotation: refused too, never sent as NaN.
    let zero = UnitQuaternion::new_unchecked(Quaternion::new(0.0, 0.0, 0.0, 0.0));
    let mut c = ok.clone();
    c.pose_target.rotation = zero;
    assert_eq!(limits.clamp(&c), Err(HoldCause::NonFiniteCommand));
    let mut c = ok.clone();
    c.force_frame.rotation = zero;
    assert_eq!(limits.clamp(&c), Err(HoldCause::NonFiniteCommand));
}
