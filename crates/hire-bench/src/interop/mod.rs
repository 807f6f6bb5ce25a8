//! Interop with the tools robot-learning people already use: the LeRobot dataset layout (v3.0)
//! and, behind the `rerun` feature, rerun `.rrd` recordings.
//!
//! # LeRobot v3.0 layout written by [`export_lerobot`]
//!
//! One LeRobot *frame* is one reasoner sample of an [`Episode`] (5 Hz in the simulator; `fps`
//! in `info.json` is the rounded median spacing). Paths are relative to the dataset root.
//!
//! | path | what |
//! |---|---|
//! | `meta/info.json` | `codebase_version: "v3.0"`, `fps`, typed `features`, totals, path templates, and a `hire` section documenting the tables below (LeRobot ignores unknown top-level keys with a warning) |
//! | `meta/tasks.parquet` | `task_index` (int64) with the instruction string as the pandas index `task`, as LeRobot writes it |
//! | `meta/episodes/chunk-000/file-000.parquet` | `episode_index`, `tasks`, `length`, `data/chunk_index`, `data/file_index`, `dataset_from_index`, `dataset_to_index`, `meta/episodes/chunk_index`, `meta/episodes/file_index`, plus `hire/episode` (JSON: [`EpisodeMeta`], contact intervals with privileged manifold parameters, wrench frame) |
//! | `meta/stats.json` | `min`/`max`/`mean`/`std`/`count` of every numeric feature, per channel for images (`[3,1,1]`, values in 0..1) |
//! | `data/chunk-000/file-000.parquet` | the frames (below) |
//! | `hire/wrench/chunk-000/file-000.parquet` | the **100 Hz wrench stream**: `episode_index`, `t_us` (µs since episode start), `timestamp` (s), `wrench` (float64 ×6: fx fy fz mx my mz, TCP frame, N and N·m) |
//! | `hire/frames/chunk-000/file-000.parquet` | per frame, exact: `index`, `episode_index`, `sample` (JSON [`ReasonerSample`] without pixel data: target chunk, stage, decision point, contact flag), `pixels` (its views' `f32` pixels, little-endian, views in order) |
//! | `hire/executor/chunk-000/file-000.parquet` | the 50 Hz executor samples: `episode_index`, `t_us`, `sample` (JSON [`ExecutorSample`] without pixel data), `pixels` (wrist view `f32` LE, empty if none) |
//!
//! Frame columns (`data/`), all declared in `features`:
//! - `observation.state` float32 ×14: TCP position `x y z` (m, world), orientation `qx qy qz qw`
//!   (world ← tcp), twist `vx vy vz wx wy wz` (m/s, rad/s, world), `gripper` (0 closed … 1 open);
//! - `observation.wrench` float32 ×6: the latest wrench `fx fy fz mx my mz` at the frame, TCP
//!   frame, N and N·m (the feature's `info` says so);
//! - `action` float32 ×8: the expert's next TCP target `x y z qx qy qz qw` + `gripper`;
//! - `observation.images.<view>` `image`: PNG bytes in the struct `{bytes, path}` LeRobot uses,
//!   RGB8 with R = depth / 2 m (clamped), G = B = intensity (hire-sim's 2-channel views);
//! - `timestamp` float32 (s), `frame_index`, `episode_index`, `index`, `task_index` int64.
//!
//! The float32 frame columns are what a LeRobot policy reads. The `hire/` tables carry the rest
//! at full precision, so [`import_lerobot`] of a dataset written here gives back the identical
//! episodes (and [`crate::sim_pipeline`] trains on them exactly as on the native dir).
//!
//! # Import of other LeRobot datasets
//!
//! A dataset recorded elsewhere (a real Flexiv arm) has no `hire/` tables; a small TOML
//! [`Mapping`] says which feature is the wrench (its frame and units, and optionally a
//! high-rate wrench table), which image keys are the global and wrist cameras, and where the
//! TCP pose and gripper are inside the state and action vectors. What cannot be used is refused
//! with an error naming the key ([`InteropError::Mapping`]): a missing wrench key, video-only
//! cameras (no decoder here), an unknown frame or unit. See [`mapping`] for how episodes are
//! built from frames (reasoner samples, contact intervals from the wrench, executor samples).
//!
//! ```no_run
//! use hire_bench::interop::{export_lerobot, import_lerobot, ExportOptions, Mapping};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let info = export_lerobot("runs/quick/work/demos/latch/s0-n20".as_ref(), "lerobot/latch".as_ref(),
//!                           &ExportOptions::default())?;
//! println!("{} frames at {} fps", info.frames, info.fps);
//! let m = import_lerobot("lerobot/latch".as_ref(), "demos/latch".as_ref(), &Mapping::for_hire("latch"))?;
//! assert_eq!(m.episodes.len(), info.episodes);
//! # Ok(()) }
//! ```
//!
//! [`Episode`]: hire_core::dataset::Episode
//! [`EpisodeMeta`]: hire_core::dataset::EpisodeMeta
//! [`ReasonerSample`]: hire_core::dataset::ReasonerSample
//! [`ExecutorSample`]: hire_core::dataset::ExecutorSample

pub mod cli;
pub mod lerobot;
pub mod mapping;
mod table;

#[cfg(feature = "rerun")]
pub mod record;

pub use lerobot::{
    export_episodes, export_lerobot, import_lerobot, read_lerobot, ExportOptions, ExportSummary,
    HIRE_EXTENSION,
};
pub use mapping::Mapping;

use std::path::PathBuf;

/// Errors of LeRobot import/export and recordings.
#[derive(Debug, thiserror::Error)]
pub enum InteropError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A parquet file could not be read or written.
    #[error("{path}: parquet: {message}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A JSON file or column is not what it should be.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The dataset does not have the layout or content expected (names the file and column).
    #[error("{path}: {message}")]
    Layout {
        /// The file (or dataset root).
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The mapping asks for something the dataset cannot give, or is malformed; `key` is the
    /// mapping key (e.g. `wrench.key`) and `feature` the dataset feature it names, if any.
    #[error("mapping `{key}`{}: {message}", feature.as_ref().map(|f| format!(" (feature `{f}`)")).unwrap_or_default())]
    Mapping {
        /// The mapping key.
        key: String,
        /// The dataset feature it names.
        feature: Option<String>,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// The native (hire-sim) dataset could not be read or written.
    #[error("native dataset: {0}")]
    Native(#[from] hire_sim::SimError),
    /// A recording could not be written.
    #[error("recording {path}: {message}")]
    Record {
        /// The `.rrd` file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// `Result` with [`InteropError`].
pub type Result<T, E = InteropError> = std::result::Result<T, E>;

pub(crate) fn io_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> InteropError + '_ {
    move |source| InteropError::Io {
        path: path.to_path_buf(),
        source,
    }
}
