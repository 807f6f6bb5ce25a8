//! Fig. 3's metric cannot be gamed: classes are keyed by decision family, so a constant
//! predictor and a clock-only input score at chance by construction; the interval resamples
//! episodes, not the correlated states inside them.

use hire_bench::cell::{Cell, CellResult, DecisionPrediction};
use hire_bench::report::fig3::alias_row;
use hire_bench::stats::balanced_accuracy;
use hire_core::{Frame, Instant, Resampler, Wrench, WrenchLog, WrenchSample};
use hire_isr::resample::{ClockOnly, PeakPreserving, PreStart};
use nalgebra::Vector3;
use std::time::Duration;

const FAMILY: &str = "connector.insert-vs-return-home";

fn pred(
    decision: &str,
    episode: u64,
    label: usize,
    predicted: Option<usize>,
) -> DecisionPrediction {
    DecisionPrediction {
        decision: decision.into(),
        family: FAMILY.into(),
        episode: Some(episode),
        label,
        predicted,
    }
}

/// Connector-like held-out episodes: per episode 4 `insert` states before a first attempt,
/// `failed` ones after a failed attempt (both label 0, named by situation) and 4
/// `return-home` states after the cycle (label 1), each predicted by `f(label, episode)`.
fn cell(
    seed: u64,
    episodes: u64,
    failed: usize,
    f: impl Fn(usize, u64) -> Option<usize>,
) -> CellResult {
    let mut r = CellResult::empty(&Cell::new("hire", None, "connector", seed));
    for e in 0..episodes {
        let ep = seed * 1000 + e;
        for _ in 0..4 {
            r.decisions
                .push(pred("connector.pre-insertion", ep, 0, f(0, e)));
        }
        for _ in 0..failed {
            r.decisions
                .push(pred("connector.failed-acquisition", ep, 0, f(0, e)));
        }
        for _ in 0..4 {
            r.decisions
                .push(pred("connector.cycle-complete", ep, 1, f(1, e)));
        }
    }
    r
}

#[test]
fn a_constant_predictor_scores_chance_whatever_the_situations_are_named() {
    let c = cell(0, 20, 6, |_, _| Some(0)); // always "insert"
    let row = alias_row(&[&c], "hire", "connector", false, None).unwrap();
    assert_eq!(row.balanced_accuracy, 0.5, "{row:?}");
    // Keyed by situation name (the old metric) the same predictor scored 2/3.
    type Key = (String, usize);
    let by_name: Vec<(Key, Option<Key>)> = c
        .decisions
        .iter()
        .map(|d| {
            (
                (d.decision.clone(), d.label),
                d.predicted.map(|p| (d.decision.clone(), p)),
            )
        })
        .collect();
    assert!((balanced_accuracy(&by_name).unwrap() - 2.0 / 3.0).abs() < 1e-12);
    assert_eq!((row.ci_lo, row.ci_hi), (0.5, 0.5));
    assert_eq!((row.n, row.episodes, row.seeds), (20 * 14, 20, 1));
    let fam = alias_row(&[&c], "hire", "connector", false, Some(FAMILY)).unwrap();
    assert_eq!(fam.balanced_accuracy, 0.5);
    assert_eq!(fam.decision.as_deref(), Some(FAMILY));
    // A perfect predictor is not dragged to chance.
    let p = cell(0, 20, 6, |l, _| Some(l));
    assert_eq!(
        alias_row(&[&p], "hire", "connector", false, None)
            .unwrap()
            .balanced_accuracy,
        1.0
    );
}

#[test]
fn the_interval_resamples_episodes_not_states() {
    // Half the episodes entirely right, half entirely wrong: 50 %, but the states of an episode
    // move together, so the honest interval is wide.
    let c = cell(0, 20, 0, |l, e| Some(if e % 2 == 0 { l } else { 1 - l }));
    let row = alias_row(&[&c], "hire", "connector", false, None).unwrap();
    assert!((row.balanced_accuracy - 0.5).abs() < 1e-12);
    // The same predictions with every state its own "episode".
    let mut flat = c.clone();
    for (i, d) in flat.decisions.iter_mut().enumerate() {
        d.episode = Some(i as u64);
    }
    let flat_row = alias_row(&[&flat], "hire", "connector", false, None).unwrap();
    let (w, wf) = (row.ci_hi - row.ci_lo, flat_row.ci_hi - flat_row.ci_lo);
    assert!(row.ci_lo < 0.35 && row.ci_hi > 0.65, "{row:?}");
    assert!(
        w > 2.0 * wf,
        "episode interval {w:.3} vs state interval {wf:.3}"
    );
    // Seeds are strata: three seeds' cells pool, each keeps its episodes.
    let cells: Vec<CellResult> = (0..3).map(|s| cell(s, 10, 2, |l, _| Some(l))).collect();
    let refs: Vec<&CellResult> = cells.iter().collect();
    let r3 = alias_row(&refs, "hire", "connector", false, None).unwrap();
    assert_eq!((r3.seeds, r3.episodes, r3.balanced_accuracy), (3, 30, 1.0));
}

fn sample(t_us: u64, fz: f64, k: u64) -> WrenchSample {
    // Free-space noise (±0.05 N) from a fixed hash, plus `fz`.
    let h = (k.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
    WrenchSample {
        t: Instant::from_micros(t_us),
        wrench: Wrench::new(
            Frame::Tcp,
            Vector3::new(0.1 * h, -0.1 * h, fz + 0.1 * h),
            Vector3::zeros(),
        ),
    }
}

/// An episode of `len_s` with a 5 N contact from 4 s to 5 s.
fn episode(len_s: f64, seed: u64) -> WrenchLog {
    let mut log = WrenchLog::default();
    for i in 0..(len_s * 100.0) as u64 {
        let contact = (400..500).contains(&i);
        log.push(sample(
            i * 10_000,
            if contact { 5.0 } else { 0.0 },
            i ^ (seed << 32),
        ));
    }
    log
}

/// What a clock can read off a history: the number of valid bins and the first valid bin.
fn clock(h: &hire_core::PooledHistory) -> (usize, Option<usize>) {
    (h.num_valid(), h.valid.iter().position(|v| *v))
}

/// The clock-only control on synthetic decisions whose label is exactly "has the contact
/// happened": class 0 at 2–3.5 s (before it), class 1 at 8–15 s (after it). A predictor of the
/// clock features (nearest class mean of the number of valid bins) separates them when the
/// episode start is masked and scores chance with the free-space prefix, because the features
/// are then the same for every state.
#[test]
fn the_clock_only_control_is_at_chance_by_construction_once_the_start_is_padded() {
    let w = Duration::from_secs(20);
    let states: Vec<(u64, f64, usize)> = (0..12u64)
        .flat_map(|e| {
            let t0 = 2.0 + 0.125 * e as f64;
            [(e, t0, 0usize), (e, 8.0 + 0.5 * e as f64, 1)]
        })
        .collect();
    let score = |pre: PreStart| -> f64 {
        let r = ClockOnly::new(Box::new(PeakPreserving::new(25.0).with_pre_start(pre)));
        let feats: Vec<((usize, Option<usize>), usize)> = states
            .iter()
            .map(|&(e, t, l)| {
                let h = r.resample(&episode(16.0, e), Instant::from_micros((t * 1e6) as u64), w);
                assert!(h.wrench.iter().all(|x| *x == [0.0; 6]), "values zeroed");
                (clock(&h), l)
            })
            .collect();
        let mean = |l: usize| {
            let v: Vec<f64> = feats
                .iter()
                .filter(|f| f.1 == l)
                .map(|f| f.0 .0 as f64)
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        let (m0, m1) = (mean(0), mean(1));
        let pairs: Vec<(usize, Option<usize>)> = feats
            .iter()
            .map(|((n, _), l)| {
                let x = *n as f64;
                // ties go to class 0: a constant prediction
                (*l, Some(usize::from((x - m1).abs() < (x - m0).abs())))
            })
            .collect();
        if pre == PreStart::FreeSpace {
            assert!(
                feats.iter().all(|f| f.0 == (500, Some(0))),
                "the clock is gone"
            );
        }
        balanced_accuracy(&pairs).unwrap()
    };
    assert_eq!(score(PreStart::Masked), 1.0, "the masked start is a clock");
    assert_eq!(score(PreStart::FreeSpace), 0.5);
}
