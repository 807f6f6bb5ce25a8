//! Resamplers: the 100 Hz wrench stream → fixed-rate bins ending at the decision time.
//!
//! | name | per bin keeps |
//! |---|---|
//! | `peak-preserving` | the whole 6-axis sample with the largest translational-force norm (HIRE) |
//! | `mean` | the mean of the samples (time = mean sample time) |
//! | `decimate` | the newest sample |
//! | `shuffled` | an inner resampler's bins, wrench values permuted among the valid bins (ablation) |
//! | `clock-only` | an inner resampler's mask and `t_rel` stamps, every wrench value zeroed (Fig. 3 control) |
//!
//! Bin `i` of `n = round(window · rate)` covers `(now − (n − i)/rate, now − (n − 1 − i)/rate]`
//! (oldest first); a bin with no sample is invalid (zero wrench, `t_rel` at the bin's end).
//! Only samples with `t ≤ now` are read (causal).
//!
//! **Before the episode start** ([`PreStart`], `pre_start`): with `masked` the bins older than
//! the log's first sample are invalid, so the number of valid bins tells how long the episode
//! has run (a clock). With `free-space` (HIRE's configuration) the log is extended backwards
//! as if the robot had rested in free space before the episode: the bins before the first
//! sample are filled from 100 Hz-spaced virtual samples, each a copy of one of the log's own
//! first free-space samples (‖F‖ < [`FREE_SPACE_MAX_FORCE_N`] within [`FREE_SPACE_REFERENCE_S`]
//! of the first sample), chosen by a hash of its position; the window is then always full and
//! neither the mask nor the stamps carry the elapsed time.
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

/// What the bins before the episode start (older than the log's first sample) hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PreStart {
    /// Invalid: zero wrench, masked (the default; the mask then reveals the elapsed time).
    #[default]
    Masked,
    /// Valid free-space samples: copies of the log's first free-space samples, as if the robot
    /// had rested in free space before the episode (no clock in the mask or the stamps).
    FreeSpace,
}

/// Largest force norm (N) of a sample used as a free-space reference for [`PreStart::FreeSpace`]
/// (the contact arbiter's release threshold).
pub const FREE_SPACE_MAX_FORCE_N: f64 = 0.8;

/// Span (s) after the log's first sample from which the free-space reference samples are taken.
pub const FREE_SPACE_REFERENCE_S: f64 = 0.5;

/// Parameters of the fixed-rate resamplers (TOML: `type = "peak-preserving"`, `rate_hz = 25`,
/// `pre_start = "free-space"`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateParams {
    /// Output bin rate (Hz), 25 by default.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// The bins before the episode start: `masked` (default) or `free-space`.
    #[serde(default)]
    pub pre_start: PreStart,
}

fn default_rate() -> f64 {
    25.0
}

impl Default for RateParams {
    fn default() -> Self {
        RateParams {
            rate_hz: default_rate(),
            pre_start: PreStart::Masked,
        }
    }
}

/// Number of bins of `window` at `rate_hz` (at least 1).
pub fn num_bins(window: Duration, rate_hz: f64) -> usize {
    ((window.as_secs_f64() * rate_hz).round() as usize).max(1)
}

/// One sample in pooling: time (µs since the episode start; negative before it) and values.
#[derive(Clone, Copy)]
struct Pt {
    t_us: f64,
    w: [f64; 6],
    /// ‖(fx, fy, fz)‖ (N), as `Wrench::force_norm` computes it.
    norm: f64,
}

impl Pt {
    fn of(s: &WrenchSample) -> Pt {
        Pt {
            t_us: s.t.as_micros() as f64,
            w: to_array(s),
            norm: s.wrench.force_norm(),
        }
    }
    fn force_norm(&self) -> f64 {
        self.norm
    }
}

/// The virtual free-space samples before the log's first sample that fall in
/// `(now − span, first)`, oldest first (see [`PreStart::FreeSpace`]). Empty when the log has no
/// free-space sample near its start or `now` precedes the first sample.
fn free_space_prefix(log: &WrenchLog, now: Instant, span: Duration) -> Vec<Pt> {
    let Some(first) = log.iter().next().copied() else {
        return Vec::new();
    };
    if now < first.t {
        return Vec::new();
    }
    let ref_end = first.t.as_micros() + (FREE_SPACE_REFERENCE_S * 1e6) as u64;
    let head: Vec<Pt> = log
        .iter()
        .take_while(|s| s.t.as_micros() <= ref_end && s.t <= now)
        .map(Pt::of)
        .collect();
    let reference: Vec<&Pt> = head
        .iter()
        .filter(|p| p.force_norm() < FREE_SPACE_MAX_FORCE_N && p.w.iter().all(|x| x.is_finite()))
        .collect();
    if reference.is_empty() {
        return Vec::new();
    }
    // The log's own sample period (100 Hz for the F/T stream).
    let period_us = match (head.first(), head.last()) {
        (Some(a), Some(b)) if head.len() >= 2 && b.t_us > a.t_us => {
            ((b.t_us - a.t_us) / (head.len() - 1) as f64).max(1.0)
        }
        _ => 10_000.0,
    };
    let first_us = first.t.as_micros() as f64;
    let lo = now.as_micros() as f64 - span.as_micros() as f64;
    // One fixed virtual past per episode: the choice depends on the first sample and k only.
    let seed = to_array(&first)
        .iter()
        .fold(first.t.as_micros(), |a, x| a.rotate_left(7) ^ x.to_bits());
    let mut out = Vec::new();
    let mut k = 1u64;
    loop {
        let t_us = first_us - k as f64 * period_us;
        if t_us <= lo {
            break;
        }
        let pick = reference[(splitmix64(seed ^ k) % reference.len() as u64) as usize];
        out.push(Pt { t_us, ..*pick });
        k += 1;
    }
    out.reverse();
    out
}

/// SplitMix64: a fixed, well-mixed hash of `x`.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn pool(
    log: &WrenchLog,
    now: Instant,
    window: Duration,
    rate_hz: f64,
    how: Reduce,
    pre_start: PreStart,
) -> PooledHistory {
    let n = num_bins(window, rate_hz);
    let mut h = PooledHistory::empty(n, rate_hz);
    let bin_us = 1e6 / rate_hz;
    let now_us = now.as_micros() as f64;
    // Collect the window once; assign each sample to its bin by its time before `now`.
    let span = Duration::from_micros((n as f64 * bin_us).round() as u64);
    let prefix = match pre_start {
        PreStart::Masked => Vec::new(),
        PreStart::FreeSpace => free_space_prefix(log, now, span),
    };
    let mut groups: Vec<Vec<Pt>> = vec![Vec::new(); n];
    // Oldest first within each bin: the virtual prefix, then the log.
    for p in prefix.into_iter().chain(log.window(now, span).map(Pt::of)) {
        let back = now_us - p.t_us; // ≥ 0
                                    // bin n-1 covers back ∈ [0, bin); bin n-1-j covers [j·bin, (j+1)·bin)
        let j = (back / bin_us).floor() as usize;
        if j < n {
            groups[n - 1 - j].push(p);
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
                    .max_by(|a, b| a.force_norm().total_cmp(&b.force_norm()));
                let Some(p) = best else { continue };
                (p.w, p.t_us)
            }
            Reduce::Newest => {
                let Some(p) = g.last() else { continue };
                (p.w, p.t_us)
            }
            Reduce::Mean => {
                let mut acc = [0.0; 6];
                let mut t = 0.0;
                for p in g {
                    acc.iter_mut().zip(&p.w).for_each(|(a, x)| *a += x);
                    t += p.t_us;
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
            pre_start: PreStart,
        }

        impl $name {
            /// A resampler to `rate_hz` bins (Hz, positive), masking the bins before the
            /// episode start.
            pub fn new(rate_hz: f64) -> Self {
                $name { rate_hz, pre_start: PreStart::Masked }
            }

            /// The same with `pre_start` for the bins before the episode start.
            pub fn with_pre_start(mut self, pre_start: PreStart) -> Self {
                self.pre_start = pre_start;
                self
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
                Ok($name::new(p.rate_hz).with_pre_start(p.pre_start))
            }
        }

        impl Resampler for $name {
            fn resample(&self, log: &WrenchLog, now: Instant, window: Duration) -> PooledHistory {
                pool(log, now, window, self.rate_hz, $how, self.pre_start)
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
        Ok(Shuffled::new(build_inner(part, p.inner)?, p.seed))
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

/// Build the `inner` part table of a wrapping resampler (`shuffled`, `clock-only`);
/// `peak-preserving` at 25 Hz with the start masked when absent.
fn build_inner(
    part: &PartConfig,
    inner: Option<toml::Table>,
) -> hire_core::Result<Box<dyn Resampler>> {
    let Some(t) = inner else {
        return Ok(Box::new(PeakPreserving::new(default_rate())));
    };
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
    if inner.type_name == "shuffled" || inner.type_name == "clock-only" {
        return Err(part.error(format!(
            "`inner` must be a plain resampler (e.g. `peak-preserving`), not `{}`",
            inner.type_name
        )));
    }
    hire_core::registry::ResamplerPlugin::build(&inner)
}

/// Parameters of the `clock-only` control: the inner resampler.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClockOnlyParams {
    /// The resampler whose mask and stamps are kept (a part table, `peak-preserving` by default).
    #[serde(default)]
    pub inner: Option<toml::Table>,
}

/// Fig. 3's clock-only control: the inner resampler's validity mask and `t_rel` stamps with
/// every wrench value set to zero. A model trained on it can only read what the mask and the
/// stamps say (how long the episode has run, where samples were kept), so it must score at
/// chance on the aliased decisions if the history carries no clock.
pub struct ClockOnly {
    inner: Box<dyn Resampler>,
}

impl ClockOnly {
    /// Zero the wrench values of `inner`'s output.
    pub fn new(inner: Box<dyn Resampler>) -> Self {
        ClockOnly { inner }
    }

    /// From a part config (`inner` part table).
    pub fn from_part(part: &PartConfig) -> hire_core::Result<Self> {
        let p: ClockOnlyParams = part.params()?;
        Ok(ClockOnly::new(build_inner(part, p.inner)?))
    }
}

impl Resampler for ClockOnly {
    fn resample(&self, log: &WrenchLog, now: Instant, window: Duration) -> PooledHistory {
        let mut h = self.inner.resample(log, now, window);
        h.wrench.iter_mut().for_each(|w| *w = [0.0; 6]);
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
hire_core::register_resampler!(
    "clock-only",
    "Fig. 3 control: an inner resampler's mask and time stamps, wrench values zeroed",
    |part| Ok(Box::new(ClockOnly::from_part(part)?))
);
