//! A user history encoder, `peak-abs`: one force token from the largest |value| of each wrench
//! axis over the valid bins of the window, normalized by the dataset's scales (which the build
//! context hands every encoder) and projected to the backbone width.
//!
//! All it takes: this file and an overlay that names it (`user-configs/ablations/peak-encoder.toml`).

use hire_core::candle_core::{Result, Tensor, D};
use hire_core::candle_nn::{linear, Linear, Module};
use hire_core::{HistoryEncoder, HistoryTensors};

struct PeakAbs {
    scale: Tensor,
    proj: Linear,
    out_dim: usize,
}

impl HistoryEncoder for PeakAbs {
    fn num_tokens(&self) -> usize {
        1
    }
    fn token_dim(&self) -> usize {
        self.out_dim
    }
    fn forward(&self, h: &HistoryTensors, _train: bool) -> Result<Tensor> {
        // [B, T, 6] → masked |w| / scale → max over T → [B, 6] → [B, 1, out].
        let m = h.mask.unsqueeze(D::Minus1)?;
        let w = h
            .wrench
            .abs()?
            .broadcast_mul(&self.scale)?
            .broadcast_mul(&m)?;
        self.proj.forward(&w.max(1)?)?.unsqueeze(1)
    }
}

/// `[policy.encoder]` of `peak-abs`: nothing to set.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {}

hire_core::register_history_encoder!(
    "peak-abs",
    "user example: one token from each axis' peak |wrench| over the window",
    |part, ctx| {
        let _: Params = part.params()?;
        let (f, m) = (
            1.0 / ctx.scales.force_n as f32,
            1.0 / ctx.scales.moment_nm as f32,
        );
        let err = |e: hire_core::candle_core::Error| part.error(format!("cannot build: {e}"));
        let scale = Tensor::from_vec(vec![f, f, f, m, m, m], 6, ctx.vb.device()).map_err(err)?;
        let proj = linear(6, ctx.out_dim, ctx.vb.pp("proj")).map_err(err)?;
        Ok(Box::new(PeakAbs {
            scale,
            proj,
            out_dim: ctx.out_dim,
        }))
    }
);
