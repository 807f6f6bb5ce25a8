//! `hire-bench` as a library: the experiment machinery behind the `hire-bench` CLI, for
//! examples and tests to drive from Rust.
//!
//! # How it fits together
//! 1. [`config`] loads method configs (`configs/hire.toml`, `configs/baselines/*.toml`),
//!    ablation overlays (`configs/ablations/*.toml`) and profiles (`configs/profiles/*.toml`).
//! 2. [`matrix`] lists the [`cell::Cell`]s (methods × tasks × ablations × seeds), splits them
//!    into shards, runs them in parallel through a [`cell::CellRunner`], writes one JSON
//!    result per cell atomically, resumes, and merges shard outputs.
//! 3. [`pipeline`] is the real runner (demos → train → eval); its three parts plug in as
//!    traits. [`synthetic`] is a deterministic stand-in for testing the machinery.
//! 4. [`report`] turns a results dir into the paper's tables and figures.
//! 5. Conditions every method shares: a profile's training [`protocol`] (`bc`, or `dagger`:
//!    expert-labelled rollouts of the trained policy, [`dagger`], [`shadow`]) and the
//!    evaluation's sim [`overlay`] (layouts outside the training distribution).
//!
//! ```
//! use hire_bench::cell::CellRunner;
//! use hire_bench::matrix::{run_matrix, MatrixOptions, Plan};
//! use hire_bench::synthetic::SyntheticRunner;
//! # let dir = tempfile::tempdir().unwrap();
//! let profile = hire_bench::config::Profile {
//!     name: "doc".into(), demos_per_task: 1, rollouts_per_task: 2, unseen_objects: 0,
//!     unseen_rollouts_per_object: 0, train_steps: 1, max_episode_s: 1.0, seeds: vec![0],
//!     order_decision: Default::default(),
//!     decision_episodes: None,
//! };
//! let plan = Plan::new("doc", &["hire".into()], &[], &["latch".into()], &[0, 1]);
//! let runner = SyntheticRunner::new(profile);
//! let summary = run_matrix(&plan, &runner, &MatrixOptions::new(dir.path())).unwrap();
//! assert_eq!((summary.ran, summary.skipped), (2, 0));
//! let again = run_matrix(&plan, &runner, &MatrixOptions::new(dir.path())).unwrap();
//! assert_eq!((again.ran, again.skipped), (0, 2));
//! ```

pub mod cell;
pub mod config;
pub mod dagger;
pub mod error;
pub mod interop;
pub mod matrix;
pub mod method;
pub mod metrics;
pub mod overlay;
pub mod perturb;
pub mod pipeline;
pub mod protocol;
pub mod provenance;
pub mod report;
pub mod shadow;
pub mod sim_pipeline;
pub mod stats;
pub mod synthetic;
pub mod weights;

pub use error::{Error, Result};

/// Make sure every plugin crate is linked, so its `inventory` registrations are present.
///
/// Registration happens at link time; a crate that is a dependency but whose symbols are never
/// referenced may be dropped by the linker. Calling this references each plugin crate.
pub fn link_plugins() {
    hire_ime::link();
    hire_isr::link();
    hire_sim::link();
    hire_baselines::link();
}
