//! The CCE an IME trains with: what the reasoner outputs at the last decision before each
//! demonstrated contact onset, as demonstrated and as if the episode had first waited longer in
//! free space ([`delayed_start`]), since a policy reaches contact later than the expert.

use hire_core::dataset::{ContactInterval, Episode};
use hire_core::{Instant, Observation, Reasoner, WrenchLog, WrenchSample};
use std::time::Duration;

/// The CCE the runtime would latch for `interval`: the reasoner's output at the last reasoner
/// sample before onset, had the episode first waited `delay_s` seconds in free space (0: as
/// demonstrated). `log` is the episode's wrench log (`ep.wrench_log()`, built once per
/// episode). Empty when no reasoner sample precedes the onset or the reasoner fails.
pub fn interval_cce(
    reasoner: &mut dyn Reasoner,
    ep: &Episode,
    log: &WrenchLog,
    interval: &ContactInterval,
    delay_s: f64,
) -> Vec<f32> {
    let Some(sample) = ep.reasoner.iter().rev().find(|s| s.obs.t <= interval.start) else {
        return Vec::new();
    };
    let first_contact = ep.intervals.first().map(|iv| iv.start);
    let (obs, log) = delayed_start(&sample.obs, log, delay_s, first_contact);
    reasoner.reset();
    reasoner
        .reason(&obs, &log)
        .map(|o| o.cce.data)
        .unwrap_or_default()
}

/// `obs` and `log` as if the episode had first waited `delay_s` seconds in free space: every
/// sample and the observation move `delay_s` later, and the wait is filled at 100 Hz with the
/// episode's own free-space samples (those before `first_contact`, or all of them when it is
/// `None`; replayed cyclically, so the wait carries the sensor's real noise and bias). A
/// reasoner then reads `delay_s` more seconds of valid, contact-free history before the same
/// approach. `delay_s` ≤ 0 or non-finite: `obs` and `log` unchanged.
pub fn delayed_start(
    obs: &Observation,
    log: &WrenchLog,
    delay_s: f64,
    first_contact: Option<Instant>,
) -> (Observation, WrenchLog) {
    if !(delay_s.is_finite() && delay_s > 0.0) {
        return (obs.clone(), log.clone());
    }
    let d = Duration::from_secs_f64(delay_s);
    let free: Vec<WrenchSample> = log
        .iter()
        .filter(|w| first_contact.is_none_or(|t| w.t < t))
        .copied()
        .collect();
    let period_us = 10_000u64; // the 100 Hz stream
    let n = if free.is_empty() {
        0
    } else {
        (delay_s * 1e6 / period_us as f64).round() as u64
    };
    let mut out = WrenchLog::with_capacity(log.len() + n as usize + 1);
    for k in 0..n {
        let mut w = free[(k as usize) % free.len()];
        w.t = Instant::from_micros(k * period_us);
        out.push(w);
    }
    for w in log.iter() {
        let mut w = *w;
        w.t += d;
        out.push(w);
    }
    let mut obs = obs.clone();
    obs.t += d;
    (obs, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hire_core::testing::ramp_log;
    use hire_core::{Frame, Wrench};

    #[test]
    fn a_delayed_start_shifts_everything_and_fills_the_wait_with_free_space_samples() {
        let l = ramp_log(300); // 3 s; "contact" from 2 s on
        let contact = Instant::from_micros(2_000_000);
        let obs = Observation {
            t: Instant::from_micros(2_500_000),
            views: vec![],
            instruction: String::new(),
            tcp_pose: hire_core::Pose::identity(),
            tcp_twist: hire_core::Twist::zero(Frame::World),
            gripper: 1.0,
            wrench: Wrench::zero(Frame::Tcp),
        };
        let (o, d) = delayed_start(&obs, &l, 1.5, Some(contact));
        assert_eq!(o.t, Instant::from_micros(4_000_000));
        assert_eq!(d.len(), 300 + 150);
        let v: Vec<&WrenchSample> = d.iter().collect();
        for (k, w) in v.iter().take(150).enumerate() {
            assert_eq!(w.t, Instant::from_micros(k as u64 * 10_000));
            assert!(
                w.t < contact && w.wrench.force().x < 200.0,
                "a free-space sample"
            );
        }
        for (a, b) in l.iter().zip(v[150..].iter()) {
            assert_eq!(b.t, a.t + Duration::from_millis(1500));
            assert_eq!(b.wrench, a.wrench);
        }
        let (o0, d0) = delayed_start(&obs, &l, 0.0, Some(contact));
        assert_eq!((o0.t, d0.len()), (obs.t, l.len()));
    }
}
