//! Resamplers: peaks and whole samples survive pooling, causality, masks, the shuffled ablation.

use hire_core::config::PartConfig;
use hire_core::registry::ResamplerPlugin;
use hire_core::{Frame, Instant, Resampler, Wrench, WrenchLog, WrenchSample};
use hire_isr::resample::{Decimate, MeanPool, PeakPreserving, Shuffled};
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
    for name in ["peak-preserving", "mean", "decimate", "shuffled"] {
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
