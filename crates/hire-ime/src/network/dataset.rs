//! IME training samples from demonstrations.
//!
//! Each executor sample of an episode becomes: the wrist image (`[C, S, S]`), the window of
//! the last `history_steps` ticks of `H^E` ending at the sample (left-padded with zeros at the
//! interval start, exactly as [`super::ImeExecutor::begin`] pre-rolls the GRU), the CCE of its
//! interval, and normalized targets from [`super::targets::extract_target`].

use super::config::ImeNetConfig;
use super::features::{history_window, image_chw, phys_features};
use super::loss::ImeTargetTensors;
use super::model::PHYS_FEATURES;
use super::targets::{extract_target, rho_origin, ImeTarget};
use super::NetError;
use candle_core::{Device, Tensor};
use hire_core::dataset::{ContactInterval, Episode};
use hire_core::InteractionManifold;

/// Builds the manifold of a demonstrated contact interval (from privileged parameters or a fit).
pub type IntervalManifold<'a> =
    dyn Fn(&ContactInterval) -> hire_core::Result<Box<dyn InteractionManifold>> + 'a;

/// Gives the CCE latched for interval `i` of an episode (from a trained reasoner, or zeros).
pub type IntervalCce<'a> = dyn Fn(&Episode, usize) -> Vec<f32> + 'a;

/// Gives the CCEs interval `i` of an episode may be latched with (at least one): the
/// reasoner's output under the demonstrated timing and under perturbed ones (see
/// [`ImeDataset::add_episode_with_cce_variants`]).
pub type IntervalCceVariants<'a> = dyn Fn(&Episode, usize) -> Vec<Vec<f32>> + 'a;

/// One prepared sample (normalized, f32).
#[derive(Debug, Clone, PartialEq)]
pub struct ImeSample {
    /// `C·S·S` image values.
    pub image: Vec<f32>,
    /// `T·12` history values, oldest first.
    pub history: Vec<f32>,
    /// CCE values.
    pub cce: Vec<f32>,
    /// `[ρ, δ⊥..., W (6), S (6)]` normalized targets, then the release label (0/1) with the
    /// release head.
    pub target: Vec<f32>,
    /// Sampling weight in training (finite, ≥ 0; 1 = ordinary): see
    /// [`ImeDataset::with_transition_boost`].
    pub weight: f32,
}

/// A tick is a *transition* tick when its target wrench differs from the interval's median by
/// more than this (N, any force axis), or its selection from the interval's most common one.
pub const TRANSITION_W_TOL_N: f64 = 0.5;

/// A set of prepared samples for one network config.
#[derive(Debug, Clone)]
pub struct ImeDataset {
    cfg: ImeNetConfig,
    samples: Vec<ImeSample>,
    transition_boost: f32,
}

/// Which of an interval's targets are transition ticks (see [`TRANSITION_W_TOL_N`]).
pub fn transition_ticks(targets: &[ImeTarget]) -> Vec<bool> {
    if targets.is_empty() {
        return Vec::new();
    }
    let median = |i: usize| {
        let mut v: Vec<f64> = targets.iter().map(|t| t.w_ref[i]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let w_med: Vec<f64> = (0..3).map(median).collect();
    let mut counts: std::collections::BTreeMap<[bool; 6], usize> = Default::default();
    for t in targets {
        *counts.entry(t.s).or_default() += 1;
    }
    let s_mode = counts
        .into_iter()
        .max_by_key(|(_, n)| *n)
        .map(|(s, _)| s)
        .unwrap_or_default();
    targets
        .iter()
        .map(|t| {
            t.s != s_mode || (0..3).any(|i| (t.w_ref[i] - w_med[i]).abs() > TRANSITION_W_TOL_N)
        })
        .collect()
}

/// Release labels of an interval's ticks at times `t` (s): 1 in the last `window_s` before the
/// interval's `end` when the interval was released before its episode ended (`released`), 0
/// otherwise. An interval still open when the episode stopped was never released, so none of
/// its ticks is a release tick.
pub fn release_labels(t: &[f64], end_s: f64, window_s: f64, released: bool) -> Vec<bool> {
    t.iter()
        .map(|ti| released && *ti >= end_s - window_s)
        .collect()
}

/// The first tick of the run of transition ticks that ends an interval, if its last tick is
/// a transition tick (an interval that ends in an unload).
pub fn final_transition_start(transition: &[bool]) -> Option<usize> {
    if !*transition.last()? {
        return None;
    }
    let steady = transition.iter().rposition(|t| !t);
    Some(steady.map_or(0, |k| k + 1))
}

/// Normalize a physical target into the network's output layout, without the release label
/// (which is not part of the command; [`ImeDataset`] appends it with the release head).
pub fn normalize_target(cfg: &ImeNetConfig, t: &ImeTarget) -> Vec<f32> {
    let mut v = Vec::with_capacity(cfg.output_dim());
    v.push((t.rho_rel / cfg.rho_scale) as f32);
    for i in 0..cfg.transverse_dim {
        v.push((t.delta_perp.get(i).copied().unwrap_or(0.0) / cfg.delta_perp_scale) as f32);
    }
    for i in 0..6 {
        let s = if i < 3 {
            cfg.force_scale
        } else {
            cfg.moment_scale
        };
        v.push((t.w_ref[i] / s) as f32);
    }
    v.extend(t.s.iter().map(|b| if *b { 1.0f32 } else { 0.0 }));
    v
}

/// A sample's full target: the normalized command target, then the release label with the
/// release head.
fn sample_target(cfg: &ImeNetConfig, t: &ImeTarget, release: bool) -> Vec<f32> {
    let mut v = normalize_target(cfg, t);
    if cfg.release_head {
        v.push(if release { 1.0 } else { 0.0 });
    }
    v
}

impl ImeDataset {
    /// An empty dataset.
    pub fn new(cfg: ImeNetConfig) -> Self {
        ImeDataset {
            cfg,
            samples: Vec::new(),
            transition_boost: 0.0,
        }
    }

    /// Samples added from now on weigh `1 + boost` in training where they are transition ticks
    /// ([`TRANSITION_W_TOL_N`]) and 1 elsewhere; `boost` ≤ 0 or non-finite: all weigh 1.
    ///
    /// Why: the phase changes inside an interval are a small share of its ticks. On the latch
    /// the end-stop, unload and lift are ≈ 0.6 s of ≈ 4 s, and an IME trained on uniform draws
    /// keeps pressing and turning there (it predicted 2.4 N where the unloading expert asked
    /// for 0.5 N).
    pub fn with_transition_boost(mut self, boost: f64) -> Self {
        self.transition_boost = if boost.is_finite() && boost > 0.0 {
            boost as f32
        } else {
            0.0
        };
        self
    }

    /// Whether every sample weighs the same (training then draws uniformly).
    pub fn uniform(&self) -> bool {
        self.samples
            .first()
            .is_none_or(|f| self.samples.iter().all(|s| s.weight == f.weight))
    }

    /// Add every executor sample of `episodes`.
    pub fn from_episodes(
        cfg: &ImeNetConfig,
        episodes: &[Episode],
        manifold_for: &IntervalManifold<'_>,
        cce_for: &IntervalCce<'_>,
    ) -> Result<Self, NetError> {
        let mut ds = ImeDataset::new(cfg.clone());
        for ep in episodes {
            ds.add_episode(ep, manifold_for, cce_for)?;
        }
        Ok(ds)
    }

    /// Add the executor samples of one episode.
    pub fn add_episode(
        &mut self,
        ep: &Episode,
        manifold_for: &IntervalManifold<'_>,
        cce_for: &IntervalCce<'_>,
    ) -> Result<(), NetError> {
        self.add_episode_with_cce_variants(ep, manifold_for, &|e, j| vec![cce_for(e, j)], 0)
    }

    /// Add the executor samples of one episode, each with one of its interval's CCE variants,
    /// drawn in sample order from a generator seeded by `seed`, the episode's sizes and the
    /// interval index (no sample is duplicated; the same inputs give the same draws).
    ///
    /// Why: the CCE a runtime latches is the reasoner's output at the last decision before
    /// onset, and it moves with everything the reasoner sees then, the length of the valid
    /// history included. A policy reaches contact later than the expert did, so an IME trained
    /// on the demonstrated timing alone meets CCEs it never saw; on the latch a 1 s later onset
    /// halved the predicted normal force (2.9 → 1.7 N, `examples/ime_offline`). Variants under
    /// other timings teach it to read the CCE as context, not as a key.
    pub fn add_episode_with_cce_variants(
        &mut self,
        ep: &Episode,
        manifold_for: &IntervalManifold<'_>,
        cce_for: &IntervalCceVariants<'_>,
        seed: u64,
    ) -> Result<(), NetError> {
        use rand::{Rng, SeedableRng};
        let cfg = &self.cfg;
        let t_len = cfg.history_steps;
        for (j, interval) in ep.intervals.iter().enumerate() {
            let manifold = manifold_for(interval)?;
            if manifold.transverse_dim() != cfg.transverse_dim {
                return Err(NetError::Config(format!(
                    "manifold `{}` has transverse dimension {}, the network config says {}: \
                     set `transverse_dim = {}`",
                    manifold.name(),
                    manifold.transverse_dim(),
                    cfg.transverse_dim,
                    manifold.transverse_dim()
                )));
            }
            let entry = interval.entry.tcp_pose;
            let rho_entry = manifold.chart(&entry).0;
            let mut variants = cce_for(ep, j);
            if variants.is_empty() {
                variants.push(Vec::new());
            }
            for c in &mut variants {
                c.resize(cfg.cce_dim, 0.0);
            }
            let salt = ep
                .reasoner
                .first()
                .map(|s| s.obs.t.as_micros())
                .unwrap_or(0)
                ^ (ep.executor.len() as u64).rotate_left(17)
                ^ (j as u64).rotate_left(40);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ salt);
            let feats: Vec<([f32; PHYS_FEATURES], usize)> = ep
                .executor
                .iter()
                .enumerate()
                .filter(|(_, s)| s.interval == j)
                .map(|(k, s)| {
                    (
                        phys_features(cfg, &s.state.tcp_pose, &entry, &s.state.wrench_tcp),
                        k,
                    )
                })
                .collect();
            let targets: Vec<ImeTarget> = feats
                .iter()
                .map(|(_, k)| {
                    let s = &ep.executor[*k];
                    let origin = rho_origin(cfg, manifold.as_ref(), rho_entry, &s.state.tcp_pose);
                    extract_target(&s.expert, manifold.as_ref(), origin)
                })
                .collect();
            let transition = transition_ticks(&targets);
            let times: Vec<f64> = feats
                .iter()
                .map(|(_, k)| ep.executor[*k].state.t.as_secs_f64())
                .collect();
            // Released before the episode stopped: the recording goes on after the interval
            // (an interval still open at the end closes at the episode's last instant).
            let released = j + 1 < ep.intervals.len()
                || interval.end.as_secs_f64() < ep.meta.duration_s - 1e-3
                || ep.reasoner.last().is_some_and(|r| r.obs.t > interval.end);
            let release = release_labels(
                &times,
                interval.end.as_secs_f64(),
                cfg.release_window_s,
                released,
            );
            for (n, (_, k)) in feats.iter().enumerate() {
                let s = &ep.executor[*k];
                let history = history_window(feats[..=n].iter().map(|(f, _)| f), t_len);
                self.samples.push(ImeSample {
                    image: image_chw(cfg, s.wrist.as_ref())?,
                    history,
                    cce: variants[rng.random_range(0..variants.len())].clone(),
                    target: sample_target(cfg, &targets[n], release[n]),
                    weight: if transition[n] {
                        1.0 + self.transition_boost
                    } else {
                        1.0
                    },
                });
            }
            // Dwell augmentation (ImeNetConfig::dwell_ticks).
            let ku = final_transition_start(&transition);
            if let (true, Some(ku)) = (released, ku.filter(|k| *k >= 1)) {
                let (hold, k_hold) = feats[ku - 1];
                let image = image_chw(cfg, ep.executor[k_hold].wrist.as_ref())?;
                let run = feats.len() - ku;
                for &m in cfg.dwell_ticks.iter().filter(|m| **m > 0) {
                    // A window of only held rows looks the same however long the dwell:
                    // the transition completes when the window fills (or at `m`).
                    let span = m.min(t_len);
                    for d in 1..=m {
                        let rows: Vec<&[f32; PHYS_FEATURES]> = feats[..ku]
                            .iter()
                            .map(|(f, _)| f)
                            .chain(std::iter::repeat_n(&hold, d))
                            .collect();
                        let j = ku + d.min(span) * (run - 1) / span;
                        self.samples.push(ImeSample {
                            image: image.clone(),
                            history: history_window(rows.into_iter(), t_len),
                            cce: variants[rng.random_range(0..variants.len())].clone(),
                            target: sample_target(cfg, &targets[j], release[j]),
                            weight: 1.0 + self.transition_boost,
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// Add a prepared sample (checked against the config's sizes).
    pub fn push(&mut self, s: ImeSample) -> Result<(), NetError> {
        let c = &self.cfg;
        let want = (
            c.image_channels * c.image_size * c.image_size,
            c.history_steps * PHYS_FEATURES,
            c.cce_dim,
            c.output_dim(),
        );
        let got = (s.image.len(), s.history.len(), s.cce.len(), s.target.len());
        if want != got {
            return Err(NetError::Input(format!(
                "sample sizes (image, history, cce, target) = {got:?}, the config needs {want:?}"
            )));
        }
        if !(s.weight.is_finite() && s.weight >= 0.0) {
            return Err(NetError::Input(format!(
                "sample weight {}: must be finite and ≥ 0 (1 = ordinary)",
                s.weight
            )));
        }
        self.samples.push(s);
        Ok(())
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The samples.
    pub fn samples(&self) -> &[ImeSample] {
        &self.samples
    }

    /// The config the samples were prepared for.
    pub fn config(&self) -> &ImeNetConfig {
        &self.cfg
    }

    /// Stack the samples at `idx` into `(images, history, cce, targets)` tensors.
    pub fn batch(
        &self,
        idx: &[usize],
        device: &Device,
    ) -> Result<(Tensor, Tensor, Tensor, ImeTargetTensors), NetError> {
        let c = &self.cfg;
        let b = idx.len();
        let mut img = Vec::new();
        let mut hist = Vec::new();
        let mut cce = Vec::new();
        let mut tgt = Vec::new();
        for &i in idx {
            let s = self.samples.get(i).ok_or_else(|| {
                NetError::Input(format!("sample {i} out of range ({})", self.len()))
            })?;
            img.extend_from_slice(&s.image);
            hist.extend_from_slice(&s.history);
            cce.extend_from_slice(&s.cce);
            tgt.extend_from_slice(&s.target);
        }
        let img = Tensor::from_vec(
            img,
            (b, c.image_channels, c.image_size, c.image_size),
            device,
        )?;
        let hist = Tensor::from_vec(hist, (b, c.history_steps, PHYS_FEATURES), device)?;
        let cce = Tensor::from_vec(cce, (b, c.cce_dim), device)?;
        let tgt = Tensor::from_vec(tgt, (b, c.output_dim()), device)?;
        let d = c.transverse_dim;
        let targets = ImeTargetTensors {
            rho: tgt.narrow(1, 0, 1)?,
            delta_perp: if d > 0 {
                Some(tgt.narrow(1, 1, d)?)
            } else {
                None
            },
            w_ref: tgt.narrow(1, 1 + d, 6)?,
            s: tgt.narrow(1, 7 + d, 6)?,
            release: if c.release_head {
                Some(tgt.narrow(1, 13 + d, 1)?)
            } else {
                None
            },
        };
        Ok((img, hist, cce, targets))
    }
}
