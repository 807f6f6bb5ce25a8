//! Criterion benchmarks of the default-size ISR: one decision (batch 1) and one training step
//! (batch 32). Set `RAYON_NUM_THREADS=1` for the decision (its latency target is for one core: docs/architecture.md#performance).

use candle_core::Device;
use criterion::{criterion_group, criterion_main, Criterion};
use hire_core::{Instant, Reasoner};
use hire_isr::{perf, IsrConfig, IsrModel, IsrReasoner, TrainConfig, Trainer};

fn bench(c: &mut Criterion) {
    let cfg = IsrConfig::default();
    let data = perf::default_size_dataset(6);
    let norm = data.stats(&cfg);
    let mut r = IsrReasoner::new(IsrModel::new(&cfg, &norm, &Device::Cpu).unwrap(), 0).unwrap();
    let log = perf::wrench_log(30.0, 1);
    let obs = perf::observation(Instant::from_secs_f64(25.0), 2);
    c.bench_function("isr_decision_default", |b| {
        b.iter(|| r.reason(&obs, &log).unwrap())
    });
    let tc = TrainConfig {
        steps: usize::MAX,
        batch_size: 32,
        progress: false,
        ..TrainConfig::default()
    };
    let mut t = Trainer::new(IsrModel::new(&cfg, &norm, &Device::Cpu).unwrap(), tc).unwrap();
    let mut g = c.benchmark_group("isr_train");
    g.sample_size(10);
    g.bench_function("step_b32_default", |b| {
        b.iter(|| t.train_step(&data).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
