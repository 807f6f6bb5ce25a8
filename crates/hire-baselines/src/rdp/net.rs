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
use candle_core::{DType, Module, Result, Tensor};
use candle_nn::VarBuilder;
use hire_isr::backbone::{build_backbone, Backbone, ObsConfig, PrefixInputs};
use hire_isr::expert::ExpertConfig;
use hire_isr::nn::{
    linear, sinusoidal, KeyMask, LayerNorm, Linear, Mlp, MultiHeadAttention, SelfAttention,
};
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

#[derive(Debug, Clone)]
struct ExpertLayer {
    ln1: LayerNorm,
    self_attn: SelfAttention,
    ln2: LayerNorm,
    cross: MultiHeadAttention,
    ln3: LayerNorm,
    ffn: Mlp,
}

/// Per-layer prefix keys/values, the prefix key mask, the pooled prefix.
type PrefixParts = (Vec<(Tensor, Tensor)>, KeyMask, Tensor);

/// The slow policy: backbone prefix (vision, language, state; no force tokens) → flow expert
/// over the latent chunk, the ISR's action expert with `D`-wide tokens instead of 7-wide actions.
pub struct LatentPolicy {
    cfg: LatentPolicyConfig,
    backbone: Box<dyn Backbone>,
    in_proj: Linear,
    time_mlp: Mlp,
    pos: Tensor,
    layers: Vec<ExpertLayer>,
    ln_out: LayerNorm,
    out: Linear,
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
        let vb = vb.pp("expert");
        let layers = (0..e.layers)
            .map(|i| {
                let v = vb.pp(format!("layer{i}"));
                Ok(ExpertLayer {
                    ln1: LayerNorm::new(w, v.pp("ln1"))?,
                    self_attn: SelfAttention::new(w, e.heads, v.pp("self_attn"))?,
                    ln2: LayerNorm::new(w, v.pp("ln2"))?,
                    cross: MultiHeadAttention::new(w, e.heads, v.pp("cross"))?,
                    ln3: LayerNorm::new(w, v.pp("ln3"))?,
                    ffn: Mlp::new(w, w * e.ffn_mult, w, v.pp("ffn"))?,
                })
            })
            .collect::<Result<_>>()?;
        Ok(LatentPolicy {
            backbone,
            in_proj: linear(cfg.latent_dim, w, vb.pp("in_proj"))?,
            time_mlp: Mlp::new(2 * e.time_freqs, w, w, vb.pp("time_mlp"))?,
            pos: vb.get_with_hints(
                (e.horizon, w),
                "pos",
                candle_nn::Init::Randn {
                    mean: 0.0,
                    stdev: 0.02,
                },
            )?,
            layers,
            ln_out: LayerNorm::new(w, vb.pp("ln_out"))?,
            out: linear(w, cfg.latent_dim, vb.pp("out"))?,
            cfg: cfg.clone(),
        })
    }

    /// The config.
    pub fn config(&self) -> &LatentPolicyConfig {
        &self.cfg
    }

    /// Per-layer prefix keys/values, the prefix key mask and the pooled prefix `[B, W]`.
    fn prefix(&self, inputs: &PrefixInputs, train: bool) -> Result<PrefixParts> {
        let b = inputs.state.dim(0)?;
        let none = Tensor::zeros((b, 0, self.cfg.width), DType::F32, inputs.state.device())?;
        let p = self.backbone.prefix(inputs, &none, train)?;
        let kv = self
            .layers
            .iter()
            .map(|l| l.cross.kv(&p.features))
            .collect::<Result<_>>()?;
        let pooled = hire_isr::nn::masked_mean(&p.features, &p.mask)?;
        Ok((kv, KeyMask::new(&p.mask)?, pooled))
    }

    fn time_embedding(&self, tau: &Tensor) -> Result<Tensor> {
        let te = sinusoidal(&(tau * 100.0)?, self.cfg.expert.time_freqs, 1.0, 1000.0)?;
        self.time_mlp.forward(&te)?.unsqueeze(1)
    }

    fn velocity(
        &self,
        x: &Tensor,
        te: &Tensor,
        kv: &[(Tensor, Tensor)],
        mask: &KeyMask,
    ) -> Result<Tensor> {
        let mut h = self
            .in_proj
            .forward(x)?
            .broadcast_add(&self.pos)?
            .broadcast_add(te)?;
        for (l, kvl) in self.layers.iter().zip(kv) {
            let a = l.ln1.forward(&h)?;
            h = (&h + l.self_attn.forward(&a, None)?)?;
            h = (&h + l.cross.forward_kv(&l.ln2.forward(&h)?, kvl, Some(mask))?)?;
            h = (&h + l.ffn.forward(&l.ln3.forward(&h)?)?)?;
        }
        self.out.forward(&self.ln_out.forward(&h)?)
    }

    /// Flow-matching loss on normalized latents `z [B, L, D]` with noise `eps [B, L, D]` and
    /// flow times `tau [B]`: `MSE(v(τ ε + (1 − τ) z), ε − z)`.
    pub fn loss(
        &self,
        inputs: &PrefixInputs,
        z: &Tensor,
        eps: &Tensor,
        tau: &Tensor,
    ) -> Result<Tensor> {
        let (kv, mask, _) = self.prefix(inputs, true)?;
        let t3 = tau.reshape((tau.dim(0)?, 1, 1))?;
        let x = (eps.broadcast_mul(&t3)? + z.broadcast_mul(&(1.0 - &t3)?)?)?;
        let u = (eps - z)?;
        let v = self.velocity(&x, &self.time_embedding(tau)?, &kv, &mask)?;
        (v - u)?.sqr()?.mean_all()
    }

    /// Sample normalized latents `[B, L, D]` from noise `eps` (τ = 1 → 0, `flow_steps` Euler
    /// steps; the prefix and its keys/values are computed once), and the pooled prefix `[B, W]`.
    pub fn sample(&self, inputs: &PrefixInputs, eps: &Tensor) -> Result<(Tensor, Tensor)> {
        let (kv, mask, pooled) = self.prefix(inputs, false)?;
        let n = self.cfg.expert.flow_steps;
        let dt = 1.0 / n as f64;
        let taus: Vec<f32> = (0..n).map(|s| (1.0 - s as f64 * dt) as f32).collect();
        let te = self.time_embedding(&Tensor::from_vec(taus, n, eps.device())?)?;
        let mut x = eps.clone();
        for s in 0..n {
            let v = self.velocity(&x, &te.narrow(0, s, 1)?, &kv, &mask)?;
            x = (x - (v * dt)?)?;
        }
        Ok((x, pooled))
    }
}

/// Names of parameters that cannot affect a prefix without force tokens (the backbone's
/// force-token type embedding): they are left out of the optimizer.
pub fn unused_without_force_tokens(name: &str) -> bool {
    name.ends_with("force_type")
}
