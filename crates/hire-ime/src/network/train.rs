//! Training the IME network: AdamW, linear warm-up then cosine decay, global gradient-norm
//! clipping, seeded initialization and batches, atomic checkpoints and resume.
//!
//! Reproducibility: the initial weights come from a seeded generator (candle's CPU generator
//! cannot be seeded), and the batch of step `k` depends only on `(seed, k)`, so a resumed run
//! sees the same batches as an uninterrupted one. The loop, AdamW, clipping, schedule and
//! checkpoints are the training kit's ([`hire_core::train`]); the AdamW moments are saved with
//! each checkpoint, so a resumed run continues exactly as an uninterrupted one (a checkpoint
//! without them, written before they were saved, restarts the moments).

use super::checkpoint::{self, CheckpointMeta};
use super::config::{ImeNetConfig, ImeTrainConfig};
use super::dataset::ImeDataset;
use super::loss::ime_loss;
use super::model::ImeNet;
use super::NetError;
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use hire_core::train::{named_vars, CosineForm, DecayFilter, Stepper, WarmupCosine};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// The stream of the per-step random numbers (see [`hire_core::train::step_rng`]).
const STREAM: u64 = 0;

/// A built network with its parameter store.
pub struct ImeModel {
    /// The network.
    pub net: ImeNet,
    /// Its parameters (what checkpoints hold).
    pub varmap: VarMap,
}

/// Re-initialize every parameter from a seeded generator: weights uniform in `±1/√fan_in`
/// (PyTorch's default bound), biases zero. Each parameter draws from its own stream, seeded by
/// `(seed, name)`, so a head added by config (the release head) leaves every other
/// parameter's initial value as it was.
pub fn seeded_init(varmap: &VarMap, seed: u64) -> Result<(), NetError> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| NetError::Config("parameter store lock poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ hire_core::hash::fnv1a(name.as_bytes()));
        let var = &data[name];
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let values: Vec<f32> = if dims.len() == 1 && name.ends_with(".weight") {
            // A normalization layer's scale (GroupNorm): identity at init.
            vec![1.0; n]
        } else if dims.len() < 2 || name.contains("bias") {
            vec![0.0; n]
        } else {
            let fan_in: usize = dims[1..].iter().product();
            let b = 1.0 / (fan_in.max(1) as f32).sqrt();
            (0..n).map(|_| rng.random_range(-b..b)).collect()
        };
        let t = Tensor::from_vec(values, dims.as_slice(), var.device())?;
        var.set(&t)?;
    }
    Ok(())
}

/// Build a network on a fresh parameter store, seeded.
pub fn build(cfg: &ImeNetConfig, seed: u64, device: &Device) -> Result<ImeModel, NetError> {
    cfg.validate().map_err(NetError::Config)?;
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
    let net = ImeNet::new(cfg, vb)?;
    seeded_init(&varmap, seed)?;
    Ok(ImeModel { net, varmap })
}

/// Load a trained network from a checkpoint directory (config read from the checkpoint, or
/// checked against `expected`).
pub fn load(
    dir: &Path,
    expected: Option<&ImeNetConfig>,
    device: &Device,
) -> Result<(ImeModel, CheckpointMeta), NetError> {
    let meta = checkpoint::read_meta(dir)?;
    let cfg = expected.unwrap_or(&meta.net);
    let mut m = build(cfg, 0, device)?;
    let meta = checkpoint::load(dir, &mut m.varmap, Some(cfg))?;
    Ok((m, meta))
}

/// The learning-rate schedule: linear warm-up, then cosine decay to 10 % of `lr`.
pub fn schedule(cfg: &ImeTrainConfig) -> WarmupCosine {
    WarmupCosine {
        peak: cfg.lr,
        warmup: cfg.warmup,
        total: cfg.steps,
        floor: 0.1,
        form: CosineForm::Scaled,
    }
}

/// The learning rate at `step` (see [`schedule`]).
pub fn lr_at(cfg: &ImeTrainConfig, step: usize) -> f64 {
    schedule(cfg).lr_at(step)
}

/// What training returns.
pub struct TrainOutcome {
    /// The trained model.
    pub model: ImeModel,
    /// Total loss per step done in this run.
    pub losses: Vec<f32>,
    /// Steps done overall (including resumed ones).
    pub step: usize,
}

/// Whether [`train_ime`] continues the checkpoint in `dir` when training on data of
/// fingerprint `data` ([`ImeTrainConfig::data`]): there is one, and it was trained on the same
/// data (`None` resumes any).
pub fn resumes(dir: &Path, data: Option<&str>) -> bool {
    checkpoint::LAYOUT.exists(dir)
        && match data {
            None => true,
            Some(d) => checkpoint::read_meta(dir).is_ok_and(|m| m.data.as_deref() == Some(d)),
        }
}

/// Train on `ds`. With `ckpt_dir`, resumes from a checkpoint there if [`resumes`] says so (its
/// config must match) and writes one every `checkpoint_every` steps and at the end; a
/// checkpoint of other data is overwritten by the new training.
pub fn train_ime(
    ds: &ImeDataset,
    tcfg: &ImeTrainConfig,
    ckpt_dir: Option<&Path>,
    progress: bool,
) -> Result<TrainOutcome, NetError> {
    let device = Device::Cpu;
    let cfg = ds.config().clone();
    if ds.is_empty() {
        return Err(NetError::Input(
            "the IME dataset is empty: the demonstrations have no executor samples".into(),
        ));
    }
    if tcfg.batch_size == 0 {
        return Err(NetError::Config("`batch_size` must be at least 1".into()));
    }
    let mut model = build(&cfg, tcfg.seed, &device)?;
    let vars = named_vars(&model.varmap);
    let mut stepper = Stepper::new(
        vars.clone(),
        schedule(tcfg),
        tcfg.weight_decay,
        DecayFilter::All,
        tcfg.grad_clip,
    )?;
    let mut start = 0;
    if let Some(dir) = ckpt_dir.filter(|d| resumes(d, tcfg.data.as_deref())) {
        let meta = checkpoint::load(dir, &mut model.varmap, Some(&cfg))?;
        start = meta.step;
        let opt = dir.join(checkpoint::OPTIMIZER);
        if opt.exists() {
            stepper.optimizer_mut().load(&opt)?;
        }
        stepper.set_step(start);
    }
    let bar = hire_core::train::progress_bar("IME train", tcfg.steps, start, progress);
    let mut losses = Vec::new();
    // Weighted draws when the samples' weights differ (cumulative weights, binary search).
    let cum: Option<Vec<f64>> = (!ds.uniform()).then(|| {
        ds.samples()
            .iter()
            .scan(0.0, |acc, s| {
                *acc += s.weight as f64;
                Some(*acc)
            })
            .collect()
    });
    for step in start..tcfg.steps {
        let mut rng = hire_core::train::step_rng(tcfg.seed, step, STREAM);
        let idx: Vec<usize> = (0..tcfg.batch_size)
            .map(|_| match &cum {
                Some(c) => weighted_index(c, rng.random::<f64>()),
                None => rng.random_range(0..ds.len()),
            })
            .collect();
        let (img, hist, cce, tgt) = ds.batch(&idx, &device)?;
        let out = model.net.forward(&img, &hist, &cce)?;
        let loss = ime_loss(&out, &tgt, &tcfg.loss)?;
        let l = stepper.apply(&loss.total, "IME training")?.loss;
        losses.push(l);
        bar.set_message(format!("loss {l:.4}"));
        bar.inc(1);
        let done = step + 1;
        if let Some(dir) = ckpt_dir {
            if (tcfg.checkpoint_every > 0 && done % tcfg.checkpoint_every == 0)
                || done == tcfg.steps
            {
                let meta = CheckpointMeta {
                    format: 1,
                    step: done,
                    net: cfg.clone(),
                    data: tcfg.data.clone(),
                };
                checkpoint::LAYOUT.save(
                    dir,
                    &vars,
                    &[(checkpoint::OPTIMIZER, stepper.optimizer())],
                    &meta,
                )?;
            }
        }
    }
    bar.finish_and_clear();
    Ok(TrainOutcome {
        model,
        losses,
        step: tcfg.steps.max(start),
    })
}

/// The index whose cumulative-weight bin holds `u ∈ [0, 1)` of the total (`cum` non-decreasing,
/// non-empty); zero-weight samples are never drawn.
pub fn weighted_index(cum: &[f64], u: f64) -> usize {
    let total = cum.last().copied().unwrap_or(0.0);
    let x = u.clamp(0.0, 1.0) * total;
    cum.partition_point(|c| *c <= x)
        .min(cum.len().saturating_sub(1))
}
