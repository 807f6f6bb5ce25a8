//! Expert per-stage success rates and demo-generation time.
//!
//! `cargo run -p hire-sim --release --example expert_success -- [episodes] [threads] [images:0|1] [out_dir]`
//!
//! Runs `episodes` expert demonstrations per task (default 40) on `threads` workers (default
//! 2) and prints, per task: per-stage success k/n, the share of episodes with an injected
//! perturbation, mean episode length, and wall time. With `images = 1` and an `out_dir` it
//! writes the full dataset (safetensors + JSON) and reports its size.

use hire_core::{AuthorityArbiter, HybridController};
use hire_sim::dataset::{generate, write_dataset, DatasetConfig};
use hire_sim::expert::RecordConfig;
use hire_sim::testing::{HysteresisArbiter, PassThroughController};
use hire_sim::TaskKind;

fn parts() -> (Box<dyn AuthorityArbiter>, Box<dyn HybridController>) {
    (
        Box::new(HysteresisArbiter::default()),
        Box::new(PassThroughController::default()),
    )
}

fn dir_size(p: &std::path::Path) -> u64 {
    std::fs::read_dir(p)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(40);
    let threads: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(2);
    let images = args.get(3).map(|s| s == "1").unwrap_or(false);
    let out = args.get(4).cloned();
    for task in TaskKind::ALL {
        let cfg = DatasetConfig {
            episodes: n,
            seed: 1,
            threads: Some(threads),
            progress: false,
            record: RecordConfig {
                images,
                ..Default::default()
            },
            ..Default::default()
        };
        let t0 = std::time::Instant::now();
        let (stages, perturbed, dur, size) = if let (true, Some(o)) = (images, &out) {
            let dir = std::path::Path::new(o).join(task.name());
            let m = write_dataset(&dir, task, &cfg, &parts)?;
            let st = m.stage_success();
            let dur = m.episodes.iter().map(|e| e.duration_s).sum::<f64>() / n as f64;
            (st, f64::NAN, dur, dir_size(&dir))
        } else {
            let eps = generate(task, &cfg, &parts)?;
            let names = task.stage_names();
            let st = names
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    (
                        s.to_string(),
                        eps.iter().filter(|e| e.meta.stages[i].success).count(),
                        n,
                    )
                })
                .collect();
            for e in &eps {
                if e.meta.stages.iter().any(|s| !s.success) {
                    println!(
                        "  incomplete: seed {} stages {:?} duration {:.1}",
                        e.meta.seed,
                        e.meta.stages.iter().map(|s| s.success).collect::<Vec<_>>(),
                        e.meta.duration_s
                    );
                }
            }
            let pert = eps
                .iter()
                .filter(|e| {
                    e.meta
                        .metrics
                        .keys()
                        .any(|k| k.starts_with("perturbation."))
                })
                .count();
            let fails: Vec<String> = eps
                .iter()
                .filter_map(|e| {
                    e.meta
                        .metrics
                        .keys()
                        .find(|k| k.starts_with("failure."))
                        .map(|k| format!("{}:{k}", e.meta.seed))
                })
                .collect();
            if !fails.is_empty() {
                println!("  failures: {fails:?}");
            }
            let dur = eps.iter().map(|e| e.meta.duration_s).sum::<f64>() / n as f64;
            (st, pert as f64 / n as f64, dur, 0)
        };
        let wall = t0.elapsed().as_secs_f64();
        println!(
            "{task:<12} {n} episodes on {threads} threads: {wall:.1} s wall ({:.2} s/episode), mean episode {dur:.1} s simulated, perturbed {:.0} %{}",
            wall / n as f64,
            perturbed * 100.0,
            if size > 0 { format!(", {:.1} MB on disk", size as f64 / 1e6) } else { String::new() }
        );
        for (s, k, m) in stages {
            println!("    {s:<20} {k}/{m} ({:.1} %)", 100.0 * k as f64 / m as f64);
        }
    }
    Ok(())
}
