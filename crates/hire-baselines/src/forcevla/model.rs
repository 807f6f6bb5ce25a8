//! `forcevla`'s `[policy.reasoner]` keys, its config and the model (ISR backbone + the
//! current-wrench token fused after the prefix).

use super::*;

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

pub(super) fn default_experts() -> usize {
    4
}
pub(super) fn default_top_k() -> usize {
    1
}
pub(super) fn default_ffn_mult() -> usize {
    4
}
pub(super) fn default_aux() -> f64 {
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
    /// `L_flow + L_mean + α L_balance` (differentiable).
    pub total: Tensor,
    /// `L_flow`.
    pub flow: f32,
    /// `L_mean`, the chunk head's MSE of residual flow (0 without it).
    pub mean: f32,
    /// `L_balance`.
    pub balance: f32,
}

/// The ForceVLA network with its parameters.
pub struct ForceVlaModel {
    pub(super) cfg: ForceVlaConfig,
    pub(super) norm: NormStats,
    pub(super) varmap: VarMap,
    pub(super) device: Device,
    pub(super) backbone: Box<dyn Backbone>,
    pub(super) force_proj: Linear,
    pub(super) fusion: FusionBlock,
    pub(super) late_proj: Linear,
    pub(super) expert: ActionExpert,
    pub(super) residual: Option<ResidualFlow>,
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
        let ModelStart {
            varmap,
            vb,
            backbone,
        } = ModelStart::new(&cfg.isr, norm, device, "<forcevla config>")?;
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
            residual: ResidualFlow::new(&cfg.isr.expert, &cfg.isr.obs, d, vb.clone())
                .ctx("chunk head")?,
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
        let prefix = force_free_prefix(self.backbone.as_ref(), inputs, train)?;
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
        let (target, mean) =
            flow_target(self.residual.as_ref(), &c.prefix, &batch.actions).ctx("chunk head")?;
        let flow = flow_loss(&self.expert, &kv, Some(&c.late), &target, noise).ctx("flow loss")?;
        let bal = load_balance_loss(&c.routing, &c.mask).ctx("balance loss")?;
        let mut total = (&flow + (&bal * self.cfg.balance_weight)?)?;
        let mut ml = 0.0;
        if let Some(m) = mean {
            ml = m.to_scalar::<f32>()?;
            total = (total + m)?;
        }
        Ok(ForceVlaLosses {
            flow: flow.to_scalar::<f32>()?,
            mean: ml,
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
        let sample = self
            .expert
            .sample_late(eps, &kv, Some(&c.late))
            .ctx("flow sampling")?;
        let a = decided(self.residual.as_ref(), &c.prefix, sample).ctx("residual flow")?;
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
        load_model(dir, FORMAT, expected, device, Self::build, Self::varmap)
    }
}
