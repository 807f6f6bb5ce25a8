//! Drive the ablation matrix from Rust: HIRE and two of its ablations on the latch task, with
//! the real pipeline (hire-sim demos → ISR + IME training → rollouts) on a tiny profile, then
//! the paper's report. The same cells, run again, are skipped (resume).
//!
//! Run: `cargo run --release -p hire-examples --example ablation_matrix` (about a minute).

use anyhow::Result;
use hire_bench::config::{Experiment, Profile};
use hire_bench::matrix::{run_matrix, MatrixOptions, Plan};
use hire_bench::pipeline::default_runner;

fn main() -> Result<()> {
    hire_bench::link_plugins();
    let out = std::env::temp_dir().join("hire-ablation-matrix-example");
    // Start afresh: a finished cell or demo cache left by a run of other code or configs is
    // refused by the matrix (its config hash or expert revision differs), by design.
    if out.exists() {
        std::fs::remove_dir_all(&out)?;
    }
    let profile = Profile {
        name: "example".into(),
        demos_per_task: 3,
        rollouts_per_task: 1,
        unseen_objects: 0,
        unseen_rollouts_per_object: 0,
        train_steps: 30,
        max_episode_s: 15.0,
        seeds: vec![0],
        order_decision: Default::default(),
        decision_episodes: None,
    };
    let configs = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs");
    let experiment = Experiment::new(configs);
    // methods × ablations × tasks × seeds: `hire`, `hire+shuffled-history`, `hire+no-cce`.
    let plan = Plan::new(
        "example",
        &["hire".into()],
        &["shuffled-history".into(), "no-cce".into()],
        &["latch".into()],
        &[0],
    );
    let runner = default_runner(experiment.clone(), profile.clone(), out.join("work"))?;
    let summary = run_matrix(&plan, &runner, &MatrixOptions::new(&out))?;
    println!(
        "first run: {} ran, {} skipped, {} failed",
        summary.ran,
        summary.skipped,
        summary.failed.len()
    );
    let again = run_matrix(&plan, &runner, &MatrixOptions::new(&out))?;
    println!(
        "second run: {} ran, {} skipped (finished cells are not redone)",
        again.ran, again.skipped
    );
    let (report, files) =
        hire_bench::report::write_report(&out, &out.join("report"), Some(&experiment))?;
    println!("report of {} cells:", report.meta.cells);
    for f in files {
        println!("  {}", f.display());
    }
    Ok(())
}
