//! `forcevla`: the current wrench fused *after* the vision–language prefix by a
//! mixture-of-experts block whose output is added to the action expert (late fusion).
//!
//! Follows Yu et al., "ForceVLA: Enhancing VLA Models with a Force-aware MoE for Contact-rich
//! Manipulation" (FVLMoE). Simplified: the π0 PaliGemma VLM is HIRE's small backbone (same
//! sizes as the ISR); one fusion block (self-attention + MoE FFN) instead of the paper's
//! stack; the fused context is pooled (masked mean) and added to every action token's final
//! hidden state of the expert; the expert itself cross-attends to the force-free prefix.
//!
//! # How it works
//! 1. The backbone contextualizes vision, language and state tokens (no force tokens).
//! 2. The newest wrench sample (`decimate` over the last 40 ms), normalized per force/moment
//!    scale, becomes one token `Linear(6 → D)`.
//! 3. Fusion block over `[prefix; force token]`: `x + SelfAttn(LN x)`, then
//!    `x + MoE(LN x)` with `E` expert FFNs (default 4) and a softmax router; each token goes to
//!    its top-`k` experts (default 1). With `k = 1` the expert output is weighted by its router
//!    probability (Switch Transformer), with `k ≥ 2` by the probabilities renormalized over the
//!    chosen experts; a Switch load-balancing loss `α · E · Σ_e f_e P_e` keeps experts in use.
//! 4. Late fusion: `Linear(masked_mean(fused))` `[B, 1, D]` is added to the action expert's
//!    final hidden states ([`ActionExpert::velocity_te_late`]).
//!
//! Shapes: prefix `[B, P, D]`, force token `[B, 1, D]`, router probabilities `[B, P + 1, E]`.

use crate::common::{
    base_isr_config, flow_loss, flow_noise, force_free_prefix, load_model, need_samples,
    newest_wrench, optimizer_file, read_checkpoint, reasoner_part, save_checkpoint, split_params,
    table, train_config, validated, BackboneParams, CheckpointMeta, FlowSampler, ModelStart,
    StepTrainer, BACKBONE_KEYS, CONFIG_FILE,
};
use crate::error::{Error, Result, TensorContext};
use crate::method::{BaselineMethod, LoadRequest, LoadedPolicy, TrainRequest};
use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{VarBuilder, VarMap};
use hire_core::config::PartConfig;
use hire_core::{HistoryTensors, Observation, Reasoner, ReasonerOutput, WrenchLog};
use hire_isr::backbone::{Backbone, Prefix, PrefixInputs};
use hire_isr::expert::ActionExpert;
use hire_isr::model::{Batch, FlowNoise};
use hire_isr::nn::{linear, masked_mean, softmax, KeyMask, LayerNorm, Linear, Mlp, SelfAttention};
use hire_isr::residual::{decided, flow_target, ResidualFlow};
use hire_isr::{IsrConfig, NormStats};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Checkpoint format tag.
pub const FORMAT: &str = "hire-baselines/forcevla/1";
/// Checkpoint sub-directory.
pub const DIR: &str = "forcevla";
/// The backbone parameter ForceVLA does not use (no force tokens in the prefix).
pub const UNUSED_FORCE_TYPE: &str = "backbone.force_type";

mod model;
mod moe;
mod reasoner;

pub use model::*;
pub use moe::*;
pub use reasoner::*;
