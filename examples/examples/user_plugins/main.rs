//! Plugins from outside the `hire` crates, run through `hire-bench`'s pipeline: a baseline
//! method ([`nearest_demo`]), a history encoder ([`peak_encoder`]) and an interaction manifold
//! ([`press_manifold`]), each one Rust file plus one config file under
//! `examples/user-configs/`. Nothing in our crates names them: the registry finds them by the
//! `type` the configs give.
//!
//! The example trains and evaluates three cells on the connector on a tiny profile (so the
//! policies are far from trained; the point is the plumbing): `nearest-demo`,
//! `hire+peak-encoder` (HIRE with the user encoder) and `hire+press-manifold` (HIRE with the
//! user manifold on the connector).
//!
//! Run: `cargo run --release -p hire-examples --example user_plugins` (under a minute).

mod nearest_demo;
mod peak_encoder;
mod press_manifold;

use anyhow::{ensure, Result};
use hire_bench::config::{Experiment, Profile};
use hire_bench::matrix::{run_matrix, MatrixOptions, Plan};
use hire_bench::pipeline::default_runner;

fn main() -> Result<()> {
    hire_bench::link_plugins();
    let listing = hire_core::registry::listing();
    for name in ["nearest-demo", "peak-abs", "press"] {
        ensure!(listing.contains(name), "`{name}` is not registered");
    }
    let configs = concat!(env!("CARGO_MANIFEST_DIR"), "/user-configs");
    let experiment = Experiment::new(configs);
    let profile = Profile {
        name: "user-plugins".into(),
        demos_per_task: 2,
        rollouts_per_task: 1,
        unseen_objects: 0,
        unseen_rollouts_per_object: 0,
        train_steps: 4,
        max_episode_s: 3.0,
        seeds: vec![0],
        order_decision: Default::default(),
        decision_episodes: None,
    };
    let out = std::env::temp_dir().join("hire-user-plugins-example");
    let _ = std::fs::remove_dir_all(&out);
    let plan = Plan::new(
        "user-plugins",
        &["nearest-demo".into()],
        &["peak-encoder".into(), "press-manifold".into()],
        &["connector".into()],
        &[0],
    );
    let runner = default_runner(experiment, profile, out.join("work"))?;
    let summary = run_matrix(&plan, &runner, &MatrixOptions::new(&out))?;
    for (cell, err) in &summary.failed {
        eprintln!("{cell}: {err}");
    }
    ensure!(summary.failed.is_empty(), "some cells failed");
    println!(
        "{} cells trained and evaluated with user plugins:",
        summary.ran
    );
    for cell in plan.cells() {
        let r = hire_bench::matrix::read_result(&hire_bench::matrix::cell_path(&out, &cell))?;
        let stages: Vec<String> = r.episodes[0]
            .stages
            .iter()
            .map(|s| format!("{} {}", s.name, if s.success { "ok" } else { "no" }))
            .collect();
        println!("  {}: {}", cell.id(), stages.join(", "));
    }
    Ok(())
}
