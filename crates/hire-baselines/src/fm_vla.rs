//! `fm-vla`: force-based memory. A VAE pretrained to reconstruct force time series encodes
//! the wrench history into compact force-memory latents; these, plus a short state history,
//! enter the *action expert* as extra conditioning tokens (not the backbone prefix).
//!
//! Follows Li et al., "FM-VLA: force-based memory for vision-language-action models"
//! (arXiv 2607.18231). Simplified: the VLM is HIRE's small backbone (same sizes as the ISR);
//! the VAE is an MLP over fixed 5 s segments of the 25 Hz peak-pooled history (the paper's
//! memory bank of past interaction episodes becomes `memory_tokens` consecutive segments of
//! the causal 20 s window); the VAE is frozen after pretraining (its posterior means are the
//! memory). No Perceiver, no forecast, no executor.
//!
//! # How it works
//! 1. History: the 20 s causal window at 25 Hz (`peak-preserving`, the same resampling HIRE
//!    uses), normalized per force (N) / moment (N·m) scale, split into `S = memory_tokens`
//!    segments of `L = bins / S` bins; per bin `[w (6), valid (1)]`.
//! 2. VAE (pretraining, the first `vae_pretrain_share` of the budget's steps): segment
//!    `[7L]` → MLP → `(μ, log σ²) ∈ R^{2z}` → `z = μ + σ ε` → MLP → `[6L]`; loss = masked MSE
//!    of the valid bins + `kl_weight` · KL(q ‖ N(0, I)).
//! 3. Policy (the rest of the steps): memory tokens `Linear(μ_s) + e_s` `[B, S, D]`, state
//!    tokens `Linear(state_k) + e_k` `[B, K, D]` for the last `K = state_history` decision
//!    states (5 Hz: position and rotation relative to now, gripper, twist), a LayerNorm, then
//!    appended to the prefix *only in the action expert's cross-attention memory*.
//!
//! The state history of a training sample is its episode's previous reasoner samples; at run
//! time the reasoner keeps the states of its own previous decisions (reset per episode). Both
//! pad with the oldest state they have.

use crate::common::{
    base_isr_config, decision_noise, decode_chunk, flow_loss, flow_noise, load_vars, need_samples,
    normalize_wrench, optimizer_file, read_checkpoint, save_checkpoint, split_params, table,
    train_config, validated, vars_with_prefix, BackboneParams, CheckpointMeta, StepTrainer,
    BACKBONE_KEYS, CONFIG_FILE,
};
use crate::error::{Error, Result, TensorContext};
use crate::method::{BaselineMethod, LoadRequest, LoadedPolicy, TrainRequest};
use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{VarBuilder, VarMap};
use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_core::{
    Cce, HistoryTensors, Observation, Pose, Reasoner, ReasonerOutput, Resampler, Twist, WrenchLog,
};
use hire_isr::backbone::{
    Backbone, BackboneCtx, BackbonePlugin, ObsEncoding, Prefix, PrefixInputs,
};
use hire_isr::expert::ActionExpert;
use hire_isr::model::{Batch, FlowNoise};
use hire_isr::nn::{linear, masked_mean, LayerNorm, Linear};
use hire_isr::{IsrConfig, IsrDataset, NormStats};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::path::Path;

/// Checkpoint format tag.
pub const FORMAT: &str = "hire-baselines/fm-vla/1";
/// Checkpoint sub-directory.
pub const DIR: &str = "fm-vla";
/// Values per state-history entry.
pub const STATE_DIM: usize = 13;
/// Position scale of the state history (m): relative positions are divided by it.
pub const STATE_POS_SCALE: f64 = 0.05;
/// Rotation scale of the state history (rad).
pub const STATE_ROT_SCALE: f64 = 0.5;

// ----------------------------------------------------------------------------------------
// Config
// ----------------------------------------------------------------------------------------

/// `[policy.reasoner]` keys of `fm-vla` beyond the shared backbone keys.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FmVlaParams {
    /// Wrench-history window (s).
    pub history_s: f64,
    /// VAE latent size per memory token.
    pub vae_latent: usize,
    /// Memory tokens = history segments.
    pub memory_tokens: usize,
    /// Decision states in the state history.
    pub state_history: usize,
    /// Fraction of the budget's steps spent pretraining the VAE.
    #[serde(default = "default_vae_share")]
    pub vae_pretrain_share: f64,
    /// VAE hidden width.
    #[serde(default = "default_vae_hidden")]
    pub vae_hidden: usize,
    /// KL weight β.
    #[serde(default = "default_kl_weight")]
    pub vae_kl_weight: f64,
}

fn default_vae_share() -> f64 {
    0.2
}
fn default_vae_hidden() -> usize {
    256
}
fn default_kl_weight() -> f64 {
    0.01
}

/// The force VAE's sizes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VaeConfig {
    /// Segments of the history (= memory tokens).
    pub segments: usize,
    /// Bins per segment.
    pub segment_bins: usize,
    /// Latent size.
    pub latent: usize,
    /// Hidden width.
    pub hidden: usize,
    /// KL weight β.
    pub kl_weight: f64,
}

/// Everything that defines an FM-VLA model (stored in its checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FmVlaConfig {
    /// Backbone, observation, expert sizes and the history resampler/window.
    pub isr: IsrConfig,
    /// The force VAE.
    pub vae: VaeConfig,
    /// Decision states in the state history.
    pub state_history: usize,
    /// Fraction of the steps that pretrain the VAE.
    pub vae_share: f64,
}

impl FmVlaConfig {
    /// From `[policy.reasoner]`.
    pub fn from_part(part: &PartConfig, seed: u64) -> hire_core::Result<Self> {
        let (bp, p): (BackboneParams, FmVlaParams) = split_params(part, &BACKBONE_KEYS)?;
        let mut isr = base_isr_config(&bp, seed);
        isr.window_s = p.history_s;
        isr.encoder = table("type = \"none\"");
        isr.forecast.lambda = 0.0;
        let isr = validated(isr, part)?;
        let bins = isr.num_bins().map_err(|e| part.error(e.to_string()))?;
        if p.memory_tokens == 0 || !bins.is_multiple_of(p.memory_tokens) {
            return Err(part.error(format!(
                "memory_tokens = {} must divide the {bins} history bins ({} s at 25 Hz)",
                p.memory_tokens, p.history_s
            )));
        }
        let cfg = FmVlaConfig {
            vae: VaeConfig {
                segments: p.memory_tokens,
                segment_bins: bins / p.memory_tokens,
                latent: p.vae_latent,
                hidden: p.vae_hidden,
                kl_weight: p.vae_kl_weight,
            },
            state_history: p.state_history,
            vae_share: p.vae_pretrain_share,
            isr,
        };
        cfg.validate().map_err(|e| part.error(e.to_string()))?;
        Ok(cfg)
    }

    /// A tiny model on [`IsrConfig::tiny`] sizes (tests): 4 s history, 4 memory tokens.
    pub fn tiny() -> Self {
        let mut isr = IsrConfig::tiny();
        isr.encoder = table("type = \"none\"");
        isr.forecast.lambda = 0.0;
        FmVlaConfig {
            vae: VaeConfig {
                segments: 4,
                segment_bins: 25,
                latent: 8,
                hidden: 64,
                kl_weight: 0.01,
            },
            state_history: 3,
            vae_share: 0.2,
            isr,
        }
    }

    /// Check sizes.
    pub fn validate(&self) -> Result<()> {
        self.isr.validate()?;
        let v = &self.vae;
        if v.segments == 0 || v.segment_bins == 0 || v.latent == 0 || v.hidden == 0 {
            return Err(Error::invalid(
                "fm-vla vae",
                "memory_tokens, segment bins, vae_latent and vae_hidden must be ≥ 1",
            ));
        }
        if self.isr.num_bins()? != v.segments * v.segment_bins {
            return Err(Error::invalid(
                "fm-vla vae",
                format!(
                    "{} segments × {} bins do not cover the {} history bins",
                    v.segments,
                    v.segment_bins,
                    self.isr.num_bins()?
                ),
            ));
        }
        if v.kl_weight.is_nan() || v.kl_weight < 0.0 {
            return Err(Error::invalid("fm-vla vae_kl_weight", "must be ≥ 0"));
        }
        if self.state_history == 0 {
            return Err(Error::invalid("fm-vla state_history", "must be ≥ 1"));
        }
        if !(self.vae_share > 0.0 && self.vae_share < 1.0) {
            return Err(Error::invalid(
                "fm-vla vae_pretrain_share",
                format!("{}: must be in (0, 1)", self.vae_share),
            ));
        }
        Ok(())
    }

    /// `(vae_steps, policy_steps)` of a budget of `steps` optimizer steps.
    pub fn split_steps(&self, steps: usize) -> (usize, usize) {
        let vae = ((steps as f64 * self.vae_share).round() as usize).max(1);
        (vae, steps.saturating_sub(vae).max(1))
    }
}

// ----------------------------------------------------------------------------------------
// VAE
// ----------------------------------------------------------------------------------------

/// The force-time-series VAE (see the module docs).
#[derive(Debug, Clone)]
pub struct ForceVae {
    cfg: VaeConfig,
    enc1: Linear,
    enc2: Linear,
    dec1: Linear,
    dec2: Linear,
}

/// The VAE losses of one batch.
pub struct VaeLosses {
    /// `recon + β KL` (differentiable).
    pub total: Tensor,
    /// Masked reconstruction MSE.
    pub recon: f32,
    /// KL per segment.
    pub kl: f32,
}

impl ForceVae {
    /// Build under `vb`.
    pub fn new(cfg: &VaeConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let l = cfg.segment_bins;
        Ok(ForceVae {
            enc1: linear(7 * l, cfg.hidden, vb.pp("enc1"))?,
            enc2: linear(cfg.hidden, 2 * cfg.latent, vb.pp("enc2"))?,
            dec1: linear(cfg.latent, cfg.hidden, vb.pp("dec1"))?,
            dec2: linear(cfg.hidden, 6 * l, vb.pp("dec2"))?,
            cfg: cfg.clone(),
        })
    }

    /// Segments of a history: input `[B·S, 7L]`, normalized target `[B·S, L, 6]`, mask
    /// `[B·S, L]`.
    pub fn segments(
        &self,
        h: &HistoryTensors,
        norm: &NormStats,
    ) -> candle_core::Result<(Tensor, Tensor, Tensor)> {
        let (b, t, _) = h.wrench.dims3()?;
        let (s, l) = (self.cfg.segments, self.cfg.segment_bins);
        if t != s * l {
            candle_core::bail!("fm-vla vae: history has {t} bins, the VAE needs {s} × {l}");
        }
        let m = h.mask.reshape((b * s, l))?;
        let w = normalize_wrench(&h.wrench, norm)?
            .reshape((b * s, l, 6))?
            .broadcast_mul(&m.unsqueeze(D::Minus1)?)?;
        let x = Tensor::cat(&[&w, &m.unsqueeze(D::Minus1)?], D::Minus1)?.reshape((b * s, 7 * l))?;
        Ok((x, w, m))
    }

    /// Posterior `(μ, log σ²)`, each `[N, z]`, of inputs `[N, 7L]`.
    pub fn encode(&self, x: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
        let y = self.enc2.forward(&self.enc1.forward(x)?.silu()?)?;
        let z = self.cfg.latent;
        Ok((y.narrow(1, 0, z)?, y.narrow(1, z, z)?.clamp(-8.0, 8.0)?))
    }

    /// Reconstruction `[N, L, 6]` of latents `[N, z]`.
    pub fn decode(&self, z: &Tensor) -> candle_core::Result<Tensor> {
        let n = z.dim(0)?;
        self.dec2
            .forward(&self.dec1.forward(z)?.silu()?)?
            .reshape((n, self.cfg.segment_bins, 6))
    }

    /// The VAE loss with reparameterization noise `eps [B·S, z]`.
    pub fn loss(&self, h: &HistoryTensors, norm: &NormStats, eps: &Tensor) -> Result<VaeLosses> {
        let (x, target, mask) = self.segments(h, norm).ctx("vae segments")?;
        let (mu, logvar) = self.encode(&x).ctx("vae encode")?;
        let z = (&mu + (logvar.clone() * 0.5)?.exp()?.mul(eps)?)?;
        let rec = self.decode(&z).ctx("vae decode")?;
        let se = (rec - target)?.sqr()?.sum(D::Minus1)?; // [N, L]
        let recon = ((se * &mask)?.sum_all()? / ((mask.sum_all()? * 6.0)? + 1e-6)?)?;
        let kl = ((((logvar.exp()? + mu.sqr()?)? - &logvar)? - 1.0)? * 0.5)?
            .sum(D::Minus1)?
            .mean_all()?;
        let total = (&recon + (&kl * self.cfg.kl_weight)?)?;
        Ok(VaeLosses {
            recon: recon.to_scalar::<f32>()?,
            kl: kl.to_scalar::<f32>()?,
            total,
        })
    }

    /// Force memory: posterior means `[B, S, z]` (no gradient: the VAE is frozen).
    pub fn memory(&self, h: &HistoryTensors, norm: &NormStats) -> candle_core::Result<Tensor> {
        let b = h.wrench.dim(0)?;
        let (x, _, _) = self.segments(h, norm)?;
        let (mu, _) = self.encode(&x)?;
        mu.detach().reshape((b, self.cfg.segments, self.cfg.latent))
    }
}

// ----------------------------------------------------------------------------------------
// State history
// ----------------------------------------------------------------------------------------

/// One decision's robot state as the state history stores it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateEntry {
    /// TCP pose, world ← tcp.
    pub pose: Pose,
    /// TCP twist (world frame).
    pub twist: Twist,
    /// Gripper opening (0..1).
    pub gripper: f64,
}

impl StateEntry {
    /// The state of an observation.
    pub fn of(obs: &Observation) -> Self {
        StateEntry {
            pose: obs.tcp_pose,
            twist: obs.tcp_twist,
            gripper: obs.gripper,
        }
    }
}

/// Features `[K, 13]` of the last `k` states (oldest first, the newest is `states.last()`):
/// position relative to the newest / 0.05 m, rotation relative to the newest (axis-angle)
/// / 0.5 rad, gripper, twist (m/s, rad/s). Padded at the front with the oldest state.
pub fn state_features(states: &[StateEntry], k: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(k * STATE_DIM);
    let Some(now) = states.last() else {
        return vec![0.0; k * STATE_DIM];
    };
    let inv = now.pose.rotation.inverse();
    let n = states.len();
    for i in 0..k {
        // Entry i of k is `k - 1 - i` decisions before now.
        let back = k - 1 - i;
        let s = &states[n.saturating_sub(1 + back)];
        let dp = (s.pose.translation.vector - now.pose.translation.vector) / STATE_POS_SCALE;
        let dr = (s.pose.rotation * inv).scaled_axis() / STATE_ROT_SCALE;
        let tw = s.twist.as_vector();
        let vals = [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z, s.gripper]
            .into_iter()
            .chain(tw.iter().copied());
        out.extend(vals.map(|x| if x.is_finite() { x as f32 } else { 0.0 }));
    }
    out
}

/// Reasoner samples with their episode's earlier decision states, aligned with an
/// [`IsrDataset`]'s indices.
pub struct FmVlaData {
    data: IsrDataset,
    items: Vec<(usize, usize)>,
}

impl FmVlaData {
    /// Index the demos (the same samples [`IsrDataset::new`] keeps).
    pub fn new(episodes: &[Episode]) -> Result<Self> {
        let data = need_samples(episodes, "fm-vla")?;
        let items: Vec<(usize, usize)> = data
            .episodes()
            .iter()
            .enumerate()
            .flat_map(|(ei, e)| {
                e.reasoner
                    .iter()
                    .enumerate()
                    .filter(|(_, s)| !s.target.actions.is_empty())
                    .map(move |(si, _)| (ei, si))
            })
            .collect();
        let aligned = items.len() == data.len()
            && items.iter().enumerate().all(|(i, (ei, si))| {
                data.sample(i)
                    .is_some_and(|(s, _)| std::ptr::eq(s, &data.episodes()[*ei].reasoner[*si]))
            });
        if !aligned {
            return Err(Error::invalid(
                "fm-vla dataset",
                "the state-history index does not match the ISR dataset's samples",
            ));
        }
        Ok(FmVlaData { data, items })
    }

    /// The ISR dataset.
    pub fn isr(&self) -> &IsrDataset {
        &self.data
    }

    /// State-history features `[B, K, 13]` of samples `idx`.
    pub fn states(&self, idx: &[usize], k: usize, device: &Device) -> Result<Tensor> {
        let mut v = Vec::with_capacity(idx.len() * k * STATE_DIM);
        for &i in idx {
            let (ei, si) = *self.items.get(i).ok_or_else(|| {
                Error::invalid(
                    "batch",
                    format!("sample {i} out of range ({})", self.items.len()),
                )
            })?;
            let ep = &self.data.episodes()[ei];
            let lo = si.saturating_sub(k - 1);
            let states: Vec<StateEntry> = ep.reasoner[lo..=si]
                .iter()
                .map(|s| StateEntry::of(&s.obs))
                .collect();
            v.extend(state_features(&states, k));
        }
        Ok(Tensor::from_vec(v, (idx.len(), k, STATE_DIM), device)?)
    }
}

// ----------------------------------------------------------------------------------------
// Model
// ----------------------------------------------------------------------------------------

/// The losses of one policy batch.
pub struct FmVlaLosses {
    /// `L_flow` (differentiable).
    pub total: Tensor,
    /// `L_flow`.
    pub flow: f32,
}

/// The FM-VLA network with its parameters (`vae.*` pretrained, the rest trained after).
pub struct FmVlaModel {
    cfg: FmVlaConfig,
    norm: NormStats,
    varmap: VarMap,
    device: Device,
    vae: ForceVae,
    backbone: Box<dyn Backbone>,
    mem_proj: Linear,
    mem_pos: Tensor,
    state_proj: Linear,
    state_pos: Tensor,
    cond_ln: LayerNorm,
    expert: ActionExpert,
}

/// Name prefix of the VAE's parameters.
pub const VAE_PREFIX: &str = "vae.";

impl FmVlaModel {
    /// A freshly initialized model (parameters seeded by `cfg.isr.seed`).
    pub fn new(cfg: &FmVlaConfig, norm: &NormStats, device: &Device) -> Result<Self> {
        let m = Self::build(cfg, norm, device)?;
        hire_isr::nn::seeded_init(&m.varmap, cfg.isr.seed).ctx("seeded init")?;
        Ok(m)
    }

    /// The structure (parameters unset).
    pub fn build(cfg: &FmVlaConfig, norm: &NormStats, device: &Device) -> Result<Self> {
        cfg.validate()?;
        norm.validate()?;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let backbone = BackbonePlugin::build(
            &cfg.isr.part("backbone", "<fm-vla config>")?,
            &BackboneCtx {
                vb: vb.pp("backbone"),
                obs: &cfg.isr.obs,
            },
        )?;
        let d = backbone.width();
        let init = candle_nn::Init::Randn {
            mean: 0.0,
            stdev: 0.02,
        };
        Ok(FmVlaModel {
            vae: ForceVae::new(&cfg.vae, vb.pp("vae")).ctx("vae")?,
            mem_proj: linear(cfg.vae.latent, d, vb.pp("mem_proj")).ctx("memory projection")?,
            mem_pos: vb
                .get_with_hints((cfg.vae.segments, d), "mem_pos", init)
                .ctx("memory positions")?,
            state_proj: linear(STATE_DIM, d, vb.pp("state_proj")).ctx("state projection")?,
            state_pos: vb
                .get_with_hints((cfg.state_history, d), "state_pos", init)
                .ctx("state positions")?,
            cond_ln: LayerNorm::new(d, vb.pp("cond_ln")).ctx("conditioning norm")?,
            expert: ActionExpert::new(&cfg.isr.expert, d, vb.pp("expert")).ctx("expert")?,
            backbone,
            cfg: cfg.clone(),
            norm: norm.clone(),
            varmap,
            device: device.clone(),
        })
    }

    /// The config.
    pub fn config(&self) -> &FmVlaConfig {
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
    /// The VAE.
    pub fn vae(&self) -> &ForceVae {
        &self.vae
    }

    /// The VAE's parameters.
    pub fn vae_vars(&self) -> Vec<(String, candle_core::Var)> {
        vars_with_prefix(&self.varmap, &[VAE_PREFIX])
    }

    /// Every parameter but the VAE's (and the backbone's force-type embedding, which only
    /// marks force tokens inside the prefix: FM-VLA's force memory enters the expert instead).
    pub fn policy_vars(&self) -> Vec<(String, candle_core::Var)> {
        hire_isr::nn::named_vars(&self.varmap)
            .into_iter()
            .filter(|(n, _)| !n.starts_with(VAE_PREFIX) && n != "backbone.force_type")
            .collect()
    }

    /// The backbone prefix and the expert's conditioning memory (prefix + force-memory and
    /// state tokens).
    pub fn context(
        &self,
        history: &HistoryTensors,
        inputs: &PrefixInputs,
        states: &Tensor,
        train: bool,
    ) -> candle_core::Result<(Prefix, Prefix)> {
        let b = inputs.state.dim(0)?;
        let d = self.backbone.width();
        let none = Tensor::zeros((b, 0, d), DType::F32, &self.device)?;
        let prefix = self.backbone.prefix(inputs, &none, train)?;
        let mem = self
            .mem_proj
            .forward(&self.vae.memory(history, &self.norm)?)?
            .broadcast_add(&self.mem_pos)?;
        let st = self
            .state_proj
            .forward(states)?
            .broadcast_add(&self.state_pos)?;
        let cond = self.cond_ln.forward(&Tensor::cat(&[mem, st], 1)?)?;
        let n = cond.dim(1)?;
        let ones = Tensor::ones((b, n), DType::F32, &self.device)?;
        let memory = Prefix {
            features: Tensor::cat(&[&prefix.features, &cond], 1)?,
            mask: Tensor::cat(&[&prefix.mask, &ones], 1)?,
        };
        Ok((prefix, memory))
    }

    /// The policy loss of a batch with state histories `states [B, K, 13]`.
    pub fn loss(&self, batch: &Batch, states: &Tensor, noise: &FlowNoise) -> Result<FmVlaLosses> {
        let (_, memory) = self
            .context(&batch.history, &batch.inputs, states, true)
            .ctx("context")?;
        let kv = self.expert.prefix_kv(&memory).ctx("expert kv")?;
        let flow = flow_loss(&self.expert, &kv, None, &batch.actions, noise).ctx("flow loss")?;
        Ok(FmVlaLosses {
            flow: flow.to_scalar::<f32>()?,
            total: flow,
        })
    }

    /// Normalized actions `[B, H, 7]` from noise `eps` and the CCE `[B, D]`.
    pub fn act(
        &self,
        history: &HistoryTensors,
        inputs: &PrefixInputs,
        states: &Tensor,
        eps: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let (prefix, memory) = self
            .context(history, inputs, states, false)
            .ctx("context")?;
        let kv = self.expert.prefix_kv(&memory).ctx("expert kv")?;
        let a = self.expert.sample(eps, &kv).ctx("flow sampling")?;
        let cce = masked_mean(&prefix.features, &prefix.mask).ctx("cce")?;
        Ok((a, cce))
    }

    /// Save into `dir` with the given phase progress and optimizer states.
    pub fn save(
        &self,
        dir: &Path,
        progress: BTreeMap<String, usize>,
        opts: &[(&str, &StepTrainer)],
    ) -> Result<()> {
        let meta = CheckpointMeta {
            format: FORMAT.into(),
            model: self.cfg.clone(),
            norm: self.norm.clone(),
            progress,
        };
        save_checkpoint(dir, &meta, &self.varmap, opts)
    }

    /// Load from `dir`; with `expected`, the stored config must equal it.
    pub fn load(
        dir: &Path,
        expected: Option<&FmVlaConfig>,
        device: &Device,
    ) -> Result<(Self, CheckpointMeta<FmVlaConfig>)> {
        let meta = read_checkpoint(dir, FORMAT, expected)?;
        let m = Self::build(&meta.model, &meta.norm, device)?;
        load_vars(&m.varmap, dir)?;
        Ok((m, meta))
    }
}

// ----------------------------------------------------------------------------------------
// Training
// ----------------------------------------------------------------------------------------

fn vae_noise(rng: &mut ChaCha8Rng, n: usize, z: usize, device: &Device) -> Result<Tensor> {
    let v: Vec<f32> = (0..n * z)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    Ok(Tensor::from_vec(v, (n, z), device)?)
}

/// One VAE pretraining step's loss on samples `idx` (noise from `rng`).
pub fn vae_step_loss(
    model: &FmVlaModel,
    data: &FmVlaData,
    idx: &[usize],
    resampler: &dyn Resampler,
    rng: &mut ChaCha8Rng,
) -> Result<VaeLosses> {
    let cfg = &model.cfg;
    let batch = data
        .isr()
        .batch(idx, &cfg.isr, resampler, &model.norm, &model.device)?;
    let eps = vae_noise(
        rng,
        idx.len() * cfg.vae.segments,
        cfg.vae.latent,
        &model.device,
    )?;
    model.vae.loss(&batch.history, &model.norm, &eps)
}

/// Train an FM-VLA model: VAE pretraining, then the policy, `steps` optimizer steps in all
/// (split by `vae_share`), checkpointing into `dir` and resuming from a checkpoint there.
pub fn train_fm_vla(
    cfg: &FmVlaConfig,
    episodes: &[Episode],
    budget: &crate::method::Budget,
    steps: usize,
    seed: u64,
    progress: bool,
    dir: &Path,
) -> Result<FmVlaModel> {
    let device = Device::Cpu;
    let data = FmVlaData::new(episodes)?;
    let (model, mut prog) = if dir.join(CONFIG_FILE).exists() {
        let (m, meta) = FmVlaModel::load(dir, Some(cfg), &device)?;
        (m, meta.progress)
    } else {
        let norm = data.isr().stats(&cfg.isr);
        (FmVlaModel::new(cfg, &norm, &device)?, BTreeMap::new())
    };
    let resampler = cfg.isr.build_resampler()?;
    let (vae_steps, policy_steps) = cfg.split_steps(steps);
    // Phase 1: VAE pretraining (reconstruct the force segments).
    let mut vcfg = train_config(budget, vae_steps, seed, progress);
    vcfg.warmup_steps = (vae_steps / 10).max(1);
    let mut vt = StepTrainer::new(model.vae_vars(), vcfg, "vae")?;
    let done = prog.get("vae").copied().unwrap_or(0);
    if done > 0 {
        vt.restore(&dir.join(optimizer_file("vae")), done)?;
    }
    let bar = vt.progress_bar("FM-VLA VAE");
    while !vt.done() {
        let mut rng = vt.rng();
        let idx = vt.batch_indices(&mut rng, data.isr().len());
        let l = vae_step_loss(&model, &data, &idx, resampler.as_ref(), &mut rng)?;
        vt.apply(&l.total)?;
        bar.set_message(format!("recon {:.4} kl {:.3}", l.recon, l.kl));
        bar.inc(1);
        if vt.checkpoint_due() {
            prog.insert("vae".into(), vt.step());
            model.save(dir, prog.clone(), &[("vae", &vt)])?;
        }
    }
    bar.finish_and_clear();
    prog.insert("vae".into(), vt.step());
    // Phase 2: the policy, with the VAE frozen.
    let pcfg = train_config(budget, policy_steps, seed, progress);
    let mut pt = StepTrainer::new(model.policy_vars(), pcfg, "policy")?;
    let done = prog.get("policy").copied().unwrap_or(0);
    if done > 0 {
        pt.restore(&dir.join(optimizer_file("policy")), done)?;
    }
    let bar = pt.progress_bar("FM-VLA policy");
    let k = cfg.state_history;
    while !pt.done() {
        let mut rng = pt.rng();
        let idx = pt.batch_indices(&mut rng, data.isr().len());
        let batch = data
            .isr()
            .batch(&idx, &cfg.isr, resampler.as_ref(), &model.norm, &device)?;
        let states = data.states(&idx, k, &device)?;
        let noise = flow_noise(&mut rng, idx.len(), &cfg.isr.expert, &device)?;
        let l = model.loss(&batch, &states, &noise)?;
        pt.apply(&l.total)?;
        bar.set_message(format!("flow {:.4}", l.flow));
        bar.inc(1);
        if pt.checkpoint_due() {
            prog.insert("policy".into(), pt.step());
            model.save(dir, prog.clone(), &[("policy", &pt)])?;
        }
    }
    bar.finish_and_clear();
    prog.insert("policy".into(), pt.step());
    model.save(dir, prog, &[("policy", &pt)])?;
    Ok(model)
}

// ----------------------------------------------------------------------------------------
// Reasoner and method
// ----------------------------------------------------------------------------------------

/// The FM-VLA model as a [`Reasoner`]; keeps the states of its previous decisions.
pub struct FmVlaReasoner {
    model: FmVlaModel,
    resampler: Box<dyn Resampler>,
    states: VecDeque<StateEntry>,
    seed: u64,
    rng: ChaCha8Rng,
}

impl FmVlaReasoner {
    /// Wrap a model; `seed` seeds the flow noise (reset by [`Reasoner::reset`]).
    pub fn new(model: FmVlaModel, seed: u64) -> Result<Self> {
        let resampler = model.cfg.isr.build_resampler()?;
        Ok(FmVlaReasoner {
            model,
            resampler,
            states: VecDeque::new(),
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// One decision (appends the observation's state to the history first).
    pub fn decide(&mut self, obs: &Observation, log: &WrenchLog) -> Result<ReasonerOutput> {
        let k = self.model.cfg.state_history;
        self.states.push_back(StateEntry::of(obs));
        while self.states.len() > k {
            self.states.pop_front();
        }
        let cfg = &self.model.cfg.isr;
        let dev = &self.model.device;
        let h = self.resampler.resample(log, obs.t, cfg.window());
        let hist = HistoryTensors::from_histories(&[&h], dev)?;
        let enc = ObsEncoding::from_observation(obs, &cfg.obs)?;
        let inputs = PrefixInputs::from_encodings(&[&enc], dev)?;
        let st: Vec<StateEntry> = self.states.iter().copied().collect();
        let states = Tensor::from_vec(state_features(&st, k), (1, k, STATE_DIM), dev)?;
        let eps = decision_noise(&mut self.rng, &cfg.expert, dev)?;
        let (a, cce) = self.model.act(&hist, &inputs, &states, &eps)?;
        Ok(ReasonerOutput {
            chunk: decode_chunk(obs, &a, &self.model.norm, &cfg.expert)?,
            cce: Cce {
                t: obs.t,
                data: cce.flatten_all()?.to_vec1()?,
            },
        })
    }
}

impl Reasoner for FmVlaReasoner {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        self.decide(obs, log).map_err(Into::into)
    }
    fn reset(&mut self) {
        self.rng = ChaCha8Rng::seed_from_u64(self.seed);
        self.states.clear();
    }
}

fn config_of(parts: &BTreeMap<String, PartConfig>, seed: u64) -> hire_core::Result<FmVlaConfig> {
    let part = parts.get("reasoner").ok_or_else(|| {
        hire_core::Error::invalid("method config", "`[policy.reasoner]` is missing")
    })?;
    FmVlaConfig::from_part(part, seed)
}

/// The `fm-vla` baseline (see the module docs).
pub struct FmVlaMethod;

impl BaselineMethod for FmVlaMethod {
    fn check(&self, parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<()> {
        config_of(parts, 0).map(|_| ())
    }

    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        let cfg = config_of(req.parts, req.seed)?;
        train_fm_vla(
            &cfg,
            req.episodes,
            &req.budget,
            req.budget.steps,
            req.seed,
            req.progress,
            &req.dir.join(DIR),
        )?;
        Ok(())
    }

    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        let cfg = config_of(req.parts, req.seed)?;
        let (model, _) = FmVlaModel::load(&req.dir.join(DIR), Some(&cfg), &Device::Cpu)?;
        Ok(LoadedPolicy {
            reasoner: Box::new(FmVlaReasoner::new(model, req.seed)?),
            executor: None,
        })
    }
}

crate::register_method!(
    "fm-vla",
    "FM-VLA: pretrained force VAE memory latents + state history as action-expert tokens",
    |_| Ok(Box::new(FmVlaMethod))
);
