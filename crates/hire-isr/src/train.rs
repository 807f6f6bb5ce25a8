//! Training: AdamW with linear warm-up and cosine decay, global-norm gradient clipping,
//! seeded batches and noise, checkpoints with resume, a progress bar with the loss.
//!
//! Every step `s` draws its batch indices, flow noise `ε` and flow times `τ` from a ChaCha
//! stream seeded by `(seed, s)`, so a resumed run takes exactly the steps an uninterrupted
//! one would.

use crate::checkpoint::{self, TrainState};
use crate::data::IsrDataset;
use crate::expert::ACTION_DIM;
use crate::model::{FlowNoise, IsrConfig, IsrModel, Losses};
use crate::{Error, Result};
use candle_core::Tensor;
use hire_core::train::{CosineForm, DecayFilter, Stepper, WarmupCosine};
use hire_core::Resampler;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Beta, Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use hire_core::train::{grad_norm, AdamW};

/// Weight decay applies to the linear weights (`*.w`) only.
pub const DECAY: DecayFilter = DecayFilter::Suffix(".w");
/// The stream of the per-step random numbers (see [`hire_core::train::step_rng`]).
const STREAM: u64 = 1;

/// Training hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Total optimizer steps.
    pub steps: usize,
    /// Samples per step.
    pub batch_size: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Decoupled weight decay (on linear weights `*.w` only).
    pub weight_decay: f64,
    /// Linear warm-up steps.
    pub warmup_steps: usize,
    /// Final LR as a fraction of `lr` (cosine decay).
    pub min_lr_ratio: f64,
    /// Clip the global gradient norm to this (0 = off).
    pub grad_clip: f64,
    /// Seed of batches and noise.
    pub seed: u64,
    /// Save a checkpoint every this many steps (0 = only at the end).
    pub checkpoint_every: usize,
    /// Show a progress bar.
    pub progress: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 2000,
            batch_size: 32,
            lr: 3e-4,
            weight_decay: 0.01,
            warmup_steps: 100,
            min_lr_ratio: 0.1,
            grad_clip: 1.0,
            seed: 0,
            checkpoint_every: 0,
            progress: true,
        }
    }
}

impl TrainConfig {
    /// The learning-rate schedule.
    pub fn schedule(&self) -> WarmupCosine {
        WarmupCosine {
            peak: self.lr,
            warmup: self.warmup_steps,
            total: self.steps,
            floor: self.min_lr_ratio,
            form: CosineForm::Offset,
        }
    }

    /// Learning rate at step `s` (0-based).
    pub fn lr_at(&self, s: usize) -> f64 {
        self.schedule().lr_at(s)
    }
}

/// One step's record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLog {
    /// Step index (0-based).
    pub step: usize,
    /// Total loss.
    pub loss: f32,
    /// Flow loss.
    pub flow: f32,
    /// Forecast loss.
    pub forecast: f32,
    /// Next-contact loss (0 without the head).
    pub contact: f32,
    /// The chunk head's loss (0 without residual flow).
    pub mean: f32,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Factor the gradients were multiplied by (1 = not clipped).
    pub clip_scale: f64,
    /// Learning rate.
    pub lr: f64,
}

/// Flow-matching noise for a batch of `b`: `ε ~ N(0, I) [b, H, 7]`, `τ ~ Beta(α, β)` mapped to
/// `[0.001, 1]`, drawn from `rng` in that order.
pub fn flow_noise(
    rng: &mut ChaCha8Rng,
    b: usize,
    e: &crate::expert::ExpertConfig,
    device: &candle_core::Device,
) -> Result<FlowNoise> {
    let n = b * e.horizon * ACTION_DIM;
    let eps: Vec<f32> = (0..n)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    let beta = Beta::new(e.beta_alpha, e.beta_beta)
        .map_err(|x| Error::invalid("expert.beta_*", x.to_string()))?;
    let tau: Vec<f32> = (0..b)
        .map(|_| (beta.sample(rng) * 0.999 + 0.001) as f32)
        .collect();
    Ok(FlowNoise {
        eps: Tensor::from_vec(eps, (b, e.horizon, ACTION_DIM), device)?,
        tau: Tensor::from_vec(tau, b, device)?,
    })
}

/// Trains an [`IsrModel`] on an [`IsrDataset`].
pub struct Trainer {
    model: IsrModel,
    resampler: Box<dyn Resampler>,
    stepper: Stepper,
    cfg: TrainConfig,
}

impl Trainer {
    /// A trainer for a fresh model.
    pub fn new(model: IsrModel, cfg: TrainConfig) -> Result<Self> {
        if cfg.batch_size == 0 {
            return Err(Error::invalid("train.batch_size", "must be ≥ 1"));
        }
        let resampler = model.config().build_resampler()?;
        let vars = crate::nn::named_vars(model.varmap());
        let stepper = Stepper::new(vars, cfg.schedule(), cfg.weight_decay, DECAY, cfg.grad_clip)?;
        Ok(Trainer {
            model,
            resampler,
            stepper,
            cfg,
        })
    }

    /// Resume from a checkpoint directory written by [`Trainer::save`]; `expected` (if given)
    /// must match the stored model config. The training config is the stored one unless
    /// `cfg` is given (e.g. to extend `steps`).
    pub fn resume(
        dir: &Path,
        expected: Option<&IsrConfig>,
        cfg: Option<TrainConfig>,
        device: &candle_core::Device,
    ) -> Result<Self> {
        let (model, meta) = checkpoint::load(dir, expected, device)?;
        let state = meta.train.ok_or_else(|| {
            Error::checkpoint(
                dir.join(checkpoint::CONFIG_FILE),
                "has no [train] state: it was saved for inference only",
            )
        })?;
        let mut t = Trainer::new(model, cfg.unwrap_or(state.config))?;
        t.stepper
            .optimizer_mut()
            .load(&dir.join(checkpoint::OPTIMIZER_FILE))?;
        t.stepper.set_step(state.step);
        Ok(t)
    }

    /// Save model, training state and optimizer moments to `dir` (atomically per file).
    pub fn save(&self, dir: &Path) -> Result<()> {
        let st = TrainState {
            step: self.step(),
            config: self.cfg.clone(),
        };
        checkpoint::save(dir, &self.model, Some(st), Some(self.stepper.optimizer()))
    }

    /// The model.
    pub fn model(&self) -> &IsrModel {
        &self.model
    }
    /// Take the model out.
    pub fn into_model(self) -> IsrModel {
        self.model
    }
    /// Steps taken so far.
    pub fn step(&self) -> usize {
        self.stepper.step()
    }
    /// The training config.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// Flow noise for a batch of `b` (seeded).
    pub fn noise(&self, rng: &mut ChaCha8Rng, b: usize) -> Result<FlowNoise> {
        flow_noise(rng, b, &self.model.config().expert, self.model.device())
    }

    /// One optimizer step on dataset `data`.
    pub fn train_step(&mut self, data: &IsrDataset) -> Result<StepLog> {
        if data.is_empty() {
            return Err(Error::invalid(
                "dataset",
                "no reasoner samples with a target chunk",
            ));
        }
        let mut rng = hire_core::train::step_rng(self.cfg.seed, self.step(), STREAM);
        let idx: Vec<usize> = (0..self.cfg.batch_size)
            .map(|_| rng.random_range(0..data.len()))
            .collect();
        let batch = data.batch(
            &idx,
            self.model.config(),
            self.resampler.as_ref(),
            self.model.norm(),
            self.model.device(),
        )?;
        let noise = self.noise(&mut rng, idx.len())?;
        let losses: Losses = self.model.loss(&batch, &noise)?;
        let s = self.stepper.apply(&losses.total, "training")?;
        Ok(StepLog {
            step: s.step,
            loss: s.loss,
            flow: losses.flow,
            forecast: losses.forecast,
            contact: losses.contact,
            mean: losses.mean,
            grad_norm: s.grad_norm,
            clip_scale: s.clip_scale,
            lr: s.lr,
        })
    }

    /// Train until `cfg.steps`, checkpointing to `checkpoint_dir` every `checkpoint_every`
    /// steps and at the end. Returns the per-step logs of this call.
    pub fn train(
        &mut self,
        data: &IsrDataset,
        checkpoint_dir: Option<&Path>,
    ) -> Result<Vec<StepLog>> {
        let total = self.cfg.steps;
        let bar =
            hire_core::train::progress_bar("ISR train", total, self.step(), self.cfg.progress);
        let mut logs = Vec::new();
        let mut ema: Option<f32> = None;
        while self.step() < total {
            let l = self.train_step(data)?;
            let e = ema.map_or(l.loss, |e| 0.95 * e + 0.05 * l.loss);
            ema = Some(e);
            bar.set_message(format!(
                "loss {e:.4} (flow {:.4}, forecast {:.4}, contact {:.4}, chunk head {:.4})",
                l.flow, l.forecast, l.contact, l.mean
            ));
            bar.inc(1);
            logs.push(l);
            if let Some(dir) = checkpoint_dir {
                if self.cfg.checkpoint_every > 0
                    && self.step().is_multiple_of(self.cfg.checkpoint_every)
                {
                    self.save(dir)?;
                }
            }
        }
        bar.finish_and_clear();
        if let Some(dir) = checkpoint_dir {
            self.save(dir)?;
        }
        Ok(logs)
    }
}

/// The method budget as a [`TrainConfig`] for `steps` steps (every ISR-backbone method, HIRE
/// included, maps it the same way: a checkpoint every quarter, cosine decay to 10 %).
pub fn budget_config(
    b: &hire_core::method::Budget,
    steps: usize,
    seed: u64,
    progress: bool,
) -> TrainConfig {
    TrainConfig {
        steps: steps.max(1),
        batch_size: b.batch_size,
        lr: b.learning_rate,
        weight_decay: b.weight_decay,
        warmup_steps: b.warmup_steps,
        grad_clip: b.grad_clip,
        seed,
        checkpoint_every: (steps / 4).max(1),
        progress,
        ..TrainConfig::default()
    }
}

/// Sub-directory of the ISR checkpoint inside a method's checkpoint dir.
pub const ISR_DIR: &str = "isr";

/// Train an [`IsrModel`] of config `cfg` with normalization `norm` on `data` for `steps` steps
/// of the request's budget under `req.dir/isr`, resuming from a checkpoint there (whose config
/// must equal `cfg`); returns the trained model.
pub fn train_or_resume(
    cfg: &IsrConfig,
    req: &hire_core::method::TrainRequest<'_>,
    steps: usize,
    data: &IsrDataset,
    norm: &crate::NormStats,
) -> Result<IsrModel> {
    let dir = req.dir.join(ISR_DIR);
    let device = candle_core::Device::Cpu;
    let tcfg = budget_config(&req.budget, steps, req.seed, req.progress);
    let mut trainer = if dir.join(checkpoint::CONFIG_FILE).exists() {
        Trainer::resume(&dir, Some(cfg), Some(tcfg), &device)?
    } else {
        Trainer::new(IsrModel::new(cfg, norm, &device)?, tcfg)?
    };
    trainer.train(data, Some(&dir))?;
    Ok(trainer.into_model())
}
