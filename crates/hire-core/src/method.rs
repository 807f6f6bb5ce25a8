//! The method registry: how a policy — HIRE or any baseline — is trained and loaded.
//!
//! A method is registered under its `[policy.reasoner] type` (`isr` for HIRE, `ta-vla`,
//! `rdp-slow`, ...) with [`register_method!`](crate::register_method), next to its
//! implementation. A generic pipeline (`hire-bench`) never names a method: it finds the
//! [`MethodPlugin`] of the config's reasoner type and hands it a [`TrainRequest`] (the parts,
//! the task, the demonstrations, the budget) or a [`LoadRequest`]; the method trains every
//! network it needs under the request's dir and rebuilds them as a [`LoadedPolicy`]. The
//! pipeline then adds the controller and arbiter named by the config, the same way for every
//! method.
//!
//! ```
//! use hire_core::method::{LoadRequest, LoadedPolicy, Method, MethodPlugin, TrainRequest};
//! use hire_core::config::PartConfig;
//!
//! struct Nothing;
//! impl Method for Nothing {
//!     fn check(&self, _: &hire_core::method::Parts) -> hire_core::Result<()> { Ok(()) }
//!     fn train(&self, _: &TrainRequest<'_>) -> hire_core::Result<()> { Ok(()) }
//!     fn load(&self, _: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
//!         Err(hire_core::Error::Invalid { what: "doc".into(), message: "nothing to load".into() })
//!     }
//! }
//! hire_core::register_method!("doc-nothing", "trains nothing", |_part| Ok(Box::new(Nothing)));
//!
//! let part = PartConfig::parse("type = \"doc-nothing\"").unwrap();
//! assert!(MethodPlugin::build(&part).is_ok());
//! assert!(MethodPlugin::names().contains(&"doc-nothing"));
//! ```

use crate::config::PartConfig;
use crate::dataset::Episode;
use crate::{ExecutorParts, Limits, Reasoner};
use std::collections::BTreeMap;
use std::path::Path;

/// A method's `[policy.<key>]` parts by key (`reasoner`, `encoder`, `executor`, ...).
pub type Parts = BTreeMap<String, PartConfig>;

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

impl Budget {
    /// Optimizer steps of a method's slow (reasoner) and fast (executor) network: the slow one
    /// `(1 − executor_share)` of [`Budget::steps`] (the share clamped to [0, 0.9]), the fast one
    /// the rest; both at least 1. Every method with two networks splits its budget here, so
    /// they split it alike.
    pub fn split(&self) -> (usize, usize) {
        let share = self.executor_share.clamp(0.0, 0.9);
        let slow = ((self.steps as f64) * (1.0 - share)).round().max(1.0) as usize;
        (slow, self.steps.saturating_sub(slow).max(1))
    }
}

/// What a method is trained from.
pub struct TrainRequest<'a> {
    /// Task name (`transparent`, `connector`, `latch`).
    pub task: &'a str,
    /// The method's `[policy.<key>]` parts (`reasoner`, `executor`, `controller`, ...).
    pub parts: &'a Parts,
    /// The task's `[policy.manifold.<task>]`, if the config has one.
    pub manifold: Option<&'a PartConfig>,
    /// The task's limits (every command is clamped to these at run time).
    pub limits: &'a Limits,
    /// The budget.
    pub budget: Budget,
    /// Seed of all randomness.
    pub seed: u64,
    /// Demonstrations (every method of a cell trains on the same ones).
    pub episodes: &'a [Episode],
    /// Checkpoint dir (created; resume from what is there).
    pub dir: &'a Path,
    /// Show progress bars.
    pub progress: bool,
}

/// What a trained method is loaded from.
pub struct LoadRequest<'a> {
    /// Task name.
    pub task: &'a str,
    /// The method's `[policy.<key>]` parts.
    pub parts: &'a Parts,
    /// The task's `[policy.manifold.<task>]`, if any.
    pub manifold: Option<&'a PartConfig>,
    /// The task's limits.
    pub limits: &'a Limits,
    /// Seed of the inference randomness (flow noise).
    pub seed: u64,
    /// The checkpoint dir `train` wrote.
    pub dir: &'a Path,
}

/// A trained method's networks; the pipeline adds the controller and arbiter from config.
pub struct LoadedPolicy {
    /// The slow policy.
    pub reasoner: Box<dyn Reasoner>,
    /// The fast/local policy, if the method has one.
    pub executor: Option<ExecutorParts>,
}

/// A policy-learning method: validates its config, trains and loads its networks.
pub trait Method: Send + Sync {
    /// Validate the config (every part it reads) before any work starts.
    fn check(&self, parts: &Parts) -> crate::Result<()>;
    /// Train on the demos and checkpoint under `req.dir`; an interrupted earlier call for the
    /// same request left periodic checkpoints there, from which it resumes.
    fn train(&self, req: &TrainRequest<'_>) -> crate::Result<()>;
    /// Rebuild the trained networks.
    fn load(&self, req: &LoadRequest<'_>) -> crate::Result<LoadedPolicy>;
}

crate::declare_registry! {
    /// A registered [`Method`], found by its `[policy.reasoner] type`.
    pub struct MethodPlugin for "Method", order 20, macro "method",
        build fn() -> Box<dyn Method>;
}

/// Register a [`Method`]: `register_method!("reasoner-type", "summary", |part| Ok(Box::new(..)))`;
/// `part` is the method's `[policy.reasoner]`.
#[macro_export]
macro_rules! register_method {
    ($name:expr, $summary:expr, $build:expr $(,)?) => {
        $crate::__private::inventory::submit! {
            $crate::method::MethodPlugin::new($name, $summary, $build)
        }
    };
}

#[cfg(test)]
mod tests {
    use super::Budget;

    fn budget(steps: usize, executor_share: f64) -> Budget {
        Budget {
            steps,
            batch_size: 1,
            learning_rate: 1e-3,
            weight_decay: 0.0,
            warmup_steps: 0,
            grad_clip: 0.0,
            executor_share,
        }
    }

    #[test]
    fn the_split_follows_the_executor_share_and_gives_each_network_a_step() {
        assert_eq!(budget(100, 0.3).split(), (70, 30));
        assert_eq!(budget(11_200, 0.75).split(), (2_800, 8_400));
        assert_eq!(budget(1, 0.3).split(), (1, 1));
        assert_eq!(budget(10, 0.0).split(), (10, 1));
        // The share is clamped: the slow network always keeps a tenth.
        assert_eq!(budget(100, 1.0).split(), (10, 90));
    }
}
