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

use hire_core::{Instant, WrenchLog, WrenchSample};

pub use hire_ime::method::delayed_start;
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

#[cfg(test)]
mod tests {
    use super::*;
    use hire_core::testing::ramp_log;

    fn fx(l: &WrenchLog) -> Vec<f64> {
        l.iter().map(|s| s.wrench.force().x).collect()
    }

    #[test]
    fn permutes_inside_the_window_only_and_keeps_stamps_and_values() {
        let l = ramp_log(1000); // 0 .. 9.99 s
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
        let l = ramp_log(500);
        let now = Instant::from_micros(4_990_000);
        let w = Duration::from_secs(20);
        let a = fx(&shuffle_window(&l, now, w, 1));
        assert_eq!(a, fx(&shuffle_window(&l, now, w, 1)));
        assert_ne!(a, fx(&shuffle_window(&l, now, w, 2)));
    }
}
