//! The local policy's network and its loss.

use super::*;

/// Normalized network outputs.
#[derive(Debug, Clone)]
pub struct LocalOutputs {
    /// `[B, chunk·6]`.
    pub pose: Tensor,
    /// `[B, 6]`.
    pub w_ref: Tensor,
    /// `[B, 6]`.
    pub frame: Tensor,
    /// `[B, 6]`.
    pub s_logits: Tensor,
    /// `[B, 1]`.
    pub gripper: Tensor,
}

/// The local policy network.
#[derive(Debug, Clone)]
pub struct LocalNet {
    pub(super) cfg: LocalConfig,
    pub(super) gru: GruCell,
    pub(super) fuse: Linear,
    pub(super) film: Linear,
    pub(super) hidden: Linear,
    pub(super) pose: Linear,
    pub(super) w: Linear,
    pub(super) frame: Linear,
    pub(super) s: Linear,
    pub(super) grip: Linear,
}

/// Bound on normalized pose and wrench targets (in units of their 99th-percentile scale).
pub const TARGET_CLAMP: f64 = 5.0;

/// Per-step history features.
pub const HIST_FEATURES: usize = 7;
/// Proprioceptive features.
pub const PROPRIO: usize = 7;

impl LocalNet {
    /// Build under `vb`.
    pub fn new(cfg: &LocalConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        cfg.validate().map_err(candle_core::Error::msg)?;
        let h = cfg.head_hidden;
        Ok(LocalNet {
            gru: GruCell::new(HIST_FEATURES, cfg.gru_hidden, vb.pp("gru"))?,
            fuse: linear(cfg.gru_hidden + PROPRIO, h, vb.pp("fuse"))?,
            film: linear(cfg.cce_dim, 2 * h, vb.pp("film"))?,
            hidden: linear(h, h, vb.pp("hidden"))?,
            pose: linear(h, cfg.chunk * 6, vb.pp("head_pose"))?,
            w: linear(h, 6, vb.pp("head_w"))?,
            frame: linear(h, 6, vb.pp("head_frame"))?,
            s: linear(h, 6, vb.pp("head_s"))?,
            grip: linear(h, 1, vb.pp("head_grip"))?,
            cfg: cfg.clone(),
        })
    }

    /// The config.
    pub fn config(&self) -> &LocalConfig {
        &self.cfg
    }

    /// Forward: history `[B, M, 7]`, proprio `[B, 7]`, context `[B, cce_dim]`.
    pub fn forward(
        &self,
        hist: &Tensor,
        proprio: &Tensor,
        cce: &Tensor,
    ) -> candle_core::Result<LocalOutputs> {
        let (b, m, _) = hist.dims3()?;
        let mut h = Tensor::zeros((b, self.cfg.gru_hidden), hist.dtype(), hist.device())?;
        for i in 0..m {
            h = self.gru.step(&hist.narrow(1, i, 1)?.squeeze(1)?, &h)?;
        }
        let x = self.fuse.forward(&Tensor::cat(&[&h, proprio], 1)?)?;
        let n = self.cfg.head_hidden;
        let gb = self.film.forward(cce)?;
        let x = x
            .broadcast_mul(&(gb.narrow(1, 0, n)? + 1.0)?)?
            .broadcast_add(&gb.narrow(1, n, n)?)?
            .relu()?;
        let x = self.hidden.forward(&x)?.relu()?;
        Ok(LocalOutputs {
            pose: self.pose.forward(&x)?,
            w_ref: self.w.forward(&x)?,
            frame: self.frame.forward(&x)?,
            s_logits: self.s.forward(&x)?,
            gripper: self.grip.forward(&x)?,
        })
    }
}

/// Binary cross-entropy with logits, `mean(softplus(x) − x·y)` from core ops.
pub(super) fn bce_logits(x: &Tensor, y: &Tensor) -> candle_core::Result<Tensor> {
    let sp = (x.relu()? + ((x.abs()? * -1.0)?.exp()? + 1.0)?.log()?)?;
    (sp - (x * y)?)?.mean_all()
}

/// The targets of one batch.
#[derive(Debug, Clone)]
pub struct LocalTargets {
    /// `[B, chunk·6]`.
    pub pose: Tensor,
    /// `[B, 6]`.
    pub w_ref: Tensor,
    /// `[B, 6]`.
    pub frame: Tensor,
    /// `[B, 6]` in {0, 1}.
    pub s: Tensor,
    /// `[B, 1]`.
    pub gripper: Tensor,
}

/// The local policy's loss (scalar).
pub fn loss(o: &LocalOutputs, t: &LocalTargets) -> candle_core::Result<Tensor> {
    let mse = |a: &Tensor, b: &Tensor| (a - b)?.sqr()?.mean_all();
    let l = (mse(&o.pose, &t.pose)? + mse(&o.w_ref, &t.w_ref)?)?;
    let l = (l + mse(&o.frame, &t.frame)?)?;
    let l = (l + bce_logits(&o.s_logits, &t.s)?)?;
    l + mse(&sigmoid(&o.gripper)?, &t.gripper)?
}
