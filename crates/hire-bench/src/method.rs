//! From a method config to its registered [`Method`]: every method — HIRE (`isr`, in
//! `hire_ime::method`) and each baseline of `hire-baselines` — is found by its
//! `[policy.reasoner] type` in [`MethodPlugin`], trained with the same demos, the same
//! `[train]` budget and profile steps, and loaded with the controller, arbiter and limits of its
//! config. Nothing here names a method.

use crate::config::MethodConfig;
use crate::{Error, Result};
use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_core::method::{Budget, LoadRequest, Method, MethodPlugin, TrainRequest};
use hire_core::registry::{ArbiterPlugin, ControllerPlugin};
use hire_core::Policy;
use std::path::Path;

fn required<'a>(method: &'a MethodConfig, key: &str) -> Result<&'a PartConfig> {
    method.parts.get(key).ok_or_else(|| Error::Config {
        file: method.doc.name().to_string(),
        message: format!("`[policy.{key}]` is missing"),
    })
}

/// The registered method that trains `method` (found by its `[policy.reasoner] type`).
pub fn plugin(method: &MethodConfig) -> Result<Box<dyn Method>> {
    crate::link_plugins();
    Ok(MethodPlugin::build(required(method, "reasoner")?)?)
}

/// Validate a method's config (every part its method reads) before any work starts.
pub fn check(method: &MethodConfig) -> Result<()> {
    Ok(plugin(method)?.check(&method.parts)?)
}

/// The budget of `steps` optimizer steps under `method`'s `[train]` table.
pub fn budget(method: &MethodConfig, steps: u64) -> Budget {
    let b = &method.train;
    Budget {
        steps: steps as usize,
        batch_size: b.batch_size,
        learning_rate: b.learning_rate,
        weight_decay: b.weight_decay,
        warmup_steps: b.warmup_steps as usize,
        grad_clip: b.grad_clip,
        executor_share: b.executor_share,
    }
}

/// Train `method` on `episodes` for `steps` optimizer steps, checkpointing under `dir`.
pub fn train(
    method: &MethodConfig,
    task: &str,
    seed: u64,
    steps: u64,
    episodes: &[Episode],
    dir: &Path,
    progress: bool,
) -> Result<()> {
    let req = TrainRequest {
        task,
        parts: &method.parts,
        manifold: method.manifold(task),
        limits: method.limits_for(task),
        budget: budget(method, steps),
        seed,
        episodes,
        dir,
        progress,
    };
    Ok(plugin(method)?.train(&req)?)
}

/// Build the trained policy of `method` for `task` from its checkpoint dir: the method's
/// networks plus the controller and arbiter of its config (`always-reasoner` when it names
/// none), against the task's limits.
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
    let controller = ControllerPlugin::build(required(method, "controller")?, limits)?;
    Ok(Policy {
        name: method.meta.name.clone(),
        reasoner: loaded.reasoner,
        executor: loaded.executor,
        controller,
        arbiter: arbiter(method)?,
    })
}

/// A fresh instance of `method`'s authority arbiter (`[policy.arbiter]`; `always-reasoner`
/// when it names none): the policy's own, and the replica the DAgger labeller follows.
pub fn arbiter(method: &MethodConfig) -> Result<Box<dyn hire_core::AuthorityArbiter>> {
    Ok(match method.parts.get("arbiter") {
        Some(p) => ArbiterPlugin::build(p)?,
        None => ArbiterPlugin::build(&PartConfig::inline("always-reasoner", toml::Table::new()))?,
    })
}
