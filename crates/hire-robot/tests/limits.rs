//! The runtime enforces `cfg.limits` (non-default, tighter than the defaults on every axis)
//! tick by tick against a policy that commands far outside them: ±40 N, ±1 m/s, 1 m and 90°
//! jumps, NaN and ±∞. The command sent to the backend is exactly `clamp(step_limit(raw))`;
//! a non-finite command is a hold at the last finite *measured* pose.

mod common;

use common::*;
use hire_core::{HoldCause, Limits, RobotState};
use hire_robot::{run_episode, EndReason, Fault, FaultKind, FaultyBackend, RuntimeConfig};
use nalgebra::Isometry3;

const DT: f64 = 1e-3;

fn cfg(limits: &Limits, duration: f64) -> RuntimeConfig {
    let mut c = RuntimeConfig {
        limits: limits.clone(),
        ..Default::default()
    };
    c.episode.max_duration_s = duration;
    c.safety.hold_s = 0.1;
    c
}

/// A wild executor (always active) and a wild controller; returns the policy and the
/// controller's record.
fn wild_policy(
    limits: &Limits,
    exec: WildExecutor,
    ctl: WildController,
) -> (
    hire_core::Policy,
    std::sync::Arc<std::sync::Mutex<Vec<Raw>>>,
) {
    let raw = ctl.raw.clone();
    let mut p = policy(
        ScriptReasoner::new(hover),
        Some(executor_parts(exec)),
        limits,
    );
    p.controller = Box::new(ctl);
    (p, raw)
}

/// A reasoner whose goals jump ±1 m on every axis at every decision (10 m/s over its chunk).
fn far_goals(k: usize, obs: &hire_core::Observation) -> hire_core::Pose {
    let s = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
    obs.tcp_pose * Isometry3::translation(s, -s, s)
}

/// Whether `target` lies within `limits.max_tracking_error` of `measured`.
fn within_tracking(limits: &Limits, target: &hire_core::Pose, measured: &hire_core::Pose) -> bool {
    let d = (target.translation.vector - measured.translation.vector).norm();
    let a = (target.rotation * measured.rotation.inverse()).angle();
    let [bl, br] = limits.max_tracking_error;
    d <= bl * (1.0 + 1e-9) && a <= br * (1.0 + 1e-9)
}

fn pose_step_within(limits: &Limits, a: &hire_core::Pose, b: &hire_core::Pose) -> bool {
    let d = b.translation.vector - a.translation.vector;
    let rv = (b.rotation * a.rotation.inverse()).scaled_axis();
    (0..3).all(|i| {
        d[i].abs() <= limits.max_twist[i] * DT * (1.0 + 1e-9)
            && rv[i].abs() <= limits.max_twist[3 + i] * DT * (1.0 + 1e-9)
    })
}

#[test]
fn an_executor_far_outside_non_default_limits_is_clamped_tick_by_tick() {
    let limits = tight_limits();
    assert_ne!(limits, Limits::default());
    let (mut p, raw) = wild_policy(&limits, WildExecutor::new(), WildController::new());
    let mut b = recorded_backend(&limits, |_| 0.0);
    let rec = run_episode(&mut p, &mut b, &cfg(&limits, 0.5), 1).unwrap();
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    assert_eq!(rec.end, EndReason::Timeout);
    let raw = raw.lock().unwrap();
    let checked = check_commands(&limits, &b, &raw, DT);
    assert_eq!(checked.hold_at, None);
    assert_eq!(checked.clamped, 500, "every tick checked");
    let sent = b.commands();
    // The policy asked for 40 N, 4 N·m, ±1 m/s, 1 m/s caps, grippers outside [0, 1]: each
    // arrives at the backend at the *configured* bound, on every tick.
    let mut saturated = [false; 6];
    for (k, c) in sent.iter().enumerate() {
        assert!(limits.admits(c), "tick {k}: {c:?}");
        for (i, sat) in saturated.iter_mut().enumerate() {
            assert_eq!(
                c.twist_target[i].abs(),
                limits.max_twist[i],
                "tick {k} axis {i}"
            );
            if c.force_axes[i] {
                assert_eq!(c.wrench_target[i].abs(), limits.max_wrench[i], "tick {k}");
                *sat = true;
            } else {
                assert_eq!(c.wrench_target[i], 0.0, "tick {k}: unselected axis {i}");
            }
        }
        assert_eq!(c.max_vel, [0.03, 0.2], "tick {k}: caps = the tightest axis");
        assert_eq!(c.max_acc, limits.max_acc, "tick {k}");
        assert!(
            c.gripper == 0.0 || c.gripper == 1.0,
            "tick {k}: {}",
            c.gripper
        );
    }
    assert!(saturated.iter().all(|s| *s), "{saturated:?}");
    // 1 m and 90° jumps every 20 ms: each 1 ms pose step stays within max_twist · dt, except
    // where the tracking guard pulled the target toward the measured pose (an axis switching
    // from force to motion control every 20 ms starts at the measured pose), which keeps it
    // within the tracking bound.
    let init = b.init.as_ref().unwrap().tcp_pose;
    assert!(pose_step_within(&limits, &init, &sent[0].pose_target));
    assert_eq!(checked.tracked.len() as u64, rec.telemetry.tracking_clamps);
    assert!(!checked.tracked.is_empty(), "the axes switch every 20 ms");
    for &k in &checked.tracked {
        let m = b.last_finite_pose_before(k);
        assert!(
            within_tracking(&limits, &sent[k].pose_target, &m),
            "tick {k}"
        );
    }
    for (k, w) in sent.windows(2).enumerate() {
        if checked.tracked.contains(&(k + 1)) {
            continue;
        }
        assert!(
            pose_step_within(&limits, &w[0].pose_target, &w[1].pose_target),
            "tick {}: {:?} → {:?}",
            k + 1,
            w[0].pose_target,
            w[1].pose_target
        );
    }
    // ... and the limiter is active (the step is at its bound most of the time the guard is
    // not ramping an axis in).
    let free: Vec<_> = sent
        .windows(2)
        .enumerate()
        .filter(|(k, _)| !checked.tracked.contains(&(k + 1)))
        .map(|(_, w)| w)
        .collect();
    let at_bound = free
        .iter()
        .filter(|w| {
            let d = w[1].pose_target.translation.vector - w[0].pose_target.translation.vector;
            (d.x.abs() - limits.max_twist[0] * DT).abs() < 1e-12
        })
        .count();
    assert!(
        at_bound * 10 > free.len() * 8,
        "{at_bound} of {} ({} tracked)",
        free.len(),
        checked.tracked.len()
    );
}

#[test]
fn non_finite_executor_commands_hold_at_the_last_measured_pose() {
    let limits = tight_limits();
    for poison in Poison::ALL {
        for what in [ExecPoison::Wrench(poison), ExecPoison::Pose(poison)] {
            let mut exec = WildExecutor::new();
            exec.poison = Some((10, what)); // the 11th step, at 0.2 s
            let (mut p, raw) = wild_policy(&limits, exec, WildController::new());
            let mut b = recorded_backend(&limits, |_| 0.0);
            let c = cfg(&limits, 1.0);
            let rec = run_episode(&mut p, &mut b, &c, 2).unwrap();
            assert_eq!(rec.holds.len(), 1, "{what:?}: {:?}", rec.holds);
            let h = &rec.holds[0];
            assert_eq!(h.cause, HoldCause::NonFiniteCommand, "{what:?}");
            assert_eq!(h.t.as_micros(), 200_000, "{what:?}");
            assert_eq!(
                rec.end,
                EndReason::SafeStop {
                    cause: HoldCause::NonFiniteCommand
                }
            );
            let raw = raw.lock().unwrap();
            let checked = check_commands(&limits, &b, &raw, DT);
            assert_eq!(checked.hold_at, Some(200), "{what:?}");
            assert_eq!(checked.clamped, 200, "{what:?}");
            // The hold is at the pose measured at the hold tick: not the commanded pose (which
            // leads the lagging arm), not a pose measured earlier.
            let measured = b.states[200].tcp_pose;
            assert_eq!(h.pose, measured, "{what:?}");
            let sent = b.commands();
            assert_eq!(sent[200].pose_target, measured);
            assert_ne!(measured, sent[199].pose_target, "the arm lags its command");
            assert_ne!(measured, b.states[199].tcp_pose, "the arm is moving");
            assert_eq!(
                sent.len(),
                200 + 100,
                "{what:?}: held for hold_s, then stopped"
            );
            assert!(sent.iter().all(|c| limits.admits(c)));
        }
    }
}

#[test]
fn a_reasoner_far_outside_the_limits_and_non_finite_controller_outputs() {
    let limits = tight_limits();
    let fields = [
        Field::Twist,
        Field::MaxVel,
        Field::MaxAcc,
        Field::Gripper,
        Field::ForceFrame,
    ];
    for field in fields {
        for poison in Poison::ALL {
            let mut ctl = WildController::new();
            ctl.poison = Some((333, field, poison));
            let raw = ctl.raw.clone();
            let mut p = policy(ScriptReasoner::new(far_goals), None, &limits);
            p.controller = Box::new(ctl);
            let mut b = recorded_backend(&limits, |_| 0.0);
            let rec = run_episode(&mut p, &mut b, &cfg(&limits, 1.0), 3).unwrap();
            let what = format!("{field:?} = {poison:?}");
            assert_eq!(rec.holds.len(), 1, "{what}: {:?}", rec.holds);
            assert_eq!(rec.holds[0].cause, HoldCause::NonFiniteCommand, "{what}");
            assert_eq!(rec.holds[0].t.as_micros(), 333_000, "{what}");
            let raw = raw.lock().unwrap();
            let checked = check_commands(&limits, &b, &raw, DT);
            assert_eq!(checked.hold_at, Some(333), "{what}");
            assert_eq!(rec.holds[0].pose, b.states[333].tcp_pose, "{what}");
            let sent = b.commands();
            // The reasoner asked for 10 m/s: the sent pose moved at most max_twist · dt a tick
            // (until the hold, which goes back to where the lagging arm is).
            for w in sent[..333].windows(2) {
                assert!(pose_step_within(
                    &limits,
                    &w[0].pose_target,
                    &w[1].pose_target
                ));
            }
            // ... and it was at that bound on most ticks (the goals are always far) until the
            // target got `max_tracking_error` ahead of the arm: the per-axis caps let the target
            // move diagonally at 0.03·√3 m/s, the arm's speed cap is 0.03 m/s (the tightest
            // axis). From then on the tracking guard keeps it within that bound of the arm.
            let first = *checked.tracked.first().expect("the target outruns the arm");
            assert!(first > 50 && first < 333, "{what}: {first}");
            let at_bound = sent[..first]
                .windows(2)
                .filter(|w| {
                    let d = w[1].pose_target.translation.x - w[0].pose_target.translation.x;
                    (d.abs() - limits.max_twist[0] * DT).abs() < 1e-12
                })
                .count();
            assert!(at_bound + 5 > first, "{what}: {at_bound} of {first}");
            for (k, c) in sent.iter().enumerate().take(333).skip(first) {
                let m = b.last_finite_pose_before(k);
                assert!(within_tracking(&limits, &c.pose_target, &m), "{what}: {k}");
            }
            // ... on every tick from then until the goal flips back toward the arm (the
            // decision at 0.2 s, blended in over 0.2 s).
            let n = checked.tracked.len();
            assert!(n > 100, "{what}: {n}");
            let run: Vec<usize> = (first..first + n).collect();
            assert_eq!(checked.tracked, run, "{what}");
        }
    }
}

#[test]
fn a_non_finite_state_holds_at_the_last_finite_measured_pose() {
    let limits = tight_limits();
    // The pose itself NaN from 0.25 s (FaultyBackend) for 30 ms: the hold keeps the pose read
    // at 0.249 s, and the NaN reads after it do not move the hold.
    let (from, until) = (
        hire_core::Instant::from_secs_f64(0.25),
        hire_core::Instant::from_secs_f64(0.28),
    );
    let faulty = FaultyBackend::new(
        recorded_backend(&limits, |_| 0.0).inner,
        vec![Fault {
            kind: FaultKind::NonFiniteState,
            from,
            until,
        }],
    );
    let mut b = Recorder::new(faulty);
    let (mut p, raw) = wild_policy(&limits, WildExecutor::new(), WildController::new());
    let rec = run_episode(&mut p, &mut b, &cfg(&limits, 1.0), 4).unwrap();
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    assert_eq!(rec.holds[0].cause, HoldCause::NonFiniteSensor);
    assert_eq!(rec.holds[0].t.as_micros(), 250_000);
    let checked = check_commands(&limits, &b, &raw.lock().unwrap(), DT);
    assert_eq!(checked.hold_at, Some(250));
    assert!(b.states[250].tcp_pose.translation.x.is_nan());
    assert_eq!(rec.holds[0].pose, b.states[249].tcp_pose);
    assert_ne!(b.states[249].tcp_pose, b.states[248].tcp_pose, "moving");

    // Only the twist NaN (the pose read is finite): the hold is at *that* pose.
    let mut b = recorded_backend(&limits, |_| 0.0);
    b.corrupt = Some(Box::new(|i: usize, s: &mut RobotState| {
        if i == 250 {
            s.tcp_twist.v[0] = f64::NAN;
        }
    }));
    let (mut p, raw) = wild_policy(&limits, WildExecutor::new(), WildController::new());
    let rec = run_episode(&mut p, &mut b, &cfg(&limits, 1.0), 4).unwrap();
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    assert_eq!(rec.holds[0].cause, HoldCause::NonFiniteSensor);
    let checked = check_commands(&limits, &b, &raw.lock().unwrap(), DT);
    assert_eq!(checked.hold_at, Some(250));
    assert!(b.states[250].tcp_twist.v[0].is_nan());
    assert_eq!(rec.holds[0].pose, b.states[250].tcp_pose);
    assert_ne!(b.states[250].tcp_pose, b.states[249].tcp_pose, "moving");
}

#[test]
fn limits_from_a_config_file_are_the_ones_enforced() {
    // The same tight limits, read from TOML the way `hire-bench run` reads them.
    let doc = hire_core::config::ConfigDoc::from_str(
        "[runtime.limits]\n\
         max_wrench = [4.0, 5.0, 6.0, 0.2, 0.3, 0.4]\n\
         max_twist = [0.03, 0.04, 0.05, 0.2, 0.3, 0.4]\n\
         max_delta_perp = 0.002\n\
         max_rho_rate = 0.02\n\
         max_acc = [0.5, 1.5]\n\
         max_tracking_error = [0.004, 0.05]\n\
         max_contact_tracking_error = [0.002, 0.02]\n\
         contact_force_n = 0.5\n\
         [runtime.episode]\nmax_duration_s = 0.3\n",
        "tight.toml",
    )
    .unwrap();
    let c = RuntimeConfig::from_doc(&doc, "runtime").unwrap();
    let limits = tight_limits();
    assert_eq!(c.limits, limits);
    // The policy's own parts were built with the *default* limits: the runtime's are the bound.
    let (mut p, raw) = wild_policy(
        &Limits::default(),
        WildExecutor::new(),
        WildController::new(),
    );
    let mut b = recorded_backend(&Limits::default(), |_| 0.0);
    let rec = run_episode(&mut p, &mut b, &c, 5).unwrap();
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    let checked = check_commands(&limits, &b, &raw.lock().unwrap(), DT);
    assert_eq!(checked.clamped, 300);
    assert!(b.commands().iter().all(|c| limits.admits(c)));
}
