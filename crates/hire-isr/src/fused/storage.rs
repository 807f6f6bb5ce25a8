//! What every fused kernel needs around its loops: contiguous f32 views of CPU storage, the
//! adapter that turns a slice-level three-input kernel into a candle [`CustomOp3`], and the
//! slot in which a forward leaves its intermediates for the backward.

use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Result, Shape, Tensor};
use std::sync::Mutex;

/// The contiguous f32 data of `s` under `l`.
pub(super) fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    let x: &[f32] = s.as_slice()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&x[a..b]),
        None => candle_core::bail!("fused op: input must be contiguous"),
    }
}

/// The width of the last dim (1 for a scalar, never 0).
pub(super) fn last_dim(l: &Layout) -> usize {
    l.shape().dims().last().copied().unwrap_or(1).max(1)
}

/// Whether a fused kernel can take `x` (f32 on the CPU); otherwise the primitive-op fallback.
pub(super) fn usable(x: &Tensor) -> bool {
    x.dtype() == candle_core::DType::F32 && x.device().is_cpu()
}

/// Run `f` on the f32 data of `t` (made contiguous first).
pub(super) fn read<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = t.contiguous()?;
    let (s, l) = t.storage_and_layout();
    match &*s {
        candle_core::Storage::Cpu(c) => f(f32_slice(c, l)?),
        _ => candle_core::bail!("fused op: CPU tensors only"),
    }
}

/// [`read`] on three tensors at once.
pub(super) fn read3<R>(
    [a, b, c]: [&Tensor; 3],
    f: impl FnOnce(&[f32], &[f32], &[f32]) -> Result<R>,
) -> Result<R> {
    read(a, |a| read(b, |b| read(c, |c| f(a, b, c))))
}

/// A new CPU tensor from `v`.
pub(super) fn cpu_tensor(v: Vec<f32>, shape: impl Into<Shape>) -> Result<Tensor> {
    Tensor::from_vec(v, shape.into(), &candle_core::Device::Cpu)
}

/// The gradient `v` shaped like `like`, or `None` when `like` needs none.
pub(super) fn grad_for(v: Vec<f32>, like: &Tensor) -> Result<Option<Tensor>> {
    if like.track_op() {
        Ok(Some(cpu_tensor(v, like.shape().clone())?))
    } else {
        Ok(None)
    }
}

/// A 0/1 mask as a flat vector (`None` stays `None`).
pub(super) fn mask_values(mask: Option<&Tensor>) -> Result<Option<Vec<f32>>> {
    mask.map(|m| m.flatten_all()?.to_vec1::<f32>()).transpose()
}

/// What a forward leaves for its backward. Taken (not cloned) by the backward; a backward run
/// twice finds it empty and recomputes.
pub(super) struct Saved<T>(Mutex<Option<T>>);

impl<T> Saved<T> {
    pub(super) fn empty() -> Self {
        Saved(Mutex::new(None))
    }
    pub(super) fn put(&self, v: T) {
        if let Ok(mut s) = self.0.lock() {
            *s = Some(v);
        }
    }
    pub(super) fn take(&self) -> Option<T> {
        self.0.lock().ok().and_then(|mut s| s.take())
    }
}

/// One input of a [`Kernel3`]: its contiguous f32 data and its layout.
#[derive(Clone, Copy)]
pub(super) struct Arg<'a> {
    pub data: &'a [f32],
    pub layout: &'a Layout,
}

impl<'a> Arg<'a> {
    fn new(s: &'a CpuStorage, layout: &'a Layout) -> Result<Self> {
        Ok(Arg {
            data: f32_slice(s, layout)?,
            layout,
        })
    }
    pub(super) fn dims(&self) -> &'a [usize] {
        self.layout.shape().dims()
    }
}

/// A one-input fused kernel at slice level; [`apply1`] runs it as a candle [`CustomOp1`].
pub(super) trait Kernel1: Send + Sync + Sized + 'static {
    /// The op's name in candle's graph.
    const NAME: &'static str;
    /// The output values and shape.
    fn fwd(&self, x: Arg<'_>) -> Result<(Vec<f32>, Shape)>;
    /// The input gradient from the output `res` and its gradient `g`; by default none (a
    /// kernel that only runs inside another's backward, through [`apply1_no_bwd`]).
    fn bwd(&self, x: &Tensor, res: &Tensor, g: &Tensor) -> Result<Option<Tensor>> {
        let _ = (x, res, g);
        Err(candle_core::Error::BackwardNotSupported { op: Self::NAME })
    }
}

struct Op1<K>(K);

impl<K: Kernel1> CustomOp1 for Op1<K> {
    fn name(&self) -> &'static str {
        K::NAME
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (y, shape) = self.0.fwd(Arg::new(s, l)?)?;
        Ok((CpuStorage::F32(y), shape))
    }
    fn bwd(&self, x: &Tensor, res: &Tensor, g: &Tensor) -> Result<Option<Tensor>> {
        self.0.bwd(x, res, g)
    }
}

/// `kernel(x)` as one graph node (`x` made contiguous first).
pub(super) fn apply1<K: Kernel1>(x: &Tensor, kernel: K) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Op1(kernel))
}

/// `kernel(x)` outside the graph (no backward recorded), for use inside a backward.
pub(super) fn apply1_no_bwd<K: Kernel1>(x: &Tensor, kernel: K) -> Result<Tensor> {
    x.contiguous()?.apply_op1_no_bwd(&Op1(kernel))
}

/// The gradients of the three inputs of a [`Kernel3`].
pub(super) type Grads3 = (Option<Tensor>, Option<Tensor>, Option<Tensor>);

/// A three-input fused kernel at slice level; [`apply3`] runs it as a candle [`CustomOp3`].
pub(super) trait Kernel3: Send + Sync + 'static {
    /// The op's name in candle's graph.
    const NAME: &'static str;
    /// The output values and shape.
    fn fwd(&self, args: [Arg<'_>; 3]) -> Result<(Vec<f32>, Shape)>;
    /// The input gradients from the output `res` and its gradient `g`.
    fn bwd(&self, args: [&Tensor; 3], res: &Tensor, g: &Tensor) -> Result<Grads3>;
}

struct Op3<K>(K);

impl<K: Kernel3> CustomOp3 for Op3<K> {
    fn name(&self) -> &'static str {
        K::NAME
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
        let args = [Arg::new(s1, l1)?, Arg::new(s2, l2)?, Arg::new(s3, l3)?];
        let (y, shape) = self.0.fwd(args)?;
        Ok((CpuStorage::F32(y), shape))
    }
    fn bwd(&self, a: &Tensor, b: &Tensor, c: &Tensor, res: &Tensor, g: &Tensor) -> Result<Grads3> {
        self.0.bwd([a, b, c], res, g)
    }
}

/// `kernel(a, b, c)` as one graph node (the inputs made contiguous first).
pub(super) fn apply3<K: Kernel3>(a: &Tensor, b: &Tensor, c: &Tensor, kernel: K) -> Result<Tensor> {
    a.contiguous()?
        .apply_op3(&b.contiguous()?, &c.contiguous()?, Op3(kernel))
}
