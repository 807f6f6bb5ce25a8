//! Layer normalization over the last dim: the core `(x − mean)/√(var + ε)` and the affine
//! layer `γ ⊙ core + β`, each one graph node with its backward.

use super::storage::{apply1, apply3, grad_for, last_dim, read, usable, Kernel1};
use super::storage::{cpu_tensor, Arg, Grads3, Kernel3, Saved};
use candle_core::{Result, Shape, Tensor, D};

/// `x̂ = (x − mean)/√(var + ε)` of each `d`-wide row, and `1/√(var + ε)` per row.
fn normalize(x: &[f32], d: usize, eps: f32) -> (Vec<f32>, Vec<f32>) {
    let mut xh = vec![0f32; x.len()];
    let mut rs = Vec::with_capacity(x.len() / d.max(1));
    for (xi, yi) in x.chunks_exact(d).zip(xh.chunks_exact_mut(d)) {
        let mean = xi.iter().sum::<f32>() / d as f32;
        let var = xi.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
        let r = 1.0 / (var + eps).sqrt();
        for (y, v) in yi.iter_mut().zip(xi) {
            *y = (v - mean) * r;
        }
        rs.push(r);
    }
    (xh, rs)
}

struct LnCore {
    eps: f32,
}

impl Kernel1 for LnCore {
    const NAME: &'static str = "hire-ln-core";
    fn fwd(&self, x: Arg<'_>) -> Result<(Vec<f32>, Shape)> {
        let (xh, _) = normalize(x.data, last_dim(x.layout), self.eps);
        Ok((xh, x.layout.shape().clone()))
    }
    fn bwd(&self, arg: &Tensor, res: &Tensor, g: &Tensor) -> Result<Option<Tensor>> {
        // x̂ = res; dx = r (g − mean(g) − x̂ · mean(g x̂)), r = 1/√(var + ε)
        let xc = arg.broadcast_sub(&arg.mean_keepdim(D::Minus1)?)?;
        let r = (xc.sqr()?.mean_keepdim(D::Minus1)? + self.eps as f64)?
            .sqrt()?
            .recip()?;
        let gm = g.mean_keepdim(D::Minus1)?;
        let gx = (g * res)?.mean_keepdim(D::Minus1)?;
        let inner = (g.broadcast_sub(&gm)? - res.broadcast_mul(&gx)?)?;
        Ok(Some(inner.broadcast_mul(&r)?))
    }
}

/// `(x − mean) / √(var + eps)` over the last dim (no affine part).
pub fn layer_norm_core(x: &Tensor, eps: f64) -> Result<Tensor> {
    if !usable(x) {
        let xc = x.broadcast_sub(&x.mean_keepdim(D::Minus1)?)?;
        let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
        return xc.broadcast_div(&(var + eps)?.sqrt()?);
    }
    apply1(x, LnCore { eps: eps as f32 })
}

struct LayerNormOp {
    eps: f32,
    /// The forward's `x̂` and `1/√(var + ε)` per row, for the backward.
    saved: Saved<(Vec<f32>, Vec<f32>)>,
}

impl Kernel3 for LayerNormOp {
    const NAME: &'static str = "hire-layer-norm";
    fn fwd(&self, [x, gamma, beta]: [Arg<'_>; 3]) -> Result<(Vec<f32>, Shape)> {
        let d = last_dim(x.layout);
        let (gamma, beta) = (gamma.data, beta.data);
        if gamma.len() != d || beta.len() != d {
            candle_core::bail!(
                "layer norm: width {d}, gamma {}, beta {}",
                gamma.len(),
                beta.len()
            );
        }
        let (xh, rs) = normalize(x.data, d, self.eps);
        let mut y = vec![0f32; x.data.len()];
        for (yi, hi) in y.chunks_exact_mut(d).zip(xh.chunks_exact(d)) {
            for (((o, h), g), b) in yi.iter_mut().zip(hi).zip(gamma).zip(beta) {
                *o = h * g + b;
            }
        }
        self.saved.put((xh, rs));
        Ok((y, x.layout.shape().clone()))
    }
    fn bwd(&self, [x, gamma, _]: [&Tensor; 3], _res: &Tensor, g: &Tensor) -> Result<Grads3> {
        let d = gamma.elem_count().max(1);
        let (xh, rs) = match self.saved.take() {
            Some(s) => s,
            None => read(x, |xs| Ok(normalize(xs, d, self.eps)))?,
        };
        let (dx, dg, db) = read(g, |g| {
            read(gamma, |gm| {
                let mut dx = vec![0f32; g.len()];
                let mut dg = vec![0f32; d];
                let mut db = vec![0f32; d];
                let mut gg = vec![0f32; d];
                for (((gi, hi), r), dxi) in g
                    .chunks_exact(d)
                    .zip(xh.chunks_exact(d))
                    .zip(&rs)
                    .zip(dx.chunks_exact_mut(d))
                {
                    let (mut m1, mut m2) = (0f32, 0f32);
                    for j in 0..d {
                        dg[j] += gi[j] * hi[j];
                        db[j] += gi[j];
                        gg[j] = gi[j] * gm[j];
                        m1 += gg[j];
                        m2 += gg[j] * hi[j];
                    }
                    let (m1, m2) = (m1 / d as f32, m2 / d as f32);
                    for j in 0..d {
                        dxi[j] = r * (gg[j] - m1 - hi[j] * m2);
                    }
                }
                Ok((dx, dg, db))
            })
        })?;
        let dx = grad_for(dx, x)?;
        Ok((dx, Some(cpu_tensor(dg, d)?), Some(cpu_tensor(db, d)?)))
    }
}

/// Layer normalization over the last dim with its affine part, `γ ⊙ (x − mean)/√(var + ε) + β`,
/// as one graph node.
pub fn layer_norm(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64) -> Result<Tensor> {
    if !(usable(x) && usable(gamma) && usable(beta)) {
        return layer_norm_core(x, eps)?
            .broadcast_mul(gamma)?
            .broadcast_add(beta);
    }
    let op = LayerNormOp {
        eps: eps as f32,
        saved: Saved::empty(),
    };
    apply3(x, gamma, beta, op)
}
