//! Parts shared by the slow–fast baselines (`rdp`, `force-policy`): a GRU cell built from
//! primitive ops, wrench scales, the relative-action interpolation of a chunk, the step split
//! of a budget and the executor parts of a hybrid-command executor.

use candle_core::Tensor;
use candle_nn::VarBuilder;
use hire_core::{ContactEntry, Executor, ExecutorParts};
use hire_isr::nn::{linear, Linear};

/// Logistic sigmoid as `(tanh(x/2) + 1) / 2` (core ops only, so it has a backward pass).
pub(crate) fn sigmoid(x: &Tensor) -> candle_core::Result<Tensor> {
    ((x * 0.5)?.tanh()? + 1.0)? * 0.5
}

/// A GRU cell `h' = (1 − z) ⊙ n + z ⊙ h` with `z, r = σ(x W + h U)`, `n = tanh(x W_n + r ⊙ (h U_n))`,
/// from [`Linear`] layers (seeded init, every parameter trained; candle's `GRU` init is not
/// seedable).
#[derive(Debug, Clone)]
pub(crate) struct GruCell {
    wx: Linear,
    wh: Linear,
    hidden: usize,
}

impl GruCell {
    /// Input width `input`, hidden width `hidden`, weights under `vb` (`wx`, `wh`).
    pub(crate) fn new(input: usize, hidden: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(GruCell {
            wx: linear(input, 3 * hidden, vb.pp("wx"))?,
            wh: linear(hidden, 3 * hidden, vb.pp("wh"))?,
            hidden,
        })
    }

    /// One step: `x [B, input]`, `h [B, hidden]` → `h' [B, hidden]`.
    pub(crate) fn step(&self, x: &Tensor, h: &Tensor) -> candle_core::Result<Tensor> {
        use candle_core::Module;
        let n = self.hidden;
        let gx = self.wx.forward(x)?;
        let gh = self.wh.forward(h)?;
        let z = sigmoid(&(gx.narrow(1, 0, n)? + gh.narrow(1, 0, n)?)?)?;
        let r = sigmoid(&(gx.narrow(1, n, n)? + gh.narrow(1, n, n)?)?)?;
        let c = (gx.narrow(1, 2 * n, n)? + (r * gh.narrow(1, 2 * n, n)?)?)?.tanh()?;
        let one_minus = (z.ones_like()? - &z)?;
        (one_minus * c)? + (z * h)?
    }
}

/// The relative-action representation of the ISR (`[dx, dy, dz, rx, ry, rz, g]`, m / rad in
/// the world frame from the decision pose, gripper 0..1) at time `s` seconds after the decision,
/// as [`hire_core::ActionChunk::sample`] runs a chunk that starts at the decision (action `k`
/// at `k·dt`, linear between, held after the last): what the demonstration commanded then.
/// "No motion, current gripper" for an empty chunk or a bad `dt` / `s`.
pub(crate) fn relative_at(acts: &[[f64; 7]], gripper_now: f64, dt: f64, s: f64) -> [f64; 7] {
    let mut rest = [0.0; 7];
    rest[6] = gripper_now;
    if acts.is_empty() || dt.is_nan() || dt <= 0.0 || !s.is_finite() {
        return rest;
    }
    let u = (s / dt).max(0.0);
    let k = u.floor() as usize; // between action k and action k + 1
    if k + 1 >= acts.len() {
        return acts[acts.len() - 1];
    }
    let (a, b) = (acts[k], acts[k + 1]);
    let w = u - k as f64;
    let mut out = [0.0; 7];
    for i in 0..7 {
        out[i] = a[i] + (b[i] - a[i]) * w;
    }
    out
}

/// The per-step losses of one training call (steps already done before a resume are not
/// repeated, so they are not listed).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrainLog {
    /// The fast part's losses (RDP: the tokenizer autoencoder; Force Policy: the local policy).
    pub fast: Vec<f32>,
    /// The slow part's losses (flow-matching loss).
    pub slow: Vec<f32>,
}

/// Executor parts around an executor that emits hybrid commands only: the `cartesian` manifold
/// (instantiated at each interval start, unused by hybrid commands) and the box projector.
pub fn hybrid_parts(executor: Box<dyn Executor>) -> ExecutorParts {
    ExecutorParts {
        executor,
        manifold: Box::new(|e: &ContactEntry| {
            hire_ime::Cartesian::from_entry(e, &hire_ime::manifolds::CartesianParams::default())
                .map(|m| Box::new(m) as Box<dyn hire_core::InteractionManifold>)
                .map_err(Into::into)
        }),
        projector: Box::new(hire_ime::BoxProjector::new()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_interpolation_runs_the_chunk_from_the_decision_and_holds_the_end() {
        let acts = [
            [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
            [0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
            [0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
        ];
        // Action 0 is commanded at the decision, as ActionChunk::sample runs a chunk from t0.
        assert_eq!(relative_at(&acts, 1.0, 0.1, 0.0)[0], 0.1);
        assert_eq!(relative_at(&acts, 1.0, 0.1, 0.0)[6], 0.5);
        assert!((relative_at(&acts, 1.0, 0.1, 0.05)[0] - 0.15).abs() < 1e-12);
        assert!((relative_at(&acts, 1.0, 0.1, 0.15)[0] - 0.3).abs() < 1e-12);
        assert_eq!(relative_at(&acts, 1.0, 0.1, 9.0)[0], 0.4);
        // No chunk or no spacing: stay put with the current gripper.
        assert_eq!(relative_at(&[], 1.0, 0.1, 0.05)[6], 1.0);
        assert_eq!(relative_at(&acts, 1.0, 0.0, 0.05)[0], 0.0);
    }

    #[test]
    fn relative_interpolation_matches_how_a_chunk_is_run() {
        use hire_core::{Action, ActionChunk, Instant};
        let acts: Vec<[f64; 7]> = (0..4)
            .map(|k| [0.01 * (k * k) as f64, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
            .collect();
        let chunk = ActionChunk {
            t0: Instant::from_secs_f64(2.0),
            dt: 0.1,
            actions: acts
                .iter()
                .map(|a| Action {
                    tcp_target: nalgebra::Isometry3::translation(a[0], 0.0, 0.0),
                    gripper: 0.0,
                })
                .collect(),
        };
        for j in 0..50 {
            let s = j as f64 * 0.01;
            let want = chunk.sample(Instant::from_secs_f64(2.0 + s)).unwrap();
            let got = relative_at(&acts, 0.0, 0.1, s)[0];
            assert!(
                (got - want.tcp_target.translation.x).abs() < 1e-9,
                "s = {s}"
            );
        }
    }
}
