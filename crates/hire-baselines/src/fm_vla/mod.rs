//! `fm-vla`: force-based memory. A VAE pretrained to reconstruct force time series encodes
//! the wrench history into compact force-memory latents; these, plus a short state history,
//! enter the *action expert* as extra conditioning tokens (not the backbone prefix).
//!
//! Follows Li et al., "FM-VLA: force-based memory for vision-language-action models"
//! (arXiv 2607.18231). Simplified: the VLM is HIRE's small backbone (same sizes as the ISR);
//! the VAE is an MLP over fixed 5 s segments of the 25 Hz peak-pooled history (the paper's
//! memory bank of past interaction episodes becomes `memory_tokens` consecutive segments of
//! the causal 20 s window); the VAE is frozen after pretraining (its posterior means are the
//! memory). No Perceiver, no forecast, no executor.
//!
//! # How it works
//! 1. History: the 20 s causal window at 25 Hz (`peak-preserving`, the same resampling HIRE
//!    uses), normalized per force (N) / moment (N·m) scale, split into `S = memory_tokens`
//!    segments of `L = bins / S` bins; per bin `[w (6), valid (1)]`.
//! 2. VAE (pretraining, the first `vae_pretrain_share` of the budget's steps): segment
//!    `[7L]` → MLP → `(μ, log σ²) ∈ R^{2z}` → `z = μ + σ ε` → MLP → `[6L]`; loss = masked MSE
//!    of the valid bins + `kl_weight` · KL(q ‖ N(0, I)).
//! 3. Policy (the rest of the steps): memory tokens `Linear(μ_s) + e_s` `[B, S, D]`, state
//!    tokens `Linear(state_k) + e_k` `[B, K, D]` for the last `K = state_history` decision
//!    states (5 Hz: position and rotation relative to now, gripper, twist), a LayerNorm, then
//!    appended to the prefix *only in the action expert's cross-attention memory*.
//!
//! The state history of a training sample is its episode's previous reasoner samples; at run
//! time the reasoner keeps the states of its own previous decisions (reset per episode). Both
//! pad with the oldest state they have.

use crate::common::{
    base_isr_config, flow_loss, flow_noise, force_free_prefix, load_model, need_samples,
    normalize_wrench, optimizer_file, read_checkpoint, reasoner_part, save_checkpoint,
    split_params, table, train_config, validated, vars_with_prefix, BackboneParams, CheckpointMeta,
    FlowSampler, ModelStart, StepTrainer, BACKBONE_KEYS, CONFIG_FILE,
};
use crate::error::{Error, Result, TensorContext};
use crate::method::{BaselineMethod, LoadRequest, LoadedPolicy, TrainRequest};
use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{VarBuilder, VarMap};
use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_core::{
    HistoryTensors, Observation, Pose, Reasoner, ReasonerOutput, Resampler, Twist, WrenchLog,
};
use hire_isr::backbone::{Backbone, Prefix, PrefixInputs};
use hire_isr::expert::ActionExpert;
use hire_isr::model::{Batch, FlowNoise};
use hire_isr::nn::{linear, masked_mean, LayerNorm, Linear};
use hire_isr::residual::{decided, flow_target, ResidualFlow};
use hire_isr::{IsrConfig, IsrDataset, NormStats};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::path::Path;

/// Checkpoint format tag.
pub const FORMAT: &str = "hire-baselines/fm-vla/1";
/// Checkpoint sub-directory.
pub const DIR: &str = "fm-vla";
/// Values per state-history entry.
pub const STATE_DIM: usize = 13;
/// Position scale of the state history (m): relative positions are divided by it.
pub const STATE_POS_SCALE: f64 = 0.05;
/// Rotation scale of the state history (rad).
pub const STATE_ROT_SCALE: f64 = 0.5;

mod config;
mod data;
mod model;
mod reasoner;
mod train;

pub use config::*;
pub use data::*;
pub use model::*;
pub use reasoner::*;
pub use train::*;
