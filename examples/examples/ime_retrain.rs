//! The executor probe: retrain a HIRE checkpoint's IME from scratch with its ISR held fixed, on
//! the demos and (optionally) the expert-labelled dirs of an expert-in-the-loop run, so that
//! executor settings (steps, the release head, ...) can be compared on one reasoner at the
//! IME's cost (tens of milliseconds a step) instead of a whole cell's.
//!
//! `cargo run --release -p hire-examples --example ime_retrain -- <task> <checkpoint> <out> <ime-steps> <demo-dir> [labelled-dir ...]`
//!
//! - `<checkpoint>`: a trained HIRE checkpoint dir (`isr/` and `ime/`); its `isr/` is copied
//!   to `<out>/isr` unchanged and `<out>/ime` is trained anew (an existing `<out>/ime`
//!   resumes, as every trainer does).
//! - The method config is `hire` from `IME_RETRAIN_CONFIGS` (default `configs`) with the
//!   ablation or variant `IME_RETRAIN_ABLATION` (e.g. `learned-release`), which must not change
//!   the ISR; the seed is `IME_RETRAIN_SEED` (default 0).
//! - The training set is the one the `dagger` protocol aggregates
//!   ([`hire_bench::sim_pipeline::aggregated_episodes`]).
//!
//! Evaluate `<out>` like any checkpoint: `hire-bench episode --checkpoint <out> ...`.

use anyhow::{ensure, Context, Result};
use hire_bench::config::Experiment;
use std::path::{Path, PathBuf};

/// The ISR's optimizer steps stored in a checkpoint's `isr/config.toml` (`[train] step`).
fn isr_step(isr: &Path) -> Result<u64> {
    let file = isr.join("config.toml");
    let text = std::fs::read_to_string(&file).with_context(|| format!("{}", file.display()))?;
    let doc: toml::Table = toml::from_str(&text).with_context(|| format!("{}", file.display()))?;
    doc.get("train")
        .and_then(|t| t.get("step"))
        .and_then(|s| s.as_integer())
        .map(|s| s as u64)
        .with_context(|| {
            format!(
                "{}: no `[train] step` (a checkpoint saved for inference only cannot be probed)",
                file.display()
            )
        })
}

fn main() -> Result<()> {
    let a: Vec<String> = std::env::args().collect();
    ensure!(
        a.len() >= 6,
        "usage: ime_retrain <task> <checkpoint> <out> <ime-steps> <demo-dir> [labelled-dir ...]"
    );
    hire_bench::link_plugins();
    let configs = std::env::var("IME_RETRAIN_CONFIGS").unwrap_or_else(|_| "configs".into());
    let ablation = std::env::var("IME_RETRAIN_ABLATION").ok();
    let seed: u64 = match std::env::var("IME_RETRAIN_SEED") {
        Ok(s) => s
            .parse()
            .with_context(|| format!("IME_RETRAIN_SEED = {s:?}"))?,
        Err(_) => 0,
    };
    let (task, checkpoint, out) = (&a[1], Path::new(&a[2]), Path::new(&a[3]));
    let ime_steps: u64 = a[4]
        .parse()
        .with_context(|| format!("<ime-steps> = {:?}", a[4]))?;
    ensure!(ime_steps > 0, "<ime-steps> must be at least 1");
    let (demos, labelled) = (
        Path::new(&a[5]),
        a[6..].iter().map(PathBuf::from).collect::<Vec<_>>(),
    );

    let mut cfg = Experiment::new(&configs).method("hire", ablation.as_deref())?;
    // All but a token share of the budget to the IME; the ISR, already past its share, resumes
    // at its stored step and takes none.
    cfg.train.executor_share = 0.9;
    let total = (ime_steps as f64 / 0.9).ceil() as u64;
    let (isr_steps, got) = hire_bench::method::budget(&cfg, total).split();
    let have = isr_step(&checkpoint.join("isr"))?;
    ensure!(
        isr_steps as u64 <= have,
        "the ISR of {} has {have} steps; probing {ime_steps} IME steps would train it further \
         (to {isr_steps}): give fewer IME steps",
        checkpoint.display()
    );

    let isr_out = out.join("isr");
    std::fs::create_dir_all(&isr_out).with_context(|| format!("{}", isr_out.display()))?;
    for f in ["config.toml", "model.safetensors", "optimizer.safetensors"] {
        let from = checkpoint.join("isr").join(f);
        std::fs::copy(&from, isr_out.join(f)).with_context(|| format!("{}", from.display()))?;
    }
    let episodes = hire_bench::sim_pipeline::aggregated_episodes(demos, &labelled)?;
    eprintln!(
        "ime_retrain: {} episodes ({} labelled dirs), {got} IME steps, ISR fixed at {have} steps",
        episodes.len(),
        labelled.len()
    );
    hire_bench::method::train(&cfg, task, seed, total, &episodes, out, true)?;
    // The copied ISR was re-saved with its (unchanged) weights; say what made the probe.
    let note = format!(
        "ime_retrain: IME {got} steps, seed {seed}, ablation {}, configs {configs}\nisr from {}\ndemos {}\nlabelled {}\n",
        ablation.as_deref().unwrap_or("none"),
        checkpoint.display(),
        demos.display(),
        labelled.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" ")
    );
    std::fs::write(out.join("PROBE.txt"), note)?;
    Ok(())
}
