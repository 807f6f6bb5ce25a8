//! Fused CPU kernels with their own backward passes. Each replaces several primitive candle
//! ops (and as many backward ops) by one graph node, which matters at ISR sizes where
//! elementwise traffic and graph bookkeeping, not FLOPs, dominate. Non-f32 or non-CPU inputs
//! fall back to the primitive-op versions, which compute the same function.
//!
//! One kernel a file:
//! - [`layer_norm_core`], [`layer_norm`] (`layer_norm.rs`): normalization over the last dim;
//! - [`gelu`], [`softmax`] (`pointwise.rs`): over the last dim;
//! - [`linear`], [`linear_gelu`] (`linear.rs`): `x W + b`, optionally followed by GELU;
//! - [`causal_taps`], [`causal_conv_gelu`] (`causal_conv.rs`): causal temporal convolution;
//! - [`attention`], [`self_attention`] (`attention.rs`): masked multi-head attention;
//! - [`gru_final_state`] (`gru.rs`): a GRU's last state, backward through time inside;
//! - [`conv2d`], [`conv2d_relu`] (`conv2d.rs`): 2-D convolution by im2col.
//!
//! The plumbing they share (contiguous f32 views, the three-input op adapter, saved forward
//! state) is in `storage.rs`; the matrix product and the row/batch threading in `gemm.rs`.
//!
//! ```
//! use candle_core::{Device, Tensor};
//! let x = Tensor::new(&[[1f32, -1.0, 0.5]], &Device::Cpu)?; // [1, 3]
//! let w = Tensor::ones((3, 2), candle_core::DType::F32, &Device::Cpu)?; // [in, out]
//! let b = Tensor::zeros(2, candle_core::DType::F32, &Device::Cpu)?;
//! let y = hire_isr::fused::linear(&x, &w, &b)?; // [1, 2]
//! assert_eq!(y.to_vec2::<f32>()?, vec![vec![0.5, 0.5]]);
//! # Ok::<(), candle_core::Error>(())
//! ```

mod attention;
mod causal_conv;
mod conv2d;
mod gemm;
mod gru;
mod layer_norm;
mod linear;
mod pointwise;
mod storage;

pub use attention::{attention, self_attention};
pub use causal_conv::{causal_conv_gelu, causal_taps};
pub use conv2d::{conv2d, conv2d_relu};
pub use gru::gru_final_state;
pub use layer_norm::{layer_norm, layer_norm_core};
pub use linear::{linear, linear_gelu};
pub use pointwise::{gelu, softmax};

/// The sigmoid-GELU slope: `gelu(x) = x · σ(A x)`.
pub const GELU_A: f32 = 1.702;
