//! Training: AdamW with linear warm-up and cosine decay, global-norm gradient clipping,
//! seeded batches and noise, checkpoints with resume, a progress bar with the loss.
//!
//! Every step `s` draws its batch indices, flow noise `ε` and flow times `τ` from a ChaCha
//! stream seeded by `(seed, s)`, so a resumed run takes exactly the steps an uninterrupted
//! one would.

use crate::checkpoint::{self, TrainState};
use crate::data::IsrDataset;
use crate::error::TensorContext;
use crate::expert::ACTION_DIM;
use crate::model::{FlowNoise, IsrConfig, IsrModel, Losses};
use crate::{Error, Result};
use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use hire_core::Resampler;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Beta, Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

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
    /// Learning rate at step `s` (0-based).
    pub fn lr_at(&self, s: usize) -> f64 {
        if s < self.warmup_steps {
            return self.lr * (s + 1) as f64 / self.warmup_steps as f64;
        }
        let span = self.steps.saturating_sub(self.warmup_steps).max(1) as f64;
        let u = ((s - self.warmup_steps) as f64 / span).min(1.0);
        let min = self.lr * self.min_lr_ratio;
        min + (self.lr - min) * 0.5 * (1.0 + (std::f64::consts::PI * u).cos())
    }
}

/// AdamW (decoupled weight decay) whose moments can be saved and restored.
pub struct AdamW {
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    t: usize,
    beta1: f64,
    beta2: f64,
    eps: f64,
    weight_decay: f64,
}

impl AdamW {
    /// Over named variables (β = 0.9, 0.999; ε = 1e-8).
    pub fn new(vars: Vec<(String, Var)>, weight_decay: f64) -> Result<Self> {
        let m = vars
            .iter()
            .map(|(_, v)| v.zeros_like())
            .collect::<candle_core::Result<_>>()?;
        let v = vars
            .iter()
            .map(|(_, v)| v.zeros_like())
            .collect::<candle_core::Result<_>>()?;
        Ok(AdamW {
            vars,
            m,
            v,
            t: 0,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
        })
    }

    /// One update with learning rate `lr`, gradients multiplied by `grad_scale` (clipping).
    pub fn step(&mut self, grads: &GradStore, lr: f64, grad_scale: f64) -> Result<()> {
        self.t += 1;
        let bc1 = 1.0 - self.beta1.powi(self.t as i32);
        let bc2 = 1.0 - self.beta2.powi(self.t as i32);
        for (i, (name, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            // Detach: gradients computed by backward carry the op graph of the step's forward
            // pass; moments built from them would keep every step's graph alive (memory grows
            // by the activations of each step).
            let g = (g.detach() * grad_scale)?;
            let m = ((&self.m[i] * self.beta1)? + (&g * (1.0 - self.beta1))?)?;
            let v = ((&self.v[i] * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            let upd = ((&m / bc1)? / ((&v / bc2)?.sqrt()? + self.eps)?)?;
            let decay = if name.ends_with(".w") {
                1.0 - lr * self.weight_decay
            } else {
                1.0
            };
            let next = ((var.as_tensor() * decay)? - (upd * lr)?)?;
            var.set(&next.detach())?;
            self.m[i] = m.detach();
            self.v[i] = v.detach();
        }
        Ok(())
    }

    /// Moments as named tensors (`m.<name>`, `v.<name>`) plus the step count `t`.
    pub fn state(&self) -> Result<HashMap<String, Tensor>> {
        let mut out = HashMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            out.insert(format!("m.{name}"), self.m[i].clone());
            out.insert(format!("v.{name}"), self.v[i].clone());
        }
        out.insert(
            "t".into(),
            Tensor::new(&[self.t as u32], &candle_core::Device::Cpu)?,
        );
        Ok(out)
    }

    /// Restore moments saved by [`AdamW::state`]; `path` names the file in errors.
    pub fn load_state(&mut self, mut s: HashMap<String, Tensor>, path: &Path) -> Result<()> {
        let t = s
            .remove("t")
            .ok_or_else(|| Error::checkpoint(path, "optimizer state has no step count `t`"))?;
        self.t = t
            .flatten_all()?
            .to_vec1::<u32>()?
            .first()
            .copied()
            .unwrap_or(0) as usize;
        for (i, (name, var)) in self.vars.iter().enumerate() {
            for (which, slot) in [("m", &mut self.m[i]), ("v", &mut self.v[i])] {
                let key = format!("{which}.{name}");
                let x = s.remove(&key).ok_or_else(|| {
                    Error::checkpoint(path, format!("optimizer tensor `{key}` is missing"))
                })?;
                if x.dims() != var.dims() {
                    return Err(Error::checkpoint(
                        path,
                        format!(
                            "optimizer tensor `{key}` has shape {:?}, the parameter has {:?}",
                            x.dims(),
                            var.dims()
                        ),
                    ));
                }
                *slot = x.to_device(var.device())?;
            }
        }
        Ok(())
    }
}

/// Global L2 norm of the gradients of `vars`.
pub fn grad_norm(grads: &GradStore, vars: &[(String, Var)]) -> Result<f64> {
    let mut s = 0.0f64;
    for (_, v) in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            s += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
    }
    Ok(s.sqrt())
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
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Factor the gradients were multiplied by (1 = not clipped).
    pub clip_scale: f64,
    /// Learning rate.
    pub lr: f64,
}

/// Trains an [`IsrModel`] on an [`IsrDataset`].
pub struct Trainer {
    model: IsrModel,
    resampler: Box<dyn Resampler>,
    opt: AdamW,
    vars: Vec<(String, Var)>,
    cfg: TrainConfig,
    step: usize,
}

impl Trainer {
    /// A trainer for a fresh model.
    pub fn new(model: IsrModel, cfg: TrainConfig) -> Result<Self> {
        if cfg.batch_size == 0 {
            return Err(Error::invalid("train.batch_size", "must be ≥ 1"));
        }
        let resampler = model.config().build_resampler()?;
        let vars = crate::nn::named_vars(model.varmap());
        let opt = AdamW::new(vars.clone(), cfg.weight_decay)?;
        Ok(Trainer {
            model,
            resampler,
            opt,
            vars,
            cfg,
            step: 0,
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
        let opath = dir.join(checkpoint::OPTIMIZER_FILE);
        let s = candle_core::safetensors::load(&opath, device)
            .map_err(|e| Error::checkpoint(&opath, format!("cannot read optimizer state: {e}")))?;
        t.opt.load_state(s, &opath)?;
        t.step = state.step;
        Ok(t)
    }

    /// Save model, training state and optimizer moments to `dir` (atomically per file).
    pub fn save(&self, dir: &Path) -> Result<()> {
        let st = TrainState {
            step: self.step,
            config: self.cfg.clone(),
        };
        checkpoint::save(dir, &self.model, Some(st), Some(&self.opt.state()?))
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
        self.step
    }
    /// The training config.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    fn rng_for(&self, step: usize) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(
            self.cfg.seed
                ^ (step as u64)
                    .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    .wrapping_add(1),
        )
    }

    /// Flow noise for a batch of `b` (seeded).
    pub fn noise(&self, rng: &mut ChaCha8Rng, b: usize) -> Result<FlowNoise> {
        let e = &self.model.config().expert;
        let n = b * e.horizon * ACTION_DIM;
        let eps: Vec<f32> = (0..n)
            .map(|_| rng.sample::<f32, _>(StandardNormal))
            .collect();
        let beta = Beta::new(e.beta_alpha, e.beta_beta)
            .map_err(|x| Error::invalid("expert.beta_*", x.to_string()))?;
        let tau: Vec<f32> = (0..b)
            .map(|_| (beta.sample(rng) * 0.999 + 0.001) as f32)
            .collect();
        let d = self.model.device();
        Ok(FlowNoise {
            eps: Tensor::from_vec(eps, (b, e.horizon, ACTION_DIM), d)?,
            tau: Tensor::from_vec(tau, b, d)?,
        })
    }

    /// One optimizer step on dataset `data`.
    pub fn train_step(&mut self, data: &IsrDataset) -> Result<StepLog> {
        if data.is_empty() {
            return Err(Error::invalid(
                "dataset",
                "no reasoner samples with a target chunk",
            ));
        }
        let mut rng = self.rng_for(self.step);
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
        let grads = losses.total.backward().ctx("backward")?;
        let gn = grad_norm(&grads, &self.vars)?;
        let scale = if self.cfg.grad_clip > 0.0 && gn > self.cfg.grad_clip {
            self.cfg.grad_clip / gn
        } else {
            1.0
        };
        let lr = self.cfg.lr_at(self.step);
        self.opt.step(&grads, lr, scale)?;
        let log = StepLog {
            step: self.step,
            loss: losses.total.to_scalar::<f32>()?,
            flow: losses.flow,
            forecast: losses.forecast,
            grad_norm: gn,
            clip_scale: scale,
            lr,
        };
        self.step += 1;
        Ok(log)
    }

    /// Train until `cfg.steps`, checkpointing to `checkpoint_dir` every `checkpoint_every`
    /// steps and at the end. Returns the per-step logs of this call.
    pub fn train(
        &mut self,
        data: &IsrDataset,
        checkpoint_dir: Option<&Path>,
    ) -> Result<Vec<StepLog>> {
        let total = self.cfg.steps;
        let bar = if self.cfg.progress {
            let b = indicatif::ProgressBar::new(total as u64);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "ISR train {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}",
            ) {
                b.set_style(style);
            }
            b.set_position(self.step as u64);
            b
        } else {
            indicatif::ProgressBar::hidden()
        };
        let mut logs = Vec::new();
        let mut ema: Option<f32> = None;
        while self.step < total {
            let l = self.train_step(data)?;
            if !l.loss.is_finite() {
                return Err(Error::invalid(
                    "training",
                    format!("loss became {} at step {}", l.loss, l.step),
                ));
            }
            let e = ema.map_or(l.loss, |e| 0.95 * e + 0.05 * l.loss);
            ema = Some(e);
            bar.set_message(format!(
                "loss {e:.4} (flow {:.4}, forecast {:.4})",
                l.flow, l.forecast
            ));
            bar.inc(1);
            logs.push(l);
            if let Some(dir) = checkpoint_dir {
                if self.cfg.checkpoint_every > 0
                    && self.step.is_multiple_of(self.cfg.checkpoint_every)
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
