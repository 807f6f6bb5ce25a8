//! GELU (elementwise) and softmax (over the last dim), each one graph node with its backward.

use super::storage::{apply1, f32_slice, last_dim, usable, Arg, Kernel1};
use super::GELU_A;
use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor, D};

pub(super) fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + (-v).exp())
}

/// `(σ(A v), gelu'(v))` for `gelu(v) = v · σ(A v)`.
pub(super) fn gelu_parts(v: f32) -> (f32, f32) {
    let s = sigmoid(GELU_A * v);
    (s, s + GELU_A * v * s * (1.0 - s))
}

struct Gelu;

impl Kernel1 for Gelu {
    const NAME: &'static str = "hire-gelu";
    fn fwd(&self, x: Arg<'_>) -> Result<(Vec<f32>, Shape)> {
        let out: Vec<f32> = x.data.iter().map(|v| v * sigmoid(GELU_A * v)).collect();
        Ok((out, x.layout.shape().clone()))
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
            .map(|(v, gv)| gv * gelu_parts(*v).1)
            .collect();
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// `x · σ(1.702 x)`.
pub fn gelu(x: &Tensor) -> Result<Tensor> {
    if !usable(x) {
        return x * candle_nn::ops::sigmoid(&(x * GELU_A as f64)?)?;
    }
    apply1(x, Gelu)
}

struct Softmax;

impl Kernel1 for Softmax {
    const NAME: &'static str = "hire-softmax";
    fn fwd(&self, x: Arg<'_>) -> Result<(Vec<f32>, Shape)> {
        let (x, l) = (x.data, x.layout);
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
        Ok((out, l.shape().clone()))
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
    apply1(x, Softmax)
}
