//! `rdp`: Reactive Diffusion Policy (Xue et al., "Reactive Diffusion Policy: Slow-Fast
//! Visual-Tactile Policy Learning for Contact-Rich Manipulation", RSS 2025), on the shared
//! data, backbone size and budget.
//!
//! # How it works
//! 1. **Asymmetric tokenizer** ([`net::Tokenizer`], the fast part, `executor_share` of the
//!    steps, trained first as an autoencoder): an encoder compresses each demonstrated action
//!    chunk (`H` = 10 relative actions, normalized) into a latent chunk (`L × D`); a GRU decoder
//!    reconstructs the actions at the fast rate (50 Hz, `T + 1` steps over the chunk's 1 s)
//!    from the latent and the wrench *measured at each step* (TCP frame, normalized), so the
//!    latent carries what the force does not explain.
//! 2. **Slow latent policy** ([`net::LatentPolicy`], the rest of the steps): the ISR-sized
//!    vision–language–state backbone (no force tokens) and a flow expert that predicts the
//!    latent chunk of the encoder (frozen), normalized by dataset latent statistics.
//! 3. At run time ([`RdpReasoner`], [`RdpExecutor`]): the slow policy decides at the
//!    runtime's reasoner rate and hands its latent chunk to the executor through the
//!    [`Cce`] (`[p (3), q (4, i j k w), gripper, z (L·D)]`, `t` = decision time); the decoder
//!    runs as an [`Activation::Always`] executor with [`ContextMode::Latest`] on *every* fast
//!    tick, one GRU step per tick with the latest wrench, its state carried, restarted when a
//!    new latent chunk arrives; its output is a motion command (`ExecutorCommand::Hybrid`, no
//!    force axes) that the runtime's controller, step limiter and `Limits` bound. The arbiter
//!    is `always-both`, so the reasoner keeps replanning.
//!
//! # Budget (the same as HIRE's)
//! Same demos, same total steps: the slow part gets `round((1 − executor_share)·steps)`
//! scheduled as HIRE's ISR (the `[train]` learning rate, warm-up, decay, clip), the fast part
//! the rest scheduled as HIRE's IME (learning rate 1e-3, warm-up a tenth of its steps).
//!
//! # What is simplified
//! - Latent *diffusion* (DDIM) is flow matching with the ISR's expert design (same budget and
//!   sampler steps as HIRE's expert), and the latent has no KL term (a small L2 penalty).
//! - The tokenizer's encoder is an MLP over the flattened chunk (RDP: a temporal 1-D CNN);
//!   the tactile/force input is the 6-axis wrench (RDP: tactile images or wrench).
//! - The slow policy runs at the runtime's reasoner period (5 Hz here; RDP ~1–2 Hz with a
//!   longer chunk) and the fast decoder at the executor rate (50 Hz; RDP 24 Hz).

pub mod net;

use crate::common::checkpoint as ckpt;
use crate::common::train::{fit, Schedule};
pub use crate::common::{hybrid_parts, TrainLog};
use crate::common::{split_params, BackboneParams, BACKBONE_SIZE_KEYS};
use crate::error::{Error, Result, TensorContext};
use crate::method::{BaselineMethod, LoadRequest, LoadedPolicy, TrainRequest};
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_core::{
    Activation, Cce, ContactEntry, ContextMode, Executor, ExecutorCommand, ExecutorInput,
    ExecutorOutput, HybridCommand, Instant, Observation, Pose, Reasoner, ReasonerOutput, WrenchLog,
};
use hire_isr::backbone::{ObsConfig, ObsEncoding, PrefixInputs};
use hire_isr::data::{action_stats, chunk_to_actions, decision_chunk, wrench_scales};
use hire_isr::expert::ExpertConfig;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use net::{LatentPolicy, LatentPolicyConfig, Tokenizer, TokenizerConfig, ACTION_DIM};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Beta, Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

mod config;
mod data;
mod executor;
mod reasoner;
mod train;

pub use config::*;
use data::*;
pub use executor::*;
pub use reasoner::*;
pub use train::*;

/// The registered `rdp` method (`[policy.reasoner] type = "rdp-slow"`).
pub struct RdpMethod;

impl BaselineMethod for RdpMethod {
    fn check(&self, parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<()> {
        configs(parts, 0).map(|_| ()).map_err(Into::into)
    }
    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        train(
            req.parts,
            &req.budget,
            req.seed,
            req.episodes,
            req.dir,
            req.progress,
        )
        .map(|_| ())
        .map_err(Into::into)
    }
    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        let (r, e) = load(req.parts, req.seed, None, req.dir)?;
        Ok(LoadedPolicy {
            reasoner: Box::new(r),
            executor: Some(hybrid_parts(Box::new(e))),
        })
    }
}

crate::register_method!(
    "rdp-slow",
    "RDP: slow latent chunk policy + fast GRU decoder of the latent conditioned on the latest wrench, every fast tick",
    |_part| Ok(Box::new(RdpMethod))
);

#[cfg(test)]
pub(crate) mod tests;
