//! Baselines that are HIRE's ISR network with a different force input: `vision-only`,
//! `naive-force` and `ta-vla`. Each builds a [`hire_isr::IsrConfig`] from its
//! `[policy.reasoner]` (the same backbone, expert and training as HIRE's ISR), trains it with
//! [`hire_isr::Trainer`] under `<dir>/isr` (resuming from a checkpoint there) and loads it as a
//! [`hire_isr::IsrReasoner`]. None has an executor.
//!
//! `ta-vla` adds its own history encoder, [`TaVlaProjector`] (registered as
//! `ta-vla-projector`): the last 10 wrench frames over 2 s (the `decimate` resampler at 5 Hz,
//! newest sample per 0.2 s bin) each pass a Linear–swish–Linear projector into one prefix
//! token (plus a learned frame embedding).

use crate::common::{
    base_isr_config, load_isr_reasoner, need_samples, reasoner_part, split_params, table, table_of,
    train_isr_model, validated, BackboneParams, BACKBONE_KEYS,
};
use crate::method::{BaselineMethod, LoadRequest, LoadedPolicy, TrainRequest};
use candle_core::{Module, Tensor, D};
use candle_nn::VarBuilder;
use hire_core::config::PartConfig;
use hire_core::{HistoryEncoder, HistoryTensors};
use hire_isr::nn::{linear, Linear};
use hire_isr::IsrConfig;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `[policy.reasoner]` keys of `vision-only` and `naive-force` beyond the shared backbone
/// keys: exactly those HIRE's `isr` reasoner takes (the forecast keys are accepted and unused:
/// these baselines have no forecast head).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ForecastKeys {
    #[serde(default = "default_forecast_horizon")]
    forecast_horizon: usize,
    #[serde(default = "default_forecast_hidden")]
    forecast_hidden: usize,
    #[serde(default)]
    #[allow(dead_code)]
    forecast_weight: f64,
}

fn default_forecast_horizon() -> usize {
    10
}
fn default_forecast_hidden() -> usize {
    256
}

/// Which ISR-backbone baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IsrVariant {
    /// π0.5 analog: vision, language and state only.
    VisionOnly,
    /// The current 6-D wrench appended to the state input.
    NaiveForce,
}

impl IsrVariant {
    fn name(self) -> &'static str {
        match self {
            IsrVariant::VisionOnly => "vision-only",
            IsrVariant::NaiveForce => "naive-force",
        }
    }
}

/// The [`IsrConfig`] of `vision-only` / `naive-force`: the mapping `hire-bench`'s sim pipeline
/// applied to these reasoner types (HIRE's ISR sizes; encoder `none`; for `naive-force` the
/// state vector carries the current wrench; no forecast).
pub fn variant_config(
    variant: IsrVariant,
    parts: &BTreeMap<String, PartConfig>,
    seed: u64,
) -> hire_core::Result<IsrConfig> {
    let part = reasoner_part(parts)?;
    let (bp, p): (BackboneParams, ForecastKeys) = split_params(part, &BACKBONE_KEYS)?;
    let mut cfg = base_isr_config(&bp, seed);
    if let Some(r) = parts.get("resampler") {
        cfg.resampler = table_of(r);
    }
    cfg.encoder = table("type = \"none\"");
    cfg.obs.state_wrench = variant == IsrVariant::NaiveForce;
    cfg.forecast.horizon = p.forecast_horizon;
    cfg.forecast.hidden = p.forecast_hidden;
    cfg.forecast.lambda = 0.0;
    validated(cfg, part)
}

/// `vision-only` (native π0.5 analog) and `naive-force` (π0.5 + the current wrench in the
/// state).
///
/// Follows Physical Intelligence, "π0.5: a Vision-Language-Action Model with Open-World
/// Generalization" (2025), as the HIRE paper's native-π0.5 and "+naive force" baselines.
/// Simplified: the pretrained PaliGemma VLM and its 300 M action expert are replaced by HIRE's
/// small transformer backbone and flow-matching expert (same sizes as HIRE's ISR), trained from
/// scratch on the task demos; no discrete-token co-training.
pub struct IsrVariantMethod(pub IsrVariant);

impl BaselineMethod for IsrVariantMethod {
    fn check(&self, parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<()> {
        variant_config(self.0, parts, 0).map(|_| ())
    }

    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        let cfg = variant_config(self.0, req.parts, req.seed)?;
        let data = need_samples(req.episodes, self.0.name())?;
        let norm = data.stats(&cfg);
        Ok(train_isr_model(&cfg, req, req.budget.steps, &data, &norm)?)
    }

    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        let cfg = variant_config(self.0, req.parts, req.seed)?;
        Ok(LoadedPolicy {
            reasoner: Box::new(load_isr_reasoner(req.dir, &cfg, req.seed)?),
            executor: None,
        })
    }
}

crate::register_method!(
    "vision-only",
    "native π0.5 analog: the ISR backbone without force tokens, no executor",
    |_| Ok(Box::new(IsrVariantMethod(IsrVariant::VisionOnly)))
);
crate::register_method!(
    "naive-force",
    "π0.5 + the current 6-D wrench concatenated to the state input, no executor",
    |_| Ok(Box::new(IsrVariantMethod(IsrVariant::NaiveForce)))
);

// ----------------------------------------------------------------------------------------
// TA-VLA
// ----------------------------------------------------------------------------------------

/// Parameters of the `ta-vla-projector` history encoder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaVlaProjectorParams {
    /// History frames `T` (= tokens), oldest first.
    #[serde(default = "default_frames")]
    pub frames: usize,
    /// Projector hidden width.
    #[serde(default = "default_hidden")]
    pub hidden: usize,
    /// Force normalization scale (N).
    #[serde(default = "default_force_scale")]
    pub force_scale: f64,
    /// Moment normalization scale (N·m).
    #[serde(default = "default_moment_scale")]
    pub moment_scale: f64,
}

fn default_frames() -> usize {
    10
}
fn default_hidden() -> usize {
    128
}
fn default_force_scale() -> f64 {
    10.0
}
fn default_moment_scale() -> f64 {
    1.0
}

/// TA-VLA's effort-history projector: per frame `[w / scale (6), valid (1)]` →
/// Linear → swish → Linear → `+ frame embedding` → one prefix token; `[B, T, 6]` → `[B, T, d]`.
#[derive(Debug, Clone)]
pub struct TaVlaProjector {
    p: TaVlaProjectorParams,
    scale: Tensor,
    fc1: Linear,
    fc2: Linear,
    pos: Tensor,
    out_dim: usize,
}

impl TaVlaProjector {
    /// Build with weights under `vb`, tokens of width `out_dim`.
    pub fn new(
        p: &TaVlaProjectorParams,
        vb: VarBuilder,
        out_dim: usize,
    ) -> candle_core::Result<Self> {
        if p.frames == 0 || p.hidden == 0 || !(p.force_scale > 0.0 && p.moment_scale > 0.0) {
            candle_core::bail!("frames, hidden ≥ 1 and positive force/moment scales are required");
        }
        let f = 1.0 / p.force_scale as f32;
        let m = 1.0 / p.moment_scale as f32;
        Ok(TaVlaProjector {
            scale: Tensor::from_vec(vec![f, f, f, m, m, m], 6, vb.device())?,
            fc1: linear(7, p.hidden, vb.pp("fc1"))?,
            fc2: linear(p.hidden, out_dim, vb.pp("fc2"))?,
            pos: vb.get_with_hints(
                (p.frames, out_dim),
                "frame_pos",
                candle_nn::Init::Randn {
                    mean: 0.0,
                    stdev: 0.02,
                },
            )?,
            out_dim,
            p: p.clone(),
        })
    }
}

impl HistoryEncoder for TaVlaProjector {
    fn num_tokens(&self) -> usize {
        self.p.frames
    }
    fn token_dim(&self) -> usize {
        self.out_dim
    }
    fn forward(&self, h: &HistoryTensors, _train: bool) -> candle_core::Result<Tensor> {
        let t = h.wrench.dim(1)?;
        if t != self.p.frames {
            candle_core::bail!(
                "ta-vla-projector: history has {t} frames, the projector was built for {}",
                self.p.frames
            );
        }
        let m = h.mask.unsqueeze(D::Minus1)?;
        let w = h.wrench.broadcast_mul(&self.scale)?.broadcast_mul(&m)?;
        let x = Tensor::cat(&[w, m], D::Minus1)?;
        self.fc2
            .forward(&self.fc1.forward(&x)?.silu()?)?
            .broadcast_add(&self.pos)
    }
}

hire_core::register_history_encoder!(
    "ta-vla-projector",
    "TA-VLA: each of the last T wrench frames → Linear–swish–Linear → one prefix token",
    |part, ctx| {
        let mut p: TaVlaProjectorParams = part.params()?;
        (p.force_scale, p.moment_scale) =
            hire_isr::encoder::resolved_scales(part, ctx, p.force_scale, p.moment_scale);
        Ok(Box::new(
            TaVlaProjector::new(&p, ctx.vb.clone(), ctx.out_dim)
                .map_err(|e| part.error(format!("cannot build the encoder: {e}")))?,
        ))
    }
);

/// `[policy.reasoner]` keys of `ta-vla` beyond the shared backbone keys.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaVlaParams {
    /// Wrench frames in the history (tokens).
    pub history_frames: usize,
    /// History length (s); frames are `history_s / history_frames` apart.
    pub history_s: f64,
    /// Projector hidden width.
    pub projector_hidden: usize,
    /// Train the future-wrench prediction head.
    pub future_wrench: bool,
    /// Weight of the future-wrench loss.
    pub future_weight: f64,
    /// Future frames predicted (at the history's frame rate; 5 = the 1 s chunk).
    #[serde(default = "default_future_frames")]
    pub future_frames: usize,
    /// Hidden width of the future-wrench head.
    #[serde(default = "default_forecast_hidden")]
    pub future_hidden: usize,
}

fn default_future_frames() -> usize {
    5
}

/// The [`IsrConfig`] of `ta-vla` (normalization scales of the projector left at their
/// defaults; training sets them from the demos).
pub fn ta_vla_config(
    parts: &BTreeMap<String, PartConfig>,
    seed: u64,
) -> hire_core::Result<IsrConfig> {
    let part = reasoner_part(parts)?;
    let (bp, tp): (BackboneParams, TaVlaParams) = split_params(part, &BACKBONE_KEYS)?;
    if tp.history_frames == 0 || !(tp.history_s.is_finite() && tp.history_s > 0.0) {
        return Err(part.error("history_frames must be ≥ 1 and history_s > 0 (s)"));
    }
    if !(tp.future_weight.is_finite() && tp.future_weight >= 0.0) {
        return Err(part.error("future_weight must be ≥ 0"));
    }
    let mut cfg = base_isr_config(&bp, seed);
    cfg.window_s = tp.history_s;
    let rate = tp.history_frames as f64 / tp.history_s;
    cfg.resampler = table(&format!("type = \"decimate\"\nrate_hz = {rate:?}"));
    cfg.encoder = table(&format!(
        "type = \"ta-vla-projector\"\nframes = {}\nhidden = {}",
        tp.history_frames, tp.projector_hidden
    ));
    cfg.forecast.horizon = tp.future_frames;
    cfg.forecast.hidden = tp.future_hidden;
    cfg.forecast.lambda = if tp.future_wrench {
        tp.future_weight
    } else {
        0.0
    };
    let cfg = validated(cfg, part)?;
    let bins = cfg
        .num_bins()
        .map_err(|e| part.error(format!("resampler: {e}")))?;
    if bins != tp.history_frames {
        return Err(part.error(format!(
            "history_s = {} s at {} frames gives {bins} bins: choose values whose product is whole",
            tp.history_s, tp.history_frames
        )));
    }
    Ok(cfg)
}

/// `ta-vla`: a short effort (wrench) history in the VLA prefix.
///
/// Follows Zhang et al., "TA-VLA: Elucidating the Design Space of Torque-aware
/// Vision-Language-Action Models" (2025): a history of 10 frames over 2 s, each frame through
/// a Linear–swish–Linear projector into one prefix token, and the optional auxiliary
/// prediction of future effort. Simplified: 6-axis TCP wrench instead of joint torques (our
/// arm's force signal); the π0 VLM is HIRE's small backbone (same sizes); the future-wrench
/// prediction is an MLP head on the history tokens (the ISR's forecast head, next
/// `future_frames` frames at the history rate) instead of extra outputs of the action expert.
pub struct TaVlaMethod;

impl BaselineMethod for TaVlaMethod {
    fn check(&self, parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<()> {
        ta_vla_config(parts, 0).map(|_| ())
    }

    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        let cfg = ta_vla_config(req.parts, req.seed)?;
        let data = need_samples(req.episodes, "ta-vla")?;
        let norm = data.stats(&cfg);
        Ok(train_isr_model(&cfg, req, req.budget.steps, &data, &norm)?)
    }

    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        let cfg = ta_vla_config(req.parts, req.seed)?;
        Ok(LoadedPolicy {
            reasoner: Box::new(load_isr_reasoner(req.dir, &cfg, req.seed)?),
            executor: None,
        })
    }
}

crate::register_method!(
    "ta-vla",
    "TA-VLA: 10 wrench frames over 2 s → Linear–swish–Linear prefix tokens, future-wrench head",
    |_| Ok(Box::new(TaVlaMethod))
);
