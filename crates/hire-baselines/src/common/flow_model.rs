//! What the flow baselines with their own networks around the ISR backbone (`fm-vla`,
//! `forcevla`) share: the start of a model's structure (its parameter store and backbone),
//! loading a model checkpoint, and the reasoner's resampling and seeded flow noise around the
//! model's `act`.

use super::checkpoint::{load_vars, read_checkpoint, CheckpointMeta};
use super::flow::{decision_inputs, decision_noise, decision_output};
use crate::error::Result;
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use hire_core::{HistoryTensors, Observation, ReasonerOutput, Resampler, WrenchLog};
use hire_isr::backbone::{build_backbone, Backbone, PrefixInputs};
use hire_isr::{IsrConfig, NormStats};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::Path;

/// The start of a model's structure: an empty parameter store, its builder (f32) and the
/// backbone of an [`IsrConfig`] built under `backbone.`.
pub struct ModelStart {
    /// The parameters (unset).
    pub varmap: VarMap,
    /// The builder of the model's other parts.
    pub vb: VarBuilder<'static>,
    /// The backbone.
    pub backbone: Box<dyn Backbone>,
}

impl ModelStart {
    /// Check `norm`, then build `isr`'s backbone on `device`; `file` names the config in
    /// errors (e.g. `"<forcevla config>"`).
    pub fn new(isr: &IsrConfig, norm: &NormStats, device: &Device, file: &str) -> Result<Self> {
        norm.validate()?;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let bpart = isr.part("backbone", file)?;
        let backbone = build_backbone(&bpart, &isr.obs, &vb)?;
        Ok(ModelStart {
            varmap,
            vb,
            backbone,
        })
    }
}

/// Load a model checkpoint of `format` from `dir` (with `expected`, the stored config must
/// equal it): `build` makes the structure of the stored config and normalization on `device`,
/// then every parameter of `varmap(model)` is set from the stored weights.
pub fn load_model<C, M>(
    dir: &Path,
    format: &str,
    expected: Option<&C>,
    device: &Device,
    build: fn(&C, &NormStats, &Device) -> Result<M>,
    varmap: fn(&M) -> &VarMap,
) -> Result<(M, CheckpointMeta<C>)>
where
    C: Serialize + DeserializeOwned + PartialEq,
{
    let meta = read_checkpoint(dir, format, expected)?;
    let m = build(&meta.model, &meta.norm, device)?;
    load_vars(varmap(&m), dir)?;
    Ok((m, meta))
}

/// A flow reasoner's own state besides its model: the resampler of its config and the flow
/// noise seeded by `seed` (reseeded by [`FlowSampler::reset`]).
pub struct FlowSampler {
    resampler: Box<dyn Resampler>,
    seed: u64,
    rng: ChaCha8Rng,
}

impl FlowSampler {
    /// The resampler of `isr` and noise seeded by `seed`.
    pub fn new(isr: &IsrConfig, seed: u64) -> Result<Self> {
        Ok(FlowSampler {
            resampler: isr.build_resampler()?,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// Back to the first noise of the seed (a new episode).
    pub fn reset(&mut self) {
        self.rng = ChaCha8Rng::seed_from_u64(self.seed);
    }

    /// One decision at `obs`: the history and prefix inputs of `obs` and `log`, the next
    /// noise, `act` on them (normalized actions `[1, H, 7]` and the CCE `[1, D]`), and the
    /// de-normalized chunk of its actions.
    pub fn decide(
        &mut self,
        isr: &IsrConfig,
        norm: &NormStats,
        device: &Device,
        obs: &Observation,
        log: &WrenchLog,
        act: impl FnOnce(&HistoryTensors, &PrefixInputs, &Tensor) -> Result<(Tensor, Tensor)>,
    ) -> Result<ReasonerOutput> {
        let (hist, inputs) = decision_inputs(self.resampler.as_ref(), isr, obs, log, device)?;
        let eps = decision_noise(&mut self.rng, &isr.expert, device)?;
        let (a, cce) = act(&hist, &inputs, &eps)?;
        Ok(decision_output(obs, &a, &cce, norm, &isr.expert)?)
    }
}
