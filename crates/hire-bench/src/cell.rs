//! Cells of the experiment matrix and what running one produces.
//!
//! A [`Cell`] is one (method, ablation, task, seed) combination. A [`CellRunner`] turns it into a
//! [`CellResult`]: per-episode stage outcomes and task metrics, the aliased-decision
//! predictions, optional wrench traces around decisions (Fig. 5) and the wall time. The matrix
//! writes each result as JSON under `<out>/cells/<cell-id>.json`; the report reads only those
//! files, so anything that writes them (a cluster job, another tool) feeds the report.
//!
//! ```
//! use hire_bench::cell::Cell;
//! let c = Cell::new("hire", Some("no-cce"), "latch", 3);
//! assert_eq!(c.id(), "hire+no-cce__latch__s3");
//! assert_eq!(c.variant(), "hire+no-cce");
//! assert_eq!(Cell::parse_id(&c.id()).unwrap(), c);
//! // Under a sim overlay (evaluation on another layout; trained as the plain cell):
//! let o = Cell::new("hire", None, "latch", 0).with_overlay(Some("latch-shifted"));
//! assert_eq!(o.id(), "hire__latch__s0__latch-shifted");
//! assert_eq!(Cell::parse_id(&o.id()).unwrap(), o);
//! assert_eq!(o.training_cell(), Cell::new("hire", None, "latch", 0));
//! ```

use crate::{Error, Result};
use hire_core::dataset::StageOutcome;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One (method, ablation, task, seed) combination of the matrix.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cell {
    /// Method name: `hire` or a baseline (`vision-only`, `naive-force`, ...): the config
    /// `configs/hire.toml` or `configs/baselines/<method>.toml`.
    pub method: String,
    /// Ablation overlay applied to the method (`configs/ablations/<name>.toml`), if any.
    pub ablation: Option<String>,
    /// Task name: `transparent`, `connector` or `latch`.
    pub task: String,
    /// Seed for demos, training and evaluation of this cell.
    pub seed: u64,
    /// The sim overlay the cell is evaluated under ([`crate::overlay`]), if any; the cell
    /// trains as its [`Cell::training_cell`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overlay: Option<String>,
}

impl Cell {
    /// A cell.
    pub fn new(method: &str, ablation: Option<&str>, task: &str, seed: u64) -> Self {
        Cell {
            method: method.into(),
            ablation: ablation.map(Into::into),
            task: task.into(),
            seed,
            overlay: None,
        }
    }

    /// This cell evaluated under the sim overlay `overlay` (or under none).
    pub fn with_overlay(mut self, overlay: Option<&str>) -> Self {
        self.overlay = overlay.map(Into::into);
        self
    }

    /// The cell whose training this cell uses: itself without its overlay.
    pub fn training_cell(&self) -> Cell {
        self.clone().with_overlay(None)
    }

    /// The method with its ablation, e.g. `hire` or `hire+shuffled-history`: one row of a table.
    pub fn variant(&self) -> String {
        match &self.ablation {
            Some(a) => format!("{}+{a}", self.method),
            None => self.method.clone(),
        }
    }

    /// A file-name-safe id, unique per cell: `<variant>__<task>__s<seed>`, with
    /// `__<overlay>` appended under a sim overlay.
    pub fn id(&self) -> String {
        let base = format!("{}__{}__s{}", self.variant(), self.task, self.seed);
        match &self.overlay {
            Some(o) => format!("{base}__{o}"),
            None => base,
        }
    }

    /// The inverse of [`Cell::id`].
    pub fn parse_id(id: &str) -> Result<Cell> {
        let bad = || {
            Error::Invalid(format!(
                "`{id}` is not a cell id (<method>[+<ablation>]__<task>__s<seed>[__<overlay>])"
            ))
        };
        let mut parts = id.split("__");
        let (variant, task, seed) = match (parts.next(), parts.next(), parts.next()) {
            (Some(v), Some(t), Some(s)) => (v, t, s),
            _ => return Err(bad()),
        };
        let overlay = parts.next();
        if parts.next().is_some() || overlay.is_some_and(|o| !crate::overlay::valid_name(o)) {
            return Err(bad());
        }
        let seed = seed
            .strip_prefix('s')
            .and_then(|s| s.parse::<u64>().ok())
            .ok_or_else(bad)?;
        let (method, ablation) = match variant.split_once('+') {
            Some((m, a)) => (m, Some(a)),
            None => (variant, None),
        };
        if method.is_empty() || task.is_empty() || ablation == Some("") {
            return Err(bad());
        }
        Ok(Cell::new(method, ablation, task, seed).with_overlay(overlay))
    }
}

/// Which evaluation set an episode belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Split {
    /// The task's training distribution (Table I, Table II).
    Seen,
    /// Unseen objects outside the training ranges (Table III).
    Unseen,
}

/// One evaluation rollout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeResult {
    /// The rollout's randomization seed.
    pub seed: u64,
    /// Seen or unseen distribution.
    pub split: Split,
    /// Object name for unseen-object rollouts (Table III columns), else `None`.
    #[serde(default)]
    pub object: Option<String>,
    /// Stage outcomes in task order (cumulative: a stage counts only if reached).
    pub stages: Vec<StageOutcome>,
    /// Task metrics by name (see [`crate::metrics`] for the names the report reads). A metric
    /// that is undefined for this rollout is absent; `null` (how JSON writers store NaN) reads
    /// as absent.
    #[serde(default, deserialize_with = "finite_metrics")]
    pub metrics: BTreeMap<String, f64>,
    /// Simulated (or real) episode length (s).
    pub duration_s: f64,
}

fn finite_metrics<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<BTreeMap<String, f64>, D::Error> {
    let m: BTreeMap<String, Option<f64>> = Deserialize::deserialize(d)?;
    Ok(m.into_iter()
        .filter_map(|(k, v)| v.filter(|x| x.is_finite()).map(|x| (k, x)))
        .collect())
}

impl EpisodeResult {
    /// Whether every stage succeeded.
    pub fn success(&self) -> bool {
        !self.stages.is_empty() && self.stages.iter().all(|s| s.success)
    }
}

/// One prediction at an aliased decision state (Fig. 3): the chunk decoded to a class by
/// [`hire_core::dataset::DecisionPoint::decode`].
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecisionPrediction {
    /// Decision name, e.g. `latch.start-vs-end-stop` (the situation: the connector names its
    /// `insert` states `pre-insertion` or `failed-acquisition`).
    pub decision: String,
    /// The decision family the classes belong to ([`decision_family`]): one two-way choice is
    /// one family with two classes, whatever situations its states are named by. Empty in
    /// results written before families existed (then the decision name is the family).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub family: String,
    /// The held-out episode the state comes from (its simulation seed): the unit the report's
    /// bootstrap resamples. `None` in results written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode: Option<u64>,
    /// Ground-truth class index.
    pub label: usize,
    /// Predicted class index; `None` when the chunk could not be decoded (counts as wrong).
    pub predicted: Option<usize>,
}

/// The decision family of a point: its task prefix and its class list,
/// `<task>.<class 0>-vs-<class 1>…` (e.g. `connector.insert-vs-return-home` for the
/// connector's `pre-insertion`, `failed-acquisition` and `cycle-complete` states). Balanced
/// accuracy weighs each (family, class) once, so naming the states of one class by situation
/// cannot turn a two-way decision into three classes.
pub fn decision_family(point: &hire_core::dataset::DecisionPoint) -> String {
    let task = point.name.split('.').next().unwrap_or("");
    format!("{task}.{}", point.classes.join("-vs-"))
}

impl DecisionPrediction {
    /// Decode the policy's chunk at an aliased decision point (relative to the TCP pose
    /// `from`, world ← tcp) to a class, with no auxiliary classifier.
    ///
    /// ```
    /// use hire_bench::cell::DecisionPrediction;
    /// use hire_core::dataset::DecisionPoint;
    /// use hire_core::{Action, ActionChunk, Instant, Pose};
    /// let point = DecisionPoint {
    ///     name: "latch.start-vs-end-stop".into(), label: 1,
    ///     classes: vec!["press-and-turn".into(), "return-home".into()],
    ///     prototypes: vec![[0.0, 0.0, -0.015, 0.0], [0.0, 0.0, 0.05, 0.0]],
    ///     scale: [0.01, 0.01, 0.01, 1.0],
    /// };
    /// let up = Pose::translation(0.0, 0.0, 0.05);
    /// let chunk = ActionChunk { t0: Instant(0), dt: 0.1, actions: vec![Action { tcp_target: up, gripper: 0.0 }] };
    /// let p = DecisionPrediction::decode(&point, &Pose::identity(), &chunk);
    /// assert_eq!((p.label, p.predicted), (1, Some(1)));
    /// ```
    pub fn decode(
        point: &hire_core::dataset::DecisionPoint,
        from: &hire_core::Pose,
        chunk: &hire_core::ActionChunk,
    ) -> DecisionPrediction {
        DecisionPrediction {
            decision: point.name.clone(),
            family: decision_family(point),
            episode: None,
            label: point.label,
            predicted: point.decode(from, chunk),
        }
    }

    /// The family this prediction's classes belong to (the decision name for results written
    /// before families were recorded).
    pub fn family(&self) -> &str {
        if self.family.is_empty() {
            &self.decision
        } else {
            &self.family
        }
    }
}

/// A recorded wrench trace before an aliased decision (Fig. 5).
///
/// Channels are named, so a trace can hold the raw TCP-frame wrench
/// (`fx fy fz mx my mz`, see [`WrenchTrace::tcp`]) or a task decomposition such as the
/// latch's `radial tangential normal` forces about the pivot (hire-sim's `signatures`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WrenchTrace {
    /// Decision name the trace leads up to.
    pub decision: String,
    /// The class (what physically happened), e.g. `end-stop` or `inner-obstruction`.
    pub class: String,
    /// Frame or decomposition of the channels, e.g. `tcp` or `latch-polar`.
    pub frame: String,
    /// Channel names; forces in N, moments in N·m. Channels named `m*` are moments.
    pub channels: Vec<String>,
    /// Sample times relative to the decision (s, ≤ 0).
    pub t_s: Vec<f64>,
    /// Per sample, one value per channel.
    pub values: Vec<Vec<f64>>,
}

/// Channel names of a TCP-frame wrench.
pub const TCP_CHANNELS: [&str; 6] = ["fx", "fy", "fz", "mx", "my", "mz"];

impl WrenchTrace {
    /// The TCP-frame wrench samples within `window_s` before `at` (inclusive), times relative
    /// to `at`. Non-finite samples (sensor dropouts) are skipped.
    pub fn tcp(
        decision: &str,
        class: &str,
        samples: &[hire_core::WrenchSample],
        at: hire_core::Instant,
        window_s: f64,
    ) -> WrenchTrace {
        let at_s = at.as_secs_f64();
        let mut t_s = Vec::new();
        let mut values = Vec::new();
        for s in samples {
            let dt = s.t.as_secs_f64() - at_s;
            if dt <= 0.0 && dt >= -window_s && s.wrench.is_finite() {
                t_s.push(dt);
                values.push(s.wrench.as_vector().iter().copied().collect());
            }
        }
        WrenchTrace {
            decision: decision.into(),
            class: class.into(),
            frame: "tcp".into(),
            channels: TCP_CHANNELS.iter().map(|c| c.to_string()).collect(),
            t_s,
            values,
        }
    }

    /// Indices of the force channels (all channels not named `m*`).
    pub fn force_channels(&self) -> Vec<usize> {
        (0..self.channels.len())
            .filter(|i| !self.channels[*i].starts_with('m'))
            .collect()
    }

    /// Per sample, the Euclidean norm over the force channels (N).
    pub fn force_norm(&self) -> Vec<f64> {
        let idx = self.force_channels();
        self.values
            .iter()
            .map(|v| {
                idx.iter()
                    .filter_map(|i| v.get(*i))
                    .map(|x| x * x)
                    .sum::<f64>()
                    .sqrt()
            })
            .collect()
    }
}

/// Where and how a result was produced.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// Runner name (`pipeline`, `synthetic`, ...).
    pub runner: String,
    /// Profile name (`quick`, `paper`).
    pub profile: String,
    /// The code: the binary's build commit, with the working tree's when it differs (see
    /// [`crate::provenance::code_commit`]), or `unknown`.
    pub commit: String,
    /// Host name.
    pub host: String,
    /// Logical cores available to the process.
    pub cores: usize,
    /// What the cell ran under, hashed ([`CellStamp`]); `None` in results written before
    /// hashes were recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config_hash: Option<String>,
    /// The profile's counts and budgets, hashed ([`crate::provenance::profile_hash`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile_hash: Option<String>,
    /// Every seed the cell used, by what it seeded (`demos`, `train`, `eval`, `unseen`,
    /// `decisions`: the first seed of a consecutive range where there is one per episode).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub seeds: BTreeMap<String, u64>,
    /// The sim overlay the cell was evaluated under ([`crate::overlay`]); absent: the
    /// training distribution.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim_overlay: Option<crate::overlay::OverlayStamp>,
    /// The training protocol that made the cell's policy ([`crate::protocol`]), e.g. `bc`
    /// or `dagger(rounds=2, rollouts=4, steps=100, beta=0)`; results written before the field
    /// existed read as `bc`.
    #[serde(default = "crate::protocol::bc_name")]
    pub protocol: String,
    /// The command line of the process that ran the cell ([`crate::matrix::MatrixOptions`]);
    /// absent in results written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
}

impl Default for Provenance {
    /// Empty fields, no hashes, protocol `bc`.
    fn default() -> Self {
        Provenance {
            runner: String::new(),
            profile: String::new(),
            commit: String::new(),
            host: String::new(),
            cores: 0,
            config_hash: None,
            profile_hash: None,
            seeds: BTreeMap::new(),
            sim_overlay: None,
            protocol: crate::protocol::bc_name(),
            command: None,
        }
    }
}

/// What a runner says about a cell before running it: the hashes its result will carry and the
/// seeds it will use. A finished cell whose hashes differ from the current ones is stale: the
/// matrix refuses to count it as done, and the report refuses to pool it with fresh cells.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CellStamp {
    /// [`crate::provenance::method_hash`] of the cell's method (with its ablation).
    pub config_hash: Option<String>,
    /// [`crate::provenance::profile_hash`] of the profile.
    pub profile_hash: Option<String>,
    /// Seeds by use.
    pub seeds: BTreeMap<String, u64>,
}

/// Everything a cell produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellResult {
    /// The cell.
    pub cell: Cell,
    /// Evaluation rollouts.
    pub episodes: Vec<EpisodeResult>,
    /// Predictions at aliased decision states.
    #[serde(default)]
    pub decisions: Vec<DecisionPrediction>,
    /// Predictions at the same aliased decision states with the 100 Hz wrench samples of the
    /// reasoner's history window permuted at evaluation time (the trained model is unchanged):
    /// Fig. 3's "ordered model, history shuffled at test" input. Empty for runners that do not
    /// compute it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub decisions_shuffled_at_test: Vec<DecisionPrediction>,
    /// Wrench traces before decisions (optional; Fig. 5).
    #[serde(default)]
    pub wrench_traces: Vec<WrenchTrace>,
    /// Wall time of the whole cell (demos, training, evaluation) (s).
    pub wall_time_s: f64,
    /// Runner, profile, commit, machine.
    pub provenance: Provenance,
}

impl CellResult {
    /// An empty result for `cell` (no episodes yet; provenance and wall time are set by the
    /// matrix).
    pub fn empty(cell: &Cell) -> CellResult {
        CellResult {
            cell: cell.clone(),
            episodes: Vec::new(),
            decisions: Vec::new(),
            decisions_shuffled_at_test: Vec::new(),
            wrench_traces: Vec::new(),
            wall_time_s: 0.0,
            provenance: Provenance::default(),
        }
    }

    /// Drop what JSON cannot hold: non-finite metrics (undefined, e.g. a retention over an
    /// empty interval) and trace samples with a non-finite value. Returns how many were dropped.
    pub fn sanitize(&mut self) -> usize {
        let mut dropped = 0;
        for e in &mut self.episodes {
            let before = e.metrics.len();
            e.metrics.retain(|_, v| v.is_finite());
            dropped += before - e.metrics.len();
            if !e.duration_s.is_finite() {
                e.duration_s = 0.0;
                dropped += 1;
            }
        }
        for tr in &mut self.wrench_traces {
            let keep: Vec<bool> = tr
                .t_s
                .iter()
                .zip(&tr.values)
                .map(|(t, v)| t.is_finite() && v.iter().all(|x| x.is_finite()))
                .collect();
            let n = tr.t_s.len().min(tr.values.len());
            dropped +=
                keep.iter().filter(|k| !**k).count() + tr.t_s.len() + tr.values.len() - 2 * n;
            let mut it = keep.iter();
            tr.t_s.truncate(n);
            tr.values.truncate(n);
            tr.t_s.retain(|_| *it.next().unwrap_or(&false));
            let mut it = keep.iter();
            tr.values.retain(|_| *it.next().unwrap_or(&false));
        }
        if !self.wall_time_s.is_finite() {
            self.wall_time_s = 0.0;
        }
        dropped
    }

    /// This result with wall time, machine and command line blanked: what must agree between two runs of the
    /// same cell (a sharded and an unsharded matrix, a rerun).
    pub fn outcome(&self) -> CellResult {
        let mut r = self.clone();
        r.wall_time_s = 0.0;
        r.provenance.host = String::new();
        r.provenance.cores = 0;
        r.provenance.commit = String::new();
        r.provenance.command = None;
        r
    }
}

/// What a runner's cells are made under, beyond the cell itself: recorded in every result's
/// [`Provenance`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Conditions {
    /// The sim overlay of the evaluation, if any.
    pub sim_overlay: Option<crate::overlay::OverlayStamp>,
    /// The training protocol's name ([`crate::protocol::Protocol::name`]).
    pub protocol: String,
}

impl Default for Conditions {
    fn default() -> Self {
        Conditions {
            sim_overlay: None,
            protocol: crate::protocol::bc_name(),
        }
    }
}

/// Runs one cell: demos → train → eval for the cell's method, ablation, task and seed.
///
/// Implementations must be deterministic in the cell (same cell, same result up to wall
/// time) so that sharded and resumed runs equal one run, and `Sync` because cells run in
/// parallel. An error fails only this cell; the matrix records it and goes on.
pub trait CellRunner: Sync {
    /// A short name recorded in each result's provenance (`pipeline`, `synthetic`, ...).
    fn name(&self) -> &str;
    /// Run the cell. `CellResult::provenance` and `wall_time_s` are filled in by the matrix.
    fn run(&self, cell: &Cell) -> Result<CellResult>;
    /// The cell's hashes and seeds (default: none known, as for the synthetic runner).
    fn stamp(&self, cell: &Cell) -> Result<CellStamp> {
        let _ = cell;
        Ok(CellStamp::default())
    }
    /// The overlay and protocol this runner's cells are made under (default: none, `bc`).
    fn conditions(&self) -> Conditions {
        Conditions::default()
    }
}
