//! The real cell pipeline: demos → train → eval for one method, ablation, task and seed.
//!
//! Three traits are the plug-in points; [`PipelineRunner`] chains them as a [`CellRunner`]:
//! - [`DemoSource`] (hire-sim's scripted experts): writes `count` demonstrations for a task
//!   and seed into a directory;
//! - [`Trainer`] (hire-isr / hire-ime / hire-baselines trainers): trains the method's policy
//!   from a demo directory and writes a checkpoint directory;
//! - [`Evaluator`] (hire-robot's cross-rate runtime on the simulated backend): rolls the
//!   checkpoint out and fills a [`CellResult`] (stage outcomes, metrics, decision predictions,
//!   wrench traces); under a sim overlay ([`crate::overlay`]) on the overlaid scenes;
//! - [`Labeller`] (the `dagger` protocol only, [`crate::protocol`], [`crate::dagger`]): rolls
//!   a trained policy out with the expert labelling the states it visits.
//!
//! Demos are generated once per (task, seed, count) and shared by every method's cell (the
//! methods train on the same data); checkpoints are kept per cell. Both are cached under the
//! work dir, so a resumed matrix does not redo them. Until the crates provide their parts,
//! [`PipelineRunner::unavailable`] fails every step with [`Error::Missing`] naming the part.

use crate::cell::{Cell, CellResult, CellRunner, CellStamp, Conditions};
use crate::config::{Experiment, MethodConfig, Profile};
use crate::overlay::SimOverlay;
use crate::protocol::Protocol;
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Writes expert demonstrations.
pub trait DemoSource: Sync {
    /// Write `count` demonstrations of `task` randomized from `seed` into `dir` (created).
    fn demos(&self, task: &str, seed: u64, count: usize, dir: &Path) -> Result<()>;

    /// Whether finished demos in `dir` were made the way [`DemoSource::demos`] would make
    /// them now (checked each time a cached dir is reused; e.g. hire-sim compares the
    /// manifest's expert settings with today's). The default accepts every dir.
    fn check(&self, dir: &Path) -> Result<()> {
        let _ = dir;
        Ok(())
    }
}

/// Trains a method's policy.
pub trait Trainer: Sync {
    /// Whether this trainer can train `method` at all (checked before demos are generated, so
    /// an unsupported method fails at once with the reason).
    fn check(&self, method: &MethodConfig) -> Result<()> {
        let _ = method;
        Ok(())
    }

    /// Train `method` for `task` on the demos in `demos` with `steps` optimizer steps and the
    /// method's [`crate::config::TrainBudget`]; write the checkpoint into `dir` (created).
    ///
    /// `dir` may hold the periodic checkpoints of an interrupted earlier call for the same
    /// cell: a trainer resumes from them (and the result must equal an uninterrupted run).
    fn train(
        &self,
        method: &MethodConfig,
        task: &str,
        seed: u64,
        steps: u64,
        demos: &Path,
        dir: &Path,
    ) -> Result<()>;

    /// Like [`Trainer::train`], on the demos plus every episode of the `labelled` dataset dirs
    /// (expert-labelled rollouts, [`crate::protocol`]); `steps` is the new total, and `dir`
    /// holds the checkpoint to continue from. A trainer that cannot aggregate data says so.
    #[allow(clippy::too_many_arguments)]
    fn train_aggregated(
        &self,
        method: &MethodConfig,
        task: &str,
        seed: u64,
        steps: u64,
        demos: &Path,
        labelled: &[PathBuf],
        dir: &Path,
    ) -> Result<()> {
        if labelled.is_empty() {
            return self.train(method, task, seed, steps, demos, dir);
        }
        Err(Error::Missing {
            step: "train",
            part: "a trainer that aggregates expert-labelled episodes with the demos",
            detail: format!(
                "method `{}`: implement `Trainer::train_aggregated`",
                method.meta.name
            ),
        })
    }
}

/// Labels the states a trained policy visits with the task's expert (the expert-in-the-loop
/// protocol, [`crate::protocol`]).
pub trait Labeller: Sync {
    /// Roll the policy of `req.method` in `req.checkpoint` out on each of `req.seeds` while the
    /// expert labels every state, and write the labelled episodes as a dataset into `req.dir`
    /// (created); see [`LabelRequest`].
    fn label(&self, req: &LabelRequest<'_>) -> Result<()>;
}

/// What a [`Labeller`] labels.
#[derive(Debug, Clone, Copy)]
pub struct LabelRequest<'a> {
    /// The method whose policy rolls out.
    pub method: &'a MethodConfig,
    /// Task name.
    pub task: &'a str,
    /// The cell's seed.
    pub seed: u64,
    /// The trained policy's checkpoint dir.
    pub checkpoint: &'a Path,
    /// The profile (episode length and the like).
    pub profile: &'a Profile,
    /// One episode per seed: training-distribution seeds, never evaluation ones.
    pub seeds: &'a [u64],
    /// The probability that the expert drives an episode instead of the policy, drawn per
    /// episode from `mix_seed`.
    pub beta: f64,
    /// Seed of the per-episode draw of who drives.
    pub mix_seed: u64,
    /// The dataset dir the labelled episodes go to (created).
    pub dir: &'a Path,
}

/// Evaluates a trained policy.
pub trait Evaluator: Sync {
    /// Roll out the checkpoint in `checkpoint` for `cell` (`profile.rollouts_per_task` seen
    /// rollouts; for `transparent` also the unseen objects) and return the result.
    fn eval(
        &self,
        cell: &Cell,
        method: &MethodConfig,
        profile: &Profile,
        checkpoint: &Path,
    ) -> Result<CellResult>;

    /// The seeds `eval` uses for `cell`, by use (the first of each consecutive range); recorded
    /// in the result's provenance. Default: none known.
    fn seeds(&self, cell: &Cell) -> BTreeMap<String, u64> {
        let _ = cell;
        BTreeMap::new()
    }

    /// [`Evaluator::eval`] with the rollouts (and held-out decision episodes) on the scenes of
    /// `overlay` ([`crate::overlay`]); `None` is [`Evaluator::eval`]. An evaluator that cannot
    /// change its scenes says so.
    fn eval_under(
        &self,
        cell: &Cell,
        method: &MethodConfig,
        profile: &Profile,
        checkpoint: &Path,
        overlay: Option<&SimOverlay>,
    ) -> Result<CellResult> {
        match overlay {
            None => self.eval(cell, method, profile, checkpoint),
            Some(o) => Err(Error::Invalid(format!(
                "this evaluator cannot apply the sim overlay {}",
                o.file
            ))),
        }
    }
}

/// A stand-in for a part that is not available in this build.
#[derive(Debug, Clone, Copy)]
pub struct Unavailable;

impl DemoSource for Unavailable {
    fn demos(&self, task: &str, _: u64, _: usize, _: &Path) -> Result<()> {
        Err(missing_demos(task))
    }
}

impl Trainer for Unavailable {
    fn train(
        &self,
        m: &MethodConfig,
        task: &str,
        _: u64,
        _: u64,
        _: &Path,
        _: &Path,
    ) -> Result<()> {
        Err(missing_train(&m.meta.name, task))
    }
}

impl Evaluator for Unavailable {
    fn eval(&self, cell: &Cell, _: &MethodConfig, _: &Profile, _: &Path) -> Result<CellResult> {
        Err(missing_eval(&cell.variant(), &cell.task))
    }
}

/// The error of `demos` without the simulator.
pub fn missing_demos(task: &str) -> Error {
    Error::Missing {
        step: "demos",
        part: "the simulated tasks and scripted experts of hire-sim",
        detail: format!(
            "task `{task}`: implement `hire_bench::pipeline::DemoSource` on hire-sim's expert \
             dataset writer"
        ),
    }
}

/// The error of `train` without the trainers.
pub fn missing_train(method: &str, task: &str) -> Error {
    Error::Missing {
        step: "train",
        part: "the policy trainers of hire-isr, hire-ime and hire-baselines",
        detail: format!(
            "method `{method}`, task `{task}`: implement `hire_bench::pipeline::Trainer` on them"
        ),
    }
}

/// The error of `eval` without the runtime.
pub fn missing_eval(variant: &str, task: &str) -> Error {
    Error::Missing {
        step: "eval",
        part: "the cross-rate runtime of hire-robot on the simulated backend",
        detail: format!(
            "`{variant}` on `{task}`: implement `hire_bench::pipeline::Evaluator` on it"
        ),
    }
}

/// demos → train → eval per cell, with demos and checkpoints cached under `work`.
pub struct PipelineRunner {
    /// Where method and ablation configs are found.
    pub experiment: Experiment,
    /// Counts and budgets.
    pub profile: Profile,
    /// Cache dir: `demos/<task>/s<seed>-n<count>/`, `checkpoints/<cell-id>/`.
    pub work: PathBuf,
    /// Demo writer.
    pub demos: Box<dyn DemoSource>,
    /// Trainer.
    pub trainer: Box<dyn Trainer>,
    /// Evaluator.
    pub evaluator: Box<dyn Evaluator>,
    /// Expert labeller of the `dagger` protocol (`None`: only `bc` can run).
    pub labeller: Option<Box<dyn Labeller>>,
    /// The training protocol (default: behaviour cloning).
    pub protocol: Protocol,
    /// The sim overlay every evaluation runs under, if any.
    pub overlay: Option<SimOverlay>,
    locks: Mutex<BTreeMap<PathBuf, Arc<Mutex<()>>>>,
}

/// Marks a cache dir as complete (written last).
const DONE: &str = ".done";

impl PipelineRunner {
    /// A pipeline from its three parts.
    pub fn new(
        experiment: Experiment,
        profile: Profile,
        work: impl Into<PathBuf>,
        demos: Box<dyn DemoSource>,
        trainer: Box<dyn Trainer>,
        evaluator: Box<dyn Evaluator>,
    ) -> Self {
        PipelineRunner {
            experiment,
            profile,
            work: work.into(),
            demos,
            trainer,
            evaluator,
            labeller: None,
            protocol: Protocol::default(),
            overlay: None,
            locks: Mutex::new(BTreeMap::new()),
        }
    }

    /// This runner with the training `protocol` ([`crate::protocol`]).
    pub fn with_protocol(mut self, protocol: Protocol) -> Self {
        self.protocol = protocol;
        self
    }

    /// This runner evaluating under `overlay` ([`crate::overlay`]).
    pub fn with_overlay(mut self, overlay: Option<SimOverlay>) -> Self {
        self.overlay = overlay;
        self
    }

    /// The pipeline as this build has it: every step reports the part it is missing.
    pub fn unavailable(experiment: Experiment, profile: Profile, work: impl Into<PathBuf>) -> Self {
        Self::new(
            experiment,
            profile,
            work,
            Box::new(Unavailable),
            Box::new(Unavailable),
            Box::new(Unavailable),
        )
    }

    /// The demo dir of a task and seed.
    pub fn demo_dir(&self, task: &str, seed: u64) -> PathBuf {
        self.work
            .join("demos")
            .join(task)
            .join(format!("s{seed}-n{}", self.profile.demos_per_task))
    }

    /// The checkpoint dir of a cell's behaviour-cloning training (shared by every overlay
    /// the cell is evaluated under, and the first round of `dagger`).
    pub fn checkpoint_dir(&self, cell: &Cell) -> PathBuf {
        self.work
            .join("checkpoints")
            .join(cell.training_cell().id())
    }

    /// Run `make` into `dir` unless `dir` is already complete (has the marker file); one writer
    /// per dir at a time within this process. What an interrupted `make` left in `dir` is
    /// cleared first unless `resumable`: a resumable step (training) finds its own periodic
    /// checkpoints there and goes on from the last one.
    pub(crate) fn cached(
        &self,
        dir: &Path,
        resumable: bool,
        make: impl FnOnce(&Path) -> Result<()>,
    ) -> Result<()> {
        let lock = {
            let mut locks = self.locks.lock().unwrap_or_else(|p| p.into_inner());
            locks.entry(dir.to_path_buf()).or_default().clone()
        };
        let _guard = lock.lock().unwrap_or_else(|p| p.into_inner());
        if dir.join(DONE).exists() {
            return Ok(());
        }
        // A dir without the marker is what an interrupted step left: start it afresh, unless
        // the step resumes from it.
        if dir.exists() && !resumable {
            std::fs::remove_dir_all(dir).map_err(|e| Error::io("cannot clear", dir, e))?;
        }
        std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
        make(dir)?;
        std::fs::write(dir.join(DONE), b"")
            .map_err(|e| Error::io("cannot write", dir.join(DONE), e))
    }

    /// Generate (or reuse) the demos of a task and seed; returns their dir.
    pub fn run_demos(&self, task: &str, seed: u64) -> Result<PathBuf> {
        let dir = self.demo_dir(task, seed);
        self.cached(&dir, false, |d| {
            self.demos.demos(task, seed, self.profile.demos_per_task, d)
        })?;
        self.demos.check(&dir)?;
        Ok(dir)
    }

    /// Train (or reuse) the cell's checkpoint under the runner's protocol; returns the dir of
    /// the final checkpoint.
    pub fn run_train(&self, cell: &Cell, method: &MethodConfig) -> Result<PathBuf> {
        let bc = self.run_bc(cell, method)?;
        if self.protocol.is_bc() {
            return Ok(bc);
        }
        crate::dagger::run_rounds(self, cell, method, &bc)
    }

    /// Train (or reuse) the cell's behaviour-cloning checkpoint; returns its dir.
    fn run_bc(&self, cell: &Cell, method: &MethodConfig) -> Result<PathBuf> {
        self.trainer.check(method)?;
        let demos = self.run_demos(&cell.task, cell.seed)?;
        let dir = self.checkpoint_dir(cell);
        self.cached(&dir, true, |d| {
            self.trainer.train(
                method,
                &cell.task,
                cell.seed,
                self.profile.train_steps,
                &demos,
                d,
            )
        })?;
        Ok(dir)
    }
}

impl CellRunner for PipelineRunner {
    fn name(&self) -> &str {
        "pipeline"
    }

    fn stamp(&self, cell: &Cell) -> Result<CellStamp> {
        let method = self
            .experiment
            .method(&cell.method, cell.ablation.as_deref())?;
        // Demos and training take the cell seed (`run_train`); the evaluator names its own.
        let mut seeds = BTreeMap::from([
            ("demos".to_string(), cell.seed),
            ("train".into(), cell.seed),
        ]);
        seeds.extend(self.evaluator.seeds(cell));
        Ok(CellStamp {
            config_hash: Some(crate::provenance::method_hash(&method)),
            profile_hash: Some(crate::provenance::profile_hash(&self.profile)),
            seeds,
        })
    }

    fn run(&self, cell: &Cell) -> Result<CellResult> {
        // Run the cell on a plain thread, not on the matrix's rayon worker: the libraries use
        // rayon pools of their own (episode generation, candle kernels), and a rayon worker
        // that waits on another pool steals queued cells meanwhile, so it could start a second
        // cell of the same task that then waits on the demo cache this thread holds.
        std::thread::scope(|s| {
            s.spawn(|| {
                let method = self
                    .experiment
                    .method(&cell.method, cell.ablation.as_deref())?;
                let overlay = self.overlay.as_ref();
                if cell.overlay.as_deref() != overlay.map(|o| o.name.as_str()) {
                    return Err(Error::Cell {
                        cell: cell.id(),
                        message: format!(
                            "the cell names sim overlay {:?}, the runner has {:?}",
                            cell.overlay,
                            overlay.map(|o| &o.name)
                        ),
                    });
                }
                let ckpt = self.run_train(cell, &method)?;
                self.evaluator
                    .eval_under(cell, &method, &self.profile, &ckpt, overlay)
            })
            .join()
            .unwrap_or_else(|_| {
                Err(Error::Cell {
                    cell: cell.id(),
                    message: "the cell's thread panicked".into(),
                })
            })
        })
    }

    fn conditions(&self) -> Conditions {
        Conditions {
            sim_overlay: self.overlay.as_ref().map(SimOverlay::stamp),
            protocol: self.protocol.name(),
        }
    }
}

/// The pipeline this build provides: hire-sim's experts write the demos, hire-isr and hire-ime
/// train (methods whose reasoner is `isr`), and hire-robot's runtime rolls out on the simulated
/// arm ([`crate::sim_pipeline`]). Methods the sim pipeline cannot train yet fail their cells
/// with an error naming the missing part.
pub fn default_runner(
    experiment: Experiment,
    profile: Profile,
    work: impl Into<PathBuf>,
) -> Result<PipelineRunner> {
    use crate::sim_pipeline::{SimDemos, SimEvaluator, SimTrainer};
    let order_decision = profile.order_decision;
    let mut runner = PipelineRunner::new(
        experiment,
        profile,
        work,
        Box::new(SimDemos {
            threads: None,
            progress: false,
            order_decision,
        }),
        Box::new(SimTrainer { progress: false }),
        Box::new(SimEvaluator { progress: false }),
    );
    runner.labeller = Some(Box::new(crate::shadow::SimLabeller));
    Ok(runner)
}
