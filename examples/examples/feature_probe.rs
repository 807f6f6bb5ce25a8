//! Whether a trained ISR's features locate where the tool must first touch down as precisely
//! as the raw pixels do. The cross-validated ridge regression of `hire_sim::ridge` (folds by
//! episode) maps each feature set to that point relative to the TCP (world x, y, mm) over the
//! free-space frames of demos before their first contact. The point, from the simulator's
//! truth: the connector's hole axis, the latch finger's start position beside the arm (on the
//! contact circle at `start_phi`), the transparent object's axis.
//! - the raw views (every view the task records, depth and intensity), what `hire-sim`'s
//!   `aim_probe` measures for the connector;
//! - the CCE (the masked mean of the final prefix features, `D` values);
//! - every final prefix token, concatenated (what the action expert attends to).
//!
//! If the pixels resolve the socket and the prefix does not, the backbone loses it; if the
//! prefix resolves it too, the loss is between the prefix and the chunks.
//!
//! `cargo run --release -p hire-examples --example feature_probe -- <checkpoint> <demo-dir> [episodes] [min-s-before-contact]`
//! (`session-15/feature-probe-connector-s0.txt` in `results/standard-sweep/` is its output).
//! (`<checkpoint>`: a cell's checkpoint dir, holding `isr/`; default 100 episodes; with
//! `min-s-before-contact`, only the frames at least that long before the first contact, e.g. 3
//! for the approach from home, where the expert's aim is set).

use anyhow::{Context, Result};
use candle_core::Device;
use hire_sim::ridge::cross_validated_ridge;
use hire_sim::{Sim, TaskKind};
use nalgebra::DMatrix;
use std::path::Path;

fn main() -> Result<()> {
    let a: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        a.len() >= 3,
        "usage: feature_probe <checkpoint> <demo-dir> [episodes] [min-s-before-contact]"
    );
    let episodes: usize = a.get(3).map(|s| s.parse()).transpose()?.unwrap_or(100);
    let min_before: f64 = a.get(4).map(|s| s.parse()).transpose()?.unwrap_or(0.0);
    let dev = Device::Cpu;
    let (model, _) = hire_isr::checkpoint::load(&Path::new(&a[1]).join("isr"), None, &dev)
        .with_context(|| format!("ISR checkpoint in {}", a[1]))?;
    let resampler = model.config().build_resampler()?;
    let (manifest, eps) = hire_sim::dataset::read_dataset(Path::new(&a[2]))
        .with_context(|| format!("demos {}", a[2]))?;
    let task: TaskKind = manifest.task.parse()?;
    let (mut pixels, mut cce, mut tokens, mut target, mut groups) =
        (vec![], vec![], vec![], vec![], vec![]);
    for (e, ep) in eps.iter().take(episodes).enumerate() {
        let sim = Sim::new(task, ep.meta.seed, manifest.config.sim.clone())?;
        let aim = sim.truth().touch_down_xy();
        let log = ep.wrench_log();
        let onset = ep.reasoner.iter().find(|r| r.in_contact).map(|r| r.obs.t);
        for r in &ep.reasoner {
            if r.in_contact {
                break;
            }
            let before = onset.map_or(f64::INFINITY, |t| r.obs.t.secs_until(t));
            if r.obs.views.is_empty() || before < min_before {
                continue;
            }
            let (hist, inputs) = hire_isr::reasoner::decision_inputs(
                resampler.as_ref(),
                model.config(),
                &r.obs,
                &log,
                &dev,
            )?;
            let (_, prefix) = model.encode(&hist, &inputs, false)?;
            let c: Vec<f32> = hire_isr::IsrModel::cce(&prefix)?.flatten_all()?.to_vec1()?;
            let f: Vec<f32> = prefix.features.flatten_all()?.to_vec1()?;
            pixels.push(
                r.obs
                    .views
                    .iter()
                    .flat_map(|v| v.data.iter().map(|&x| x as f64))
                    .collect::<Vec<_>>(),
            );
            cce.push(c.iter().map(|&v| v as f64).collect::<Vec<_>>());
            tokens.push(f.iter().map(|&v| v as f64).collect::<Vec<_>>());
            let tcp = r.obs.tcp_pose.translation.vector;
            target.push([(aim[0] - tcp.x) * 1e3, (aim[1] - tcp.y) * 1e3]);
            groups.push(e);
        }
    }
    let n = target.len();
    anyhow::ensure!(n >= 10, "{n} free-space frames: too few");
    let y = DMatrix::from_fn(n, 2, |i, j| target[i][j]);
    let alphas = [1e-4, 1e-3, 1e-2, 1e-1, 1.0];
    println!(
        "{task}, {} demos of {}, ISR of {}: the touch-down point relative to the TCP (x / y, mm)",
        episodes.min(eps.len()),
        a[2],
        a[1]
    );
    for (name, rows) in [
        ("raw views", &pixels),
        ("CCE", &cce),
        ("prefix tokens", &tokens),
    ] {
        let p = rows[0].len();
        let x = DMatrix::from_fn(n, p, |i, j| rows[i][j]);
        let rep = cross_validated_ridge(&x, &y, &groups, 5, &alphas);
        print!("{name} ({p} features): {rep}");
    }
    Ok(())
}
