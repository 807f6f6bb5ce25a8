//! `meta/stats.json`: per feature, running min / max / mean / std / count over the exported
//! frames (per channel, shaped `[c, 1, 1]`, for images), as LeRobot stores them.

use serde_json::{json, Value};

/// Per-dimension running statistics of one feature.
#[derive(Default)]
pub(super) struct Stats {
    min: Vec<f64>,
    max: Vec<f64>,
    sum: Vec<f64>,
    sq: Vec<f64>,
    count: u64,
}

impl Stats {
    pub(super) fn add(&mut self, v: &[f64]) {
        if self.min.is_empty() {
            self.min = vec![f64::INFINITY; v.len()];
            self.max = vec![f64::NEG_INFINITY; v.len()];
            self.sum = vec![0.0; v.len()];
            self.sq = vec![0.0; v.len()];
        }
        for (k, x) in v.iter().enumerate().take(self.min.len()) {
            self.min[k] = self.min[k].min(*x);
            self.max[k] = self.max[k].max(*x);
            self.sum[k] += x;
            self.sq[k] += x * x;
        }
        self.count += 1;
    }
    /// `image`: per channel, shaped `[c, 1, 1]` as LeRobot stores image stats.
    pub(super) fn to_json(&self, image: bool) -> Value {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sq
            .iter()
            .zip(&mean)
            .map(|(q, m)| (q / n - m * m).max(0.0).sqrt())
            .collect();
        let shape = |v: &[f64]| -> Value {
            if image {
                json!(v.iter().map(|x| json!([[x]])).collect::<Vec<_>>())
            } else {
                json!(v)
            }
        };
        json!({
            "min": shape(&self.min),
            "max": shape(&self.max),
            "mean": shape(&mean),
            "std": shape(&std),
            "count": [self.count],
        })
    }
}
