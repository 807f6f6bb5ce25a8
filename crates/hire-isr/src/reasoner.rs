//! Inference: [`IsrReasoner`] implements [`hire_core::Reasoner`], and
//! [`evaluate_decisions`] measures balanced accuracy on aliased decision points by decoding
//! the predicted chunks with [`DecisionPoint::decode`](hire_core::dataset::DecisionPoint::decode)
//! (no auxiliary classifier).
//!
//! One decision: resample the log at `obs.t` (causal) → force tokens → prefix (once) → its
//! keys/values (once) → `flow_steps` Euler steps of the action expert → de-normalize →
//! absolute chunk from the current TCP pose (`t0 = obs.t`, `expert.chunk_dt_s` apart) and the
//! CCE (masked mean of the final prefix features).

use crate::backbone::{ObsEncoding, PrefixInputs};
use crate::data::{decision_chunk, IsrDataset};
use crate::expert::{ExpertConfig, ACTION_DIM};
use crate::model::{IsrConfig, IsrModel, NormStats};
use crate::Result;
use candle_core::{Device, Tensor};
use hire_core::{Cce, HistoryTensors, Observation, Reasoner, ReasonerOutput, Resampler, WrenchLog};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::collections::BTreeMap;
use std::path::Path;

/// The ISR as a [`Reasoner`].
pub struct IsrReasoner {
    model: IsrModel,
    resampler: Box<dyn Resampler>,
    seed: u64,
    rng: ChaCha8Rng,
}

impl IsrReasoner {
    /// Wrap a model; `seed` seeds the flow noise (reset by [`Reasoner::reset`]).
    pub fn new(model: IsrModel, seed: u64) -> Result<Self> {
        let resampler = model.config().build_resampler()?;
        Ok(IsrReasoner {
            model,
            resampler,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// Load from a checkpoint directory (see [`crate::checkpoint::load`]).
    pub fn load(
        dir: &Path,
        expected: Option<&crate::IsrConfig>,
        device: &Device,
        seed: u64,
    ) -> Result<Self> {
        let (model, _) = crate::checkpoint::load(dir, expected, device)?;
        Self::new(model, seed)
    }

    /// Replace the resampler (e.g. `shuffled` at evaluation time).
    pub fn with_resampler(mut self, r: Box<dyn Resampler>) -> Self {
        self.resampler = r;
        self
    }

    /// The model.
    pub fn model(&self) -> &IsrModel {
        &self.model
    }

    /// One decision.
    pub fn decide(&mut self, obs: &Observation, log: &WrenchLog) -> Result<ReasonerOutput> {
        let cfg = self.model.config();
        let dev = self.model.device();
        let (hist, inputs) = decision_inputs(self.resampler.as_ref(), cfg, obs, log, dev)?;
        let eps = decision_noise(&mut self.rng, &cfg.expert, dev)?;
        let (a, cce) = self.model.act(&hist, &inputs, &eps)?;
        decision_output(obs, &a, &cce, self.model.norm(), &cfg.expert)
    }
}

/// The network inputs of one decision at `obs.t` (a batch of one): the causal wrench history
/// resampled from `log` over `cfg`'s window, and the observation's prefix inputs.
pub fn decision_inputs(
    resampler: &dyn Resampler,
    cfg: &IsrConfig,
    obs: &Observation,
    log: &WrenchLog,
    device: &Device,
) -> Result<(HistoryTensors, PrefixInputs)> {
    let h = resampler.resample(log, obs.t, cfg.window());
    let hist = HistoryTensors::from_histories(&[&h], device)?;
    let enc = ObsEncoding::from_observation(obs, &cfg.obs)?;
    Ok((hist, PrefixInputs::from_encodings(&[&enc], device)?))
}

/// Normal flow noise `[1, H, 7]` of σ = `e.noise_scale` for one decision, drawn from `rng` in
/// row order (the same draws whatever the scale).
pub fn decision_noise(rng: &mut ChaCha8Rng, e: &ExpertConfig, device: &Device) -> Result<Tensor> {
    let n = e.horizon * ACTION_DIM;
    let scale = e.noise_scale as f32;
    let eps: Vec<f32> = (0..n)
        .map(|_| scale * rng.sample::<f32, _>(StandardNormal))
        .collect();
    Ok(Tensor::from_vec(eps, (1, e.horizon, ACTION_DIM), device)?)
}

/// The reasoner output of one decision: normalized actions `a [1, H, 7]` de-normalized by
/// `norm` into the absolute chunk from the current TCP pose (`t0 = obs.t`, action `k` at
/// `obs.t + k·chunk_dt_s`, the time base of the training targets), and the CCE `[1, D]`
/// stamped `obs.t`.
pub fn decision_output(
    obs: &Observation,
    a: &Tensor,
    cce: &Tensor,
    norm: &NormStats,
    e: &ExpertConfig,
) -> Result<ReasonerOutput> {
    let a: Vec<f32> = a.flatten_all()?.to_vec1()?;
    let acts: Vec<[f64; ACTION_DIM]> = a
        .chunks(ACTION_DIM)
        .map(|r| {
            let mut o = [0.0; ACTION_DIM];
            for k in 0..ACTION_DIM {
                o[k] = norm.action_mean[k] + norm.action_std[k] * r[k] as f64;
            }
            o
        })
        .collect();
    Ok(ReasonerOutput {
        chunk: decision_chunk(obs, e.chunk_dt_s, &acts),
        cce: Cce {
            t: obs.t,
            data: cce.flatten_all()?.to_vec1()?,
        },
    })
}

impl Reasoner for IsrReasoner {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        self.decide(obs, log).map_err(Into::into)
    }
    fn reset(&mut self) {
        self.rng = ChaCha8Rng::seed_from_u64(self.seed);
    }
}

/// Balanced accuracy on aliased decision points.
#[derive(Debug, Clone, PartialEq)]
pub struct DecisionReport {
    /// Per `(decision name, class)`: `(correct, total)`.
    pub per_class: BTreeMap<(String, usize), (usize, usize)>,
    /// Mean per-class recall over all `(decision, class)` pairs present.
    pub balanced_accuracy: f64,
    /// Decision points evaluated.
    pub n: usize,
}

/// Run `reasoner` on every sample with a decision point and decode its chunk.
pub fn evaluate_decisions(
    reasoner: &mut dyn Reasoner,
    data: &IsrDataset,
) -> Result<DecisionReport> {
    let mut per_class: BTreeMap<(String, usize), (usize, usize)> = BTreeMap::new();
    let mut n = 0;
    for i in 0..data.len() {
        let Some((s, log)) = data.sample(i) else {
            continue;
        };
        let Some(dp) = &s.decision else { continue };
        let out = reasoner.reason(&s.obs, log)?;
        let pred = dp.decode(&s.obs.tcp_pose, &out.chunk);
        let e = per_class.entry((dp.name.clone(), dp.label)).or_default();
        e.1 += 1;
        if pred == Some(dp.label) {
            e.0 += 1;
        }
        n += 1;
    }
    let recalls: Vec<f64> = per_class
        .values()
        .map(|(c, t)| *c as f64 / (*t).max(1) as f64)
        .collect();
    let balanced_accuracy = if recalls.is_empty() {
        0.0
    } else {
        recalls.iter().sum::<f64>() / recalls.len() as f64
    };
    Ok(DecisionReport {
        per_class,
        balanced_accuracy,
        n,
    })
}
