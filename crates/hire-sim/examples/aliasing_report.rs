//! Print the aliasing report (pixel differences of aliased vs same-action decision pairs).
//!
//! `cargo run -p hire-sim --release --example aliasing_report -- [episodes]`

use hire_core::{AuthorityArbiter, HybridController};
use hire_sim::aliasing::{aliasing_report, expert_decode_accuracy};
use hire_sim::dataset::{generate, DatasetConfig};
use hire_sim::testing::{HysteresisArbiter, PassThroughController};
use hire_sim::TaskKind;

fn parts() -> (Box<dyn AuthorityArbiter>, Box<dyn HybridController>) {
    (
        Box::new(HysteresisArbiter::default()),
        Box::new(PassThroughController::default()),
    )
}

fn main() -> anyhow::Result<()> {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(10);
    println!("| task | decision | aliased Δintensity | aliased Δdepth (mm) | same-action Δintensity | same-action Δdepth (mm) | +1 s Δintensity | +1 s Δdepth (mm) | pairs |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for task in TaskKind::ALL {
        let cfg = DatasetConfig {
            episodes: n,
            seed: 9,
            progress: false,
            threads: Some(2),
            ..Default::default()
        };
        let eps = generate(task, &cfg, &parts)?;
        for (name, k, m) in expert_decode_accuracy(&eps) {
            eprintln!("expert chunk decodes to the label: {name} {k}/{m}");
        }
        for r in aliasing_report(&eps) {
            println!(
                "| {task} | {} | {:.4} | {:.2} | {:.4} | {:.2} | {:.4} | {:.2} | {}/{}/{} |",
                r.decision,
                r.aliased.intensity,
                r.aliased.depth_m * 1e3,
                r.same_action.intensity,
                r.same_action.depth_m * 1e3,
                r.one_second_later.intensity,
                r.one_second_later.depth_m * 1e3,
                r.aliased.pairs,
                r.same_action.pairs,
                r.one_second_later.pairs
            );
        }
    }
    Ok(())
}
