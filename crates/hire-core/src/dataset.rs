//! Demonstration datasets as every trainer sees them: an [`Episode`] of 100 Hz wrench, 5 Hz
//! reasoner samples with images and target chunks, 50 Hz executor samples with the expert's
//! commands, stage outcomes and aliased decision points.
//!
//! The simulator writes these (`hire-sim`), LeRobot import produces them, and the reasoner and
//! executor trainers read them; so the types live here, below all of those crates.
//! Executor targets are stored as the expert's [`HybridCommand`] plus the contact interval it
//! belongs to: mapping them through a manifold's chart is the executor trainer's job, so the
//! simulator needs no manifold code.

use crate::{
    ActionChunk, ContactEntry, HybridCommand, Instant, Observation, RobotState, WrenchSample,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A visually aliased decision point: the views look (nearly) alike across classes, but the
/// correct next action differs. `label` is the ground-truth class.
///
/// A predicted chunk is decoded to a class with no auxiliary classifier: the class whose
/// `prototypes` entry (mean TCP displacement over the chunk `[dx, dy, dz]` in m, world frame,
/// and final gripper opening) is nearest to the chunk's own, after scaling each prototype
/// component by `scale`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionPoint {
    /// Which decision this is, e.g. `transparent.hover-before-vs-after-contact`.
    pub name: String,
    /// Ground-truth class index into `classes`.
    pub label: usize,
    /// Class names, e.g. `["keep-probing", "retreat-to-grasp"]`.
    pub classes: Vec<String>,
    /// Per class `[dx, dy, dz, gripper]` prototype of the correct action (m, m, m, 0..1).
    pub prototypes: Vec<[f64; 4]>,
    /// Per-component scale used for the nearest-prototype decode (m, m, m, 1).
    pub scale: [f64; 4],
}

impl DecisionPoint {
    /// Decode a chunk (relative to the current pose `from`) to the nearest class.
    pub fn decode(&self, from: &crate::Pose, chunk: &ActionChunk) -> Option<usize> {
        let n = chunk.actions.len();
        if n == 0 || self.prototypes.is_empty() {
            return None;
        }
        let p0 = from.translation.vector;
        let mut mean = nalgebra::Vector3::zeros();
        for a in &chunk.actions {
            mean += a.tcp_target.translation.vector - p0;
        }
        mean /= n as f64;
        let g = chunk.actions[n - 1].gripper;
        let feat = [mean.x, mean.y, mean.z, g];
        self.prototypes
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let d: f64 = (0..4)
                    .map(|k| ((feat[k] - p[k]) / self.scale[k].max(1e-9)).powi(2))
                    .sum();
                (i, d)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }
}

/// One reasoner training sample (5 Hz): the observation at `obs.t`, the expert's chunk from
/// there, and labels. The wrench history is read from the episode's `wrench` stream at
/// `obs.t` (causal), so it is not duplicated per sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReasonerSample {
    /// What the policy saw.
    pub obs: Observation,
    /// The expert's next `H` actions (absolute TCP targets, world ← tcp), 10 Hz by default.
    pub target: ActionChunk,
    /// Name of the task stage at `obs.t`.
    pub stage: String,
    /// Set where this sample is an aliased decision point.
    pub decision: Option<DecisionPoint>,
    /// Whether the expert's arbiter had granted the executor authority at `obs.t`. (Future
    /// wrench targets for the forecast loss are read from the episode's stream after `obs.t`.)
    pub in_contact: bool,
}

/// One executor training sample (50 Hz) inside contact interval `interval`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExecutorSample {
    /// Measured state at the tick.
    pub state: RobotState,
    /// The wrist view at the tick (if the episode has images for it).
    pub wrist: Option<crate::Image>,
    /// The expert's command at the tick (the IME target after mapping through the chart).
    pub expert: HybridCommand,
    /// Index into [`Episode::intervals`].
    pub interval: usize,
}

/// A contact-critical interval of an episode, with what a manifold needs to be instantiated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactInterval {
    /// Onset and release times.
    pub start: Instant,
    /// Release time.
    pub end: Instant,
    /// The contact entry at onset.
    pub entry: ContactEntry,
    /// Which manifold the task uses here (`surface`, `insertion`, `rotation`).
    pub manifold: String,
    /// Privileged manifold parameters known to the expert (TOML table, e.g. the socket axis or
    /// latch pivot), for deriving targets; policies never see them.
    pub manifold_params: BTreeMap<String, f64>,
}

/// The outcome of one task stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageOutcome {
    /// Stage name (e.g. `pick`, `contact`, `end-stop`).
    pub name: String,
    /// Whether it was completed.
    pub success: bool,
    /// When it completed, if it did.
    pub t: Option<Instant>,
}

/// Everything recorded about one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Task name (`transparent`, `connector`, `latch`).
    pub task: String,
    /// Seed the episode was randomized with.
    pub seed: u64,
    /// Instruction given to the policy.
    pub instruction: String,
    /// Stage outcomes, in task order.
    pub stages: Vec<StageOutcome>,
    /// Task-specific metrics (e.g. the latch precision metrics), by name, SI units.
    pub metrics: BTreeMap<String, f64>,
    /// Episode length (s).
    pub duration_s: f64,
}

/// One demonstration or rollout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Task, seed, outcomes.
    pub meta: EpisodeMeta,
    /// The 100 Hz F/T stream (TCP frame).
    pub wrench: Vec<WrenchSample>,
    /// Reasoner samples (5 Hz).
    pub reasoner: Vec<ReasonerSample>,
    /// Executor samples (50 Hz, contact only).
    pub executor: Vec<ExecutorSample>,
    /// Contact intervals.
    pub intervals: Vec<ContactInterval>,
}

impl Episode {
    /// The wrench stream as a [`crate::WrenchLog`] (for resampling at a sample's time).
    pub fn wrench_log(&self) -> crate::WrenchLog {
        let mut log = crate::WrenchLog::with_capacity(self.wrench.len().max(1));
        for s in &self.wrench {
            log.push(*s);
        }
        log
    }

    /// Indices of the reasoner samples at a decision point that `pick` accepts, in time order.
    pub fn decision_samples(&self, pick: impl Fn(&DecisionPoint) -> bool) -> Vec<usize> {
        self.reasoner
            .iter()
            .enumerate()
            .filter(|(_, r)| r.decision.as_ref().is_some_and(&pick))
            .map(|(i, _)| i)
            .collect()
    }
}
