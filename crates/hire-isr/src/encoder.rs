//! History encoders: pooled wrench history `[B, T]` → `K` force-event tokens `[B, K, d]`.
//!
//! # How the `force-perceiver` works (paper, ISR section)
//! 1. Normalize: forces ÷ `force_scale` (N), moments ÷ `moment_scale` (N·m) — dataset
//!    statistics stored with the checkpoint.
//! 2. Append a log-spaced sinusoidal encoding of elapsed time `t_rel ≤ 0` (s) relative to the
//!    decision: `time_freqs` periods from `time_period_min_s` to `time_period_max_s`, sin and
//!    cos → `6 + 2F` features per bin (22 by default). Invalid bins are zeroed.
//! 3. Causal temporal convolution (`conv_layers` × kernel `conv_kernel`, left padding only, GELU).
//! 4. `layers` masked cross-attention resampling layers from `K` learned queries:
//!    `Q̃ = Q + softmax(QW_Q (XW_K)ᵀ/√d_h + M) XW_V`, `Q ← Q̃ + FFN(LN(Q̃))`;
//!    padded bins get exactly zero attention weight.
//! 5. `Z = Q W_O` → `[B, K, out_dim]` force-event tokens.
//!
//! ```
//! use candle_core::{Device, Tensor};
//! use candle_nn::{VarBuilder, VarMap};
//! use hire_core::{HistoryEncoder, HistoryTensors};
//! use hire_isr::encoder::{ForcePerceiver, ForcePerceiverParams};
//! let vm = VarMap::new();
//! let vb = VarBuilder::from_varmap(&vm, candle_core::DType::F32, &Device::Cpu);
//! let enc = ForcePerceiver::new(&ForcePerceiverParams::default(), vb, 128).unwrap();
//! let h = HistoryTensors {
//!     wrench: Tensor::zeros((2, 500, 6), candle_core::DType::F32, &Device::Cpu).unwrap(),
//!     t_rel: Tensor::zeros((2, 500), candle_core::DType::F32, &Device::Cpu).unwrap(),
//!     mask: Tensor::ones((2, 500), candle_core::DType::F32, &Device::Cpu).unwrap(),
//! };
//! assert_eq!(enc.forward(&h, false).unwrap().dims(), &[2, 8, 128]); // [B, K, d_backbone]
//! ```

use crate::nn::{
    attention, linear, merge_heads, sinusoidal, split_heads, split_heads_t, KeyMask, LayerNorm,
    Linear, Mlp,
};
use candle_core::{Module, Result, Tensor, D};
use candle_nn::VarBuilder;
use hire_core::{HistoryEncoder, HistoryTensors};
use serde::{Deserialize, Serialize};

/// Separate force and moment scales: `w_norm = [f / force_scale, m / moment_scale]`.
#[derive(Debug, Clone)]
pub struct WrenchNorm {
    scale: Tensor,
}

impl WrenchNorm {
    /// Scales in N and N·m (positive).
    pub fn new(force_scale: f64, moment_scale: f64, device: &candle_core::Device) -> Result<Self> {
        let f = 1.0 / force_scale.max(1e-9) as f32;
        let m = 1.0 / moment_scale.max(1e-9) as f32;
        Ok(WrenchNorm {
            scale: Tensor::from_vec(vec![f, f, f, m, m, m], 6, device)?,
        })
    }

    /// `[.., 6]` raw (N, N·m) → normalized.
    pub fn forward(&self, w: &Tensor) -> Result<Tensor> {
        w.broadcast_mul(&self.scale)
    }
}

/// A causal 1-D convolution over time: `[B, T, C_in]` → `[B, T, C_out]`. Output at bin `i`
/// depends on bins `i − k + 1 ..= i` only (left zero padding, no right padding).
#[derive(Debug, Clone)]
pub struct CausalConv {
    proj: Linear,
    kernel: usize,
}

impl CausalConv {
    /// Kernel `kernel` (≥ 1), weights `proj.weight [C_out, C_in · k]`.
    pub fn new(c_in: usize, c_out: usize, kernel: usize, vb: VarBuilder) -> Result<Self> {
        let kernel = kernel.max(1);
        Ok(CausalConv {
            proj: linear(c_in * kernel, c_out, vb.pp("proj"))?,
            kernel,
        })
    }
}

impl CausalConv {
    /// `gelu(conv(x)) ⊙ mask` for `x [B, T, C_in]`, `mask [B, T]` (one fused graph node).
    pub fn forward_gelu_masked(&self, x: &Tensor, mask: &Tensor) -> Result<Tensor> {
        crate::fused::causal_conv_gelu(x, self.proj.weight(), self.proj.bias(), self.kernel, mask)
    }
}

impl Module for CausalConv {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.proj
            .forward(&crate::fused::causal_taps(x, self.kernel)?)
    }
}

/// Parameters of the `force-perceiver` encoder (defaults: docs/architecture.md#default-sizes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ForcePerceiverParams {
    /// `K`, learned queries = force-event tokens.
    pub num_queries: usize,
    /// `d`, Perceiver width.
    pub dim: usize,
    /// Attention heads.
    pub heads: usize,
    /// Cross-attention resampling layers `L`.
    pub layers: usize,
    /// FFN hidden = `dim · ffn_mult`.
    pub ffn_mult: usize,
    /// Causal conv layers.
    pub conv_layers: usize,
    /// Causal conv kernel (bins).
    pub conv_kernel: usize,
    /// Causal conv channels.
    pub conv_channels: usize,
    /// Time-encoding frequencies `F` (sin + cos each).
    pub time_freqs: usize,
    /// Shortest time-encoding period (s).
    pub time_period_min_s: f64,
    /// Longest time-encoding period (s).
    pub time_period_max_s: f64,
    /// Force normalization scale (N).
    pub force_scale: f64,
    /// Moment normalization scale (N·m).
    pub moment_scale: f64,
}

impl Default for ForcePerceiverParams {
    fn default() -> Self {
        ForcePerceiverParams {
            num_queries: 8,
            dim: 64,
            heads: 4,
            layers: 2,
            ffn_mult: 4,
            conv_layers: 2,
            conv_kernel: 5,
            conv_channels: 64,
            time_freqs: 8,
            time_period_min_s: 0.2,
            time_period_max_s: 40.0,
            force_scale: 10.0,
            moment_scale: 1.0,
        }
    }
}

impl ForcePerceiverParams {
    /// Check sizes; the message says how to fix it.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.num_queries == 0 || self.dim == 0 || self.heads == 0 || self.layers == 0 {
            return Err("num_queries, dim, heads and layers must be ≥ 1".into());
        }
        if !self.dim.is_multiple_of(self.heads) {
            return Err(format!(
                "dim = {} must be divisible by heads = {}",
                self.dim, self.heads
            ));
        }
        if self.conv_layers == 0 || self.conv_kernel == 0 || self.conv_channels == 0 {
            return Err("conv_layers, conv_kernel and conv_channels must be ≥ 1".into());
        }
        if !(self.time_period_min_s > 0.0 && self.time_period_max_s >= self.time_period_min_s) {
            return Err("need 0 < time_period_min_s ≤ time_period_max_s".into());
        }
        if !(self.force_scale > 0.0 && self.moment_scale > 0.0) {
            return Err("force_scale and moment_scale must be positive (N, N·m)".into());
        }
        Ok(())
    }
}

/// One masked cross-attention resampling layer of the Force Perceiver.
#[derive(Debug, Clone)]
struct ResampleLayer {
    wq: Linear,
    wk: Linear,
    wv: Linear,
    ln: LayerNorm,
    ffn: Mlp,
    heads: usize,
}

impl ResampleLayer {
    fn forward(&self, q: &Tensor, x: &Tensor, mask: &KeyMask) -> Result<(Tensor, Tensor)> {
        let qh = split_heads(&self.wq.forward(q)?, self.heads)?;
        let kh = split_heads_t(&self.wk.forward(x)?, self.heads)?;
        let vh = split_heads(&self.wv.forward(x)?, self.heads)?;
        let (y, w) = attention(&qh, &kh, &vh, Some(mask))?;
        let qt = (q + merge_heads(&y)?)?;
        let out = (&qt + self.ffn.forward(&self.ln.forward(&qt)?)?)?;
        Ok((out, w))
    }

    /// [`ResampleLayer::forward`] without the weights, the attention as one fused node.
    fn forward_fused(&self, q: &Tensor, x: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let y = crate::fused::attention(
            &self.wq.forward(q)?,
            &self.wk.forward(x)?,
            &self.wv.forward(x)?,
            Some(mask),
            self.heads,
        )?;
        let qt = (q + y)?;
        &qt + self.ffn.forward(&self.ln.forward(&qt)?)?
    }
}

/// HIRE's Force Perceiver (`force-perceiver`), see the module docs.
#[derive(Debug, Clone)]
pub struct ForcePerceiver {
    params: ForcePerceiverParams,
    norm: WrenchNorm,
    convs: Vec<CausalConv>,
    queries: Tensor,
    layers: Vec<ResampleLayer>,
    w_o: Linear,
    out_dim: usize,
}

impl ForcePerceiver {
    /// Build with weights under `vb`, tokens of width `out_dim`.
    pub fn new(p: &ForcePerceiverParams, vb: VarBuilder, out_dim: usize) -> Result<Self> {
        p.validate().map_err(candle_core::Error::Msg)?;
        let feat = 6 + 2 * p.time_freqs;
        let mut convs = Vec::new();
        for i in 0..p.conv_layers {
            let c_in = if i == 0 { feat } else { p.conv_channels };
            convs.push(CausalConv::new(
                c_in,
                p.conv_channels,
                p.conv_kernel,
                vb.pp(format!("conv{i}")),
            )?);
        }
        let mut layers = Vec::new();
        for l in 0..p.layers {
            let v = vb.pp(format!("layer{l}"));
            layers.push(ResampleLayer {
                wq: linear(p.dim, p.dim, v.pp("wq"))?,
                wk: linear(p.conv_channels, p.dim, v.pp("wk"))?,
                wv: linear(p.conv_channels, p.dim, v.pp("wv"))?,
                ln: LayerNorm::new(p.dim, v.pp("ln"))?,
                ffn: Mlp::new(p.dim, p.dim * p.ffn_mult, p.dim, v.pp("ffn"))?,
                heads: p.heads,
            });
        }
        Ok(ForcePerceiver {
            norm: WrenchNorm::new(p.force_scale, p.moment_scale, vb.device())?,
            convs,
            queries: vb.get_with_hints(
                (p.num_queries, p.dim),
                "queries",
                candle_nn::Init::Randn {
                    mean: 0.0,
                    stdev: 0.5,
                },
            )?,
            layers,
            w_o: linear(p.dim, out_dim, vb.pp("w_o"))?,
            out_dim,
            params: p.clone(),
        })
    }

    /// The per-bin features after the causal conv, `[B, T, conv_channels]` (invalid bins zero).
    pub fn features(&self, h: &HistoryTensors) -> Result<Tensor> {
        let p = &self.params;
        let m = h.mask.unsqueeze(D::Minus1)?;
        let w = self.norm.forward(&h.wrench)?;
        let te = sinusoidal(
            &h.t_rel,
            p.time_freqs,
            p.time_period_min_s,
            p.time_period_max_s,
        )?;
        let mut x = Tensor::cat(&[w, te], D::Minus1)?.broadcast_mul(&m)?;
        for c in &self.convs {
            x = c.forward_gelu_masked(&x, &h.mask)?;
        }
        Ok(x)
    }

    /// The learned queries, one copy per batch row: `[B, K, dim]`.
    fn batch_queries(&self, b: usize) -> Result<Tensor> {
        let (k, d) = self.queries.dims2()?;
        self.queries
            .unsqueeze(0)?
            .broadcast_as((b, k, d))?
            .contiguous()
    }

    /// Tokens `[B, K, out_dim]` (the attention as one fused node per layer; the same values
    /// as [`ForcePerceiver::forward_with_attention`]'s).
    pub fn tokens(&self, h: &HistoryTensors) -> Result<Tensor> {
        let x = self.features(h)?;
        let mut q = self.batch_queries(x.dim(0)?)?;
        for l in &self.layers {
            q = l.forward_fused(&q, &x, &h.mask)?;
        }
        self.w_o.forward(&q)
    }

    /// Tokens `[B, K, out_dim]` and each layer's attention weights `[B, H, K, T]`.
    pub fn forward_with_attention(&self, h: &HistoryTensors) -> Result<(Tensor, Vec<Tensor>)> {
        let x = self.features(h)?;
        let mut q = self.batch_queries(x.dim(0)?)?;
        let mut ws = Vec::new();
        let mask = KeyMask::new(&h.mask)?;
        for l in &self.layers {
            let (nq, w) = l.forward(&q, &x, &mask)?;
            q = nq;
            ws.push(w);
        }
        Ok((self.w_o.forward(&q)?, ws))
    }
}

impl HistoryEncoder for ForcePerceiver {
    fn num_tokens(&self) -> usize {
        self.params.num_queries
    }
    fn token_dim(&self) -> usize {
        self.out_dim
    }
    fn forward(&self, h: &HistoryTensors, _train: bool) -> Result<Tensor> {
        self.tokens(h)
    }
}

/// Parameters of the `current-wrench` encoder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CurrentWrenchParams {
    /// MLP hidden width.
    pub hidden: usize,
    /// Force normalization scale (N).
    pub force_scale: f64,
    /// Moment normalization scale (N·m).
    pub moment_scale: f64,
}

impl Default for CurrentWrenchParams {
    fn default() -> Self {
        CurrentWrenchParams {
            hidden: 64,
            force_scale: 10.0,
            moment_scale: 1.0,
        }
    }
}

/// One token from the newest bin of the history (`current-wrench`, the Fig. 3 baseline): the
/// normalized wrench of the last bin (zero if invalid) through a 2-layer MLP.
#[derive(Debug, Clone)]
pub struct CurrentWrench {
    norm: WrenchNorm,
    mlp: Mlp,
    out_dim: usize,
}

impl CurrentWrench {
    /// Build with weights under `vb`.
    pub fn new(p: &CurrentWrenchParams, vb: VarBuilder, out_dim: usize) -> Result<Self> {
        Ok(CurrentWrench {
            norm: WrenchNorm::new(p.force_scale, p.moment_scale, vb.device())?,
            mlp: Mlp::new(6, p.hidden.max(1), out_dim, vb.pp("mlp"))?,
            out_dim,
        })
    }
}

impl HistoryEncoder for CurrentWrench {
    fn num_tokens(&self) -> usize {
        1
    }
    fn token_dim(&self) -> usize {
        self.out_dim
    }
    fn forward(&self, h: &HistoryTensors, _train: bool) -> Result<Tensor> {
        let t = h.wrench.dim(1)?;
        let w = h.wrench.narrow(1, t - 1, 1)?; // [B, 1, 6]
        let m = h.mask.narrow(1, t - 1, 1)?.unsqueeze(D::Minus1)?;
        let x = self.norm.forward(&w)?.broadcast_mul(&m)?;
        self.mlp.forward(&x)
    }
}

/// Parameters of `none`: the normalization scales are accepted (the model passes them to
/// every encoder) and ignored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoHistoryParams {
    /// Ignored.
    pub force_scale: Option<f64>,
    /// Ignored.
    pub moment_scale: Option<f64>,
}

/// No force tokens (`none`, the vision-only ablation): `[B, 0, d]`.
#[derive(Debug, Clone)]
pub struct NoHistory {
    out_dim: usize,
}

impl NoHistory {
    /// An encoder that produces no tokens of width `out_dim`.
    pub fn new(out_dim: usize) -> Self {
        NoHistory { out_dim }
    }
}

impl HistoryEncoder for NoHistory {
    fn num_tokens(&self) -> usize {
        0
    }
    fn token_dim(&self) -> usize {
        self.out_dim
    }
    fn forward(&self, h: &HistoryTensors, _train: bool) -> Result<Tensor> {
        Tensor::zeros(
            (h.batch(), 0, self.out_dim),
            h.wrench.dtype(),
            h.wrench.device(),
        )
    }
}

fn tensor_err(part: &hire_core::config::PartConfig, e: candle_core::Error) -> hire_core::Error {
    part.error(format!("cannot build the encoder: {e}"))
}

/// The wrench scales an encoder normalizes with: its own `force_scale` / `moment_scale` where
/// the config sets them, else the dataset's (from the build context).
pub fn resolved_scales(
    part: &hire_core::config::PartConfig,
    ctx: &hire_core::registry::EncoderCtx<'_>,
    force_scale: f64,
    moment_scale: f64,
) -> (f64, f64) {
    let pick = |key: &str, own: f64, data: f64| {
        if part.params.contains_key(key) {
            own
        } else {
            data
        }
    };
    (
        pick("force_scale", force_scale, ctx.scales.force_n),
        pick("moment_scale", moment_scale, ctx.scales.moment_nm),
    )
}

hire_core::register_history_encoder!(
    "force-perceiver",
    "HIRE: normalize, time-encode, causal conv, K masked cross-attention queries, W_O",
    |part, ctx| {
        let mut p: ForcePerceiverParams = part.params()?;
        (p.force_scale, p.moment_scale) = resolved_scales(part, ctx, p.force_scale, p.moment_scale);
        p.validate().map_err(|m| part.error(m))?;
        Ok(Box::new(
            ForcePerceiver::new(&p, ctx.vb.clone(), ctx.out_dim)
                .map_err(|e| tensor_err(part, e))?,
        ))
    }
);
hire_core::register_history_encoder!(
    "current-wrench",
    "one token from the newest wrench bin (2-layer MLP)",
    |part, ctx| {
        let mut p: CurrentWrenchParams = part.params()?;
        (p.force_scale, p.moment_scale) = resolved_scales(part, ctx, p.force_scale, p.moment_scale);
        Ok(Box::new(
            CurrentWrench::new(&p, ctx.vb.clone(), ctx.out_dim).map_err(|e| tensor_err(part, e))?,
        ))
    }
);
hire_core::register_history_encoder!(
    "none",
    "no force tokens (vision-only ablation)",
    |part, ctx| {
        let _: NoHistoryParams = part.params()?;
        Ok(Box::new(NoHistory::new(ctx.out_dim)))
    }
);
