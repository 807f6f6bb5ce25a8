//! Glue between the sim pipeline and the baseline methods of `hire-baselines`.
//!
//! [`crate::sim_pipeline`] trains HIRE's own reasoner types (`ISR_REASONERS`) itself and hands
//! every other `[policy.reasoner] type` to a registered [`hire_baselines::MethodPlugin`] of that
//! name: the same demos, the same `[train]` budget and profile steps, and the same controller,
//! arbiter and limits from the method's config at evaluation.

use crate::config::MethodConfig;
use crate::{Error, Result};
use hire_baselines::{BaselineMethod, Budget, LoadRequest, MethodPlugin, TrainRequest};
use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_core::registry::{ArbiterPlugin, ControllerPlugin};
use hire_core::Policy;
use std::path::Path;

/// Whether `method`'s reasoner type is built by `hire-baselines` (not by the ISR path).
pub fn is_baseline(method: &MethodConfig) -> bool {
    method
        .parts
        .get("reasoner")
        .is_some_and(|p| !crate::sim_pipeline::ISR_REASONERS.contains(&p.type_name.as_str()))
}

fn reasoner_part(method: &MethodConfig) -> Result<&PartConfig> {
    method.parts.get("reasoner").ok_or_else(|| Error::Config {
        file: method.doc.name().to_string(),
        message: "`[policy.reasoner]` is missing".into(),
    })
}

fn plugin(method: &MethodConfig) -> Result<Box<dyn BaselineMethod>> {
    Ok(MethodPlugin::build(reasoner_part(method)?)?)
}

/// Validate a baseline method's config before any work starts.
pub fn check(method: &MethodConfig) -> Result<()> {
    Ok(plugin(method)?.check(&method.parts)?)
}

/// Train a baseline on `episodes` for `steps` optimizer steps, checkpointing under `dir`.
pub fn train(
    method: &MethodConfig,
    task: &str,
    seed: u64,
    steps: u64,
    episodes: Vec<Episode>,
    dir: &Path,
    progress: bool,
) -> Result<()> {
    let b = &method.train;
    let req = TrainRequest {
        task,
        parts: &method.parts,
        manifold: method.manifold(task),
        limits: method.limits_for(task),
        budget: Budget {
            steps: steps as usize,
            batch_size: b.batch_size,
            learning_rate: b.learning_rate,
            weight_decay: b.weight_decay,
            warmup_steps: b.warmup_steps as usize,
            grad_clip: b.grad_clip,
            executor_share: b.executor_share,
        },
        seed,
        episodes: &episodes,
        dir,
        progress,
    };
    Ok(plugin(method)?.train(&req)?)
}

/// Build a trained baseline's policy from its checkpoint dir.
pub fn load_policy(
    method: &MethodConfig,
    task: &str,
    seed: u64,
    checkpoint: &Path,
) -> Result<Policy> {
    let limits = method.limits_for(task);
    let loaded = plugin(method)?.load(&LoadRequest {
        task,
        parts: &method.parts,
        manifold: method.manifold(task),
        limits,
        seed,
        dir: checkpoint,
    })?;
    let controller = ControllerPlugin::build(
        method
            .parts
            .get("controller")
            .ok_or_else(|| Error::Config {
                file: method.doc.name().to_string(),
                message: "`[policy.controller]` is missing".into(),
            })?,
        limits,
    )?;
    let arbiter = match method.parts.get("arbiter") {
        Some(p) => ArbiterPlugin::build(p)?,
        None => ArbiterPlugin::build(&PartConfig::inline("always-reasoner", toml::Table::new()))?,
    };
    Ok(Policy {
        name: method.meta.name.clone(),
        reasoner: loaded.reasoner,
        executor: loaded.executor,
        controller,
        arbiter,
    })
}
