//! ISR performance at the default size (docs/architecture.md#default-sizes, #performance): decision latency (batch 1,
//! encoder + backbone + 10 flow steps) with one thread, and training throughput (batch 32,
//! forward + backward + AdamW) with the threads given.
//!
//! `cargo run --release -p hire-isr --example isr_perf -- [decisions] [train_steps] [train_threads]`
//! (0 decisions skips the decision timing.)
//! (`RAYON_NUM_THREADS` is set by the example: 1 for decisions, `train_threads` for training.)

use candle_core::Device;
use hire_core::{Instant, Reasoner};
use hire_isr::perf;
use hire_isr::{IsrConfig, IsrModel, IsrReasoner, TrainConfig, Trainer};

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() -> anyhow::Result<()> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let decisions = args.first().copied().unwrap_or(300);
    let steps = args.get(1).copied().unwrap_or(20);
    let threads = args.get(2).copied().unwrap_or(2);
    // candle's elementwise barrier pool spins at its barriers: on a shared 2-core machine that
    // halves training throughput (measured 1.9 s vs 0.87 s per step), so elementwise ops run on
    // the calling thread and only matmuls use `threads` (set CANDLE_NUM_THREADS to override).
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    let cfg = IsrConfig::default();
    let data = perf::default_size_dataset(12);
    let norm = data.stats(&cfg);
    let model = IsrModel::new(&cfg, &norm, &Device::Cpu)?;
    println!(
        "default ISR: {} parameters, {} history bins",
        hire_isr::nn::num_params(model.varmap()),
        cfg.num_bins()?
    );

    if decisions > 0 {
        decide(model, decisions)?;
    }
    train(&cfg, &norm, &data, steps, threads)
}

/// Decision latency at batch 1 on one thread.
fn decide(model: IsrModel, decisions: usize) -> anyhow::Result<()> {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let mut r = IsrReasoner::new(model, 0)?;
    let log = perf::wrench_log(30.0, 1);
    let obs = perf::observation(Instant::from_secs_f64(25.0), 2);
    for _ in 0..20 {
        r.reason(&obs, &log)?;
    }
    let mut ts = Vec::with_capacity(decisions);
    for _ in 0..decisions {
        let t0 = std::time::Instant::now();
        let out = r.reason(&obs, &log)?;
        std::hint::black_box(out);
        ts.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let mean = ts.iter().sum::<f64>() / ts.len() as f64;
    println!(
        "decision latency (1 thread, batch 1, {decisions} runs): mean {mean:.2} ms, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        pct(&mut ts, 0.5),
        pct(&mut ts, 0.99),
        pct(&mut ts, 1.0)
    );
    Ok(())
}

/// Train-step time at batch 32 with `threads` matmul threads.
fn train(
    cfg: &IsrConfig,
    norm: &hire_isr::NormStats,
    data: &hire_isr::IsrDataset,
    steps: usize,
    threads: usize,
) -> anyhow::Result<()> {
    std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
    let model = IsrModel::new(cfg, norm, &Device::Cpu)?;
    let tc = TrainConfig {
        steps: steps + 3,
        batch_size: 32,
        progress: false,
        ..TrainConfig::default()
    };
    let mut tr = Trainer::new(model, tc)?;
    for _ in 0..3 {
        tr.train_step(data)?;
    }
    let mut st = Vec::new();
    for _ in 0..steps {
        let t0 = std::time::Instant::now();
        tr.train_step(data)?;
        st.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let med = pct(&mut st, 0.5);
    println!(
        "train step (batch 32, {threads} threads, {steps} steps, incl. batch building): median {med:.1} ms, p99 {:.1} ms → {:.0} samples/s",
        pct(&mut st, 0.99),
        32.0 / (med * 1e-3)
    );
    Ok(())
}
