//! Fused CPU kernels with backward passes: layer-norm core, GELU and softmax over the last
//! dim. Each replaces 5–9 primitive candle ops (and as many backward ops) by one forward
//! loop and a short backward, which matters at ISR sizes where elementwise traffic, not
//! FLOPs, dominates. Non-f32 or non-CPU inputs fall back to the primitive-op versions.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor, D};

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

// ---------------------------------------------------------------------------------------------
// Matmul-based kernels with their own backward: a linear layer and a causal conv + GELU + mask.
// They call the `gemm` crate (candle's CPU matmul engine) directly, so a layer is one graph
// node instead of 3–6 (reshape, matmul, broadcast add, im2col, GELU, mask), the bias gradient
// is a row sum instead of a strided reduction, and no input gradient is computed for an input
// that needs none (candle's matmul backward always computes both).

fn gemm_par() -> gemm::Parallelism {
    match candle_core::utils::get_num_threads() {
        0 | 1 => gemm::Parallelism::None,
        n => gemm::Parallelism::Rayon(n),
    }
}

/// A strided `rows × cols` f32 matrix view: element `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
struct Mat<'a> {
    data: &'a [f32],
    rs: usize,
    cs: usize,
}

impl<'a> Mat<'a> {
    /// Row-major `[rows, cols]`.
    fn rows(data: &'a [f32], cols: usize) -> Self {
        Mat {
            data,
            rs: cols,
            cs: 1,
        }
    }
    /// The transpose of a row-major `[rows, cols]` matrix.
    fn t(data: &'a [f32], cols: usize) -> Self {
        Mat {
            data,
            rs: 1,
            cs: cols,
        }
    }
    fn holds(&self, rows: usize, cols: usize) -> bool {
        rows == 0 || cols == 0 || self.data.len() > (rows - 1) * self.rs + (cols - 1) * self.cs
    }
}

/// `dst [m, n]` (row-major, row stride `dst_rs`) = `A [m, k] · B [k, n]`, added to `dst` when
/// `acc`.
#[allow(clippy::too_many_arguments)]
fn sgemm(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    dst_rs: usize,
    acc: bool,
    a: Mat<'_>,
    b: Mat<'_>,
    par: gemm::Parallelism,
) -> Result<()> {
    if m == 0 || n == 0 {
        return Ok(());
    }
    let dst_ok = dst.len() >= (m - 1) * dst_rs + n && dst_rs >= n;
    if !dst_ok || !a.holds(m, k) || !b.holds(k, n) {
        candle_core::bail!("fused gemm: buffers too small for [{m}, {k}] · [{k}, {n}]");
    }
    if k == 0 {
        if !acc {
            for r in 0..m {
                dst[r * dst_rs..r * dst_rs + n].fill(0.0);
            }
        }
        return Ok(());
    }
    // SAFETY: the bounds of every element the product reads or writes are checked above.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            acc,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
    Ok(())
}

/// Run `f` on the f32 data of `t` (made contiguous first).
fn read<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = t.contiguous()?;
    let (s, l) = t.storage_and_layout();
    match &*s {
        candle_core::Storage::Cpu(c) => f(f32_slice(c, l)?),
        _ => candle_core::bail!("fused op: CPU tensors only"),
    }
}

fn cpu_tensor(v: Vec<f32>, shape: impl Into<Shape>) -> Result<Tensor> {
    Tensor::from_vec(v, shape.into(), &candle_core::Device::Cpu)
}

/// Run `f(first_row, a_rows, b_rows)` over row blocks of `a` (`wa` wide) and `b` (`wb` wide, as
/// many rows), on up to `get_num_threads()` threads when the work is large enough to pay for them.
fn par_rows2(
    a: &mut [f32],
    wa: usize,
    b: &mut [f32],
    wb: usize,
    f: impl Fn(usize, &mut [f32], &mut [f32]) + Sync,
) {
    let (wa, wb) = (wa.max(1), wb.max(1));
    let rows = a.len() / wa;
    let threads = candle_core::utils::get_num_threads().clamp(1, rows.max(1));
    if threads <= 1 || rows * (wa + wb) < (1 << 16) {
        f(0, a, b);
        return;
    }
    let per = rows.div_ceil(threads);
    std::thread::scope(|s| {
        for (i, (ca, cb)) in a
            .chunks_mut(per * wa)
            .zip(b.chunks_mut(per * wb))
            .enumerate()
        {
            let f = &f;
            s.spawn(move || f(i * per, ca, cb));
        }
    });
}

/// [`par_rows2`] over one output.
fn par_rows(a: &mut [f32], wa: usize, f: impl Fn(usize, &mut [f32]) + Sync) {
    let wa = wa.max(1);
    let rows = a.len() / wa;
    let threads = candle_core::utils::get_num_threads().clamp(1, rows.max(1));
    if threads <= 1 || rows * wa < (1 << 16) {
        f(0, a);
        return;
    }
    let per = rows.div_ceil(threads);
    std::thread::scope(|s| {
        for (i, ca) in a.chunks_mut(per * wa).enumerate() {
            let f = &f;
            s.spawn(move || f(i * per, ca));
        }
    });
}

/// `g ⊙ d` (same lengths), row-parallel.
fn mul_rows(g: &[f32], d: &[f32], n: usize) -> Vec<f32> {
    let mut out = vec![0f32; g.len()];
    par_rows(&mut out, n, |r0, chunk| {
        let o = r0 * n.max(1);
        for (i, v) in chunk.iter_mut().enumerate() {
            *v = g[o + i] * d[o + i];
        }
    });
    out
}

/// Column sums of a row-major `[rows, n]` matrix.
fn col_sums(g: &[f32], n: usize) -> Vec<f32> {
    let mut out = vec![0f32; n];
    for row in g.chunks_exact(n.max(1)) {
        for (o, v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
    out
}

/// `rows` copies of the bias `b [n]`, row-major.
fn bias_rows(b: &[f32], rows: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows * b.len());
    for _ in 0..rows {
        out.extend_from_slice(b);
    }
    out
}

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

struct LinearOp {
    /// Whether the input needs a gradient.
    dx: bool,
    /// `Some`: a GELU follows; holds `gelu'(pre-activation)` from the forward for the backward.
    gelu: Option<std::sync::Mutex<Option<Vec<f32>>>>,
}

/// `y ← gelu(y)` in place (rows `n` wide), returning `gelu'(y)`.
fn gelu_in_place(y: &mut [f32], n: usize) -> Vec<f32> {
    let mut d = vec![0f32; y.len()];
    par_rows2(y, n, &mut d, n, |_, ya, da| {
        for (v, d) in ya.iter_mut().zip(da.iter_mut()) {
            let s = sigmoid(GELU_A * *v);
            *d = s + GELU_A * *v * s * (1.0 - s);
            *v *= s;
        }
    });
    d
}

impl CustomOp3 for LinearOp {
    fn name(&self) -> &'static str {
        "hire-linear"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (rows, k, n) = linear_dims(l1, l2, l3)?;
        let (x, w, b) = (f32_slice(s1, l1)?, f32_slice(s2, l2)?, f32_slice(s3, l3)?);
        let mut y = bias_rows(b, rows);
        sgemm(
            rows,
            n,
            k,
            &mut y,
            n,
            true,
            Mat::rows(x, k),
            Mat::rows(w, n),
            gemm_par(),
        )?;
        if let Some(slot) = &self.gelu {
            let d = gelu_in_place(&mut y, n);
            if let Ok(mut s) = slot.lock() {
                *s = Some(d);
            }
        }
        let mut dims = l1.shape().dims().to_vec();
        if let Some(d) = dims.last_mut() {
            *d = n;
        }
        Ok((CpuStorage::F32(y), Shape::from(dims)))
    }
    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (k, n) = w.dims2()?;
        let rows = g.elem_count() / n.max(1);
        let par = gemm_par();
        let gp: Option<Vec<f32>> = match &self.gelu {
            None => None,
            Some(slot) => {
                let d = match slot.lock().ok().and_then(|mut s| s.take()) {
                    Some(d) => d,
                    None => {
                        // Backward run twice: recompute the pre-activation.
                        let mut pre = read(x, |xs| {
                            read(w, |ws| {
                                read(b, |bs| {
                                    let mut y = bias_rows(bs, rows);
                                    sgemm(
                                        rows,
                                        n,
                                        k,
                                        &mut y,
                                        n,
                                        true,
                                        Mat::rows(xs, k),
                                        Mat::rows(ws, n),
                                        par,
                                    )?;
                                    Ok(y)
                                })
                            })
                        })?;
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
        read(&g, |g| {
            let dx = if self.dx {
                let mut dx = vec![0f32; rows * k];
                read(w, |w| {
                    sgemm(
                        rows,
                        k,
                        n,
                        &mut dx,
                        k,
                        false,
                        Mat::rows(g, n),
                        Mat::t(w, n),
                        par,
                    )
                })?;
                Some(cpu_tensor(dx, x.shape().clone())?)
            } else {
                None
            };
            let mut dw = vec![0f32; k * n];
            read(x, |x| {
                sgemm(
                    k,
                    n,
                    rows,
                    &mut dw,
                    n,
                    false,
                    Mat::t(x, k),
                    Mat::rows(g, n),
                    par,
                )
            })?;
            let db = col_sums(g, n);
            Ok((dx, Some(cpu_tensor(dw, (k, n))?), Some(cpu_tensor(db, n)?)))
        })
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
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
}

/// `gelu(x W + b)` ([`linear`] then [`gelu`]) as one graph node.
pub fn linear_gelu(x: &Tensor, w: &Tensor, b: &Tensor) -> Result<Tensor> {
    if !usable(x) || !usable(w) || !usable(b) {
        return gelu(&linear(x, w, b)?);
    }
    let op = LinearOp {
        dx: x.track_op(),
        gelu: Some(std::sync::Mutex::new(None)),
    };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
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
/// `s + k − 1 − j`).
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

struct ConvGelu {
    k: usize,
    /// Whether the input needs a gradient.
    dx: bool,
    /// Per bin `[B·T]`: 1 valid, 0 padding.
    mask: Vec<f32>,
    /// The forward's im2col and `mask · gelu'(pre-activation)`, for the backward.
    saved: std::sync::Mutex<Option<(Vec<f32>, Vec<f32>)>>,
}

impl ConvGelu {
    /// `(taps, pre-activation)` of `x [B, T, C]`.
    fn pre(
        &self,
        x: &[f32],
        dims: (usize, usize, usize),
        w: &[f32],
        bias: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let (b, t, c) = dims;
        let n = bias.len();
        let kc = self.k * c;
        let taps = taps_of(x, b, t, c, self.k);
        let mut pre = bias_rows(bias, b * t);
        sgemm(
            b * t,
            n,
            kc,
            &mut pre,
            n,
            true,
            Mat::rows(&taps, kc),
            Mat::rows(w, n),
            gemm_par(),
        )?;
        Ok((taps, pre))
    }
}

impl CustomOp3 for ConvGelu {
    fn name(&self) -> &'static str {
        "hire-causal-conv-gelu"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (b, t, c) = dims3(l1)?;
        let n = l3.shape().elem_count();
        if l2.shape().dims() != [self.k * c, n] || self.mask.len() != b * t {
            candle_core::bail!(
                "causal conv: input {:?}, weight {:?}, {} mask values",
                l1.shape().dims(),
                l2.shape().dims(),
                self.mask.len()
            );
        }
        let (x, w, bias) = (f32_slice(s1, l1)?, f32_slice(s2, l2)?, f32_slice(s3, l3)?);
        let (taps, mut pre) = self.pre(x, (b, t, c), w, bias)?;
        let mut dact = vec![0f32; pre.len()];
        let mask = &self.mask;
        par_rows2(&mut pre, n, &mut dact, n, |r0, pa, da| {
            for ((row, drow), m) in pa
                .chunks_exact_mut(n.max(1))
                .zip(da.chunks_exact_mut(n.max(1)))
                .zip(&mask[r0..])
            {
                for (v, d) in row.iter_mut().zip(drow.iter_mut()) {
                    let s = sigmoid(GELU_A * *v);
                    *d = m * (s + GELU_A * *v * s * (1.0 - s));
                    *v *= s * m;
                }
            }
        });
        if let Ok(mut slot) = self.saved.lock() {
            *slot = Some((taps, dact));
        }
        Ok((CpuStorage::F32(pre), Shape::from((b, t, n))))
    }
    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        bias: &Tensor,
        _res: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, t, c) = x.dims3()?;
        let (kc, n) = w.dims2()?;
        let saved = self.saved.lock().ok().and_then(|mut s| s.take());
        let (taps, dact) = match saved {
            Some(s) => s,
            None => {
                // Backward run twice: recompute what the forward saved.
                let (taps, pre) = read(x, |xs| {
                    read(w, |ws| read(bias, |bs| self.pre(xs, (b, t, c), ws, bs)))
                })?;
                let mut dact = pre;
                for (row, m) in dact.chunks_exact_mut(n).zip(&self.mask) {
                    for v in row.iter_mut() {
                        let s = sigmoid(GELU_A * *v);
                        *v = m * (s + GELU_A * *v * s * (1.0 - s));
                    }
                }
                (taps, dact)
            }
        };
        let par = gemm_par();
        let gp: Vec<f32> = read(g, |g| Ok(mul_rows(g, &dact, n)))?;
        drop(dact);
        let mut dw = vec![0f32; kc * n];
        sgemm(
            kc,
            n,
            b * t,
            &mut dw,
            n,
            false,
            Mat::t(&taps, kc),
            Mat::rows(&gp, n),
            par,
        )?;
        drop(taps);
        let db = col_sums(&gp, n);
        let dx = if self.dx {
            let mut gt = vec![0f32; b * t * kc];
            read(w, |w| {
                sgemm(
                    b * t,
                    kc,
                    n,
                    &mut gt,
                    kc,
                    false,
                    Mat::rows(&gp, n),
                    Mat::t(w, n),
                    par,
                )
            })?;
            Some(cpu_tensor(untaps(&gt, b, t, c, self.k), (b, t, c))?)
        } else {
            None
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
        saved: std::sync::Mutex::new(None),
    };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
}

// ---------------------------------------------------------------------------------------------
// Multi-head attention as one graph node: the heads are read in place from `[B, N, H·Dh]`
// (no split/merge copies), the weights of the forward are kept for the backward, and the
// batch is split over the matmul threads.

/// Sizes of one attention call: batch, queries, keys, heads, head width.
#[derive(Clone, Copy, Debug)]
struct Geom {
    b: usize,
    n: usize,
    m: usize,
    h: usize,
    dh: usize,
}

/// Where one operand lives: per-batch stride, row stride and column offset (the heads are
/// `dh`-wide column blocks from the offset on).
#[derive(Clone, Copy, Debug)]
struct Operand {
    bs: usize,
    rs: usize,
    off: usize,
}

impl Operand {
    fn head<'a>(&self, data: &'a [f32], bi: usize, hi: usize, dh: usize) -> Mat<'a> {
        let start = bi * self.bs + self.off + hi * dh;
        Mat {
            data: &data[start.min(data.len())..],
            rs: self.rs,
            cs: 1,
        }
    }
    fn head_t<'a>(&self, data: &'a [f32], bi: usize, hi: usize, dh: usize) -> Mat<'a> {
        let start = bi * self.bs + self.off + hi * dh;
        Mat {
            data: &data[start.min(data.len())..],
            rs: 1,
            cs: self.rs,
        }
    }
}

/// Run `f(batch index, chunks...)` over the batch on up to `get_num_threads()` threads; each
/// item of `work` is one batch's mutable output chunks.
fn over_batches<T: Send>(work: Vec<T>, f: impl Fn(usize, T) -> Result<()> + Sync) -> Result<()> {
    let threads = candle_core::utils::get_num_threads().clamp(1, work.len().max(1));
    if threads <= 1 {
        return work.into_iter().enumerate().try_for_each(|(i, w)| f(i, w));
    }
    let len = work.len();
    let mut groups: Vec<Vec<(usize, T)>> = (0..threads).map(|_| Vec::new()).collect();
    for (i, w) in work.into_iter().enumerate() {
        groups[i * threads / len].push((i, w));
    }
    std::thread::scope(|s| {
        let handles: Vec<_> = groups
            .into_iter()
            .map(|g| {
                let f = &f;
                s.spawn(move || g.into_iter().try_for_each(|(i, w)| f(i, w)))
            })
            .collect();
        handles.into_iter().try_for_each(|h| {
            h.join()
                .unwrap_or_else(|_| candle_core::bail!("attention thread panicked"))
        })
    })
}

struct AttnInputs<'a> {
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    oq: Operand,
    ok: Operand,
    ov: Operand,
    mask: Option<&'a [f32]>,
    g: Geom,
}

/// Forward: `y [B, N, H·Dh]` and the weights `[B, H, N, M]` (masked keys exactly 0).
fn attn_fwd(a: &AttnInputs<'_>) -> Result<(Vec<f32>, Vec<f32>)> {
    let Geom { b, n, m, h, dh } = a.g;
    let d = h * dh;
    let scale = 1.0 / (dh as f32).sqrt();
    let mut y = vec![0f32; b * n * d];
    let mut w = vec![0f32; b * h * n * m];
    let work: Vec<(&mut [f32], &mut [f32])> = y
        .chunks_mut((n * d).max(1))
        .zip(w.chunks_mut((h * n * m).max(1)))
        .collect();
    over_batches(work, |bi, (yb, wb)| {
        let mb = a.mask.map(|mk| &mk[bi * m..(bi + 1) * m]);
        for hi in 0..h {
            let s = &mut wb[hi * n * m..(hi + 1) * n * m];
            sgemm(
                n,
                m,
                dh,
                s,
                m,
                false,
                a.oq.head(a.q, bi, hi, dh),
                a.ok.head_t(a.k, bi, hi, dh),
                gemm::Parallelism::None,
            )?;
            for row in s.chunks_exact_mut(m.max(1)) {
                match mb {
                    Some(mk) => {
                        for (x, mv) in row.iter_mut().zip(mk) {
                            *x = *x * scale + (mv - 1.0) * 1e9;
                        }
                    }
                    None => row.iter_mut().for_each(|x| *x *= scale),
                }
                let mx = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let mut sum = 0.0;
                for x in row.iter_mut() {
                    *x = (*x - mx).exp();
                    sum += *x;
                }
                let inv = 1.0 / sum;
                match mb {
                    Some(mk) => row.iter_mut().zip(mk).for_each(|(x, mv)| *x *= inv * mv),
                    None => row.iter_mut().for_each(|x| *x *= inv),
                }
            }
            sgemm(
                n,
                dh,
                m,
                &mut yb[hi * dh..],
                d,
                false,
                Mat::rows(s, m),
                a.ov.head(a.v, bi, hi, dh),
                gemm::Parallelism::None,
            )?;
        }
        Ok(())
    })?;
    Ok((y, w))
}

/// Backward: `(dq [B, N, D], dk [B, M, D], dv [B, M, D])` from `dy [B, N, D]` and the forward's
/// weights. The softmax Jacobian uses the masked weights: with a 0/1 mask they equal the
/// softmax on valid keys and are exactly 0 on masked ones, as the softmax itself is there.
fn attn_bwd(a: &AttnInputs<'_>, w: &[f32], dy: &[f32]) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>)> {
    let Geom { b, n, m, h, dh } = a.g;
    let d = h * dh;
    let scale = 1.0 / (dh as f32).sqrt();
    let mut dq = vec![0f32; b * n * d];
    let mut dk = vec![0f32; b * m * d];
    let mut dv = vec![0f32; b * m * d];
    let work: Vec<_> = dq
        .chunks_mut((n * d).max(1))
        .zip(dk.chunks_mut((m * d).max(1)))
        .zip(dv.chunks_mut((m * d).max(1)))
        .collect();
    let dyo = Operand {
        bs: n * d,
        rs: d,
        off: 0,
    };
    over_batches(work, |bi, ((dqb, dkb), dvb)| {
        let mut ds = vec![0f32; n * m];
        for hi in 0..h {
            let wb = &w[(bi * h + hi) * n * m..(bi * h + hi + 1) * n * m];
            let dyh = dyo.head(dy, bi, hi, dh);
            // dv = wᵀ dy
            sgemm(
                m,
                dh,
                n,
                &mut dvb[hi * dh..],
                d,
                false,
                Mat::t(wb, m),
                dyh,
                gemm::Parallelism::None,
            )?;
            // dw = dy vᵀ
            sgemm(
                n,
                m,
                dh,
                &mut ds,
                m,
                false,
                dyh,
                a.ov.head_t(a.v, bi, hi, dh),
                gemm::Parallelism::None,
            )?;
            let mb = a.mask.map(|mk| &mk[bi * m..(bi + 1) * m]);
            for (dr, wr) in ds.chunks_exact_mut(m.max(1)).zip(wb.chunks_exact(m.max(1))) {
                if let Some(mk) = mb {
                    dr.iter_mut().zip(mk).for_each(|(x, mv)| *x *= mv);
                }
                let dot: f32 = dr.iter().zip(wr).map(|(x, p)| x * p).sum();
                dr.iter_mut()
                    .zip(wr)
                    .for_each(|(x, p)| *x = p * (*x - dot) * scale);
            }
            // dq = ds k ; dk = dsᵀ q
            sgemm(
                n,
                dh,
                m,
                &mut dqb[hi * dh..],
                d,
                false,
                Mat::rows(&ds, m),
                a.ok.head(a.k, bi, hi, dh),
                gemm::Parallelism::None,
            )?;
            sgemm(
                m,
                dh,
                n,
                &mut dkb[hi * dh..],
                d,
                false,
                Mat::t(&ds, m),
                a.oq.head(a.q, bi, hi, dh),
                gemm::Parallelism::None,
            )?;
        }
        Ok(())
    })?;
    Ok((dq, dk, dv))
}

fn attn_check(g: &Geom, lens: [(usize, usize, Operand); 3]) -> Result<()> {
    for (len, rows, o) in lens {
        let need = (g.b.max(1) - 1) * o.bs + (rows.max(1) - 1) * o.rs + o.off + g.h * g.dh;
        if g.b > 0 && rows > 0 && len < need {
            candle_core::bail!("fused attention: operand of {len} values, needs {need}");
        }
    }
    Ok(())
}

struct CrossAttn {
    heads: usize,
    mask: Option<Vec<f32>>,
    saved: std::sync::Mutex<Option<Vec<f32>>>,
}

impl CrossAttn {
    fn geom(&self, q: &[usize], k: &[usize], v: &[usize]) -> Result<Geom> {
        match (q, k, v) {
            ([b, n, d], [bk, m, dk], [bv, mv, dv])
                if b == bk
                    && b == bv
                    && m == mv
                    && d == dk
                    && d == dv
                    && d % self.heads.max(1) == 0 =>
            {
                Ok(Geom {
                    b: *b,
                    n: *n,
                    m: *m,
                    h: self.heads,
                    dh: d / self.heads,
                })
            }
            _ => candle_core::bail!(
                "fused attention: q {q:?}, k {k:?}, v {v:?} with {} heads",
                self.heads
            ),
        }
    }
    fn inputs<'a>(
        &'a self,
        g: Geom,
        q: &'a [f32],
        k: &'a [f32],
        v: &'a [f32],
    ) -> Result<AttnInputs<'a>> {
        let d = g.h * g.dh;
        let oq = Operand {
            bs: g.n * d,
            rs: d,
            off: 0,
        };
        let okv = Operand {
            bs: g.m * d,
            rs: d,
            off: 0,
        };
        attn_check(
            &g,
            [(q.len(), g.n, oq), (k.len(), g.m, okv), (v.len(), g.m, okv)],
        )?;
        if let Some(mk) = &self.mask {
            if mk.len() != g.b * g.m {
                candle_core::bail!(
                    "fused attention: {} mask values for [{}, {}] keys",
                    mk.len(),
                    g.b,
                    g.m
                );
            }
        }
        Ok(AttnInputs {
            q,
            k,
            v,
            oq,
            ok: okv,
            ov: okv,
            mask: self.mask.as_deref(),
            g,
        })
    }
}

impl CustomOp3 for CrossAttn {
    fn name(&self) -> &'static str {
        "hire-attention"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.geom(l1.shape().dims(), l2.shape().dims(), l3.shape().dims())?;
        let (q, k, v) = (f32_slice(s1, l1)?, f32_slice(s2, l2)?, f32_slice(s3, l3)?);
        let (y, w) = attn_fwd(&self.inputs(g, q, k, v)?)?;
        if let Ok(mut s) = self.saved.lock() {
            *s = Some(w);
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }
    fn bwd(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = self.geom(q.dims(), k.dims(), v.dims())?;
        let saved = self.saved.lock().ok().and_then(|mut s| s.take());
        let (dq, dk, dv) = read(q, |qs| {
            read(k, |ks| {
                read(v, |vs| {
                    let a = self.inputs(g, qs, ks, vs)?;
                    let w = match saved {
                        Some(w) => w,
                        None => attn_fwd(&a)?.1,
                    };
                    read(dy, |dys| attn_bwd(&a, &w, dys))
                })
            })
        })?;
        let t = |v: Vec<f32>, like: &Tensor, need: bool| -> Result<Option<Tensor>> {
            if need {
                Ok(Some(cpu_tensor(v, like.shape().clone())?))
            } else {
                Ok(None)
            }
        };
        Ok((
            t(dq, q, q.track_op())?,
            t(dk, k, k.track_op())?,
            t(dv, v, v.track_op())?,
        ))
    }
}

/// Masked multi-head attention `softmax(q kᵀ/√Dh + M) v` as one graph node, heads read in
/// place: `q [B, N, D]`, `k, v [B, M, D]`, `mask [B, M]` of 0/1 (masked keys get exactly zero
/// weight, a query with no valid key gets a zero output) → `[B, N, D]` (heads merged).
pub fn attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: Option<&Tensor>,
    heads: usize,
) -> Result<Tensor> {
    let all = usable(q) && usable(k) && usable(v) && mask.is_none_or(usable);
    if !all {
        let split = |x: &Tensor| -> Result<Tensor> {
            let (b, n, d) = x.dims3()?;
            x.reshape((b, n, heads, d / heads))?
                .transpose(1, 2)?
                .contiguous()
        };
        let (qh, kh, vh) = (split(q)?, split(k)?, split(v)?);
        let dh = qh.dim(D::Minus1)?;
        let s = (qh.matmul(&kh.t()?)? * (1.0 / (dh as f64).sqrt()))?;
        let w = match mask {
            Some(mk) => {
                let (b, m) = mk.dims2()?;
                let mul = mk.reshape((b, 1, 1, m))?;
                softmax(&s.broadcast_add(&((&mul - 1.0)? * 1e9)?)?)?.broadcast_mul(&mul)?
            }
            None => softmax(&s)?,
        };
        let y = w.matmul(&vh)?;
        let (b, h, n, dh) = y.dims4()?;
        return y.transpose(1, 2)?.contiguous()?.reshape((b, n, h * dh));
    }
    let op = CrossAttn {
        heads: heads.max(1),
        mask: mask
            .map(|m| m.flatten_all()?.to_vec1::<f32>())
            .transpose()?,
        saved: std::sync::Mutex::new(None),
    };
    q.contiguous()?
        .apply_op3(&k.contiguous()?, &v.contiguous()?, op)
}

struct QkvAttn {
    heads: usize,
    mask: Option<Vec<f32>>,
    saved: std::sync::Mutex<Option<Vec<f32>>>,
}

impl QkvAttn {
    fn geom(&self, dims: &[usize]) -> Result<Geom> {
        match dims {
            [b, n, d3] if d3 % (3 * self.heads.max(1)) == 0 => Ok(Geom {
                b: *b,
                n: *n,
                m: *n,
                h: self.heads,
                dh: d3 / 3 / self.heads,
            }),
            d => candle_core::bail!("fused self-attention: qkv {d:?} with {} heads", self.heads),
        }
    }
    fn inputs<'a>(&'a self, g: Geom, qkv: &'a [f32]) -> Result<AttnInputs<'a>> {
        let d = g.h * g.dh;
        let o = |off| Operand {
            bs: g.n * 3 * d,
            rs: 3 * d,
            off,
        };
        let (oq, ok, ov) = (o(0), o(d), o(2 * d));
        attn_check(
            &g,
            [
                (qkv.len(), g.n, oq),
                (qkv.len(), g.n, ok),
                (qkv.len(), g.n, ov),
            ],
        )?;
        if let Some(mk) = &self.mask {
            if mk.len() != g.b * g.m {
                candle_core::bail!(
                    "fused self-attention: {} mask values for [{}, {}] keys",
                    mk.len(),
                    g.b,
                    g.m
                );
            }
        }
        Ok(AttnInputs {
            q: qkv,
            k: qkv,
            v: qkv,
            oq,
            ok,
            ov,
            mask: self.mask.as_deref(),
            g,
        })
    }
}

impl CustomOp1 for QkvAttn {
    fn name(&self) -> &'static str {
        "hire-self-attention"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.geom(l.shape().dims())?;
        let (y, w) = attn_fwd(&self.inputs(g, f32_slice(s, l)?)?)?;
        if let Ok(mut s) = self.saved.lock() {
            *s = Some(w);
        }
        Ok((CpuStorage::F32(y), Shape::from((g.b, g.n, g.h * g.dh))))
    }
    fn bwd(&self, qkv: &Tensor, _res: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        let g = self.geom(qkv.dims())?;
        let d = g.h * g.dh;
        let saved = self.saved.lock().ok().and_then(|mut s| s.take());
        let (dq, dk, dv) = read(qkv, |x| {
            let a = self.inputs(g, x)?;
            let w = match saved {
                Some(w) => w,
                None => attn_fwd(&a)?.1,
            };
            read(dy, |dys| attn_bwd(&a, &w, dys))
        })?;
        let mut out = Vec::with_capacity(g.b * g.n * 3 * d);
        for ((q, k), v) in dq
            .chunks_exact(d)
            .zip(dk.chunks_exact(d))
            .zip(dv.chunks_exact(d))
        {
            out.extend_from_slice(q);
            out.extend_from_slice(k);
            out.extend_from_slice(v);
        }
        Ok(Some(cpu_tensor(out, qkv.shape().clone())?))
    }
}

/// Masked multi-head self-attention from one fused projection `qkv [B, N, 3D]` (queries, keys,
/// values side by side, as [`crate::nn::SelfAttention`] computes them) → `[B, N, D]`, one
/// graph node (see [`attention`]).
pub fn self_attention(qkv: &Tensor, mask: Option<&Tensor>, heads: usize) -> Result<Tensor> {
    if !(usable(qkv) && mask.is_none_or(usable)) {
        let d = qkv.dim(D::Minus1)? / 3;
        let part = |i: usize| qkv.narrow(D::Minus1, i * d, d);
        return attention(&part(0)?, &part(1)?, &part(2)?, mask, heads);
    }
    let op = QkvAttn {
        heads: heads.max(1),
        mask: mask
            .map(|m| m.flatten_all()?.to_vec1::<f32>())
            .transpose()?,
        saved: std::sync::Mutex::new(None),
    };
    qkv.contiguous()?.apply_op1(op)
}

struct LayerNormOp {
    eps: f32,
    /// The forward's `x̂` and `1/√(var + ε)` per row, for the backward.
    saved: std::sync::Mutex<Option<(Vec<f32>, Vec<f32>)>>,
}

impl LayerNormOp {
    fn normalize(&self, x: &[f32], d: usize) -> (Vec<f32>, Vec<f32>) {
        let mut xh = vec![0f32; x.len()];
        let mut rs = Vec::with_capacity(x.len() / d.max(1));
        for (xi, yi) in x.chunks_exact(d).zip(xh.chunks_exact_mut(d)) {
            let mean = xi.iter().sum::<f32>() / d as f32;
            let var = xi.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
            let r = 1.0 / (var + self.eps).sqrt();
            for (y, v) in yi.iter_mut().zip(xi) {
                *y = (v - mean) * r;
            }
            rs.push(r);
        }
        (xh, rs)
    }
}

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "hire-layer-norm"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let d = last_dim(l1);
        let (x, gamma, beta) = (f32_slice(s1, l1)?, f32_slice(s2, l2)?, f32_slice(s3, l3)?);
        if gamma.len() != d || beta.len() != d {
            candle_core::bail!(
                "layer norm: width {d}, gamma {}, beta {}",
                gamma.len(),
                beta.len()
            );
        }
        let (xh, rs) = self.normalize(x, d);
        let mut y = vec![0f32; x.len()];
        for (yi, hi) in y.chunks_exact_mut(d).zip(xh.chunks_exact(d)) {
            for (((o, h), g), b) in yi.iter_mut().zip(hi).zip(gamma).zip(beta) {
                *o = h * g + b;
            }
        }
        if let Ok(mut s) = self.saved.lock() {
            *s = Some((xh, rs));
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }
    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        _beta: &Tensor,
        _res: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let d = gamma.elem_count().max(1);
        let saved = self.saved.lock().ok().and_then(|mut s| s.take());
        let (xh, rs) = match saved {
            Some(s) => s,
            None => read(x, |xs| Ok(self.normalize(xs, d)))?,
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
        let dx = if x.track_op() {
            Some(cpu_tensor(dx, x.shape().clone())?)
        } else {
            None
        };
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
        saved: std::sync::Mutex::new(None),
    };
    x.contiguous()?
        .apply_op3(&gamma.contiguous()?, &beta.contiguous()?, op)
}

struct GruSeq {
    /// The forward's states `h_0..h_T` and per step `r, z, n, (h W_hhᵀ + b_hh)_n`, for the
    /// backward.
    saved: std::sync::Mutex<Option<GruSaved>>,
}

struct GruSaved {
    hs: Vec<f32>,
    r: Vec<f32>,
    z: Vec<f32>,
    n: Vec<f32>,
    hn: Vec<f32>,
}

impl GruSeq {
    /// Run the recurrence over `xi [B, T, 3H]` (input projections with their bias).
    fn run(
        &self,
        xi: &[f32],
        whh: &[f32],
        bhh: &[f32],
        b: usize,
        t: usize,
        h: usize,
    ) -> Result<GruSaved> {
        let bh = b * h;
        let mut s = GruSaved {
            hs: vec![0f32; (t + 1) * bh],
            r: vec![0f32; t * bh],
            z: vec![0f32; t * bh],
            n: vec![0f32; t * bh],
            hn: vec![0f32; t * bh],
        };
        for ti in 0..t {
            let mut hh = bias_rows(bhh, b);
            let (prev, next) = s.hs.split_at_mut((ti + 1) * bh);
            let prev = &prev[ti * bh..];
            sgemm(
                b,
                3 * h,
                h,
                &mut hh,
                3 * h,
                true,
                Mat::rows(prev, h),
                Mat::t(whh, h),
                gemm::Parallelism::None,
            )?;
            for bi in 0..b {
                let x = &xi[(bi * t + ti) * 3 * h..(bi * t + ti + 1) * 3 * h];
                let g = &hh[bi * 3 * h..(bi + 1) * 3 * h];
                for j in 0..h {
                    let o = ti * bh + bi * h + j;
                    let r = sigmoid(x[j] + g[j]);
                    let z = sigmoid(x[h + j] + g[h + j]);
                    let nn = (x[2 * h + j] + r * g[2 * h + j]).tanh();
                    next[bi * h + j] = z * prev[bi * h + j] + (1.0 - z) * nn;
                    (s.r[o], s.z[o], s.n[o], s.hn[o]) = (r, z, nn, g[2 * h + j]);
                }
            }
        }
        Ok(s)
    }
}

fn gru_dims(x: &[usize], w: &[usize], bias: &[usize]) -> Result<(usize, usize, usize)> {
    match (x, w, bias) {
        ([b, t, h3], [wr, h], [bl]) if *h3 == 3 * h && wr == h3 && bl == h3 => Ok((*b, *t, *h)),
        _ => candle_core::bail!("fused GRU: xi {x:?}, w_hh {w:?}, b_hh {bias:?}"),
    }
}

impl CustomOp3 for GruSeq {
    fn name(&self) -> &'static str {
        "hire-gru"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (b, t, h) = gru_dims(l1.shape().dims(), l2.shape().dims(), l3.shape().dims())?;
        let s = self.run(
            f32_slice(s1, l1)?,
            f32_slice(s2, l2)?,
            f32_slice(s3, l3)?,
            b,
            t,
            h,
        )?;
        let last = s.hs[t * b * h..].to_vec();
        if let Ok(mut slot) = self.saved.lock() {
            *slot = Some(s);
        }
        Ok((CpuStorage::F32(last), Shape::from((b, h))))
    }
    fn bwd(
        &self,
        xi: &Tensor,
        whh: &Tensor,
        bhh: &Tensor,
        _res: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, t, h) = gru_dims(xi.dims(), whh.dims(), bhh.dims())?;
        let bh = b * h;
        let saved = self.saved.lock().ok().and_then(|mut s| s.take());
        let s = match saved {
            Some(s) => s,
            None => read(xi, |x| {
                read(whh, |w| read(bhh, |bb| self.run(x, w, bb, b, t, h)))
            })?,
        };
        let mut dxi = vec![0f32; b * t * 3 * h];
        let mut dw = vec![0f32; 3 * h * h];
        let mut db = vec![0f32; 3 * h];
        let mut dh = read(g, |g| Ok(g.to_vec()))?;
        let mut dhh = vec![0f32; b * 3 * h];
        read(whh, |w| {
            for ti in (0..t).rev() {
                let prev = &s.hs[ti * bh..(ti + 1) * bh];
                let mut dprev = vec![0f32; bh];
                for bi in 0..b {
                    for j in 0..h {
                        let o = ti * bh + bi * h + j;
                        let (r, z, nn, hn) = (s.r[o], s.z[o], s.n[o], s.hn[o]);
                        let d = dh[bi * h + j];
                        let dz = d * (prev[bi * h + j] - nn);
                        let dan = d * (1.0 - z) * (1.0 - nn * nn);
                        let dar = dan * hn * r * (1.0 - r);
                        let daz = dz * z * (1.0 - z);
                        dprev[bi * h + j] = d * z;
                        let x = &mut dxi[(bi * t + ti) * 3 * h..(bi * t + ti + 1) * 3 * h];
                        (x[j], x[h + j], x[2 * h + j]) = (dar, daz, dan);
                        let y = &mut dhh[bi * 3 * h..(bi + 1) * 3 * h];
                        (y[j], y[h + j], y[2 * h + j]) = (dar, daz, dan * r);
                    }
                }
                for (acc, v) in db.iter_mut().zip(col_sums(&dhh, 3 * h)) {
                    *acc += v;
                }
                sgemm(
                    3 * h,
                    h,
                    b,
                    &mut dw,
                    h,
                    true,
                    Mat::t(&dhh, 3 * h),
                    Mat::rows(prev, h),
                    gemm::Parallelism::None,
                )?;
                sgemm(
                    b,
                    h,
                    3 * h,
                    &mut dprev,
                    h,
                    true,
                    Mat::rows(&dhh, 3 * h),
                    Mat::rows(w, h),
                    gemm::Parallelism::None,
                )?;
                dh = dprev;
            }
            Ok(())
        })?;
        Ok((
            Some(cpu_tensor(dxi, (b, t, 3 * h))?),
            Some(cpu_tensor(dw, (3 * h, h))?),
            Some(cpu_tensor(db, 3 * h)?),
        ))
    }
}

/// The final state `h_T [B, H]` of a GRU (PyTorch's and candle's gate equations: `r, z = σ(..)`,
/// `n = tanh(x_n + r ⊙ (h W_hnᵀ + b_hn))`, `h' = z ⊙ h + (1 − z) ⊙ n`) run from a zero state
/// over input projections `xi [B, T, 3H]` (`x W_ihᵀ + b_ih`, gates `r, z, n`), recurrent weights
/// `w_hh [3H, H]` and bias `b_hh [3H]`, as one graph node (backward through time inside).
pub fn gru_final_state(xi: &Tensor, w_hh: &Tensor, b_hh: &Tensor) -> Result<Tensor> {
    if !(usable(xi) && usable(w_hh) && usable(b_hh)) {
        let (b, t, h3) = xi.dims3()?;
        let h = h3 / 3;
        let mut state = Tensor::zeros((b, h), xi.dtype(), xi.device())?;
        for ti in 0..t {
            let x = xi.narrow(1, ti, 1)?.squeeze(1)?;
            let g = state.matmul(&w_hh.t()?)?.broadcast_add(b_hh)?;
            let part = |v: &Tensor, i: usize| v.narrow(1, i * h, h);
            let r = candle_nn::ops::sigmoid(&(part(&x, 0)? + part(&g, 0)?)?)?;
            let z = candle_nn::ops::sigmoid(&(part(&x, 1)? + part(&g, 1)?)?)?;
            let n = (part(&x, 2)? + (&r * part(&g, 2)?)?)?.tanh()?;
            state = ((&z * &state)? + ((1.0 - &z)? * n)?)?;
        }
        return Ok(state);
    }
    let op = GruSeq {
        saved: std::sync::Mutex::new(None),
    };
    xi.contiguous()?
        .apply_op3(&w_hh.contiguous()?, &b_hh.contiguous()?, op)
}

/// Geometry of a 2-D convolution: input `[B, C, H, W]`, kernel `[O, C, K, K]`, stride, zero
/// padding.
#[derive(Clone, Copy, Debug)]
struct ConvGeom {
    b: usize,
    c: usize,
    h: usize,
    w: usize,
    o: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

impl ConvGeom {
    fn out(&self) -> (usize, usize) {
        let f = |n: usize| (n + 2 * self.pad).saturating_sub(self.k) / self.stride.max(1) + 1;
        (f(self.h), f(self.w))
    }
    fn ckk(&self) -> usize {
        self.c * self.k * self.k
    }
    /// im2col of batch item `x_b [C, H, W]` into `[OH·OW, C·K·K]`.
    fn cols(&self, x: &[f32]) -> Vec<f32> {
        let (oh, ow) = self.out();
        let (k, ckk) = (self.k, self.ckk());
        let mut cols = vec![0f32; oh * ow * ckk];
        for oy in 0..oh {
            for ox in 0..ow {
                let row = &mut cols[(oy * ow + ox) * ckk..(oy * ow + ox + 1) * ckk];
                for ci in 0..self.c {
                    for ky in 0..k {
                        let iy = (oy * self.stride + ky).wrapping_sub(self.pad);
                        if iy >= self.h {
                            continue;
                        }
                        for kx in 0..k {
                            let ix = (ox * self.stride + kx).wrapping_sub(self.pad);
                            if ix < self.w {
                                row[(ci * k + ky) * k + kx] = x[(ci * self.h + iy) * self.w + ix];
                            }
                        }
                    }
                }
            }
        }
        cols
    }
    /// The adjoint of [`ConvGeom::cols`]: `[OH·OW, C·K·K]` added into `dx_b [C, H, W]`.
    fn uncols(&self, cols: &[f32], dx: &mut [f32]) {
        let (oh, ow) = self.out();
        let (k, ckk) = (self.k, self.ckk());
        for oy in 0..oh {
            for ox in 0..ow {
                let row = &cols[(oy * ow + ox) * ckk..(oy * ow + ox + 1) * ckk];
                for ci in 0..self.c {
                    for ky in 0..k {
                        let iy = (oy * self.stride + ky).wrapping_sub(self.pad);
                        if iy >= self.h {
                            continue;
                        }
                        for kx in 0..k {
                            let ix = (ox * self.stride + kx).wrapping_sub(self.pad);
                            if ix < self.w {
                                dx[(ci * self.h + iy) * self.w + ix] += row[(ci * k + ky) * k + kx];
                            }
                        }
                    }
                }
            }
        }
    }
}

struct Conv2dOp {
    stride: usize,
    pad: usize,
    /// Whether the input needs a gradient.
    dx: bool,
    /// A ReLU follows (its backward reads the output).
    relu: bool,
    /// The forward's im2col per batch item, for the backward.
    saved: std::sync::Mutex<Option<Vec<Vec<f32>>>>,
}

impl Conv2dOp {
    fn geom(&self, x: &[usize], w: &[usize], bias: &[usize]) -> Result<ConvGeom> {
        match (x, w, bias) {
            ([b, c, h, wd], [o, wc, k, k2], [bo]) if c == wc && k == k2 && o == bo && *k > 0 => {
                Ok(ConvGeom {
                    b: *b,
                    c: *c,
                    h: *h,
                    w: *wd,
                    o: *o,
                    k: *k,
                    stride: self.stride.max(1),
                    pad: self.pad,
                })
            }
            _ => candle_core::bail!("fused conv2d: input {x:?}, kernel {w:?}, bias {bias:?}"),
        }
    }
}

impl CustomOp3 for Conv2dOp {
    fn name(&self) -> &'static str {
        "hire-conv2d"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.geom(l1.shape().dims(), l2.shape().dims(), l3.shape().dims())?;
        let (x, w, bias) = (f32_slice(s1, l1)?, f32_slice(s2, l2)?, f32_slice(s3, l3)?);
        let (oh, ow) = g.out();
        let (p, ckk) = (oh * ow, g.ckk());
        let mut y = vec![0f32; g.b * g.o * p];
        let mut all_cols: Vec<Vec<f32>> = (0..g.b).map(|_| Vec::new()).collect();
        let work: Vec<_> = y
            .chunks_mut((g.o * p).max(1))
            .zip(all_cols.iter_mut())
            .collect();
        over_batches(work, |bi, (yb, cb)| {
            let cols = g.cols(&x[bi * g.c * g.h * g.w..(bi + 1) * g.c * g.h * g.w]);
            for (row, bv) in yb.chunks_exact_mut(p.max(1)).zip(bias) {
                row.fill(*bv);
            }
            sgemm(
                g.o,
                p,
                ckk,
                yb,
                p,
                true,
                Mat::rows(w, ckk),
                Mat::t(&cols, ckk),
                gemm::Parallelism::None,
            )?;
            if self.relu {
                yb.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            *cb = cols;
            Ok(())
        })?;
        if let Ok(mut slot) = self.saved.lock() {
            *slot = Some(all_cols);
        }
        Ok((CpuStorage::F32(y), Shape::from((g.b, g.o, oh, ow))))
    }
    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        bias: &Tensor,
        res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = self.geom(x.dims(), w.dims(), bias.dims())?;
        let mut saved = self.saved.lock().ok().and_then(|mut s| s.take());
        // Through the ReLU: the gradient where the output is positive.
        let dy = if self.relu {
            let masked = read(dy, |d| {
                read(res, |r| {
                    Ok(d.iter()
                        .zip(r)
                        .map(|(d, r)| if *r > 0.0 { *d } else { 0.0 })
                        .collect::<Vec<f32>>())
                })
            })?;
            cpu_tensor(masked, dy.shape().clone())?
        } else {
            dy.clone()
        };
        let (oh, ow) = g.out();
        let (p, ckk, chw) = (oh * ow, g.ckk(), g.c * g.h * g.w);
        let mut dx = vec![0f32; if self.dx { g.b * chw } else { 0 }];
        let mut dw = vec![0f32; g.o * ckk];
        let mut db = vec![0f32; g.o];
        read(x, |xs| {
            read(w, |ws| {
                read(&dy, |dys| {
                    for bi in 0..g.b {
                        let cols = match saved.as_mut().and_then(|c| c.get_mut(bi)) {
                            Some(c) if !c.is_empty() => std::mem::take(c),
                            _ => g.cols(&xs[bi * chw..(bi + 1) * chw]),
                        };
                        let dyb = &dys[bi * g.o * p..(bi + 1) * g.o * p];
                        for (acc, row) in db.iter_mut().zip(dyb.chunks_exact(p.max(1))) {
                            *acc += row.iter().sum::<f32>();
                        }
                        let par = gemm_par();
                        sgemm(
                            g.o,
                            ckk,
                            p,
                            &mut dw,
                            ckk,
                            true,
                            Mat::rows(dyb, p),
                            Mat::rows(&cols, ckk),
                            par,
                        )?;
                        if self.dx {
                            let mut dcols = vec![0f32; p * ckk];
                            sgemm(
                                p,
                                ckk,
                                g.o,
                                &mut dcols,
                                ckk,
                                false,
                                Mat::t(dyb, p),
                                Mat::rows(ws, ckk),
                                par,
                            )?;
                            g.uncols(&dcols, &mut dx[bi * chw..(bi + 1) * chw]);
                        }
                    }
                    Ok(())
                })
            })
        })?;
        let dx = if self.dx {
            Some(cpu_tensor(dx, x.shape().clone())?)
        } else {
            None
        };
        Ok((
            dx,
            Some(cpu_tensor(dw, w.shape().clone())?),
            Some(cpu_tensor(db, g.o)?),
        ))
    }
}

/// A 2-D convolution with bias, square kernel, equal stride and zero padding on both axes:
/// `x [B, C, H, W]`, `w [O, C, K, K]` (candle's and PyTorch's layout), `b [O]` →
/// `[B, O, OH, OW]`, as one graph node (im2col + matmul, with its own backward).
pub fn conv2d(x: &Tensor, w: &Tensor, b: &Tensor, stride: usize, padding: usize) -> Result<Tensor> {
    conv2d_act(x, w, b, stride, padding, false)
}

/// [`conv2d`] followed by a ReLU, as one graph node.
pub fn conv2d_relu(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    stride: usize,
    padding: usize,
) -> Result<Tensor> {
    conv2d_act(x, w, b, stride, padding, true)
}

fn conv2d_act(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    stride: usize,
    padding: usize,
    relu: bool,
) -> Result<Tensor> {
    if !(usable(x) && usable(w) && usable(b)) {
        let y = x.conv2d(w, padding, stride.max(1), 1, 1)?;
        let y = y.broadcast_add(&b.reshape((1, b.elem_count(), 1, 1))?)?;
        return if relu { y.relu() } else { Ok(y) };
    }
    let op = Conv2dOp {
        stride,
        pad: padding,
        dx: x.track_op(),
        relu,
        saved: std::sync::Mutex::new(None),
    };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
}
