//! The baseline-method registry: how a comparison policy is trained and loaded.
//!
//! A baseline is registered by its `[policy.reasoner] type` (`ta-vla`, `rdp-slow`, ...) with
//! [`register_method!`](crate::register_method). The sim pipeline (`hire-bench`) hands it the
//! method's `[policy.*]` parts, the task, the demonstrations and the training budget; the
//! baseline trains every network it needs (with the same budget as HIRE) and checkpoints under
//! the given dir; `load` rebuilds the trained [`LoadedPolicy`] from that dir.

use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_core::{ExecutorParts, Limits, Reasoner};
use std::collections::BTreeMap;
use std::path::Path;

/// The training budget, the same for every method (the `[train]` table and the profile).
#[derive(Debug, Clone, PartialEq)]
pub struct Budget {
    /// Total optimizer steps over all of the method's networks.
    pub steps: usize,
    /// Mini-batch size (samples).
    pub batch_size: usize,
    /// Peak learning rate (AdamW).
    pub learning_rate: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Linear warm-up steps.
    pub warmup_steps: usize,
    /// Global gradient-norm clip (0 = off).
    pub grad_clip: f64,
    /// Fraction of `steps` spent on a fast/local network, for methods that have one.
    pub executor_share: f64,
}

/// What a baseline is trained from.
pub struct TrainRequest<'a> {
    /// Task name (`transparent`, `connector`, `latch`).
    pub task: &'a str,
    /// The method's `[policy.<key>]` parts (`reasoner`, `executor`, `controller`, ...).
    pub parts: &'a BTreeMap<String, PartConfig>,
    /// The task's `[policy.manifold.<task>]`, if the config has one.
    pub manifold: Option<&'a PartConfig>,
    /// The task's limits (every command is clamped to these at run time).
    pub limits: &'a Limits,
    /// The budget.
    pub budget: Budget,
    /// Seed of all randomness.
    pub seed: u64,
    /// Demonstrations.
    pub episodes: &'a [Episode],
    /// Checkpoint dir (created; resume from what is there).
    pub dir: &'a Path,
    /// Show progress bars.
    pub progress: bool,
}

/// What a trained baseline is loaded from.
pub struct LoadRequest<'a> {
    /// Task name.
    pub task: &'a str,
    /// The method's `[policy.<key>]` parts.
    pub parts: &'a BTreeMap<String, PartConfig>,
    /// The task's `[policy.manifold.<task>]`, if any.
    pub manifold: Option<&'a PartConfig>,
    /// The task's limits.
    pub limits: &'a Limits,
    /// Seed of the inference randomness (flow noise).
    pub seed: u64,
    /// The checkpoint dir `train` wrote.
    pub dir: &'a Path,
}

/// A trained baseline's networks; the pipeline adds the controller and arbiter from config.
pub struct LoadedPolicy {
    /// The slow policy.
    pub reasoner: Box<dyn Reasoner>,
    /// The fast/local policy, if the method has one.
    pub executor: Option<ExecutorParts>,
}

/// A comparison method: trains and loads its networks.
pub trait BaselineMethod: Send + Sync {
    /// Validate the config (every part it reads) before any work starts.
    fn check(&self, parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<()>;
    /// Train on the demos and checkpoint under `req.dir`.
    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()>;
    /// Rebuild the trained networks.
    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy>;
}

hire_core::declare_registry! {
    /// A registered [`BaselineMethod`], found by its `[policy.reasoner] type`.
    pub struct MethodPlugin for "BaselineMethod", order 20, macro "method (hire_baselines)",
        build fn() -> Box<dyn BaselineMethod>;
}

/// Register a [`BaselineMethod`]: `register_method!("name", "summary", |part| Ok(Box::new(..)))`.
#[macro_export]
macro_rules! register_method {
    ($name:expr, $summary:expr, $build:expr $(,)?) => {
        $crate::__inventory::submit! {
            $crate::method::MethodPlugin::new($name, $summary, $build)
        }
    };
}
