//! Fused CPU kernels with backward passes: layer-norm core, GELU and softmax over the last
//! dim. Each replaces 5–9 primitive candle ops (and as many backward ops) by one forward
//! loop and a short backward, which matters at ISR sizes where elementwise traffic, not
//! FLOPs, dominates. Non-f32 or non-CPU inputs fall back to the primitive-op versions.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor, D};

/// The sigmoid-GELU slope: `gelu(x) = x · σ(A x)`.
pub const GELU_A: f32 = 1.702;

fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    let x: &[f32] = s.as_slice()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&x[a..b]),
        None => candle_core::bail!("fused op: input must be contiguous"),
    }
}

fn last_dim(l: &Layout) -> usize {
    l.shape().dims().last().copied().unwrap_or(1).max(1)
}

fn usable(x: &Tensor) -> bool {
    x.dtype() == candle_core::DType::F32 && x.device().is_cpu()
}

struct LnCore {
    eps: f32,
}

impl CustomOp1 for LnCore {
    fn name(&self) -> &'static str {
        "hire-ln-core"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l)?;
        let d = last_dim(l);
        let mut out = vec![0f32; x.len()];
        for (xi, yi) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
            let mean = xi.iter().sum::<f32>() / d as f32;
            let var = xi.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
            let r = 1.0 / (var + self.eps).sqrt();
            for (y, v) in yi.iter_mut().zip(xi) {
                *y = (v - mean) * r;
            }
        }
        Ok((CpuStorage::F32(out), l.shape().clone()))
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
    x.contiguous()?.apply_op1(LnCore { eps: eps as f32 })
}

fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + (-v).exp())
}

struct Gelu;

impl CustomOp1 for Gelu {
    fn name(&self) -> &'static str {
        "hire-gelu"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l)?;
        let out: Vec<f32> = x.iter().map(|v| v * sigmoid(GELU_A * v)).collect();
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }
    fn bwd(&self, arg: &Tensor, _res: &Tensor, g: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            arg.contiguous()?
                .apply_op2_no_bwd(&g.contiguous()?, &GeluBwd)?,
        ))
    }
}

struct GeluBwd;

impl CustomOp2 for GeluBwd {
    fn name(&self) -> &'static str {
        "hire-gelu-bwd"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(s1, l1)?;
        let g = f32_slice(s2, l2)?;
        if x.len() != g.len() {
            candle_core::bail!("gelu backward: {} values vs {} gradients", x.len(), g.len());
        }
        let out: Vec<f32> = x
            .iter()
            .zip(g)
            .map(|(v, gv)| {
                let s = sigmoid(GELU_A * v);
                gv * (s + GELU_A * v * s * (1.0 - s))
            })
            .collect();
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// `x · σ(1.702 x)`.
pub fn gelu(x: &Tensor) -> Result<Tensor> {
    if !usable(x) {
        return x * candle_nn::ops::sigmoid(&(x * GELU_A as f64)?)?;
    }
    x.contiguous()?.apply_op1(Gelu)
}

struct Softmax;

impl CustomOp1 for Softmax {
    fn name(&self) -> &'static str {
        "hire-softmax"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l)?;
        let d = last_dim(l);
        let mut out = vec![0f32; x.len()];
        for (xi, yi) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
            let m = xi.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0.0;
            for (y, v) in yi.iter_mut().zip(xi) {
                *y = (v - m).exp();
                sum += *y;
            }
            let inv = 1.0 / sum;
            yi.iter_mut().for_each(|y| *y *= inv);
        }
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }
    fn bwd(&self, _arg: &Tensor, res: &Tensor, g: &Tensor) -> Result<Option<Tensor>> {
        // dx = y (g − Σ g y)
        let s = (g * res)?.sum_keepdim(D::Minus1)?;
        Ok(Some((g.broadcast_sub(&s)? * res)?))
    }
}

/// Softmax over the last dim.
pub fn softmax(x: &Tensor) -> Result<Tensor> {
    if !usable(x) {
        return candle_nn::ops::softmax(x, D::Minus1);
    }
    x.contiguous()?.apply_op1(Softmax)
}

struct CausalTaps {
    k: usize,
}

fn dims3(l: &Layout) -> Result<(usize, usize, usize)> {
    match l.shape().dims() {
        [b, t, c] => Ok((*b, *t, *c)),
        d => candle_core::bail!("causal taps: expected [B, T, C], got {d:?}"),
    }
}

impl CustomOp1 for CausalTaps {
    fn name(&self) -> &'static str {
        "hire-causal-taps"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l)?;
        let (b, t, c) = dims3(l)?;
        let k = self.k;
        let mut out = vec![0f32; b * t * k * c];
        for bi in 0..b {
            for ti in 0..t {
                let dst = &mut out[(bi * t + ti) * k * c..(bi * t + ti + 1) * k * c];
                for j in 0..k {
                    // tap j reads bin ti − (k − 1) + j
                    if let Some(src_t) = (ti + j).checked_sub(k - 1) {
                        let src = &x[(bi * t + src_t) * c..(bi * t + src_t + 1) * c];
                        dst[j * c..(j + 1) * c].copy_from_slice(src);
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((b, t, k * c))))
    }
    fn bwd(&self, _arg: &Tensor, _res: &Tensor, g: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            g.contiguous()?
                .apply_op1_no_bwd(&CausalTapsBwd { k: self.k })?,
        ))
    }
}

struct CausalTapsBwd {
    k: usize,
}

impl CustomOp1 for CausalTapsBwd {
    fn name(&self) -> &'static str {
        "hire-causal-taps-bwd"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = f32_slice(s, l)?;
        let (b, t, kc) = dims3(l)?;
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
        Ok((CpuStorage::F32(dx), Shape::from((b, t, c))))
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
    x.contiguous()?.apply_op1(CausalTaps { k })
}
