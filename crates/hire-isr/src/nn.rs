//! Layers built from primitive candle ops, so that every one has a backward pass
//! (candle's fused `LayerNorm` and `softmax_last_dim` have none: docs/architecture.md#dependency-notes).
//!
//! Shapes: `B` batch, `N`/`M` tokens, `D` width. Weight names mirror the struct nesting
//! (`vb.pp(..)`), so checkpoint keys are stable.

use candle_core::{DType, Module, Result, Tensor, D};
use candle_nn::{VarBuilder, VarMap};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

/// A linear layer `y = x W + b` with `W: [in, out]` stored contiguous (parameter `w`) and
/// `b: [out]`; any leading dims. Storing `W` un-transposed makes candle's CPU matmul 2–4×
/// faster at ISR sizes than `candle_nn::Linear`'s `x Wᵀ`.
#[derive(Debug, Clone)]
pub struct Linear {
    w: Tensor,
    b: Tensor,
}

impl Linear {
    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.w.dims().get(1).copied().unwrap_or(0)
    }
}

impl Linear {
    /// The weight `[in, out]`.
    pub fn weight(&self) -> &Tensor {
        &self.w
    }
    /// The bias `[out]`.
    pub fn bias(&self) -> &Tensor {
        &self.b
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        crate::fused::linear(x, &self.w, &self.b)
    }
}

/// A [`Linear`] `in_dim → out_dim` with parameters `w` and `b` under `vb`.
pub fn linear(in_dim: usize, out_dim: usize, vb: VarBuilder) -> Result<Linear> {
    let a = 1.0 / (in_dim.max(1) as f64).sqrt();
    Ok(Linear {
        w: vb.get_with_hints(
            (in_dim, out_dim),
            "w",
            candle_nn::Init::Uniform { lo: -a, up: a },
        )?,
        b: vb.get_with_hints(out_dim, "b", candle_nn::Init::Const(0.0))?,
    })
}

/// Layer normalization over the last dim with a backward pass (one fused node,
/// [`crate::fused::layer_norm`]; candle's fused `LayerNorm` has none).
#[derive(Debug, Clone)]
pub struct LayerNorm {
    gamma: Tensor,
    beta: Tensor,
    eps: f64,
}

impl LayerNorm {
    /// `dim` features; parameters `gamma` (ones) and `beta` (zeros).
    pub fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(LayerNorm {
            gamma: vb.get_with_hints(dim, "gamma", candle_nn::Init::Const(1.0))?,
            beta: vb.get_with_hints(dim, "beta", candle_nn::Init::Const(0.0))?,
            eps: 1e-5,
        })
    }
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        crate::fused::layer_norm(x, &self.gamma, &self.beta, self.eps)
    }
}

/// Two-layer MLP `Linear → GELU → Linear`.
#[derive(Debug, Clone)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    /// `in → hidden → out`.
    pub fn new(in_dim: usize, hidden: usize, out_dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Mlp {
            fc1: linear(in_dim, hidden, vb.pp("fc1"))?,
            fc2: linear(hidden, out_dim, vb.pp("fc2"))?,
        })
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = crate::fused::linear_gelu(x, &self.fc1.w, &self.fc1.b)?;
        self.fc2.forward(&h)
    }
}

/// GELU, sigmoid approximation `x · σ(1.702 x)` (fused kernel with backward,
/// [`crate::fused::gelu`]).
pub fn gelu(x: &Tensor) -> Result<Tensor> {
    crate::fused::gelu(x)
}

/// Softmax over the last dim (fused kernel with backward, [`crate::fused::softmax`]; candle's
/// `softmax_last_dim` has no backward).
pub fn softmax(x: &Tensor) -> Result<Tensor> {
    crate::fused::softmax(x)
}

/// Split `[B, N, D]` into heads `[B, H, N, D/H]` (contiguous).
pub fn split_heads(x: &Tensor, heads: usize) -> Result<Tensor> {
    let (b, n, d) = x.dims3()?;
    x.reshape((b, n, heads, d / heads))?
        .transpose(1, 2)?
        .contiguous()
}

/// Split `[B, N, D]` into transposed heads `[B, H, D/H, N]` (contiguous): keys ready for
/// `q · kᵀ` without a strided matmul.
pub fn split_heads_t(x: &Tensor, heads: usize) -> Result<Tensor> {
    let (b, n, d) = x.dims3()?;
    x.reshape((b, n, heads, d / heads))?
        .permute((0, 2, 3, 1))?
        .contiguous()
}

/// Merge heads `[B, H, N, Dh]` back into `[B, N, H·Dh]`.
pub fn merge_heads(x: &Tensor) -> Result<Tensor> {
    let (b, h, n, dh) = x.dims4()?;
    x.transpose(1, 2)?.contiguous()?.reshape((b, n, h * dh))
}

/// A key-validity mask prepared once for several attention calls.
#[derive(Debug, Clone)]
pub struct KeyMask {
    /// `[B, M]`, 1 valid, 0 padding.
    pub keys: Tensor,
    /// `[B, 1, 1, M]`, 1 valid, 0 padding.
    pub mul: Tensor,
    /// `[B, 1, 1, M]`, 0 valid, −1e9 padding.
    pub bias: Tensor,
}

impl KeyMask {
    /// From a `[B, M]` mask (1 valid, 0 padding).
    pub fn new(mask: &Tensor) -> Result<Self> {
        let (b, m) = mask.dims2()?;
        let mul = mask.reshape((b, 1, 1, m))?;
        let bias = ((&mul - 1.0)? * 1e9)?;
        Ok(KeyMask {
            keys: mask.clone(),
            mul,
            bias,
        })
    }
}

/// Scaled dot-product attention over heads: `q [B,H,N,Dh]`, transposed keys `kt [B,H,Dh,M]`
/// (see [`split_heads_t`]), values `v [B,H,M,Dh]`, optional key mask. Returns
/// `(out [B,H,N,Dh], weights [B,H,N,M])`.
///
/// Masked keys get exactly zero weight: the softmax is taken with a −1e9 bias on them and the
/// weights are multiplied by the mask afterwards, so a query with no valid key attends to
/// nothing (zero output) instead of spreading uniformly over padding.
pub fn attention(
    q: &Tensor,
    kt: &Tensor,
    v: &Tensor,
    mask: Option<&KeyMask>,
) -> Result<(Tensor, Tensor)> {
    let dh = q.dim(D::Minus1)?;
    let scores = (q.matmul(kt)? * (1.0 / (dh as f64).sqrt()))?;
    let w = match mask {
        Some(m) => softmax(&scores.broadcast_add(&m.bias)?)?.broadcast_mul(&m.mul)?,
        None => softmax(&scores)?,
    };
    Ok((w.matmul(v)?, w))
}

/// Multi-head attention with input projections and an output projection.
#[derive(Debug, Clone)]
pub struct MultiHeadAttention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
}

impl MultiHeadAttention {
    /// Width `dim` (divisible by `heads`).
    pub fn new(dim: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(MultiHeadAttention {
            q: linear(dim, dim, vb.pp("q"))?,
            k: linear(dim, dim, vb.pp("k"))?,
            v: linear(dim, dim, vb.pp("v"))?,
            o: linear(dim, dim, vb.pp("o"))?,
            heads,
        })
    }

    /// Project keys/values once (`[B, M, D]` each, heads side by side), for reuse across
    /// calls.
    pub fn kv(&self, mem: &Tensor) -> Result<(Tensor, Tensor)> {
        Ok((self.k.forward(mem)?, self.v.forward(mem)?))
    }

    /// Attend from `x [B, N, D]` to precomputed keys/values (one fused attention node,
    /// [`crate::fused::attention`]).
    pub fn forward_kv(
        &self,
        x: &Tensor,
        kv: &(Tensor, Tensor),
        mask: Option<&KeyMask>,
    ) -> Result<Tensor> {
        let q = self.q.forward(x)?;
        let y = crate::fused::attention(&q, &kv.0, &kv.1, mask.map(|m| &m.keys), self.heads)?;
        self.o.forward(&y)
    }

    /// Attend from `x [B, N, D]` to `mem [B, M, D]`.
    pub fn forward(&self, x: &Tensor, mem: &Tensor, mask: Option<&KeyMask>) -> Result<Tensor> {
        let kv = self.kv(mem)?;
        self.forward_kv(x, &kv, mask)
    }
}

/// Multi-head self-attention with one fused `qkv` projection (`[D, 3D]`) and an output
/// projection: one matmul instead of three for queries, keys and values.
#[derive(Debug, Clone)]
pub struct SelfAttention {
    qkv: Linear,
    o: Linear,
    heads: usize,
}

impl SelfAttention {
    /// Width `dim` (divisible by `heads`).
    pub fn new(dim: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(SelfAttention {
            qkv: linear(dim, 3 * dim, vb.pp("qkv"))?,
            o: linear(dim, dim, vb.pp("o"))?,
            heads,
        })
    }

    /// Self-attention over `x [B, N, D]` with an optional key mask (one fused attention node
    /// over the `qkv` projection, [`crate::fused::self_attention`]).
    pub fn forward(&self, x: &Tensor, mask: Option<&KeyMask>) -> Result<Tensor> {
        let qkv = self.qkv.forward(x)?;
        let y = crate::fused::self_attention(&qkv, mask.map(|m| &m.keys), self.heads)?;
        self.o.forward(&y)
    }
}

/// A pre-LN transformer block: `x + Attn(LN x)`, then `x + FFN(LN x)`.
#[derive(Debug, Clone)]
pub struct Block {
    ln1: LayerNorm,
    attn: SelfAttention,
    ln2: LayerNorm,
    ffn: Mlp,
}

impl Block {
    /// Width `dim`, `heads` heads, FFN hidden `dim · ffn_mult`.
    pub fn new(dim: usize, heads: usize, ffn_mult: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Block {
            ln1: LayerNorm::new(dim, vb.pp("ln1"))?,
            attn: SelfAttention::new(dim, heads, vb.pp("attn"))?,
            ln2: LayerNorm::new(dim, vb.pp("ln2"))?,
            ffn: Mlp::new(dim, dim * ffn_mult, dim, vb.pp("ffn"))?,
        })
    }

    /// Self-attention over `x [B, N, D]` with a key mask.
    pub fn forward(&self, x: &Tensor, mask: Option<&KeyMask>) -> Result<Tensor> {
        let h = self.ln1.forward(x)?;
        let x = (x + self.attn.forward(&h, mask)?)?;
        &x + self.ffn.forward(&self.ln2.forward(&x)?)?
    }
}

/// Sinusoidal features of a scalar per element: `x [..]` → `[.., 2F]` = `sin(ω_j x), cos(ω_j x)`
/// with `ω_j = 2π / period_j`, periods log-spaced from `p_min` to `p_max` (same unit as `x`).
pub fn sinusoidal(x: &Tensor, freqs: usize, p_min: f64, p_max: f64) -> Result<Tensor> {
    let omegas: Vec<f32> = log_spaced_omegas(freqs, p_min, p_max);
    let w = Tensor::from_vec(omegas, freqs, x.device())?.to_dtype(x.dtype())?;
    let xa = x.unsqueeze(D::Minus1)?.broadcast_mul(&w)?;
    Tensor::cat(&[xa.sin()?, xa.cos()?], D::Minus1)
}

/// `2π / p` for `n` periods log-spaced from `p_min` to `p_max`.
pub fn log_spaced_omegas(n: usize, p_min: f64, p_max: f64) -> Vec<f32> {
    (0..n)
        .map(|j| {
            let u = if n > 1 {
                j as f64 / (n - 1) as f64
            } else {
                0.0
            };
            let p = p_min * (p_max / p_min).powf(u);
            (2.0 * std::f64::consts::PI / p) as f32
        })
        .collect()
}

/// Re-initialize every variable of `varmap` from `seed`, deterministically (candle's CPU RNG
/// cannot be seeded). Rules by name: `*.b`, `*.beta` → 0; `*.gamma` → 1; `*.w` (a
/// [`Linear`] `[in, out]`) → U(±1/√in); `*queries*` → N(0, 0.5²);
/// anything else (embeddings) → N(0, 0.02²). Each variable draws from its own stream seeded by
/// `(seed, name)`, so adding a layer does not change the others.
pub fn seeded_init(varmap: &VarMap, seed: u64) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| candle_core::Error::Msg("varmap lock poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ fnv1a(name.as_bytes()));
        let vals: Vec<f32> = if name.ends_with(".b") || name.ends_with("beta") {
            vec![0.0; n]
        } else if name.ends_with("gamma") {
            vec![1.0; n]
        } else if name.ends_with(".w") {
            let fan_in: usize = dims.first().copied().unwrap_or(1).max(1);
            let a = 1.0 / (fan_in as f32).sqrt();
            let u = Uniform::new_inclusive(-a, a)
                .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
            (0..n).map(|_| u.sample(&mut rng)).collect()
        } else {
            let std = if name.contains("queries") { 0.5 } else { 0.02 };
            let d = Normal::new(0.0f32, std).map_err(|e| candle_core::Error::Msg(e.to_string()))?;
            (0..n).map(|_| d.sample(&mut rng)).collect()
        };
        let t = Tensor::from_vec(vals, dims.as_slice(), var.device())?.to_dtype(var.dtype())?;
        var.set(&t)?;
    }
    Ok(())
}

/// FNV-1a hash (64 bit): stable across runs and platforms.
pub use hire_core::hash::fnv1a;

/// All trainable variables with their names, sorted by name.
pub use hire_core::train::named_vars;

/// Total number of scalar parameters in `varmap`.
pub fn num_params(varmap: &VarMap) -> usize {
    named_vars(varmap).iter().map(|(_, v)| v.elem_count()).sum()
}

/// A masked mean over tokens: `x [B, N, D]`, `mask [B, N]` → `[B, D]`.
pub fn masked_mean(x: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let m = mask.to_dtype(x.dtype())?.unsqueeze(D::Minus1)?;
    let s = x.broadcast_mul(&m)?.sum(1)?;
    let c = (m.sum(1)? + 1e-6)?;
    s.broadcast_div(&c)
}

/// f32 everywhere.
pub const DTYPE: DType = DType::F32;
