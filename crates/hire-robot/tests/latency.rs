//! The wall-clock reasoner link, with a reasoner whose latency is counted on the backend's
//! clock: the reasoner thread answers a decision requested at `t` once the backend's clock has
//! reached `t + latency`, and the backend does not let its clock go past that time before the
//! answer is given. Requests, onsets, releases, holds and answers then come in a fixed order,
//! however loaded the machine is (an answer reaches the control loop within a few ticks of its
//! due time), and the tests assert what that order must give, never a duration. (Written
//! against surviving mutants of `runtime/reasoner.rs`; see docs/testing.md.)

mod common;

use common::*;
use hire_core::{
    BackendCommand, HybridCommand, HybridController, Instant, Limits, Observation, Pose, Reasoner,
    ReasonerOutput, RobotState, WrenchLog,
};
use hire_robot::sim::double::SpringWall;
use hire_robot::sim::SimBackend;
use hire_robot::{run_episode, ClockMode, RobotBackend, RuntimeConfig};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering::SeqCst};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The backend's clock and the decisions asked for, shared by the backend and the reasoner.
struct Clock {
    now_us: AtomicU64,
    latency_us: u64,
    /// The episode's end: a decision due later is answered then, so that the thread ends.
    end_us: u64,
    /// When each decision was requested (µs), in order.
    requested: Mutex<Vec<u64>>,
    answered: AtomicUsize,
}

impl Clock {
    fn new(latency_s: f64, end_s: f64) -> Arc<Self> {
        Arc::new(Clock {
            now_us: AtomicU64::new(0),
            latency_us: (latency_s * 1e6).round() as u64,
            end_us: (end_s * 1e6).round() as u64,
            requested: Mutex::new(Vec::new()),
            answered: AtomicUsize::new(0),
        })
    }

    fn now(&self) -> u64 {
        self.now_us.load(SeqCst)
    }
}

/// Waits (with a hang guard, not a timing check: if the control loop dies, as under a
/// mutant that panics in it, the reasoner thread must still end for the test to fail).
fn wait_for(mut done: impl FnMut() -> bool) {
    let give_up = std::time::Instant::now() + Duration::from_secs(10);
    while !done() && std::time::Instant::now() < give_up {
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// A [`ScriptReasoner`] that answers once the shared clock reaches its decision's due time.
struct Lagging {
    inner: ScriptReasoner,
    clock: Arc<Clock>,
}

impl Reasoner for Lagging {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        let c = &self.clock;
        let due = (obs.t.as_micros() + c.latency_us).min(c.end_us);
        wait_for(|| c.now() >= due);
        let out = self.inner.reason(obs, log);
        c.answered.fetch_add(1, SeqCst);
        out
    }
}

/// A scripted-force spring wall on the shared clock. It notes each decision request (the
/// runtime asks it for the decision point at each request) and keeps every command sent with
/// its time (µs).
struct Clocked {
    inner: SimBackend<SpringWall>,
    clock: Arc<Clock>,
    sent: Vec<(u64, BackendCommand)>,
}

impl RobotBackend for Clocked {
    hire_robot::forward_backend!(
        inner: name, clock, reset, state, poll_wrench, set_mode, stop, render, instruction,
        task_status
    );
    fn send(&mut self, cmd: &BackendCommand) -> hire_robot::Result<()> {
        self.sent.push((self.clock.now(), cmd.clone()));
        self.inner.send(cmd)
    }
    fn decision_point(&self) -> Option<hire_core::dataset::DecisionPoint> {
        self.clock.requested.lock().unwrap().push(self.clock.now());
        self.inner.decision_point()
    }
    fn advance(&mut self, dt: f64) -> hire_robot::Result<()> {
        self.inner.advance(dt)?;
        let c = &self.clock;
        let now = c.now_us.fetch_add((dt * 1e6).round() as u64, SeqCst) + (dt * 1e6).round() as u64;
        let due = {
            let r = c.requested.lock().unwrap();
            r.iter().filter(|&&t| t + c.latency_us <= now).count()
        };
        if c.answered.load(SeqCst) < due {
            // Every decision due by now is answered before the clock goes on; the reasoner
            // thread sends its answer right after.
            wait_for(|| c.answered.load(SeqCst) >= due);
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(())
    }
}

/// A [`PassController`] that emits one NaN pose, at its first step at or after `at_us` on the
/// shared clock: `Limits::clamp` refuses it and the runtime holds, later in the tick.
struct PoisonOnce {
    inner: PassController,
    clock: Arc<Clock>,
    at_us: u64,
    done: bool,
}

impl HybridController for PoisonOnce {
    fn step(&mut self, cmd: &HybridCommand, state: &RobotState, dt: f64) -> BackendCommand {
        let mut out = self.inner.step(cmd, state, dt);
        if !self.done && self.clock.now() >= self.at_us {
            self.done = true;
            out.pose_target.translation.x = f64::NAN;
        }
        out
    }
    fn reset(&mut self) {}
}

fn wall_cfg(duration: f64) -> RuntimeConfig {
    let mut c = RuntimeConfig::default();
    c.episode.max_duration_s = duration;
    c.episode.clock = ClockMode::Wall;
    // The backend's waits for the reasoner overrun ticks: not what these tests are about.
    c.safety.deadline_misses_to_hold = u32::MAX;
    c
}

fn us(t: Instant) -> u64 {
    t.as_micros()
}

#[test]
fn a_second_onset_within_one_reasoner_latency_latches_the_last_accepted_cce() {
    // Latency 150 ms, a decision every 200 ms, 6 N from 0.21 s: D0 (asked at 0) is accepted at
    // 0.15 s; D1 (asked at 0.2 s) is in flight at the onset at 0.23 s, comes back during the
    // interval and is discarded. The executor asks for the release after 8 steps (0.38 s),
    // where D2 is asked for; the force is still on, so the second onset (0.41 s) comes before
    // D2's answer. Both onsets latch D0's CCE: D1 never became the latest output.
    let limits = Limits::default();
    let clock = Clock::new(0.15, 0.5);
    let inner = ScriptReasoner::new(hover);
    let calls = inner.calls.clone();
    let reasoner = Lagging {
        inner,
        clock: clock.clone(),
    };
    let mut exec = RecExecutor::new();
    exec.release_after = Some(8);
    let exec_log = exec.log.clone();
    let mut p = policy(reasoner, Some(executor_parts(exec)), &limits);
    let mut b = Clocked {
        inner: scripted_backend(|t| if t >= 0.21 { 6.0 } else { 0.0 }),
        clock: clock.clone(),
        sent: Vec::new(),
    };
    let rec = run_episode(&mut p, &mut b, &wall_cfg(0.5), 1).unwrap();
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    let calls = calls.lock().unwrap();
    let iv = &rec.telemetry.intervals;
    assert_eq!(
        calls.len(),
        3,
        "{:?}",
        calls.iter().map(|c| c.t).collect::<Vec<_>>()
    );
    assert_eq!(iv.len(), 2, "{iv:?}");
    // The order this test is about.
    let latency = clock.latency_us;
    assert!(us(calls[0].t) + latency < us(iv[0].start));
    assert!(
        us(calls[1].t) < us(iv[0].start),
        "D1 asked before the first onset"
    );
    let release = us(iv[0].end.expect("the first interval ends"));
    assert!(
        us(calls[1].t) + latency < release,
        "D1 answered within the first interval"
    );
    assert!(release <= us(calls[2].t), "D2 asked at the release");
    assert!(
        us(iv[1].start) < us(calls[2].t) + latency,
        "the second onset comes before D2's answer"
    );
    // What each onset latched.
    let begins = exec_log.lock().unwrap().begins.clone();
    assert_eq!(begins.len(), 2);
    for (b, i) in begins.iter().zip(iv) {
        assert_eq!(b.1, calls[0].cce, "onset at {}: {begins:?}", b.0);
        assert_eq!(i.cce_t, Some(calls[0].t));
    }
    assert_eq!(rec.telemetry.reasoner_decisions, 1);
    assert_eq!(rec.telemetry.reasoner_results_discarded, 1);
}

#[test]
fn a_hold_later_in_the_tick_that_asked_makes_that_decision_stale() {
    // D1 is asked for at 0.2 s, and in the same tick, after the request, the controller's NaN
    // makes the runtime hold (for 0.1 s, then resume). D1 was planned before the hold and
    // comes back after the resume (latency 150 ms): it must be discarded, not blended in
    // (it moves 3 cm along +x) nor latched as the CCE at the onset that follows (0.39 s).
    let limits = Limits::default();
    let clock = Clock::new(0.15, 0.45);
    let inner = ScriptReasoner::new(|k: usize, obs: &Observation| {
        let mut goal: Pose = obs.tcp_pose;
        if k == 1 {
            goal.translation.x += 0.03;
        }
        goal
    });
    let calls = inner.calls.clone();
    let reasoner = Lagging {
        inner,
        clock: clock.clone(),
    };
    let exec = RecExecutor::new();
    let exec_log = exec.log.clone();
    let mut p = policy(reasoner, Some(executor_parts(exec)), &limits);
    p.controller = Box::new(PoisonOnce {
        inner: PassController::new(limits.clone()),
        clock: clock.clone(),
        at_us: 200_000,
        done: false,
    });
    let mut b = Clocked {
        inner: scripted_backend(|t| if t >= 0.37 { 6.0 } else { 0.0 }),
        clock: clock.clone(),
        sent: Vec::new(),
    };
    let mut c = wall_cfg(0.45);
    c.safety.hold_s = 0.1;
    c.safety.resume_after_hold = true;
    let rec = run_episode(&mut p, &mut b, &c, 1).unwrap();
    let calls = calls.lock().unwrap();
    assert_eq!(
        calls.len(),
        3,
        "{:?}",
        calls.iter().map(|c| c.t).collect::<Vec<_>>()
    );
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    let h = &rec.holds[0];
    assert!(h.resumed, "{h:?}");
    // The order this test is about: the hold began in D1's tick; D1 came back after the resume.
    assert_eq!(h.t, calls[1].t);
    let resumed = us(h.end.unwrap());
    assert!(resumed < us(calls[1].t) + clock.latency_us);
    let iv = &rec.telemetry.intervals;
    assert_eq!(iv.len(), 1, "{iv:?}");
    let onset = us(iv[0].start);
    assert!(
        onset < us(calls[2].t) + clock.latency_us,
        "onset before D2's answer"
    );
    // D1's chunk never reached the robot: from the resume to the onset it is held still.
    let x0 = h.pose.translation.x;
    let moved: Vec<f64> = b
        .sent
        .iter()
        .filter(|(t, _)| (resumed..=onset).contains(t))
        .map(|(_, c)| c.pose_target.translation.x - x0)
        .filter(|dx| dx.abs() > 1e-6)
        .collect();
    assert!(
        moved.is_empty(),
        "moved along x after the resume: {moved:?}"
    );
    // Nor its CCE the executor: the onset latched D0's.
    let begins = exec_log.lock().unwrap().begins.clone();
    assert_eq!(begins.len(), 1);
    assert_eq!(begins[0].1, calls[0].cce, "{begins:?}");
    assert_eq!(iv[0].cce_t, Some(calls[0].t));
    assert_eq!(rec.telemetry.reasoner_decisions, 1);
    assert_eq!(rec.telemetry.reasoner_results_discarded, 1);
}
