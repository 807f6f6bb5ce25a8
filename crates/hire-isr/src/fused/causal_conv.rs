//! Causal temporal convolution over `[B, T, C]` sequences: the im2col ([`causal_taps`]) and
//! the whole layer `gelu(conv(x)) ⊙ mask` ([`causal_conv_gelu`]), each one graph node with its
//! backward. Bin `t` never reads a later bin.

use super::gemm::{affine, mul_rows, par_rows, par_rows2};
use super::linear::{affine_grads, linear, AffineGrads};
use super::pointwise::{gelu, gelu_parts};
use super::storage::{apply1, apply1_no_bwd, apply3, cpu_tensor, read, read3, usable};
use super::storage::{Arg, Grads3, Kernel1, Kernel3, Saved};
use candle_core::{Result, Shape, Tensor, D};

fn dims3(dims: &[usize]) -> Result<(usize, usize, usize)> {
    match dims {
        [b, t, c] => Ok((*b, *t, *c)),
        d => candle_core::bail!("causal taps: expected [B, T, C], got {d:?}"),
    }
}

/// Causal im2col of `x [B, T, C]` into `[B·T, k·C]` (see [`causal_taps`]).
fn taps_of(x: &[f32], b: usize, t: usize, c: usize, k: usize) -> Vec<f32> {
    let kc = k * c;
    let mut out = vec![0f32; b * t * kc];
    par_rows(&mut out, kc, |r0, chunk| {
        for (i, dst) in chunk.chunks_exact_mut(kc.max(1)).enumerate() {
            let (bi, ti) = ((r0 + i) / t, (r0 + i) % t);
            for j in 0..k {
                // tap j reads bin ti − (k − 1) + j
                if let Some(src_t) = (ti + j).checked_sub(k - 1) {
                    let src = &x[(bi * t + src_t) * c..(bi * t + src_t + 1) * c];
                    dst[j * c..(j + 1) * c].copy_from_slice(src);
                }
            }
        }
    });
    out
}

/// The adjoint of [`taps_of`]: `[B·T, k·C]` → `[B, T, C]` (bin `s` gathers tap `j` of bin
/// `s + k − 1 − j`, `j` ascending).
fn untaps(g: &[f32], b: usize, t: usize, c: usize, k: usize) -> Vec<f32> {
    let kc = k * c;
    let mut dx = vec![0f32; b * t * c];
    par_rows(&mut dx, c, |r0, chunk| {
        for (i, dst) in chunk.chunks_exact_mut(c.max(1)).enumerate() {
            let (bi, si) = ((r0 + i) / t, (r0 + i) % t);
            for j in 0..k {
                let src_t = si + k - 1 - j;
                if src_t < t {
                    let src =
                        &g[(bi * t + src_t) * kc + j * c..(bi * t + src_t) * kc + (j + 1) * c];
                    for (d, v) in dst.iter_mut().zip(src) {
                        *d += v;
                    }
                }
            }
        }
    });
    dx
}

struct CausalTaps {
    k: usize,
}

impl Kernel1 for CausalTaps {
    const NAME: &'static str = "hire-causal-taps";
    fn fwd(&self, x: Arg<'_>) -> Result<(Vec<f32>, Shape)> {
        let (b, t, c) = dims3(x.dims())?;
        let out = taps_of(x.data, b, t, c, self.k);
        Ok((out, Shape::from((b, t, self.k * c))))
    }
    fn bwd(&self, _arg: &Tensor, _res: &Tensor, g: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(apply1_no_bwd(g, CausalTapsBwd { k: self.k })?))
    }
}

/// The adjoint of [`CausalTaps`] as a scatter (tap `j` of bin `t` into bin `t − (k − 1) + j`,
/// bins ascending): the summation order its training curves were recorded with, which
/// [`untaps`] (a gather) does not share.
struct CausalTapsBwd {
    k: usize,
}

impl Kernel1 for CausalTapsBwd {
    const NAME: &'static str = "hire-causal-taps-bwd";
    fn fwd(&self, g: Arg<'_>) -> Result<(Vec<f32>, Shape)> {
        let (b, t, kc) = dims3(g.dims())?;
        let g = g.data;
        let k = self.k;
        let c = kc / k;
        let mut dx = vec![0f32; b * t * c];
        for bi in 0..b {
            for ti in 0..t {
                let src = &g[(bi * t + ti) * kc..(bi * t + ti + 1) * kc];
                for j in 0..k {
                    if let Some(dst_t) = (ti + j).checked_sub(k - 1) {
                        let dst = &mut dx[(bi * t + dst_t) * c..(bi * t + dst_t + 1) * c];
                        for (d, v) in dst.iter_mut().zip(&src[j * c..(j + 1) * c]) {
                            *d += v;
                        }
                    }
                }
            }
        }
        Ok((dx, Shape::from((b, t, c))))
    }
}

/// Causal im2col for a temporal convolution: `x [B, T, C]` → `[B, T, k·C]` where tap `j`
/// of bin `t` is bin `t − (k − 1) + j` (zero before the start). Bin `t` never reads a later bin.
pub fn causal_taps(x: &Tensor, k: usize) -> Result<Tensor> {
    let k = k.max(1);
    if !usable(x) {
        let t = x.dim(1)?;
        let xp = x.pad_with_zeros(1, k - 1, 0)?;
        let taps: Vec<Tensor> = (0..k).map(|j| xp.narrow(1, j, t)).collect::<Result<_>>()?;
        return Tensor::cat(&taps, D::Minus1);
    }
    apply1(x, CausalTaps { k })
}

struct ConvGelu {
    k: usize,
    /// Whether the input needs a gradient.
    dx: bool,
    /// Per bin `[B·T]`: 1 valid, 0 padding.
    mask: Vec<f32>,
    /// The forward's im2col and `mask · gelu'(pre-activation)`, for the backward.
    saved: Saved<(Vec<f32>, Vec<f32>)>,
}

impl ConvGelu {
    /// `(taps, pre-activation)` of `x [B, T, C]`.
    fn pre(
        &self,
        x: &[f32],
        (b, t, c): (usize, usize, usize),
        w: &[f32],
        bias: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let taps = taps_of(x, b, t, c, self.k);
        let pre = affine(&taps, w, bias, (b * t, self.k * c))?;
        Ok((taps, pre))
    }
}

impl Kernel3 for ConvGelu {
    const NAME: &'static str = "hire-causal-conv-gelu";
    fn fwd(&self, [x, w, bias]: [Arg<'_>; 3]) -> Result<(Vec<f32>, Shape)> {
        let (b, t, c) = dims3(x.dims())?;
        let n = bias.layout.shape().elem_count();
        if w.dims() != [self.k * c, n] || self.mask.len() != b * t {
            candle_core::bail!(
                "causal conv: input {:?}, weight {:?}, {} mask values",
                x.dims(),
                w.dims(),
                self.mask.len()
            );
        }
        let (taps, mut pre) = self.pre(x.data, (b, t, c), w.data, bias.data)?;
        let mut dact = vec![0f32; pre.len()];
        let mask = &self.mask;
        par_rows2(&mut pre, n, &mut dact, n, |r0, pa, da| {
            for ((row, drow), m) in pa
                .chunks_exact_mut(n.max(1))
                .zip(da.chunks_exact_mut(n.max(1)))
                .zip(&mask[r0..])
            {
                for (v, d) in row.iter_mut().zip(drow.iter_mut()) {
                    let (s, dv) = gelu_parts(*v);
                    *d = m * dv;
                    *v *= s * m;
                }
            }
        });
        self.saved.put((taps, dact));
        Ok((pre, Shape::from((b, t, n))))
    }
    fn bwd(&self, [x, w, bias]: [&Tensor; 3], _res: &Tensor, g: &Tensor) -> Result<Grads3> {
        let (b, t, c) = x.dims3()?;
        let (kc, n) = w.dims2()?;
        let (taps, dact) = match self.saved.take() {
            Some(s) => s,
            None => {
                // Backward run twice: recompute what the forward saved.
                let (taps, mut dact) =
                    read3([x, w, bias], |xs, ws, bs| self.pre(xs, (b, t, c), ws, bs))?;
                for (row, m) in dact.chunks_exact_mut(n).zip(&self.mask) {
                    for v in row.iter_mut() {
                        *v = m * gelu_parts(*v).1;
                    }
                }
                (taps, dact)
            }
        };
        let gp: Vec<f32> = read(g, |g| Ok(mul_rows(g, &dact, n)))?;
        drop(dact);
        let AffineGrads { dx: gt, dw, db } =
            read(w, |w| affine_grads(&taps, w, &gp, (b * t, kc, n), self.dx))?;
        let dx = match gt {
            Some(gt) => Some(cpu_tensor(untaps(&gt, b, t, c, self.k), (b, t, c))?),
            None => None,
        };
        Ok((dx, Some(cpu_tensor(dw, (kc, n))?), Some(cpu_tensor(db, n)?)))
    }
}

/// `gelu(causal_conv(x)) ⊙ mask` as one graph node: `x [B, T, C]`, `w [k·C, out]` (taps as in
/// [`causal_taps`]), `b [out]`, `mask [B, T]` (not differentiated) → `[B, T, out]`.
pub fn causal_conv_gelu(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    k: usize,
    mask: &Tensor,
) -> Result<Tensor> {
    let k = k.max(1);
    if !usable(x) || !usable(w) || !usable(b) || !usable(mask) {
        let y = linear(&causal_taps(x, k)?, w, b)?;
        return gelu(&y)?.broadcast_mul(&mask.unsqueeze(D::Minus1)?);
    }
    let op = ConvGelu {
        k,
        dx: x.track_op(),
        mask: mask.flatten_all()?.to_vec1::<f32>()?,
        saved: Saved::empty(),
    };
    apply3(x, w, b, op)
}
