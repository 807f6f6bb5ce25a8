//! The experiment matrix: methods × tasks × ablations × seeds as [`Cell`](crate::cell::Cell)s, run in parallel,
//! each result written atomically, resumable, splittable across machines, and mergeable.
//!
//! # How it works
//! 1. [`Plan::new`] lists the cells in a fixed order: for each method (then each ablation of
//!    `hire`), each task, each seed.
//! 2. A [`ShardSpec`] `i/n` keeps the cells whose position `p` in that order has `p % n == i`
//!    (round robin, so every shard gets a mix of methods); `--shard`, Slurm's
//!    `SLURM_ARRAY_TASK_ID`/`SLURM_ARRAY_TASK_COUNT` or Kubernetes' `JOB_COMPLETION_INDEX`
//!    (with a count) choose it.
//! 3. [`run_matrix`] skips cells whose `<out>/cells/<id>.json` already holds a result of the
//!    same cell and profile, runs the rest on a rayon pool of `jobs` threads, and writes each
//!    result to a temporary file in the same directory that is then renamed over the final
//!    name, so an interrupted run leaves only complete results behind.
//! 4. [`merge`] copies the cells of several output dirs into one, refusing two different
//!    results for the same cell.
//!
//! One file per step: `plan.rs` (which cells), `store.rs` (the output dir's files), `run.rs`
//! (running a shard), `merge.rs` (joining shards).

mod merge;
mod plan;
mod run;
mod store;

pub use merge::{merge, MergeSummary};
pub use plan::{Plan, ShardSpec};
pub use run::{run_matrix, MatrixOptions, MatrixSummary};
pub use store::{cell_path, copy_tree, load_results, read_plan, read_result, write_atomic};

/// Sub-directory of an output dir holding one JSON file per finished cell.
pub const CELLS_DIR: &str = "cells";
/// Sub-directory holding the error of each failed cell (removed when the cell succeeds).
pub const FAILED_DIR: &str = "failed";
/// The plan of the matrix that wrote an output dir.
pub const PLAN_FILE: &str = "plan.json";
