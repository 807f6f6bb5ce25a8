//! Shared helpers for the integration tests.
#![allow(dead_code)]

use hire_bench::cell::{Cell, CellResult, CellRunner};
use hire_bench::config::Profile;
use hire_bench::matrix::{MatrixOptions, Plan};
use hire_bench::synthetic::SyntheticRunner;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

pub fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

pub fn tiny_profile() -> Profile {
    Profile {
        name: "quick".into(),
        demos_per_task: 2,
        rollouts_per_task: 4,
        unseen_objects: 2,
        unseen_rollouts_per_object: 2,
        train_steps: 1,
        max_episode_s: 10.0,
        seeds: vec![0, 1],
        order_decision: Default::default(),
        decision_episodes: None,
    }
}

/// Write `<dir>/tiny.toml`, a profile file of one `hire` cell on `latch` (seed 0, two demos, one
/// rollout) trained for `train_steps` steps with episodes of at most `max_episode_s` seconds;
/// returns its path.
pub fn write_tiny_profile(dir: &Path, train_steps: u64, max_episode_s: f64) -> PathBuf {
    let path = dir.join("tiny.toml");
    let text = format!(
        "[profile]\nname = \"tiny\"\ndemos_per_task = 2\nrollouts_per_task = 1\nunseen_objects = 0\n\
         unseen_rollouts_per_object = 0\ntrain_steps = {train_steps}\nmax_episode_s = {max_episode_s:?}\n\
         seeds = [0]\n[matrix]\nmethods = [\"hire\"]\ntasks = [\"latch\"]\nablations = []\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// 2 methods + 1 ablation, 2 tasks, 2 seeds = 12 cells.
pub fn tiny_plan() -> Plan {
    Plan::new(
        "quick",
        &["vision-only".into(), "hire".into()],
        &["shuffled-history".into()],
        &["transparent".into(), "latch".into()],
        &[0, 1],
    )
}

pub fn opts(out: &Path, jobs: usize) -> MatrixOptions {
    let mut o = MatrixOptions::new(out);
    o.jobs = jobs;
    o.commit = "test".into();
    o.host = "test-host".into();
    o.cores = 2;
    o
}

/// Counts executions; fails (as an interrupted run would leave cells undone) once `limit`
/// cells have run, or panics instead when `panic` is set.
pub struct Counting {
    pub inner: SyntheticRunner,
    pub runs: AtomicUsize,
    pub limit: Option<usize>,
    pub panic: bool,
}

impl Counting {
    pub fn new(limit: Option<usize>, panic: bool) -> Self {
        Counting {
            inner: SyntheticRunner::new(tiny_profile()),
            runs: AtomicUsize::new(0),
            limit,
            panic,
        }
    }
    pub fn count(&self) -> usize {
        self.runs.load(Ordering::SeqCst)
    }
}

impl CellRunner for Counting {
    fn name(&self) -> &str {
        "synthetic"
    }
    fn run(&self, cell: &Cell) -> hire_bench::Result<CellResult> {
        let n = self.runs.fetch_add(1, Ordering::SeqCst);
        if self.limit.is_some_and(|l| n >= l) {
            if self.panic {
                panic!("simulated crash in cell {}", cell.id());
            }
            return Err(hire_bench::Error::Cell {
                cell: cell.id(),
                message: "simulated interruption".into(),
            });
        }
        self.inner.run(cell)
    }
}

pub fn outcomes(dir: &Path) -> Vec<CellResult> {
    hire_bench::matrix::load_results(dir)
        .unwrap()
        .iter()
        .map(CellResult::outcome)
        .collect()
}
