//! What a run records: per-loop latency, deadline misses, authority intervals, projection
//! failures, every safe hold with its cause, and the [`EpisodeRecord`] that carries them,
//! written as JSON atomically (temp file + rename).

use crate::backend::{ClockKind, StageOutcome};
use crate::{Error, Result, RuntimeConfig};
use hire_core::dataset::DecisionPoint;
use hire_core::{Authority, HoldCause, Instant, Pose};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// Latency samples of one loop (µs), summarized at the end of a run.
#[derive(Debug, Clone, Default)]
pub struct LatencyRecorder {
    samples: Vec<f32>,
    deadline_misses: u64,
}

impl LatencyRecorder {
    /// A recorder with room for `n` samples (no allocation on the hot path until full).
    pub fn with_capacity(n: usize) -> Self {
        LatencyRecorder {
            samples: Vec::with_capacity(n),
            deadline_misses: 0,
        }
    }

    /// Record one latency (µs).
    pub fn record(&mut self, us: f64) {
        self.samples.push(us as f32);
    }

    /// Count a missed deadline.
    pub fn miss(&mut self) {
        self.deadline_misses += 1;
    }

    /// Median, p99 and max.
    pub fn stats(&self) -> LoopStats {
        let mut v = self.samples.clone();
        v.sort_by(f32::total_cmp);
        let q = |p: f64| {
            if v.is_empty() {
                0.0
            } else {
                let i = ((v.len() - 1) as f64 * p).round() as usize;
                v[i.min(v.len() - 1)] as f64
            }
        };
        LoopStats {
            count: v.len() as u64,
            median_us: q(0.5),
            p99_us: q(0.99),
            max_us: v.last().copied().unwrap_or(0.0) as f64,
            deadline_misses: self.deadline_misses,
        }
    }
}

/// Latency summary of one loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct LoopStats {
    /// Number of iterations measured.
    pub count: u64,
    /// Median latency (µs).
    pub median_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// Largest (µs).
    pub max_us: f64,
    /// Missed deadlines.
    pub deadline_misses: u64,
}

/// One interval of executor authority (from the arbiter), with the context latched at onset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AuthorityInterval {
    /// Who had authority.
    pub authority: Authority,
    /// Start (onset) time.
    pub start: Instant,
    /// End (release) time; `None` if the episode ended inside the interval.
    pub end: Option<Instant>,
    /// TCP pose at onset.
    pub entry_pose: Pose,
    /// Time of the reasoner output whose CCE was latched (`None`: no reasoner output yet).
    pub cce_t: Option<Instant>,
    /// How many times a CCE was latched in this interval (HIRE: exactly 1).
    pub cce_latches: u32,
    /// Executor ticks run in the interval.
    pub executor_steps: u64,
    /// Whether the executor asked for release.
    pub release_requested: bool,
}

/// One safe hold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoldRecord {
    /// When it started.
    pub t: Instant,
    /// Why.
    pub cause: HoldCause,
    /// Detail (the offending value, the error message).
    pub detail: String,
    /// Where the robot was held.
    pub pose: Pose,
    /// When it ended (resumed or stopped).
    pub end: Option<Instant>,
    /// Whether the robot resumed (else it was stopped).
    pub resumed: bool,
}

/// The telemetry of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Telemetry {
    /// Per-loop latency: `control` (whole 1 kHz tick), `wrench` (poll + log + arbiter),
    /// `executor` (step + projection + embedding), `reasoner` (one decision), and on the wall
    /// clock `wakeup` (lateness of each tick's start against its deadline).
    pub loops: BTreeMap<String, LoopStats>,
    /// Missed control deadlines (wall clock).
    pub deadline_misses: u64,
    /// Authority intervals granted by the arbiter.
    pub intervals: Vec<AuthorityInterval>,
    /// Projection solves that failed or were infeasible (the last safe command was used).
    pub projection_failures: u64,
    /// Commands sent to the backend.
    pub commands_sent: u64,
    /// Commands that were safe holds.
    pub hold_commands: u64,
    /// Reasoner decisions accepted.
    pub reasoner_decisions: u64,
    /// Reasoner results that arrived after authority had passed to the executor (discarded).
    pub reasoner_results_discarded: u64,
    /// Wrench samples logged.
    pub wrench_samples: u64,
    /// Wrench polls that brought no fresh sample.
    pub wrench_misses: u64,
    /// Largest commanded-pose step outside holds (m), for the seam guarantee.
    pub max_pose_step_m: f64,
    /// Commands whose pose target the tracking-error bound (`Limits::max_tracking_error`,
    /// [`crate::TrackingGuard`]) moved toward the measured pose, force → motion switches
    /// included.
    #[serde(default)]
    pub tracking_clamps: u64,
    /// Largest distance (m) between the pose target the step limiter passed on and the
    /// measured TCP pose, before the tracking-error bound, outside holds.
    #[serde(default)]
    pub max_tracking_error_m: f64,
    /// How the wall-clock loop was scheduled (`SCHED_FIFO 80, cpu 3`, or why that failed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub scheduling: Vec<String>,
}

/// The policy's choice at one of the task's aliased decision states.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionRecord {
    /// Observation time of the decision.
    pub t: Instant,
    /// The ground truth (name, label, classes, prototypes).
    pub point: DecisionPoint,
    /// The class the reasoner's chunk decodes to (`DecisionPoint::decode` from the observed
    /// TCP pose); `None` if it does not decode.
    pub predicted: Option<usize>,
}

/// How an episode ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum EndReason {
    /// The task reported it was done.
    TaskDone,
    /// `max_duration_s` elapsed.
    Timeout,
    /// A safe hold ended in a stop.
    SafeStop {
        /// The hold's cause.
        cause: HoldCause,
    },
    /// The backend failed.
    BackendError {
        /// The error.
        message: String,
    },
}

/// The record of one episode: what the CLI prints and writes next to the results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Policy name.
    pub policy: String,
    /// Backend name.
    pub backend: String,
    /// Episode seed.
    pub seed: u64,
    /// Which clock ran the loops.
    pub clock: ClockKind,
    /// Episode duration (s, episode time).
    pub duration_s: f64,
    /// Control ticks run.
    pub ticks: u64,
    /// How it ended.
    pub end: EndReason,
    /// Stage outcomes reported by the task.
    pub stages: Vec<StageOutcome>,
    /// Overall success as the task judged it.
    pub success: Option<bool>,
    /// Task metrics at the end (e.g. latch precision).
    #[serde(default)]
    pub metrics: BTreeMap<String, f64>,
    /// The policy's choices at aliased decision states (simulated tasks).
    #[serde(default)]
    pub decisions: Vec<DecisionRecord>,
    /// Every safe hold.
    pub holds: Vec<HoldRecord>,
    /// Loop telemetry.
    pub telemetry: Telemetry,
    /// The config it ran with.
    pub config: RuntimeConfig,
}

impl EpisodeRecord {
    /// One line per stage, for the CLI (`pick: ok at 3.210 s`).
    pub fn stage_summary(&self) -> String {
        let mut s = String::new();
        for st in &self.stages {
            let when = st.t.map(|t| format!(" at {t}")).unwrap_or_default();
            let ok = if st.success { "ok" } else { "not reached" };
            s.push_str(&format!("{}: {ok}{when}\n", st.name));
        }
        s
    }

    /// Write as pretty JSON, atomically.
    pub fn write_json(&self, path: impl AsRef<Path>) -> Result<()> {
        write_json_atomic(path.as_ref(), self)
    }
}

/// Serialize `value` to `path` through a temp file in the same directory and a rename, so a
/// reader never sees a partial file.
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let json = serde_json::to_vec_pretty(value)?;
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("episode.json");
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(&json).map_err(io)?;
    f.sync_all().map_err(io)?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io)
}
