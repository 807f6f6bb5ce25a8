//! The local policy's config and the dataset statistics it is trained with.

use super::*;

/// Sizes of the local policy (stored in its checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalConfig {
    /// Executor rate (Hz).
    pub rate_hz: f64,
    /// Wrench history window (s).
    pub history_s: f64,
    /// Sampling rate of the history (Hz).
    pub history_hz: f64,
    /// Pose targets per prediction (at the executor rate).
    pub chunk: usize,
    /// GRU hidden width.
    pub gru_hidden: usize,
    /// Head hidden width.
    pub head_hidden: usize,
    /// Width of the global context.
    pub cce_dim: usize,
    /// Parameter-initialization seed.
    pub seed: u64,
}

impl LocalConfig {
    /// History steps `M`.
    pub fn history_steps(&self) -> usize {
        ((self.history_s * self.history_hz).round() as usize).max(1)
    }

    /// Check sizes.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !(pos(self.rate_hz) && pos(self.history_s) && pos(self.history_hz)) {
            return Err("rate_hz, history_s and history_hz must be positive".into());
        }
        if self.chunk == 0 || self.gru_hidden == 0 || self.head_hidden == 0 || self.cce_dim == 0 {
            return Err("chunk, gru_hidden, head_hidden and the context width must be ≥ 1".into());
        }
        if self.history_steps() > 1000 {
            return Err(format!(
                "history of {} steps: keep history_s · history_hz ≤ 1000",
                self.history_steps()
            ));
        }
        Ok(())
    }
}

/// Dataset statistics of the local policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalStats {
    /// Per-axis wrench minimum (TCP frame; N, N·m).
    pub wrench_min: [f64; 6],
    /// Per-axis wrench maximum (TCP frame; N, N·m).
    pub wrench_max: [f64; 6],
    /// Scale of pose-target and proprioceptive translations (m).
    pub pos_scale: f64,
    /// Scale of pose-target and proprioceptive rotations (rad).
    pub rot_scale: f64,
    /// Scale of reference forces (N).
    pub force_scale: f64,
    /// Scale of reference moments (N·m).
    pub moment_scale: f64,
}
