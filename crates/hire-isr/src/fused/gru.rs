//! A GRU run over a sequence as one graph node, returning its final state; the backward runs
//! through time inside.

use super::gemm::{bias_rows, col_sums, sgemm_seq, Mat, Out};
use super::pointwise::sigmoid;
use super::storage::{apply3, cpu_tensor, read, read3, usable};
use super::storage::{Arg, Grads3, Kernel3, Saved};
use candle_core::{Result, Shape, Tensor};

struct GruSeq {
    /// The forward's states `h_0..h_T` and per step `r, z, n, (h W_hhᵀ + b_hh)_n`, for the
    /// backward.
    saved: Saved<GruSaved>,
}

struct GruSaved {
    hs: Vec<f32>,
    r: Vec<f32>,
    z: Vec<f32>,
    n: Vec<f32>,
    hn: Vec<f32>,
}

/// Run the recurrence over `xi [B, T, 3H]` (input projections with their bias).
fn run(xi: &[f32], whh: &[f32], bhh: &[f32], (b, t, h): (usize, usize, usize)) -> Result<GruSaved> {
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
        sgemm_seq(
            Out::add(&mut hh, 3 * h),
            Mat::rows(prev, b, h),
            Mat::t(whh, h, 3 * h),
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

fn gru_dims(x: &[usize], w: &[usize], bias: &[usize]) -> Result<(usize, usize, usize)> {
    match (x, w, bias) {
        ([b, t, h3], [wr, h], [bl]) if *h3 == 3 * h && wr == h3 && bl == h3 => Ok((*b, *t, *h)),
        _ => candle_core::bail!("fused GRU: xi {x:?}, w_hh {w:?}, b_hh {bias:?}"),
    }
}

impl Kernel3 for GruSeq {
    const NAME: &'static str = "hire-gru";
    fn fwd(&self, [xi, whh, bhh]: [Arg<'_>; 3]) -> Result<(Vec<f32>, Shape)> {
        let (b, t, h) = gru_dims(xi.dims(), whh.dims(), bhh.dims())?;
        let s = run(xi.data, whh.data, bhh.data, (b, t, h))?;
        let last = s.hs[t * b * h..].to_vec();
        self.saved.put(s);
        Ok((last, Shape::from((b, h))))
    }
    fn bwd(&self, [xi, whh, bhh]: [&Tensor; 3], _res: &Tensor, g: &Tensor) -> Result<Grads3> {
        let (b, t, h) = gru_dims(xi.dims(), whh.dims(), bhh.dims())?;
        let bh = b * h;
        let s = match self.saved.take() {
            Some(s) => s,
            None => read3([xi, whh, bhh], |x, w, bb| run(x, w, bb, (b, t, h)))?,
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
                let (dhh_t, dhh_r) = (Mat::t(&dhh, 3 * h, b), Mat::rows(&dhh, b, 3 * h));
                sgemm_seq(Out::add(&mut dw, h), dhh_t, Mat::rows(prev, b, h))?;
                sgemm_seq(Out::add(&mut dprev, h), dhh_r, Mat::rows(w, 3 * h, h))?;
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
        saved: Saved::empty(),
    };
    apply3(xi, w_hh, b_hh, op)
}
