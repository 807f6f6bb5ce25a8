use hire_core::{Frame, Instant, Wrench, WrenchLog, WrenchSample};
use nalgebra::Vector3;
use proptest::prelude::*;
use std::time::Duration;

fn sample(t_us: u64, fz: f64) -> WrenchSample {
    WrenchSample {
        t: Instant::from_micros(t_us),
        wrench: Wrench::new(Frame::Tcp, Vector3::new(0.0, 0.0, fz), Vector3::zeros()),
    }
}

#[test]
fn wrap_around_keeps_the_newest_samples_in_order() {
    let mut log = WrenchLog::with_capacity(5);
    for i in 0..12u64 {
        assert!(log.push(sample(i * 10_000, i as f64)));
    }
    assert_eq!(log.len(), 5);
    assert_eq!(log.dropped(), 7);
    let fz: Vec<f64> = log.iter().map(|s| s.wrench.force().z).collect();
    assert_eq!(fz, vec![7.0, 8.0, 9.0, 10.0, 11.0]);
    assert_eq!(log.latest().map(|s| s.t.as_micros()), Some(110_000));
}

#[test]
fn out_of_order_samples_are_rejected() {
    let mut log = WrenchLog::with_capacity(4);
    assert!(log.push(sample(20_000, 1.0)));
    assert!(!log.push(sample(10_000, 2.0)));
    assert_eq!(log.len(), 1);
    // Equal timestamps are allowed (a stale sample repeated by a driver).
    assert!(log.push(sample(20_000, 3.0)));
}

#[test]
fn window_after_wrap_and_at_episode_start() {
    let mut log = WrenchLog::with_capacity(8);
    for i in 0..20u64 {
        log.push(sample(i * 10_000, i as f64));
    }
    // Oldest stored sample is t = 120 ms; a window reaching before it returns what is stored.
    let w: Vec<u64> = log
        .window(Instant::from_micros(150_000), Duration::from_millis(100))
        .map(|s| s.t.as_micros())
        .collect();
    assert_eq!(w, vec![120_000, 130_000, 140_000, 150_000]);
    // Window longer than the episode so far.
    let mut short = WrenchLog::with_capacity(8);
    short.push(sample(0, 0.0));
    short.push(sample(10_000, 1.0));
    let w: Vec<u64> = short
        .window(Instant::from_micros(10_000), Duration::from_secs(20))
        .map(|s| s.t.as_micros())
        .collect();
    assert_eq!(w, vec![0, 10_000]);
}

proptest! {
    /// For any `now` and window, the window holds exactly the stored samples in
    /// `(now - window, now]`, oldest first — never a sample after `now`.
    #[test]
    fn window_matches_a_brute_force_filter(
        n in 1usize..200, cap in 1usize..64, step in 1u64..20_000,
        now in 0u64..4_000_000, win in 0u64..2_000_000,
    ) {
        let mut log = WrenchLog::with_capacity(cap);
        for i in 0..n as u64 { log.push(sample(i * step, i as f64)); }
        let got: Vec<u64> = log.window(Instant::from_micros(now), Duration::from_micros(win))
            .map(|s| s.t.as_micros()).collect();
        let want: Vec<u64> = log.iter().map(|s| s.t.as_micros())
            .filter(|t| *t <= now && (now < win || *t > now - win)).collect();
        prop_assert_eq!(got, want);
        let latest = log.latest_at(Instant::from_micros(now)).map(|s| s.t.as_micros());
        prop_assert_eq!(latest, log.iter().map(|s| s.t.as_micros()).rfind(|t| *t <= now));
    }
}
