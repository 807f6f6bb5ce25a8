//! `forcevla`: the current wrench fused *after* the vision–language prefix by a
//! mixture-of-experts block whose output is added to the action expert (late fusion).
//!
//! Follows Yu et al., "ForceVLA: Enhancing VLA Models with a Force-aware MoE for Contact-rich
//! Manipulation" (FVLMoE). Simplified: the π0 PaliGemma VLM is HIRE's small backbone (same
//! sizes as the ISR); one fusion block (self-attention + MoE FFN) instead of the paper's
//! stack; the fused context is pooled (masked mean) and added to every action token's final
//! hidden state of the expert; the expert itself cross-attends to the force-free prefix.
//!
//! # How it works
//! 1. The backbone contextualizes vision, language and state tokens (no force tokens).
//! 2. The newest wrench sample (`decimate` over the last 40 ms), normalized per force/moment
//!    scale, becomes one token `Linear(6 → D)`.
//! 3. Fusion block over `[prefix; force token]`: `x + SelfAttn(LN x)`, then
//!    `x + MoE(LN x)` with `E` expert FFNs (default 4) and a softmax router; each token goes to
//!    its top-`k` experts (default 1). With `k = 1` the expert output is weighted by its router
//!    probability (Switch Transformer), with `k ≥ 2` by the probabilities renormalized over the
//!    chosen experts; a Switch load-balancing loss `α · E · Σ_e f_e P_e` keeps experts in use.
//! 4. Late fusion: `Linear(masked_mean(fused))` `[B, 1, D]` is added to the action expert's
//!    final hidden states ([`ActionExpert::velocity_te_late`]).
//!
//! Shapes: prefix `[B, P, D]`, force token `[B, 1, D]`, router probabilities `[B, P + 1, E]`.

use crate::common::{
    base_isr_config, decision_noise, decode_chunk, flow_loss, flow_noise, load_vars, need_samples,
    newest_wrench, optimizer_file, read_checkpoint, save_checkpoint, split_params, table,
    train_config, validated, BackboneParams, CheckpointMeta, StepTrainer, BACKBONE_KEYS,
    CONFIG_FILE,
};
use crate::error::{Error, Result, TensorContext};
use crate::method::{BaselineMethod, LoadRequest, LoadedPolicy, TrainRequest};
use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{VarBuilder, VarMap};
use hire_core::config::PartConfig;
use hire_core::{Cce, HistoryTensors, Observation, Reasoner, ReasonerOutput, Resampler, WrenchLog};
use hire_isr::backbone::{
    Backbone, BackboneCtx, BackbonePlugin, ObsEncoding, Prefix, PrefixInputs,
};
use hire_isr::expert::ActionExpert;
use hire_isr::model::{Batch, FlowNoise};
use hire_isr::nn::{linear, masked_mean, softmax, KeyMask, LayerNorm, Linear, Mlp, SelfAttention};
use hire_isr::{IsrConfig, NormStats};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Checkpoint format tag.
pub const FORMAT: &str = "hire-baselines/forcevla/1";
/// Checkpoint sub-directory.
pub const DIR: &str = "forcevla";
/// The backbone parameter ForceVLA does not use (no force tokens in the prefix).
pub const UNUSED_FORCE_TYPE: &str = "backbone.force_type";

// ----------------------------------------------------------------------------------------
// Mixture of experts
// ----------------------------------------------------------------------------------------

/// The router's decision for a batch of tokens.
#[derive(Debug, Clone)]
pub struct Routing {
    /// Router probabilities `[.., E]` (softmax: each row sums to 1).
    pub probs: Tensor,
    /// Which experts each token goes to `[.., E]` (0/1, `k` ones per row; no gradient).
    pub selected: Tensor,
    /// Combination weights `[.., E]` (zero off the selected experts).
    pub weights: Tensor,
    /// Experts per token.
    pub top_k: usize,
}

/// A mixture-of-experts FFN: a linear router, `E` expert MLPs (`D → hidden → D`), top-`k`
/// dispatch (see the module docs for the weighting).
#[derive(Debug, Clone)]
pub struct MoeFfn {
    gate: Linear,
    experts: Vec<Mlp>,
    top_k: usize,
}

impl MoeFfn {
    /// `experts` experts of width `dim` with `hidden` hidden units, `top_k` per token.
    pub fn new(
        dim: usize,
        hidden: usize,
        experts: usize,
        top_k: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        if experts == 0 || top_k == 0 || top_k > experts {
            candle_core::bail!("moe: need 1 ≤ top_k = {top_k} ≤ experts = {experts}");
        }
        Ok(MoeFfn {
            gate: linear(dim, experts, vb.pp("gate"))?,
            experts: (0..experts)
                .map(|e| Mlp::new(dim, hidden, dim, vb.pp(format!("expert{e}"))))
                .collect::<candle_core::Result<_>>()?,
            top_k,
        })
    }

    /// Number of experts.
    pub fn num_experts(&self) -> usize {
        self.experts.len()
    }

    /// Route tokens `z [.., D]`.
    pub fn route(&self, z: &Tensor) -> candle_core::Result<Routing> {
        let probs = softmax(&self.gate.forward(z)?)?;
        let e = self.experts.len();
        let dims = probs.dims().to_vec();
        let flat: Vec<f32> = probs.detach().flatten_all()?.to_vec1()?;
        let mut sel = vec![0f32; flat.len()];
        for (row, out) in flat.chunks(e).zip(sel.chunks_mut(e)) {
            let mut order: Vec<usize> = (0..e).collect();
            order.sort_by(|a, b| row[*b].total_cmp(&row[*a]).then(a.cmp(b)));
            for &i in &order[..self.top_k] {
                out[i] = 1.0;
            }
        }
        let selected = Tensor::from_vec(sel, dims.as_slice(), probs.device())?;
        let masked = (&probs * &selected)?;
        let weights = if self.top_k == 1 {
            masked
        } else {
            let s = (masked.sum_keepdim(D::Minus1)? + 1e-9)?;
            masked.broadcast_div(&s)?
        };
        Ok(Routing {
            probs,
            selected,
            weights,
            top_k: self.top_k,
        })
    }

    /// `Σ_e w_e · expert_e(z)` and the routing.
    pub fn forward(&self, z: &Tensor) -> candle_core::Result<(Tensor, Routing)> {
        let r = self.route(z)?;
        let mut out: Option<Tensor> = None;
        for (i, ex) in self.experts.iter().enumerate() {
            let w = r.weights.narrow(D::Minus1, i, 1)?;
            let y = ex.forward(z)?.broadcast_mul(&w)?;
            out = Some(match out {
                None => y,
                Some(o) => (o + y)?,
            });
        }
        let out = out.ok_or_else(|| candle_core::Error::Msg("moe: no experts".into()))?;
        Ok((out, r))
    }
}

/// Switch Transformer load-balancing loss over valid tokens: `E · Σ_e f_e P_e` with `f_e` the
/// fraction of tokens whose top choice is `e` (no gradient) and `P_e` the mean router
/// probability of `e`. Equals 1 for perfectly balanced routing. `mask [B, N]`.
pub fn load_balance_loss(r: &Routing, mask: &Tensor) -> candle_core::Result<Tensor> {
    let e = r.probs.dim(D::Minus1)?;
    let m = mask.unsqueeze(D::Minus1)?;
    let n = (mask.sum_all()? + 1e-6)?;
    let p = r.probs.broadcast_mul(&m)?.sum((0, 1))?.broadcast_div(&n)?; // [E]
    let f = (r
        .selected
        .broadcast_mul(&m)?
        .sum((0, 1))?
        .broadcast_div(&n)?
        / r.top_k as f64)?
        .detach();
    (p * f)?.sum_all()? * e as f64
}

/// The fusion block: `x + SelfAttn(LN x)`, then `x + MoE(LN x)`.
#[derive(Debug, Clone)]
pub struct FusionBlock {
    ln1: LayerNorm,
    attn: SelfAttention,
    ln2: LayerNorm,
    moe: MoeFfn,
}

impl FusionBlock {
    /// Width `dim`, `heads` heads, MoE of `experts` FFNs (`dim · ffn_mult` hidden), `top_k`.
    pub fn new(
        dim: usize,
        heads: usize,
        ffn_mult: usize,
        experts: usize,
        top_k: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        Ok(FusionBlock {
            ln1: LayerNorm::new(dim, vb.pp("ln1"))?,
            attn: SelfAttention::new(dim, heads, vb.pp("attn"))?,
            ln2: LayerNorm::new(dim, vb.pp("ln2"))?,
            moe: MoeFfn::new(dim, dim * ffn_mult, experts, top_k, vb.pp("moe"))?,
        })
    }

    /// Fuse `x [B, N, D]` with key mask `mask [B, N]`.
    pub fn forward(&self, x: &Tensor, mask: &Tensor) -> candle_core::Result<(Tensor, Routing)> {
        let km = KeyMask::new(mask)?;
        let x = (x + self.attn.forward(&self.ln1.forward(x)?, Some(&km))?)?;
        let (y, r) = self.moe.forward(&self.ln2.forward(&x)?)?;
        Ok(((x + y)?, r))
    }
}

// ----------------------------------------------------------------------------------------
// Model
// ----------------------------------------------------------------------------------------

/// `[policy.reasoner]` keys of `forcevla` beyond the shared backbone keys.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceVlaParams {
    /// MoE experts.
    #[serde(default = "default_experts")]
    pub experts: usize,
    /// Experts per token.
    #[serde(default = "default_top_k")]
    pub top_k: usize,
    /// Expert FFN hidden = width · this.
    #[serde(default = "default_ffn_mult")]
    pub expert_ffn_mult: usize,
    /// Weight α of the load-balancing loss.
    #[serde(default = "default_aux")]
    pub balance_weight: f64,
}

fn default_experts() -> usize {
    4
}
fn default_top_k() -> usize {
    1
}
fn default_ffn_mult() -> usize {
    4
}
fn default_aux() -> f64 {
    0.01
}

/// Everything that defines a ForceVLA model (stored in its checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceVlaConfig {
    /// Backbone, observation, expert sizes and the current-wrench resampler (window 40 ms).
    pub isr: IsrConfig,
    /// MoE experts.
    pub experts: usize,
    /// Experts per token.
    pub top_k: usize,
    /// Expert FFN multiplier.
    pub expert_ffn_mult: usize,
    /// Load-balancing weight α.
    pub balance_weight: f64,
}

impl ForceVlaConfig {
    /// From `[policy.reasoner]`.
    pub fn from_part(part: &PartConfig, seed: u64) -> hire_core::Result<Self> {
        let (bp, p): (BackboneParams, ForceVlaParams) = split_params(part, &BACKBONE_KEYS)?;
        let mut isr = base_isr_config(&bp, seed);
        isr.window_s = 0.04;
        isr.resampler = table("type = \"decimate\"\nrate_hz = 25.0");
        isr.encoder = table("type = \"none\"");
        isr.forecast.lambda = 0.0;
        let cfg = ForceVlaConfig {
            isr: validated(isr, part)?,
            experts: p.experts,
            top_k: p.top_k,
            expert_ffn_mult: p.expert_ffn_mult,
            balance_weight: p.balance_weight,
        };
        cfg.validate().map_err(|e| part.error(e.to_string()))?;
        Ok(cfg)
    }

    /// A tiny model on [`IsrConfig::tiny`] sizes (tests).
    pub fn tiny() -> Self {
        let mut isr = IsrConfig::tiny();
        isr.window_s = 0.04;
        isr.resampler = table("type = \"decimate\"\nrate_hz = 25.0");
        isr.encoder = table("type = \"none\"");
        isr.forecast.lambda = 0.0;
        ForceVlaConfig {
            isr,
            experts: 4,
            top_k: 1,
            expert_ffn_mult: 2,
            balance_weight: 0.01,
        }
    }

    /// Check sizes.
    pub fn validate(&self) -> Result<()> {
        self.isr.validate()?;
        if self.experts == 0 || self.top_k == 0 || self.top_k > self.experts {
            return Err(Error::invalid(
                "forcevla",
                format!(
                    "need 1 ≤ top_k = {} ≤ experts = {}",
                    self.top_k, self.experts
                ),
            ));
        }
        if self.expert_ffn_mult == 0 || self.balance_weight.is_nan() || self.balance_weight < 0.0 {
            return Err(Error::invalid(
                "forcevla",
                "expert_ffn_mult ≥ 1 and balance_weight ≥ 0 are required",
            ));
        }
        Ok(())
    }
}

/// What the fusion produced for a batch.
pub struct FusedContext {
    /// The force-free prefix the expert attends to.
    pub prefix: Prefix,
    /// Late-fusion term `[B, 1, D]`.
    pub late: Tensor,
    /// Routing of the fusion block.
    pub routing: Routing,
    /// Mask of the fused sequence `[B, P + 1]`.
    pub mask: Tensor,
}

/// The losses of one batch.
pub struct ForceVlaLosses {
    /// `L_flow + α L_balance` (differentiable).
    pub total: Tensor,
    /// `L_flow`.
    pub flow: f32,
    /// `L_balance`.
    pub balance: f32,
}

/// The ForceVLA network with its parameters.
pub struct ForceVlaModel {
    cfg: ForceVlaConfig,
    norm: NormStats,
    varmap: VarMap,
    device: Device,
    backbone: Box<dyn Backbone>,
    force_proj: Linear,
    fusion: FusionBlock,
    late_proj: Linear,
    expert: ActionExpert,
}

impl ForceVlaModel {
    /// A freshly initialized model (parameters seeded by `cfg.isr.seed`).
    pub fn new(cfg: &ForceVlaConfig, norm: &NormStats, device: &Device) -> Result<Self> {
        let m = Self::build(cfg, norm, device)?;
        hire_isr::nn::seeded_init(&m.varmap, cfg.isr.seed).ctx("seeded init")?;
        Ok(m)
    }

    /// The structure (parameters unset).
    pub fn build(cfg: &ForceVlaConfig, norm: &NormStats, device: &Device) -> Result<Self> {
        cfg.validate()?;
        norm.validate()?;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let backbone = BackbonePlugin::build(
            &cfg.isr.part("backbone", "<forcevla config>")?,
            &BackboneCtx {
                vb: vb.pp("backbone"),
                obs: &cfg.isr.obs,
            },
        )?;
        let d = backbone.width();
        let heads = cfg.isr.expert.heads;
        Ok(ForceVlaModel {
            force_proj: linear(6, d, vb.pp("force_proj")).ctx("force projection")?,
            fusion: FusionBlock::new(
                d,
                heads,
                cfg.expert_ffn_mult,
                cfg.experts,
                cfg.top_k,
                vb.pp("fusion"),
            )
            .ctx("fusion block")?,
            late_proj: linear(d, d, vb.pp("late_proj")).ctx("late projection")?,
            expert: ActionExpert::new(&cfg.isr.expert, d, vb.pp("expert")).ctx("expert")?,
            backbone,
            cfg: cfg.clone(),
            norm: norm.clone(),
            varmap,
            device: device.clone(),
        })
    }

    /// The config.
    pub fn config(&self) -> &ForceVlaConfig {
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

    /// The trainable parameters: all but the backbone's force-type embedding, which only
    /// marks force tokens inside the prefix (ForceVLA's force token is fused after it).
    pub fn trainable_vars(&self) -> Vec<(String, candle_core::Var)> {
        hire_isr::nn::named_vars(&self.varmap)
            .into_iter()
            .filter(|(n, _)| n != UNUSED_FORCE_TYPE)
            .collect()
    }

    /// Prefix, fusion and the late-fusion term for a batch.
    pub fn context(
        &self,
        history: &HistoryTensors,
        inputs: &PrefixInputs,
        train: bool,
    ) -> candle_core::Result<FusedContext> {
        let b = inputs.state.dim(0)?;
        let d = self.backbone.width();
        let none = Tensor::zeros((b, 0, d), DType::F32, &self.device)?;
        let prefix = self.backbone.prefix(inputs, &none, train)?;
        let f = self
            .force_proj
            .forward(&newest_wrench(history, &self.norm)?)?; // [B, 1, D]
        let x = Tensor::cat(&[&prefix.features, &f], 1)?;
        let ones = Tensor::ones((b, 1), DType::F32, &self.device)?;
        let mask = Tensor::cat(&[&prefix.mask, &ones], 1)?;
        let (fused, routing) = self.fusion.forward(&x, &mask)?;
        let late = self
            .late_proj
            .forward(&masked_mean(&fused, &mask)?)?
            .unsqueeze(1)?;
        Ok(FusedContext {
            prefix,
            late,
            routing,
            mask,
        })
    }

    /// The training loss of a batch.
    pub fn loss(&self, batch: &Batch, noise: &FlowNoise) -> Result<ForceVlaLosses> {
        let c = self
            .context(&batch.history, &batch.inputs, true)
            .ctx("fusion")?;
        let kv = self.expert.prefix_kv(&c.prefix).ctx("prefix kv")?;
        let flow =
            flow_loss(&self.expert, &kv, Some(&c.late), &batch.actions, noise).ctx("flow loss")?;
        let bal = load_balance_loss(&c.routing, &c.mask).ctx("balance loss")?;
        let total = (&flow + (&bal * self.cfg.balance_weight)?)?;
        Ok(ForceVlaLosses {
            flow: flow.to_scalar::<f32>()?,
            balance: bal.to_scalar::<f32>()?,
            total,
        })
    }

    /// Normalized actions `[B, H, 7]` from noise `eps` and the CCE `[B, D]`.
    pub fn act(
        &self,
        history: &HistoryTensors,
        inputs: &PrefixInputs,
        eps: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let c = self.context(history, inputs, false).ctx("fusion")?;
        let kv = self.expert.prefix_kv(&c.prefix).ctx("prefix kv")?;
        let a = self
            .expert
            .sample_late(eps, &kv, Some(&c.late))
            .ctx("flow sampling")?;
        let cce = masked_mean(&c.prefix.features, &c.prefix.mask).ctx("cce")?;
        Ok((a, cce))
    }

    /// Save into `dir` (with the optimizer state of `trainer`, if given).
    pub fn save(&self, dir: &Path, trainer: Option<&StepTrainer>) -> Result<()> {
        let mut progress = BTreeMap::new();
        let mut opts = Vec::new();
        if let Some(t) = trainer {
            progress.insert("policy".to_string(), t.step());
            opts.push(("policy", t));
        }
        let meta = CheckpointMeta {
            format: FORMAT.into(),
            model: self.cfg.clone(),
            norm: self.norm.clone(),
            progress,
        };
        save_checkpoint(dir, &meta, &self.varmap, &opts)
    }

    /// Load from `dir`; with `expected`, the stored config must equal it.
    pub fn load(
        dir: &Path,
        expected: Option<&ForceVlaConfig>,
        device: &Device,
    ) -> Result<(Self, CheckpointMeta<ForceVlaConfig>)> {
        let meta = read_checkpoint(dir, FORMAT, expected)?;
        let m = Self::build(&meta.model, &meta.norm, device)?;
        load_vars(&m.varmap, dir)?;
        Ok((m, meta))
    }
}

// ----------------------------------------------------------------------------------------
// Reasoner and method
// ----------------------------------------------------------------------------------------

/// The ForceVLA model as a [`Reasoner`].
pub struct ForceVlaReasoner {
    model: ForceVlaModel,
    resampler: Box<dyn Resampler>,
    seed: u64,
    rng: ChaCha8Rng,
}

impl ForceVlaReasoner {
    /// Wrap a model; `seed` seeds the flow noise (reset by [`Reasoner::reset`]).
    pub fn new(model: ForceVlaModel, seed: u64) -> Result<Self> {
        let resampler = model.cfg.isr.build_resampler()?;
        Ok(ForceVlaReasoner {
            model,
            resampler,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// One decision.
    pub fn decide(&mut self, obs: &Observation, log: &WrenchLog) -> Result<ReasonerOutput> {
        let cfg = &self.model.cfg.isr;
        let dev = &self.model.device;
        let h = self.resampler.resample(log, obs.t, cfg.window());
        let hist = HistoryTensors::from_histories(&[&h], dev)?;
        let enc = ObsEncoding::from_observation(obs, &cfg.obs)?;
        let inputs = PrefixInputs::from_encodings(&[&enc], dev)?;
        let eps = decision_noise(&mut self.rng, &cfg.expert, dev)?;
        let (a, cce) = self.model.act(&hist, &inputs, &eps)?;
        Ok(ReasonerOutput {
            chunk: decode_chunk(obs, &a, &self.model.norm, &cfg.expert)?,
            cce: Cce {
                t: obs.t,
                data: cce.flatten_all()?.to_vec1()?,
            },
        })
    }
}

impl Reasoner for ForceVlaReasoner {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        self.decide(obs, log).map_err(Into::into)
    }
    fn reset(&mut self) {
        self.rng = ChaCha8Rng::seed_from_u64(self.seed);
    }
}

fn config_of(parts: &BTreeMap<String, PartConfig>, seed: u64) -> hire_core::Result<ForceVlaConfig> {
    let part = parts.get("reasoner").ok_or_else(|| {
        hire_core::Error::invalid("method config", "`[policy.reasoner]` is missing")
    })?;
    ForceVlaConfig::from_part(part, seed)
}

/// Train a ForceVLA model on `episodes` for `trainer`'s schedule, checkpointing into `dir`
/// (resuming from a checkpoint there).
pub fn train_forcevla(
    cfg: &ForceVlaConfig,
    episodes: &[hire_core::dataset::Episode],
    tcfg: hire_isr::TrainConfig,
    dir: &Path,
) -> Result<ForceVlaModel> {
    let device = Device::Cpu;
    let data = need_samples(episodes, "forcevla")?;
    let (model, step) = if dir.join(CONFIG_FILE).exists() {
        let (m, meta) = ForceVlaModel::load(dir, Some(cfg), &device)?;
        let s = meta.progress.get("policy").copied().unwrap_or(0);
        (m, s)
    } else {
        (ForceVlaModel::new(cfg, &data.stats(&cfg.isr), &device)?, 0)
    };
    let mut st = StepTrainer::new(model.trainable_vars(), tcfg, "policy")?;
    if step > 0 {
        st.restore(&dir.join(optimizer_file("policy")), step)?;
    }
    let resampler = cfg.isr.build_resampler()?;
    let bar = st.progress_bar("ForceVLA train");
    while !st.done() {
        let mut rng = st.rng();
        let idx = st.batch_indices(&mut rng, data.len());
        let batch = data.batch(&idx, &cfg.isr, resampler.as_ref(), &model.norm, &device)?;
        let noise = flow_noise(&mut rng, idx.len(), &cfg.isr.expert, &device)?;
        let l = model.loss(&batch, &noise)?;
        st.apply(&l.total)?;
        bar.set_message(format!("flow {:.4} balance {:.3}", l.flow, l.balance));
        bar.inc(1);
        if st.checkpoint_due() {
            model.save(dir, Some(&st))?;
        }
    }
    bar.finish_and_clear();
    model.save(dir, Some(&st))?;
    Ok(model)
}

/// The `forcevla` baseline (see the module docs).
pub struct ForceVlaMethod;

impl BaselineMethod for ForceVlaMethod {
    fn check(&self, parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<()> {
        config_of(parts, 0).map(|_| ())
    }

    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        let cfg = config_of(req.parts, req.seed)?;
        let tcfg = train_config(&req.budget, req.budget.steps, req.seed, req.progress);
        train_forcevla(&cfg, req.episodes, tcfg, &req.dir.join(DIR))?;
        Ok(())
    }

    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        let cfg = config_of(req.parts, req.seed)?;
        let (model, _) = ForceVlaModel::load(&req.dir.join(DIR), Some(&cfg), &Device::Cpu)?;
        Ok(LoadedPolicy {
            reasoner: Box::new(ForceVlaReasoner::new(model, req.seed)?),
            executor: None,
        })
    }
}

crate::register_method!(
    "forcevla",
    "ForceVLA: current-wrench token fused after the prefix by a 4-expert MoE, added to the action expert",
    |_| Ok(Box::new(ForceVlaMethod))
);
