//! Masked multi-head attention as one graph node: the heads are read in place from
//! `[B, N, H·Dh]` (no split/merge copies), the weights of the forward are kept for the
//! backward, and the batch is split over the matmul threads. Two entry points share the
//! kernel: [`attention`] (separate `q`, `k`, `v`) and [`self_attention`] (one fused `qkv`).

use super::gemm::{over_batches, sgemm_seq, Mat, Out};
use super::pointwise::softmax;
use super::storage::{apply1, apply3, cpu_tensor, grad_for, mask_values, read, read3, usable};
use super::storage::{Arg, Grads3, Kernel1, Kernel3, Saved};
use candle_core::{Result, Shape, Tensor, D};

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
    /// Head `hi` of batch item `bi`: `[rows, dh]`, or its transpose `[dh, rows]`.
    fn head<'a>(
        &self,
        data: &'a [f32],
        (bi, hi): (usize, usize),
        g: &Geom,
        rows: usize,
        t: bool,
    ) -> Mat<'a> {
        let start = bi * self.bs + self.off + hi * g.dh;
        let data = &data[start.min(data.len())..];
        if t {
            Mat::strided(data, (g.dh, rows), 1, self.rs)
        } else {
            Mat::strided(data, (rows, g.dh), self.rs, 1)
        }
    }
}

/// The three operands of one call, checked against its [`Geom`].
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

impl<'a> AttnInputs<'a> {
    fn new(
        what: &str,
        g: Geom,
        [q, k, v]: [&'a [f32]; 3],
        [oq, ok, ov]: [Operand; 3],
        mask: Option<&'a [f32]>,
    ) -> Result<Self> {
        for (len, rows, o) in [(q.len(), g.n, oq), (k.len(), g.m, ok), (v.len(), g.m, ov)] {
            let need = (g.b.max(1) - 1) * o.bs + (rows.max(1) - 1) * o.rs + o.off + g.h * g.dh;
            if g.b > 0 && rows > 0 && len < need {
                candle_core::bail!("{what}: operand of {len} values, needs {need}");
            }
        }
        if let Some(mk) = mask {
            if mk.len() != g.b * g.m {
                candle_core::bail!(
                    "{what}: {} mask values for [{}, {}] keys",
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
            ok,
            ov,
            mask,
            g,
        })
    }
    /// Queries of head `bh = (batch, head)`: `[N, Dh]`.
    fn q(&self, bh: (usize, usize)) -> Mat<'a> {
        self.oq.head(self.q, bh, &self.g, self.g.n, false)
    }
    /// Keys `[M, Dh]`, or transposed `[Dh, M]`.
    fn k(&self, bh: (usize, usize), t: bool) -> Mat<'a> {
        self.ok.head(self.k, bh, &self.g, self.g.m, t)
    }
    /// Values `[M, Dh]`, or transposed `[Dh, M]`.
    fn v(&self, bh: (usize, usize), t: bool) -> Mat<'a> {
        self.ov.head(self.v, bh, &self.g, self.g.m, t)
    }
    /// The mask of batch item `bi` (`[M]`).
    fn mask_of(&self, bi: usize) -> Option<&'a [f32]> {
        let m = self.g.m;
        self.mask.map(|mk| &mk[bi * m..(bi + 1) * m])
    }

    /// Forward: `y [B, N, H·Dh]` and the weights `[B, H, N, M]` (masked keys exactly 0).
    fn fwd(&self) -> Result<(Vec<f32>, Vec<f32>)> {
        let Geom { b, n, m, h, dh } = self.g;
        let d = h * dh;
        let scale = 1.0 / (dh as f32).sqrt();
        let mut y = vec![0f32; b * n * d];
        let mut w = vec![0f32; b * h * n * m];
        let work: Vec<(&mut [f32], &mut [f32])> = y
            .chunks_mut((n * d).max(1))
            .zip(w.chunks_mut((h * n * m).max(1)))
            .collect();
        over_batches(work, |bi, (yb, wb)| {
            let mb = self.mask_of(bi);
            for hi in 0..h {
                let s = &mut wb[hi * n * m..(hi + 1) * n * m];
                sgemm_seq(Out::set(s, m), self.q((bi, hi)), self.k((bi, hi), true))?;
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
                let yh = Out::set(&mut yb[hi * dh..], d);
                sgemm_seq(yh, Mat::rows(s, n, m), self.v((bi, hi), false))?;
            }
            Ok(())
        })?;
        Ok((y, w))
    }

    /// Backward: `(dq [B, N, D], dk [B, M, D], dv [B, M, D])` from `dy [B, N, D]` and the
    /// forward's weights `w` (recomputed when `None`). The softmax Jacobian uses the masked
    /// weights: with a 0/1 mask they equal the softmax on valid keys and are exactly 0 on
    /// masked ones, as the softmax itself is there.
    fn bwd(&self, w: Option<Vec<f32>>, dy: &[f32]) -> Result<[Vec<f32>; 3]> {
        let w = match w {
            Some(w) => w,
            None => self.fwd()?.1,
        };
        let Geom { b, n, m, h, dh } = self.g;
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
                let dyh = dyo.head(dy, (bi, hi), &self.g, n, false);
                // dv = wᵀ dy
                sgemm_seq(Out::set(&mut dvb[hi * dh..], d), Mat::t(wb, m, n), dyh)?;
                // dw = dy vᵀ
                sgemm_seq(Out::set(&mut ds, m), dyh, self.v((bi, hi), true))?;
                let mb = self.mask_of(bi);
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
                let (dqh, dkh) = (
                    Out::set(&mut dqb[hi * dh..], d),
                    Out::set(&mut dkb[hi * dh..], d),
                );
                sgemm_seq(dqh, Mat::rows(&ds, n, m), self.k((bi, hi), false))?;
                sgemm_seq(dkh, Mat::t(&ds, m, n), self.q((bi, hi)))?;
            }
            Ok(())
        })?;
        Ok([dq, dk, dv])
    }
}

/// Cross-attention over separate `q [B, N, D]`, `k, v [B, M, D]`.
struct CrossAttn {
    heads: usize,
    mask: Option<Vec<f32>>,
    saved: Saved<Vec<f32>>,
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
    fn inputs<'a>(&'a self, g: Geom, qkv: [&'a [f32]; 3]) -> Result<AttnInputs<'a>> {
        let d = g.h * g.dh;
        let o = |rows: usize| Operand {
            bs: rows * d,
            rs: d,
            off: 0,
        };
        let ops = [o(g.n), o(g.m), o(g.m)];
        AttnInputs::new("fused attention", g, qkv, ops, self.mask.as_deref())
    }
}

impl Kernel3 for CrossAttn {
    const NAME: &'static str = "hire-attention";
    fn fwd(&self, [q, k, v]: [Arg<'_>; 3]) -> Result<(Vec<f32>, Shape)> {
        let g = self.geom(q.dims(), k.dims(), v.dims())?;
        let (y, w) = self.inputs(g, [q.data, k.data, v.data])?.fwd()?;
        self.saved.put(w);
        Ok((y, q.layout.shape().clone()))
    }
    fn bwd(&self, [q, k, v]: [&Tensor; 3], _res: &Tensor, dy: &Tensor) -> Result<Grads3> {
        let g = self.geom(q.dims(), k.dims(), v.dims())?;
        let saved = self.saved.take();
        let [dq, dk, dv] = read3([q, k, v], |qs, ks, vs| {
            let a = self.inputs(g, [qs, ks, vs])?;
            read(dy, |dys| a.bwd(saved, dys))
        })?;
        Ok((grad_for(dq, q)?, grad_for(dk, k)?, grad_for(dv, v)?))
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
        mask: mask_values(mask)?,
        saved: Saved::empty(),
    };
    apply3(q, k, v, op)
}

/// Self-attention from one fused projection `qkv [B, N, 3D]`.
struct QkvAttn {
    heads: usize,
    mask: Option<Vec<f32>>,
    saved: Saved<Vec<f32>>,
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
        let ops = [o(0), o(d), o(2 * d)];
        let mask = self.mask.as_deref();
        AttnInputs::new("fused self-attention", g, [qkv; 3], ops, mask)
    }
}

impl Kernel1 for QkvAttn {
    const NAME: &'static str = "hire-self-attention";
    fn fwd(&self, qkv: Arg<'_>) -> Result<(Vec<f32>, Shape)> {
        let g = self.geom(qkv.dims())?;
        let (y, w) = self.inputs(g, qkv.data)?.fwd()?;
        self.saved.put(w);
        Ok((y, Shape::from((g.b, g.n, g.h * g.dh))))
    }
    fn bwd(&self, qkv: &Tensor, _res: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        let g = self.geom(qkv.dims())?;
        let d = g.h * g.dh;
        let saved = self.saved.take();
        let [dq, dk, dv] = read(qkv, |x| {
            let a = self.inputs(g, x)?;
            read(dy, |dys| a.bwd(saved, dys))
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
        mask: mask_values(mask)?,
        saved: Saved::empty(),
    };
    apply1(qkv, op)
}
