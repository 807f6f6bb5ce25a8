//! The real pipeline on the simulator: hire-sim's scripted experts write the demos, the
//! method registered for the config's reasoner type trains its networks, and hire-robot's
//! cross-rate runtime rolls the trained policy out on the simulated arm.
//!
//! # How it works
//! 1. [`SimDemos`]: `count` expert episodes of a task (hire-sim experts driven by hire-ime's
//!    `contact-hysteresis` arbiter and `selection-hybrid` controller), safetensors + JSON.
//! 2. [`SimTrainer`]: the demos that completed every stage go to the config's registered
//!    method ([`crate::method`]; HIRE is `hire_ime::method`), with the `[train]` budget and
//!    the profile's steps; it checkpoints under the cell's dir and resumes from it.
//! 3. [`SimEvaluator`]: loads the trained [`Policy`] ([`load_policy`]) and runs
//!    `rollouts_per_task` episodes on held-out seeds (plus the unseen objects for
//!    `transparent`) with [`hire_robot::run_episode`]; aliased decision states are scored
//!    offline on held-out expert episodes (the same states for every method, decoded from the
//!    predicted chunk).
//!
//! Seeds: demos use the cell seed; evaluation rollouts use `seed + 1_000_000 + i`, which the
//! experts never saw.

use crate::cell::{Cell, CellResult, DecisionPrediction, EpisodeResult, Split};
use crate::config::{MethodConfig, Profile};
use crate::pipeline::{DemoSource, Evaluator, Trainer};
use crate::{Error, Result};
use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_core::registry::{ArbiterPlugin, ControllerPlugin};
use hire_core::{AuthorityArbiter, HybridController, Policy, WrenchLog};
use hire_isr::IsrConfig;
use hire_sim::dataset::{self as simdata, DatasetConfig};
use hire_sim::{SimConfig, TaskKind, Variation};
use std::collections::BTreeMap;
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
    /// The order-only decision ([`crate::config::Profile::order_decision`]; default off).
    pub order_decision: hire_sim::expert::OrderDecision,
}

impl SimDemos {
    /// The expert settings these demos are recorded with: the defaults, with the profile's
    /// order decision.
    pub fn expert(&self) -> hire_sim::expert::ExpertConfig {
        hire_sim::expert::ExpertConfig {
            order_decision: self.order_decision,
            ..Default::default()
        }
    }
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
            expert: self.expert(),
            ..DatasetConfig::default()
        };
        // Check the parts once up front so a config error is reported, not hidden in a worker.
        expert_parts(&limits)?;
        let parts = move || expert_parts(&limits).expect("checked above");
        simdata::write_dataset(dir, kind, &cfg, &parts)
            .map(|_| ())
            .map_err(|e| step_err("demos")(e.to_string()))
    }

    /// Cached demos must have been recorded by today's experts with today's settings
    /// ([`hire_sim::expert::EXPERT_REVISION`] and the expert defaults with the profile's
    /// order decision, [`SimDemos::expert`]): the cache is keyed by
    /// task, seed and count only, so demos from a binary whose experts differ would otherwise
    /// be trained on silently.
    fn check(&self, dir: &Path) -> Result<()> {
        let m = simdata::read_manifest(dir).map_err(|e| step_err("demos")(e.to_string()))?;
        let rev = hire_sim::expert::EXPERT_REVISION;
        if m.expert_revision != rev {
            return Err(step_err("demos")(format!(
                "{}: recorded by revision {} of hire-sim's experts, this binary's are revision \
                 {rev} (their behaviour changed); delete the dir (or use another --out) to \
                 record the demos again",
                dir.display(),
                m.expert_revision
            )));
        }
        let now = self.expert();
        if m.config.expert != now {
            return Err(step_err("demos")(format!(
                "{}: recorded with expert settings {:?}, this binary records {:?}; delete the \
                 dir (or use another --out) to record the demos again",
                dir.display(),
                m.config.expert,
                now
            )));
        }
        Ok(())
    }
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

/// Trains every method on sim demos through its registered [`hire_core::method::Method`].
#[derive(Debug, Clone, Default)]
pub struct SimTrainer {
    /// Show progress bars.
    pub progress: bool,
}

impl Trainer for SimTrainer {
    fn check(&self, method: &MethodConfig) -> Result<()> {
        crate::method::check(method)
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
        crate::method::train(method, task, seed, steps, &episodes, dir, self.progress)
    }

    /// On [`aggregated_episodes`] of `demos` and `labelled`.
    fn train_aggregated(
        &self,
        method: &MethodConfig,
        task: &str,
        seed: u64,
        steps: u64,
        demos: &Path,
        labelled: &[std::path::PathBuf],
        dir: &Path,
    ) -> Result<()> {
        let episodes = aggregated_episodes(demos, labelled)?;
        crate::method::train(method, task, seed, steps, &episodes, dir, self.progress)
    }
}

/// The training set of the expert-in-the-loop protocol: the successful demos of `demos`, then
/// from each `labelled` dataset dir (in order) every shadow-labelled episode (whatever its
/// outcome: the targets are the expert's) and every expert-driven one (β) that completed
/// every stage, like the demos, in dir order.
pub fn aggregated_episodes(demos: &Path, labelled: &[std::path::PathBuf]) -> Result<Vec<Episode>> {
    let mut episodes = successful_demos(demos)?;
    for d in labelled {
        let (_, eps) = simdata::read_dataset(d).map_err(|e| step_err("train")(e.to_string()))?;
        let shadow = |e: &Episode| e.meta.metrics.contains_key("labels.shadow");
        let complete =
            |e: &Episode| !e.meta.stages.is_empty() && e.meta.stages.iter().all(|s| s.success);
        episodes.extend(
            eps.into_iter()
                .filter(|e| !e.reasoner.is_empty() && (shadow(e) || complete(e))),
        );
    }
    Ok(episodes)
}

/// Rolls trained policies out on the simulator.
#[derive(Debug, Clone, Default)]
pub struct SimEvaluator {
    /// Show progress bars.
    pub progress: bool,
}

pub use crate::method::load_policy;

fn rollout(
    policy: &mut Policy,
    kind: TaskKind,
    seed: u64,
    variation: Variation,
    profile: &Profile,
    limits: &hire_core::Limits,
    overlay: &hire_sim::SceneOverlay,
) -> Result<hire_robot::EpisodeRecord> {
    let sim_cfg = SimConfig {
        variation,
        overlay: overlay.clone(),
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
    fn seeds(&self, cell: &Cell) -> BTreeMap<String, u64> {
        BTreeMap::from([
            ("eval".to_string(), cell.seed + EVAL_SEED_OFFSET),
            ("unseen".into(), cell.seed + 2 * EVAL_SEED_OFFSET),
            ("decisions".into(), cell.seed + EVAL_SEED_OFFSET),
        ])
    }

    fn eval(
        &self,
        cell: &Cell,
        method: &MethodConfig,
        profile: &Profile,
        checkpoint: &Path,
    ) -> Result<CellResult> {
        self.eval_under(cell, method, profile, checkpoint, None)
    }

    fn eval_under(
        &self,
        cell: &Cell,
        method: &MethodConfig,
        profile: &Profile,
        checkpoint: &Path,
        overlay: Option<&crate::overlay::SimOverlay>,
    ) -> Result<CellResult> {
        let scene = overlay.map(|o| o.scene.clone()).unwrap_or_default();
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
            // Each rollout draws its policy noise (the flow-matching reasoners' initial noise)
            // from its own seed, as `hire-bench episode --seed` does: with one policy for all,
            // every rollout restarted the same noise sequence (a reasoner's reset reseeds it),
            // so the rollouts of a cell were not independent samples.
            let mut policy = load_policy(method, &cell.task, seed, checkpoint)?;
            let rec = rollout(&mut policy, kind, seed, variation, profile, &limits, &scene)?;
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
                episodes: profile.decision_episode_count(),
                seed: cell.seed + EVAL_SEED_OFFSET,
                progress: self.progress,
                sim: SimConfig {
                    overlay: scene.clone(),
                    ..SimConfig::default()
                },
                // The profile's order decision (docs/tasks.md#order-decisions).
                expert: hire_sim::expert::ExpertConfig {
                    order_decision: profile.order_decision,
                    ..Default::default()
                },
                ..DatasetConfig::default()
            },
            &{
                let l = task_limits(kind)?;
                move || expert_parts(&l).expect("default expert parts build")
            },
        )
        .map_err(|e| step_err("eval")(e.to_string()))?;
        let window = history_window(method);
        for ep in &held {
            let log = ep.wrench_log();
            for s in ep.reasoner.iter().filter(|s| !s.target.actions.is_empty()) {
                let Some(dp) = &s.decision else { continue };
                // The decoded decision of a freshly reset reasoner at this state, given `log`.
                let mut predict = |log: &WrenchLog| -> Result<DecisionPrediction> {
                    policy.reasoner.reset();
                    let out = policy
                        .reasoner
                        .reason(&s.obs, log)
                        .map_err(|e| step_err("eval")(e.to_string()))?;
                    let mut p = DecisionPrediction::decode(dp, &s.obs.tcp_pose, &out.chunk);
                    p.episode = Some(ep.meta.seed);
                    Ok(p)
                };
                result.decisions.push(predict(&log)?);
                // The same state with the window's samples permuted (Fig. 3, shuffled at test).
                let shuffled =
                    crate::perturb::shuffle_window(&log, s.obs.t, window, TEST_SHUFFLE_SEED);
                result.decisions_shuffled_at_test.push(predict(&shuffled)?);
            }
        }
        Ok(result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::DemoSource;
    use hire_sim::dataset::Manifest;

    fn write_manifest(dir: &Path, revision: u32, expert: hire_sim::expert::ExpertConfig) {
        let m = Manifest {
            format: simdata::FORMAT.into(),
            task: "latch".into(),
            stage_names: vec![],
            config: DatasetConfig {
                expert,
                ..DatasetConfig::default()
            },
            expert_revision: revision,
            episodes: vec![],
        };
        std::fs::write(dir.join("manifest.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    }

    #[test]
    fn cached_demos_of_another_expert_revision_or_setting_are_refused_with_the_fix() {
        let d = tempfile::tempdir().unwrap();
        let now = DatasetConfig::default().expert;
        write_manifest(d.path(), hire_sim::expert::EXPERT_REVISION, now.clone());
        SimDemos::default().check(d.path()).unwrap();
        write_manifest(d.path(), 0, now.clone());
        let e = SimDemos::default().check(d.path()).unwrap_err().to_string();
        assert!(
            e.contains("revision 0") && e.contains("delete the dir"),
            "{e}"
        );
        let other = hire_sim::expert::ExpertConfig {
            approach_offset_prob: 0.5,
            ..now
        };
        write_manifest(d.path(), hire_sim::expert::EXPERT_REVISION, other);
        let e = SimDemos::default().check(d.path()).unwrap_err().to_string();
        assert!(
            e.contains("expert settings") && e.contains("delete the dir"),
            "{e}"
        );
    }

    /// A profile with the order decision on refuses demos recorded without it (and the other
    /// way round); demos recorded with it are accepted.
    #[test]
    fn cached_demos_must_match_the_profiles_order_decision() {
        use hire_sim::expert::OrderDecision;
        let d = tempfile::tempdir().unwrap();
        let order = SimDemos {
            order_decision: OrderDecision::Random,
            ..Default::default()
        };
        write_manifest(
            d.path(),
            hire_sim::expert::EXPERT_REVISION,
            DatasetConfig::default().expert,
        );
        let e = order.check(d.path()).unwrap_err().to_string();
        assert!(e.contains("expert settings"), "{e}");
        write_manifest(d.path(), hire_sim::expert::EXPERT_REVISION, order.expert());
        order.check(d.path()).unwrap();
        let e = SimDemos::default().check(d.path()).unwrap_err().to_string();
        assert!(e.contains("expert settings"), "{e}");
    }
}
