//! Optimizer steps of the baselines, on the training kit ([`hire_core::train`]): a step driver
//! over named variables with the ISR trainer's schedule ([`StepTrainer`]), and the
//! train-or-resume loop of one network of a slow–fast baseline ([`fit`]).

use super::checkpoint::{self, Meta};
use crate::error::{Error, Result};
use candle_core::{Tensor, Var};
use hire_core::train::{step_rng, CosineForm, Stepper, WarmupCosine};
use hire_isr::TrainConfig;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::Path;

pub use hire_core::train::vars_with_prefix;

/// Drives AdamW steps over a set of named variables with the ISR trainer's schedule,
/// clipping and per-step seeding (`(seed, phase, step)`), so a resumed run takes exactly the
/// steps an uninterrupted one would.
pub struct StepTrainer {
    inner: Stepper,
    cfg: TrainConfig,
    salt: u64,
}

/// One step's record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    /// Step index (0-based).
    pub step: usize,
    /// Total loss.
    pub loss: f32,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Learning rate.
    pub lr: f64,
}

impl StepTrainer {
    /// Over `vars` (sorted by name), with `cfg`'s schedule; `phase` salts the step seeds.
    pub fn new(vars: Vec<(String, Var)>, cfg: TrainConfig, phase: &str) -> Result<Self> {
        if cfg.batch_size == 0 {
            return Err(Error::invalid("train.batch_size", "must be ≥ 1"));
        }
        let inner = Stepper::new(
            vars,
            cfg.schedule(),
            cfg.weight_decay,
            hire_isr::train::DECAY,
            cfg.grad_clip,
        )?;
        Ok(StepTrainer {
            inner,
            cfg,
            salt: hire_core::hash::fnv1a(phase.as_bytes()),
        })
    }

    /// Steps taken.
    pub fn step(&self) -> usize {
        self.inner.step()
    }
    /// Whether every step of the schedule is done.
    pub fn done(&self) -> bool {
        self.inner.done()
    }
    /// The schedule.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }
    /// The variables it updates.
    pub fn vars(&self) -> &[(String, Var)] {
        self.inner.vars()
    }

    /// The optimizer (its moments are saved with a checkpoint).
    pub fn optimizer(&self) -> &hire_core::train::AdamW {
        self.inner.optimizer()
    }

    /// The seeded stream of the current step (batch indices, noise).
    pub fn rng(&self) -> ChaCha8Rng {
        step_rng(self.cfg.seed ^ self.salt, self.step(), 1)
    }

    /// `batch_size` sample indices in `0..n` from `rng`.
    pub fn batch_indices(&self, rng: &mut ChaCha8Rng, n: usize) -> Vec<usize> {
        (0..self.cfg.batch_size)
            .map(|_| rng.random_range(0..n.max(1)))
            .collect()
    }

    /// Backward through `loss`, clip, update; the step counter advances.
    pub fn apply(&mut self, loss: &Tensor) -> Result<StepRecord> {
        let s = self.inner.apply(loss, "training")?;
        Ok(StepRecord {
            step: s.step,
            loss: s.loss,
            grad_norm: s.grad_norm,
            lr: s.lr,
        })
    }

    /// Whether a checkpoint is due after the step just taken.
    pub fn checkpoint_due(&self) -> bool {
        self.done()
            || (self.cfg.checkpoint_every > 0
                && self.step().is_multiple_of(self.cfg.checkpoint_every))
    }

    /// Save the optimizer moments to `path` (atomically).
    pub fn save_optimizer(&self, path: &Path) -> Result<()> {
        Ok(self.inner.optimizer().save(path)?)
    }

    /// Restore optimizer moments from `path` and set the step counter.
    pub fn restore(&mut self, path: &Path, step: usize) -> Result<()> {
        self.inner.optimizer_mut().load(path)?;
        self.inner.set_step(step);
        Ok(())
    }

    /// A progress bar for this phase (hidden unless `cfg.progress`).
    pub fn progress_bar(&self, label: &str) -> indicatif::ProgressBar {
        hire_core::train::progress_bar(label, self.cfg.steps, self.step(), self.cfg.progress)
    }
}

/// The optimization schedule of one network of a slow–fast baseline (its share of the
/// method's budget).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Schedule {
    /// Total steps of this network.
    pub steps: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Linear warm-up steps.
    pub warmup: usize,
    /// Decoupled weight decay on `*.w`.
    pub weight_decay: f64,
    /// Global gradient-norm clip (0 = off).
    pub grad_clip: f64,
    /// Seed of batches and noise.
    pub seed: u64,
    /// Show a progress bar.
    pub progress: bool,
}

/// The fast (executor) network's learning rate: HIRE's IME trainer uses this one.
pub(crate) const FAST_LR: f64 = 1e-3;

/// The stream of [`Schedule`]'s per-step random numbers (see [`step_rng`]).
const STREAM: u64 = 0x5bd1_e995;

impl Schedule {
    /// A slow (reasoner) network's share of a budget, scheduled as HIRE's ISR: the budget's
    /// learning rate and warm-up.
    pub(crate) fn slow(b: &crate::Budget, steps: usize, seed: u64, progress: bool) -> Schedule {
        Schedule {
            steps,
            lr: b.learning_rate,
            warmup: b.warmup_steps,
            weight_decay: b.weight_decay,
            grad_clip: b.grad_clip,
            seed,
            progress,
        }
    }

    /// A fast (executor) network's share of a budget, scheduled as HIRE's IME: learning rate
    /// [`FAST_LR`], warm-up a tenth of its steps.
    pub(crate) fn fast(b: &crate::Budget, steps: usize, seed: u64, progress: bool) -> Schedule {
        Schedule {
            steps,
            lr: FAST_LR,
            warmup: (steps / 10).max(1),
            weight_decay: b.weight_decay,
            grad_clip: b.grad_clip,
            seed,
            progress,
        }
    }

    /// The learning rate: the ISR trainer's curve (cosine to 10 %).
    fn lr(&self) -> WarmupCosine {
        WarmupCosine {
            peak: self.lr,
            warmup: self.warmup,
            total: self.steps,
            floor: TrainConfig::default().min_lr_ratio,
            form: CosineForm::Offset,
        }
    }

    /// A [`Stepper`] over `vars` with this schedule (weight decay on `*.w`).
    pub(crate) fn stepper(&self, vars: &[(String, Var)]) -> Result<Stepper> {
        Ok(Stepper::new(
            vars.to_vec(),
            self.lr(),
            self.weight_decay,
            hire_isr::train::DECAY,
            self.grad_clip,
        )?)
    }

    /// The per-step RNG: seeded by `(seed, step)`, so a resumed run takes the same steps.
    pub(crate) fn rng(&self, step: usize) -> ChaCha8Rng {
        step_rng(self.seed, step, STREAM)
    }
}

/// Train-or-resume one network stored as checkpoint `name` under `dir` (format tag `format`,
/// config `cfg`, dataset statistics from `fresh_stats` unless resuming): `loss(stats, step,
/// rng)` gives the scalar loss of a step; a checkpoint every quarter and at the end. Returns
/// the statistics (the stored ones when resuming) and the losses of the steps taken.
#[allow(clippy::too_many_arguments)]
pub(crate) fn fit<C, S>(
    dir: &Path,
    name: &str,
    format: &str,
    cfg: &C,
    fresh_stats: impl FnOnce() -> S,
    vars: &[(String, Var)],
    sched: &Schedule,
    mut loss: impl FnMut(&S, usize, &mut ChaCha8Rng) -> Result<Tensor>,
) -> Result<(S, Vec<f32>)>
where
    C: Serialize + DeserializeOwned + PartialEq + Clone,
    S: Serialize + DeserializeOwned + Clone,
{
    let mut stepper = sched.stepper(vars)?;
    let (start, stats) = match checkpoint::read_meta::<C, S>(dir, name, format)? {
        Some(m) => {
            checkpoint::check_config(&m.config, cfg, &checkpoint::meta_path(dir, name))?;
            checkpoint::load_weights(dir, name, vars)?;
            if m.step < sched.steps {
                checkpoint::load_optimizer(dir, name, stepper.optimizer_mut())?;
            }
            (m.step, m.stats)
        }
        None => (0, fresh_stats()),
    };
    if start >= sched.steps {
        return Ok((stats, Vec::new()));
    }
    stepper.set_step(start);
    let save = |step: usize, stepper: &Stepper| {
        let meta = Meta {
            format: format.into(),
            step,
            config: cfg.clone(),
            stats: stats.clone(),
        };
        checkpoint::save(dir, name, vars, Some(stepper.optimizer()), &meta)
    };
    let bar = hire_core::train::progress_bar(name, sched.steps, start, sched.progress);
    let every = (sched.steps / 4).max(1);
    let mut out = Vec::new();
    for step in start..sched.steps {
        let mut rng = sched.rng(step);
        let l = loss(&stats, step, &mut rng)?;
        let v = stepper.apply(&l, &format!("{name} training"))?.loss;
        out.push(v);
        bar.inc(1);
        bar.set_message(format!("loss {v:.4}"));
        if (step + 1) % every == 0 && step + 1 < sched.steps {
            save(step + 1, &stepper)?;
        }
    }
    bar.finish_and_clear();
    save(sched.steps, &stepper)?;
    Ok((stats, out))
}

/// The names of the variables of `vars` that one backward pass of `loss` gives no non-zero
/// gradient (for tests: every trained parameter must learn).
#[cfg(test)]
pub(crate) fn vars_without_grad(loss: &Tensor, vars: &[(String, Var)]) -> Result<Vec<String>> {
    use crate::error::TensorContext;
    let grads = loss.backward().ctx("backward")?;
    Ok(hire_core::train::without_grad(&grads, vars)?)
}
