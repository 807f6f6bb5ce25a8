//! The per-step training losses of a seeded ISR run, one line per step (`step loss flow
//! forecast grad_norm`), to compare two builds of the training code: same seed, same data,
//! the curves must agree within float tolerance.
//!
//! `cargo run --release -p hire-isr --example isr_loss_curve -- [tiny|default] [steps] [batch] > curve.txt`
//!
//! `tiny` is [`IsrConfig::tiny`] on synthetic episodes; `default` is the default-size ISR
//! (500 history bins) on the benchmark's training set.

use candle_core::Device;
use hire_isr::{perf, synthetic, IsrConfig, IsrDataset, IsrModel, TrainConfig, Trainer};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let which = args.first().map(String::as_str).unwrap_or("tiny");
    let steps: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(300);
    let batch: usize = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(16);
    let (cfg, data) = match which {
        "tiny" => (
            IsrConfig::tiny(),
            IsrDataset::new(synthetic::episodes(12, 3)),
        ),
        "default" => (IsrConfig::default(), perf::default_size_dataset(12)),
        other => anyhow::bail!("unknown config `{other}`: use `tiny` or `default`"),
    };
    let norm = data.stats(&cfg);
    let model = IsrModel::new(&cfg, &norm, &Device::Cpu)?;
    let tc = TrainConfig {
        steps,
        batch_size: batch,
        warmup_steps: 20,
        seed: 7,
        progress: false,
        ..TrainConfig::default()
    };
    let mut tr = Trainer::new(model, tc)?;
    for _ in 0..steps {
        let l = tr.train_step(&data)?;
        println!(
            "{} {:.7e} {:.7e} {:.7e} {:.7e}",
            l.step, l.loss, l.flow, l.forecast, l.grad_norm
        );
    }
    Ok(())
}
