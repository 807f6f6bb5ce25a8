//! Run one expert episode of a task and print its stages, metrics and timing.
//!
//! `cargo run -p hire-sim --release --example expert_episode -- latch 3`

use hire_sim::expert::{run_episode, ExpertConfig, Fault, RecordConfig};
use hire_sim::testing::{HysteresisArbiter, PassThroughController};
use hire_sim::{SimConfig, TaskKind};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let task: TaskKind = args.get(1).map(|s| s.as_str()).unwrap_or("latch").parse()?;
    let seed: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(1);
    let fault = match args.get(3).map(|s| s.as_str()) {
        Some("inward") => Some(Fault::LatchInwardDrift),
        Some("outward") => Some(Fault::LatchOutwardDrift),
        Some("miss") => Some(Fault::ConnectorMissedAcquisition),
        Some("shallow") => Some(Fault::TransparentShallowProbe),
        _ => None,
    };
    let ecfg = ExpertConfig {
        fault,
        ..Default::default()
    };
    let rec = RecordConfig {
        images: false,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let mut sim_cfg = SimConfig::default();
    if let Ok(v) = std::env::var("UNSEEN") {
        sim_cfg.variation = hire_sim::Variation::Unseen(v.parse()?);
    }
    let ep = run_episode(
        task,
        seed,
        &sim_cfg,
        &ecfg,
        &rec,
        &mut HysteresisArbiter::default(),
        &mut PassThroughController::default(),
    )?;
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "task {task} seed {seed}: {:.2} s simulated in {:.3} s wall ({:.1}x)",
        ep.meta.duration_s,
        wall,
        ep.meta.duration_s / wall
    );
    for s in &ep.meta.stages {
        println!(
            "  stage {:<20} {} at {:?}",
            s.name,
            s.success,
            s.t.map(|t| t.as_secs_f64())
        );
    }
    for (k, v) in &ep.meta.metrics {
        println!("  {k} = {v:.3}");
    }
    println!(
        "  intervals {} reasoner {} executor {} wrench {}",
        ep.intervals.len(),
        ep.reasoner.len(),
        ep.executor.len(),
        ep.wrench.len()
    );
    let dps: Vec<_> = ep
        .reasoner
        .iter()
        .filter_map(|r| {
            r.decision
                .as_ref()
                .map(|d| (r.obs.t.as_secs_f64(), d.label))
        })
        .collect();
    println!("  decision points {dps:?}");
    if std::env::var("POLAR").is_ok() {
        for p in hire_sim::signatures::latch_polar_wrench(&ep)
            .iter()
            .step_by(2)
        {
            println!(
                "  t {:.2} radial {:.2} tangential {:.2} normal {:.2}",
                p.t, p.radial, p.tangential, p.normal
            );
        }
    }
    if let Ok(v) = std::env::var("PROBE") {
        let sim = hire_sim::Sim::new(task, seed, SimConfig::default())?;
        println!("  truth {:?}", sim.truth());
        let c: Vec<f64> = v.split(',').map(|x| x.parse().unwrap()).collect();
        for k in 0..20 {
            let x = c[0] + (k as f64 - 10.0) * 0.001;
            println!(
                "  probe x {:.4} y {:.4}: {:?}  | transposed {:?}",
                x,
                c[1],
                sim.surface_height(x, c[1]),
                sim.surface_height(c[0], c[1] + (k as f64 - 10.0) * 0.001)
            );
        }
    }
    if std::env::var("EXEC").is_ok() {
        for e in ep.executor.iter().step_by(5) {
            let p = e.state.tcp_pose.translation.vector;
            let q = e.expert.pose_target.translation.vector;
            let f = e.state.wrench_tcp.force();
            println!("  t {:.2} iv {} p [{:.4} {:.4} {:.4}] tgt [{:.4} {:.4} {:.4}] f [{:.2} {:.2} {:.2}]", e.state.t.as_secs_f64(), e.interval, p.x, p.y, p.z, q.x, q.y, q.z, f.x, f.y, f.z);
        }
        for iv in &ep.intervals {
            println!("  interval {:?}", iv.manifold_params);
        }
    }
    if std::env::var("TRACE").is_ok() {
        for s in ep.wrench.iter().step_by(5) {
            let f = s.wrench.force();
            println!(
                "  t {:.2} f [{:.2} {:.2} {:.2}]",
                s.t.as_secs_f64(),
                f.x,
                f.y,
                f.z
            );
        }
    }
    Ok(())
}
