//! Cross-rate coupling: authority timing, CCE latching, the reverse path, chunk seams,
//! determinism, the episode record.

mod common;

use common::*;
use hire_core::{Authority, Limits};
use hire_robot::sim::double::{SpringWall, SpringWallConfig};
use hire_robot::sim::SimBackend;
use hire_robot::{run_episode, Blending, ClockMode, EndReason, EpisodeRecord, RuntimeConfig};
use nalgebra::Isometry3;

fn cfg(duration: f64) -> RuntimeConfig {
    let mut c = RuntimeConfig::default();
    c.episode.max_duration_s = duration;
    c
}

type Shared<T> = std::sync::Arc<std::sync::Mutex<T>>;

/// A policy of a hovering [`ScriptReasoner`] and a [`RecExecutor`] under the default limits,
/// with the reasoner's calls and the executor's log.
fn hover_and_press() -> (hire_core::Policy, Shared<Vec<ReasonCall>>, Shared<ExecLog>) {
    let reasoner = ScriptReasoner::new(hover);
    let calls = reasoner.calls.clone();
    let exec = RecExecutor::new();
    let elog = exec.log.clone();
    let p = policy(reasoner, Some(executor_parts(exec)), &Limits::default());
    (p, calls, elog)
}

/// 5 N between 1.0 s and 2.0 s.
fn one_pulse(t: f64) -> f64 {
    if (1.0..2.0).contains(&t) {
        5.0
    } else {
        0.0
    }
}

#[test]
fn authority_transitions_at_the_right_times() {
    let (mut p, calls, elog) = hover_and_press();
    let mut b = scripted_backend(one_pulse);
    let rec = run_episode(&mut p, &mut b, &cfg(3.0), 1).unwrap();
    assert_eq!(rec.end, EndReason::Timeout);
    let iv = &rec.telemetry.intervals;
    assert_eq!(iv.len(), 1, "{iv:?}");
    // Onset: first sample > 2 N at 1.00 s, held 20 ms → 1.02 s. Release: < 0.8 N from 2.00 s,
    // held 150 ms → 2.15 s.
    assert_eq!(iv[0].authority, Authority::Executor);
    assert!(
        (iv[0].start.as_secs_f64() - 1.02).abs() < 1e-6,
        "{:?}",
        iv[0].start
    );
    let end = iv[0].end.unwrap().as_secs_f64();
    assert!((end - 2.15).abs() < 1e-6, "{end}");
    // The executor ran at 50 Hz inside the interval only, starting at the onset tick.
    let steps = elog.lock().unwrap().steps.clone();
    assert!(steps
        .iter()
        .all(|(t, _)| in_window(t.as_secs_f64(), 1.02, 2.15)));
    assert!((steps[0].0.as_secs_f64() - 1.02).abs() < 1e-9);
    assert_eq!(steps.len() as u64, iv[0].executor_steps);
    assert!(
        (steps.len() as i64 - 57).abs() <= 1,
        "{} steps",
        steps.len()
    );
    // The reasoner never decided inside the interval, decided at 5 Hz outside, and re-planned
    // at the release tick.
    let calls = calls.lock().unwrap();
    let ts: Vec<f64> = calls.iter().map(|c| c.t.as_secs_f64()).collect();
    assert!(
        ts.iter().all(|&t| !(t > 1.02 + 1e-9 && t < 2.15 - 1e-9)),
        "{ts:?}"
    );
    assert!(ts.iter().any(|&t| (t - 2.15).abs() < 1e-9), "{ts:?}");
    assert!((ts[1] - ts[0] - 0.2).abs() < 1e-9);
}

#[test]
fn cce_is_latched_exactly_once_per_interval() {
    let (mut p, calls, elog) = hover_and_press();
    let mut b = scripted_backend(|t| {
        if (0.5..1.0).contains(&t) || (1.7..2.2).contains(&t) {
            4.0
        } else {
            0.0
        }
    });
    let rec = run_episode(&mut p, &mut b, &cfg(3.0), 2).unwrap();
    let iv = &rec.telemetry.intervals;
    assert_eq!(iv.len(), 2);
    let elog = elog.lock().unwrap();
    assert_eq!(elog.begins.len(), 2, "one begin (one latch) per interval");
    let calls = calls.lock().unwrap();
    for (i, interval) in iv.iter().enumerate() {
        assert_eq!(interval.cce_latches, 1);
        // The latched CCE is the reasoner's last output before onset ...
        let last = calls.iter().rfind(|c| c.t <= interval.start).unwrap();
        assert_eq!(elog.begins[i].1, last.cce);
        assert_eq!(interval.cce_t, Some(last.t));
        // ... and every executor step of the interval saw exactly it.
        let end = interval.end.unwrap();
        let in_iv: Vec<_> = elog
            .steps
            .iter()
            .filter(|(t, _)| *t >= interval.start && *t < end)
            .collect();
        assert!(!in_iv.is_empty());
        assert!(in_iv.iter().all(|(_, c)| *c == last.cce));
    }
    assert_ne!(
        elog.begins[0].1, elog.begins[1].1,
        "a new interval latches anew"
    );
}

#[test]
fn reasoner_sees_the_contact_trace_after_release() {
    for clock in [ClockMode::Simulated, ClockMode::Wall] {
        let limits = Limits::default();
        let mut reasoner = ScriptReasoner::new(hover);
        if clock == ClockMode::Wall {
            reasoner.latency = std::time::Duration::from_millis(30); // a slow reasoner thread
        }
        let calls = reasoner.calls.clone();
        let mut p = policy(reasoner, Some(executor_parts(RecExecutor::new())), &limits);
        let (on, off) = (0.3, 0.6);
        let mut b = scripted_backend(move |t| if (on..off).contains(&t) { 6.0 } else { 0.0 });
        let mut c = cfg(1.2);
        c.episode.clock = clock;
        // This test is about the handover, not deadlines: a loaded CI machine may miss some.
        c.safety.deadline_misses_to_hold = u32::MAX;
        let rec = run_episode(&mut p, &mut b, &c, 3).unwrap();
        assert!(rec.holds.is_empty(), "{clock:?}: {:?}", rec.holds);
        let iv = &rec.telemetry.intervals;
        assert_eq!(iv.len(), 1, "{clock:?}: {iv:?}");
        let release = iv[0].end.unwrap();
        let calls = calls.lock().unwrap();
        // Every decision was either used or, if planned before a transition, discarded.
        let t = &rec.telemetry;
        let handled = t.reasoner_decisions + t.reasoner_results_discarded;
        assert!(
            handled <= calls.len() as u64 && handled + 1 >= calls.len() as u64,
            "{clock:?}"
        );
        let after = calls
            .iter()
            .find(|c| c.t >= release)
            .unwrap_or_else(|| panic!("{clock:?}: no decision after release"));
        // The whole contact trace is in the history the reasoner reads.
        let contact: Vec<_> = after
            .log
            .iter()
            .filter(|s| in_window(s.t.as_secs_f64(), on, off - 0.01))
            .collect();
        assert_eq!(
            contact.len(),
            30,
            "{clock:?}: 30 samples at 100 Hz in 0.3 s"
        );
        assert!(contact.iter().all(|s| (s.wrench.v[2] - 6.0).abs() < 1e-12));
        // Causal and complete: every sample up to the decision, none after.
        assert!(after.log.iter().all(|s| s.t <= after.t));
        let expect = (after.t.as_micros() / 10_000) as usize;
        assert!(
            after.log.len() + 2 >= expect,
            "{clock:?}: {} of {expect}",
            after.log.len()
        );
    }
}

/// Chunks that alternate between two goals 4 cm apart: hard seams without blending.
fn zigzag(k: usize, _obs: &hire_core::Observation) -> hire_core::Pose {
    let x = if k.is_multiple_of(2) { 0.02 } else { -0.02 };
    Isometry3::translation(x, 0.0, 0.05)
}

#[test]
fn chunk_seams_never_step_more_than_max_twist_dt() {
    let limits = Limits::default();
    let dt = 1e-3;
    let mut max_steps = Vec::new();
    for blending in [
        Blending::None,
        Blending::TemporalEnsemble {
            decay: 0.5,
            ramp_s: 0.1,
        },
        Blending::Rtc {
            freeze_s: 0.0,
            blend_s: 0.2,
        },
    ] {
        let mut p = policy(ScriptReasoner::new(zigzag), None, &limits);
        let world = SpringWall::new(SpringWallConfig::default());
        let mut b = hire_robot::FaultyBackend::new(SimBackend::new(world, limits.clone()), vec![]);
        let mut c = cfg(2.0);
        c.blending = blending.clone();
        let rec = run_episode(&mut p, &mut b, &c, 4).unwrap();
        assert!(rec.holds.is_empty(), "{:?}", rec.holds);
        let sent = b.sent();
        assert_eq!(sent.len(), 2000);
        let mut max = 0.0f64;
        for w in sent.windows(2) {
            let d = w[1].pose_target.translation.vector - w[0].pose_target.translation.vector;
            for i in 0..3 {
                assert!(
                    d[i].abs() <= limits.max_twist[i] * dt + 1e-12,
                    "{blending:?}: step {} > {}",
                    d[i],
                    limits.max_twist[i] * dt
                );
            }
            let r = (w[1].pose_target.rotation * w[0].pose_target.rotation.inverse()).angle();
            assert!(r <= limits.max_twist[3] * dt + 1e-12);
            assert!(limits.admits(&w[1]));
            max = max.max(d.norm());
        }
        assert!((rec.telemetry.max_pose_step_m - max).abs() < 1e-12);
        max_steps.push(max);
    }
    // Blending makes the seams smoother than a hard switch (which saturates the limiter).
    assert!(max_steps[2] < max_steps[0], "{max_steps:?}");
}

#[test]
fn simulated_runs_are_deterministic() {
    let run = || {
        let limits = Limits::default();
        let mut p = policy(
            ScriptReasoner::new(zigzag),
            Some(executor_parts(RecExecutor::new())),
            &limits,
        );
        let cfgw = SpringWallConfig {
            wall_jitter: 0.005,
            noise_n: 0.05,
            ..Default::default()
        };
        let mut b =
            hire_robot::FaultyBackend::new(SimBackend::new(SpringWall::new(cfgw), limits), vec![]);
        run_episode(&mut p, &mut b, &cfg(1.0), 11).unwrap();
        b.sent().to_vec()
    };
    assert_eq!(run(), run());
}

/// A reasoner goal that moves down into the wall (1 cm below it) until it has sensed the
/// contact (‖F‖ > 1 N in an observation), then back up to 5 cm above it; the flag says when it
/// turned.
fn touch_and_retreat() -> (
    impl Fn(usize, &hire_core::Observation) -> hire_core::Pose + Send + 'static,
    std::sync::Arc<std::sync::atomic::AtomicBool>,
) {
    use std::sync::atomic::{AtomicBool, Ordering};
    let touched = std::sync::Arc::new(AtomicBool::new(false));
    let flag = touched.clone();
    let goal = move |_k: usize, obs: &hire_core::Observation| {
        if obs.wrench.force_norm() > 1.0 {
            flag.store(true, Ordering::SeqCst);
        }
        if flag.load(Ordering::SeqCst) {
            Isometry3::translation(0.0, 0.0, 0.05)
        } else {
            Isometry3::translation(0.0, 0.0, -0.01)
        }
    };
    (goal, touched)
}

#[test]
fn run_episode_reports_stages_and_writes_an_atomic_record() {
    let limits = Limits::default();
    // Reasoner: go down until the contact has been sensed, then go up.
    let (goal, up) = touch_and_retreat();
    let reasoner = ScriptReasoner::new(goal);
    let calls = reasoner.calls.clone();
    let mut exec = RecExecutor::new();
    exec.release_after = Some(10);
    let mut p = policy(reasoner, Some(executor_parts(exec)), &limits);
    let mut b = SimBackend::new(SpringWall::new(SpringWallConfig::default()), limits);
    let rec = run_episode(&mut p, &mut b, &cfg(5.0), 5).unwrap();
    assert_eq!(rec.end, EndReason::TaskDone, "{rec:#?}");
    // The aliased hover state was met before and after contact, and this history-aware
    // scripted policy chose right both times.
    let labels: Vec<usize> = rec.decisions.iter().map(|d| d.point.label).collect();
    assert!(labels.contains(&0) && labels.contains(&1), "{labels:?}");
    assert!(
        rec.decisions
            .iter()
            .all(|d| d.predicted == Some(d.point.label)),
        "{:?}",
        rec.decisions
    );
    assert_eq!(rec.success, Some(true));
    assert_eq!(rec.stages.len(), 2);
    assert!(
        rec.stages.iter().all(|s| s.success),
        "{}",
        rec.stage_summary()
    );
    assert!(!rec.telemetry.intervals.is_empty());
    assert!(rec.telemetry.intervals[0].release_requested);
    assert!(up.load(std::sync::atomic::Ordering::SeqCst));
    // It retreated: after the contact interval the reasoner's goals went up, and the arm
    // left the wall (the `retreat` stage above is the task's own judgement of that).
    let release = rec.telemetry.intervals[0].end.unwrap();
    let after: Vec<_> = calls
        .lock()
        .unwrap()
        .iter()
        .filter(|c| c.t >= release)
        .map(|c| c.t)
        .collect();
    assert!(!after.is_empty(), "the reasoner planned after the release");
    assert!(
        hire_robot::sim::SimWorld::robot_state(b.world())
            .tcp_pose
            .translation
            .z
            > 0.0,
        "the arm ended above the wall"
    );
    let stats = rec.telemetry.loops["control"];
    assert_eq!(stats.count, rec.ticks);
    assert!(
        stats.median_us > 0.0 && stats.p99_us >= stats.median_us && stats.max_us >= stats.p99_us
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("episode.json");
    rec.write_json(&path).unwrap();
    let back: EpisodeRecord = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(back.stages, rec.stages);
    let spans = |r: &EpisodeRecord| {
        r.telemetry
            .intervals
            .iter()
            .map(|i| (i.start, i.end, i.cce_t))
            .collect::<Vec<_>>()
    };
    assert_eq!(spans(&back), spans(&rec));
    assert_eq!(back.ticks, rec.ticks);
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(leftovers.len(), 1, "no temp file left behind");
}

#[test]
fn invalid_rates_are_rejected_before_anything_starts() {
    let mut c = RuntimeConfig::default();
    c.rates.wrench_hz = 300.0; // 3333 µs: not a multiple of 1 ms
    let err = c.validate().unwrap_err().to_string();
    assert!(err.contains("rates.wrench_hz"), "{err}");
    let mut c = RuntimeConfig::default();
    c.safety.stale_wrench_s = 0.001;
    assert!(c
        .validate()
        .unwrap_err()
        .to_string()
        .contains("stale_wrench_s"));
    let doc = hire_core::config::ConfigDoc::from_str(
        "[runtime.rates]\ncontrol_hz = 1000.0\nbogus = 1\n",
        "x.toml",
    )
    .unwrap();
    let err = RuntimeConfig::from_doc(&doc, "runtime")
        .unwrap_err()
        .to_string();
    assert!(err.contains("bogus"), "{err}");
}

#[test]
fn manifold_commands_are_projected_and_failures_counted() {
    let limits = Limits::default();
    let exec = ManifoldExecutor::new(5);
    let mut p = policy(
        ScriptReasoner::new(hover),
        Some(executor_parts(exec)),
        &limits,
    );
    let inner = scripted_backend(|t| if (0.5..1.5).contains(&t) { 4.0 } else { 0.0 });
    let mut b = hire_robot::FaultyBackend::new(inner, vec![]);
    let rec = run_episode(&mut p, &mut b, &cfg(2.0), 6).unwrap();
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    let iv = &rec.telemetry.intervals[0];
    let steps = iv.executor_steps;
    assert!(steps > 40);
    assert_eq!(
        rec.telemetry.projection_failures,
        steps / 5,
        "every 5th raw command is NaN"
    );
    // In contact the embedded command is sent: force on task z (ZManifold task frame = world).
    let k = (iv.start.as_secs_f64() * 1000.0) as usize + 30;
    let c = &b.sent()[k];
    assert!(
        c.force_axes[2] && (c.wrench_target[2] - 2.0).abs() < 1e-12,
        "{c:?}"
    );
    assert!(b.sent().iter().all(|c| limits.admits(c)));
}

/// Each executor tick hands the projector the measured TCP pose (a monotone manifold's ρ
/// floor is the measured ρ: without it a lead could never be taken back at a hard stop).
#[test]
fn the_projector_sees_the_measured_pose_of_each_tick() {
    use hire_core::{ImeCommand, Pose, Projection, ProjectionTick, Projector};
    use std::sync::{Arc, Mutex};
    struct Seen(Arc<Mutex<Vec<Option<Pose>>>>);
    impl Projector for Seen {
        fn project_tick(&mut self, raw: &ImeCommand, tick: &ProjectionTick<'_>) -> Projection {
            self.0.lock().unwrap().push(tick.measured.copied());
            Projection {
                command: raw.clone(),
                fell_back: false,
            }
        }
        fn begin(&mut self, _start: &ImeCommand) {}
        fn failures(&self) -> u64 {
            0
        }
    }
    let limits = Limits::default();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let mut parts = executor_parts(ManifoldExecutor::new(0));
    parts.projector = Box::new(Seen(seen.clone()));
    let mut p = policy(ScriptReasoner::new(hover), Some(parts), &limits);
    let mut b = scripted_backend(|t| if (0.5..1.5).contains(&t) { 4.0 } else { 0.0 });
    let rec = run_episode(&mut p, &mut b, &cfg(2.0), 6).unwrap();
    let seen = seen.lock().unwrap();
    assert_eq!(seen.len() as u64, rec.telemetry.intervals[0].executor_steps);
    assert!(seen.len() > 40);
    for m in seen.iter() {
        let m = m.expect("every tick has a measured pose");
        assert!(m.translation.vector.iter().all(|x| x.is_finite()), "{m:?}");
    }
}

#[test]
fn an_always_active_executor_runs_from_the_start_with_the_latest_context() {
    let limits = Limits::default();
    let mut exec = ManifoldExecutor::new(0);
    exec.activation = hire_core::Activation::Always;
    exec.context = hire_core::ContextMode::Latest;
    let elog = exec.log.clone();
    let reasoner = ScriptReasoner::new(hover);
    let calls = reasoner.calls.clone();
    let mut p = policy(reasoner, Some(executor_parts(exec)), &limits);
    let mut b = scripted_backend(|_| 0.0);
    let rec = run_episode(&mut p, &mut b, &cfg(1.0), 7).unwrap();
    assert!(rec.telemetry.intervals.is_empty());
    let elog = elog.lock().unwrap();
    assert_eq!(elog.begins.len(), 1);
    assert_eq!(elog.begins[0].0.as_micros(), 0);
    assert_eq!(elog.steps.len(), 50, "50 Hz for 1 s");
    let calls = calls.lock().unwrap();
    assert_eq!(calls.len(), 5, "the reasoner keeps planning at 5 Hz");
    // Each step sees the newest decision at its time.
    for (t, cce) in &elog.steps {
        let newest = calls.iter().rfind(|c| c.t <= *t).unwrap();
        assert_eq!(*cce, newest.cce, "at {t}");
    }
}

#[test]
fn a_backend_spec_opens_a_backend_that_runs_an_episode() {
    let spec = hire_robot::BackendSpec::parse("spring-wall").unwrap();
    let limits = Limits::default();
    let mut b = spec.open(1, &limits).unwrap();
    let mut p = policy(ScriptReasoner::new(hover), None, &limits);
    let rec = run_episode(&mut p, b.as_mut(), &cfg(0.1), 1).unwrap();
    assert_eq!(rec.ticks, 100);
    assert_eq!(rec.backend, "sim:spring-wall");
    let err = hire_robot::BackendSpec::parse("flexiv:Rizon4s-1")
        .unwrap()
        .open(0, &limits)
        .err()
        .map(|e| e.to_string());
    if cfg!(not(any(feature = "flexiv", feature = "flexiv-test-double"))) {
        assert!(err.unwrap().contains("feature `flexiv`"));
    }
}

#[test]
fn seams_stay_bounded_with_a_threaded_reasoner_on_the_wall_clock() {
    let limits = Limits::default();
    let mut reasoner = ScriptReasoner::new(zigzag);
    reasoner.latency = std::time::Duration::from_millis(40); // chunks arrive late, mid-motion
    let mut p = policy(reasoner, None, &limits);
    let world = SpringWall::new(SpringWallConfig::default());
    let mut b = hire_robot::FaultyBackend::new(SimBackend::new(world, limits.clone()), vec![]);
    let mut c = cfg(1.0);
    c.episode.clock = ClockMode::Wall;
    c.safety.deadline_misses_to_hold = u32::MAX;
    let rec = run_episode(&mut p, &mut b, &c, 4).unwrap();
    assert!(rec.telemetry.reasoner_decisions >= 3, "{:?}", rec.telemetry);
    assert!(rec.telemetry.loops["reasoner"].median_us >= 40_000.0);
    for w in b.sent().windows(2) {
        let d = w[1].pose_target.translation.vector - w[0].pose_target.translation.vector;
        // One tick's bound (a skipped tick on a loaded machine still sends one step per tick).
        for i in 0..3 {
            assert!(d[i].abs() <= limits.max_twist[i] * 1e-3 + 1e-12, "{}", d[i]);
        }
    }
}
