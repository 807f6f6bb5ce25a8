//! Safe holds: each injected fault holds the robot, is recorded with its cause, and nothing
//! sent ever leaves the Limits.

mod common;

use common::*;
use hire_core::{BackendCommand, HoldCause, Instant, Limits};
use hire_robot::sim::double::{SpringWall, SpringWallConfig};
use hire_robot::sim::SimBackend;
use hire_robot::{
    run_episode, ClockMode, EndReason, Fault, FaultKind, FaultyBackend, RuntimeConfig,
};
use nalgebra::Isometry3;

fn finite(c: &BackendCommand) -> bool {
    c.pose_target
        .translation
        .vector
        .iter()
        .all(|x| x.is_finite())
        && c.pose_target.rotation.coords.iter().all(|x| x.is_finite())
        && c.wrench_target.iter().all(|x| x.is_finite())
        && c.twist_target.iter().all(|x| x.is_finite())
}

fn secs(a: f64, b: f64) -> (Instant, Instant) {
    (Instant::from_secs_f64(a), Instant::from_secs_f64(b))
}

/// A policy that moves toward the wall (pressing in contact), on the spring wall, with faults.
fn run_with(
    faults: Vec<Fault>,
    cfg: &RuntimeConfig,
) -> (hire_robot::EpisodeRecord, Vec<BackendCommand>) {
    let limits = cfg.limits.clone();
    let reasoner = ScriptReasoner::new(|_k, _o| Isometry3::translation(0.0, 0.0, -0.005));
    let mut p = policy(reasoner, Some(executor_parts(RecExecutor::new())), &limits);
    let world = SpringWall::new(SpringWallConfig {
        noise_n: 0.02,
        ..Default::default()
    });
    let mut b = FaultyBackend::new(SimBackend::new(world, limits), faults);
    let rec = run_episode(&mut p, &mut b, cfg, 9).unwrap();
    (rec, b.sent().to_vec())
}

fn cfg() -> RuntimeConfig {
    let mut c = RuntimeConfig::default();
    c.episode.max_duration_s = 1.5;
    c.safety.hold_s = 0.2;
    c
}

#[test]
fn each_fault_triggers_a_recorded_hold_and_nothing_leaves_the_limits() {
    let spike = FaultKind::Spike {
        wrench: [0.0, 0.0, 40.0, 0.0, 0.0, 0.0],
    };
    let cases = [
        (
            FaultKind::Dropout,
            0.5,
            0.7,
            HoldCause::StaleSensor,
            0.5 + 0.05,
        ),
        (
            FaultKind::Stale,
            0.5,
            0.7,
            HoldCause::StaleSensor,
            0.5 + 0.05,
        ),
        (
            FaultKind::NonFinite,
            0.5,
            0.505,
            HoldCause::NonFiniteSensor,
            0.5,
        ),
        (spike, 0.5, 0.505, HoldCause::WrenchOverLimit, 0.5),
        (
            FaultKind::NonFiniteState,
            0.5,
            0.6,
            HoldCause::NonFiniteSensor,
            0.5,
        ),
    ];
    let c = cfg();
    for (kind, from, until, cause, expect_t) in cases {
        let (f, u) = secs(from, until);
        let (rec, sent) = run_with(
            vec![Fault {
                kind,
                from: f,
                until: u,
            }],
            &c,
        );
        assert_eq!(rec.holds.len(), 1, "{kind:?}: {:?}", rec.holds);
        let h = &rec.holds[0];
        assert_eq!(h.cause, cause, "{kind:?}");
        let t = h.t.as_secs_f64();
        assert!(
            t >= from - 1e-9 && t <= expect_t + 0.011,
            "{kind:?}: hold at {t}"
        );
        assert_eq!(rec.end, EndReason::SafeStop { cause }, "{kind:?}");
        assert!(
            (rec.duration_s - (t + c.safety.hold_s)).abs() < 2e-3,
            "{kind:?}: {}",
            rec.duration_s
        );
        assert!(!h.resumed && h.end.is_some());
        for (i, cmd) in sent.iter().enumerate() {
            assert!(finite(cmd), "{kind:?}: command {i} not finite");
            assert!(
                c.limits.admits(cmd),
                "{kind:?}: command {i} outside limits: {cmd:?}"
            );
        }
        // From the hold on, every command is the hold: zero wrench, zero twist, no force axes,
        // at one fixed pose.
        let k = (t * 1000.0).round() as usize;
        let held = &sent[k..];
        assert!(!held.is_empty());
        assert!(held.iter().all(|c| c.hold
            && c.wrench_target.iter().all(|w| *w == 0.0)
            && c.twist_target.iter().all(|w| *w == 0.0)
            && c.force_axes.iter().all(|a| !a)
            && c.pose_target == held[0].pose_target));
        assert!(held[0]
            .pose_target
            .translation
            .vector
            .iter()
            .all(|x| x.is_finite()));
        assert!(
            sent[..k].iter().all(|c| !c.hold),
            "{kind:?}: no hold before the fault"
        );
    }
}

#[test]
fn a_single_dropout_is_tolerated() {
    let (f, u) = secs(0.5, 0.515); // one 100 Hz sample lost
    let (rec, _) = run_with(
        vec![Fault {
            kind: FaultKind::Dropout,
            from: f,
            until: u,
        }],
        &cfg(),
    );
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    assert_eq!(rec.end, EndReason::Timeout);
    assert!(rec.telemetry.wrench_misses >= 1);
}

#[test]
fn a_hold_can_resume_when_the_cause_clears() {
    let mut c = cfg();
    c.safety.resume_after_hold = true;
    let (f, u) = secs(0.5, 0.6);
    let (rec, sent) = run_with(
        vec![Fault {
            kind: FaultKind::Dropout,
            from: f,
            until: u,
        }],
        &c,
    );
    assert_eq!(rec.holds.len(), 1);
    assert!(rec.holds[0].resumed);
    assert_eq!(rec.end, EndReason::Timeout);
    assert!(!sent.last().unwrap().hold, "motion resumed after the hold");
    assert!(sent.iter().all(|cmd| c.limits.admits(cmd) && finite(cmd)));
}

#[test]
fn a_non_finite_controller_output_becomes_a_hold() {
    let limits = Limits::default();
    let mut p = policy(ScriptReasoner::new(hover), None, &limits);
    let mut ctl = PassController::new(limits.clone());
    ctl.nan_at = Some(300);
    p.controller = Box::new(ctl);
    let world = SpringWall::new(SpringWallConfig::default());
    let mut b = FaultyBackend::new(SimBackend::new(world, limits.clone()), vec![]);
    let rec = run_episode(&mut p, &mut b, &cfg(), 1).unwrap();
    assert_eq!(rec.holds.len(), 1);
    assert_eq!(rec.holds[0].cause, HoldCause::NonFiniteCommand);
    assert!(b.sent().iter().all(|c| finite(c) && limits.admits(c)));
}

#[test]
fn missed_wall_clock_deadlines_trigger_a_hold() {
    let limits = Limits::default();
    let mut p = policy(ScriptReasoner::new(hover), None, &limits);
    let mut ctl = PassController::new(limits.clone());
    ctl.slow_after = Some((200, std::time::Duration::from_millis(3)));
    p.controller = Box::new(ctl);
    let world = SpringWall::new(SpringWallConfig::default());
    let mut b = FaultyBackend::new(SimBackend::new(world, limits.clone()), vec![]);
    let mut c = cfg();
    c.episode.clock = ClockMode::Wall;
    c.episode.max_duration_s = 1.0;
    c.realtime.fifo_priority = Some(10);
    c.realtime.cpu = Some(0);
    let rec = run_episode(&mut p, &mut b, &c, 1).unwrap();
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    assert_eq!(rec.holds[0].cause, HoldCause::DeadlineMiss);
    // Whether or not this machine grants SCHED_FIFO, the attempt is recorded.
    assert_eq!(
        rec.telemetry.scheduling.len(),
        2,
        "{:?}",
        rec.telemetry.scheduling
    );
    // After tick 200 every tick overruns (a loaded machine may miss a few earlier).
    assert!(rec.holds[0].t.as_secs_f64() <= 0.25, "{:?}", rec.holds[0]);
    assert!(rec.telemetry.deadline_misses >= 3);
    assert_eq!(
        rec.end,
        EndReason::SafeStop {
            cause: HoldCause::DeadlineMiss
        }
    );
    assert!(b.sent().iter().all(|c| finite(c) && limits.admits(c)));
}
