//! How precisely the connector's wrist view tells where the socket is: a kernel ridge
//! regression from the view's pixels (depth and intensity) to the socket's position, fitted
//! on expert demos and scored by 5-fold cross-validation grouped by episode.
//!
//! Two targets, each against the constant predictor (the spread of the target itself):
//! - **home**: the socket's offset from its nominal position, from the first frame (the TCP
//!   at the task's home pose in every episode), the view the policy's first chunk aims from;
//! - **approach**: the socket relative to the TCP (world x, y), from every free-space frame
//!   before the first contact.
//!
//! A policy cannot aim better than the information its view carries: if the probe's error is
//! near the constant predictor's, the pixels do not resolve the socket's ±3 mm.
//!
//! `IMAGE=px cargo run --release -p hire-sim --example aim_probe -- [episodes] [seed]`
//! (defaults: 150 episodes, seed 0, 48 px).

use hire_sim::dataset::generate;
use hire_sim::expert::RecordConfig;
use hire_sim::ridge::cross_validated_ridge;
use hire_sim::testing::{dataset_config, parts};
use hire_sim::{Sim, TaskKind, Truth};
use nalgebra::DMatrix;

fn env_usize(key: &str, default: usize) -> anyhow::Result<usize> {
    match std::env::var(key) {
        Ok(v) => v
            .parse()
            .map_err(|e| anyhow::anyhow!("{key}={v}: not a whole number ({e})")),
        Err(_) => Ok(default),
    }
}

fn report(name: &str, rows: &[(Vec<f64>, [f64; 2], usize)]) {
    let n = rows.len();
    if n < 10 {
        println!("{name}: {n} frames, too few");
        return;
    }
    let p = rows[0].0.len();
    let x = DMatrix::from_fn(n, p, |i, j| rows[i].0[j]);
    let y = DMatrix::from_fn(n, 2, |i, j| rows[i].1[j] * 1e3);
    let groups: Vec<usize> = rows.iter().map(|r| r.2).collect();
    let alphas = [1e-4, 1e-3, 1e-2, 1e-1, 1.0];
    let rep = cross_validated_ridge(&x, &y, &groups, 5, &alphas);
    print!("{name} (x / y, mm): {rep}");
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(150);
    let seed: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(0);
    let mut cfg = hire_sim::dataset::DatasetConfig {
        record: RecordConfig {
            executor_image_stride: 0,
            ..Default::default()
        },
        ..dataset_config(n, seed)
    };
    let px = env_usize("IMAGE", cfg.sim.camera.width)?;
    cfg.sim.camera.width = px;
    cfg.sim.camera.height = px;
    println!("connector, {n} demos from seed {seed}, wrist view {px}×{px}");
    let eps = generate(TaskKind::Connector, &cfg, &parts)?;
    let nominal = {
        // The socket's nominal position: the mean over many scenes of its randomized pose.
        let mut s = [0.0; 2];
        let k = 400;
        for i in 0..k {
            let sim = Sim::new(TaskKind::Connector, 7_000_000 + i, cfg.sim.clone())?;
            if let Truth::Connector(t) = sim.truth() {
                s[0] += t.socket_xy[0] / k as f64;
                s[1] += t.socket_xy[1] / k as f64;
            }
        }
        s
    };
    let (mut home, mut approach) = (vec![], vec![]);
    for (e, ep) in eps.iter().enumerate() {
        let sim = Sim::new(TaskKind::Connector, ep.meta.seed, cfg.sim.clone())?;
        let Truth::Connector(t) = sim.truth() else {
            anyhow::bail!("episode {e}: not a connector scene")
        };
        for (i, r) in ep.reasoner.iter().enumerate() {
            if r.in_contact {
                break;
            }
            let Some(view) = r.obs.view("wrist") else {
                continue;
            };
            let feat: Vec<f64> = view.data.iter().map(|&v| v as f64).collect();
            let tcp = r.obs.tcp_pose.translation.vector;
            if i == 0 {
                home.push((
                    feat.clone(),
                    [t.socket_xy[0] - nominal[0], t.socket_xy[1] - nominal[1]],
                    e,
                ));
            }
            approach.push((feat, [t.socket_xy[0] - tcp.x, t.socket_xy[1] - tcp.y], e));
        }
    }
    report("home frame → socket offset from nominal", &home);
    report("approach frames → socket relative to the TCP", &approach);
    Ok(())
}
