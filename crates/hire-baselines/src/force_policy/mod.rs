//! `force-policy`: Force Policy (Fang et al., "Force Policy: Learning Hybrid Force-Position
//! Control Policy under Interaction Frame for Contact-Rich Manipulation", arXiv 2602.22088,
//! 2026), on the shared data, backbone size and budget.
//!
//! # How it works
//! 1. **Global policy** (`(1 − executor_share)` of the steps): a vision-only flow policy — the
//!    ISR backbone and action expert without force tokens (`hire_isr::IsrModel` with encoder
//!    `none`, the same network as the `vision-only` baseline) — guides free-space motion; its
//!    pooled prefix embedding is the context handed to the local policy at contact onset.
//! 2. **Local policy** ([`local::LocalNet`], the rest of the steps), 50 Hz during contact
//!    (`contact-hysteresis` arbiter): from 2 s of wrench history (TCP frame, min–max
//!    normalized), the TCP motion since contact entry and the latched global context, it
//!    predicts a chunk of TCP pose targets, the reference wrench `W_ref`, the
//!    **interaction frame** ([`frame`], a rotation relative to the TCP, 6-D representation;
//!    targets recovered from the demonstrations' expert commands and contact forces) and the
//!    selection mask `S`. The executor sends them as one `ExecutorCommand::Hybrid` (pose target
//!    = the chunk's first pose; force axes `S` and `W_ref` in the interaction frame) to the
//!    `selection-hybrid` controller. No manifold factorization: motion is plain Cartesian pose
//!    targets; the runtime's step limiter and `Limits` bound every command.
//!
//! # Budget (the same as HIRE's)
//! Same demos, same total steps: the slow part gets `round((1 − executor_share)·steps)`
//! scheduled as HIRE's ISR (the `[train]` learning rate, warm-up, decay, clip), the fast part
//! the rest scheduled as HIRE's IME (learning rate 1e-3, warm-up a tenth of its steps).
//!
//! # What is simplified
//! - The global policy is the shared flow-matching VLA backbone (Force Policy: a diffusion
//!   policy over point clouds); its context conditions the local policy by FiLM.
//! - The local policy reads force and proprioception only (no local camera), re-predicts every
//!   tick and executes the first pose of its chunk (receding horizon, no temporal ensembling).
//! - The interaction frame's origin is the TCP (as the paper, orientation only); targets come
//!   from the simulator's expert commands where the expert regulates force, and from the
//!   sensed contact-force direction in pure-motion contact.

pub mod frame;
pub mod local;

use crate::common::checkpoint as ckpt;
use crate::common::train::{fit, Schedule};
use crate::common::{
    base_isr_config, hybrid_parts, split_params, table, BackboneParams, TrainLog,
    BACKBONE_SIZE_KEYS,
};
use crate::error::{Error, Result, TensorContext};
use crate::method::{BaselineMethod, LoadRequest, LoadedPolicy, TrainRequest};
use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use hire_core::config::PartConfig;
use hire_core::dataset::{ContactInterval, Episode};
use hire_core::{Reasoner, WrenchLog};
use hire_isr::{IsrConfig, IsrDataset, IsrModel, IsrReasoner};
use local::{LocalConfig, LocalExecutor, LocalNet, LocalStats};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// `[policy.reasoner]` of `force-policy` (`type = "force-policy-global"`) has only the
/// backbone sizes ([`BACKBONE_SIZE_KEYS`]); every other key, `window_s` included (the global
/// policy reads no wrench history), is refused.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoGlobalKeys {}

fn default_hist_hz() -> f64 {
    25.0
}
fn default_head() -> usize {
    128
}

/// `[policy.executor]` of `force-policy` (`type = "force-policy-local"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalParams {
    /// Executor rate (Hz).
    pub rate_hz: f64,
    /// Wrench history window (s).
    pub history_s: f64,
    /// Sampling rate of the history (Hz).
    #[serde(default = "default_hist_hz")]
    pub history_hz: f64,
    /// Wrench normalization: `"min-max"` (the only one Force Policy uses).
    pub normalization: String,
    /// Frame of the wrench history: `"tcp"`.
    pub frame: String,
    /// Pose targets per prediction.
    pub chunk: usize,
    /// GRU hidden width.
    pub gru_hidden: usize,
    /// Head hidden width.
    #[serde(default = "default_head")]
    pub head_hidden: usize,
}

const GLOBAL_DIR: &str = "global";
const LOCAL: &str = "local";
const LOCAL_FORMAT: &str = "hire-baselines/force-policy-local/1";

/// The global policy's ISR config and the local policy's params from the method's parts.
pub fn configs(
    parts: &BTreeMap<String, PartConfig>,
    seed: u64,
) -> Result<(IsrConfig, LocalParams)> {
    let (rp, ep) = crate::common::reasoner_and_executor(
        parts,
        "force-policy",
        "force-policy-local",
        "the local force policy",
    )?;
    let (g, NoGlobalKeys {}): (BackboneParams, _) = split_params(rp, BACKBONE_SIZE_KEYS)?;
    let l: LocalParams = ep.params()?;
    if l.normalization != "min-max" {
        return Err(ep
            .error(format!(
                "normalization = \"{}\": expected \"min-max\"",
                l.normalization
            ))
            .into());
    }
    if l.frame != "tcp" {
        return Err(ep
            .error(format!("frame = \"{}\": expected \"tcp\"", l.frame))
            .into());
    }
    let mut cfg = base_isr_config(&g, seed);
    cfg.encoder = table("type = \"none\"");
    cfg.forecast.lambda = 0.0;
    cfg.validate()
        .map_err(|e| rp.error(format!("invalid global policy: {e}")))?;
    local_config(&l, g.width, seed)
        .validate()
        .map_err(|m| ep.error(m))?;
    Ok((cfg, l))
}

fn local_config(l: &LocalParams, cce_dim: usize, seed: u64) -> LocalConfig {
    LocalConfig {
        rate_hz: l.rate_hz,
        history_s: l.history_s,
        history_hz: l.history_hz,
        chunk: l.chunk,
        gru_hidden: l.gru_hidden,
        head_hidden: l.head_hidden,
        cce_dim,
        seed,
    }
}

/// The global context the runtime would latch for `interval`: the global policy's embedding at
/// its last decision before onset.
fn interval_context(
    reasoner: &mut IsrReasoner,
    ep: &Episode,
    log: &WrenchLog,
    iv: &ContactInterval,
) -> Vec<f32> {
    let Some(sample) = ep.reasoner.iter().rev().find(|s| s.obs.t <= iv.start) else {
        return Vec::new();
    };
    reasoner.reset();
    reasoner
        .reason(&sample.obs, log)
        .map(|o| o.cce.data)
        .unwrap_or_default()
}

fn build_local(cfg: &LocalConfig) -> Result<(VarMap, LocalNet)> {
    let vm = VarMap::new();
    let net = LocalNet::new(
        cfg,
        VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu).pp("local"),
    )
    .ctx("build local policy")?;
    hire_isr::nn::seeded_init(&vm, cfg.seed ^ 0x10ca1).ctx("init local policy")?;
    Ok((vm, net))
}

/// Train the global policy, then the local policy on the demonstrated contact intervals,
/// checkpointing under `dir` (`global/`, `local.*`) and resuming from what is there.
pub fn train(
    parts: &BTreeMap<String, PartConfig>,
    budget: &crate::Budget,
    seed: u64,
    episodes: &[Episode],
    dir: &Path,
    progress: bool,
) -> Result<TrainLog> {
    let (gcfg, lp) = configs(parts, seed)?;
    let dev = Device::Cpu;
    let (gsteps, lsteps) = budget.split();
    // 1. The global policy (hire-isr's trainer, with its own checkpoint and resume).
    let gdir = dir.join(GLOBAL_DIR);
    let tcfg = hire_isr::TrainConfig {
        batch_size: budget.batch_size.max(1),
        ..crate::common::train_config(budget, gsteps, seed, progress)
    };
    let data = IsrDataset::new(episodes.to_vec());
    if data.is_empty() {
        return Err(Error::invalid(
            "force-policy data",
            "the demonstrations have no reasoner samples with a target chunk",
        ));
    }
    let mut trainer = if gdir.join(hire_isr::checkpoint::CONFIG_FILE).exists() {
        hire_isr::Trainer::resume(&gdir, Some(&gcfg), Some(tcfg), &dev)?
    } else {
        let model = IsrModel::new(&gcfg, &data.stats(&gcfg), &dev)?;
        hire_isr::Trainer::new(model, tcfg)?
    };
    let slow: Vec<f32> = trainer
        .train(&data, Some(&gdir))?
        .iter()
        .map(|l| l.loss)
        .collect();
    let model = trainer.into_model();
    let cce_dim = model.cce_dim();
    let mut global = IsrReasoner::new(model, seed)?;
    // 2. The local policy on every executor sample, with the context latched at its onset.
    let items = local::items(episodes);
    if items.is_empty() {
        return Err(Error::invalid(
            "force-policy data",
            "the demonstrations have no contact-interval (executor) samples",
        ));
    }
    let logs: Vec<WrenchLog> = episodes.iter().map(|e| e.wrench_log()).collect();
    let cces: Vec<Vec<Vec<f32>>> = episodes
        .iter()
        .zip(&logs)
        .map(|(e, log)| {
            e.intervals
                .iter()
                .map(|iv| interval_context(&mut global, e, log, iv))
                .collect()
        })
        .collect();
    let lcfg = local_config(&lp, cce_dim, seed);
    let (vm, net) = build_local(&lcfg)?;
    let vars = hire_isr::nn::named_vars(&vm);
    let sched = Schedule::fast(budget, lsteps, seed ^ 0xf0, progress);
    let bs = budget.batch_size.max(1);
    let (_, fast) = fit(
        dir,
        LOCAL,
        LOCAL_FORMAT,
        &lcfg,
        || local::stats(episodes, &items, lcfg.chunk),
        &vars,
        &sched,
        |st, _, rng| {
            let b: Vec<local::Item> = (0..bs)
                .map(|_| items[rng.random_range(0..items.len())])
                .collect();
            let ((h, p, c), t) = local::batch(&lcfg, st, episodes, &logs, &cces, &b, &dev)?;
            let o = net.forward(&h, &p, &c).ctx("local forward")?;
            local::loss(&o, &t).ctx("local loss")
        },
    )?;
    Ok(TrainLog { fast, slow })
}

/// Load the trained global reasoner and local executor.
pub fn load(
    parts: &BTreeMap<String, PartConfig>,
    seed: u64,
    dir: &Path,
) -> Result<(IsrReasoner, LocalExecutor)> {
    let dev = Device::Cpu;
    let gdir = dir.join(GLOBAL_DIR);
    // The stored init seed is the training seed; `seed` seeds the flow noise only.
    let meta = hire_isr::checkpoint::read_meta(&gdir)?;
    let (gcfg, lp) = configs(parts, meta.model.seed)?;
    let global = IsrReasoner::load(&gdir, Some(&gcfg), &dev, seed)?;
    let lmeta =
        ckpt::read_meta::<LocalConfig, LocalStats>(dir, LOCAL, LOCAL_FORMAT)?.ok_or_else(|| {
            Error::checkpoint(
                dir.join(format!("{LOCAL}.toml")),
                "missing: train force-policy first",
            )
        })?;
    let lcfg = local_config(&lp, global.model().cce_dim(), meta.model.seed);
    ckpt::check_config(&lmeta.config, &lcfg, &dir.join(format!("{LOCAL}.toml")))?;
    let (vm, net) = build_local(&lcfg)?;
    ckpt::load_weights(dir, LOCAL, &hire_isr::nn::named_vars(&vm))?;
    Ok((global, LocalExecutor::new(net, lmeta.stats)))
}

/// The registered `force-policy` method (`[policy.reasoner] type = "force-policy-global"`).
pub struct ForcePolicyMethod;

impl BaselineMethod for ForcePolicyMethod {
    fn check(&self, parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<()> {
        configs(parts, 0).map(|_| ()).map_err(Into::into)
    }
    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        train(
            req.parts,
            &req.budget,
            req.seed,
            req.episodes,
            req.dir,
            req.progress,
        )
        .map(|_| ())
        .map_err(Into::into)
    }
    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        let (g, l) = load(req.parts, req.seed, req.dir)?;
        Ok(LoadedPolicy {
            reasoner: Box::new(g),
            executor: Some(hybrid_parts(Box::new(l))),
        })
    }
}

crate::register_method!(
    "force-policy-global",
    "Force Policy: vision-only global flow policy + 50 Hz local force policy predicting pose, W_ref, interaction frame and S (hybrid control)",
    |_part| Ok(Box::new(ForcePolicyMethod))
);

#[cfg(test)]
mod tests;
