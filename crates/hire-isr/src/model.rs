//! The ISR model: history encoder → backbone prefix → flow-matching expert, plus the CCE and
//! the future-wrench forecast head; [`IsrConfig`] names its parts and sizes.
//!
//! Loss: `L_ISR = L_flow + λ_F L_forecast + λ_C L_contact` with `L_flow` the MSE between the expert's
//! velocity and `ε − A` (normalized actions; with residual flow, `expert.residual_scale = s >
//! 0`, `A` is replaced by `(A − sg(M)) / s` and `L_mean = ‖M − A‖²` is added, `M` the chunk
//! head's deterministic chunk) and
//! `L_forecast = Σ m_h ‖ŵ_h − w_h‖² / (6 Σ m_h + ε)` over the next `H_F` normalized 25 Hz
//! wrench samples ([`forecast_loss`]). With `λ_F = 0` (the `no-forecast` ablation) the head
//! is not built. `L_contact` ([`ContactConfig`], off by default) is the MSE of a linear head
//! on the CCE that predicts where the next contact begins: the TCP position at the next
//! contact onset relative to the current one (world, in units of `scale_m`), on free-space
//! samples that have a contact ahead in their episode.

use crate::backbone::{build_backbone, Backbone, ObsConfig, Prefix, PrefixInputs};
use crate::error::TensorContext;
use crate::expert::{ActionExpert, ExpertConfig, PrefixKv, ACTION_DIM};
use crate::nn::{masked_mean, Mlp};
use crate::residual::{decided, flow_target, ResidualFlow};
use crate::{Error, Result};
use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{VarBuilder, VarMap};
use hire_core::config::{ConfigSite, PartConfig};
use hire_core::registry::{EncoderCtx, HistoryEncoderPlugin, ResamplerPlugin};
use hire_core::{HistoryEncoder, HistoryTensors, Resampler};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Forecast-head parameters (defaults: docs/architecture.md#default-sizes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ForecastConfig {
    /// `H_F`, future samples at the resampler's rate (10 = 0.4 s at 25 Hz).
    pub horizon: usize,
    /// MLP hidden width.
    pub hidden: usize,
    /// `λ_F`; 0 disables the head (`no-forecast`).
    pub lambda: f64,
}

impl Default for ForecastConfig {
    fn default() -> Self {
        ForecastConfig {
            horizon: 10,
            hidden: 256,
            lambda: 0.1,
        }
    }
}

fn table(text: &str) -> toml::Table {
    text.parse().unwrap_or_default()
}

fn default_window() -> f64 {
    20.0
}
fn default_resampler() -> toml::Table {
    table("type = \"peak-preserving\"\nrate_hz = 25.0")
}
fn default_encoder() -> toml::Table {
    table("type = \"force-perceiver\"")
}
fn default_backbone() -> toml::Table {
    table("type = \"small-transformer\"")
}

/// The auxiliary next-contact head (module docs); `lambda = 0` builds no head.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactConfig {
    /// `λ_C`; 0 disables the head.
    pub lambda: f64,
    /// Length unit of the head's target (m): an error of `scale_m` costs 1.
    pub scale_m: f64,
}

impl Default for ContactConfig {
    fn default() -> Self {
        ContactConfig {
            lambda: 0.0,
            scale_m: 0.01,
        }
    }
}

/// Everything that defines an ISR model (stored in every checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IsrConfig {
    /// Causal history window (s); 20 s = 500 bins at 25 Hz.
    #[serde(default = "default_window")]
    pub window_s: f64,
    /// The resampler part (`type = "peak-preserving"`, ...).
    #[serde(default = "default_resampler")]
    pub resampler: toml::Table,
    /// The history-encoder part (`force-perceiver`, `current-wrench`, `none`, ...).
    #[serde(default = "default_encoder")]
    pub encoder: toml::Table,
    /// The backbone part (`small-transformer`).
    #[serde(default = "default_backbone")]
    pub backbone: toml::Table,
    /// Observation tokenization.
    #[serde(default)]
    pub obs: ObsConfig,
    /// Action expert and chunk.
    #[serde(default)]
    pub expert: ExpertConfig,
    /// Forecast head.
    #[serde(default)]
    pub forecast: ForecastConfig,
    /// Next-contact head.
    #[serde(default)]
    pub contact: ContactConfig,
    /// Parameter-initialization seed.
    #[serde(default)]
    pub seed: u64,
}

impl Default for IsrConfig {
    fn default() -> Self {
        IsrConfig {
            window_s: default_window(),
            resampler: default_resampler(),
            encoder: default_encoder(),
            backbone: default_backbone(),
            obs: ObsConfig::default(),
            expert: ExpertConfig::default(),
            forecast: ForecastConfig::default(),
            contact: ContactConfig::default(),
            seed: 0,
        }
    }
}

impl IsrConfig {
    /// Parse from TOML text (`name` is used in error messages).
    pub fn from_toml(text: &str, name: &str) -> Result<Self> {
        toml::from_str(text)
            .map_err(|e| Error::invalid(format!("ISR config {name}"), e.to_string()))
    }

    /// As TOML text.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::invalid("ISR config", e.to_string()))
    }

    /// A tiny configuration for tests and examples: 4 s window, width 32, one layer each,
    /// 4 force tokens, one 24 × 24 × 1 `global` view.
    pub fn tiny() -> Self {
        IsrConfig {
            window_s: 4.0,
            encoder: table(
                "type = \"force-perceiver\"\nnum_queries = 4\ndim = 32\nheads = 2\nlayers = 1\n\
                 ffn_mult = 2\nconv_channels = 32\ntime_period_max_s = 8.0",
            ),
            backbone: table(
                "type = \"small-transformer\"\nwidth = 32\nlayers = 1\nheads = 2\nffn_mult = 2",
            ),
            obs: ObsConfig {
                views: vec!["global".into()],
                image_size: 24,
                channels: 1,
                patch: 12,
                max_words: 4,
                vocab: 64,
                state_wrench: false,
                state_twist: true,
                keypoints: 0,
            },
            expert: ExpertConfig {
                layers: 1,
                heads: 2,
                ffn_mult: 2,
                ..ExpertConfig::default()
            },
            forecast: ForecastConfig {
                horizon: 5,
                hidden: 32,
                lambda: 0.1,
            },
            ..IsrConfig::default()
        }
    }

    /// Replace the encoder part by `type_name` with default parameters (keeps nothing else).
    pub fn with_encoder(mut self, type_name: &str) -> Self {
        self.encoder = table(&format!("type = \"{type_name}\""));
        self
    }

    /// The history window.
    pub fn window(&self) -> Duration {
        Duration::from_secs_f64(self.window_s.max(0.0))
    }

    /// A part of this config as a [`PartConfig`] (errors name `file` and the key).
    pub fn part(&self, key: &str, file: &str) -> Result<PartConfig> {
        let t = match key {
            "resampler" => &self.resampler,
            "encoder" => &self.encoder,
            "backbone" => &self.backbone,
            other => return Err(Error::invalid("ISR config", format!("no part `{other}`"))),
        };
        let f = file.to_string();
        Ok(PartConfig::from_value(
            &toml::Value::Table(t.clone()),
            ConfigSite::new(file, key),
            &move |_| f.clone(),
        )?)
    }

    /// Build the configured resampler.
    pub fn build_resampler(&self) -> Result<Box<dyn Resampler>> {
        Ok(ResamplerPlugin::build(
            &self.part("resampler", "<isr config>")?,
        )?)
    }

    /// Number of history bins.
    pub fn num_bins(&self) -> Result<usize> {
        let r = self.build_resampler()?;
        Ok(crate::resample::num_bins(self.window(), r.rate_hz()))
    }

    /// Check the config before anything is built.
    pub fn validate(&self) -> Result<()> {
        if !(self.window_s.is_finite() && self.window_s > 0.0 && self.window_s <= 600.0) {
            return Err(Error::invalid(
                "window_s",
                format!("{} s: must be in (0, 600]", self.window_s),
            ));
        }
        self.obs.validate()?;
        if self.expert.chunk_dt_s.is_nan() || self.expert.chunk_dt_s <= 0.0 {
            return Err(Error::invalid("expert.chunk_dt_s", "must be positive (s)"));
        }
        if let Some(why) = crate::residual::scale_error(self.expert.residual_scale) {
            return Err(Error::invalid("expert.residual_scale", why));
        }
        if !(self.forecast.lambda >= 0.0 && self.forecast.lambda.is_finite()) {
            return Err(Error::invalid("forecast.lambda", "must be ≥ 0"));
        }
        if self.forecast.lambda > 0.0 && (self.forecast.horizon == 0 || self.forecast.hidden == 0) {
            return Err(Error::invalid(
                "forecast",
                "horizon and hidden must be ≥ 1 when lambda > 0",
            ));
        }
        let c = &self.contact;
        if !(c.lambda >= 0.0 && c.lambda.is_finite() && c.scale_m > 0.0 && c.scale_m.is_finite()) {
            return Err(Error::invalid(
                "contact",
                format!(
                    "lambda = {} must be ≥ 0 and scale_m = {} m > 0",
                    c.lambda, c.scale_m
                ),
            ));
        }
        Ok(())
    }
}

/// Dataset statistics stored with every checkpoint: wrench scales for the encoder and
/// per-dimension action mean/std for the flow target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NormStats {
    /// Force scale (N).
    pub force_scale: f64,
    /// Moment scale (N·m).
    pub moment_scale: f64,
    /// Mean of each of the 7 action values (m, rad, 1).
    pub action_mean: Vec<f64>,
    /// Std of each of the 7 action values (m, rad, 1), floored at 1e-3.
    pub action_std: Vec<f64>,
}

impl Default for NormStats {
    fn default() -> Self {
        NormStats {
            force_scale: 10.0,
            moment_scale: 1.0,
            action_mean: vec![0.0; ACTION_DIM],
            action_std: vec![1.0; ACTION_DIM],
        }
    }
}

impl NormStats {
    /// The wrench scales every history encoder is built with.
    pub fn wrench_scales(&self) -> hire_core::registry::WrenchScales {
        hire_core::registry::WrenchScales {
            force_n: self.force_scale,
            moment_nm: self.moment_scale,
        }
    }

    /// Check lengths and positivity.
    pub fn validate(&self) -> Result<()> {
        let ok = self.force_scale > 0.0
            && self.moment_scale > 0.0
            && self.action_mean.len() == ACTION_DIM
            && self.action_std.len() == ACTION_DIM
            && self.action_std.iter().all(|s| *s > 0.0 && s.is_finite())
            && self.action_mean.iter().all(|s| s.is_finite());
        if ok {
            Ok(())
        } else {
            Err(Error::invalid(
                "normalization stats",
                "need positive force/moment scales and 7 finite action means and positive stds",
            ))
        }
    }
}

/// A training batch (everything as tensors).
#[derive(Debug, Clone)]
pub struct Batch {
    /// Wrench histories `[B, T]`.
    pub history: HistoryTensors,
    /// Tokenized observations.
    pub inputs: PrefixInputs,
    /// Normalized target actions `[B, H, 7]`.
    pub actions: Tensor,
    /// Normalized future wrenches `[B, H_F, 6]`.
    pub future: Tensor,
    /// Future availability `[B, H_F]`.
    pub future_mask: Tensor,
    /// The next contact onset's TCP position relative to the sample's, `[B, 3]` (world, in
    /// units of [`ContactConfig::scale_m`]).
    pub contact: Tensor,
    /// 1 where the sample is in free space with a contact ahead, `[B]`.
    pub contact_mask: Tensor,
}

/// Flow-matching noise for one batch: `eps [B, H, 7]`, `tau [B]`.
#[derive(Debug, Clone)]
pub struct FlowNoise {
    /// Gaussian noise.
    pub eps: Tensor,
    /// Flow times in (0, 1].
    pub tau: Tensor,
}

/// The losses of one batch.
#[derive(Debug, Clone)]
pub struct Losses {
    /// `L_flow + λ_F L_forecast` (scalar tensor, differentiable).
    pub total: Tensor,
    /// `L_flow`.
    pub flow: f32,
    /// `L_forecast` (0 when disabled).
    pub forecast: f32,
    /// `L_contact` (0 when disabled).
    pub contact: f32,
    /// `L_mean`, the chunk head's MSE (0 without residual flow).
    pub mean: f32,
}

/// `Σ m_b ‖pred_b − target_b‖² / (3 Σ m_b + ε)`: `pred, target [B, 3]`, `mask [B]`, `ε = 1e-6`.
pub fn contact_loss(pred: &Tensor, target: &Tensor, mask: &Tensor) -> candle_core::Result<Tensor> {
    let se = (pred - target)?.sqr()?.sum(D::Minus1)?; // [B]
    let num = (se * mask)?.sum_all()?;
    let den = ((mask.sum_all()? * 3.0)? + 1e-6)?;
    num / den
}

/// `Σ m_h ‖pred_h − target_h‖² / (6 Σ m_h + ε)`, summed over the batch too:
/// `pred, target [B, H_F, 6]`, `mask [B, H_F]`, `ε = 1e-6`.
pub fn forecast_loss(pred: &Tensor, target: &Tensor, mask: &Tensor) -> candle_core::Result<Tensor> {
    let se = (pred - target)?.sqr()?.sum(D::Minus1)?; // [B, H_F]
    let num = (se * mask)?.sum_all()?;
    let den = ((mask.sum_all()? * 6.0)? + 1e-6)?;
    num / den
}

/// The Interaction-State Reasoner network with its parameters.
pub struct IsrModel {
    cfg: IsrConfig,
    norm: NormStats,
    varmap: VarMap,
    device: Device,
    encoder: Box<dyn HistoryEncoder>,
    backbone: Box<dyn Backbone>,
    expert: ActionExpert,
    residual: Option<ResidualFlow>,
    forecast: Option<Mlp>,
    contact: Option<candle_nn::Linear>,
}

impl std::fmt::Debug for IsrModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IsrModel")
            .field("encoder", &self.cfg.encoder.get("type"))
            .field("params", &crate::nn::num_params(&self.varmap))
            .finish()
    }
}

impl IsrModel {
    /// Build a freshly initialized model (parameters seeded by `cfg.seed`).
    pub fn new(cfg: &IsrConfig, norm: &NormStats, device: &Device) -> Result<Self> {
        let m = Self::build(cfg, norm, device, "<isr config>")?;
        crate::nn::seeded_init(&m.varmap, cfg.seed).ctx("seeded init")?;
        Ok(m)
    }

    /// Build the structure (parameters uninitialized/random); `file` names the config in errors.
    pub(crate) fn build(
        cfg: &IsrConfig,
        norm: &NormStats,
        device: &Device,
        file: &str,
    ) -> Result<Self> {
        cfg.validate()?;
        norm.validate()?;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let bpart = cfg.part("backbone", file)?;
        let backbone = build_backbone(&bpart, &cfg.obs, &vb)?;
        let width = backbone.width();
        let epart = cfg.part("encoder", file)?;
        let encoder = HistoryEncoderPlugin::build(
            &epart,
            &EncoderCtx {
                vb: vb.pp("encoder"),
                out_dim: width,
                scales: norm.wrench_scales(),
            },
        )?;
        if encoder.token_dim() != width {
            return Err(Error::invalid(
                "encoder",
                format!(
                    "produces tokens of width {}, the backbone needs {width}",
                    encoder.token_dim()
                ),
            ));
        }
        let expert = ActionExpert::new(&cfg.expert, width, vb.pp("expert")).ctx("build expert")?;
        let residual =
            ResidualFlow::new(&cfg.expert, &cfg.obs, width, vb.clone()).ctx("build chunk head")?;
        let k = encoder.num_tokens();
        let forecast = if cfg.forecast.lambda > 0.0 && k > 0 {
            Some(
                Mlp::new(
                    k * width,
                    cfg.forecast.hidden,
                    cfg.forecast.horizon * 6,
                    vb.pp("forecast"),
                )
                .ctx("build forecast head")?,
            )
        } else {
            None
        };
        let contact = (cfg.contact.lambda > 0.0)
            .then(|| candle_nn::linear(width, 3, vb.pp("contact")))
            .transpose()
            .ctx("build contact head")?;
        Ok(IsrModel {
            cfg: cfg.clone(),
            norm: norm.clone(),
            varmap,
            device: device.clone(),
            encoder,
            backbone,
            expert,
            residual,
            forecast,
            contact,
        })
    }

    /// The config.
    pub fn config(&self) -> &IsrConfig {
        &self.cfg
    }
    /// The normalization statistics.
    pub fn norm(&self) -> &NormStats {
        &self.norm
    }
    /// The parameters.
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }
    /// The device.
    pub fn device(&self) -> &Device {
        &self.device
    }
    /// The history encoder.
    pub fn encoder(&self) -> &dyn HistoryEncoder {
        self.encoder.as_ref()
    }
    /// The action expert.
    pub fn expert(&self) -> &ActionExpert {
        &self.expert
    }
    /// Whether the forecast head is built (λ_F > 0 and K > 0).
    pub fn has_forecast(&self) -> bool {
        self.forecast.is_some()
    }
    /// Width of the CCE.
    pub fn cce_dim(&self) -> usize {
        self.backbone.width()
    }

    /// Force tokens `[B, K, D]` and the contextualized prefix.
    pub fn encode(
        &self,
        history: &HistoryTensors,
        inputs: &PrefixInputs,
        train: bool,
    ) -> candle_core::Result<(Tensor, Prefix)> {
        let tokens = self.encoder.forward(history, train)?;
        let prefix = self.backbone.prefix(inputs, &tokens, train)?;
        Ok((tokens, prefix))
    }

    /// CCE `[B, D]` = masked mean of the final prefix features.
    pub fn cce(prefix: &Prefix) -> candle_core::Result<Tensor> {
        masked_mean(&prefix.features, &prefix.mask)
    }

    /// Forecast `[B, H_F, 6]` (normalized wrench) from force tokens, if the head exists.
    pub fn forecast(&self, tokens: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let Some(head) = &self.forecast else {
            return Ok(None);
        };
        let b = tokens.dim(0)?;
        let flat = tokens.flatten_from(1)?;
        Ok(Some(head.forward(&flat)?.reshape((
            b,
            self.cfg.forecast.horizon,
            6,
        ))?))
    }

    /// The deterministic chunk `[B, H, 7]` (normalized) of residual flow
    /// ([`ResidualFlow::mean`]), if `expert.residual_scale > 0`.
    pub fn chunk_head(&self, prefix: &Prefix) -> candle_core::Result<Option<Tensor>> {
        self.residual.as_ref().map(|r| r.mean(prefix)).transpose()
    }

    /// The ISR training loss of a batch.
    pub fn loss(&self, batch: &Batch, noise: &FlowNoise) -> Result<Losses> {
        let (tokens, prefix) = self
            .encode(&batch.history, &batch.inputs, true)
            .ctx("encode")?;
        let kv = self.expert.prefix_kv(&prefix).ctx("prefix kv")?;
        let tau3 = noise
            .tau
            .reshape((noise.tau.dim(0).ctx("tau")?, 1, 1))
            .ctx("tau")?;
        // Residual flow: the head learns the chunk by MSE, the flow the scaled remainder.
        let (target, mean) =
            flow_target(self.residual.as_ref(), &prefix, &batch.actions).ctx("chunk head")?;
        let x = (noise.eps.broadcast_mul(&tau3)? + target.broadcast_mul(&(1.0 - &tau3)?)?)
            .ctx("x_tau")?;
        let u = (&noise.eps - &target).ctx("u")?;
        let v = self.expert.velocity(&x, &noise.tau, &kv).ctx("velocity")?;
        let flow = (v - u).ctx("flow")?.sqr()?.mean_all()?;
        let mut total = flow.clone();
        let mut ml = 0.0;
        if let Some(l) = mean {
            ml = l.to_scalar::<f32>()?;
            total = (total + l)?;
        }
        let mut fc = 0.0;
        if let Some(pred) = self.forecast(&tokens).ctx("forecast")? {
            let l = forecast_loss(&pred, &batch.future, &batch.future_mask).ctx("forecast loss")?;
            fc = l.to_scalar::<f32>()?;
            total = (total + (l * self.cfg.forecast.lambda)?)?;
        }
        let mut ct = 0.0;
        if let Some(head) = &self.contact {
            let pred = head.forward(&Self::cce(&prefix)?).ctx("contact head")?;
            let l = contact_loss(&pred, &batch.contact, &batch.contact_mask).ctx("contact loss")?;
            ct = l.to_scalar::<f32>()?;
            total = (total + (l * self.cfg.contact.lambda)?)?;
        }
        Ok(Losses {
            flow: flow.to_scalar::<f32>()?,
            forecast: fc,
            contact: ct,
            mean: ml,
            total,
        })
    }

    /// The next-contact head's prediction `[B, 3]` (m, world, relative to the current TCP
    /// position), if the head exists.
    pub fn predict_contact(
        &self,
        history: &HistoryTensors,
        inputs: &PrefixInputs,
    ) -> Result<Option<Tensor>> {
        let Some(head) = &self.contact else {
            return Ok(None);
        };
        let (_, prefix) = self.encode(history, inputs, false).ctx("encode")?;
        let pred = head.forward(&Self::cce(&prefix)?).ctx("contact head")?;
        Ok(Some(
            (pred * self.cfg.contact.scale_m).ctx("contact scale")?,
        ))
    }

    /// Decide: normalized actions `[B, H, 7]` from noise `eps [B, H, 7]`, and the CCE `[B, D]`.
    /// The prefix and its keys/values are computed once; only the expert runs per Euler step.
    pub fn act(
        &self,
        history: &HistoryTensors,
        inputs: &PrefixInputs,
        eps: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let (_, prefix) = self.encode(history, inputs, false).ctx("encode")?;
        let kv: PrefixKv = self.expert.prefix_kv(&prefix).ctx("prefix kv")?;
        let sample = self.expert.sample(eps, &kv).ctx("flow sampling")?;
        let a = decided(self.residual.as_ref(), &prefix, sample).ctx("residual flow")?;
        Ok((a, Self::cce(&prefix).ctx("cce")?))
    }
}
