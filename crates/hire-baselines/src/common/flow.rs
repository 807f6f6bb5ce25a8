//! Flow-matching helpers of the baselines on the ISR's action expert, and the decoding of
//! normalized actions and wrenches.
//!
//! Units: wrenches N, N·m (TCP frame); actions relative to the current TCP pose (m, rad, world
//! frame) and the gripper opening (0..1); time in s.

use crate::error::Result;
use candle_core::{Tensor, D};
use hire_core::{ActionChunk, Observation};
use hire_isr::expert::{ActionExpert, ExpertConfig, PrefixKv, ACTION_DIM};
use hire_isr::model::FlowNoise;
use hire_isr::NormStats;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Flow-matching noise for a batch of `b`: `ε ~ N(0, I) [b, H, 7]`, `τ ~ Beta(α, β)` mapped to
/// `[0.001, 1]` (the ISR trainer's distribution, [`hire_isr::train::flow_noise`]).
pub use hire_isr::train::flow_noise;

/// `L_flow = mean ‖v(x_τ, τ) − (ε − A)‖²` with `x_τ = τ ε + (1 − τ) A`, the expert attending
/// to `kv` and adding the late-fusion term `late` (if any) before its output projection.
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

/// Standard-normal noise `[1, H, 7]` for one decision.
pub fn decision_noise(
    rng: &mut ChaCha8Rng,
    e: &ExpertConfig,
    device: &candle_core::Device,
) -> Result<Tensor> {
    let n = e.horizon * ACTION_DIM;
    let eps: Vec<f32> = (0..n)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    Ok(Tensor::from_vec(eps, (1, e.horizon, ACTION_DIM), device)?)
}

/// Normalized actions `[1, H, 7]` → the absolute chunk from the current TCP pose, in the time
/// base of the training targets: `t0 = obs.t`, action `k` commanded at `obs.t + k·dt` (as in
/// the demonstrations and the ISR).
pub fn decode_chunk(
    obs: &Observation,
    a: &Tensor,
    norm: &NormStats,
    e: &ExpertConfig,
) -> Result<ActionChunk> {
    let a: Vec<f32> = a.flatten_all()?.to_vec1()?;
    let acts: Vec<[f64; ACTION_DIM]> = a
        .chunks(ACTION_DIM)
        .map(|r| {
            let mut o = [0.0; ACTION_DIM];
            for k in 0..ACTION_DIM {
                o[k] = norm.action_mean[k] + norm.action_std[k] * r[k] as f64;
            }
            o
        })
        .collect();
    Ok(hire_isr::data::decision_chunk(obs, e.chunk_dt_s, &acts))
}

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
