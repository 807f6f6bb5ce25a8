//! Pooled wrench history: what a [`crate::Resampler`] makes of the 100 Hz stream, and what a
//! [`crate::HistoryEncoder`] reads.

use serde::{Deserialize, Serialize};

/// A fixed-rate, fixed-length wrench history ending at a decision time `now`.
///
/// Bins are oldest first; bin `i` covers `(now - (n - i) / rate, now - (n - 1 - i) / rate]`.
/// `t_rel[i]` is the time of the sample kept in bin `i` relative to `now` (s, ≤ 0).
/// Invalid bins (before the episode start, or with no sample) have `valid[i] == false`, zero
/// wrench and `t_rel` at the bin's end. Wrenches are raw (N, N·m) in the TCP frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PooledHistory {
    /// Output rate of the bins (Hz).
    pub rate_hz: f64,
    /// Sample time relative to `now` per bin (s, ≤ 0).
    pub t_rel: Vec<f64>,
    /// `[fx, fy, fz, mx, my, mz]` per bin (N, N·m), TCP frame.
    pub wrench: Vec<[f64; 6]>,
    /// Whether each bin holds a real sample.
    pub valid: Vec<bool>,
}

impl PooledHistory {
    /// Number of bins.
    pub fn len(&self) -> usize {
        self.valid.len()
    }

    /// Whether there are no bins.
    pub fn is_empty(&self) -> bool {
        self.valid.is_empty()
    }

    /// Number of valid bins.
    pub fn num_valid(&self) -> usize {
        self.valid.iter().filter(|v| **v).count()
    }

    /// An all-invalid history of `n` bins at `rate_hz`.
    pub fn empty(n: usize, rate_hz: f64) -> Self {
        let dt = 1.0 / rate_hz;
        PooledHistory {
            rate_hz,
            t_rel: (0..n).map(|i| -((n - 1 - i) as f64) * dt).collect(),
            wrench: vec![[0.0; 6]; n],
            valid: vec![false; n],
        }
    }

    /// Whether the three vectors have the same length.
    pub fn is_consistent(&self) -> bool {
        self.t_rel.len() == self.valid.len() && self.wrench.len() == self.valid.len()
    }
}
