//! The IME network: wrist view → small CNN, motion–wrench history `H^E` → GRU, fusion
//! conditioned on the latched CCE by FiLM, and heads for ρ, δ⊥, W_ref and S.
//!
//! Shapes (batch `B`, history `T`, defaults in brackets):
//! - wrist image `[B, C, S, S]` ([B, 2, 48, 48]); channels as the camera gives them.
//! - history `[B, T, 12]` ([B, 25, 12]): normalized wrench (6) then relative motion (6).
//! - CCE `[B, cce_dim]` ([B, 128]).
//! - outputs, all normalized: `rho [B, 1]`, `delta_perp [B, d⊥]`, `w_ref [B, 6]`, `s_logits [B, 6]`.
//!
//! At run time the GRU advances one step per 50 Hz tick with its hidden state carried
//! ([`ImeNet::gru_step`]), so a tick costs one GRU step, not a pass over the window.

use super::config::{ImeNetConfig, VisualEncoder};
use candle_core::{Module, Result, Tensor, D};
use candle_nn::rnn::{GRUConfig, GRUState, RNN};
use candle_nn::{conv2d, linear, Conv2d, Conv2dConfig, Linear, VarBuilder, GRU};

/// Per-tick physical features: 6 wrench + 6 relative motion values.
pub const PHYS_FEATURES: usize = 12;

/// Normalized network outputs.
#[derive(Debug, Clone)]
pub struct ImeOutputs {
    /// `(ρ − ρ_entry) / rho_scale`, `[B, 1]`.
    pub rho: Tensor,
    /// `δ⊥ / delta_perp_scale`, `[B, d⊥]` (absent when d⊥ = 0).
    pub delta_perp: Option<Tensor>,
    /// `W_ref / (force_scale | moment_scale)`, `[B, 6]`.
    pub w_ref: Tensor,
    /// Selection logits, `[B, 6]` (S = logit > 0).
    pub s_logits: Tensor,
}

struct SmallCnn {
    convs: [Conv2d; 3],
    proj: Linear,
}

impl SmallCnn {
    fn new(cfg: &ImeNetConfig, vb: VarBuilder) -> Result<Self> {
        let c = Conv2dConfig {
            padding: 1,
            stride: 2,
            ..Default::default()
        };
        let ch = cfg.channels;
        Ok(SmallCnn {
            convs: [
                conv2d(cfg.image_channels, ch[0], 3, c, vb.pp("conv0"))?,
                conv2d(ch[0], ch[1], 3, c, vb.pp("conv1"))?,
                conv2d(ch[1], ch[2], 3, c, vb.pp("conv2"))?,
            ],
            proj: linear(ch[2], cfg.visual_dim, vb.pp("proj"))?,
        })
    }

    fn forward(&self, img: &Tensor) -> Result<Tensor> {
        let mut x = img.clone();
        for c in &self.convs {
            x = c.forward(&x)?.relu()?;
        }
        // Global average pool over H, W.
        let x = x.mean(D::Minus1)?.mean(D::Minus1)?;
        self.proj.forward(&x)?.relu()
    }
}

/// The IME network.
pub struct ImeNet {
    cfg: ImeNetConfig,
    cnn: Option<SmallCnn>,
    gru: GRU,
    fuse: Linear,
    film: Linear,
    hidden: Linear,
    head_rho: Linear,
    head_dp: Option<Linear>,
    head_w: Linear,
    head_s: Linear,
}

impl ImeNet {
    /// Build from a config; parameter names follow the struct (`cnn.conv0`, `gru`, `film`, ...).
    pub fn new(cfg: &ImeNetConfig, vb: VarBuilder) -> Result<Self> {
        cfg.validate().map_err(candle_core::Error::msg)?;
        let cnn = match cfg.visual {
            VisualEncoder::SmallCnn => Some(SmallCnn::new(cfg, vb.pp("cnn"))?),
            VisualEncoder::None => None,
        };
        let gru = candle_nn::gru(
            PHYS_FEATURES,
            cfg.gru_hidden,
            GRUConfig::default(),
            vb.pp("gru"),
        )?;
        let h = cfg.head_hidden;
        Ok(ImeNet {
            cnn,
            gru,
            fuse: linear(cfg.visual_dim + cfg.gru_hidden, h, vb.pp("fuse"))?,
            film: linear(cfg.cce_dim, 2 * h, vb.pp("film"))?,
            hidden: linear(h, h, vb.pp("hidden"))?,
            head_rho: linear(h, 1, vb.pp("head_rho"))?,
            head_dp: if cfg.transverse_dim > 0 {
                Some(linear(h, cfg.transverse_dim, vb.pp("head_dp"))?)
            } else {
                None
            },
            head_w: linear(h, 6, vb.pp("head_w"))?,
            head_s: linear(h, 6, vb.pp("head_s"))?,
            cfg: cfg.clone(),
        })
    }

    /// The config it was built with.
    pub fn config(&self) -> &ImeNetConfig {
        &self.cfg
    }

    /// Visual feature `[B, visual_dim]` from wrist images `[B, C, S, S]`.
    pub fn visual(&self, img: &Tensor) -> Result<Tensor> {
        match &self.cnn {
            Some(c) => c.forward(img),
            None => Tensor::zeros(
                (img.dim(0)?, self.cfg.visual_dim),
                img.dtype(),
                img.device(),
            ),
        }
    }

    /// A zero GRU state for a batch of `b`.
    pub fn zero_state(&self, b: usize) -> Result<GRUState> {
        self.gru.zero_state(b)
    }

    /// One GRU step with features `[B, 12]`.
    pub fn gru_step(&self, x: &Tensor, state: &GRUState) -> Result<GRUState> {
        self.gru.step(x, state)
    }

    /// Heads from a visual feature, a GRU hidden state and the CCE.
    pub fn heads(&self, visual: &Tensor, h: &Tensor, cce: &Tensor) -> Result<ImeOutputs> {
        let x = self.fuse.forward(&Tensor::cat(&[visual, h], 1)?)?;
        let gb = self.film.forward(cce)?;
        let n = self.cfg.head_hidden;
        let gamma = gb.narrow(1, 0, n)?;
        let beta = gb.narrow(1, n, n)?;
        let x = x
            .broadcast_mul(&(gamma + 1.0)?)?
            .broadcast_add(&beta)?
            .relu()?;
        let x = self.hidden.forward(&x)?.relu()?;
        Ok(ImeOutputs {
            rho: self.head_rho.forward(&x)?,
            delta_perp: self.head_dp.as_ref().map(|l| l.forward(&x)).transpose()?,
            w_ref: self.head_w.forward(&x)?,
            s_logits: self.head_s.forward(&x)?,
        })
    }

    /// Full forward over a batch: images `[B, C, S, S]`, history `[B, T, 12]` (run from a zero
    /// state), CCE `[B, cce_dim]`.
    pub fn forward(&self, img: &Tensor, hist: &Tensor, cce: &Tensor) -> Result<ImeOutputs> {
        let (b, t, _) = hist.dims3()?;
        let mut state = self.zero_state(b)?;
        for i in 0..t {
            let x = hist.narrow(1, i, 1)?.squeeze(1)?;
            state = self.gru_step(&x, &state)?;
        }
        let v = self.visual(img)?;
        self.heads(&v, &state.h, cce)
    }
}
