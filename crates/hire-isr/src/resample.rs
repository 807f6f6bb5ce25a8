//! Resamplers: the 100 Hz wrench stream → fixed-rate bins ending at the decision time.
//!
//! | name | per bin keeps |
//! |---|---|
//! | `peak-preserving` | the whole 6-axis sample with the largest translational-force norm (HIRE) |
//! | `mean` | the mean of the samples (time = mean sample time) |
//! | `decimate` | the newest sample |
//! | `shuffled` | an inner resampler's bins, wrench values permuted among the valid bins (ablation) |
//!
//! Bin `i` of `n = round(window · rate)` covers `(now − (n − i)/rate, now − (n − 1 − i)/rate]`
//! (oldest first); a bin with no sample is invalid (zero wrench, `t_rel` at the bin's end).
//! Only samples with `t ≤ now` are read (causal).
//!
//! ```
//! use hire_core::{Frame, Instant, Resampler, Wrench, WrenchLog, WrenchSample};
//! use hire_isr::resample::PeakPreserving;
//! use nalgebra::Vector3;
//! use std::time::Duration;
//! let mut log = WrenchLog::default();
//! for i in 0..100u64 {
//!     let f = if i == 42 { 5.0 } else { 0.1 };
//!     log.push(WrenchSample { t: Instant::from_micros(i * 10_000), wrench: Wrench::new(Frame::Tcp, Vector3::new(0.0, 0.0, f), Vector3::zeros()) });
//! }
//! let h = PeakPreserving::new(25.0).resample(&log, Instant::from_micros(990_000), Duration::from_secs(1));
//! assert_eq!(h.len(), 25);
//! assert!(h.wrench.iter().any(|w| w[2] == 5.0)); // the 10 ms spike survives 4:1 pooling
//! ```

use hire_core::config::PartConfig;
use hire_core::{Instant, PooledHistory, Resampler, WrenchLog, WrenchSample};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// How samples in one bin are reduced to one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reduce {
    Peak,
    Mean,
    Newest,
}

/// Parameters of the fixed-rate resamplers (TOML: `type = "peak-preserving"`, `rate_hz = 25`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateParams {
    /// Output bin rate (Hz), 25 by default.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
}

fn default_rate() -> f64 {
    25.0
}

impl Default for RateParams {
    fn default() -> Self {
        RateParams {
            rate_hz: default_rate(),
        }
    }
}

/// Number of bins of `window` at `rate_hz` (at least 1).
pub fn num_bins(window: Duration, rate_hz: f64) -> usize {
    ((window.as_secs_f64() * rate_hz).round() as usize).max(1)
}

fn pool(
    log: &WrenchLog,
    now: Instant,
    window: Duration,
    rate_hz: f64,
    how: Reduce,
) -> PooledHistory {
    let n = num_bins(window, rate_hz);
    let mut h = PooledHistory::empty(n, rate_hz);
    let bin_us = 1e6 / rate_hz;
    let now_us = now.as_micros() as f64;
    // Collect the window once; assign each sample to its bin by its time before `now`.
    let span = Duration::from_micros((n as f64 * bin_us).round() as u64);
    let mut groups: Vec<Vec<&WrenchSample>> = vec![Vec::new(); n];
    for s in log.window(now, span) {
        let back = now_us - s.t.as_micros() as f64; // ≥ 0
                                                    // bin n-1 covers back ∈ [0, bin); bin n-1-j covers [j·bin, (j+1)·bin)
        let j = (back / bin_us).floor() as usize;
        if j < n {
            groups[n - 1 - j].push(s);
        }
    }
    for (i, g) in groups.iter().enumerate() {
        if g.is_empty() {
            continue;
        }
        let (w, t) = match how {
            Reduce::Peak => {
                let best = g
                    .iter()
                    .copied()
                    .max_by(|a, b| a.wrench.force_norm().total_cmp(&b.wrench.force_norm()));
                let Some(s) = best else { continue };
                (to_array(s), s.t.as_micros() as f64)
            }
            Reduce::Newest => {
                let Some(s) = g.last() else { continue };
                (to_array(s), s.t.as_micros() as f64)
            }
            Reduce::Mean => {
                let mut acc = [0.0; 6];
                let mut t = 0.0;
                for s in g {
                    let a = to_array(s);
                    for k in 0..6 {
                        acc[k] += a[k];
                    }
                    t += s.t.as_micros() as f64;
                }
                let c = g.len() as f64;
                acc.iter_mut().for_each(|x| *x /= c);
                (acc, t / c)
            }
        };
        if w.iter().all(|x| x.is_finite()) {
            h.wrench[i] = w;
            h.t_rel[i] = (t - now_us) * 1e-6;
            h.valid[i] = true;
        }
    }
    h
}

fn to_array(s: &WrenchSample) -> [f64; 6] {
    let v = s.wrench.as_vector();
    [v[0], v[1], v[2], v[3], v[4], v[5]]
}

macro_rules! fixed_rate_resampler {
    ($(#[$m:meta])* $name:ident, $how:expr) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $name {
            rate_hz: f64,
        }

        impl $name {
            /// A resampler to `rate_hz` bins (Hz, positive).
            pub fn new(rate_hz: f64) -> Self {
                $name { rate_hz }
            }

            /// From a part config (`rate_hz`, default 25 Hz).
            pub fn from_part(part: &PartConfig) -> hire_core::Result<Self> {
                let p: RateParams = part.params()?;
                if !(p.rate_hz.is_finite() && p.rate_hz > 0.0 && p.rate_hz <= 1000.0) {
                    return Err(part.error(format!(
                        "rate_hz = {}: must be a positive number of Hz, at most 1000",
                        p.rate_hz
                    )));
                }
                Ok($name::new(p.rate_hz))
            }
        }

        impl Resampler for $name {
            fn resample(&self, log: &WrenchLog, now: Instant, window: Duration) -> PooledHistory {
                pool(log, now, window, self.rate_hz, $how)
            }
            fn rate_hz(&self) -> f64 {
                self.rate_hz
            }
        }
    };
}

fixed_rate_resampler!(
    /// HIRE's peak-preserving pooling: per bin the whole 6-axis sample with the largest
    /// translational-force norm `‖(fx, fy, fz)‖` (N), so short transients survive.
    PeakPreserving,
    Reduce::Peak
);
fixed_rate_resampler!(
    /// Mean pooling: per bin the mean wrench of its samples (averages transients away).
    MeanPool,
    Reduce::Mean
);
fixed_rate_resampler!(
    /// Decimation: per bin the newest sample.
    Decimate,
    Reduce::Newest
);

/// Parameters of the `shuffled` ablation: the inner resampler and the seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShuffledParams {
    /// The resampler whose bins are shuffled (a part table, `peak-preserving` by default).
    #[serde(default)]
    pub inner: Option<toml::Table>,
    /// Permutation seed.
    #[serde(default)]
    pub seed: u64,
}

/// Ablation: the inner resampler's history with the wrench values permuted among the valid
/// bins (the `t_rel` stamps and the mask stay in place), destroying temporal order while
/// keeping the set of wrench values.
///
/// The permutation is a function of `(seed, now, the pooled values)` only: the same seed
/// gives the same permutation for the same history, and different histories and decisions
/// get different permutations (a permutation shared by all histories, e.g. one per decision
/// time, can be learned and undone by the network).
pub struct Shuffled {
    inner: Box<dyn Resampler>,
    seed: u64,
}

impl Shuffled {
    /// Shuffle the output of `inner` with `seed`.
    pub fn new(inner: Box<dyn Resampler>, seed: u64) -> Self {
        Shuffled { inner, seed }
    }

    /// From a part config (`inner` part table, `seed`).
    pub fn from_part(part: &PartConfig) -> hire_core::Result<Self> {
        let p: ShuffledParams = part.params()?;
        let inner = match p.inner {
            Some(t) => {
                let v = toml::Value::Table(t);
                let site = hire_core::config::ConfigSite::new(
                    part.site.file.clone(),
                    if part.site.key.is_empty() {
                        "inner".to_string()
                    } else {
                        format!("{}.inner", part.site.key)
                    },
                );
                let file = part.site.file.clone();
                let inner = PartConfig::from_value(&v, site, &move |_| file.clone())?;
                if inner.type_name == "shuffled" {
                    return Err(part.error("`inner` must not itself be `shuffled`"));
                }
                hire_core::registry::ResamplerPlugin::build(&inner)?
            }
            None => Box::new(PeakPreserving::new(default_rate())) as Box<dyn Resampler>,
        };
        Ok(Shuffled::new(inner, p.seed))
    }

    /// The permutation applied to the `n_valid` valid bins of a history whose content hash
    /// is `content` at decision time `now`.
    pub fn permutation(&self, now: Instant, content: u64, n_valid: usize) -> Vec<usize> {
        let mix = self
            .seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(now.as_micros().wrapping_mul(0xD1B5_4A32_D192_ED03))
            .wrapping_add(n_valid as u64)
            ^ content;
        let mut rng = ChaCha8Rng::seed_from_u64(mix);
        let mut p: Vec<usize> = (0..n_valid).collect();
        p.shuffle(&mut rng);
        p
    }
}

impl Resampler for Shuffled {
    fn resample(&self, log: &WrenchLog, now: Instant, window: Duration) -> PooledHistory {
        let mut h = self.inner.resample(log, now, window);
        let idx: Vec<usize> = (0..h.len()).filter(|&i| h.valid[i]).collect();
        let vals: Vec<[f64; 6]> = idx.iter().map(|&i| h.wrench[i]).collect();
        let bytes: Vec<u8> = vals
            .iter()
            .flatten()
            .flat_map(|x| x.to_bits().to_le_bytes())
            .collect();
        let perm = self.permutation(now, crate::nn::fnv1a(&bytes), idx.len());
        for (k, &i) in idx.iter().enumerate() {
            h.wrench[i] = vals[perm[k]];
        }
        h
    }
    fn rate_hz(&self) -> f64 {
        self.inner.rate_hz()
    }
}

hire_core::register_resampler!(
    "peak-preserving",
    "per bin, the whole 6-axis sample with the largest force norm (HIRE, 100 -> 25 Hz)",
    |part| Ok(Box::new(PeakPreserving::from_part(part)?))
);
hire_core::register_resampler!("mean", "per bin, the mean wrench", |part| Ok(Box::new(
    MeanPool::from_part(part)?
)));
hire_core::register_resampler!("decimate", "per bin, the newest sample", |part| Ok(
    Box::new(Decimate::from_part(part)?)
));
hire_core::register_resampler!(
    "shuffled",
    "ablation: an inner resampler's valid bins permuted (seeded), order destroyed",
    |part| Ok(Box::new(Shuffled::from_part(part)?))
);
