//! Resamplers: peaks and whole samples survive pooling, causality, masks, the free-space
//! prefix (no clock), the shuffled ablation and the clock-only control.

use hire_core::config::PartConfig;
use hire_core::registry::ResamplerPlugin;
use hire_core::{Frame, Instant, Resampler, Wrench, WrenchLog, WrenchSample};
use hire_isr::resample::{ClockOnly, Decimate, MeanPool, PeakPreserving, PreStart, Shuffled};
use nalgebra::Vector3;
use std::time::Duration;

fn sample(i: u64, f: [f64; 3], m: [f64; 3]) -> WrenchSample {
    WrenchSample {
        t: Instant::from_micros(i * 10_000),
        wrench: Wrench::new(Frame::Tcp, Vector3::from(f), Vector3::from(m)),
    }
}

/// 100 Hz log of 2 s: small ramp values, with one sample (i = 57) whose force norm is the
/// largest of its bin but whose fz alone is not the largest.
fn log() -> WrenchLog {
    let mut log = WrenchLog::default();
    for i in 0..200u64 {
        let x = i as f64 * 0.001;
        let s = if i == 57 {
            sample(i, [3.0, -4.0, 0.1], [0.7, 0.8, 0.9])
        } else if i == 58 {
            sample(i, [0.0, 0.0, 2.0], [5.0, 5.0, 5.0]) // bigger moment and fz, smaller ‖F‖
        } else {
            sample(i, [x, 0.0, 0.0], [0.0, 0.0, x])
        };
        log.push(s);
    }
    log
}

#[test]
fn peak_preserving_keeps_the_whole_peak_sample() {
    let h = PeakPreserving::new(25.0).resample(
        &log(),
        Instant::from_micros(1_990_000),
        Duration::from_secs(2),
    );
    assert_eq!(h.len(), 50);
    assert!(h.valid.iter().all(|v| *v));
    // the whole 6-axis sample at i = 57 (‖F‖ = 5) is kept, not a mix of axes
    let k = h
        .wrench
        .iter()
        .position(|w| w[0] == 3.0)
        .expect("peak kept");
    assert_eq!(h.wrench[k], [3.0, -4.0, 0.1, 0.7, 0.8, 0.9]);
    assert!((h.t_rel[k] - (0.57 - 1.99)).abs() < 1e-9);
    // every kept sample is one of the log's samples (whole samples only)
    let all: Vec<[f64; 6]> = log()
        .iter()
        .map(|s| {
            let v = s.wrench.as_vector();
            [v[0], v[1], v[2], v[3], v[4], v[5]]
        })
        .collect();
    assert!(h.wrench.iter().all(|w| all.contains(w)));
}

#[test]
fn mean_averages_the_peak_away_and_decimate_keeps_the_newest() {
    let now = Instant::from_micros(1_990_000);
    let w = Duration::from_secs(2);
    let m = MeanPool::new(25.0).resample(&log(), now, w);
    assert!(m.wrench.iter().all(|w| w[0] < 3.0));
    let d = Decimate::new(25.0).resample(&log(), now, w);
    // last bin (1.95, 1.99] newest sample is i = 199
    assert!((d.wrench[49][0] - 0.199).abs() < 1e-12);
    assert!(d.t_rel[49].abs() < 1e-12);
}

#[test]
fn resampling_is_causal_and_masks_the_episode_start() {
    let now = Instant::from_micros(500_000);
    let mut later = log();
    let mut short = WrenchLog::default();
    for s in log().iter().filter(|s| s.t <= now) {
        short.push(*s);
    }
    // samples after `now` (already in `later`) must not change anything
    later.push(sample(300, [100.0, 0.0, 0.0], [0.0; 3]));
    for r in [
        &PeakPreserving::new(25.0) as &dyn Resampler,
        &MeanPool::new(25.0),
        &Decimate::new(25.0),
    ] {
        let a = r.resample(&later, now, Duration::from_secs(2));
        let b = r.resample(&short, now, Duration::from_secs(2));
        assert_eq!(a, b);
        // 2 s window at t = 0.5 s: only the last 0.5 s (13 bins incl. t = 0) hold data
        assert_eq!(a.num_valid(), 13);
        assert!(!a.valid[0] && a.valid[49]);
        assert_eq!(a.wrench[0], [0.0; 6]);
        assert!(a.t_rel.iter().all(|t| *t <= 0.0));
    }
}

#[test]
fn shuffled_permutes_valid_bins_reproducibly() {
    let inner = || Box::new(PeakPreserving::new(25.0)) as Box<dyn Resampler>;
    let now = Instant::from_micros(1_990_000);
    let w = Duration::from_secs(2);
    let base = PeakPreserving::new(25.0).resample(&log(), now, w);
    let a = Shuffled::new(inner(), 7).resample(&log(), now, w);
    let b = Shuffled::new(inner(), 7).resample(&log(), now, w);
    let c = Shuffled::new(inner(), 8).resample(&log(), now, w);
    assert_eq!(a, b, "same seed, same permutation");
    assert_ne!(a.wrench, c.wrench, "another seed, another permutation");
    assert_ne!(a.wrench, base.wrench, "order destroyed");
    assert_eq!(a.t_rel, base.t_rel);
    assert_eq!(a.valid, base.valid);
    let key = |v: &[[f64; 6]]| {
        let mut k: Vec<String> = v.iter().map(|w| format!("{w:?}")).collect();
        k.sort();
        k
    };
    assert_eq!(
        key(&a.wrench),
        key(&base.wrench),
        "same multiset of samples"
    );
    // invalid bins stay invalid and zero
    let early = Shuffled::new(inner(), 7).resample(&log(), Instant::from_micros(300_000), w);
    assert!(early
        .wrench
        .iter()
        .zip(&early.valid)
        .all(|(w, v)| *v || *w == [0.0; 6]));
}

#[test]
fn registered_by_name_with_config_rate() {
    for name in [
        "peak-preserving",
        "mean",
        "decimate",
        "shuffled",
        "clock-only",
    ] {
        assert!(
            ResamplerPlugin::names().contains(&name),
            "{name} registered"
        );
    }
    let r =
        ResamplerPlugin::build(&PartConfig::parse("type = \"decimate\"\nrate_hz = 10.0").unwrap())
            .unwrap();
    assert_eq!(r.rate_hz(), 10.0);
    assert_eq!(
        r.resample(
            &log(),
            Instant::from_micros(1_990_000),
            Duration::from_secs(2)
        )
        .len(),
        20
    );
    let s = ResamplerPlugin::build(
        &PartConfig::parse(
            "type = \"shuffled\"\nseed = 3\ninner = { type = \"mean\", rate_hz = 50.0 }",
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(s.rate_hz(), 50.0);
    let err = ResamplerPlugin::build(&PartConfig::parse("type = \"mean\"\nrate = 25.0").unwrap())
        .err()
        .unwrap();
    assert!(err.to_string().contains("rate"), "{err}");
}

#[test]
fn shuffled_permutation_differs_between_histories_at_the_same_time() {
    // A permutation shared by all histories at one decision time could be learned and undone.
    let now = Instant::from_micros(1_990_000);
    let w = Duration::from_secs(2);
    let s = Shuffled::new(Box::new(PeakPreserving::new(25.0)), 7);
    let mut other = WrenchLog::default();
    for x in log().iter() {
        let mut y = *x;
        y.wrench.v[1] += 0.01;
        other.push(y);
    }
    let pos = |h: &hire_core::PooledHistory| h.wrench.iter().position(|w| w[0] == 3.0);
    let a = s.resample(&log(), now, w);
    let b = s.resample(&other, now, w);
    assert_ne!(pos(&a), pos(&b), "the peak lands in different bins");
}

/// A 100 Hz log from t = 0 to `len_s`: free-space noise (|F| < 0.2 N) with a 4 N contact from
/// 1.0 s to 1.5 s.
fn noisy_log(len_s: f64, seed: u64) -> WrenchLog {
    let mut log = WrenchLog::default();
    let n = (len_s * 100.0) as u64;
    for i in 0..n {
        let h = (i.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ seed).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        let u = |k: u32| ((h >> k) & 0xFFFF) as f64 / 65535.0 - 0.5;
        let contact = (100..150).contains(&i);
        let fz = if contact { 4.0 } else { 0.2 * u(0) };
        log.push(sample(
            i,
            [0.2 * u(16), 0.2 * u(32), fz],
            [0.01 * u(48), 0.0, 0.0],
        ));
    }
    log
}

fn values(log: &WrenchLog) -> Vec<[f64; 6]> {
    log.iter()
        .map(|s| {
            let v = s.wrench.as_vector();
            [v[0], v[1], v[2], v[3], v[4], v[5]]
        })
        .collect()
}

#[test]
fn the_free_space_prefix_removes_the_clock_from_the_mask_and_the_stamps() {
    let w = Duration::from_secs(20);
    let log = noisy_log(16.0, 3);
    let all = values(&log);
    // The free-space references: the first 0.5 s (all below 0.8 N).
    let reference: Vec<[f64; 6]> = all[..=50].to_vec();
    for r in [
        &PeakPreserving::new(25.0).with_pre_start(PreStart::FreeSpace) as &dyn Resampler,
        &MeanPool::new(25.0).with_pre_start(PreStart::FreeSpace),
        &Decimate::new(25.0).with_pre_start(PreStart::FreeSpace),
    ] {
        let mut masks = Vec::new();
        for now_s in [0.3f64, 2.0, 7.5, 15.99] {
            let now = Instant::from_micros((now_s * 1e6) as u64);
            let h = r.resample(&log, now, w);
            assert_eq!(h.len(), 500);
            // Every bin is valid whatever the elapsed time: the mask is no clock.
            assert_eq!(h.num_valid(), 500, "at {now_s} s");
            masks.push(h.valid.clone());
            // Stamps stay inside their bins (the prefix lies on the log's 100 Hz grid).
            for (i, t) in h.t_rel.iter().enumerate() {
                let end = -((499 - i) as f64) * 0.04;
                assert!(*t <= end + 1e-9 && *t > end - 0.04 - 1e-9, "bin {i}: {t}");
            }
            // The bins before the start hold free-space values only: no contact is invented.
            let n_pre = ((20.0 - now_s) * 25.0).floor() as usize;
            for wb in &h.wrench[..n_pre.min(500)] {
                assert!(wb[2].abs() < 0.8, "prefix bin with contact force {wb:?}");
            }
        }
        assert!(masks.windows(2).all(|m| m[0] == m[1]));
    }
    // Peak pooling of the prefix keeps whole reference samples.
    let h = PeakPreserving::new(25.0)
        .with_pre_start(PreStart::FreeSpace)
        .resample(&log, Instant::from_micros(2_000_000), w);
    for wb in &h.wrench[..400] {
        assert!(reference.contains(wb), "{wb:?} is not a reference sample");
    }
    // The contact (1.0–1.5 s) is still where it happened.
    let contact: Vec<usize> = (0..500).filter(|&i| h.wrench[i][2] > 3.0).collect();
    assert_eq!(contact.first(), Some(&(500 - 25 - 1)), "{contact:?}");
    // Masked (the default) keeps the old behaviour: 2 s of data = 50 valid bins.
    let m = PeakPreserving::new(25.0).resample(&log, Instant::from_micros(1_990_000), w);
    assert_eq!(m.num_valid(), 50);
}

#[test]
fn the_free_space_prefix_is_causal_and_fixed_per_episode() {
    let w = Duration::from_secs(20);
    let r = PeakPreserving::new(25.0).with_pre_start(PreStart::FreeSpace);
    let log = noisy_log(10.0, 9);
    let now = Instant::from_micros(300_000);
    let mut short = WrenchLog::default();
    for s in log.iter().filter(|s| s.t <= now) {
        short.push(*s);
    }
    assert_eq!(r.resample(&log, now, w), r.resample(&short, now, w));
    // The prefix is the same at two decisions of one episode (one virtual past, not a new
    // one per decision): the bins that both windows place before the start agree.
    let a = r.resample(&log, Instant::from_micros(1_000_000), w);
    let b = r.resample(&log, Instant::from_micros(3_000_000), w);
    assert_eq!(a.wrench[50..450], b.wrench[..400]);
    // Another episode gets another prefix.
    let c = r.resample(&noisy_log(10.0, 10), Instant::from_micros(1_000_000), w);
    assert_ne!(a.wrench[..400], c.wrench[..400]);
}

#[test]
fn clock_only_keeps_mask_and_stamps_and_zeroes_every_value() {
    let w = Duration::from_secs(20);
    let log = noisy_log(4.0, 1);
    for pre in [PreStart::Masked, PreStart::FreeSpace] {
        let inner = PeakPreserving::new(25.0).with_pre_start(pre);
        let now = Instant::from_micros(3_000_000);
        let base = inner.resample(&log, now, w);
        let c = ClockOnly::new(Box::new(inner)).resample(&log, now, w);
        assert_eq!(c.valid, base.valid);
        assert_eq!(c.t_rel, base.t_rel);
        assert!(c.wrench.iter().all(|x| *x == [0.0; 6]));
        assert!(base.wrench.iter().any(|x| x[2] > 3.0));
    }
    let r = ResamplerPlugin::build(
        &PartConfig::parse(
            "type = \"clock-only\"\ninner = { type = \"peak-preserving\", pre_start = \"free-space\" }",
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(
        r.resample(&log, Instant::from_micros(500_000), w)
            .num_valid(),
        500
    );
    let err = ResamplerPlugin::build(
        &PartConfig::parse("type = \"clock-only\"\ninner = { type = \"clock-only\" }").unwrap(),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("inner"), "{err}");
    let err = ResamplerPlugin::build(
        &PartConfig::parse("type = \"peak-preserving\"\npre_start = \"zero\"").unwrap(),
    )
    .err()
    .unwrap();
    assert!(
        err.to_string().contains("pre_start") || err.to_string().contains("masked"),
        "{err}"
    );
}
