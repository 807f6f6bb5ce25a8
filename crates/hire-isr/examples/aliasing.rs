//! Fig. 3-style check on the synthetic aliased task (`hire_isr::synthetic`): train the ISR
//! with ordered history, vision only, the current wrench, and a shuffled history on the same
//! episodes, then report balanced accuracy on held-out seeds, decoded from the predicted
//! chunks with `DecisionPoint::decode`.
//!
//! `cargo run --release -p hire-isr --example aliasing -- [steps] [train_episodes] [test_episodes] [seed]`

use candle_core::Device;
use hire_isr::data::IsrDataset;
use hire_isr::{
    evaluate_decisions, synthetic, IsrConfig, IsrModel, IsrReasoner, TrainConfig, Trainer,
};

fn main() -> anyhow::Result<()> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let steps = args.first().copied().unwrap_or(400);
    let n_train = args.get(1).copied().unwrap_or(120);
    let n_test = args.get(2).copied().unwrap_or(60);
    let seed = args.get(3).copied().unwrap_or(1) as u64;
    let train = IsrDataset::new(synthetic::episodes(n_train, 0));
    let test = IsrDataset::new(synthetic::episodes(n_test, 1_000_000));
    println!("train {} samples ({n_train} episodes), test {} samples ({n_test} held-out episodes), {steps} steps", train.len(), test.len());
    let shuffled =
        "type = \"shuffled\"\nseed = 11\ninner = { type = \"peak-preserving\", rate_hz = 25.0 }";
    let variants: [(&str, &str, Option<&str>); 4] = [
        ("vision-only", "none", None),
        ("current-wrench", "current-wrench", None),
        ("shuffled history", "force-perceiver", Some(shuffled)),
        ("ordered history", "force-perceiver", None),
    ];
    println!("| input | balanced accuracy | recall probe | recall retreat | train s |");
    println!("|---|---|---|---|---|");
    for (name, enc, resampler) in variants {
        let mut cfg = IsrConfig::tiny();
        cfg.seed = seed;
        if enc != "force-perceiver" {
            cfg = cfg.with_encoder(enc);
        }
        if let Some(r) = resampler {
            cfg.resampler = r.parse()?;
        }
        let norm = train.stats(&cfg);
        let model = IsrModel::new(&cfg, &norm, &Device::Cpu)?;
        let tc = TrainConfig {
            steps,
            batch_size: 32,
            lr: 1e-3,
            warmup_steps: 20,
            progress: false,
            seed,
            ..TrainConfig::default()
        };
        let t0 = std::time::Instant::now();
        let mut trainer = Trainer::new(model, tc)?;
        trainer.train(&train, None)?;
        let secs = t0.elapsed().as_secs_f64();
        let mut reasoner = IsrReasoner::new(trainer.into_model(), 3)?;
        let rep = evaluate_decisions(&mut reasoner, &test)?;
        let rec = |label: usize| {
            rep.per_class
                .iter()
                .filter(|((_, l), _)| *l == label)
                .map(|(_, (c, t))| *c as f64 / (*t).max(1) as f64)
                .next()
                .unwrap_or(0.0)
        };
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {secs:.1} |",
            rep.balanced_accuracy,
            rec(0),
            rec(1)
        );
    }
    Ok(())
}
