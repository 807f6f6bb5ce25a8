//! Which input tells an aliased decision's classes apart: the linear probe of
//! `hire_sim::probe` on each block of the vision + state features alone (one channel of one
//! view; TCP position, orientation, linear and angular twist, gripper), per decision family,
//! and for the most telling image block the pixels whose class means differ most.
//!
//! `cargo run --release -p hire-sim --example leak_blocks -- [task] [episodes] [seed]`
//! (defaults: latch, 20, 33; the expert's default settings, the sim's default sensors).

use hire_sim::dataset::generate;
use hire_sim::expert::RecordConfig;
use hire_sim::probe::{
    cross_validated_balanced_accuracy, states_by_family, vision_state_blocks,
    vision_state_features, ProbeConfig,
};
use hire_sim::testing::{dataset_config, parts};
use hire_sim::TaskKind;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let task: TaskKind = args.get(1).map_or("latch", |s| s.as_str()).parse()?;
    let n: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(20);
    let seed: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(33);
    let cfg = hire_sim::dataset::DatasetConfig {
        record: RecordConfig {
            executor_image_stride: 0,
            ..Default::default()
        },
        ..dataset_config(n, seed)
    };
    let eps = generate(task, &cfg, &parts)?;
    let by_family = states_by_family(&eps);
    for key in [
        "latch.final_angle_deg",
        "latch.final_drift_mm",
        "latch.final_tilt_deg",
    ] {
        let v: Vec<f64> = eps
            .iter()
            .filter_map(|e| e.meta.metrics.get(key).copied())
            .collect();
        if !v.is_empty() {
            let max = v.iter().copied().fold(f64::MIN, f64::max);
            println!(
                "{key}: mean {:.4}, max {max:.4}",
                v.iter().sum::<f64>() / v.len() as f64
            );
        }
    }
    let pc = ProbeConfig::default();
    for (fam, states) in by_family {
        let sample = |s: &(usize, usize)| &eps[s.0].reasoner[s.1];
        let y: Vec<usize> = states
            .iter()
            .map(|s| sample(s).decision.as_ref().map_or(0, |d| d.label))
            .collect();
        let groups: Vec<u64> = states.iter().map(|s| s.0 as u64).collect();
        let x: Vec<Vec<f64>> = states
            .iter()
            .map(|s| vision_state_features(sample(s)))
            .collect();
        let first = sample(&states[0]);
        let blocks = vision_state_blocks(first);
        let mut names = vec![];
        for v in &first.obs.views {
            for c in 0..v.channels {
                names.push(format!("{} ch{c}", v.name));
            }
        }
        names.extend(
            [
                "position",
                "orientation",
                "linear twist",
                "angular twist",
                "gripper",
            ]
            .map(String::from),
        );
        println!("{fam}: {} states of {} episodes", y.len(), n);
        let mut best: Option<(f64, usize)> = None;
        for (k, b) in blocks.iter().enumerate() {
            let xb: Vec<Vec<f64>> = x.iter().map(|r| r[b.clone()].to_vec()).collect();
            let one = std::iter::once(0..b.len()).collect::<Vec<_>>();
            let s =
                cross_validated_balanced_accuracy(&xb, &y, &groups, &one, &pc).unwrap_or(f64::NAN);
            println!("  {:<16} {s:.2}", names[k]);
            if k < blocks.len() - 5 && best.is_none_or(|(bs, _)| s > bs) {
                best = Some((s, k));
            }
        }
        // Within each episode, the TCP pose at its label-1 states relative to its label-0
        // states: a consistent offset is hidden from a probe of the absolute pose by the
        // scenes' spread, but shows in the views, which see the scene relative to the tool.
        let mut offsets = vec![];
        for e in 0..eps.len() {
            let pose = |l: usize| {
                states
                    .iter()
                    .zip(&y)
                    .filter(|(s, yl)| s.0 == e && **yl == l)
                    .map(|(s, _)| sample(s).obs.tcp_pose)
                    .next_back()
            };
            if let (Some(a), Some(b)) = (pose(0), pose(1)) {
                let d = a.inverse() * b;
                let t = d.translation.vector * 1e3;
                let yaw = d.rotation.euler_angles().2.to_degrees();
                offsets.push([t.x, t.y, t.z, yaw]);
            }
        }
        if !offsets.is_empty() {
            let k = offsets.len() as f64;
            let mean: Vec<f64> = (0..4)
                .map(|i| offsets.iter().map(|o| o[i]).sum::<f64>() / k)
                .collect();
            let sd: Vec<f64> = (0..4)
                .map(|i| {
                    (offsets
                        .iter()
                        .map(|o| (o[i] - mean[i]).powi(2))
                        .sum::<f64>()
                        / k)
                        .sqrt()
                })
                .collect();
            println!(
                "  label-1 TCP pose in the label-0 TCP frame, {} episodes: x {:+.2} ± {:.2} mm, y {:+.2} ± {:.2} mm, z {:+.2} ± {:.2} mm, yaw {:+.2} ± {:.2}°",
                offsets.len(), mean[0], sd[0], mean[1], sd[1], mean[2], sd[2], mean[3], sd[3]
            );
        }
        let Some((_, k)) = best else { continue };
        // Class means per pixel of the most telling image block.
        let b = &blocks[k];
        let mut mean = [vec![0.0; b.len()], vec![0.0; b.len()]];
        let mut count = [0.0f64; 2];
        for (r, l) in x.iter().zip(&y) {
            count[*l] += 1.0;
            for (m, v) in mean[*l].iter_mut().zip(&r[b.clone()]) {
                *m += v;
            }
        }
        let w = first.obs.views[k / first.obs.views[0].channels.max(1)].width;
        let mut diffs: Vec<(f64, usize)> = (0..b.len())
            .map(|i| {
                let d = mean[1][i] / count[1].max(1.0) - mean[0][i] / count[0].max(1.0);
                (d, i)
            })
            .collect();
        diffs.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
        println!(
            "  {}: largest class-mean differences (label 1 − label 0):",
            names[k]
        );
        for (d, i) in diffs.iter().take(12) {
            println!("    pixel (x {}, y {}): {d:+.4}", i % w, i / w);
        }
        // The two class means and their difference as text (rows = image y).
        let shade = |v: f64| {
            let ramp = b" .:-=+*#%@";
            ramp[((v.clamp(0.0, 1.0) * 9.0).round()) as usize] as char
        };
        let signed = |v: f64| match v {
            v if v > 0.05 => '+',
            v if v < -0.05 => '-',
            _ => '.',
        };
        // One episode's pair: its last label-0 and last label-1 state.
        if let Ok(e) = std::env::var("LEAK_EPISODE").map(|v| v.parse::<usize>().unwrap_or(0)) {
            let pick = |l: usize| {
                states
                    .iter()
                    .zip(&y)
                    .filter(|(s, yl)| s.0 == e && **yl == l)
                    .map(|(s, _)| &x[states.iter().position(|t| t == s).unwrap_or(0)])
                    .next_back()
            };
            if let (Some(a), Some(c)) = (pick(0), pick(1)) {
                println!("  episode {e}: label 0 | label 1 | difference (beyond 0.02)");
                for yy in 0..b.len() / w {
                    let row = |v: &dyn Fn(usize) -> char| {
                        (0..w)
                            .map(|xx| v(b.start + yy * w + xx))
                            .collect::<String>()
                    };
                    let d = |i: usize| match c[i] - a[i] {
                        v if v > 0.02 => '+',
                        v if v < -0.02 => '-',
                        _ => '.',
                    };
                    println!(
                        "  {} | {} | {}",
                        row(&|i| shade(a[i])),
                        row(&|i| shade(c[i])),
                        row(&d)
                    );
                }
            }
        }
        println!("  label 0 mean | label 1 mean | difference (+/- beyond 0.05)");
        for yy in 0..b.len() / w {
            let row =
                |f: &dyn Fn(usize) -> char| (0..w).map(|xx| f(yy * w + xx)).collect::<String>();
            let m0 = |i: usize| shade(mean[0][i] / count[0].max(1.0));
            let m1 = |i: usize| shade(mean[1][i] / count[1].max(1.0));
            let d =
                |i: usize| signed(mean[1][i] / count[1].max(1.0) - mean[0][i] / count[0].max(1.0));
            println!("  {} | {} | {}", row(&m0), row(&m1), row(&d));
        }
    }
    Ok(())
}
