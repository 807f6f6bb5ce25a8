//! Expert-labelled rollouts of a trained policy on the simulator (the `dagger` protocol's
//! data, [`crate::protocol`]).
//!
//! # How it works
//! 1. [`ShadowBackend`] wraps hire-robot's simulated backend: the runtime drives it exactly as
//!    in evaluation ([`hire_robot::run_episode`], the method's own policy, controller and
//!    arbiter), and before every physics step the task's scripted expert
//!    ([`hire_sim::expert::Shadow`]) reads the same simulator and labels the state with what
//!    it would command: the 5 Hz chunk from its plan, the 50 Hz hybrid command in contact, its
//!    release requests (to its own `contact-hysteresis` arbiter, fed the same F/T samples the
//!    runtime polls). Contact intervals and the 50 Hz labels follow a replica of the *policy's*
//!    arbiter ([`Shadow::following`]), so every state the policy's executor acts in gets an
//!    executor label, also after the expert itself would have released.
//! 2. [`shadow_rollout`] returns the labelled [`Episode`]: the states the *policy* visited,
//!    the targets the *expert* gave, recorded by the same recorder as the demos.
//! 3. [`SimLabeller`] runs a round's seeds (with probability β an expert episode instead) and
//!    writes them as a dataset dir.

use crate::config::Profile;
use crate::pipeline::{LabelRequest, Labeller};
use crate::sim_pipeline::{expert_parts, load_policy};
use crate::{Error, Result};
use hire_core::dataset::Episode;
use hire_core::{AuthorityArbiter, Policy, RobotState, WrenchSample};
use hire_robot::backend::RobotBackend;
use hire_robot::sim::SimBackend;
use hire_sim::dataset::{self as simdata, DatasetConfig, Manifest, ManifestEntry};
use hire_sim::expert::{ExpertConfig, RecordConfig, Shadow};
use hire_sim::{Sim, SimConfig, TaskKind};
use rand::{Rng, SeedableRng};

fn err(e: impl std::fmt::Display) -> Error {
    Error::Step {
        step: "dagger",
        message: e.to_string(),
    }
}

/// A simulated backend whose every physics step is labelled by the task's expert.
pub struct ShadowBackend {
    inner: SimBackend<Sim>,
    rec: RecordConfig,
    actor: Box<dyn Fn() -> Result<Box<dyn AuthorityArbiter>> + Send>,
    shadow: Option<Shadow>,
    pending: Vec<WrenchSample>,
}

impl ShadowBackend {
    /// A backend over a `task` episode of `seed` under `sim`; `actor` makes a fresh replica
    /// of the acting policy's arbiter for every episode (the labels' authority).
    pub fn new(
        task: TaskKind,
        seed: u64,
        sim: SimConfig,
        rec: RecordConfig,
        actor: Box<dyn Fn() -> Result<Box<dyn AuthorityArbiter>> + Send>,
    ) -> Result<Self> {
        let inner =
            hire_robot::sim::hire_sim_adapter::hire_sim_backend(task, seed, sim).map_err(err)?;
        let mut b = ShadowBackend {
            inner,
            rec,
            actor,
            shadow: None,
            pending: Vec::new(),
        };
        b.start_shadow()?;
        Ok(b)
    }

    fn start_shadow(&mut self) -> Result<()> {
        let sim = self.inner.world();
        let (arbiter, _) = expert_parts(&sim.limits())?;
        self.shadow = Some(Shadow::new(sim, &self.rec, arbiter).following((self.actor)()?));
        self.pending.clear();
        Ok(())
    }

    /// The labelled episode so far.
    pub fn finish(mut self) -> Result<Episode> {
        let shadow = self
            .shadow
            .take()
            .ok_or_else(|| err("the shadow expert was not started"))?;
        Ok(shadow.finish(self.inner.world()))
    }
}

impl RobotBackend for ShadowBackend {
    hire_robot::forward_backend!(
        inner: name, clock, state, send, set_mode, stop, render, instruction, task_status,
        decision_point
    );
    fn reset(&mut self, seed: u64) -> hire_robot::Result<RobotState> {
        let s = self.inner.reset(seed)?;
        self.start_shadow()
            .map_err(|e| hire_robot::Error::backend(self.inner.name(), e.to_string()))?;
        Ok(s)
    }
    fn poll_wrench(&mut self) -> hire_robot::Result<Option<WrenchSample>> {
        let s = self.inner.poll_wrench()?;
        self.pending.extend(s);
        Ok(s)
    }
    fn advance(&mut self, dt: f64) -> hire_robot::Result<()> {
        let h = self.inner.world().dt();
        let n = (dt / h).round().max(1.0) as u64;
        for _ in 0..n {
            if let Some(sh) = self.shadow.as_mut() {
                sh.tick(self.inner.world(), &self.pending);
            }
            self.pending.clear();
            self.inner.advance(h)?;
        }
        Ok(())
    }
}

/// One episode of `policy` on a `task` scene of `seed` (training distribution), run by the
/// evaluation's runtime settings: the runtime's record and the expert's labels, whose
/// contact intervals follow replicas of the policy's arbiter made by `actor`
/// ([`crate::method::arbiter`] for a configured method).
pub fn shadow_rollout(
    policy: &mut Policy,
    actor: Box<dyn Fn() -> Result<Box<dyn AuthorityArbiter>> + Send>,
    task: TaskKind,
    seed: u64,
    profile: &Profile,
    limits: &hire_core::Limits,
) -> Result<(hire_robot::EpisodeRecord, Episode)> {
    let mut backend = ShadowBackend::new(
        task,
        seed,
        SimConfig::default(),
        RecordConfig::default(),
        actor,
    )?;
    let mut rt = hire_robot::RuntimeConfig {
        limits: limits.clone(),
        ..hire_robot::RuntimeConfig::default()
    };
    rt.episode.max_duration_s = profile.max_episode_s;
    let rec = hire_robot::run_episode(policy, &mut backend, &rt, seed).map_err(err)?;
    Ok((rec, backend.finish()?))
}

/// The sim pipeline's [`Labeller`].
#[derive(Debug, Clone, Default)]
pub struct SimLabeller;

impl Labeller for SimLabeller {
    fn label(&self, req: &LabelRequest<'_>) -> Result<()> {
        let LabelRequest {
            method,
            task,
            seed,
            checkpoint,
            profile,
            seeds,
            beta,
            mix_seed,
            dir,
        } = *req;
        let kind: TaskKind = task.parse().map_err(err)?;
        let limits = method.limits_for(task).clone();
        let mut mix = rand_chacha::ChaCha8Rng::seed_from_u64(mix_seed);
        std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
        let mut entries = Vec::new();
        for (i, &s) in seeds.iter().enumerate() {
            let expert_drives = mix.random::<f64>() < beta;
            let ep = if expert_drives {
                let l = hire_sim::Sim::new(kind, s, SimConfig::default())
                    .map_err(err)?
                    .limits();
                let (mut arb, mut ctl) = expert_parts(&l)?;
                hire_sim::expert::run_episode(
                    kind,
                    s,
                    &SimConfig::default(),
                    &ExpertConfig::default(),
                    &RecordConfig::default(),
                    arb.as_mut(),
                    ctl.as_mut(),
                )
                .map_err(err)?
            } else {
                let m = method.clone();
                let actor = Box::new(move || crate::method::arbiter(&m));
                // Policy noise from the rollout's seed: independent rollouts (see the
                // evaluator in `sim_pipeline`).
                let mut policy = load_policy(method, task, s, checkpoint)?;
                shadow_rollout(&mut policy, actor, kind, s, profile, &limits)?.1
            };
            let file = simdata::episode_stem(i);
            simdata::write_episode(&dir.join(&file), &ep).map_err(err)?;
            entries.push(ManifestEntry {
                file,
                seed: s,
                stages: ep.meta.stages.iter().map(|x| x.success).collect(),
                duration_s: ep.meta.duration_s,
            });
        }
        let manifest = Manifest {
            expert_revision: hire_sim::expert::EXPERT_REVISION,
            format: simdata::FORMAT.into(),
            task: task.into(),
            stage_names: kind.stage_names().iter().map(|s| s.to_string()).collect(),
            config: DatasetConfig {
                episodes: seeds.len(),
                seed,
                progress: false,
                ..DatasetConfig::default()
            },
            episodes: entries,
        };
        let path = dir.join("manifest.json");
        let bytes = serde_json::to_vec_pretty(&manifest).map_err(|source| Error::Json {
            path: path.clone(),
            what: "dataset manifest",
            source,
        })?;
        crate::matrix::write_atomic(&path, &bytes)
    }
}
