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
    {
        let vm = candle_nn::VarMap::new();
        let vb = candle_nn::VarBuilder::from_varmap(&vm, candle_core::DType::F32, &Device::Cpu);
        let fp = hire_isr::ForcePerceiver::new(&Default::default(), vb, 128)?;
        time("train: perceiver features b32", 3, || {
            fp.features(&batch.history).unwrap()
        });
        let t = batch.history.t_rel.clone();
        time("train: sinusoidal b32", 3, || {
            hire_isr::nn::sinusoidal(&t, 8, 0.2, 40.0).unwrap()
        });
        let x = Tensor::randn(0f32, 1.0, (32, 500, 320), &Device::Cpu)?;
        let w = Tensor::randn(0f32, 1.0, (320, 64), &Device::Cpu)?;
        time("train: matmul 16000x320x64", 3, || {
            x.reshape((16000, 320)).unwrap().matmul(&w).unwrap()
        });
        let y = Tensor::randn(0f32, 1.0, (32, 500, 64), &Device::Cpu)?;
        time("train: pad+cat taps 64", 3, || {
            let xp = y.pad_with_zeros(1, 4, 0).unwrap();
            let taps: Vec<Tensor> = (0..5).map(|j| xp.narrow(1, j, 500).unwrap()).collect();
            Tensor::cat(&taps, candle_core::D::Minus1).unwrap()
        });
        time("train: gelu 1M", 3, || hire_isr::nn::gelu(&y).unwrap());
        let m = batch.history.mask.unsqueeze(2)?;
        time("train: mask mul 1M", 3, || y.broadcast_mul(&m).unwrap());
        time("train: split_heads_t 1M", 3, || {
            hire_isr::nn::split_heads_t(&y, 4).unwrap()
        });
        let grads = l.total.backward()?;
        let vars = hire_isr::nn::named_vars(tr.model().varmap());
        time("train: grad norm", 3, || {
            hire_isr::train::grad_norm(&grads, &vars).unwrap()
        });
        let mut opt = hire_isr::train::AdamW::new(vars.clone(), 0.01, hire_isr::train::DECAY)?;
        time("train: adamw step", 3, || {
            opt.step(&grads, 1e-4, 1.0).unwrap()
        });
    }
    Ok(())
}
