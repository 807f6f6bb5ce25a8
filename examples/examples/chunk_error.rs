//! How far a trained reasoner's action chunks land from the expert's on held-out demos: the
//! position error of the last chunk waypoint (m), over free-space samples, by stage; and, when
//! the reasoner has the next-contact head (`contact_weight > 0`), that head's error against
//! where each held-out demo's next contact began.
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
    for (k, v) in by_stage {
        let n = v.len();
        let (median, p90) = median_p90_mm(v);
        println!("{k} | {n} | {median:.1} | {p90:.1}");
    }
    contact_head_error(std::path::Path::new(&a[2]), &data)
}

/// The next-contact head's position error on the free-space samples with a contact ahead, if
/// the checkpoint's reasoner is an ISR with that head.
fn contact_head_error(checkpoint: &std::path::Path, data: &hire_isr::IsrDataset) -> Result<()> {
    let dev = candle_core::Device::Cpu;
    let Ok((model, _)) = hire_isr::checkpoint::load(&checkpoint.join("isr"), None, &dev) else {
        return Ok(());
    };
    let resampler = model.config().build_resampler()?;
    let (mut err, mut lateral) = (vec![], vec![]);
    for i in 0..data.len() {
        let (Some((s, log)), Some((e, _))) = (data.sample(i), data.position(i)) else {
            continue;
        };
        let Some(truth) = hire_isr::data::next_contact(&data.episodes()[e], s) else {
            continue;
        };
        let (hist, inputs) = hire_isr::reasoner::decision_inputs(
            resampler.as_ref(),
            model.config(),
            &s.obs,
            log,
            &dev,
        )?;
        let Some(p) = model.predict_contact(&hist, &inputs)? else {
            return Ok(());
        };
        let p: Vec<f32> = p.flatten_all()?.to_vec1()?;
        let d: Vec<f64> = (0..3).map(|k| p[k] as f64 - truth[k]).collect();
        err.push((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt());
        lateral.push((d[0] * d[0] + d[1] * d[1]).sqrt());
    }
    for (name, v) in [("3-D", err), ("lateral (x, y)", lateral)] {
        if v.is_empty() {
            continue;
        }
        let n = v.len();
        let (median, p90) = median_p90_mm(v);
        println!("next-contact head, {name}: n {n} | median {median:.1} mm | p90 {p90:.1} mm");
    }
    Ok(())
}

/// Median and 90th percentile of errors in m, in mm (`v` non-empty).
fn median_p90_mm(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (1e3 * v[v.len() / 2], 1e3 * v[v.len() * 9 / 10])
}
