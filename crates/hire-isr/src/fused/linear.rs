//! `x W + b` over the last dim, optionally followed by GELU, as one graph node with its
//! backward; [`affine_grads`] is the backward the causal convolution shares.

use super::gemm::{affine, col_sums, gemm_par, par_rows2, sgemm, Mat, Out};
use super::pointwise::{gelu, gelu_parts};
use super::storage::{apply3, cpu_tensor, last_dim, read, read3, usable};
use super::storage::{Arg, Grads3, Kernel3, Saved};
use candle_core::{Layout, Result, Shape, Tensor};

/// `(rows, in, out)` of `x [.., in] · w [in, out] + b [out]`.
fn linear_dims(x: &Layout, w: &Layout, b: &Layout) -> Result<(usize, usize, usize)> {
    let k = last_dim(x);
    let (wk, n) = match w.shape().dims() {
        [wk, n] => (*wk, *n),
        d => candle_core::bail!("fused linear: weight must be [in, out], got {d:?}"),
    };
    if wk != k || b.shape().elem_count() != n {
        candle_core::bail!(
            "fused linear: input width {k}, weight {:?}, bias {:?}",
            w.shape().dims(),
            b.shape().dims()
        );
    }
    Ok((x.shape().elem_count() / k.max(1), k, n))
}

/// `y ← gelu(y)` in place (rows `n` wide), returning `gelu'(y)`.
fn gelu_in_place(y: &mut [f32], n: usize) -> Vec<f32> {
    let mut d = vec![0f32; y.len()];
    par_rows2(y, n, &mut d, n, |_, ya, da| {
        for (v, d) in ya.iter_mut().zip(da.iter_mut()) {
            let (s, dv) = gelu_parts(*v);
            *d = dv;
            *v *= s;
        }
    });
    d
}

/// The gradients of an affine map: the input's (when asked for), the weight's, the bias's.
pub(super) struct AffineGrads {
    pub dx: Option<Vec<f32>>,
    pub dw: Vec<f32>,
    pub db: Vec<f32>,
}

/// The gradients of `y = x w + b` (`x [rows, k]`, `w [k, n]`) from `g = ∂y [rows, n]`:
/// `x`'s (`g wᵀ`, only when `need_dx`), `w`'s (`xᵀ g`) and `b`'s (the column sums of `g`).
pub(super) fn affine_grads(
    x: &[f32],
    w: &[f32],
    g: &[f32],
    (rows, k, n): (usize, usize, usize),
    need_dx: bool,
) -> Result<AffineGrads> {
    let par = gemm_par();
    let dx = if need_dx {
        let mut dx = vec![0f32; rows * k];
        sgemm(
            Out::set(&mut dx, k),
            Mat::rows(g, rows, n),
            Mat::t(w, n, k),
            par,
        )?;
        Some(dx)
    } else {
        None
    };
    let mut dw = vec![0f32; k * n];
    sgemm(
        Out::set(&mut dw, n),
        Mat::t(x, k, rows),
        Mat::rows(g, rows, n),
        par,
    )?;
    Ok(AffineGrads {
        dx,
        dw,
        db: col_sums(g, n),
    })
}

struct LinearOp {
    /// Whether the input needs a gradient.
    dx: bool,
    /// `Some`: a GELU follows; holds `gelu'(pre-activation)` from the forward for the backward.
    gelu: Option<Saved<Vec<f32>>>,
}

impl Kernel3 for LinearOp {
    const NAME: &'static str = "hire-linear";
    fn fwd(&self, [x, w, b]: [Arg<'_>; 3]) -> Result<(Vec<f32>, Shape)> {
        let (rows, k, n) = linear_dims(x.layout, w.layout, b.layout)?;
        let mut y = affine(x.data, w.data, b.data, (rows, k))?;
        if let Some(slot) = &self.gelu {
            slot.put(gelu_in_place(&mut y, n));
        }
        let mut dims = x.dims().to_vec();
        if let Some(d) = dims.last_mut() {
            *d = n;
        }
        Ok((y, Shape::from(dims)))
    }
    fn bwd(&self, [x, w, b]: [&Tensor; 3], _res: &Tensor, g: &Tensor) -> Result<Grads3> {
        let (k, n) = w.dims2()?;
        let rows = g.elem_count() / n.max(1);
        let gp: Option<Vec<f32>> = match &self.gelu {
            None => None,
            Some(slot) => {
                let d = match slot.take() {
                    Some(d) => d,
                    None => {
                        // Backward run twice: recompute the pre-activation.
                        let mut pre = read3([x, w, b], |x, w, b| affine(x, w, b, (rows, k)))?;
                        gelu_in_place(&mut pre, n)
                    }
                };
                Some(read(g, |g| {
                    Ok(g.iter().zip(&d).map(|(g, d)| g * d).collect())
                })?)
            }
        };
        let g = match gp {
            Some(v) => cpu_tensor(v, g.shape().clone())?,
            None => g.clone(),
        };
        let AffineGrads { dx, dw, db } = read3([x, w, &g], |x, w, g| {
            affine_grads(x, w, g, (rows, k, n), self.dx)
        })?;
        let dx = dx.map(|v| cpu_tensor(v, x.shape().clone())).transpose()?;
        Ok((dx, Some(cpu_tensor(dw, (k, n))?), Some(cpu_tensor(db, n)?)))
    }
}

/// `x W + b` over the last dim of `x` (`W: [in, out]`, `b: [out]`) as one graph node.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> Result<Tensor> {
    if !usable(x) || !usable(w) || !usable(b) {
        let (k, n) = w.dims2()?;
        let dims = x.dims().to_vec();
        let rows = x.elem_count() / k.max(1);
        let y = x.reshape((rows, k))?.matmul(w)?.broadcast_add(b)?;
        let mut out = dims;
        if let Some(l) = out.last_mut() {
            *l = n;
        }
        return y.reshape(out);
    }
    let op = LinearOp {
        dx: x.track_op(),
        gelu: None,
    };
    apply3(x, w, b, op)
}

/// `gelu(x W + b)` ([`linear`] then [`gelu`]) as one graph node.
pub fn linear_gelu(x: &Tensor, w: &Tensor, b: &Tensor) -> Result<Tensor> {
    if !usable(x) || !usable(w) || !usable(b) {
        return gelu(&linear(x, w, b)?);
    }
    let op = LinearOp {
        dx: x.track_op(),
        gelu: Some(Saved::empty()),
    };
    apply3(x, w, b, op)
}
