//! The one training kit every learned part of `hire` uses (HIRE's ISR and IME, every
//! baseline): a method supplies its parameters and its loss; the kit does the rest.
//!
//! - [`schedule`]: the learning rate, linear warm-up then cosine decay to a floor.
//! - [`optim`]: AdamW with decoupled weight decay whose moments are saved and restored.
//! - [`clip`]: the global gradient norm and the factor that clips it.
//! - [`Stepper`]: one optimizer step from a loss (backward, clip, AdamW, step counter).
//! - [`checkpoint`]: named tensors and TOML metadata in a directory, checked on load.
//! - [`atomic`]: every file is written to a temporary name, synced and renamed into place.
//!
//! Reproducibility: the batch and the noise of step `s` come from [`step_rng`], seeded by
//! `(seed, s)` only, so a resumed run takes exactly the steps an uninterrupted one would.

pub mod atomic;
pub mod checkpoint;
pub mod clip;
pub mod optim;
pub mod schedule;

pub use atomic::write_atomic;
pub use checkpoint::{config_diff, load_vars, save_tensors, save_vars, Extra, Layout};
pub use clip::{clip_scale, grad_l1, grad_norm, without_grad};
pub use optim::{AdamW, DecayFilter};
pub use schedule::{CosineForm, WarmupCosine};

use candle_core::{Tensor, Var};
use candle_nn::VarMap;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

/// Errors of the kit, and the tensor / file / checkpoint / value failures every crate that
/// trains shares: `hire-isr` and `hire-baselines` wrap them whole (their `Kit` variant).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A tensor operation failed.
    #[error("tensor error in {context}: {source}")]
    Tensor {
        /// What was being computed.
        context: String,
        /// The candle error.
        #[source]
        source: candle_core::Error,
    },
    /// A file could not be read or written.
    #[error("cannot access {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A checkpoint is missing a part, is malformed, or does not match.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The checkpoint file or directory.
        path: PathBuf,
        /// What failed, and how to fix it.
        message: String,
    },
    /// A training value is invalid (a non-finite loss).
    #[error("invalid {what}: {message}")]
    Invalid {
        /// What is invalid.
        what: String,
        /// Why, and how to fix it.
        message: String,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            message: message.into(),
        }
    }
    /// A file that is not there.
    pub fn not_found(path: impl Into<PathBuf>) -> Self {
        Error::Io {
            path: path.into(),
            source: std::io::ErrorKind::NotFound.into(),
        }
    }
    /// Shorthand for [`Error::Checkpoint`].
    pub fn checkpoint(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Checkpoint {
            path: path.into(),
            message: message.into(),
        }
    }
    /// Wrap a candle error with the operation that failed.
    pub fn tensor(context: impl Into<String>) -> impl FnOnce(candle_core::Error) -> Self {
        let context = context.into();
        move |source| Error::Tensor { context, source }
    }
}

impl From<candle_core::Error> for Error {
    fn from(source: candle_core::Error) -> Self {
        Error::Tensor {
            context: "training".into(),
            source,
        }
    }
}

/// `Result` with the kit's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The multiplier of the step index in [`step_rng`]'s seed (the 64-bit golden ratio).
const STEP_MIX: u64 = 0x9E37_79B9_7F4A_7C15;

/// The random stream of step `step`: seeded by `seed ^ (step · φ + stream)`. `stream` tells
/// two users of one seed apart (each trainer keeps the value it has always used, so seeded
/// runs reproduce).
pub fn step_rng(seed: u64, step: usize, stream: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ (step as u64).wrapping_mul(STEP_MIX).wrapping_add(stream))
}

/// All trainable variables of `varmap` with their names, sorted by name.
pub fn named_vars(varmap: &VarMap) -> Vec<(String, Var)> {
    let data = match varmap.data().lock() {
        Ok(d) => d,
        Err(p) => p.into_inner(),
    };
    let mut v: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// The variables of `varmap` whose name starts with one of `prefixes`, sorted by name.
pub fn vars_with_prefix(varmap: &VarMap, prefixes: &[&str]) -> Vec<(String, Var)> {
    named_vars(varmap)
        .into_iter()
        .filter(|(n, _)| prefixes.iter().any(|p| n.starts_with(p)))
        .collect()
}

/// What one optimizer step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStats {
    /// Step index (0-based).
    pub step: usize,
    /// The loss.
    pub loss: f32,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Factor the gradients were multiplied by (1 = not clipped).
    pub clip_scale: f64,
    /// Learning rate of the step.
    pub lr: f64,
}

/// Optimizer steps over a set of named variables: backward through the method's loss,
/// clip the global gradient norm, AdamW with the schedule's learning rate, count the step.
pub struct Stepper {
    vars: Vec<(String, Var)>,
    opt: AdamW,
    schedule: WarmupCosine,
    grad_clip: f64,
    step: usize,
}

impl Stepper {
    /// Over `vars`, AdamW with `weight_decay` on the variables `decay` selects, learning rate
    /// from `schedule`, gradient norm clipped to `grad_clip` (0 = off).
    pub fn new(
        vars: Vec<(String, Var)>,
        schedule: WarmupCosine,
        weight_decay: f64,
        decay: DecayFilter,
        grad_clip: f64,
    ) -> Result<Self> {
        let opt = AdamW::new(vars.clone(), weight_decay, decay)?;
        Ok(Stepper {
            vars,
            opt,
            schedule,
            grad_clip,
            step: 0,
        })
    }

    /// Steps taken.
    pub fn step(&self) -> usize {
        self.step
    }
    /// Whether every step of the schedule is done.
    pub fn done(&self) -> bool {
        self.step >= self.schedule.total
    }
    /// The schedule.
    pub fn schedule(&self) -> &WarmupCosine {
        &self.schedule
    }
    /// The variables it updates.
    pub fn vars(&self) -> &[(String, Var)] {
        &self.vars
    }
    /// The optimizer.
    pub fn optimizer(&self) -> &AdamW {
        &self.opt
    }
    /// The optimizer, to restore its moments.
    pub fn optimizer_mut(&mut self) -> &mut AdamW {
        &mut self.opt
    }
    /// Set the step counter (after restoring a checkpoint).
    pub fn set_step(&mut self, step: usize) {
        self.step = step;
    }

    /// Backward through `loss`, clip, update; the step counter advances. `what` names the
    /// training in the error when the loss is not finite (no update is made then).
    pub fn apply(&mut self, loss: &Tensor, what: &str) -> Result<StepStats> {
        let l = loss
            .to_scalar::<f32>()
            .map_err(Error::tensor("loss value"))?;
        if !l.is_finite() {
            return Err(Error::Invalid {
                what: what.to_string(),
                message: format!(
                    "loss became {l} at step {}; lower the learning rate or check the \
                     targets' scales",
                    self.step
                ),
            });
        }
        let grads = loss.backward().map_err(Error::tensor("backward"))?;
        let gn = grad_norm(&grads, &self.vars)?;
        let scale = clip_scale(gn, self.grad_clip);
        let lr = self.schedule.lr_at(self.step);
        self.opt.step(&grads, lr, scale)?;
        let s = StepStats {
            step: self.step,
            loss: l,
            grad_norm: gn,
            clip_scale: scale,
            lr,
        };
        self.step += 1;
        Ok(s)
    }
}

/// A progress bar `label [bar] pos/len [elapsed<eta] msg` at `start` of `total` (hidden
/// unless `show`).
pub fn progress_bar(label: &str, total: usize, start: usize, show: bool) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(total as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "{label} {{bar:30}} {{pos}}/{{len}} [{{elapsed_precise}}<{{eta_precise}}] {{msg}}"
    )) {
        b.set_style(style);
    }
    b.set_position(start as u64);
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// A least-squares problem on two variables; the step's "batch" comes from `step_rng`.
    fn loss(vars: &[(String, Var)], step: usize) -> Tensor {
        use rand_chacha::rand_core::RngCore;
        let mut rng = step_rng(7, step, 3);
        let target = (rng.next_u32() % 100) as f32 / 10.0;
        let (a, b) = (vars[0].1.as_tensor(), vars[1].1.as_tensor());
        let d = ((a.sum_all().unwrap() * 2.0).unwrap() + b.sum_all().unwrap()).unwrap();
        (d - target as f64).unwrap().sqr().unwrap()
    }

    fn fresh() -> Vec<(String, Var)> {
        let dev = Device::Cpu;
        vec![
            (
                "a.w".into(),
                Var::from_vec(vec![0.3f32, -0.2], 2, &dev).unwrap(),
            ),
            ("b".into(), Var::from_vec(vec![0.1f32], 1, &dev).unwrap()),
        ]
    }

    fn stepper(vars: Vec<(String, Var)>) -> Stepper {
        let schedule = WarmupCosine {
            peak: 0.05,
            warmup: 3,
            total: 12,
            floor: 0.1,
            form: CosineForm::Offset,
        };
        Stepper::new(vars, schedule, 0.01, DecayFilter::Suffix(".w"), 0.5).unwrap()
    }

    fn values(vars: &[(String, Var)]) -> Vec<u32> {
        vars.iter()
            .flat_map(|(_, v)| v.as_tensor().to_vec1::<f32>().unwrap())
            .map(f32::to_bits)
            .collect()
    }

    #[test]
    fn a_resumed_run_continues_the_same_schedule_bit_for_bit() {
        let straight = fresh();
        let mut s = stepper(straight.clone());
        let mut lrs = Vec::new();
        while !s.done() {
            let st = s.apply(&loss(&straight, s.step()), "test").unwrap();
            lrs.push(st.lr);
        }
        // Stop after 5 steps, checkpoint, rebuild everything from the files, go on.
        let dir = tempfile::tempdir().unwrap();
        let layout = Layout {
            meta: "m.toml",
            weights: "w.safetensors",
        };
        let first = fresh();
        let mut a = stepper(first.clone());
        for _ in 0..5 {
            a.apply(&loss(&first, a.step()), "test").unwrap();
        }
        let meta: std::collections::BTreeMap<String, usize> =
            [("step".to_string(), a.step())].into();
        layout
            .save(
                dir.path(),
                &first,
                &[("o.safetensors", a.optimizer())],
                &meta,
            )
            .unwrap();
        let second = fresh();
        layout
            .load_weights(dir.path(), &second, Extra::Reject)
            .unwrap();
        let mut b = stepper(second.clone());
        b.optimizer_mut()
            .load(&dir.path().join("o.safetensors"))
            .unwrap();
        let m: std::collections::BTreeMap<String, usize> =
            layout.read_meta(dir.path(), "meta").unwrap().unwrap();
        b.set_step(m["step"]);
        let mut tail = Vec::new();
        while !b.done() {
            tail.push(b.apply(&loss(&second, b.step()), "test").unwrap().lr);
        }
        assert_eq!(tail, lrs[5..]);
        assert_eq!(values(&second), values(&straight));
    }

    #[test]
    fn a_non_finite_loss_is_an_error_and_changes_nothing() {
        let vars = fresh();
        let before = values(&vars);
        let mut s = stepper(vars.clone());
        let nan = (vars[0].1.as_tensor().sum_all().unwrap() * f64::NAN).unwrap();
        let err = s.apply(&nan, "probe training").unwrap_err().to_string();
        assert!(
            err.contains("probe training") && err.contains("NaN"),
            "{err}"
        );
        assert_eq!(values(&vars), before);
        assert_eq!(s.step(), 0);
    }

    #[test]
    fn clipping_in_a_step_uses_the_recomputed_norm() {
        let vars = fresh();
        let mut s = stepper(vars.clone());
        let l = loss(&vars, 0);
        let g = l.backward().unwrap();
        let want = grad_norm(&g, &vars).unwrap();
        let st = s.apply(&l, "test").unwrap();
        assert_eq!(st.grad_norm, want);
        assert_eq!(st.clip_scale, clip_scale(want, 0.5));
        assert!(want > 0.5 && st.clip_scale < 1.0);
    }
}
