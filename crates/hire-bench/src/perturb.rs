//! Evaluation-time perturbations of a reasoner's inputs (the trained model is unchanged).
//!
//! [`shuffle_window`] is Fig. 3's "ordered model, history shuffled at test" input: the wrench
//! history a model trained on ordered histories reads at a decision, with the 100 Hz samples of
//! its window permuted. It asks whether the trained model *uses* the temporal order, where the
//! `shuffled-history` ablation (a model trained and evaluated on shuffled histories) asks
//! whether the order is *needed* to decide.
//!
//! [`delayed_start`] is the same episode had it first waited in free space: what an IME is
//! trained against so that a policy reaching contact later than the expert still gets a CCE
//! it knows (`[policy.executor] cce_delays_s`).

use hire_core::{Instant, Observation, WrenchLog, WrenchSample};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Duration;

/// `log` with the wrench values of its samples in the window `(now - window, now]` permuted
/// among themselves, seeded by `(seed, now)`.
///
/// Invariants: every sample keeps its time stamp; the multiset of wrench values inside the
/// window is unchanged; samples outside the window (older, or after `now`) are untouched; the
/// capacity is `log`'s. The same `(log, now, window, seed)` always gives the same result.
pub fn shuffle_window(log: &WrenchLog, now: Instant, window: Duration, seed: u64) -> WrenchLog {
    let mut samples: Vec<WrenchSample> = log.iter().copied().collect();
    let start = now.as_micros().saturating_sub(window.as_micros() as u64);
    let idx: Vec<usize> = samples
        .iter()
        .enumerate()
        .filter(|(_, s)| s.t.as_micros() > start && s.t <= now)
        .map(|(i, _)| i)
        .collect();
    let mut values: Vec<_> = idx.iter().map(|&i| samples[i].wrench).collect();
    let mix = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ now.as_micros();
    values.shuffle(&mut ChaCha8Rng::seed_from_u64(mix));
    for (&i, w) in idx.iter().zip(values) {
        samples[i].wrench = w;
    }
    let mut out = WrenchLog::with_capacity(log.capacity());
    for s in samples {
        out.push(s);
    }
    out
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
    use hire_core::{Frame, Wrench};
    use nalgebra::Vector3;

    fn log(n: u64) -> WrenchLog {
        let mut l = WrenchLog::with_capacity(4096);
        for i in 0..n {
            let f = i as f64;
            l.push(WrenchSample {
                t: Instant::from_micros(i * 10_000),
                wrench: Wrench::new(
                    Frame::Tcp,
                    Vector3::new(f, -f, 0.5 * f),
                    Vector3::new(0.0, 0.0, 0.01 * f),
                ),
            });
        }
        l
    }

    fn fx(l: &WrenchLog) -> Vec<f64> {
        l.iter().map(|s| s.wrench.force().x).collect()
    }

    #[test]
    fn permutes_inside_the_window_only_and_keeps_stamps_and_values() {
        let l = log(1000); // 0 .. 9.99 s
        let now = Instant::from_micros(8_000_000);
        let w = Duration::from_secs(2);
        let s = shuffle_window(&l, now, w, 7);
        let (a, b) = (fx(&l), fx(&s));
        assert_eq!(a.len(), b.len());
        let stamps = |l: &WrenchLog| l.iter().map(|s| s.t).collect::<Vec<_>>();
        assert_eq!(stamps(&l), stamps(&s));
        // Window (6 s, 8 s] = samples 601..=800.
        assert_eq!(a[..601], b[..601]);
        assert_eq!(a[801..], b[801..]);
        assert_ne!(a[601..=800], b[601..=800], "the window was not permuted");
        let mut sa = a[601..=800].to_vec();
        let mut sb = b[601..=800].to_vec();
        sa.sort_by(f64::total_cmp);
        sb.sort_by(f64::total_cmp);
        assert_eq!(sa, sb, "the window's values changed, not only their order");
        // Whole samples move: the axes of each sample stay together.
        for smp in s.iter() {
            let f = smp.wrench.force();
            assert_eq!(f.y, -f.x);
            assert_eq!(f.z, 0.5 * f.x);
        }
    }

    #[test]
    fn seeded_and_reproducible() {
        let l = log(500);
        let now = Instant::from_micros(4_990_000);
        let w = Duration::from_secs(20);
        let a = fx(&shuffle_window(&l, now, w, 1));
        assert_eq!(a, fx(&shuffle_window(&l, now, w, 1)));
        assert_ne!(a, fx(&shuffle_window(&l, now, w, 2)));
    }

    #[test]
    fn a_delayed_start_shifts_everything_and_fills_the_wait_with_free_space_samples() {
        let l = log(300); // 3 s; "contact" from 2 s on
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
