//! How precisely features tell a continuous quantity: ridge regression (a linear kernel on
//! centred features), scored by cross-validation whose folds group whole episodes (frames of
//! one episode are correlated), against the constant predictor. The regression counterpart of
//! [`crate::probe`]'s classifier; `examples/aim_probe.rs` (raw pixels → the socket's position)
//! and hire-examples' `feature_probe` (a trained reasoner's features → the same) use it.

use nalgebra::{DMatrix, DVector};
use std::fmt;

/// Cross-validated ridge regression of each target column on the features.
#[derive(Debug, Clone, PartialEq)]
pub struct RidgeReport {
    /// Frames (rows).
    pub frames: usize,
    /// The constant predictor's RMS error per target column (the target's spread).
    pub constant: Vec<f64>,
    /// `(alpha, RMS error per target column)` of the held-out predictions, per ridge strength
    /// (relative to the mean diagonal of the training kernel).
    pub by_alpha: Vec<(f64, Vec<f64>)>,
}

impl RidgeReport {
    /// The ridge strength with the smallest summed error, and its errors.
    pub fn best(&self) -> Option<&(f64, Vec<f64>)> {
        self.by_alpha
            .iter()
            .filter(|(_, e)| e.iter().all(|v| v.is_finite()))
            .min_by(|a, b| a.1.iter().sum::<f64>().total_cmp(&b.1.iter().sum::<f64>()))
    }
}

impl fmt::Display for RidgeReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let cols = |v: &[f64]| {
            v.iter()
                .map(|e| format!("{e:.2}"))
                .collect::<Vec<_>>()
                .join(" / ")
        };
        writeln!(
            f,
            "{} frames; constant predictor {}",
            self.frames,
            cols(&self.constant)
        )?;
        for (a, e) in &self.by_alpha {
            writeln!(f, "  alpha {a:<7} {}", cols(e))?;
        }
        if let Some((a, e)) = self.best() {
            writeln!(f, "  best alpha {a}: {}", cols(e))?;
        }
        Ok(())
    }
}

/// Ridge regression of `y` (`n × t`) on `x` (`n × p`) with `folds` folds: row `i` is held out
/// in fold `groups[i] % folds`. Rows are frames, `groups` their episodes.
pub fn cross_validated_ridge(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    groups: &[usize],
    folds: usize,
    alphas: &[f64],
) -> RidgeReport {
    let n = x.nrows();
    let constant = (0..y.ncols())
        .map(|c| {
            let col: DVector<f64> = y.column(c).into();
            let m = col.mean();
            (col.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n.max(1) as f64).sqrt()
        })
        .collect();
    let mut sq = vec![vec![0.0; y.ncols()]; alphas.len()];
    let mut solved = vec![true; alphas.len()];
    for f in 0..folds {
        let test: Vec<usize> = (0..n).filter(|&i| groups[i] % folds == f).collect();
        let train: Vec<usize> = (0..n).filter(|&i| groups[i] % folds != f).collect();
        if test.is_empty() || train.is_empty() {
            continue;
        }
        let xt = x.select_rows(&train);
        let mean = xt.row_mean();
        let center = |mut m: DMatrix<f64>| {
            for mut r in m.row_iter_mut() {
                r -= &mean;
            }
            m
        };
        let xt = center(xt);
        let xs = center(x.select_rows(&test));
        let yt = y.select_rows(&train);
        let ymean = yt.row_mean();
        let mut ytc = yt;
        for mut r in ytc.row_iter_mut() {
            r -= &ymean;
        }
        let k = &xt * xt.transpose();
        let ks = &xs * xt.transpose();
        let scale = k.trace() / train.len() as f64;
        for (a, &alpha) in alphas.iter().enumerate() {
            let mut reg = k.clone();
            for i in 0..train.len() {
                reg[(i, i)] += alpha * scale;
            }
            let Some(ch) = reg.cholesky() else {
                solved[a] = false;
                continue;
            };
            let pred = &ks * ch.solve(&ytc);
            for (r, &i) in test.iter().enumerate() {
                for c in 0..y.ncols() {
                    let e = pred[(r, c)] + ymean[c] - y[(i, c)];
                    sq[a][c] += e * e;
                }
            }
        }
    }
    let by_alpha = alphas
        .iter()
        .zip(sq)
        .zip(solved)
        .map(|((&a, s), ok)| {
            let e = s
                .into_iter()
                .map(|v| {
                    if ok {
                        (v / n.max(1) as f64).sqrt()
                    } else {
                        f64::NAN
                    }
                })
                .collect();
            (a, e)
        })
        .collect();
    RidgeReport {
        frames: n,
        constant,
        by_alpha,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ridge_recovers_a_linear_target_and_not_noise() {
        // y0 = 2·x0 − x1 exactly; y1 independent of x.
        let n = 200;
        let mut s = 1u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let x = DMatrix::from_fn(n, 3, |_, _| r());
        let y = DMatrix::from_fn(n, 2, |i, c| {
            if c == 0 {
                2.0 * x[(i, 0)] - x[(i, 1)]
            } else {
                0.0
            }
        });
        let mut y = y;
        for i in 0..n {
            y[(i, 1)] = r();
        }
        let groups: Vec<usize> = (0..n).map(|i| i / 4).collect();
        let rep = cross_validated_ridge(&x, &y, &groups, 5, &[1e-6, 1.0]);
        let (_, e) = &rep.by_alpha[0];
        assert!(e[0] < 1e-3 * rep.constant[0], "{rep}");
        assert!(e[1] > 0.9 * rep.constant[1], "{rep}");
        assert_eq!(rep.best().map(|b| b.0), Some(1e-6));
    }
}
