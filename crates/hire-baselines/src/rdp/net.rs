//! RDP's two networks.
//!
//! - [`Tokenizer`] (the *asymmetric tokenizer*): an MLP encoder compresses a normalized action
//!   chunk `[B, H, 7]` into a latent chunk `[B, L, D]`; a GRU decoder turns the latent chunk
//!   back into actions at the fast rate, one step per fast tick, conditioned on the latest
//!   normalized wrench `[B, 6]` (TCP frame) and the phase in the chunk. `h₀ = tanh(W z)`; step
//!   `j` reads latent token `⌊j·L / T⌋`, outputs the normalized relative action `[B, 7]`.
//! - [`LatentPolicy`] (the slow *latent diffusion policy*, here flow matching): the ISR-sized
//!   vision–language–state backbone (no force tokens) and a π0-style flow expert over the
//!   latent chunk `[B, L, D]` (normalized by dataset latent statistics).

use crate::common::nets::GruCell;
use crate::common::{flow_loss, force_free_prefix};
use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;
use hire_isr::backbone::{build_backbone, Backbone, ObsConfig, Prefix, PrefixInputs};
use hire_isr::expert::{ActionExpert, ExpertConfig, PrefixKv};
use hire_isr::model::FlowNoise;
use hire_isr::nn::{linear, Linear, Mlp};
use hire_isr::residual::{decided, flow_target, ResidualFlow};
use serde::{Deserialize, Serialize};

/// Values per action (Δposition 3, Δrotation 3, gripper 1), as the ISR.
pub const ACTION_DIM: usize = 7;

/// Sizes of the asymmetric tokenizer (stored in its checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TokenizerConfig {
    /// Actions per chunk `H`.
    pub chunk: usize,
    /// Spacing of chunk actions (s).
    pub chunk_dt_s: f64,
    /// Latent tokens `L` per chunk.
    pub latent_tokens: usize,
    /// Width `D` of a latent token.
    pub latent_dim: usize,
    /// Encoder MLP hidden width.
    pub encoder_hidden: usize,
    /// GRU hidden width.
    pub gru_hidden: usize,
    /// Fast (decoder) rate (Hz).
    pub rate_hz: f64,
    /// Weight of the latent L2 penalty (keeps the latent scale bounded for the slow policy).
    pub latent_l2: f64,
    /// Parameter-initialization seed.
    pub seed: u64,
}

impl TokenizerConfig {
    /// Fast steps spanning one chunk: `T = round(H·dt·rate)`; the decoder runs `T + 1` steps
    /// (`s = 0 … H·dt`).
    pub fn chunk_steps(&self) -> usize {
        ((self.chunk as f64 * self.chunk_dt_s * self.rate_hz).round() as usize).max(1)
    }

    /// Latent token read at fast step `j`.
    pub fn token_at(&self, j: usize) -> usize {
        (j * self.latent_tokens / self.chunk_steps()).min(self.latent_tokens - 1)
    }

    /// Check sizes.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.chunk == 0 || self.latent_tokens == 0 || self.latent_dim == 0 {
            return Err("chunk, latent_tokens and latent_dim must be ≥ 1".into());
        }
        if self.encoder_hidden == 0 || self.gru_hidden == 0 {
            return Err("encoder_hidden and gru_hidden must be ≥ 1".into());
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return Err(format!(
                "rate_hz = {}: must be in (0, 1000] Hz",
                self.rate_hz
            ));
        }
        if !(self.chunk_dt_s.is_finite() && self.chunk_dt_s > 0.0) {
            return Err("chunk_dt_s must be positive (s)".into());
        }
        if !(self.latent_l2.is_finite() && self.latent_l2 >= 0.0) {
            return Err("latent_l2 must be ≥ 0".into());
        }
        Ok(())
    }
}

/// The asymmetric tokenizer (encoder + GRU decoder).
#[derive(Debug, Clone)]
pub struct Tokenizer {
    cfg: TokenizerConfig,
    enc: Mlp,
    init: Linear,
    gru: GruCell,
    out: Linear,
}

impl Tokenizer {
    /// Build under `vb` (`enc`, `init`, `gru`, `out`).
    pub fn new(cfg: &TokenizerConfig, vb: VarBuilder) -> Result<Self> {
        cfg.validate().map_err(candle_core::Error::msg)?;
        let ld = cfg.latent_tokens * cfg.latent_dim;
        Ok(Tokenizer {
            enc: Mlp::new(cfg.chunk * ACTION_DIM, cfg.encoder_hidden, ld, vb.pp("enc"))?,
            init: linear(ld, cfg.gru_hidden, vb.pp("init"))?,
            gru: GruCell::new(cfg.latent_dim + 7, cfg.gru_hidden, vb.pp("gru"))?,
            out: linear(cfg.gru_hidden, ACTION_DIM, vb.pp("out"))?,
            cfg: cfg.clone(),
        })
    }

    /// The config.
    pub fn config(&self) -> &TokenizerConfig {
        &self.cfg
    }

    /// Encode normalized action chunks `[B, H, 7]` → latent chunks `[B, L, D]`.
    pub fn encode(&self, actions: &Tensor) -> Result<Tensor> {
        let b = actions.dim(0)?;
        self.enc.forward(&actions.flatten_from(1)?)?.reshape((
            b,
            self.cfg.latent_tokens,
            self.cfg.latent_dim,
        ))
    }

    /// The decoder's initial hidden state `[B, G]` from a latent chunk `[B, L, D]`.
    pub fn start(&self, latent: &Tensor) -> Result<Tensor> {
        self.init.forward(&latent.flatten_from(1)?)?.tanh()
    }

    /// One decoder step `j`: latent `[B, L, D]`, normalized wrench `[B, 6]`, hidden `[B, G]`
    /// → (normalized relative action `[B, 7]`, new hidden).
    pub fn step(
        &self,
        latent: &Tensor,
        wrench: &Tensor,
        j: usize,
        h: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let b = latent.dim(0)?;
        let tok = latent.narrow(1, self.cfg.token_at(j), 1)?.squeeze(1)?;
        let phase = (j as f64 / self.cfg.chunk_steps() as f64) as f32;
        let ph = Tensor::full(phase, (b, 1), latent.device())?;
        let x = Tensor::cat(&[&tok, wrench, &ph], 1)?;
        let h = self.gru.step(&x, h)?;
        Ok((self.out.forward(&h)?, h))
    }

    /// Decode a whole chunk with the wrench sequence `[B, T + 1, 6]` → actions `[B, T + 1, 7]`.
    pub fn decode(&self, latent: &Tensor, wrench: &Tensor) -> Result<Tensor> {
        let steps = wrench.dim(1)?;
        let mut h = self.start(latent)?;
        let mut outs = Vec::with_capacity(steps);
        for j in 0..steps {
            let w = wrench.narrow(1, j, 1)?.squeeze(1)?;
            let (a, nh) = self.step(latent, &w, j, &h)?;
            h = nh;
            outs.push(a);
        }
        Tensor::stack(&outs, 1)
    }

    /// Autoencoder loss: `MSE(decode(encode(A), W), targets) + λ mean(z²)`; returns
    /// `(total, reconstruction)`.
    pub fn loss(
        &self,
        actions: &Tensor,
        wrench: &Tensor,
        targets: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let z = self.encode(actions)?;
        let rec = (self.decode(&z, wrench)? - targets)?.sqr()?.mean_all()?;
        let reg = (z.sqr()?.mean_all()? * self.cfg.latent_l2)?;
        Ok(((&rec + reg)?, rec))
    }
}

/// Sizes of the slow latent policy (stored in its checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatentPolicyConfig {
    /// Observation tokenization (views, image size, patches, words).
    pub obs: ObsConfig,
    /// Backbone width.
    pub width: usize,
    /// Backbone layers.
    pub layers: usize,
    /// Backbone heads.
    pub heads: usize,
    /// Flow expert (its `horizon` is the number of latent tokens `L`).
    pub expert: ExpertConfig,
    /// Latent token width `D`.
    pub latent_dim: usize,
    /// Parameter-initialization seed.
    pub seed: u64,
}

/// The slow policy: backbone prefix (vision, language, state; no force tokens) → flow expert
/// over the latent chunk, the ISR's action expert with `D`-wide tokens instead of 7-wide actions.
pub struct LatentPolicy {
    cfg: LatentPolicyConfig,
    backbone: Box<dyn Backbone>,
    expert: ActionExpert,
    residual: Option<ResidualFlow>,
}

impl LatentPolicy {
    /// Build under `vb` (`backbone`, `expert`).
    pub fn new(cfg: &LatentPolicyConfig, vb: VarBuilder) -> Result<Self> {
        let e = &cfg.expert;
        let w = cfg.width;
        if e.heads == 0 || !w.is_multiple_of(e.heads) || e.horizon == 0 || e.flow_steps == 0 {
            candle_core::bail!(
                "latent expert: heads = {} must divide width = {w}; latent_tokens and flow_steps ≥ 1",
                e.heads
            );
        }
        let mut t = toml::Table::new();
        for (k, v) in [
            ("width", cfg.width),
            ("layers", cfg.layers),
            ("heads", cfg.heads),
        ] {
            t.insert(k.into(), toml::Value::Integer(v as i64));
        }
        let bpart = hire_core::config::PartConfig::inline("small-transformer", t);
        let backbone = build_backbone(&bpart, &cfg.obs, &vb)
            .map_err(|e| candle_core::Error::msg(e.to_string()))?;
        Ok(LatentPolicy {
            backbone,
            expert: ActionExpert::with_token_dim(e, w, cfg.latent_dim, vb.pp("expert"))?,
            residual: ResidualFlow::with_token_dim(e, &cfg.obs, w, cfg.latent_dim, vb.clone())?,
            cfg: cfg.clone(),
        })
    }

    /// The config.
    pub fn config(&self) -> &LatentPolicyConfig {
        &self.cfg
    }

    /// The prefix, the expert's prefix keys/values and the pooled prefix `[B, W]`.
    fn prefix(&self, inputs: &PrefixInputs, train: bool) -> Result<(Prefix, PrefixKv, Tensor)> {
        let p = force_free_prefix(self.backbone.as_ref(), inputs, train)?;
        let pooled = hire_isr::nn::masked_mean(&p.features, &p.mask)?;
        let kv = self.expert.prefix_kv(&p)?;
        Ok((p, kv, pooled))
    }

    /// Flow-matching loss on normalized latents `z [B, L, D]` with noise `eps [B, L, D]` and
    /// flow times `tau [B]`: `MSE(v(τ ε + (1 − τ) z), ε − z)` (with residual flow, `z` is the
    /// remainder after the chunk head's latents and the head's MSE is added).
    pub fn loss(
        &self,
        inputs: &PrefixInputs,
        z: &Tensor,
        eps: &Tensor,
        tau: &Tensor,
    ) -> Result<Tensor> {
        let (p, kv, _) = self.prefix(inputs, true)?;
        let noise = FlowNoise {
            eps: eps.clone(),
            tau: tau.clone(),
        };
        let (target, mean) = flow_target(self.residual.as_ref(), &p, z)?;
        let flow = flow_loss(&self.expert, &kv, None, &target, &noise)?;
        match mean {
            Some(m) => flow + m,
            None => Ok(flow),
        }
    }

    /// Sample normalized latents `[B, L, D]` from noise `eps` (τ = 1 → 0, `flow_steps` Euler
    /// steps; the prefix and its keys/values are computed once), and the pooled prefix `[B, W]`.
    pub fn sample(&self, inputs: &PrefixInputs, eps: &Tensor) -> Result<(Tensor, Tensor)> {
        let (p, kv, pooled) = self.prefix(inputs, false)?;
        let z = decided(self.residual.as_ref(), &p, self.expert.sample(eps, &kv)?)?;
        Ok((z, pooled))
    }
}

/// Names of parameters that cannot affect a prefix without force tokens (the backbone's
/// force-token type embedding): they are left out of the optimizer.
pub fn unused_without_force_tokens(name: &str) -> bool {
    name.ends_with("force_type")
}
