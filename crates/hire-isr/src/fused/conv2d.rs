//! A 2-D convolution (optionally followed by ReLU) by im2col and matmul, as one graph node
//! with its backward.

use super::gemm::{gemm_par, over_batches, sgemm, sgemm_seq, Mat, Out};
use super::storage::{apply3, cpu_tensor, read, read3, usable};
use super::storage::{Arg, Grads3, Kernel3, Saved};
use candle_core::{Result, Shape, Tensor};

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
    /// `f(col, src)` for every tap that reads inside the image, in im2col order: `col` indexes
    /// the `[OH·OW, C·K·K]` im2col, `src` the batch item `[C, H, W]`.
    fn for_each_tap(&self, mut f: impl FnMut(usize, usize)) {
        let (oh, ow) = self.out();
        let (k, ckk) = (self.k, self.ckk());
        for oy in 0..oh {
            for ox in 0..ow {
                let row = (oy * ow + ox) * ckk;
                for ci in 0..self.c {
                    for ky in 0..k {
                        let iy = (oy * self.stride + ky).wrapping_sub(self.pad);
                        if iy >= self.h {
                            continue;
                        }
                        for kx in 0..k {
                            let ix = (ox * self.stride + kx).wrapping_sub(self.pad);
                            if ix < self.w {
                                f(
                                    row + (ci * k + ky) * k + kx,
                                    (ci * self.h + iy) * self.w + ix,
                                );
                            }
                        }
                    }
                }
            }
        }
    }
    /// im2col of batch item `x_b [C, H, W]` into `[OH·OW, C·K·K]`.
    fn cols(&self, x: &[f32]) -> Vec<f32> {
        let (oh, ow) = self.out();
        let mut cols = vec![0f32; oh * ow * self.ckk()];
        self.for_each_tap(|c, s| cols[c] = x[s]);
        cols
    }
    /// The adjoint of [`ConvGeom::cols`]: `[OH·OW, C·K·K]` added into `dx_b [C, H, W]`.
    fn uncols(&self, cols: &[f32], dx: &mut [f32]) {
        self.for_each_tap(|c, s| dx[s] += cols[c]);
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
    saved: Saved<Vec<Vec<f32>>>,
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

impl Kernel3 for Conv2dOp {
    const NAME: &'static str = "hire-conv2d";
    fn fwd(&self, [x, w, bias]: [Arg<'_>; 3]) -> Result<(Vec<f32>, Shape)> {
        let g = self.geom(x.dims(), w.dims(), bias.dims())?;
        let (x, w, bias) = (x.data, w.data, bias.data);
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
            sgemm_seq(
                Out::add(yb, p),
                Mat::rows(w, g.o, ckk),
                Mat::t(&cols, ckk, p),
            )?;
            if self.relu {
                yb.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            *cb = cols;
            Ok(())
        })?;
        self.saved.put(all_cols);
        Ok((y, Shape::from((g.b, g.o, oh, ow))))
    }
    fn bwd(&self, [x, w, bias]: [&Tensor; 3], res: &Tensor, dy: &Tensor) -> Result<Grads3> {
        let g = self.geom(x.dims(), w.dims(), bias.dims())?;
        let mut saved = self.saved.take();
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
        read3([x, w, &dy], |xs, ws, dys| {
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
                let dwo = Out::add(&mut dw, ckk);
                sgemm(dwo, Mat::rows(dyb, g.o, p), Mat::rows(&cols, p, ckk), par)?;
                if self.dx {
                    let mut dcols = vec![0f32; p * ckk];
                    let dco = Out::set(&mut dcols, ckk);
                    sgemm(dco, Mat::t(dyb, p, g.o), Mat::rows(ws, g.o, ckk), par)?;
                    g.uncols(&dcols, &mut dx[bi * chw..(bi + 1) * chw]);
                }
            }
            Ok(())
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
        saved: Saved::empty(),
    };
    apply3(x, w, b, op)
}
