//! The five traits every HIRE part and every baseline is built from.
//!
//! | trait | rate | in → out |
//! |---|---|---|
//! | [`Resampler`] | per decision | 100 Hz [`WrenchLog`] → fixed-rate [`PooledHistory`] + mask |
//! | [`HistoryEncoder`] | per decision | pooled history → `K` force-event tokens (candle) |
//! | [`InteractionManifold`] | per executor tick | pose ↔ chart `(ρ, δ⊥)`, task frame, constraints |
//! | [`HybridController`] | 1 kHz | [`HybridCommand`] + [`RobotState`] → [`BackendCommand`] |
//! | [`AuthorityArbiter`] | 100 Hz | [`WrenchSample`] → [`Authority`] |

use crate::{
    Authority, BackendCommand, HybridCommand, Instant, PooledHistory, Pose, Result, RobotState,
    WrenchLog, WrenchSample,
};
use candle_core::{DType, Device, Tensor};
use nalgebra::{DVector, Isometry3};
use std::time::Duration;

/// Turns the 100 Hz wrench stream into a fixed-rate history ending at `now`.
///
/// Invariant (causality): the output depends only on samples with `t <= now`.
pub trait Resampler: Send + Sync {
    /// Pool the samples in `(now - window, now]` into bins at [`Resampler::rate_hz`].
    fn resample(&self, log: &WrenchLog, now: Instant, window: Duration) -> PooledHistory;
    /// The output bin rate (Hz).
    fn rate_hz(&self) -> f64;
}

/// A batch of pooled histories as tensors (f32).
#[derive(Debug, Clone)]
pub struct HistoryTensors {
    /// Raw wrenches `[B, T, 6]` (N, N·m, TCP frame).
    pub wrench: Tensor,
    /// Sample time relative to the decision time `[B, T]` (s, ≤ 0).
    pub t_rel: Tensor,
    /// Validity `[B, T]`, 1.0 = valid bin, 0.0 = padding.
    pub mask: Tensor,
}

impl HistoryTensors {
    /// Stack histories of equal length into a batch.
    pub fn from_histories(hs: &[&PooledHistory], device: &Device) -> Result<Self> {
        let b = hs.len();
        let t = hs.first().map(|h| h.len()).unwrap_or(0);
        if hs.iter().any(|h| h.len() != t || !h.is_consistent()) {
            return Err(crate::Error::invalid(
                "history batch",
                "all pooled histories in a batch must have the same number of bins",
            ));
        }
        let mut w = Vec::with_capacity(b * t * 6);
        let mut tr = Vec::with_capacity(b * t);
        let mut m = Vec::with_capacity(b * t);
        for h in hs {
            for i in 0..t {
                w.extend(h.wrench[i].iter().map(|x| *x as f32));
                tr.push(h.t_rel[i] as f32);
                m.push(if h.valid[i] { 1.0f32 } else { 0.0 });
            }
        }
        let e = |s| move |e| crate::Error::tensor(s, e);
        Ok(HistoryTensors {
            wrench: Tensor::from_vec(w, (b, t, 6), device).map_err(e("history wrench"))?,
            t_rel: Tensor::from_vec(tr, (b, t), device).map_err(e("history t_rel"))?,
            mask: Tensor::from_vec(m, (b, t), device).map_err(e("history mask"))?,
        })
    }

    /// Batch size.
    pub fn batch(&self) -> usize {
        self.mask.dims().first().copied().unwrap_or(0)
    }
}

/// Encodes a pooled wrench history into `K` force-event tokens of width `d`.
///
/// Implementations hold candle parameters created from a `VarBuilder`, so one forward serves
/// both inference and training (gradients flow when `train` is true and the parameters are
/// `Var`s). An encoder with `num_tokens() == 0` (the `none` encoder) returns `[B, 0, d]`.
pub trait HistoryEncoder: Send + Sync {
    /// `K`, the number of tokens produced.
    fn num_tokens(&self) -> usize;
    /// `d`, the width of each token.
    fn token_dim(&self) -> usize;
    /// `[B, K, d]` tokens from a batch; `train` enables train-only behaviour (dropout).
    fn forward(&self, h: &HistoryTensors, train: bool) -> candle_core::Result<Tensor>;

    /// Tokens `[1, K, d]` for one history (inference).
    fn encode(&self, h: &PooledHistory, device: &Device) -> Result<Tensor> {
        let t = HistoryTensors::from_histories(&[h], device)?;
        self.forward(&t, false)
            .and_then(|x| x.to_dtype(DType::F32))
            .map_err(|e| crate::Error::tensor("history encoder forward", e))
    }
}

/// A friction cone on a surface manifold: `‖(W_a, W_b)‖ ≤ μ · W_n` in the task frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionCone {
    /// Coulomb friction coefficient μ (≥ 0).
    pub mu: f64,
    /// Index (0..3) of the normal force axis in the task frame.
    pub normal_axis: usize,
    /// Indices (0..3) of the two tangential force axes in the task frame.
    pub tangential_axes: [usize; 2],
}

/// Constraints a manifold puts on the executor's command, used by the projection QP.
#[derive(Debug, Clone, PartialEq)]
pub struct ManifoldConstraints {
    /// Allowed range of ρ (m or rad).
    pub rho_min: f64,
    /// Allowed range of ρ (m or rad).
    pub rho_max: f64,
    /// Whether ρ may only increase (rotation toward the end-stop).
    pub monotone: bool,
    /// Largest rate of ρ (m/s or rad/s).
    pub max_rho_rate: f64,
    /// Largest transverse correction ‖δ⊥‖₂ (m).
    pub max_delta_perp: f64,
    /// Friction cone on surfaces, if any.
    pub friction: Option<FrictionCone>,
}

/// How a raw command is made feasible on a manifold (see `hire_ime::projection`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProjectionKind {
    /// The weighted-norm projection onto the coupled constraints (ρ interval, δ⊥ ball,
    /// wrench box, zero cone of unselected axes, friction cone): a small conic QP.
    #[default]
    Qp,
    /// Independent per-axis clamps: for charts whose constraints are all boxes (the
    /// `cartesian` chart of the no-manifold ablation).
    Box,
}

/// A local interaction geometry: chart `pose → (ρ, δ⊥)`, its inverse `embed`, the task frame
/// that gives meaning to `W_ref` and `S`, and the constraints on commands.
///
/// Invariants: `chart(embed(ρ, δ⊥)) == (ρ, δ⊥)` for all feasible `(ρ, δ⊥)`, and
/// `embed(chart(p)) == p` for poses `p` on the manifold.
pub trait InteractionManifold: Send + Sync {
    /// The registry name (`surface`, `insertion`, `rotation`, `cartesian`, ...).
    fn name(&self) -> &str;
    /// Dimension of δ⊥.
    fn transverse_dim(&self) -> usize;
    /// Chart: pose (world ← tcp) → `(ρ, δ⊥)`.
    fn chart(&self, pose: &Pose) -> (f64, DVector<f64>);
    /// Embedding: `(ρ, δ⊥)` → pose (world ← tcp).
    fn embed(&self, rho: f64, delta_perp: &DVector<f64>) -> Pose;
    /// The task frame at progress ρ, world ← task: the axes of `S` and `W_ref`.
    fn task_frame(&self, rho: f64) -> Isometry3<f64>;
    /// Constraints on commands.
    fn constraints(&self) -> ManifoldConstraints;
    /// Which projection makes commands feasible here: a property of the geometry, so an
    /// executor never asks for a manifold by name. Default: the QP.
    fn projection(&self) -> ProjectionKind {
        ProjectionKind::Qp
    }
}

/// The 1 kHz controller: turns the current hybrid command into a backend command.
pub trait HybridController: Send {
    /// One control step of `dt` seconds.
    fn step(&mut self, cmd: &HybridCommand, state: &RobotState, dt: f64) -> BackendCommand;
    /// Forget integrator state (new episode or authority change).
    fn reset(&mut self);
}

/// Decides from contact evidence who commands the robot.
pub trait AuthorityArbiter: Send {
    /// Feed one wrench sample; returns the authority after it.
    fn update(&mut self, s: &WrenchSample) -> Authority;
    /// The current authority.
    fn authority(&self) -> Authority;
    /// The executor asks to hand back authority (e.g. unloading complete); the arbiter releases
    /// at its next update and then needs fresh onset evidence before granting the executor again.
    fn request_release(&mut self);
    /// Back to [`Authority::Reasoner`] with no history.
    fn reset(&mut self);
}
