//! The IME loss `λρ SmoothL1(ρ) + λ⊥ SmoothL1(δ⊥) + λW MSE(W) + λS BCE(S)` (`+ λR BCE(R)` with
//! the release head) on normalized quantities, built from differentiable primitives.

use super::config::LossWeights;
use super::model::ImeOutputs;
use candle_core::{Result, Tensor};

/// Normalized targets of a batch (same layout as [`ImeOutputs`]).
#[derive(Debug, Clone)]
pub struct ImeTargetTensors {
    /// `[B, 1]`.
    pub rho: Tensor,
    /// `[B, d⊥]`, absent when d⊥ = 0.
    pub delta_perp: Option<Tensor>,
    /// `[B, 6]`.
    pub w_ref: Tensor,
    /// `[B, 6]` of 0/1.
    pub s: Tensor,
    /// `[B, 1]` of 0/1, with the release head.
    pub release: Option<Tensor>,
}

/// The loss terms (scalars) and their weighted sum.
#[derive(Debug, Clone)]
pub struct ImeLoss {
    /// Weighted total.
    pub total: Tensor,
    /// SmoothL1 on ρ.
    pub rho: Tensor,
    /// SmoothL1 on δ⊥ (0 when d⊥ = 0).
    pub delta_perp: Tensor,
    /// MSE on W_ref.
    pub wrench: Tensor,
    /// BCE on S.
    pub selection: Tensor,
    /// BCE on the release logit (0 without the release head).
    pub release: Tensor,
}

/// Mean SmoothL1 (β = 1): `0.5 d²` for `|d| < 1`, `|d| − 0.5` otherwise.
pub fn smooth_l1(pred: &Tensor, target: &Tensor) -> Result<Tensor> {
    let a = (pred - target)?.abs()?;
    let m = a.clamp(0f32, 1f32)?;
    let quad = (m.sqr()? * 0.5)?;
    (quad + (a - m)?)?.mean_all()
}

/// Mean squared error.
pub fn mse(pred: &Tensor, target: &Tensor) -> Result<Tensor> {
    (pred - target)?.sqr()?.mean_all()
}

/// Mean binary cross-entropy with logits, stable form
/// `max(x, 0) − x·y + log(1 + e^{−|x|})`.
pub fn bce_with_logits(logits: &Tensor, target: &Tensor) -> Result<Tensor> {
    let relu = logits.relu()?;
    let xy = (logits * target)?;
    let soft = ((logits.abs()?.neg()?.exp()? + 1.0)?).log()?;
    ((relu - xy)? + soft)?.mean_all()
}

/// Mean binary cross-entropy with logits, positives weighted by `pos_weight` (PyTorch's
/// `BCEWithLogitsLoss(pos_weight=…)`): `w·y·softplus(−x) + (1 − y)·softplus(x)`, with
/// `softplus(x) = max(x, 0) + log(1 + e^{−|x|})` and `softplus(−x) = softplus(x) − x`.
/// `pos_weight = 1` is [`bce_with_logits`].
pub fn weighted_bce_with_logits(
    logits: &Tensor,
    target: &Tensor,
    pos_weight: f64,
) -> Result<Tensor> {
    let sp = (logits.relu()? + ((logits.abs()?.neg()?.exp()? + 1.0)?).log()?)?;
    let sp_neg = (&sp - logits)?;
    let pos = ((target * sp_neg)? * pos_weight)?;
    let neg = (target.affine(-1.0, 1.0)? * sp)?;
    (pos + neg)?.mean_all()
}

/// The weighted IME loss.
pub fn ime_loss(out: &ImeOutputs, tgt: &ImeTargetTensors, w: &LossWeights) -> Result<ImeLoss> {
    let rho = smooth_l1(&out.rho, &tgt.rho)?;
    let delta_perp = match (&out.delta_perp, &tgt.delta_perp) {
        (Some(p), Some(t)) => smooth_l1(p, t)?,
        _ => Tensor::zeros((), rho.dtype(), rho.device())?,
    };
    let wrench = mse(&out.w_ref, &tgt.w_ref)?;
    let selection = bce_with_logits(&out.s_logits, &tgt.s)?;
    let release = match (&out.release_logit, &tgt.release) {
        (Some(p), Some(t)) => weighted_bce_with_logits(p, t, w.release_pos_weight)?,
        (None, None) => Tensor::zeros((), rho.dtype(), rho.device())?,
        _ => candle_core::bail!(
            "the release head and its target must both be present or both absent \
             (network and dataset built from different configs)"
        ),
    };
    let total = (((((&rho * w.rho)? + (&delta_perp * w.delta_perp)?)? + (&wrench * w.wrench)?)?
        + (&selection * w.selection)?)?
        + (&release * w.release)?)?;
    Ok(ImeLoss {
        total,
        rho,
        delta_perp,
        wrench,
        selection,
        release,
    })
}
