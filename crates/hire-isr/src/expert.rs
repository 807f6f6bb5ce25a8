//! The flow-matching action expert (π0-style).
//!
//! Convention (as openpi): `x_τ = τ ε + (1 − τ) A`, target velocity `u = ε − A`, flow time
//! `τ ~ Beta(α, β)` mapped to `[0.001, 1]` (α = 1.5, β = 1: more weight on noisy times);
//! inference integrates from `τ = 1` (noise) to `τ = 0` with `flow_steps` Euler steps
//! `x ← x − v/flow_steps`. Actions are normalized per dimension by dataset statistics.
//!
//! Each expert layer: `x + SelfAttn(LN x)`, `x + CrossAttn(LN x → prefix)`, `x + FFN(LN x)`.
//! The prefix keys/values of every layer are computed once per decision
//! ([`ActionExpert::prefix_kv`]) and reused by all Euler steps; only the expert runs per step.

use crate::backbone::Prefix;
use crate::nn::{
    linear, sinusoidal, KeyMask, LayerNorm, Linear, Mlp, MultiHeadAttention, SelfAttention,
};
use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

/// Action-expert and chunk parameters (defaults: docs/architecture.md#default-sizes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    /// Expert layers.
    pub layers: usize,
    /// Heads (width = backbone width).
    pub heads: usize,
    /// FFN multiplier.
    pub ffn_mult: usize,
    /// Chunk length `H` (actions).
    pub horizon: usize,
    /// Spacing of chunk actions (s).
    pub chunk_dt_s: f64,
    /// Euler steps at inference.
    pub flow_steps: usize,
    /// Beta(α, β) of the training flow time.
    pub beta_alpha: f64,
    /// Beta(α, β) of the training flow time.
    pub beta_beta: f64,
    /// Sinusoidal frequencies of the flow-time embedding.
    pub time_freqs: usize,
    /// σ of the noise the inference integrates from (1: the training distribution; below 1
    /// the samples move toward the conditional mode, 0 integrates from the noise's mean). An
    /// inference setting: a checkpoint loads under any value.
    pub noise_scale: f64,
    /// Residual flow ([`crate::residual`]); 0 (the default) is the plain flow over the
    /// normalized actions. Above 0, a deterministic chunk head (a linear map of the prefix's
    /// patch tokens, one weight set per patch position) predicts the chunk by MSE, and the
    /// flow models the remainder divided by this scale; a decision is the head's chunk plus
    /// the scaled sample. A training setting, stored in the checkpoint.
    pub residual_scale: f64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig {
            layers: 2,
            heads: 4,
            ffn_mult: 4,
            horizon: 10,
            chunk_dt_s: 0.1,
            flow_steps: 10,
            beta_alpha: 1.5,
            beta_beta: 1.0,
            time_freqs: 16,
            noise_scale: 1.0,
            residual_scale: 0.0,
        }
    }
}

/// Values per action: Δposition (3, m, world), Δrotation (3, axis-angle rad, world), gripper (1).
pub const ACTION_DIM: usize = 7;

#[derive(Debug, Clone)]
struct ExpertLayer {
    ln1: LayerNorm,
    self_attn: SelfAttention,
    ln2: LayerNorm,
    cross: MultiHeadAttention,
    ln3: LayerNorm,
    ffn: Mlp,
}

/// Per-layer prefix keys/values `[B, H, P, Dh]` and the prefix mask, computed once per decision.
#[derive(Debug, Clone)]
pub struct PrefixKv {
    kv: Vec<(Tensor, Tensor)>,
    mask: KeyMask,
}

/// The action expert.
#[derive(Debug, Clone)]
pub struct ActionExpert {
    cfg: ExpertConfig,
    in_proj: Linear,
    time_mlp: Mlp,
    pos: Tensor,
    layers: Vec<ExpertLayer>,
    ln_out: LayerNorm,
    out: Linear,
}

impl ActionExpert {
    /// Width `width` (= backbone width), weights under `vb`.
    pub fn new(cfg: &ExpertConfig, width: usize, vb: VarBuilder) -> Result<Self> {
        Self::with_token_dim(cfg, width, ACTION_DIM, vb)
    }

    /// The same expert over `token_dim`-wide tokens instead of 7-wide actions (RDP's latent
    /// chunk in `hire-baselines`): its input and output projections map `token_dim ↔ width`,
    /// so `x`, `eps` and the velocity are `[B, H, token_dim]`.
    pub fn with_token_dim(
        cfg: &ExpertConfig,
        width: usize,
        token_dim: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        if cfg.heads == 0
            || !width.is_multiple_of(cfg.heads)
            || cfg.horizon == 0
            || cfg.flow_steps == 0
        {
            candle_core::bail!(
                "expert: heads = {} must divide width = {width}; horizon and flow_steps ≥ 1",
                cfg.heads
            );
        }
        if !(cfg.noise_scale >= 0.0 && cfg.noise_scale.is_finite()) {
            candle_core::bail!(
                "expert: noise_scale = {} must be a finite number ≥ 0",
                cfg.noise_scale
            );
        }
        let layers = (0..cfg.layers)
            .map(|i| {
                let v = vb.pp(format!("layer{i}"));
                Ok(ExpertLayer {
                    ln1: LayerNorm::new(width, v.pp("ln1"))?,
                    self_attn: SelfAttention::new(width, cfg.heads, v.pp("self_attn"))?,
                    ln2: LayerNorm::new(width, v.pp("ln2"))?,
                    cross: MultiHeadAttention::new(width, cfg.heads, v.pp("cross"))?,
                    ln3: LayerNorm::new(width, v.pp("ln3"))?,
                    ffn: Mlp::new(width, width * cfg.ffn_mult, width, v.pp("ffn"))?,
                })
            })
            .collect::<Result<_>>()?;
        Ok(ActionExpert {
            in_proj: linear(token_dim, width, vb.pp("in_proj"))?,
            time_mlp: Mlp::new(2 * cfg.time_freqs, width, width, vb.pp("time_mlp"))?,
            pos: vb.get_with_hints(
                (cfg.horizon, width),
                "pos",
                candle_nn::Init::Randn {
                    mean: 0.0,
                    stdev: 0.02,
                },
            )?,
            layers,
            ln_out: LayerNorm::new(width, vb.pp("ln_out"))?,
            out: linear(width, token_dim, vb.pp("out"))?,
            cfg: cfg.clone(),
        })
    }

    /// The config.
    pub fn config(&self) -> &ExpertConfig {
        &self.cfg
    }

    /// Project the prefix into every layer's keys/values (once per decision).
    pub fn prefix_kv(&self, prefix: &Prefix) -> Result<PrefixKv> {
        Ok(PrefixKv {
            kv: self
                .layers
                .iter()
                .map(|l| l.cross.kv(&prefix.features))
                .collect::<Result<_>>()?,
            mask: KeyMask::new(&prefix.mask)?,
        })
    }

    /// Flow-time embeddings `[N, 1, D]` of `tau [N]`.
    pub fn time_embedding(&self, tau: &Tensor) -> Result<Tensor> {
        let te = sinusoidal(&(tau * 100.0)?, self.cfg.time_freqs, 1.0, 1000.0)?; // [N, 2F]
        self.time_mlp.forward(&te)?.unsqueeze(1)
    }

    /// Velocity `v [B, H, 7]` at noisy actions `x [B, H, 7]` and flow times `tau [B]`.
    pub fn velocity(&self, x: &Tensor, tau: &Tensor, kv: &PrefixKv) -> Result<Tensor> {
        self.velocity_te(x, &self.time_embedding(tau)?, kv)
    }

    /// Velocity with a precomputed time embedding `te [B or 1, 1, D]`.
    pub fn velocity_te(&self, x: &Tensor, te: &Tensor, kv: &PrefixKv) -> Result<Tensor> {
        self.velocity_te_late(x, te, kv, None)
    }

    /// Velocity with a late-fusion term: `late [B, 1 or H, D]` is added to the expert's final
    /// hidden states before the output LayerNorm and projection (ForceVLA-style late fusion,
    /// used by `hire-baselines`); `None` is [`ActionExpert::velocity_te`].
    pub fn velocity_te_late(
        &self,
        x: &Tensor,
        te: &Tensor,
        kv: &PrefixKv,
        late: Option<&Tensor>,
    ) -> Result<Tensor> {
        let mut h = self
            .in_proj
            .forward(x)?
            .broadcast_add(&self.pos)?
            .broadcast_add(te)?;
        for (l, kvl) in self.layers.iter().zip(&kv.kv) {
            let a = l.ln1.forward(&h)?;
            h = (&h + l.self_attn.forward(&a, None)?)?;
            h = (&h
                + l.cross
                    .forward_kv(&l.ln2.forward(&h)?, kvl, Some(&kv.mask))?)?;
            h = (&h + l.ffn.forward(&l.ln3.forward(&h)?)?)?;
        }
        if let Some(late) = late {
            h = h.broadcast_add(late)?;
        }
        self.out.forward(&self.ln_out.forward(&h)?)
    }

    /// Integrate from noise `eps [B, H, 7]` at τ = 1 to τ = 0 in `flow_steps` Euler steps.
    pub fn sample(&self, eps: &Tensor, kv: &PrefixKv) -> Result<Tensor> {
        self.sample_late(eps, kv, None)
    }

    /// [`ActionExpert::sample`] with a late-fusion term (see [`ActionExpert::velocity_te_late`]).
    pub fn sample_late(
        &self,
        eps: &Tensor,
        kv: &PrefixKv,
        late: Option<&Tensor>,
    ) -> Result<Tensor> {
        let n = self.cfg.flow_steps;
        let dt = 1.0 / n as f64;
        let taus: Vec<f32> = (0..n).map(|s| (1.0 - s as f64 * dt) as f32).collect();
        let te = self.time_embedding(&Tensor::from_vec(taus, n, eps.device())?)?; // [n, 1, D]
        let mut x = eps.clone();
        for s in 0..n {
            let v = self.velocity_te_late(&x, &te.narrow(0, s, 1)?, kv, late)?;
            x = (x - (v * dt)?)?;
        }
        Ok(x)
    }
}
