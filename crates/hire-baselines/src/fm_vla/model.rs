//! The force-time-series VAE and the FM-VLA model: the ISR backbone with force-memory and
//! state tokens in the action expert's memory.

use super::*;

/// The force-time-series VAE (see the module docs).
#[derive(Debug, Clone)]
pub struct ForceVae {
    pub(super) cfg: VaeConfig,
    pub(super) enc1: Linear,
    pub(super) enc2: Linear,
    pub(super) dec1: Linear,
    pub(super) dec2: Linear,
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

/// The losses of one policy batch.
pub struct FmVlaLosses {
    /// `L_flow + L_mean` (differentiable).
    pub total: Tensor,
    /// `L_flow`.
    pub flow: f32,
    /// `L_mean`, the chunk head's MSE of residual flow (0 without it).
    pub mean: f32,
}

/// The FM-VLA network with its parameters (`vae.*` pretrained, the rest trained after).
pub struct FmVlaModel {
    pub(super) cfg: FmVlaConfig,
    pub(super) norm: NormStats,
    pub(super) varmap: VarMap,
    pub(super) device: Device,
    pub(super) vae: ForceVae,
    pub(super) backbone: Box<dyn Backbone>,
    pub(super) mem_proj: Linear,
    pub(super) mem_pos: Tensor,
    pub(super) state_proj: Linear,
    pub(super) state_pos: Tensor,
    pub(super) cond_ln: LayerNorm,
    pub(super) expert: ActionExpert,
    pub(super) residual: Option<ResidualFlow>,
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
        let ModelStart {
            varmap,
            vb,
            backbone,
        } = ModelStart::new(&cfg.isr, norm, device, "<fm-vla config>")?;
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
        let prefix = force_free_prefix(self.backbone.as_ref(), inputs, train)?;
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
        let (prefix, memory) = self
            .context(&batch.history, &batch.inputs, states, true)
            .ctx("context")?;
        let kv = self.expert.prefix_kv(&memory).ctx("expert kv")?;
        let (target, mean) =
            flow_target(self.residual.as_ref(), &prefix, &batch.actions).ctx("chunk head")?;
        let flow = flow_loss(&self.expert, &kv, None, &target, noise).ctx("flow loss")?;
        let (total, mean) = match mean {
            Some(m) => ((&flow + &m)?, m.to_scalar::<f32>()?),
            None => (flow.clone(), 0.0),
        };
        Ok(FmVlaLosses {
            flow: flow.to_scalar::<f32>()?,
            mean,
            total,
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
        let sample = self.expert.sample(eps, &kv).ctx("flow sampling")?;
        let a = decided(self.residual.as_ref(), &prefix, sample).ctx("residual flow")?;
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
        load_model(dir, FORMAT, expected, device, Self::build, Self::varmap)
    }
}
