//! The fault injector itself: each fault kind changes exactly the samples (or states) whose
//! backend time lies in its window `from <= t < until`, and every forwarded command is kept.
//! (Written to kill surviving mutants of `faults.rs`; see docs/testing.md.)

mod common;

use common::*;
use hire_core::{Instant, WrenchSample};
use hire_robot::{Fault, FaultKind, FaultyBackend, RobotBackend};

/// Every sample the backend delivers in `secs` of simulated time, polled each millisecond.
fn samples(b: &mut impl RobotBackend, secs: f64) -> Vec<WrenchSample> {
    let mut out = Vec::new();
    let steps = (secs * 1e3).round() as usize;
    for _ in 0..steps {
        b.advance(1e-3).unwrap();
        while let Some(s) = b.poll_wrench().unwrap() {
            out.push(s);
            if out.len() > 10_000 {
                panic!("the backend never stops delivering samples");
            }
        }
    }
    out
}

fn window(kind: FaultKind, from_ms: u64, until_ms: u64) -> Fault {
    Fault {
        kind,
        from: Instant::from_micros(from_ms * 1000),
        until: Instant::from_micros(until_ms * 1000),
    }
}

fn in_window(s: &WrenchSample, from_ms: u64, until_ms: u64) -> bool {
    let t = s.t.as_micros();
    from_ms * 1000 <= t && t < until_ms * 1000
}

#[test]
fn a_non_finite_fault_spoils_exactly_the_samples_in_its_window() {
    // The sensor reads 1 N (100 Hz); NaN from 20 ms up to, not including, 50 ms.
    let mut b = FaultyBackend::new(
        scripted_backend(|_| 1.0),
        vec![window(FaultKind::NonFinite, 20, 50)],
    );
    b.reset(0).unwrap();
    let got = samples(&mut b, 0.1);
    assert!(
        got.iter().any(|s| s.t.as_micros() == 50_000),
        "the test needs a sample exactly at the window's end: {:?}",
        got.iter().map(|s| s.t).collect::<Vec<_>>()
    );
    assert!(got.iter().any(|s| s.t.as_micros() == 20_000));
    for s in &got {
        let spoiled = in_window(s, 20, 50);
        assert_eq!(
            !s.wrench.v[2].is_finite(),
            spoiled,
            "sample at {:?}: {:?}",
            s.t,
            s.wrench
        );
        if !spoiled {
            assert_eq!(s.wrench.v[2], 1.0);
        }
    }
}

#[test]
fn dropout_stale_and_spike_change_only_their_windows() {
    // A ramp so that a repeated sample is recognisable: fz = 100 · t (N, t in s).
    let faults = vec![
        window(FaultKind::Dropout, 10, 30),
        window(FaultKind::Stale, 50, 70),
        window(
            FaultKind::Spike {
                wrench: [0.0, 0.0, 5.0, 0.0, 0.0, 0.0],
            },
            80,
            90,
        ),
    ];
    let mut b = FaultyBackend::new(scripted_backend(|t| 100.0 * t), faults);
    b.reset(0).unwrap();
    let got = samples(&mut b, 0.12);
    let ts: Vec<u64> = got.iter().map(|s| s.t.as_micros()).collect();
    // Dropout: the samples at 10 and 20 ms never arrive; the one at 30 ms does.
    assert!(!ts.contains(&10_000) && !ts.contains(&20_000), "{ts:?}");
    assert!(ts.contains(&30_000), "{ts:?}");
    let at = |ms: u64| {
        got.iter()
            .filter(|s| s.t.as_micros() == ms * 1000)
            .map(|s| s.wrench.v[2])
            .collect::<Vec<_>>()
    };
    // Stale: the samples of 50 and 60 ms are the 40 ms one again (its timestamp included).
    assert_eq!(at(40).len(), 3, "{ts:?}");
    assert!(!ts.contains(&50_000) && !ts.contains(&60_000), "{ts:?}");
    for v in at(40) {
        assert!((v - 4.0).abs() < 1e-9, "{v}");
    }
    assert!((at(70)[0] - 7.0).abs() < 1e-9);
    // Spike: 5 N more at 80 ms only.
    assert!((at(80)[0] - 13.0).abs() < 1e-9, "{:?}", at(80));
    assert!((at(90)[0] - 9.0).abs() < 1e-9, "{:?}", at(90));
}

#[test]
fn a_non_finite_state_fault_spoils_the_pose_in_its_window_and_commands_are_kept() {
    let mut b = FaultyBackend::new(
        scripted_backend(|_| 0.0),
        vec![window(FaultKind::NonFiniteState, 10, 20)],
    );
    let s0 = b.reset(0).unwrap();
    assert!(s0.tcp_pose.translation.x.is_finite());
    let mut seen = Vec::new();
    for _ in 0..30 {
        b.advance(1e-3).unwrap();
        let s = b.state().unwrap();
        seen.push((s.t.as_micros(), s.tcp_pose.translation.x.is_finite()));
    }
    for (t, finite) in &seen {
        assert_eq!(*finite, !(10_000..20_000).contains(t), "state at {t} µs");
    }
    assert!(seen.iter().any(|(t, _)| *t == 20_000), "{seen:?}");
    // Commands are forwarded and recorded in order; a reset forgets them.
    let cmd = hire_core::Limits::default().hold(&s0.tcp_pose, 1.0);
    b.send(&cmd).unwrap();
    b.send(&cmd).unwrap();
    assert_eq!(b.sent().len(), 2);
    assert_eq!(b.inner().name(), scripted_backend(|_| 0.0).name());
    b.reset(0).unwrap();
    assert!(b.sent().is_empty());
}
