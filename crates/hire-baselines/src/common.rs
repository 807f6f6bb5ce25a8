//! Shared machinery of the baselines: the reasoner keys every ISR-backbone baseline shares and
//! their mapping onto [`hire_isr::IsrConfig`] (the same mapping the sim pipeline uses for HIRE,
//! so every method gets the same backbone size), the training budget as a
//! [`hire_isr::TrainConfig`], ISR-model training with resume, a generic optimizer-step driver
//! ([`StepTrainer`]) for baselines with their own networks, flow-matching helpers and
//! checkpoints (safetensors + `config.toml`, written atomically, checked on load).
//!
//! Units: wrenches N, N·m (TCP frame); actions relative to the current TCP pose (m, rad, world
//! frame) and the gripper opening (0..1); time in s.

use crate::error::{Error, Result, TensorContext};
use crate::method::{Budget, TrainRequest};
use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor, Var, D};
use candle_nn::VarMap;
use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_core::{ActionChunk, Observation};
use hire_isr::checkpoint::{save_tensors, toml_diff, write_atomic};
use hire_isr::expert::{ActionExpert, ExpertConfig, PrefixKv, ACTION_DIM};
use hire_isr::model::FlowNoise;
use hire_isr::train::{grad_norm, AdamW};
use hire_isr::{IsrConfig, IsrDataset, IsrModel, IsrReasoner, NormStats, TrainConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Beta, Distribution, StandardNormal};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Keys of `[policy.reasoner]` that size the shared backbone and action expert.
pub const BACKBONE_KEYS: [&str; 11] = [
    "window_s",
    "width",
    "layers",
    "heads",
    "image_size",
    "patch",
    "max_words",
    "vocab",
    "chunk",
    "flow_steps",
    "expert_layers",
];

fn default_window() -> f64 {
    20.0
}

/// The backbone and action-expert sizes every ISR-backbone baseline shares with HIRE
/// (`configs/hire.toml` `[policy.reasoner]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackboneParams {
    /// Causal wrench-history window the ISR data pipeline resamples (s).
    #[serde(default = "default_window")]
    pub window_s: f64,
    /// Backbone width `D`.
    pub width: usize,
    /// Backbone transformer layers.
    pub layers: usize,
    /// Backbone heads.
    pub heads: usize,
    /// Image side (pixels).
    pub image_size: usize,
    /// Patch side (pixels).
    pub patch: usize,
    /// Instruction words.
    pub max_words: usize,
    /// Hashed vocabulary.
    pub vocab: usize,
    /// Chunk length `H` (actions at 10 Hz).
    pub chunk: usize,
    /// Euler steps at inference.
    pub flow_steps: usize,
    /// Action-expert layers.
    pub expert_layers: usize,
}

/// Split a part's parameters into the shared backbone keys (`B`) and the method's own (`M`);
/// both are deserialized with `deny_unknown_fields`, so a typo names its file and key.
pub fn split_params<B: DeserializeOwned, M: DeserializeOwned>(
    part: &PartConfig,
    base_keys: &[&str],
) -> hire_core::Result<(B, M)> {
    let mut a = part.clone();
    let mut b = part.clone();
    a.params.retain(|k, _| base_keys.contains(&k));
    b.params.retain(|k, _| !base_keys.contains(&k));
    Ok((a.params()?, b.params()?))
}

/// The `[policy.reasoner]` and `[policy.executor]` parts of a two-network method whose
/// executor must be of type `executor_type`; `why` says what that executor is, for the error.
pub fn reasoner_and_executor<'a>(
    parts: &'a BTreeMap<String, PartConfig>,
    method: &str,
    executor_type: &str,
    why: &str,
) -> Result<(&'a PartConfig, &'a PartConfig)> {
    let rp = parts.get("reasoner").ok_or_else(|| {
        Error::invalid(format!("{method} config"), "`[policy.reasoner]` is missing")
    })?;
    let ep = parts.get("executor").ok_or_else(|| {
        Error::invalid(
            format!("{method} config"),
            format!("`[policy.executor] type = \"{executor_type}\"` is missing: {why}"),
        )
    })?;
    if ep.type_name != executor_type {
        return Err(ep
            .error(format!(
                "`{}`: {method}'s executor must be `{executor_type}` ({why})",
                ep.type_name
            ))
            .into());
    }
    Ok((rp, ep))
}

/// A TOML table from text (static, known-good snippets).
pub fn table(text: &str) -> toml::Table {
    text.parse().unwrap_or_default()
}

/// A part as a table with its `type` (for an [`IsrConfig`] part slot).
pub fn table_of(part: &PartConfig) -> toml::Table {
    let mut t = part.params.clone();
    t.insert("type".into(), toml::Value::String(part.type_name.clone()));
    t
}

/// The [`IsrConfig`] of the shared sizes: what `hire-bench`'s `isr_config` builds for HIRE,
/// before the method's force input is chosen (`small-transformer` backbone, default
/// observation views/channels, default resampler and encoder).
pub fn base_isr_config(p: &BackboneParams, seed: u64) -> IsrConfig {
    let mut cfg = IsrConfig {
        window_s: p.window_s,
        seed,
        ..IsrConfig::default()
    };
    cfg.backbone = table(&format!(
        "type = \"small-transformer\"\nwidth = {}\nlayers = {}\nheads = {}",
        p.width, p.layers, p.heads
    ));
    cfg.obs.image_size = p.image_size;
    cfg.obs.patch = p.patch;
    cfg.obs.max_words = p.max_words;
    cfg.obs.vocab = p.vocab;
    cfg.expert.horizon = p.chunk;
    cfg.expert.flow_steps = p.flow_steps;
    cfg.expert.layers = p.expert_layers;
    cfg
}

/// Validate an ISR config built from `part`, naming the part's file on error.
pub fn validated(cfg: IsrConfig, part: &PartConfig) -> hire_core::Result<IsrConfig> {
    cfg.validate().map_err(|e| {
        part.error(format!(
            "`[policy.reasoner]` gives an invalid backbone/expert: {e}"
        ))
    })?;
    Ok(cfg)
}

/// The budget as an ISR [`TrainConfig`] for `steps` steps (the mapping the sim pipeline uses
/// for HIRE: a checkpoint every quarter, cosine decay to 10 %).
pub fn train_config(b: &Budget, steps: usize, seed: u64, progress: bool) -> TrainConfig {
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

/// Sub-directory of the ISR-model checkpoint inside a method's checkpoint dir.
pub const ISR_DIR: &str = "isr";

/// Train an [`IsrModel`] of config `cfg` on the demos of `req` for `steps` steps under
/// `req.dir/isr`, resuming from a checkpoint there (whose config must equal `cfg`).
pub fn train_isr_model(
    cfg: &IsrConfig,
    req: &TrainRequest<'_>,
    steps: usize,
    data: &IsrDataset,
    norm: &NormStats,
) -> Result<()> {
    let dir = req.dir.join(ISR_DIR);
    let device = Device::Cpu;
    let tcfg = train_config(&req.budget, steps, req.seed, req.progress);
    let mut trainer = if dir.join(hire_isr::checkpoint::CONFIG_FILE).exists() {
        hire_isr::Trainer::resume(&dir, Some(cfg), Some(tcfg), &device)?
    } else {
        hire_isr::Trainer::new(IsrModel::new(cfg, norm, &device)?, tcfg)?
    };
    trainer.train(data, Some(&dir))?;
    Ok(())
}

/// Load the ISR-model reasoner from `dir/isr`, checking its config against `expected`.
pub fn load_isr_reasoner(dir: &Path, expected: &IsrConfig, seed: u64) -> Result<IsrReasoner> {
    Ok(IsrReasoner::load(
        &dir.join(ISR_DIR),
        Some(expected),
        &Device::Cpu,
        seed,
    )?)
}

/// An empty-episodes check with a message that says what to do.
pub fn need_samples(episodes: &[Episode], method: &str) -> Result<IsrDataset> {
    let data = IsrDataset::new(episodes.to_vec());
    if data.is_empty() {
        return Err(Error::invalid(
            format!("{method} training data"),
            "the demos have no reasoner sample with a target chunk: generate demos first",
        ));
    }
    Ok(data)
}

// ----------------------------------------------------------------------------------------
// Flow matching
// ----------------------------------------------------------------------------------------

/// Flow-matching noise for a batch of `b`: `ε ~ N(0, I) [b, H, 7]`, `τ ~ Beta(α, β)` mapped to
/// `[0.001, 1]` (the ISR trainer's distribution).
pub fn flow_noise(
    rng: &mut ChaCha8Rng,
    b: usize,
    e: &ExpertConfig,
    device: &Device,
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

/// `L_flow = mean ‖v(x_τ, τ) − (ε − A)‖²` with `x_τ = τ ε + (1 − τ) A`, the expert attending
/// to `kv` and adding the late-fusion term `late` (if any) before its output projection.
pub fn flow_loss(
    expert: &ActionExpert,
    kv: &PrefixKv,
    late: Option<&Tensor>,
    actions: &Tensor,
    noise: &FlowNoise,
) -> candle_core::Result<Tensor> {
    let b = noise.tau.dim(0)?;
    let tau3 = noise.tau.reshape((b, 1, 1))?;
    let x = (noise.eps.broadcast_mul(&tau3)? + actions.broadcast_mul(&(1.0 - &tau3)?)?)?;
    let u = (&noise.eps - actions)?;
    let te = expert.time_embedding(&noise.tau)?;
    let v = expert.velocity_te_late(&x, &te, kv, late)?;
    (v - u)?.sqr()?.mean_all()
}

/// Standard-normal noise `[1, H, 7]` for one decision.
pub fn decision_noise(rng: &mut ChaCha8Rng, e: &ExpertConfig, device: &Device) -> Result<Tensor> {
    let n = e.horizon * ACTION_DIM;
    let eps: Vec<f32> = (0..n)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    Ok(Tensor::from_vec(eps, (1, e.horizon, ACTION_DIM), device)?)
}

/// Normalized actions `[1, H, 7]` → the absolute chunk from the current TCP pose, in the time
/// base of the training targets: `t0 = obs.t`, action `k` commanded at `obs.t + k·dt` (as in
/// the demonstrations and the ISR).
pub fn decode_chunk(
    obs: &Observation,
    a: &Tensor,
    norm: &NormStats,
    e: &ExpertConfig,
) -> Result<ActionChunk> {
    let a: Vec<f32> = a.flatten_all()?.to_vec1()?;
    let acts: Vec<[f64; ACTION_DIM]> = a
        .chunks(ACTION_DIM)
        .map(|r| {
            let mut o = [0.0; ACTION_DIM];
            for k in 0..ACTION_DIM {
                o[k] = norm.action_mean[k] + norm.action_std[k] * r[k] as f64;
            }
            o
        })
        .collect();
    Ok(hire_isr::data::decision_chunk(obs, e.chunk_dt_s, &acts))
}

/// `[B, T, 6]` raw wrench → normalized by separate force (N) and moment (N·m) scales.
pub fn normalize_wrench(w: &Tensor, norm: &NormStats) -> candle_core::Result<Tensor> {
    let f = 1.0 / norm.force_scale.max(1e-9) as f32;
    let m = 1.0 / norm.moment_scale.max(1e-9) as f32;
    let s = Tensor::from_vec(vec![f, f, f, m, m, m], 6, w.device())?;
    w.broadcast_mul(&s)
}

/// The newest bin of a history `[B, T, 6]`, mask `[B, T]` → normalized wrench `[B, 1, 6]`
/// (zero where the bin is invalid).
pub fn newest_wrench(
    h: &hire_core::HistoryTensors,
    norm: &NormStats,
) -> candle_core::Result<Tensor> {
    let t = h.wrench.dim(1)?;
    let w = h.wrench.narrow(1, t - 1, 1)?;
    let m = h.mask.narrow(1, t - 1, 1)?.unsqueeze(D::Minus1)?;
    normalize_wrench(&w, norm)?.broadcast_mul(&m)
}

// ----------------------------------------------------------------------------------------
// Optimizer steps
// ----------------------------------------------------------------------------------------

/// Drives AdamW steps over a set of named variables with the ISR trainer's schedule,
/// clipping and per-step seeding (`(seed, phase, step)`), so a resumed run takes exactly the
/// steps an uninterrupted one would.
pub struct StepTrainer {
    vars: Vec<(String, Var)>,
    opt: AdamW,
    cfg: TrainConfig,
    step: usize,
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
        let opt = AdamW::new(vars.clone(), cfg.weight_decay)?;
        Ok(StepTrainer {
            vars,
            opt,
            cfg,
            step: 0,
            salt: hire_isr::nn::fnv1a(phase.as_bytes()),
        })
    }

    /// Steps taken.
    pub fn step(&self) -> usize {
        self.step
    }
    /// Whether every step of the schedule is done.
    pub fn done(&self) -> bool {
        self.step >= self.cfg.steps
    }
    /// The schedule.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }
    /// The variables it updates.
    pub fn vars(&self) -> &[(String, Var)] {
        &self.vars
    }

    /// The seeded stream of the current step (batch indices, noise).
    pub fn rng(&self) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(
            self.cfg.seed
                ^ self.salt
                ^ (self.step as u64)
                    .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    .wrapping_add(1),
        )
    }

    /// `batch_size` sample indices in `0..n` from `rng`.
    pub fn batch_indices(&self, rng: &mut ChaCha8Rng, n: usize) -> Vec<usize> {
        (0..self.cfg.batch_size)
            .map(|_| rng.random_range(0..n.max(1)))
            .collect()
    }

    /// Backward through `loss`, clip, update; the step counter advances.
    pub fn apply(&mut self, loss: &Tensor) -> Result<StepRecord> {
        let l = loss.to_scalar::<f32>().ctx("loss value")?;
        if !l.is_finite() {
            return Err(Error::invalid(
                "training",
                format!("loss became {l} at step {}", self.step),
            ));
        }
        let grads: GradStore = loss.backward().ctx("backward")?;
        let gn = grad_norm(&grads, &self.vars)?;
        let scale = if self.cfg.grad_clip > 0.0 && gn > self.cfg.grad_clip {
            self.cfg.grad_clip / gn
        } else {
            1.0
        };
        let lr = self.cfg.lr_at(self.step);
        self.opt.step(&grads, lr, scale)?;
        let r = StepRecord {
            step: self.step,
            loss: l,
            grad_norm: gn,
            lr,
        };
        self.step += 1;
        Ok(r)
    }

    /// Whether a checkpoint is due after the step just taken.
    pub fn checkpoint_due(&self) -> bool {
        self.done()
            || (self.cfg.checkpoint_every > 0
                && self.step.is_multiple_of(self.cfg.checkpoint_every))
    }

    /// Save the optimizer moments to `path` (atomically).
    pub fn save_optimizer(&self, path: &Path) -> Result<()> {
        save_tensors(path, &self.opt.state()?)?;
        Ok(())
    }

    /// Restore optimizer moments from `path` and set the step counter.
    pub fn restore(&mut self, path: &Path, step: usize) -> Result<()> {
        let s = candle_core::safetensors::load(path, &Device::Cpu)
            .map_err(|e| Error::checkpoint(path, format!("cannot read optimizer state: {e}")))?;
        self.opt.load_state(s, path)?;
        self.step = step;
        Ok(())
    }

    /// A progress bar for this phase (hidden unless `cfg.progress`).
    pub fn progress_bar(&self, label: &str) -> indicatif::ProgressBar {
        if !self.cfg.progress {
            return indicatif::ProgressBar::hidden();
        }
        let b = indicatif::ProgressBar::new(self.cfg.steps as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
            "{label} {{bar:30}} {{pos}}/{{len}} [{{elapsed_precise}}<{{eta_precise}}] {{msg}}"
        )) {
            b.set_style(style);
        }
        b.set_position(self.step as u64);
        b
    }
}

/// The variables of `varmap` whose name starts with one of `prefixes`, sorted by name.
pub fn vars_with_prefix(varmap: &VarMap, prefixes: &[&str]) -> Vec<(String, Var)> {
    hire_isr::nn::named_vars(varmap)
        .into_iter()
        .filter(|(n, _)| prefixes.iter().any(|p| n.starts_with(p)))
        .collect()
}

// ----------------------------------------------------------------------------------------
// Checkpoints
// ----------------------------------------------------------------------------------------

/// Config file of a baseline checkpoint.
pub const CONFIG_FILE: &str = "config.toml";
/// Parameter file of a baseline checkpoint.
pub const MODEL_FILE: &str = "model.safetensors";

/// The optimizer-state file of training phase `phase`.
pub fn optimizer_file(phase: &str) -> String {
    format!("optimizer-{phase}.safetensors")
}

/// What a baseline checkpoint's `config.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta<C> {
    /// Format tag, `hire-baselines/<method>/<version>`.
    pub format: String,
    /// The model config.
    pub model: C,
    /// Dataset normalization statistics.
    pub norm: NormStats,
    /// Steps taken per training phase (e.g. `vae`, `policy`).
    #[serde(default)]
    pub progress: BTreeMap<String, usize>,
}

/// Save parameters, optimizer states and `config.toml` (last) into `dir`, each atomically.
pub fn save_checkpoint<C: Serialize>(
    dir: &Path,
    meta: &CheckpointMeta<C>,
    varmap: &VarMap,
    optimizers: &[(&str, &StepTrainer)],
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let tensors: HashMap<String, Tensor> = hire_isr::nn::named_vars(varmap)
        .into_iter()
        .map(|(k, v)| (k, v.as_tensor().clone()))
        .collect();
    save_tensors(&dir.join(MODEL_FILE), &tensors)?;
    for (phase, t) in optimizers {
        t.save_optimizer(&dir.join(optimizer_file(phase)))?;
    }
    let text = toml::to_string(meta)
        .map_err(|e| Error::checkpoint(dir, format!("cannot serialize config: {e}")))?;
    write_atomic(&dir.join(CONFIG_FILE), text.as_bytes())?;
    Ok(())
}

/// Read `config.toml` of a baseline checkpoint, checking its format tag and (if given) that
/// its model config equals `expected`; a mismatch lists every differing key.
pub fn read_checkpoint<C: Serialize + DeserializeOwned + PartialEq>(
    dir: &Path,
    format: &str,
    expected: Option<&C>,
) -> Result<CheckpointMeta<C>> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| Error::Io {
        path: path.clone(),
        source,
    })?;
    let meta: CheckpointMeta<C> = toml::from_str(&text).map_err(|e| {
        Error::checkpoint(
            &path,
            format!("not a valid `{format}` checkpoint config: {e}"),
        )
    })?;
    if meta.format != format {
        return Err(Error::checkpoint(
            &path,
            format!("format `{}`, this method reads `{format}`", meta.format),
        ));
    }
    if let Some(exp) = expected {
        if exp != &meta.model {
            let a = toml::Value::try_from(&meta.model)
                .map_err(|e| Error::checkpoint(&path, e.to_string()))?;
            let b =
                toml::Value::try_from(exp).map_err(|e| Error::checkpoint(&path, e.to_string()))?;
            let mut d = Vec::new();
            toml_diff("model", &a, &b, &mut d);
            return Err(Error::checkpoint(
                &path,
                format!(
                    "model config does not match the method config: {} (delete the checkpoint dir to retrain)",
                    d.join("; ")
                ),
            ));
        }
    }
    Ok(meta)
}

/// Set every variable of `varmap` from `dir/model.safetensors`, checking names and shapes.
pub fn load_vars(varmap: &VarMap, dir: &Path) -> Result<()> {
    let path = dir.join(MODEL_FILE);
    let mut file = candle_core::safetensors::load(&path, &Device::Cpu)
        .map_err(|e| Error::checkpoint(&path, format!("cannot read tensors: {e}")))?;
    for (name, var) in hire_isr::nn::named_vars(varmap) {
        let t = file.remove(&name).ok_or_else(|| {
            Error::checkpoint(
                &path,
                format!(
                    "tensor `{name}` is missing: the file was written by a different model config"
                ),
            )
        })?;
        if t.dims() != var.dims() {
            return Err(Error::checkpoint(
                &path,
                format!(
                    "tensor `{name}` has shape {:?} in the file, the config builds {:?}",
                    t.dims(),
                    var.dims()
                ),
            ));
        }
        var.set(&t.to_dtype(var.dtype())?)?;
    }
    if let Some(extra) = file.keys().min() {
        return Err(Error::checkpoint(
            &path,
            format!(
                "unexpected tensor `{extra}` ({} extra): the file was written by a different model config",
                file.len()
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parts(reasoner: bool, executor: Option<&str>) -> BTreeMap<String, PartConfig> {
        let mut m = BTreeMap::new();
        if reasoner {
            m.insert(
                "reasoner".into(),
                PartConfig::parse("type = \"rdp\"").unwrap(),
            );
        }
        if let Some(t) = executor {
            m.insert(
                "executor".into(),
                PartConfig::parse(&format!("type = \"{t}\"")).unwrap(),
            );
        }
        m
    }

    #[test]
    fn reasoner_and_executor_names_what_is_missing_or_wrong() {
        let ok = parts(true, Some("rdp-fast"));
        let (r, e) = reasoner_and_executor(&ok, "rdp", "rdp-fast", "the decoder").unwrap();
        assert_eq!(
            (r.type_name.as_str(), e.type_name.as_str()),
            ("rdp", "rdp-fast")
        );
        let err = |p| {
            reasoner_and_executor(&p, "rdp", "rdp-fast", "the decoder")
                .unwrap_err()
                .to_string()
        };
        assert!(err(parts(false, Some("rdp-fast"))).contains("[policy.reasoner]"));
        let missing = err(parts(true, None));
        assert!(
            missing.contains("[policy.executor] type = \"rdp-fast\"")
                && missing.contains("the decoder"),
            "{missing}"
        );
        let wrong = err(parts(true, Some("ime")));
        assert!(
            wrong.contains("`ime`") && wrong.contains("must be `rdp-fast`"),
            "{wrong}"
        );
    }
}
