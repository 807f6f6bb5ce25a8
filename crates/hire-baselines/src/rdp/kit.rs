//! Parts shared by the two slow–fast baselines (`rdp`, `force-policy`): a GRU cell built from
//! primitive ops, wrench scales, the AdamW training loop with resume, and checkpoints
//! (`<name>.safetensors` + `<name>.toml`, plus `<name>.optimizer.safetensors` for resume),
//! every file written to a temporary name and renamed into place.

use crate::error::{Error, Result, TensorContext};
use candle_core::{Tensor, Var};
use candle_nn::VarBuilder;
use hire_isr::nn::{linear, Linear};
use hire_isr::train::{grad_norm, AdamW};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Logistic sigmoid as `(tanh(x/2) + 1) / 2` (core ops only, so it has a backward pass).
pub(crate) fn sigmoid(x: &Tensor) -> candle_core::Result<Tensor> {
    ((x * 0.5)?.tanh()? + 1.0)? * 0.5
}

/// A GRU cell `h' = (1 − z) ⊙ n + z ⊙ h` with `z, r = σ(x W + h U)`, `n = tanh(x W_n + r ⊙ (h U_n))`,
/// from [`Linear`] layers (seeded init, every parameter trained; candle's `GRU` init is not
/// seedable).
#[derive(Debug, Clone)]
pub(crate) struct GruCell {
    wx: Linear,
    wh: Linear,
    hidden: usize,
}

impl GruCell {
    /// Input width `input`, hidden width `hidden`, weights under `vb` (`wx`, `wh`).
    pub(crate) fn new(input: usize, hidden: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(GruCell {
            wx: linear(input, 3 * hidden, vb.pp("wx"))?,
            wh: linear(hidden, 3 * hidden, vb.pp("wh"))?,
            hidden,
        })
    }

    /// One step: `x [B, input]`, `h [B, hidden]` → `h' [B, hidden]`.
    pub(crate) fn step(&self, x: &Tensor, h: &Tensor) -> candle_core::Result<Tensor> {
        use candle_core::Module;
        let n = self.hidden;
        let gx = self.wx.forward(x)?;
        let gh = self.wh.forward(h)?;
        let z = sigmoid(&(gx.narrow(1, 0, n)? + gh.narrow(1, 0, n)?)?)?;
        let r = sigmoid(&(gx.narrow(1, n, n)? + gh.narrow(1, n, n)?)?)?;
        let c = (gx.narrow(1, 2 * n, n)? + (r * gh.narrow(1, 2 * n, n)?)?)?.tanh()?;
        let one_minus = (z.ones_like()? - &z)?;
        (one_minus * c)? + (z * h)?
    }
}

/// Force and moment scales of a wrench stream: the 99th percentile of |component| (floors
/// 0.5 N and 0.05 N·m), as the ISR normalizes.
pub(crate) fn wrench_scales<'a>(
    samples: impl Iterator<Item = &'a hire_core::WrenchSample>,
) -> (f64, f64) {
    let mut f = Vec::new();
    let mut m = Vec::new();
    for s in samples {
        let v = s.wrench.as_vector();
        for i in 0..3 {
            if v[i].is_finite() {
                f.push(v[i].abs());
            }
            if v[i + 3].is_finite() {
                m.push(v[i + 3].abs());
            }
        }
    }
    let p99 = |v: &mut Vec<f64>| {
        if v.is_empty() {
            return 0.0;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        v[((v.len() - 1) as f64 * 0.99) as usize]
    };
    (p99(&mut f).max(0.5), p99(&mut m).max(0.05))
}

/// What a checkpoint's `<name>.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Meta<C, S> {
    /// Format tag (`hire-baselines/<net>/1`).
    pub format: String,
    /// Optimizer steps taken.
    pub step: usize,
    /// The network config (must match on load/resume).
    pub config: C,
    /// Dataset statistics the network was trained with.
    pub stats: S,
}

fn tmp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn save_tensors(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    let tmp = tmp_path(path);
    candle_core::safetensors::save(tensors, &tmp)
        .map_err(|e| Error::checkpoint(path, format!("cannot write tensors: {e}")))?;
    std::fs::rename(&tmp, path).map_err(io_err(path))
}

/// Save weights (and optimizer moments) then the metadata, each atomically, under `dir`.
pub(crate) fn save<C: Serialize, S: Serialize>(
    dir: &Path,
    name: &str,
    vars: &[(String, Var)],
    opt: Option<&AdamW>,
    meta: &Meta<C, S>,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let tensors: HashMap<String, Tensor> = vars
        .iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect();
    save_tensors(&dir.join(format!("{name}.safetensors")), &tensors)?;
    if let Some(opt) = opt {
        save_tensors(
            &dir.join(format!("{name}.optimizer.safetensors")),
            &opt.state()?,
        )?;
    }
    let path = dir.join(format!("{name}.toml"));
    let text = toml::to_string(meta)
        .map_err(|e| Error::checkpoint(&path, format!("cannot serialize: {e}")))?;
    let tmp = tmp_path(&path);
    std::fs::write(&tmp, text.as_bytes()).map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, &path).map_err(io_err(&path))
}

/// The metadata of checkpoint `name` under `dir`, `None` if there is none yet.
pub(crate) fn read_meta<C: DeserializeOwned, S: DeserializeOwned>(
    dir: &Path,
    name: &str,
    format: &str,
) -> Result<Option<Meta<C, S>>> {
    let path = dir.join(format!("{name}.toml"));
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    let meta: Meta<C, S> = toml::from_str(&text).map_err(|e| {
        Error::checkpoint(
            &path,
            format!("corrupt or foreign checkpoint metadata: {e}"),
        )
    })?;
    if meta.format != format {
        return Err(Error::checkpoint(
            &path,
            format!("format `{}`, this build reads `{format}`", meta.format),
        ));
    }
    Ok(Some(meta))
}

/// Error unless the stored config equals the expected one; the message lists what differs.
pub(crate) fn check_config<C: Serialize + PartialEq>(
    stored: &C,
    expected: &C,
    path: &Path,
) -> Result<()> {
    if stored == expected {
        return Ok(());
    }
    let a = toml::to_string(stored).unwrap_or_default();
    let b = toml::to_string(expected).unwrap_or_default();
    let diff: Vec<String> = a
        .lines()
        .zip(b.lines())
        .filter(|(x, y)| x != y)
        .map(|(x, y)| format!("checkpoint has `{x}`, config asks for `{y}`"))
        .collect();
    Err(Error::checkpoint(
        path,
        format!(
            "network config does not match: {}; delete the checkpoint to retrain, or use the \
             config it was trained with",
            if diff.is_empty() {
                "the sizes differ".to_string()
            } else {
                diff.join("; ")
            }
        ),
    ))
}

fn load_map(path: &Path) -> Result<HashMap<String, Tensor>> {
    candle_core::safetensors::load(path, &candle_core::Device::Cpu)
        .map_err(|e| Error::checkpoint(path, format!("cannot read (missing or corrupt file): {e}")))
}

/// Load the weights of checkpoint `name` into `vars` (every name present, every shape equal).
pub(crate) fn load_weights(dir: &Path, name: &str, vars: &[(String, Var)]) -> Result<()> {
    let path = dir.join(format!("{name}.safetensors"));
    let mut map = load_map(&path)?;
    for (k, v) in vars {
        let t = map
            .remove(k)
            .ok_or_else(|| Error::checkpoint(&path, format!("tensor `{k}` is missing")))?;
        if t.dims() != v.dims() {
            return Err(Error::checkpoint(
                &path,
                format!(
                    "tensor `{k}` has shape {:?}, the network needs {:?}",
                    t.dims(),
                    v.dims()
                ),
            ));
        }
        v.set(&t.to_device(v.device())?.to_dtype(v.dtype())?)
            .ctx("set weight")?;
    }
    Ok(())
}

/// Restore the optimizer moments of checkpoint `name`.
pub(crate) fn load_optimizer(dir: &Path, name: &str, opt: &mut AdamW) -> Result<()> {
    let path = dir.join(format!("{name}.optimizer.safetensors"));
    let map = load_map(&path)?;
    opt.load_state(map, &path)?;
    Ok(())
}

/// The optimization schedule of one network (its share of the method's budget).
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

    fn lr_at(&self, s: usize) -> f64 {
        hire_isr::TrainConfig {
            steps: self.steps,
            lr: self.lr,
            warmup_steps: self.warmup,
            ..hire_isr::TrainConfig::default()
        }
        .lr_at(s)
    }

    /// The per-step RNG: seeded by `(seed, step)`, so a resumed run takes the same steps.
    pub(crate) fn rng(&self, step: usize) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(
            self.seed
                ^ (step as u64)
                    .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    .wrapping_add(0x5bd1_e995),
        )
    }
}

/// Train `vars` from step `start` to `sched.steps`: `loss(step, rng)` gives the scalar loss,
/// `save(step, opt)` checkpoints (every quarter and at the end). Returns the losses.
pub(crate) fn run(
    label: &str,
    vars: &[(String, Var)],
    opt: &mut AdamW,
    start: usize,
    sched: &Schedule,
    mut loss: impl FnMut(usize, &mut ChaCha8Rng) -> Result<Tensor>,
    mut save: impl FnMut(usize, &AdamW) -> Result<()>,
) -> Result<Vec<f32>> {
    let bar = if sched.progress {
        let b = indicatif::ProgressBar::new(sched.steps as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
            "{label} {{bar:30}} {{pos}}/{{len}} [{{elapsed_precise}}<{{eta_precise}}] {{msg}}"
        )) {
            b.set_style(style);
        }
        b.set_position(start as u64);
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let every = (sched.steps / 4).max(1);
    let mut out = Vec::new();
    for step in start..sched.steps {
        let mut rng = sched.rng(step);
        let l = loss(step, &mut rng)?;
        let v = l.to_scalar::<f32>().ctx("loss value")?;
        if !v.is_finite() {
            return Err(Error::invalid(
                format!("{label} training"),
                format!("loss became {v} at step {step}; lower the learning rate"),
            ));
        }
        let grads = l.backward().ctx("backward")?;
        let gn = grad_norm(&grads, vars)?;
        let scale = if sched.grad_clip > 0.0 && gn > sched.grad_clip {
            sched.grad_clip / gn
        } else {
            1.0
        };
        opt.step(&grads, sched.lr_at(step), scale)?;
        out.push(v);
        bar.inc(1);
        bar.set_message(format!("loss {v:.4}"));
        if (step + 1) % every == 0 && step + 1 < sched.steps {
            save(step + 1, opt)?;
        }
    }
    bar.finish_and_clear();
    save(sched.steps.max(start), opt)?;
    Ok(out)
}

/// Whether one backward pass of `loss` gives every variable of `vars` a non-zero gradient;
/// returns the names that got none (for tests, DESIGN.md §11).
#[cfg(test)]
pub(crate) fn vars_without_grad(loss: &Tensor, vars: &[(String, Var)]) -> Result<Vec<String>> {
    let grads = loss.backward().ctx("backward")?;
    let mut missing = Vec::new();
    for (name, v) in vars {
        let ok = match grads.get(v.as_tensor()) {
            Some(g) => g.abs()?.sum_all()?.to_scalar::<f32>()? > 0.0,
            None => false,
        };
        if !ok {
            missing.push(name.clone());
        }
    }
    Ok(missing)
}

/// The relative-action representation of the ISR (`[dx, dy, dz, rx, ry, rz, g]`, m / rad in
/// the world frame from the decision pose, gripper 0..1) at time `s` seconds after the decision,
/// as [`hire_core::ActionChunk::sample`] runs a chunk that starts at the decision (action `k`
/// at `k·dt`, linear between, held after the last): what the demonstration commanded then.
/// "No motion, current gripper" for an empty chunk or a bad `dt` / `s`.
pub(crate) fn relative_at(acts: &[[f64; 7]], gripper_now: f64, dt: f64, s: f64) -> [f64; 7] {
    let mut rest = [0.0; 7];
    rest[6] = gripper_now;
    if acts.is_empty() || dt.is_nan() || dt <= 0.0 || !s.is_finite() {
        return rest;
    }
    let u = (s / dt).max(0.0);
    let k = u.floor() as usize; // between action k and action k + 1
    if k + 1 >= acts.len() {
        return acts[acts.len() - 1];
    }
    let (a, b) = (acts[k], acts[k + 1]);
    let w = u - k as f64;
    let mut out = [0.0; 7];
    for i in 0..7 {
        out[i] = a[i] + (b[i] - a[i]) * w;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_interpolation_runs_the_chunk_from_the_decision_and_holds_the_end() {
        let acts = [
            [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
            [0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
            [0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
        ];
        // Action 0 is commanded at the decision, as ActionChunk::sample runs a chunk from t0.
        assert_eq!(relative_at(&acts, 1.0, 0.1, 0.0)[0], 0.1);
        assert_eq!(relative_at(&acts, 1.0, 0.1, 0.0)[6], 0.5);
        assert!((relative_at(&acts, 1.0, 0.1, 0.05)[0] - 0.15).abs() < 1e-12);
        assert!((relative_at(&acts, 1.0, 0.1, 0.15)[0] - 0.3).abs() < 1e-12);
        assert_eq!(relative_at(&acts, 1.0, 0.1, 9.0)[0], 0.4);
        // No chunk or no spacing: stay put with the current gripper.
        assert_eq!(relative_at(&[], 1.0, 0.1, 0.05)[6], 1.0);
        assert_eq!(relative_at(&acts, 1.0, 0.0, 0.05)[0], 0.0);
    }

    #[test]
    fn relative_interpolation_matches_how_a_chunk_is_run() {
        use hire_core::{Action, ActionChunk, Instant};
        let acts: Vec<[f64; 7]> = (0..4)
            .map(|k| [0.01 * (k * k) as f64, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
            .collect();
        let chunk = ActionChunk {
            t0: Instant::from_secs_f64(2.0),
            dt: 0.1,
            actions: acts
                .iter()
                .map(|a| Action {
                    tcp_target: nalgebra::Isometry3::translation(a[0], 0.0, 0.0),
                    gripper: 0.0,
                })
                .collect(),
        };
        for j in 0..50 {
            let s = j as f64 * 0.01;
            let want = chunk.sample(Instant::from_secs_f64(2.0 + s)).unwrap();
            let got = relative_at(&acts, 0.0, 0.1, s)[0];
            assert!(
                (got - want.tcp_target.translation.x).abs() < 1e-9,
                "s = {s}"
            );
        }
    }
}
