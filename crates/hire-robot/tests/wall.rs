//! The wall-clock loop on a scripted [`WallClock`]: time moves only when the loop sleeps or
//! spins, or when the backend says a tick took time. The waits, the deadline accounting, the
//! catch-up after an overrun and the scheduling lines are then exact values of that script,
//! not measured durations. (Written against surviving mutants of `runtime/wall.rs`; see
//! docs/testing.md.)

mod common;

use common::*;
use hire_core::{HoldCause, Instant, Limits, RobotState};
use hire_robot::sim::double::SpringWall;
use hire_robot::sim::SimBackend;
use hire_robot::{
    run_episode_with_clock, ClockKind, ClockMode, EndReason, EpisodeRecord, RobotBackend,
    RuntimeConfig, WallClock,
};
use std::sync::{Arc, Mutex};
use std::time::Duration;

const MS: Duration = Duration::from_millis(1);
const US: Duration = Duration::from_micros(1);

/// What the scripted clock was asked to do.
#[derive(Debug, Default)]
struct Script {
    now: Duration,
    sleeps: Vec<Duration>,
    spins: u64,
}

#[derive(Clone, Default)]
struct Scripted(Arc<Mutex<Script>>);

impl Scripted {
    fn pass(&self, d: Duration) {
        self.0.lock().unwrap().now += d;
    }
}

impl WallClock for Scripted {
    fn now(&mut self) -> Duration {
        self.0.lock().unwrap().now
    }
    fn sleep(&mut self, d: Duration) {
        let mut s = self.0.lock().unwrap();
        s.sleeps.push(d);
        // A real sleep takes some time even when asked for none.
        s.now += d.max(US);
    }
    fn spin(&mut self) {
        let mut s = self.0.lock().unwrap();
        s.spins += 1;
        s.now += US;
    }
}

/// A spring wall whose ticks take `compute(k)` of the scripted clock (charged when the loop
/// reads the state, at the start of tick `k`); it keeps the clock's time at each tick's start
/// and each `advance`.
struct Timed {
    inner: SimBackend<SpringWall>,
    clock: Scripted,
    compute: fn(u64) -> Duration,
    sim_us: u64,
    starts: Vec<(u64, Duration)>,
    advances: Vec<f64>,
}

impl Timed {
    fn new(clock: &Scripted, compute: fn(u64) -> Duration) -> Self {
        Timed {
            inner: scripted_backend(|_| 0.0),
            clock: clock.clone(),
            compute,
            sim_us: 0,
            starts: Vec::new(),
            advances: Vec::new(),
        }
    }
}

impl RobotBackend for Timed {
    hire_robot::forward_backend!(
        inner: name, clock, reset, poll_wrench, send, set_mode, stop, render, instruction,
        task_status, decision_point
    );
    fn state(&mut self) -> hire_robot::Result<RobotState> {
        let k = self.sim_us / 1000;
        let now = self.clock.0.lock().unwrap().now;
        self.starts.push((k, now));
        self.clock.pass((self.compute)(k));
        self.inner.state()
    }
    fn advance(&mut self, dt: f64) -> hire_robot::Result<()> {
        self.advances.push(dt);
        self.sim_us += (dt * 1e6).round() as u64;
        self.inner.advance(dt)
    }
}

fn wall_cfg(duration: f64) -> RuntimeConfig {
    let mut c = RuntimeConfig::default();
    c.episode.max_duration_s = duration;
    c.episode.clock = ClockMode::Wall;
    c
}

fn run(b: &mut Timed, c: &RuntimeConfig) -> EpisodeRecord {
    let limits = Limits::default();
    let mut p = policy(ScriptReasoner::new(hover), None, &limits);
    let mut clock = b.clock.clone();
    let rec = run_episode_with_clock(&mut p, b, c, 1, &mut clock).unwrap();
    assert_eq!(rec.clock, ClockKind::Wall);
    rec
}

#[test]
fn an_on_time_loop_sleeps_then_spins_to_each_deadline_exactly() {
    // 1 ms ticks of 200 µs each, spin 100 µs: after each tick the loop sleeps 700 µs, spins
    // the last 100 µs one step at a time and starts the next tick on its deadline.
    let clock = Scripted::default();
    let mut b = Timed::new(&clock, |_| 200 * US);
    let c = wall_cfg(0.05);
    let rec = run(&mut b, &c);
    assert_eq!(rec.end, EndReason::Timeout);
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    assert_eq!(rec.ticks, 50);
    let expect: Vec<(u64, Duration)> = (0..50).map(|k| (k, k as u32 * MS)).collect();
    assert_eq!(b.starts, expect, "each tick starts on its deadline");
    assert_eq!(b.advances.len(), 50);
    assert!(
        b.advances.iter().all(|dt| (dt - 0.001).abs() < 1e-12),
        "{:?}",
        b.advances
    );
    let s = clock.0.lock().unwrap();
    assert_eq!(s.sleeps, vec![700 * US; 49]);
    assert_eq!(s.spins, 49 * 100);
    let t = &rec.telemetry;
    assert_eq!(t.deadline_misses, 0);
    let wake = &t.loops["wakeup"];
    assert_eq!(wake.count, 50);
    assert_eq!(wake.max_us, 0.0);
}

#[test]
fn a_tick_that_ends_exactly_one_spin_before_its_deadline_only_spins() {
    // 900 µs ticks: 100 µs are left, exactly the spin: no sleep at all.
    let clock = Scripted::default();
    let mut b = Timed::new(&clock, |_| 900 * US);
    let rec = run(&mut b, &wall_cfg(0.01));
    assert_eq!(rec.ticks, 10);
    let s = clock.0.lock().unwrap();
    assert!(s.sleeps.is_empty(), "{:?}", s.sleeps);
    assert_eq!(s.spins, 9 * 100);
    assert_eq!(rec.telemetry.deadline_misses, 0);
}

/// Tick 10 overruns by 1.5 periods (the next tick wakes exactly `slack` late), tick 20 takes
/// exactly one period, tick 30 overruns by 1.7 periods (the next tick wakes 200 µs past the
/// slack); the others take 200 µs.
fn overruns(k: u64) -> Duration {
    match k {
        10 => 2500 * US,
        20 => 1000 * US,
        30 => 2700 * US,
        _ => 200 * US,
    }
}

#[test]
fn overruns_skip_the_passed_ticks_and_count_each_as_a_miss() {
    let clock = Scripted::default();
    let mut b = Timed::new(&clock, overruns);
    let mut c = wall_cfg(0.04);
    c.safety.deadline_slack = 0.5;
    c.safety.hold_s = 1.0;
    let rec = run(&mut b, &c);
    // Ticks 11 and 31 are skipped; the backend is advanced over them.
    let ks: Vec<u64> = b.starts.iter().map(|s| s.0).collect();
    let expect: Vec<u64> = (0..40).filter(|k| *k != 11 && *k != 31).collect();
    assert_eq!(ks, expect);
    assert_eq!(rec.ticks, 38);
    let two = b
        .advances
        .iter()
        .filter(|&&dt| (dt - 0.002).abs() < 1e-12)
        .count();
    assert_eq!((b.advances.len(), two), (38, 2), "{:?}", b.advances);
    // Tick 12 wakes 500 µs late (= slack: on time), tick 32 700 µs (late).
    let start = |k| b.starts.iter().find(|s| s.0 == k).unwrap().1;
    assert_eq!(start(12), 12_500 * US);
    assert_eq!(start(21), 21 * MS);
    assert_eq!(start(32), 32_700 * US);
    // Misses: tick 10 and skipped 11; tick 20's exact period is none; tick 30, skipped 31
    // and the late tick 32, the third in a row, which holds.
    let t = &rec.telemetry;
    assert_eq!(t.deadline_misses, 5);
    assert_eq!(t.loops["control"].deadline_misses, 5);
    assert_eq!(rec.holds.len(), 1, "{:?}", rec.holds);
    let h = &rec.holds[0];
    assert_eq!(h.cause, HoldCause::DeadlineMiss);
    assert_eq!(h.t, Instant::from_micros(32_000));
    assert!(h.detail.starts_with("3 consecutive"), "{}", h.detail);
    let wake = &t.loops["wakeup"];
    assert_eq!(wake.count, 38);
    assert!((wake.max_us - 700.0).abs() < 1e-6, "{}", wake.max_us);
}

/// What the loop's scheduling line says for `rt`, run on its own thread (the setting stays
/// with the thread that ran the loop), and that thread's policy afterwards.
fn scheduling(rt: hire_robot::RealtimeConfig) -> (Vec<String>, i32) {
    std::thread::spawn(move || {
        let clock = Scripted::default();
        let mut b = Timed::new(&clock, |_| 200 * US);
        let mut c = wall_cfg(0.005);
        c.realtime = rt;
        let rec = run(&mut b, &c);
        // SAFETY: a plain query of the calling thread's policy.
        let policy = unsafe { libc::sched_getscheduler(0) };
        (rec.telemetry.scheduling, policy)
    })
    .join()
    .unwrap()
}

/// The CPUs this process may run on.
fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set, filled by the call.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let r = libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set);
        assert_eq!(r, 0);
        (0..1024).filter(|&c| libc::CPU_ISSET(c, &set)).collect()
    }
}

#[test]
fn the_scheduling_lines_say_what_happened() {
    let cpus = allowed_cpus();
    let pin = |cpu| {
        scheduling(hire_robot::RealtimeConfig {
            cpu: Some(cpu),
            ..Default::default()
        })
        .0
    };
    let ok = *cpus.last().unwrap();
    assert_eq!(pin(ok), [format!("pinned to cpu {ok}")]);
    if !cpus.contains(&1023) {
        let l = pin(1023);
        assert_eq!(l.len(), 1);
        assert!(l[0].starts_with("pinning to cpu 1023 failed: "), "{l:?}");
        assert!(!l[0].contains("CPU set"), "{l:?}");
    }
    // Beyond what a CPU set can hold: refused, not a panic.
    assert_eq!(
        pin(1024),
        ["pinning to cpu 1024 failed: a CPU set holds CPUs 0 to 1023"]
    );
    // SCHED_FIFO: granted or refused by this machine; the line says which.
    let (l, policy) = scheduling(hire_robot::RealtimeConfig {
        fifo_priority: Some(1),
        ..Default::default()
    });
    assert_eq!(l.len(), 1);
    if policy == libc::SCHED_FIFO {
        assert_eq!(l[0], "SCHED_FIFO priority 1");
    } else {
        assert!(l[0].starts_with("SCHED_FIFO failed: "), "{l:?}");
    }
    assert!(scheduling(hire_robot::RealtimeConfig::default())
        .0
        .is_empty());
}
