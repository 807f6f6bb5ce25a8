//! Safe holds: each injected fault holds the robot, is recorded with its cause, and nothing
//! sent ever leaves the Limits.

mod common;

use common::*;
use hire_core::{
    BackendCommand, Cce, ContactEntry, ExecutorInput, ExecutorOutput, HoldCause, Instant, Limits,
    Observation, Pose, ReasonerOutput, WrenchLog,
};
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
    let (rec, _) = run_with(vec![Fault::dropout(f, u)], &cfg());
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    assert_eq!(rec.end, EndReason::Timeout);
    assert!(rec.telemetry.wrench_misses >= 1);
}

#[test]
fn a_hold_can_resume_when_the_cause_clears() {
    let mut c = cfg();
    c.safety.resume_after_hold = true;
    let (f, u) = secs(0.5, 0.6);
    let (rec, sent) = run_with(vec![Fault::dropout(f, u)], &c);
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

// ---- every PolicyError path ends in a recorded hold with its cause ----

/// How a [`BadReasoner`] misbehaves at one call.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Bad {
    Err,
    EmptyChunk,
    NanPose,
    PosInfPose,
    NegInfRotation,
    InfGripper,
    ZeroDt,
    NanDt,
}

/// A [`ScriptReasoner`] driving toward far goals (the arm moves at the speed limit) that
/// misbehaves at call `at`.
struct BadReasoner {
    inner: ScriptReasoner,
    at: usize,
    bad: Bad,
    calls: usize,
}

impl hire_core::Reasoner for BadReasoner {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        let k = self.calls;
        self.calls += 1;
        let mut out = self.inner.reason(obs, log)?;
        if k != self.at {
            return Ok(out);
        }
        let a = &mut out.chunk.actions;
        match self.bad {
            Bad::Err => return Err(hire_core::Error::invalid("test reasoner", "boom")),
            Bad::EmptyChunk => a.clear(),
            Bad::NanPose => a[3].tcp_target.translation.y = f64::NAN,
            Bad::PosInfPose => a[9].tcp_target.translation.z = f64::INFINITY,
            Bad::NegInfRotation => {
                a[0].tcp_target.rotation = nalgebra::UnitQuaternion::new_unchecked(
                    nalgebra::Quaternion::new(f64::NEG_INFINITY, 0.0, 0.0, 0.0),
                )
            }
            Bad::InfGripper => a[5].gripper = f64::INFINITY,
            Bad::ZeroDt => out.chunk.dt = 0.0,
            Bad::NanDt => out.chunk.dt = f64::NAN,
        }
        Ok(out)
    }
}

fn far(k: usize, obs: &Observation) -> Pose {
    let s = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
    obs.tcp_pose * Isometry3::translation(s, 0.5 * s, -s)
}

fn tight_cfg(duration: f64, clock: ClockMode) -> RuntimeConfig {
    let mut c = RuntimeConfig {
        limits: tight_limits(),
        ..Default::default()
    };
    c.episode.max_duration_s = duration;
    c.episode.clock = clock;
    c.safety.hold_s = 0.1;
    // These tests are about policy errors: a loaded machine's missed deadlines are not.
    c.safety.deadline_misses_to_hold = u32::MAX;
    c
}

/// The common checks of a policy-error hold: one hold, cause and detail, ended in a stop, at
/// the last finite measured pose (tick by tick through `check_commands`), nothing outside the
/// limits. Returns the hold tick.
fn assert_policy_hold(
    what: &str,
    rec: &hire_robot::EpisodeRecord,
    b: &Recorder<impl Sized>,
    raw: &[Raw],
    detail: &str,
) -> usize {
    let limits = tight_limits();
    assert_eq!(rec.holds.len(), 1, "{what}: {:?}", rec.holds);
    let h = &rec.holds[0];
    assert_eq!(h.cause, HoldCause::PolicyError, "{what}");
    assert!(h.detail.contains(detail), "{what}: {:?}", h.detail);
    assert_eq!(
        rec.end,
        EndReason::SafeStop {
            cause: HoldCause::PolicyError
        },
        "{what}"
    );
    assert!(!h.resumed && h.end.is_some(), "{what}");
    let checked = check_commands(&limits, b, raw, 1e-3);
    let k = checked
        .hold_at
        .unwrap_or_else(|| panic!("{what}: no hold sent"));
    assert_eq!(h.pose, b.last_finite_pose_before(k), "{what}");
    let sent = b.commands();
    assert!(sent[..k].iter().all(|c| !c.hold), "{what}");
    assert!(sent.iter().all(|c| finite(c) && limits.admits(c)), "{what}");
    assert_ne!(
        h.pose,
        sent[k - 1].pose_target,
        "{what}: the arm lags its command, so a hold at the commanded pose would differ"
    );
    k
}

#[test]
fn every_bad_reasoner_output_is_a_recorded_policy_hold() {
    let cases = [
        (Bad::Err, "reasoner: "),
        (Bad::EmptyChunk, "empty or non-finite action chunk"),
        (Bad::NanPose, "empty or non-finite action chunk"),
        (Bad::PosInfPose, "empty or non-finite action chunk"),
        (Bad::NegInfRotation, "empty or non-finite action chunk"),
        (Bad::InfGripper, "empty or non-finite action chunk"),
        (Bad::ZeroDt, "empty or non-finite action chunk"),
        (Bad::NanDt, "empty or non-finite action chunk"),
    ];
    for (bad, detail) in cases {
        let limits = tight_limits();
        let r = BadReasoner {
            inner: ScriptReasoner::new(far),
            at: 2, // the decision at 0.4 s
            bad,
            calls: 0,
        };
        let ctl = WildController::new();
        let raw = ctl.raw.clone();
        let mut p = policy(r, None, &limits);
        p.controller = Box::new(ctl);
        let mut b = recorded_backend(&limits, |_| 0.0);
        let rec = run_episode(&mut p, &mut b, &tight_cfg(1.0, ClockMode::Simulated), 5).unwrap();
        let what = format!("{bad:?}");
        let k = assert_policy_hold(&what, &rec, &b, &raw.lock().unwrap(), detail);
        assert_eq!(k, 400, "{what}");
        assert_eq!(rec.holds[0].t.as_micros(), 400_000, "{what}");
        if bad == Bad::Err {
            assert!(rec.holds[0].detail.contains("boom"), "{:?}", rec.holds[0]);
        }
    }
}

#[test]
fn a_reasoner_error_on_the_wall_clock_thread_is_a_recorded_policy_hold() {
    let limits = tight_limits();
    let r = BadReasoner {
        inner: ScriptReasoner::new(far),
        at: 1,
        bad: Bad::Err,
        calls: 0,
    };
    let ctl = WildController::new();
    let raw = ctl.raw.clone();
    let mut p = policy(r, None, &limits);
    p.controller = Box::new(ctl);
    let mut b = recorded_backend(&limits, |_| 0.0);
    let rec = run_episode(&mut p, &mut b, &tight_cfg(1.0, ClockMode::Wall), 5).unwrap();
    let k = assert_policy_hold("wall", &rec, &b, &raw.lock().unwrap(), "reasoner: ");
    assert!(rec.holds[0].detail.contains("boom"));
    // The second decision is requested at 0.2 s; its error arrives some ticks later (a
    // loaded machine may skip ticks: `k` counts the ticks run).
    let t = rec.holds[0].t.as_secs_f64();
    assert!((0.2..0.7).contains(&t), "{t}");
    assert!(k > 0 && k as f64 <= t * 1000.0 + 1e-9, "{k}");
}

/// Which executor-side part fails.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ExecFail {
    Begin,
    Step(usize),
    Manifold,
}

/// Presses like [`RecExecutor`] (3 N, in contact) but fails as told.
struct FailingExecutor {
    inner: RecExecutor,
    fail: ExecFail,
    steps: usize,
}

impl hire_core::Executor for FailingExecutor {
    fn begin(&mut self, entry: &ContactEntry, cce: &Cce) -> hire_core::Result<()> {
        if self.fail == ExecFail::Begin {
            return Err(hire_core::Error::invalid("test executor", "cannot begin"));
        }
        self.inner.begin(entry, cce)
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        let n = self.steps;
        self.steps += 1;
        if self.fail == ExecFail::Step(n) {
            return Err(hire_core::Error::invalid("test executor", "step failed"));
        }
        self.inner.step(input)
    }
}

#[test]
fn executor_and_manifold_errors_are_recorded_policy_holds() {
    // Contact (3 N sensed, under the tight 6 N bound) from 0.3 s: onset at 0.32 s.
    let cases = [
        (ExecFail::Begin, "executor begin: ", 320_000),
        (ExecFail::Manifold, "manifold: ", 320_000),
        (ExecFail::Step(0), "executor: ", 320_000),
        (ExecFail::Step(4), "executor: ", 400_000),
    ];
    for (fail, detail, t_us) in cases {
        let limits = tight_limits();
        let exec = FailingExecutor {
            inner: RecExecutor::new(),
            fail,
            steps: 0,
        };
        let mut parts = executor_parts(exec);
        if fail == ExecFail::Manifold {
            parts.manifold = Box::new(
                |_e: &ContactEntry| -> hire_core::Result<Box<dyn hire_core::InteractionManifold>> {
                    Err(hire_core::Error::invalid("test manifold", "no chart here"))
                },
            );
        }
        let ctl = WildController::new();
        let raw = ctl.raw.clone();
        let mut p = policy(ScriptReasoner::new(far), Some(parts), &limits);
        p.controller = Box::new(ctl);
        let mut b = recorded_backend(&limits, |t| if t >= 0.3 { 3.0 } else { 0.0 });
        let rec = run_episode(&mut p, &mut b, &tight_cfg(1.0, ClockMode::Simulated), 6).unwrap();
        let what = format!("{fail:?}");
        let k = assert_policy_hold(&what, &rec, &b, &raw.lock().unwrap(), detail);
        assert_eq!(rec.holds[0].t.as_micros(), t_us, "{what}");
        assert_eq!(k as u64 * 1000, t_us, "{what}");
        let message = match fail {
            ExecFail::Begin => "cannot begin",
            ExecFail::Manifold => "no chart here",
            ExecFail::Step(_) => "step failed",
        };
        assert!(
            rec.holds[0].detail.contains(message),
            "{what}: {:?}",
            rec.holds[0]
        );
    }
}
