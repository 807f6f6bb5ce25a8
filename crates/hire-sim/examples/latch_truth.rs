//! Print a scene's privileged truth for a range of seeds. The latch: pivot (world, m), the
//! pushed arm's start angle θ0 (rad), the finger's start polar angle and the start hover
//! position (world, m); the connector: the socket's hole axis (world x, y, m) and yaw (rad).
//! For analysing where a policy landed against where the expert would have
//! (`results/standard-sweep/landing.py`).
//!
//! `cargo run --release -p hire-sim --example latch_truth -- [first_seed] [count] [task]`
//! (default: the held-out evaluation seeds 1 000 000..1 000 020 of the latch).

use hire_sim::{Sim, SimConfig, TaskKind, Truth};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let first: u64 = args
        .next()
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(1_000_000);
    let count: u64 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(20);
    let task: TaskKind = args
        .next()
        .unwrap_or_else(|| "latch".into())
        .parse()
        .map_err(|e| format!("{e}"))?;
    for seed in first..first + count {
        let sim = Sim::new(task, seed, SimConfig::default())?;
        if let Truth::Connector(t) = sim.truth() {
            println!(
                "{seed} socket=({:.4},{:.4}) yaw={:.4}",
                t.socket_xy[0], t.socket_xy[1], t.socket_yaw
            );
        }
        if let Truth::Latch(t) = sim.truth() {
            let h = hire_sim::tasks::latch::hover_pose(&t).translation.vector;
            println!(
                "{seed} pivot=({:.4},{:.4}) theta0={:.3} start_phi={:.3} hover=({:.4},{:.4})",
                t.pivot[0], t.pivot[1], t.theta0, t.start_phi, h.x, h.y
            );
        }
    }
    Ok(())
}
