//! The matrix product the matmul-based kernels share, called on the `gemm` crate (candle's
//! CPU matmul engine) directly, plus the row- and batch-parallel loops around it. A layer is
//! then one graph node instead of 3–6 (reshape, matmul, broadcast add, im2col, activation,
//! mask), a bias gradient is a row sum instead of a strided reduction, and no input gradient
//! is computed for an input that needs none (candle's matmul backward always computes both).

use candle_core::Result;
use gemm::Parallelism;

/// The matmul threading: candle's thread count (none at 1 thread).
pub(super) fn gemm_par() -> Parallelism {
    match candle_core::utils::get_num_threads() {
        0 | 1 => Parallelism::None,
        n => Parallelism::Rayon(n),
    }
}

/// A strided `rows × cols` f32 matrix view: element `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub(super) struct Mat<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> Mat<'a> {
    /// Row-major `[rows, cols]`.
    pub(super) fn rows(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Mat::strided(data, (rows, cols), cols, 1)
    }
    /// `[rows, cols]` read as the transpose of a row-major `[cols, rows]`.
    pub(super) fn t(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Mat::strided(data, (rows, cols), 1, rows)
    }
    /// `[rows, cols]` with row stride `rs` and column stride `cs`.
    pub(super) fn strided(
        data: &'a [f32],
        (rows, cols): (usize, usize),
        rs: usize,
        cs: usize,
    ) -> Self {
        Mat {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }
    fn in_bounds(&self) -> bool {
        let (r, c) = (self.rows, self.cols);
        r == 0 || c == 0 || self.data.len() > (r - 1) * self.rs + (c - 1) * self.cs
    }
}

/// Where a product goes: a row-major block with row stride `rs`, overwritten or added to.
pub(super) struct Out<'a> {
    data: &'a mut [f32],
    rs: usize,
    acc: bool,
}

impl<'a> Out<'a> {
    /// `dst = A · B`.
    pub(super) fn set(data: &'a mut [f32], rs: usize) -> Self {
        Out {
            data,
            rs,
            acc: false,
        }
    }
    /// `dst += A · B`.
    pub(super) fn add(data: &'a mut [f32], rs: usize) -> Self {
        Out {
            data,
            rs,
            acc: true,
        }
    }
}

/// `dst [m, n] (=|+=) A [m, k] · B [k, n]`.
pub(super) fn sgemm(dst: Out<'_>, a: Mat<'_>, b: Mat<'_>, par: Parallelism) -> Result<()> {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if m == 0 || n == 0 {
        return Ok(());
    }
    let Out { data: dst, rs, acc } = dst;
    let dst_ok = dst.len() >= (m - 1) * rs + n && rs >= n;
    if b.rows != k || !dst_ok || !a.in_bounds() || !b.in_bounds() {
        candle_core::bail!(
            "fused gemm: [{m}, {k}] · [{}, {n}] or buffers too small",
            b.rows
        );
    }
    if k == 0 {
        if !acc {
            for r in 0..m {
                dst[r * rs..r * rs + n].fill(0.0);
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
            rs as isize,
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

/// [`sgemm`] on the calling thread (the caller parallelizes over the batch).
pub(super) fn sgemm_seq(dst: Out<'_>, a: Mat<'_>, b: Mat<'_>) -> Result<()> {
    sgemm(dst, a, b, Parallelism::None)
}

/// `rows` copies of the bias `b [n]`, row-major.
pub(super) fn bias_rows(b: &[f32], rows: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows * b.len());
    for _ in 0..rows {
        out.extend_from_slice(b);
    }
    out
}

/// `x [rows, k] · w [k, n] + b [n]`, row-major `[rows, n]`.
pub(super) fn affine(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    (rows, k): (usize, usize),
) -> Result<Vec<f32>> {
    let n = b.len();
    let mut y = bias_rows(b, rows);
    sgemm(
        Out::add(&mut y, n),
        Mat::rows(x, rows, k),
        Mat::rows(w, k, n),
        gemm_par(),
    )?;
    Ok(y)
}

/// Column sums of a row-major `[rows, n]` matrix.
pub(super) fn col_sums(g: &[f32], n: usize) -> Vec<f32> {
    let mut out = vec![0f32; n];
    for row in g.chunks_exact(n.max(1)) {
        for (o, v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
    out
}

/// The threads for `rows` rows of `width` values: candle's count, one when the work is too
/// small to pay for them.
fn row_threads(rows: usize, width: usize) -> usize {
    let threads = candle_core::utils::get_num_threads().clamp(1, rows.max(1));
    if rows * width < (1 << 16) {
        1
    } else {
        threads
    }
}

/// Run `f(first_row, a_rows, b_rows)` over row blocks of `a` (`wa` wide) and `b` (`wb` wide, as
/// many rows), on up to `get_num_threads()` threads when the work is large enough to pay for them.
pub(super) fn par_rows2(
    a: &mut [f32],
    wa: usize,
    b: &mut [f32],
    wb: usize,
    f: impl Fn(usize, &mut [f32], &mut [f32]) + Sync,
) {
    let (wa, wb) = (wa.max(1), wb.max(1));
    let rows = a.len() / wa;
    let threads = row_threads(rows, wa + wb);
    if threads <= 1 {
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
pub(super) fn par_rows(a: &mut [f32], wa: usize, f: impl Fn(usize, &mut [f32]) + Sync) {
    let wa = wa.max(1);
    let rows = a.len() / wa;
    let threads = row_threads(rows, wa);
    if threads <= 1 {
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

/// `g ⊙ d` (same lengths), row-parallel over rows `n` wide.
pub(super) fn mul_rows(g: &[f32], d: &[f32], n: usize) -> Vec<f32> {
    let mut out = vec![0f32; g.len()];
    par_rows(&mut out, n, |r0, chunk| {
        let o = r0 * n.max(1);
        for (i, v) in chunk.iter_mut().enumerate() {
            *v = g[o + i] * d[o + i];
        }
    });
    out
}

/// Run `f(batch index, chunks...)` over the batch on up to `get_num_threads()` threads; each
/// item of `work` is one batch's mutable output chunks.
pub(super) fn over_batches<T: Send>(
    work: Vec<T>,
    f: impl Fn(usize, T) -> Result<()> + Sync,
) -> Result<()> {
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
                .unwrap_or_else(|_| candle_core::bail!("fused op: a batch thread panicked"))
        })
    })
}
