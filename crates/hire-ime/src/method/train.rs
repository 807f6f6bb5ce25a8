//! Training HIRE: the ISR first, then the IME on CCEs computed by the trained ISR.
//!
//! # How it works
//! 1. The budget's steps are split: `(1 − executor_share)` (at most 90 % to the IME) train the
//!    ISR under `<dir>/isr`, the rest the IME under `<dir>/ime`; both resume from periodic
//!    checkpoints.
//! 2. For every demonstrated contact interval the trained ISR computes the CCE at its last
//!    decision before onset, as demonstrated and after each of `cce_delays_s` of extra free-space
//!    wait ([`super::cce`]); `cce = "zero"` gives zeros.
//! 3. The task's manifold is instantiated at each interval's entry; the expert's commands become
//!    targets through its chart ([`crate::network::targets`]), the progress target scaled by its
//!    RMS over the demos unless `rho_scale` is set.
//! 4. The IME trains with its own learning rate (1e-3) and warm-up (10 % of its steps).

use super::cce::interval_cce;
use super::config::ImeParams;
use crate::network::{self as ime, ImeNetConfig, ImeTrainConfig};
use hire_core::config::PartConfig;
use hire_core::dataset::{ContactInterval, Episode};
use hire_core::method::{Budget, TrainRequest};
use hire_core::registry::ManifoldPlugin;
use hire_isr::IsrReasoner;

pub use hire_isr::train::ISR_DIR;
/// The IME's checkpoint sub-directory (the ISR's is [`ISR_DIR`]).
pub const IME_DIR: &str = "ime";

/// Optimizer steps of the ISR and of the IME for `budget` ([`Budget::split`]; without an
/// executor the ISR gets every step).
pub fn split_steps(budget: &Budget, has_executor: bool) -> (usize, usize) {
    if has_executor {
        budget.split()
    } else {
        (budget.steps.max(1), 1)
    }
}

/// The RMS (m or rad) of the IME's progress target `ρ* − ρ_ref` (`ρ_ref` per `cfg`'s
/// `rho_reference`) over every executor sample of `episodes`, floored at 1e-4; `None` without
/// executor samples.
pub fn rho_rms(
    cfg: &ImeNetConfig,
    episodes: &[Episode],
    manifold_for: &ime::dataset::IntervalManifold<'_>,
) -> hire_core::Result<Option<f64>> {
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

/// A fingerprint of a training set, stable across builds: FNV-1a over each episode's task,
/// seed, duration and sample counts, in order, with the episode count. Two sets of episodes
/// get the same fingerprint only if they agree on all of these (a labelled episode added to
/// the demos changes it).
pub fn data_fingerprint(episodes: &[Episode]) -> String {
    let mut text = format!("{}", episodes.len());
    for e in episodes {
        text.push_str(&format!(
            ";{}:{}:{:.6}:{}:{}:{}:{}",
            e.meta.task,
            e.meta.seed,
            e.meta.duration_s,
            e.wrench.len(),
            e.reasoner.len(),
            e.executor.len(),
            e.intervals.len()
        ));
    }
    format!(
        "{} episodes, fnv1a {:016x}",
        episodes.len(),
        hire_core::hash::fnv1a(text.as_bytes())
    )
}

/// The task's `[policy.manifold.<task>]`, or an error saying it is needed.
pub fn manifold_part<'a>(
    manifold: Option<&'a PartConfig>,
    executor: Option<&PartConfig>,
    task: &str,
) -> hire_core::Result<&'a PartConfig> {
    manifold.ok_or_else(|| {
        let msg = format!(
            "`[policy.manifold.{task}]` is missing: which manifold the executor uses on this task"
        );
        match executor {
            Some(p) => p.error(msg),
            None => hire_core::Error::invalid("HIRE config", msg),
        }
    })
}

/// Train the IME of `p` for `steps` steps on the demos of `req`, with CCEs from `reasoner`.
pub fn train_ime(
    p: &ImeParams,
    req: &TrainRequest<'_>,
    steps: usize,
    mut reasoner: IsrReasoner,
    cce_dim: usize,
) -> hire_core::Result<()> {
    let executor = req.parts.get("executor");
    let mpart = manifold_part(req.manifold, executor, req.task)?;
    let probe = req
        .episodes
        .iter()
        .flat_map(|e| e.intervals.iter())
        .next()
        .ok_or_else(|| {
            hire_core::Error::invalid(
                "HIRE training data",
                format!("the {} demos have no contact interval", req.task),
            )
        })?;
    let dim = ManifoldPlugin::build(mpart, &probe.entry)?.transverse_dim();
    let manifold_for = |iv: &ContactInterval| ManifoldPlugin::build(mpart, &iv.entry);
    let mut net_cfg = p.net_config(dim, cce_dim);
    // A resumed IME keeps the scale it was built with (training data may have grown since,
    // e.g. under an expert-in-the-loop protocol); a fresh one takes it from the data. With
    // `retrain_on_new_data` a checkpoint of other episodes is not resumed but trained anew.
    let data = p
        .retrain_on_new_data
        .then(|| data_fingerprint(req.episodes));
    let resumed = req.dir.join(IME_DIR);
    let resumed_scale = if ime::train::resumes(&resumed, data.as_deref()) {
        Some(
            ime::checkpoint::read_meta(&resumed)
                .map_err(|e| hire_core::Error::invalid("IME checkpoint", e.to_string()))?
                .net
                .rho_scale,
        )
    } else {
        None
    };
    net_cfg.rho_scale = match (p.rho_scale, resumed_scale) {
        (Some(s), _) | (None, Some(s)) => s,
        (None, None) => {
            rho_rms(&net_cfg, req.episodes, &manifold_for)?.unwrap_or(net_cfg.rho_scale)
        }
    };
    let ime_seed = p.ime_seed.unwrap_or(req.seed);
    let no_cce = p.ablation().no_cce;
    let mut ds =
        ime::dataset::ImeDataset::new(net_cfg.clone()).with_transition_boost(p.transition_boost);
    let mut delays = vec![0.0];
    delays.extend(p.cce_delays_s.iter().copied().filter(|d| *d > 0.0));
    for ep in req.episodes {
        let log = ep.wrench_log();
        let cces: Vec<Vec<Vec<f32>>> = ep
            .intervals
            .iter()
            .map(|iv| {
                if no_cce {
                    vec![vec![0.0; cce_dim]]
                } else {
                    delays
                        .iter()
                        .map(|d| interval_cce(&mut reasoner, ep, &log, iv, *d))
                        .collect()
                }
            })
            .collect();
        ds.add_episode_with_cce_variants(ep, &manifold_for, &|_, j| cces[j].clone(), ime_seed)?;
    }
    let b = &req.budget;
    let itcfg = ImeTrainConfig {
        steps,
        batch_size: b.batch_size,
        lr: 1e-3,
        warmup: (steps / 10).max(1),
        weight_decay: b.weight_decay,
        grad_clip: b.grad_clip,
        seed: ime_seed,
        checkpoint_every: (steps / 4).max(1),
        loss: p.loss_weights(),
        data,
    };
    ime::train::train_ime(&ds, &itcfg, Some(&req.dir.join(IME_DIR)), req.progress)?;
    Ok(())
}
