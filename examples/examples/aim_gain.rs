//! How much of the target's offset a trained reasoner's chunks follow, against the expert's, on
//! demos: the aim as a gain. For each free-space sample before a demo's first contact, the
//! last chunk waypoint relative to the TCP (world x, y) is regressed on the touch-down point's
//! offset from its mean over the demos (`Truth::touch_down_xy`: the socket, the latch finger's
//! start point, the object), once for the expert's chunk and once for the reasoner's (the mean
//! of `samples` draws). A gain of 1 follows the target as the expert does; 0 ignores it (lands
//! where the target usually is). Grouped by the time left before the first contact, so the
//! phase where the aim is lost shows.
//!
//! `cargo run --release -p hire-examples --example aim_gain -- <method> <checkpoint> <demo-dir> [episodes] [samples]`
//! (defaults: 100 episodes, 4 draws per sample; configs from `configs/`).

use anyhow::{Context, Result};
use hire_bench::config::Experiment;
use hire_sim::{Sim, TaskKind};
use std::path::Path;

/// Upper edges of the time-before-contact groups (s).
const GROUPS: [f64; 4] = [0.5, 1.5, 3.0, f64::INFINITY];

struct Row {
    group: usize,
    offset: [f64; 2],
    expert: [f64; 2],
    policy: [f64; 2],
}

fn main() -> Result<()> {
    let a: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        a.len() >= 4,
        "usage: aim_gain <method> <checkpoint> <demo-dir> [episodes] [samples]"
    );
    let episodes: usize = a.get(4).map(|s| s.parse()).transpose()?.unwrap_or(100);
    let draws: usize = a.get(5).map(|s| s.parse()).transpose()?.unwrap_or(4).max(1);
    hire_bench::link_plugins();
    let exp = Experiment::new("configs");
    let cfg = exp.method(&a[1], None)?;
    let (manifest, eps) = hire_sim::dataset::read_dataset(Path::new(&a[3]))
        .with_context(|| format!("demos {}", a[3]))?;
    let task: TaskKind = manifest.task.parse()?;
    let mut policy =
        hire_bench::sim_pipeline::load_policy(&cfg, &manifest.task, 0, Path::new(&a[2]))?;
    let eps: Vec<_> = eps.into_iter().take(episodes).collect();
    let mut aims = Vec::with_capacity(eps.len());
    for ep in &eps {
        let sim = Sim::new(task, ep.meta.seed, manifest.config.sim.clone())?;
        aims.push(sim.truth().touch_down_xy());
    }
    let n_eps = aims.len().max(1) as f64;
    let mean = [0, 1].map(|k| aims.iter().map(|p| p[k]).sum::<f64>() / n_eps);
    let data = hire_isr::IsrDataset::new(eps);
    let mut rows = vec![];
    for i in 0..data.len() {
        let (Some((s, log)), Some((e, _))) = (data.sample(i), data.position(i)) else {
            continue;
        };
        let ep = &data.episodes()[e];
        let Some(onset) = ep.reasoner.iter().find(|r| r.in_contact).map(|r| r.obs.t) else {
            continue;
        };
        let (Some(target), false) = (s.target.actions.last(), s.in_contact) else {
            continue;
        };
        let left = s.obs.t.secs_until(onset);
        if left < 0.0 {
            continue;
        }
        let Some(group) = GROUPS.iter().position(|&g| left < g) else {
            continue;
        };
        let tcp = s.obs.tcp_pose.translation.vector;
        let mut p = [0.0; 2];
        for _ in 0..draws {
            let out = policy.reasoner.reason(&s.obs, log)?;
            let last = out.chunk.actions.last().context("an empty chunk")?;
            let v = last.tcp_target.translation.vector - tcp;
            p[0] += v.x / draws as f64;
            p[1] += v.y / draws as f64;
        }
        let t = target.tcp_target.translation.vector - tcp;
        rows.push(Row {
            group,
            offset: [aims[e][0] - mean[0], aims[e][1] - mean[1]],
            expert: [t.x, t.y],
            policy: p,
        });
    }
    println!(
        "{task}, {} demos of {}, reasoner of {} ({draws} draws per sample)",
        data.episodes().len(),
        a[3],
        a[2]
    );
    println!("before contact | n | x: expert gain, policy gain, ratio | y: expert, policy, ratio | median |policy - expert| (mm)");
    for (g, edge) in GROUPS.iter().enumerate() {
        let rs: Vec<&Row> = rows.iter().filter(|r| r.group == g).collect();
        if rs.len() < 3 {
            continue;
        }
        let lo = if g == 0 { 0.0 } else { GROUPS[g - 1] };
        let mut line = format!("{lo:.1}-{edge:.1} s | {}", rs.len());
        for k in 0..2 {
            let x: Vec<f64> = rs.iter().map(|r| r.offset[k]).collect();
            let ge = slope(&x, &rs.iter().map(|r| r.expert[k]).collect::<Vec<_>>());
            let gp = slope(&x, &rs.iter().map(|r| r.policy[k]).collect::<Vec<_>>());
            line += &format!(" | {ge:.2}, {gp:.2}, {:.2}", gp / ge);
        }
        let mut d: Vec<f64> = rs
            .iter()
            .map(|r| 1e3 * (r.policy[0] - r.expert[0]).hypot(r.policy[1] - r.expert[1]))
            .collect();
        d.sort_by(f64::total_cmp);
        line += &format!(" | {:.2}", d[d.len() / 2]);
        println!("{line}");
    }
    Ok(())
}

/// The least-squares slope of `y` on `x` (with an intercept); 0 when `x` does not vary.
fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|v| (v - mx) * (v - mx)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}
