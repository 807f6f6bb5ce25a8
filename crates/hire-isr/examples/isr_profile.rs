//! Per-stage timing of one default-size ISR decision (development aid).
//!
//! `RAYON_NUM_THREADS=1 cargo run -p hire-isr --example isr_profile`

use candle_core::{Device, Tensor};
use hire_core::{HistoryTensors, Instant};
use hire_isr::backbone::{ObsEncoding, PrefixInputs};
use hire_isr::{perf, IsrConfig, IsrModel};

fn time<T>(name: &str, n: usize, mut f: impl FnMut() -> T) -> T {
    let mut out = f();
    let t0 = std::time::Instant::now();
    for _ in 0..n {
        out = f();
    }
    println!(
        "{name:<28} {:8.3} ms",
        t0.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    out
}

fn main() -> anyhow::Result<()> {
    let cfg = IsrConfig::default();
    let model = IsrModel::new(&cfg, &Default::default(), &Device::Cpu)?;
    let r = cfg.build_resampler()?;
    let log = perf::wrench_log(30.0, 1);
    let obs = perf::observation(Instant::from_secs_f64(25.0), 2);
    let h = time("resample", 20, || r.resample(&log, obs.t, cfg.window()));
    let ht = time("history tensors", 20, || {
        HistoryTensors::from_histories(&[&h], &Device::Cpu).unwrap()
    });
    let enc = time("tokenize obs", 20, || {
        ObsEncoding::from_observation(&obs, &cfg.obs).unwrap()
    });
    let inp = time("prefix inputs", 20, || {
        PrefixInputs::from_encodings(&[&enc], &Device::Cpu).unwrap()
    });
    let tokens = time("encoder forward", 20, || {
        model.encoder().forward(&ht, false).unwrap()
    });
    let _ = tokens;
    let (_, prefix) = time("encoder + backbone", 20, || {
        model.encode(&ht, &inp, false).unwrap()
    });
    let kv = time("prefix kv", 20, || {
        model.expert().prefix_kv(&prefix).unwrap()
    });
    let eps = Tensor::zeros((1, 10, 7), candle_core::DType::F32, &Device::Cpu)?;
    let tau = Tensor::ones(1, candle_core::DType::F32, &Device::Cpu)?;
    time("expert velocity (1 step)", 20, || {
        model.expert().velocity(&eps, &tau, &kv).unwrap()
    });
    time("full act", 20, || model.act(&ht, &inp, &eps).unwrap());

    let data = perf::default_size_dataset(6);
    let idx: Vec<usize> = (0..32).map(|i| i % data.len()).collect();
    let batch = time("train: batch build b32", 3, || {
        data.batch(&idx, &cfg, r.as_ref(), model.norm(), &Device::Cpu)
            .unwrap()
    });
    let tr = hire_isr::Trainer::new(
        IsrModel::new(&cfg, &Default::default(), &Device::Cpu)?,
        Default::default(),
    )?;
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let noise = tr.noise(&mut rng, 32)?;
    let (toks, pre) = time("train: encoder+backbone fwd", 3, || {
        tr.model()
            .encode(&batch.history, &batch.inputs, true)
            .unwrap()
    });
    let _ = (toks, pre);
    time("train: encoder fwd", 3, || {
        tr.model().encoder().forward(&batch.history, true).unwrap()
    });
    let l = time("train: loss fwd", 3, || {
        tr.model().loss(&batch, &noise).unwrap()
    });
    time("train: backward", 3, || l.total.backward().unwrap());
    let enc_out = tr.model().encoder().forward(&batch.history, true)?;
    time("train: encoder backward", 3, || {
        enc_out.sum_all().unwrap().backward().unwrap()
    });
    Ok(())
}
