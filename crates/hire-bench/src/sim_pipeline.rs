//! The real pipeline on the simulator: hire-sim's scripted experts write the demos, hire-isr
//! and hire-ime train the reasoner and the executor, and hire-robot's cross-rate runtime rolls
//! the trained policy out on the simulated arm.
//!
//! # How it works
//! 1. [`SimDemos`]: `count` expert episodes of a task (hire-sim experts driven by hire-ime's
//!    `contact-hysteresis` arbiter and `selection-hybrid` controller), safetensors + JSON.
//! 2. [`SimTrainer`] for methods whose reasoner is `type = "isr"`:
//!    - the ISR ([`isr_config`] maps `[policy.reasoner]`, `[policy.resampler]` and
//!      `[policy.encoder]` onto `hire_isr::IsrConfig`) trains for `(1 − executor_share)` of the
//!      profile's steps, checkpointed under `<ckpt>/isr`;
//!    - with an executor (`[policy.executor] type = "ime"`), the CCE of every demonstrated
//!      contact interval is computed by the trained ISR at its last decision before onset
//!      (`cce = "zero"` for the `no-cce` ablation), the task's manifold is built from each
//!      interval's contact entry, the expert's commands become targets through its chart, and
//!      the IME trains for the rest of the steps under `<ckpt>/ime`.
//! 3. [`SimEvaluator`]: builds the [`Policy`] (ISR reasoner, IME executor with the task's
//!    manifold and projector, controller, arbiter) and runs `rollouts_per_task` episodes on
//!    held-out seeds (plus the unseen objects for `transparent`) with
//!    [`hire_robot::run_episode`]; aliased decision states are scored offline on held-out expert
//!    episodes (the same states for every method, decoded from the predicted chunk).
//!
//! Seeds: demos use the cell seed; evaluation rollouts use `seed + 1_000_000 + i`, which the
//! experts never saw.

use crate::cell::{Cell, CellResult, DecisionPrediction, EpisodeResult, Split};
use crate::config::{MethodConfig, Profile};
use crate::pipeline::{DemoSource, Evaluator, Trainer};
use crate::{Error, Result};
use candle_core::Device;
use hire_baselines::common::{
    base_isr_config, split_params, table_of, BackboneParams, BACKBONE_KEYS,
};
use hire_core::config::PartConfig;
use hire_core::dataset::{ContactInterval, Episode};
use hire_core::registry::{ArbiterPlugin, ControllerPlugin, ManifoldPlugin};
use hire_core::{
    AuthorityArbiter, ContactEntry, ExecutorParts, HybridController, ManifoldFactory, Policy,
    Reasoner,
};
use hire_ime::network::{self as ime, ImeAblation, ImeNetConfig, ImeTrainConfig};
use hire_ime::{BoxProjector, QpConfig, QpProjector};
use hire_isr::{IsrConfig, IsrDataset, IsrModel, IsrReasoner};
use hire_sim::dataset::{self as simdata, DatasetConfig};
use hire_sim::{SimConfig, TaskKind, Variation};
use serde::Deserialize;
use std::path::Path;

/// Seed offset of evaluation rollouts and held-out decision episodes.
pub const EVAL_SEED_OFFSET: u64 = 1_000_000;

fn step_err(step: &'static str) -> impl Fn(String) -> Error {
    move |message| Error::Step { step, message }
}

fn task_kind(task: &str) -> Result<TaskKind> {
    task.parse::<TaskKind>().map_err(|e| Error::Step {
        step: "task",
        message: format!("{e}"),
    })
}

/// The expert's arbiter and controller: hire-ime's defaults, against the task's limits.
pub fn expert_parts(
    limits: &hire_core::Limits,
) -> Result<(Box<dyn AuthorityArbiter>, Box<dyn HybridController>)> {
    let arb = ArbiterPlugin::build(&PartConfig::inline(
        "contact-hysteresis",
        toml::Table::new(),
    ))?;
    let ctl = ControllerPlugin::build(
        &PartConfig::inline("selection-hybrid", toml::Table::new()),
        limits,
    )?;
    Ok((arb, ctl))
}

fn task_limits(task: TaskKind) -> Result<hire_core::Limits> {
    hire_sim::Sim::new(task, 0, SimConfig::default())
        .map(|s| s.limits())
        .map_err(|e| Error::Step {
            step: "demos",
            message: e.to_string(),
        })
}

/// Demonstrations from hire-sim's scripted experts.
#[derive(Debug, Clone, Default)]
pub struct SimDemos {
    /// Worker threads for episode generation (`None`: rayon's default).
    pub threads: Option<usize>,
    /// Show progress bars.
    pub progress: bool,
}

impl DemoSource for SimDemos {
    fn demos(&self, task: &str, seed: u64, count: usize, dir: &Path) -> Result<()> {
        let kind = task_kind(task)?;
        let limits = task_limits(kind)?;
        let cfg = DatasetConfig {
            episodes: count,
            seed,
            threads: self.threads,
            progress: self.progress,
            ..DatasetConfig::default()
        };
        // Check the parts once up front so a config error is reported, not hidden in a worker.
        expert_parts(&limits)?;
        let parts = move || expert_parts(&limits).expect("checked above");
        simdata::write_dataset(dir, kind, &cfg, &parts)
            .map(|_| ())
            .map_err(|e| step_err("demos")(e.to_string()))
    }
}

/// HIRE's own `[policy.reasoner]` keys beside the backbone sizes it shares with the
/// baselines ([`BackboneParams`]).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ForecastParams {
    #[serde(default = "default_forecast_horizon")]
    forecast_horizon: usize,
    #[serde(default = "default_forecast_hidden")]
    forecast_hidden: usize,
    #[serde(default)]
    forecast_weight: f64,
}

fn default_forecast_horizon() -> usize {
    10
}
fn default_forecast_hidden() -> usize {
    256
}

/// Reasoner types the sim pipeline trains itself: HIRE's ISR. Every other type (the
/// baselines of DESIGN.md §7, `vision-only` and `naive-force` included) is trained by its
/// `hire-baselines` method plugin.
pub const ISR_REASONERS: [&str; 1] = ["isr"];

/// `[policy.executor]` of a method whose executor is the IME.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ImeParams {
    cce: String,
    projection: String,
    visual: String,
    cnn_channels: [usize; 3],
    gru_hidden: usize,
    history_steps: usize,
    loss_rho: f64,
    loss_perp: f64,
    loss_wrench: f64,
    loss_selection: f64,
    /// `false`: the `no-wrench-regulation` ablation (S forced to all-motion, W_ref zero).
    #[serde(default = "default_true")]
    wrench_regulation: bool,
    /// Extra free-space waits (s, each in [0, 60]) before the demonstrated approach under
    /// which each interval's CCE is also computed; every IME training sample takes one of the
    /// interval's CCEs (the demonstrated one or a delayed one) at random. Empty: the
    /// demonstrated timing only.
    #[serde(default)]
    cce_delays_s: Vec<f64>,
    /// Extra sampling weight of the IME's transition ticks (phase changes inside an interval,
    /// e.g. the latch's end-stop and unload): they weigh `1 + transition_boost`, the others 1.
    #[serde(default)]
    transition_boost: f64,
    /// Scale of the IME's progress target `ρ − ρ_entry` (m or rad, per manifold). Absent: the
    /// RMS of that target over the demonstrations, so it is O(1) whatever the manifold's units
    /// (a fixed 0.01 made the latch's ρ, up to 2 rad, about 200 and drowned the wrench loss).
    #[serde(default)]
    rho_scale: Option<f64>,
    /// The IME's learned release request (`hire_ime::network::ImeNetConfig::release_head`):
    /// a fifth head, trained to say "release" on the last `release_window_s` of every
    /// demonstrated interval that was released; the executor asks the arbiter to hand back
    /// after `release_confirm_ticks` such ticks in a row. Off when absent.
    #[serde(default)]
    release_head: bool,
    #[serde(default = "default_release_window_s")]
    release_window_s: f64,
    #[serde(default = "default_release_confirm_ticks")]
    release_confirm_ticks: usize,
    /// What the IME's progress target is measured from: `"entry"` (ρ* − ρ at contact entry,
    /// the default) or `"current"` (ρ* − ρ of the measured pose at the tick: the command's
    /// lead over the robot).
    #[serde(default)]
    rho_reference: Option<String>,
    /// Seed of the IME's initialization, CCE-variant draws and batch sampling; absent: the
    /// cell's seed. Set it to measure how much an IME result owes to its draw with the
    /// reasoner held fixed (the ISR trains with the cell's seed either way).
    #[serde(default)]
    ime_seed: Option<u64>,
    /// Dwell augmentation of the IME's training data (`ImeNetConfig::dwell_ticks`): extra
    /// dwell lengths (50 Hz ticks) before each demonstrated final transition. Empty: off.
    #[serde(default)]
    dwell_ticks: Vec<usize>,
    /// λR of the release head's BCE.
    #[serde(default = "default_loss_release")]
    loss_release: f64,
    /// Weight of the release head's (rare) positive ticks in its BCE.
    #[serde(default = "default_release_pos_weight")]
    release_pos_weight: f64,
}

fn default_release_window_s() -> f64 {
    ImeNetConfig::default().release_window_s
}
fn default_release_confirm_ticks() -> usize {
    ImeNetConfig::default().release_confirm_ticks
}
fn default_loss_release() -> f64 {
    ime::LossWeights::default().release
}
fn default_release_pos_weight() -> f64 {
    ime::LossWeights::default().release_pos_weight
}

fn default_true() -> bool {
    true
}

/// The `hire_isr::IsrConfig` a method config describes.
pub fn isr_config(method: &MethodConfig, seed: u64) -> Result<IsrConfig> {
    let part = method.parts.get("reasoner").ok_or_else(|| Error::Config {
        file: method.doc.name().to_string(),
        message: "`[policy.reasoner]` is missing".into(),
    })?;
    if !ISR_REASONERS.contains(&part.type_name.as_str()) {
        return Err(Error::Missing {
            step: "train",
            part: "a trainer for this reasoner type",
            detail: format!(
                "`{}` (from {}) is not built by the sim pipeline yet; it trains {}",
                part.type_name,
                part.site.file,
                ISR_REASONERS.map(|r| format!("`{r}`")).join(", ")
            ),
        });
    }
    let (b, p): (BackboneParams, ForecastParams) = split_params(part, &BACKBONE_KEYS)?;
    let mut cfg = base_isr_config(&b, seed);
    if let Some(r) = method.parts.get("resampler") {
        cfg.resampler = table_of(r);
    }
    if let Some(e) = method.parts.get("encoder") {
        cfg.encoder = table_of(e);
    }
    cfg.forecast.horizon = p.forecast_horizon;
    cfg.forecast.hidden = p.forecast_hidden;
    cfg.forecast.lambda = if part.type_name == "isr" {
        p.forecast_weight
    } else {
        0.0
    };
    cfg.validate().map_err(|e| Error::Config {
        file: part.site.file.clone(),
        message: format!("`[policy.reasoner]` gives an invalid ISR: {e}"),
    })?;
    Ok(cfg)
}

fn ime_params(method: &MethodConfig) -> Result<Option<ImeParams>> {
    match method.parts.get("executor") {
        None => Ok(None),
        Some(part) if part.type_name == "ime" => {
            let p: ImeParams = part.params()?;
            if let Some(d) = p
                .cce_delays_s
                .iter()
                .find(|d| !(d.is_finite() && (0.0..=60.0).contains(*d)))
            {
                return Err(Error::Config {
                    file: part.site.file.clone(),
                    message: format!(
                        "`[policy.executor] cce_delays_s` holds {d}: expected seconds in [0, 60], \
                         e.g. cce_delays_s = [1.0, 2.0, 4.0]"
                    ),
                });
            }
            if let Some(s) = p.rho_scale.filter(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(Error::Config {
                    file: part.site.file.clone(),
                    message: format!(
                        "`[policy.executor] rho_scale = {s}`: expected a positive scale (m or \
                         rad), or leave it out to take the demonstrations' RMS"
                    ),
                });
            }
            for (key, v) in [
                ("loss_release", p.loss_release),
                ("release_pos_weight", p.release_pos_weight),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(Error::Config {
                        file: part.site.file.clone(),
                        message: format!(
                            "`[policy.executor] {key} = {v}`: expected a finite number ≥ 0"
                        ),
                    });
                }
            }
            if !(p.transition_boost.is_finite() && p.transition_boost >= 0.0) {
                return Err(Error::Config {
                    file: part.site.file.clone(),
                    message: format!(
                        "`[policy.executor] transition_boost = {}`: expected a number ≥ 0 \
                         (0 = uniform sampling)",
                        p.transition_boost
                    ),
                });
            }
            Ok(Some(p))
        }
        Some(p) => Err(Error::Missing {
            step: "train",
            part: "a trainer for this executor type",
            detail: format!("`{}` from {}", p.type_name, p.site.file),
        }),
    }
}

fn manifold_part(method: &MethodConfig, task: &str) -> Result<PartConfig> {
    method
        .manifolds
        .get(task)
        .cloned()
        .ok_or_else(|| Error::Config {
            file: method.doc.name().to_string(),
            message: format!("`[policy.manifold.{task}]` is missing: which manifold the executor uses on this task"),
        })
}

fn manifold_factory(part: PartConfig) -> ManifoldFactory {
    Box::new(move |e: &ContactEntry| ManifoldPlugin::build(&part, e))
}

fn net_config(p: &ImeParams, transverse_dim: usize, cce_dim: usize) -> Result<ImeNetConfig> {
    let visual = match p.visual.as_str() {
        "small-cnn" => ime::VisualEncoder::SmallCnn,
        "resnet18" => ime::VisualEncoder::Resnet18,
        "none" => ime::VisualEncoder::None,
        other => {
            return Err(Error::Step {
                step: "train IME",
                message: format!(
                    "`[policy.executor] visual = \"{other}\"`: expected \"small-cnn\", \"resnet18\" or \"none\""
                ),
            })
        }
    };
    Ok(ImeNetConfig {
        visual,
        channels: p.cnn_channels,
        gru_hidden: p.gru_hidden,
        history_steps: p.history_steps,
        cce_dim,
        transverse_dim,
        rho_reference: match p.rho_reference.as_deref() {
            None | Some("entry") => ime::RhoReference::Entry,
            Some("current") => ime::RhoReference::Current,
            Some(other) => {
                return Err(Error::Step {
                    step: "train IME",
                    message: format!(
                        "`[policy.executor] rho_reference = \"{other}\"`: expected \"entry\" or \"current\""
                    ),
                })
            }
        },
        dwell_ticks: p.dwell_ticks.clone(),
        release_head: p.release_head,
        release_window_s: p.release_window_s,
        release_confirm_ticks: p.release_confirm_ticks,
        ..ImeNetConfig::default()
    })
}

fn ablation(p: &ImeParams) -> Result<ImeAblation> {
    let no_cce = match p.cce.as_str() {
        "latched" => false,
        "zero" => true,
        other => {
            return Err(Error::Step {
                step: "IME",
                message: format!(
                    "`[policy.executor] cce = \"{other}\"`: expected \"latched\" or \"zero\""
                ),
            })
        }
    };
    match p.projection.as_str() {
        "manifold-qp" | "box-clamp" => {}
        other => {
            return Err(Error::Step {
                step: "IME",
                message: format!(
                    "`[policy.executor] projection = \"{other}\"`: expected \"manifold-qp\" or \"box-clamp\""
                ),
            })
        }
    }
    Ok(ImeAblation {
        no_cce,
        no_wrench_regulation: !p.wrench_regulation,
    })
}

/// The CCE the runtime would latch for `interval`: the ISR's output at the last reasoner
/// sample before onset, had the episode first waited `delay_s` seconds in free space (0: as
/// demonstrated; see [`crate::perturb::delayed_start`]), as when a policy takes longer than
/// the expert to reach the contact.
/// `log` is the episode's wrench log (`ep.wrench_log()`, built once per episode).
fn interval_cce(
    reasoner: &mut IsrReasoner,
    ep: &Episode,
    log: &hire_core::WrenchLog,
    interval: &ContactInterval,
    delay_s: f64,
) -> Vec<f32> {
    let Some(sample) = ep.reasoner.iter().rev().find(|s| s.obs.t <= interval.start) else {
        return Vec::new();
    };
    let first_contact = ep.intervals.first().map(|iv| iv.start);
    let (obs, log) = crate::perturb::delayed_start(&sample.obs, log, delay_s, first_contact);
    reasoner.reset();
    reasoner
        .reason(&obs, &log)
        .map(|o| o.cce.data)
        .unwrap_or_default()
}

/// The RMS (m or rad) of the IME's progress target `ρ* − ρ_ref` (`ρ_ref` per `cfg`'s
/// `rho_reference`) over every executor sample of `episodes`, floored at 1e-4; `None` without
/// executor samples.
fn rho_rms(
    cfg: &ImeNetConfig,
    episodes: &[Episode],
    manifold_for: &ime::dataset::IntervalManifold<'_>,
) -> Result<Option<f64>> {
    let (mut sum, mut n) = (0.0, 0usize);
    for ep in episodes {
        for (j, iv) in ep.intervals.iter().enumerate() {
            let m = manifold_for(iv)?;
            let rho_entry = m.chart(&iv.entry.tcp_pose).0;
            for s in ep.executor.iter().filter(|s| s.interval == j) {
                let origin =
                    ime::targets::rho_origin(cfg, m.as_ref(), rho_entry, &s.state.tcp_pose);
                let r = ime::targets::extract_target(&s.expert, m.as_ref(), origin).rho_rel;
                if r.is_finite() {
                    sum += r * r;
                    n += 1;
                }
            }
        }
    }
    Ok((n > 0).then(|| (sum / n as f64).sqrt().max(1e-4)))
}

/// The demos of `dir` that completed every stage: every method trains on the same successful
/// demonstrations (a scripted expert's perturbation can end in a failure, e.g. an overload
/// while recovering from an injected drift; those episodes are not demonstrations of the task).
/// Recovered perturbations are kept.
pub fn successful_demos(dir: &Path) -> Result<Vec<Episode>> {
    let (_, mut episodes) =
        simdata::read_dataset(dir).map_err(|e| step_err("train")(e.to_string()))?;
    episodes.retain(|e| !e.meta.stages.is_empty() && e.meta.stages.iter().all(|s| s.success));
    if episodes.is_empty() {
        return Err(Error::Step {
            step: "train",
            message: format!(
                "no demo in {} completed every stage; generate more with `hire-bench demos`",
                dir.display()
            ),
        });
    }
    Ok(episodes)
}

/// Trains `isr` reasoners and `ime` executors on sim demos.
#[derive(Debug, Clone, Default)]
pub struct SimTrainer {
    /// Show progress bars.
    pub progress: bool,
}

impl Trainer for SimTrainer {
    fn check(&self, method: &MethodConfig) -> Result<()> {
        if crate::baselines::is_baseline(method) {
            return crate::baselines::check(method);
        }
        isr_config(method, 0)?;
        if let Some(p) = ime_params(method)? {
            ablation(&p)?;
            // Sizes and release settings, before hours of ISR training (the manifold's
            // transverse dimension and the CCE width are only known then; any will do here).
            net_config(&p, 2, 128)?
                .validate()
                .map_err(|e| Error::Config {
                    file: method.doc.name().to_string(),
                    message: format!("`[policy.executor]`: {e}"),
                })?;
        }
        Ok(())
    }

    fn train(
        &self,
        method: &MethodConfig,
        task: &str,
        seed: u64,
        steps: u64,
        demos: &Path,
        dir: &Path,
    ) -> Result<()> {
        let episodes = successful_demos(demos)?;
        if crate::baselines::is_baseline(method) {
            return crate::baselines::train(
                method,
                task,
                seed,
                steps,
                episodes,
                dir,
                self.progress,
            );
        }
        let isr_cfg = isr_config(method, seed)?;
        let ime_p = ime_params(method)?;
        let b = &method.train;
        let share = if ime_p.is_some() {
            b.executor_share.clamp(0.0, 0.9)
        } else {
            0.0
        };
        let isr_steps = ((steps as f64) * (1.0 - share)).round().max(1.0) as usize;
        let ime_steps = (steps as usize).saturating_sub(isr_steps).max(1);
        let device = Device::Cpu;
        let data = IsrDataset::new(episodes.clone());
        let tcfg = hire_isr::TrainConfig {
            steps: isr_steps,
            batch_size: b.batch_size,
            lr: b.learning_rate,
            weight_decay: b.weight_decay,
            warmup_steps: b.warmup_steps as usize,
            grad_clip: b.grad_clip,
            seed,
            checkpoint_every: (isr_steps / 4).max(1),
            progress: self.progress,
            ..hire_isr::TrainConfig::default()
        };
        let isr_dir = dir.join("isr");
        // An interrupted run left periodic checkpoints: go on from the last one.
        let mut trainer = if isr_dir.join(hire_isr::checkpoint::CONFIG_FILE).exists() {
            hire_isr::Trainer::resume(&isr_dir, Some(&isr_cfg), Some(tcfg), &device)
        } else {
            let model = IsrModel::new(&isr_cfg, &data.stats(&isr_cfg), &device)
                .map_err(|e| step_err("train ISR")(e.to_string()))?;
            hire_isr::Trainer::new(model, tcfg)
        }
        .map_err(|e| step_err("train ISR")(e.to_string()))?;
        trainer
            .train(&data, Some(&isr_dir))
            .map_err(|e| step_err("train ISR")(e.to_string()))?;
        let Some(p) = ime_p else {
            return Ok(());
        };
        let model = trainer.into_model();
        let cce_dim = model.cce_dim();
        let mut reasoner =
            IsrReasoner::new(model, seed).map_err(|e| step_err("train IME")(e.to_string()))?;
        let abl = ablation(&p)?;
        let mpart = manifold_part(method, task)?;
        let probe = episodes
            .iter()
            .flat_map(|e| e.intervals.iter())
            .next()
            .ok_or_else(|| Error::Step {
                step: "train IME",
                message: format!(
                    "the {task} demos in {} have no contact interval",
                    demos.display()
                ),
            })?;
        let dim = ManifoldPlugin::build(&mpart, &probe.entry)?.transverse_dim();
        let manifold_for = |iv: &ContactInterval| ManifoldPlugin::build(&mpart, &iv.entry);
        let mut net_cfg = net_config(&p, dim, cce_dim)?;
        net_cfg.rho_scale = match p.rho_scale {
            Some(s) => s,
            None => rho_rms(&net_cfg, &episodes, &manifold_for)?.unwrap_or(net_cfg.rho_scale),
        };
        let ime_seed = p.ime_seed.unwrap_or(seed);
        let mut ds = ime::dataset::ImeDataset::new(net_cfg.clone())
            .with_transition_boost(p.transition_boost);
        let mut delays = vec![0.0];
        delays.extend(p.cce_delays_s.iter().copied().filter(|d| *d > 0.0));
        for ep in &episodes {
            let log = ep.wrench_log();
            let cces: Vec<Vec<Vec<f32>>> = ep
                .intervals
                .iter()
                .map(|iv| {
                    if abl.no_cce {
                        vec![vec![0.0; cce_dim]]
                    } else {
                        delays
                            .iter()
                            .map(|d| interval_cce(&mut reasoner, ep, &log, iv, *d))
                            .collect()
                    }
                })
                .collect();
            ds.add_episode_with_cce_variants(ep, &manifold_for, &|_, j| cces[j].clone(), ime_seed)
                .map_err(|e| step_err("train IME")(e.to_string()))?;
        }
        let itcfg = ImeTrainConfig {
            steps: ime_steps,
            batch_size: b.batch_size,
            lr: 1e-3,
            warmup: (ime_steps / 10).max(1),
            weight_decay: b.weight_decay,
            grad_clip: b.grad_clip,
            seed: ime_seed,
            checkpoint_every: (ime_steps / 4).max(1),
            loss: ime::LossWeights {
                rho: p.loss_rho,
                delta_perp: p.loss_perp,
                wrench: p.loss_wrench,
                selection: p.loss_selection,
                release: p.loss_release,
                release_pos_weight: p.release_pos_weight,
            },
        };
        ime::train::train_ime(&ds, &itcfg, Some(&dir.join("ime")), self.progress)
            .map_err(|e| step_err("train IME")(e.to_string()))?;
        Ok(())
    }
}

/// Rolls trained policies out on the simulator.
#[derive(Debug, Clone, Default)]
pub struct SimEvaluator {
    /// Show progress bars.
    pub progress: bool,
}

/// Build the trained policy of `method` for `task` from a checkpoint dir.
pub fn load_policy(
    method: &MethodConfig,
    task: &str,
    seed: u64,
    checkpoint: &Path,
) -> Result<Policy> {
    if crate::baselines::is_baseline(method) {
        return crate::baselines::load_policy(method, task, seed, checkpoint);
    }
    let device = Device::Cpu;
    let isr_cfg = isr_config(method, seed)?;
    let reasoner = IsrReasoner::load(&checkpoint.join("isr"), Some(&isr_cfg), &device, seed)
        .map_err(|e| step_err("eval")(e.to_string()))?;
    let limits = method.limits_for(task).clone();
    let controller = ControllerPlugin::build(
        method
            .parts
            .get("controller")
            .ok_or_else(|| Error::Config {
                file: method.doc.name().to_string(),
                message: "`[policy.controller]` is missing".into(),
            })?,
        &limits,
    )?;
    let arbiter = match method.parts.get("arbiter") {
        Some(p) => ArbiterPlugin::build(p)?,
        None => ArbiterPlugin::build(&PartConfig::inline("always-reasoner", toml::Table::new()))?,
    };
    let executor = match ime_params(method)? {
        None => None,
        Some(p) => {
            let mpart = manifold_part(method, task)?;
            let (model, _) = ime::train::load(&checkpoint.join("ime"), None, &device)
                .map_err(|e| step_err("eval")(e.to_string()))?;
            let ex = ime::ImeExecutor::new(model, manifold_factory(mpart.clone()), ablation(&p)?);
            let projector: Box<dyn hire_core::Projector> =
                if p.projection == "box-clamp" || mpart.type_name == "cartesian" {
                    Box::new(BoxProjector::new())
                } else {
                    Box::new(QpProjector::new(QpConfig::default()))
                };
            Some(ExecutorParts {
                executor: Box::new(ex),
                manifold: manifold_factory(mpart),
                projector,
            })
        }
    };
    Ok(Policy {
        name: method.meta.name.clone(),
        reasoner: Box::new(reasoner),
        executor,
        controller,
        arbiter,
    })
}

fn rollout(
    policy: &mut Policy,
    kind: TaskKind,
    seed: u64,
    variation: Variation,
    profile: &Profile,
    limits: &hire_core::Limits,
) -> Result<hire_robot::EpisodeRecord> {
    let sim_cfg = SimConfig {
        variation,
        ..SimConfig::default()
    };
    let mut backend = hire_robot::sim::hire_sim_adapter::hire_sim_backend(kind, seed, sim_cfg)
        .map_err(|e| step_err("eval")(e.to_string()))?;
    let mut rt = hire_robot::RuntimeConfig {
        limits: limits.clone(),
        ..hire_robot::RuntimeConfig::default()
    };
    rt.episode.max_duration_s = profile.max_episode_s;
    hire_robot::run_episode(policy, &mut backend, &rt, seed)
        .map_err(|e| step_err("eval")(e.to_string()))
}

/// Seed of the evaluation-time history shuffle (Fig. 3, "shuffled at test").
const TEST_SHUFFLE_SEED: u64 = 0x5348_5546;

/// The reasoner's history window: `[policy.reasoner] window_s` when it is a number, else the
/// ISR default.
fn history_window(method: &MethodConfig) -> std::time::Duration {
    let w = method
        .parts
        .get("reasoner")
        .and_then(|p| p.params.get("window_s"))
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        .filter(|w| w.is_finite() && *w > 0.0)
        .unwrap_or_else(|| IsrConfig::default().window_s);
    std::time::Duration::from_secs_f64(w)
}

impl Evaluator for SimEvaluator {
    fn eval(
        &self,
        cell: &Cell,
        method: &MethodConfig,
        profile: &Profile,
        checkpoint: &Path,
    ) -> Result<CellResult> {
        let kind = task_kind(&cell.task)?;
        let mut policy = load_policy(method, &cell.task, cell.seed, checkpoint)?;
        let limits = method.limits_for(&cell.task).clone();
        let mut result = CellResult::empty(cell);
        let mut runs: Vec<(u64, Variation, Split, Option<String>)> = (0..profile.rollouts_per_task)
            .map(|i| {
                (
                    cell.seed + EVAL_SEED_OFFSET + i as u64,
                    Variation::Train,
                    Split::Seen,
                    None,
                )
            })
            .collect();
        if kind == TaskKind::Transparent {
            for o in 0..profile.unseen_objects.min(4) {
                for r in 0..profile.unseen_rollouts_per_object {
                    runs.push((
                        cell.seed + 2 * EVAL_SEED_OFFSET + (o * 100 + r) as u64,
                        Variation::Unseen(o as u8),
                        Split::Unseen,
                        Some(format!("unseen-{o}")),
                    ));
                }
            }
        }
        for (seed, variation, split, object) in runs {
            let rec = rollout(&mut policy, kind, seed, variation, profile, &limits)?;
            result.episodes.push(EpisodeResult {
                seed,
                split,
                object,
                stages: rec.stages.clone(),
                metrics: rec.metrics.clone(),
                duration_s: rec.duration_s,
            });
        }
        // Aliased decision states, offline on held-out expert episodes.
        let held = simdata::generate(
            kind,
            &DatasetConfig {
                episodes: profile.rollouts_per_task.max(1),
                seed: cell.seed + EVAL_SEED_OFFSET,
                progress: self.progress,
                ..DatasetConfig::default()
            },
            &{
                let l = task_limits(kind)?;
                move || expert_parts(&l).expect("default expert parts build")
            },
        )
        .map_err(|e| step_err("eval")(e.to_string()))?;
        let data = IsrDataset::new(held);
        let window = history_window(method);
        for i in 0..data.len() {
            let Some((s, log)) = data.sample(i) else {
                continue;
            };
            let Some(dp) = &s.decision else { continue };
            policy.reasoner.reset();
            let out = policy
                .reasoner
                .reason(&s.obs, log)
                .map_err(|e| step_err("eval")(e.to_string()))?;
            result.decisions.push(DecisionPrediction {
                decision: dp.name.clone(),
                label: dp.label,
                predicted: dp.decode(&s.obs.tcp_pose, &out.chunk),
            });
            // The same state with the window's samples permuted (Fig. 3, shuffled at test).
            let shuffled = crate::perturb::shuffle_window(log, s.obs.t, window, TEST_SHUFFLE_SEED);
            policy.reasoner.reset();
            let out = policy
                .reasoner
                .reason(&s.obs, &shuffled)
                .map_err(|e| step_err("eval")(e.to_string()))?;
            result.decisions_shuffled_at_test.push(DecisionPrediction {
                decision: dp.name.clone(),
                label: dp.label,
                predicted: dp.decode(&s.obs.tcp_pose, &out.chunk),
            });
        }
        Ok(result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Experiment;

    fn ime_ablation(name: Option<&str>) -> ImeAblation {
        let exp = Experiment::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"));
        let m = exp.method("hire", name).unwrap();
        ablation(&ime_params(&m).unwrap().unwrap()).unwrap()
    }

    #[test]
    fn cce_delays_come_from_the_config_and_bad_ones_name_the_key() {
        let exp = Experiment::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"));
        let mut m = exp.method("hire", None).unwrap();
        let p = ime_params(&m).unwrap().unwrap();
        assert!(
            !p.cce_delays_s.is_empty(),
            "configs/hire.toml sets cce_delays_s"
        );
        let part = m.parts.get_mut("executor").unwrap();
        part.params.insert(
            "cce_delays_s".into(),
            toml::Value::Array(vec![toml::Value::Float(1.0), toml::Value::Float(-2.0)]),
        );
        let e = ime_params(&m).unwrap_err().to_string();
        assert!(e.contains("cce_delays_s") && e.contains("-2"), "{e}");
        let part = m.parts.get_mut("executor").unwrap();
        part.params.remove("cce_delays_s");
        part.params
            .insert("transition_boost".into(), toml::Value::Float(-1.0));
        let e = ime_params(&m).unwrap_err().to_string();
        assert!(e.contains("transition_boost") && e.contains("≥ 0"), "{e}");
        let part = m.parts.get_mut("executor").unwrap();
        part.params.remove("transition_boost");
        part.params
            .insert("rho_scale".into(), toml::Value::Float(0.0));
        let e = ime_params(&m).unwrap_err().to_string();
        assert!(e.contains("rho_scale") && e.contains("RMS"), "{e}");
    }

    #[test]
    fn release_head_settings_come_from_the_config_and_bad_ones_name_the_key() {
        let exp = Experiment::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"));
        let mut m = exp.method("hire", None).unwrap();
        let p = ime_params(&m).unwrap().unwrap();
        let cfg = net_config(&p, 1, 128).unwrap();
        assert!(!cfg.release_head && cfg.rho_reference == ime::RhoReference::Entry);
        let on = exp.method("hire", Some("learned-release")).unwrap();
        let on = net_config(&ime_params(&on).unwrap().unwrap(), 1, 128).unwrap();
        assert!(on.release_head && on.release_window_s > 0.0);
        let lead = exp.method("hire", Some("lead-rho")).unwrap();
        let lead = net_config(&ime_params(&lead).unwrap().unwrap(), 1, 128).unwrap();
        assert_eq!(lead.rho_reference, ime::RhoReference::Current);
        let mut bad = m.clone();
        bad.parts
            .get_mut("executor")
            .unwrap()
            .params
            .insert("rho_reference".into(), toml::Value::String("now".into()));
        let e = net_config(&ime_params(&bad).unwrap().unwrap(), 1, 128)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("rho_reference") && e.contains("current"), "{e}");
        let part = m.parts.get_mut("executor").unwrap();
        part.params
            .insert("loss_release".into(), toml::Value::Float(f64::NAN));
        let e = ime_params(&m).unwrap_err().to_string();
        assert!(e.contains("loss_release"), "{e}");
        let part = m.parts.get_mut("executor").unwrap();
        part.params.remove("loss_release");
        part.params
            .insert("release_window_s".into(), toml::Value::Float(0.0));
        // Checked only where the head is on.
        assert!(SimTrainer::default().check(&m).is_ok());
        let part = m.parts.get_mut("executor").unwrap();
        part.params
            .insert("release_head".into(), toml::Value::Boolean(true));
        let e = SimTrainer::default().check(&m).unwrap_err().to_string();
        assert!(
            e.contains("release_window_s") && e.contains("hire.toml"),
            "{e}"
        );
    }

    #[test]
    fn executor_ablations_come_from_the_config() {
        let hire = ime_ablation(None);
        assert!(!hire.no_cce && !hire.no_wrench_regulation);
        assert!(ime_ablation(Some("no-wrench-regulation")).no_wrench_regulation);
        let no_cce = ime_ablation(Some("no-cce"));
        assert!(no_cce.no_cce && !no_cce.no_wrench_regulation);
    }
}
