//! What the episode record says, checked against what the backend saw: the command and hold
//! counters, the loops run, a backend that fails mid-episode or at stop, and the policy parts
//! a hold pauses and a resume restarts. (Written to kill surviving mutants of the runtime; see
//! docs/testing.md.)

mod common;

use common::*;
use hire_core::{BackendCommand, HoldCause, Instant, Limits, RobotState};
use hire_robot::sim::double::{SpringWall, SpringWallConfig};
use hire_robot::sim::SimBackend;
use hire_robot::{
    run_episode, ClockKind, EndReason, EpisodeRecord, Error, Fault, FaultKind, FaultyBackend,
    RobotBackend, RuntimeConfig,
};

fn cfg(duration: f64) -> RuntimeConfig {
    let mut c = RuntimeConfig::default();
    c.episode.max_duration_s = duration;
    c.safety.hold_s = 0.1;
    c
}

fn wall() -> SimBackend<SpringWall> {
    SimBackend::new(
        SpringWall::new(SpringWallConfig::default()),
        Limits::default(),
    )
}

/// A backend whose `send` fails once, at the `fail_send_at`-th call, and whose `stop` fails
/// if `stop_fails`; every command it accepted is kept.
struct Failing<B> {
    inner: B,
    fail_send_at: Option<usize>,
    stop_fails: bool,
    sends: usize,
    accepted: Vec<BackendCommand>,
    last_state: Option<RobotState>,
}

impl<B> Failing<B> {
    fn new(inner: B) -> Self {
        Failing {
            inner,
            fail_send_at: None,
            stop_fails: false,
            sends: 0,
            accepted: Vec::new(),
            last_state: None,
        }
    }
}

impl<B: RobotBackend> RobotBackend for Failing<B> {
    hire_robot::forward_backend!(
        inner: name, clock, reset, poll_wrench, set_mode, render, advance, task_status
    );
    fn state(&mut self) -> hire_robot::Result<RobotState> {
        let s = self.inner.state()?;
        self.last_state = Some(s.clone());
        Ok(s)
    }
    fn send(&mut self, cmd: &BackendCommand) -> hire_robot::Result<()> {
        let i = self.sends;
        self.sends += 1;
        if self.fail_send_at == Some(i) {
            return Err(Error::backend("failing", "RDK exception: the arm faulted"));
        }
        self.accepted.push(cmd.clone());
        self.inner.send(cmd)
    }
    fn stop(&mut self) -> hire_robot::Result<()> {
        if self.stop_fails {
            return Err(Error::backend("failing", "stop refused: connection lost"));
        }
        self.inner.stop()
    }
}

#[test]
fn a_backend_failure_mid_episode_is_a_recorded_hold_that_ends_it() {
    let limits = Limits::default();
    let mut p = policy(ScriptReasoner::new(hover), None, &limits);
    let mut b = Failing::new(wall());
    b.fail_send_at = Some(100);
    b.stop_fails = true;
    let rec = run_episode(&mut p, &mut b, &cfg(0.5), 1).unwrap();
    match &rec.end {
        EndReason::BackendError { message } => {
            assert!(message.contains("the arm faulted"), "{message}")
        }
        e => panic!("{e:?}"),
    }
    // One hold, the backend fault, at the tick that failed, at the measured pose; the stop
    // that failed afterwards adds no second record to an episode that already failed.
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    let h = &rec.holds[0];
    assert_eq!(h.cause, HoldCause::BackendFault);
    assert_eq!(h.t, Instant::from_micros(100_000));
    let measured = b.last_state.as_ref().unwrap().tcp_pose;
    assert_eq!(h.pose, measured);
    // 100 commands, then the hold sent once, best effort, at that pose.
    assert_eq!(b.accepted.len(), 101);
    assert_eq!(b.accepted[100], limits.hold(&measured, 1.0));
    assert_eq!(rec.telemetry.commands_sent, 101);
    assert_eq!(rec.telemetry.hold_commands, 1);
    assert_eq!(rec.ticks, 101);
}

#[test]
fn a_stop_that_fails_after_a_normal_episode_is_recorded() {
    let limits = Limits::default();
    let mut p = policy(ScriptReasoner::new(hover), None, &limits);
    let mut b = Failing::new(wall());
    b.stop_fails = true;
    let rec = run_episode(&mut p, &mut b, &cfg(0.2), 1).unwrap();
    assert_eq!(rec.end, EndReason::Timeout);
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    assert_eq!(rec.holds[0].cause, HoldCause::PolicyError);
    assert!(rec.holds[0].detail.contains("connection lost"));
}

#[test]
fn counters_and_loops_in_the_record_match_what_the_backend_saw() {
    // 0.4 s, a 100 Hz sensor polled at 100 Hz: 40 wrench ticks, every one fresh; one hold of
    // 0.1 s from a NaN sample at 0.2 s, then the stop.
    let limits = Limits::default();
    let mut p = policy(ScriptReasoner::new(hover), None, &limits);
    let (from, until) = (Instant::from_secs_f64(0.2), Instant::from_secs_f64(0.205));
    let faulty = FaultyBackend::new(
        wall(),
        vec![Fault {
            kind: FaultKind::NonFinite,
            from,
            until,
        }],
    );
    let mut b = Recorder::new(faulty);
    let rec = run_episode(&mut p, &mut b, &cfg(0.4), 1).unwrap();
    let sent = b.commands();
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    assert_eq!(rec.telemetry.commands_sent as usize, sent.len());
    let holds = sent.iter().filter(|c| c.hold).count();
    assert!(holds > 50, "{holds}");
    assert_eq!(rec.telemetry.hold_commands as usize, holds);
    // Wrench ticks every 10 ms of the episode (its last tick stops instead of sending); the
    // sample at 0.2 s was NaN and the poll at t = 0 precedes the sensor's first sample: two
    // polls brought nothing fresh.
    assert_eq!(rec.ticks as usize, sent.len() + 1);
    let wrench_ticks = (rec.ticks as usize).div_ceil(10);
    assert_eq!(rec.telemetry.loops["wrench"].count as usize, wrench_ticks);
    assert_eq!(rec.telemetry.wrench_misses, 2);
    assert_eq!(rec.telemetry.wrench_samples as usize, wrench_ticks - 2);
    // Loops that did not run are not in the record: no executor, no wall-clock wake-ups.
    let loops: Vec<&str> = rec.telemetry.loops.keys().map(|s| s.as_str()).collect();
    assert_eq!(loops, ["control", "reasoner", "wrench"]);
}

#[test]
fn a_hold_pauses_the_executor_and_a_resume_restarts_an_always_active_one() {
    // An always-active executor; a sensor dropout from 0.2 s holds (stale after 50 ms), the
    // hold resumes after hold_s once samples flow again.
    let limits = Limits::default();
    let mut exec = ManifoldExecutor::new(0);
    exec.activation = hire_core::Activation::Always;
    let log = exec.log.clone();
    let mut p = policy(
        ScriptReasoner::new(hover),
        Some(executor_parts(exec)),
        &limits,
    );
    let (from, until) = (Instant::from_secs_f64(0.2), Instant::from_secs_f64(0.3));
    let mut b = FaultyBackend::new(wall(), vec![Fault::dropout(from, until)]);
    let mut c = cfg(0.8);
    c.safety.resume_after_hold = true;
    let rec = run_episode(&mut p, &mut b, &c, 1).unwrap();
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    let h = &rec.holds[0];
    assert!(h.resumed);
    let (start, end) = (h.t.as_secs_f64(), h.end.unwrap().as_secs_f64());
    let steps = log.lock().unwrap().steps.clone();
    let during = steps
        .iter()
        .filter(|(t, _)| (start..end).contains(&t.as_secs_f64()))
        .count();
    assert_eq!(during, 0, "the executor is not stepped during a hold");
    let after = steps.iter().filter(|(t, _)| t.as_secs_f64() >= end).count();
    // 50 Hz from the resume to the end of the episode.
    let expect = ((0.8 - end) * 50.0).floor() as usize;
    assert!(
        after + 1 >= expect,
        "{after} steps after the resume at {end} s"
    );
}

/// A box projector that records the `dt` it was given.
struct DtProjector(std::sync::Arc<std::sync::Mutex<Vec<f64>>>);

impl hire_core::Projector for DtProjector {
    fn project_tick(
        &mut self,
        raw: &hire_core::ImeCommand,
        tick: &hire_core::ProjectionTick<'_>,
    ) -> hire_core::Projection {
        self.0.lock().unwrap().push(tick.dt);
        hire_core::Projection {
            command: raw.clone(),
            fell_back: false,
        }
    }
    fn begin(&mut self, _start: &hire_core::ImeCommand) {}
    fn failures(&self) -> u64 {
        0
    }
}

#[test]
fn the_projector_gets_the_executor_period() {
    let limits = Limits::default();
    let mut exec = ManifoldExecutor::new(0);
    exec.activation = hire_core::Activation::Always;
    let mut parts = executor_parts(exec);
    let dts = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    parts.projector = Box::new(DtProjector(dts.clone()));
    let mut p = policy(ScriptReasoner::new(hover), Some(parts), &limits);
    let rec = run_episode(&mut p, &mut wall(), &cfg(0.1), 1).unwrap();
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    let dts = dts.lock().unwrap();
    assert_eq!(dts.len(), 5, "50 Hz for 0.1 s");
    assert!(dts.iter().all(|&d| d == 0.02), "{dts:?}");
}

/// A scripted sensed force along TCP z (N) as a function of time (s).
fn scripted(fz: impl Fn(f64) -> f64 + Send + 'static) -> SimBackend<SpringWall> {
    let script: hire_robot::sim::double::WrenchScript = Box::new(move |t: Instant| {
        let mut w = nalgebra::Vector6::zeros();
        w[2] = fz(t.as_secs_f64());
        w
    });
    let world = SpringWall::new(SpringWallConfig::default()).with_script(script);
    SimBackend::new(world, Limits::default())
}

/// One hold, for `cause`, never resumed: the episode ends in a safe stop for it.
fn stopped_unresumed(rec: &EpisodeRecord, cause: HoldCause) {
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    assert_eq!(rec.holds[0].cause, cause);
    assert!(!rec.holds[0].resumed);
    assert_eq!(rec.end, EndReason::SafeStop { cause });
}

#[test]
fn a_hold_does_not_resume_while_its_cause_persists() {
    let limits = Limits::default();
    let mut c = cfg(0.6);
    c.safety.resume_after_hold = true;
    // The wrench stays over the limit: no resume, a stop.
    let mut p = policy(ScriptReasoner::new(hover), None, &limits);
    let mut b = scripted(|t| if t >= 0.1 { 20.0 } else { 0.0 });
    let rec = run_episode(&mut p, &mut b, &c, 1).unwrap();
    stopped_unresumed(&rec, HoldCause::WrenchOverLimit);
    // The sensor stays silent (last sample within the limit, but stale): no resume either.
    let mut p = policy(ScriptReasoner::new(hover), None, &limits);
    let (from, until) = (Instant::from_secs_f64(0.1), Instant::from_secs_f64(10.0));
    let mut b = FaultyBackend::new(wall(), vec![Fault::dropout(from, until)]);
    let rec = run_episode(&mut p, &mut b, &c, 1).unwrap();
    stopped_unresumed(&rec, HoldCause::StaleSensor);
    // The first poll without a fresh sample older than stale_wrench_s = 50 ms holds: the last
    // sample came at 0.09 s, so the poll at 0.15 s (60 ms) — not the one at 0.14 s (50 ms).
    assert_eq!(rec.holds[0].t, Instant::from_micros(150_000));
}

#[test]
fn the_wrench_limit_factor_scales_the_limit() {
    // Factor 1.5 on 15 N: 20 N is tolerated, 23 N holds.
    let limits = Limits::default();
    let mut c = cfg(0.3);
    c.safety.wrench_limit_factor = 1.5;
    for (f, holds) in [(20.0, false), (23.0, true)] {
        let mut p = policy(ScriptReasoner::new(hover), None, &limits);
        let mut b = scripted(move |t| if t >= 0.1 { f } else { 0.0 });
        let rec = run_episode(&mut p, &mut b, &c, 1).unwrap();
        assert_eq!(!rec.holds.is_empty(), holds, "{f} N: {:?}", rec.holds);
        if holds {
            assert_eq!(rec.holds[0].cause, HoldCause::WrenchOverLimit);
        }
    }
}

#[test]
fn a_wall_clock_episode_that_runs_out_ends_in_a_timeout() {
    let limits = Limits::default();
    let mut p = policy(ScriptReasoner::new(hover), None, &limits);
    let mut c = cfg(0.1);
    c.episode.clock = hire_robot::ClockMode::Wall;
    let rec = run_episode(&mut p, &mut wall(), &c, 1).unwrap();
    assert_eq!(rec.clock, ClockKind::Wall);
    assert_eq!(rec.end, EndReason::Timeout);
}

/// A reasoner that panics at its second call (its thread dies on the wall clock).
struct PanickingReasoner(usize);

impl hire_core::Reasoner for PanickingReasoner {
    fn reason(
        &mut self,
        obs: &hire_core::Observation,
        log: &hire_core::WrenchLog,
    ) -> hire_core::Result<hire_core::ReasonerOutput> {
        self.0 += 1;
        if self.0 == 2 {
            panic!("the reasoner's thread dies (expected by this test)");
        }
        ScriptReasoner::new(hover).reason(obs, log)
    }
}

#[test]
fn a_dead_reasoner_thread_is_a_policy_hold_not_a_backend_fault() {
    let limits = Limits::default();
    let mut p = policy(PanickingReasoner(0), None, &limits);
    let mut c = cfg(1.0);
    c.episode.clock = hire_robot::ClockMode::Wall;
    // Printing the panic may overrun ticks on a loaded machine: not what this test is about.
    c.safety.deadline_misses_to_hold = u32::MAX;
    let rec = run_episode(&mut p, &mut wall(), &c, 1).unwrap();
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    assert_eq!(rec.holds[0].cause, HoldCause::PolicyError);
    assert!(
        rec.holds[0].detail.contains("reasoner thread"),
        "{:?}",
        rec.holds[0]
    );
    assert!(
        matches!(rec.end, EndReason::BackendError { .. }),
        "{:?}",
        rec.end
    );
}

#[test]
fn a_decision_in_flight_at_an_onset_is_discarded_on_the_wall_clock() {
    // A slow reasoner thread (150 ms): the decision requested at 0.2 s is still in flight at
    // the onset (contact from 0.22 s, onset after 20 ms), so it was planned without the
    // contact trace and is discarded, not pushed into the blender.
    let limits = Limits::default();
    let mut reasoner = ScriptReasoner::new(hover);
    reasoner.latency = std::time::Duration::from_millis(150);
    let calls = reasoner.calls.clone();
    let mut p = policy(reasoner, Some(executor_parts(RecExecutor::new())), &limits);
    let mut b = scripted_backend(|t| if t >= 0.22 { 6.0 } else { 0.0 });
    let mut c = cfg(0.6);
    c.episode.clock = hire_robot::ClockMode::Wall;
    // This test is about the discard, not deadlines: a loaded machine may miss some.
    c.safety.deadline_misses_to_hold = u32::MAX;
    let rec = run_episode(&mut p, &mut b, &c, 3).unwrap();
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    let t = &rec.telemetry;
    assert!(!t.intervals.is_empty(), "no onset");
    let n = calls.lock().unwrap().len() as u64;
    let discarded = t.reasoner_results_discarded;
    assert!(
        (1..=n).contains(&discarded),
        "{discarded} results discarded of {n} decisions"
    );
    assert!(t.reasoner_decisions + discarded <= n);
}
