//! How far a trained reasoner's action chunks land from the expert's on held-out demos: the
//! position error of the last chunk waypoint (m), over free-space samples, by stage.
//!
//! `cargo run --release -p hire-examples --example chunk_error -- <method> <task> <checkpoint> <demo-dir> [ablation]`

use anyhow::{Context, Result};
use hire_bench::config::Experiment;
use std::collections::BTreeMap;

fn main() -> Result<()> {
    let a: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        a.len() >= 5,
        "usage: chunk_error <method> <task> <checkpoint> <demo-dir> [ablation]"
    );
    hire_bench::link_plugins();
    let exp = Experiment::new("configs");
    let cfg = exp.method(&a[1], a.get(5).map(|s| s.as_str()))?;
    let mut policy =
        hire_bench::sim_pipeline::load_policy(&cfg, &a[2], 0, std::path::Path::new(&a[3]))?;
    let (_, eps) = hire_sim::dataset::read_dataset(std::path::Path::new(&a[4]))
        .with_context(|| format!("demos {}", a[4]))?;
    let data = hire_isr::IsrDataset::new(eps);
    let mut by_stage: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for i in 0..data.len() {
        let Some((s, log)) = data.sample(i) else {
            continue;
        };
        if s.in_contact || s.target.actions.is_empty() {
            continue;
        }
        policy.reasoner.reset();
        let out = policy.reasoner.reason(&s.obs, log)?;
        let (Some(p), Some(t)) = (out.chunk.actions.last(), s.target.actions.last()) else {
            continue;
        };
        let e = (p.tcp_target.translation.vector - t.tcp_target.translation.vector).norm();
        by_stage.entry(s.stage.clone()).or_default().push(e);
    }
    println!("stage | n | median (mm) | p90 (mm)");
    for (k, mut v) in by_stage {
        v.sort_by(f64::total_cmp);
        println!(
            "{k} | {} | {:.1} | {:.1}",
            v.len(),
            1e3 * v[v.len() / 2],
            1e3 * v[v.len() * 9 / 10]
        );
    }
    Ok(())
}
