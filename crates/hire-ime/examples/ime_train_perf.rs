//! IME network training speed at the default size (`ImeNetConfig::default()`, transverse
//! dimension 2): one train step at batch 32 = forward (small CNN, GRU over the 25-step history,
//! FiLM heads) + the IME loss + backward + global-norm clip + AdamW, on fixed random inputs (the
//! PyTorch reference `bench/reference/ime_reference.py` times the same).
//!
//! `cargo run --release -p hire-ime --example ime_train_perf -- [threads] [steps] [curve]`
//! (with `curve`, prints every step's loss instead of the timing: the inputs are seeded, so two
//! builds of the training code give comparable loss curves).

use candle_core::{DType, Device, Tensor};
use hire_core::train::{named_vars, CosineForm, DecayFilter, Stepper, WarmupCosine};
use hire_ime::network::loss::{ime_loss, ImeTargetTensors};
use hire_ime::network::{train, ImeNetConfig, ImeTrainConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A seeded tensor of uniform values in `[lo, hi)`.
fn uniform(rng: &mut ChaCha8Rng, shape: &[usize], lo: f32, hi: f32) -> candle_core::Result<Tensor> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(lo..hi)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let threads = args.first().copied().unwrap_or(1);
    let steps = args.get(1).copied().unwrap_or(50);
    let curve = std::env::args().any(|a| a == "curve");
    std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    let cfg = ImeNetConfig::default();
    let tc = ImeTrainConfig::default();
    let dev = Device::Cpu;
    let model = train::build(&cfg, 0, &dev)?;
    let b = tc.batch_size;
    let s = cfg.image_size;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let r = &mut rng;
    let img = uniform(r, &[b, cfg.image_channels, s, s], 0.0, 1.0)?;
    let hist = uniform(r, &[b, cfg.history_steps, 12], -1.5, 1.5)?;
    let cce = uniform(r, &[b, cfg.cce_dim], -1.5, 1.5)?;
    let tgt = ImeTargetTensors {
        rho: uniform(r, &[b, 1], -1.5, 1.5)?,
        delta_perp: Some(uniform(r, &[b, cfg.transverse_dim], -1.5, 1.5)?),
        w_ref: uniform(r, &[b, 6], -1.5, 1.5)?,
        s: uniform(r, &[b, 6], 0.0, 1.0)?
            .ge(0.5)?
            .to_dtype(DType::F32)?,
        release: None,
    };
    let schedule = WarmupCosine {
        peak: tc.lr,
        warmup: tc.warmup,
        total: steps + 5,
        floor: 0.1,
        form: CosineForm::Scaled,
    };
    let mut stepper = Stepper::new(
        named_vars(&model.varmap),
        schedule,
        tc.weight_decay,
        DecayFilter::All,
        tc.grad_clip,
    )?;
    let mut ts = Vec::with_capacity(steps);
    for i in 0..steps + 5 {
        let t0 = std::time::Instant::now();
        let out = model.net.forward(&img, &hist, &cce)?;
        let loss = ime_loss(&out, &tgt, &tc.loss)?;
        let st = stepper.apply(&loss.total, "IME training")?;
        if curve {
            println!(
                "{i} {:.7e} {:.7e} {:.7e} {:.7e}",
                st.loss, 0.0, 0.0, st.grad_norm
            );
        }
        if i >= 5 {
            ts.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    ts.sort_by(f64::total_cmp);
    if curve {
        return Ok(());
    }
    println!(
        "ime train step (batch {b}, {threads} threads, {steps} steps): median {:.2} ms, p99 {:.2} ms",
        ts[ts.len() / 2],
        ts[(ts.len() * 99 / 100).min(ts.len() - 1)]
    );
    Ok(())
}
