//! Small statistics the report needs: Wilson score intervals, balanced accuracy (with a
//! bootstrap interval over clusters such as episodes), means and percentiles.
//!
//! ```
//! use hire_bench::stats::wilson;
//! let ci = wilson(81, 263, 1.959963984540054).unwrap();
//! assert!((ci.lo - 0.2553).abs() < 5e-4 && (ci.hi - 0.3662).abs() < 5e-4);
//! ```

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The two-sided 95 % normal quantile.
pub const Z95: f64 = 1.959_963_984_540_054;

/// A proportion `k/n` with its Wilson score interval (fractions in [0, 1]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Proportion {
    /// Successes.
    pub k: u64,
    /// Trials.
    pub n: u64,
    /// `k / n`.
    pub p: f64,
    /// Lower end of the interval.
    pub lo: f64,
    /// Upper end of the interval.
    pub hi: f64,
}

/// Wilson score interval for `k` successes in `n` trials at normal quantile `z`
/// (Wilson 1927; no continuity correction). `None` when `n == 0` or `k > n`.
pub fn wilson(k: u64, n: u64, z: f64) -> Option<Proportion> {
    if n == 0 || k > n || !z.is_finite() || z < 0.0 {
        return None;
    }
    let nf = n as f64;
    let p = k as f64 / nf;
    let z2 = z * z;
    let denom = 1.0 + z2 / nf;
    let centre = (p + z2 / (2.0 * nf)) / denom;
    let half = z / denom * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt();
    // Clamp rounding at the ends (k = 0 gives lo = 0 exactly in exact arithmetic).
    let lo = if k == 0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if k == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    Some(Proportion { k, n, p, lo, hi })
}

/// Balanced accuracy: the mean over true classes of the per-class recall. `pairs` are
/// `(true class, predicted class)`, a `None` prediction (undecodable) counts as wrong.
/// `None` when there are no pairs.
pub fn balanced_accuracy<C: Ord + Clone>(pairs: &[(C, Option<C>)]) -> Option<f64> {
    let mut per: BTreeMap<C, (u64, u64)> = BTreeMap::new();
    for (truth, pred) in pairs {
        let e = per.entry(truth.clone()).or_insert((0, 0));
        e.1 += 1;
        if pred.as_ref() == Some(truth) {
            e.0 += 1;
        }
    }
    if per.is_empty() {
        return None;
    }
    let sum: f64 = per.values().map(|(k, n)| *k as f64 / *n as f64).sum();
    Some(sum / per.len() as f64)
}

/// `(true class, predicted class)` pairs of one cluster (see [`balanced_accuracy`]).
pub type Pairs<C> = Vec<(C, Option<C>)>;

/// A percentile bootstrap interval of [`balanced_accuracy`] that resamples whole **clusters**
/// (e.g. the held-out episodes a model was scored on), not the pairs inside them: the states of
/// one episode are correlated, so resampling states would give intervals that are too narrow.
///
/// `clusters` are `(stratum, pairs)`: each replicate draws, within every stratum (e.g. a
/// training seed), as many clusters as the stratum has, with replacement, and computes the
/// balanced accuracy of their pooled pairs. Returns `(lo, hi)`, the `(1 − level)/2` and
/// `(1 + level)/2` quantiles over `reps` replicates, seeded by `seed` (the same inputs always
/// give the same interval); `None` without pairs.
///
/// ```
/// use hire_bench::stats::bootstrap_balanced_accuracy;
/// // Ten episodes, each with two states of each class; a constant predictor.
/// let ep: Vec<(u64, Vec<(u8, Option<u8>)>)> =
///     (0..10).map(|_| (0, vec![(0, Some(0)), (0, Some(0)), (1, Some(0)), (1, Some(0))])).collect();
/// let (lo, hi) = bootstrap_balanced_accuracy(&ep, 0.95, 500, 1).unwrap();
/// assert_eq!((lo, hi), (0.5, 0.5));
/// ```
pub fn bootstrap_balanced_accuracy<S: Ord + Clone, C: Ord + Clone>(
    clusters: &[(S, Pairs<C>)],
    level: f64,
    reps: usize,
    seed: u64,
) -> Option<(f64, f64)> {
    use rand::{Rng, SeedableRng};
    let all: Vec<(C, Option<C>)> = clusters.iter().flat_map(|(_, p)| p.clone()).collect();
    balanced_accuracy(&all)?;
    let mut strata: BTreeMap<S, Vec<usize>> = BTreeMap::new();
    for (i, (s, _)) in clusters.iter().enumerate() {
        strata.entry(s.clone()).or_default().push(i);
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut values = Vec::with_capacity(reps);
    let mut pairs = Vec::new();
    for _ in 0..reps.max(1) {
        pairs.clear();
        for members in strata.values() {
            for _ in 0..members.len() {
                let c = members[rng.random_range(0..members.len())];
                pairs.extend(clusters[c].1.iter().cloned());
            }
        }
        if let Some(b) = balanced_accuracy(&pairs) {
            values.push(b);
        }
    }
    let lo = quantile(&values, (1.0 - level) / 2.0)?;
    let hi = quantile(&values, (1.0 + level) / 2.0)?;
    Some((lo, hi))
}

/// Arithmetic mean of the finite values; `None` when there are none.
pub fn mean(xs: &[f64]) -> Option<f64> {
    let v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        None
    } else {
        Some(v.iter().sum::<f64>() / v.len() as f64)
    }
}

/// Sample standard deviation of the finite values; `None` for fewer than two.
pub fn std_dev(xs: &[f64]) -> Option<f64> {
    let v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < 2 {
        return None;
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    Some((v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt())
}

/// The `q`-quantile (0..=1) of the finite values, linear interpolation between order
/// statistics (NumPy's default). `None` when there are none.
pub fn quantile(xs: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() || !(0.0..=1.0).contains(&q) {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let pos = q * (v.len() - 1) as f64;
    let i = pos.floor() as usize;
    let j = pos.ceil() as usize;
    Some(v[i] + (v[j] - v[i]) * (pos - i as f64))
}
