//! Flow-matching helpers of the baselines on the ISR's action expert, one decision's inputs
//! and outputs, and the normalization of wrenches.
//!
//! Units: wrenches N, N·m (TCP frame); actions relative to the current TCP pose (m, rad, world
//! frame) and the gripper opening (0..1); time in s.

use candle_core::{Tensor, D};
use hire_isr::expert::{ActionExpert, PrefixKv};
use hire_isr::model::FlowNoise;
use hire_isr::NormStats;

/// Flow-matching noise for a batch of `b`: `ε ~ N(0, I) [b, H, 7]`, `τ ~ Beta(α, β)` mapped to
/// `[0.001, 1]` (the ISR trainer's distribution, [`hire_isr::train::flow_noise`]).
pub use hire_isr::train::flow_noise;

/// `L_flow = mean ‖v(x_τ, τ) − (ε − A)‖²` with `x_τ = τ ε + (1 − τ) A`, the expert attending
/// to `kv` and adding the late-fusion term `late` (if any) before its output projection. `A`
/// (`actions`) is the flow's target: the normalized chunk, or under residual flow the
/// remainder after the chunk head ([`hire_isr::residual::flow_target`]).
pub fn flow_loss(
    expert: &ActionExpert,
    kv: &PrefixKv,
    late: Option<&Tensor>,
    actions: &Tensor,
    noise: &FlowNoise,
) -> candle_core::Result<Tensor> {
    let b = noise.tau.dim(0)?;
    let tau3 = noise.tau.reshape((b, 1, 1))?;
    let x = (noise.eps.broadcast_mul(&tau3)? + actions.broadcast_mul(&(1.0 - &tau3)?)?)?;
    let u = (&noise.eps - actions)?;
    let te = expert.time_embedding(&noise.tau)?;
    let v = expert.velocity_te_late(&x, &te, kv, late)?;
    (v - u)?.sqr()?.mean_all()
}

/// One decision's inputs, flow noise and output, as HIRE's ISR reasoner makes them
/// ([`hire_isr::reasoner`]).
pub use hire_isr::reasoner::{decision_inputs, decision_noise, decision_output};

/// `[B, T, 6]` raw wrench → normalized by separate force (N) and moment (N·m) scales.
pub fn normalize_wrench(w: &Tensor, norm: &NormStats) -> candle_core::Result<Tensor> {
    let f = 1.0 / norm.force_scale.max(1e-9) as f32;
    let m = 1.0 / norm.moment_scale.max(1e-9) as f32;
    let s = Tensor::from_vec(vec![f, f, f, m, m, m], 6, w.device())?;
    w.broadcast_mul(&s)
}

/// The newest bin of a history `[B, T, 6]`, mask `[B, T]` → normalized wrench `[B, 1, 6]`
/// (zero where the bin is invalid).
pub fn newest_wrench(
    h: &hire_core::HistoryTensors,
    norm: &NormStats,
) -> candle_core::Result<Tensor> {
    let t = h.wrench.dim(1)?;
    let w = h.wrench.narrow(1, t - 1, 1)?;
    let m = h.mask.narrow(1, t - 1, 1)?.unsqueeze(D::Minus1)?;
    normalize_wrench(&w, norm)?.broadcast_mul(&m)
}
