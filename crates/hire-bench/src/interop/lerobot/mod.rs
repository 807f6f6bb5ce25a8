//! Export of native episodes to the LeRobot v3.0 layout, and import back (exact for datasets
//! written here, through a [`Mapping`] for others). The layout is described in [`super`].
//!
//! One file per job: `export.rs` (native episodes → the tables and `meta/`), `stats.rs`
//! (`meta/stats.json`), `info.rs` (`meta/info.json`), `image.rs` (views ↔ PNG RGB8),
//! `exact.rs` (the `hire/` tables → native episodes); this file holds the layout's names and
//! the reading entry points.

mod exact;
mod export;
mod image;
mod info;
mod stats;

pub use export::{export_episodes, export_lerobot, ExportOptions, ExportSummary};
pub use image::{image_rgb8, png_rgb8};

use super::mapping::{self, Mapping};
use super::table::layout;
use super::{io_err, InteropError, Result};
use hire_core::dataset::{ContactInterval, Episode, EpisodeMeta};
use hire_core::Frame;
use hire_sim::dataset::{self as simdata, DatasetConfig, Manifest, ManifestEntry};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

/// Tag of the `hire` section in `meta/info.json`.
pub const HIRE_EXTENSION: &str = "hire-lerobot/1";

/// The LeRobot codebase version written.
pub const CODEBASE_VERSION: &str = "v3.0";

const DATA_FILE: &str = "data/chunk-000/file-000.parquet";
const EPISODES_FILE: &str = "meta/episodes/chunk-000/file-000.parquet";
const TASKS_FILE: &str = "meta/tasks.parquet";
const WRENCH_DIR: &str = "hire/wrench";
const FRAMES_DIR: &str = "hire/frames";
const EXECUTOR_DIR: &str = "hire/executor";
const EPISODE_COLUMN: &str = "hire/episode";

/// Names of the 14 `observation.state` values.
pub const STATE_NAMES: [&str; 14] = [
    "x", "y", "z", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "wx", "wy", "wz", "gripper",
];
/// Names of the 8 `action` values.
pub const ACTION_NAMES: [&str; 8] = ["x", "y", "z", "qx", "qy", "qz", "qw", "gripper"];
/// Names of the 6 wrench values.
pub const WRENCH_NAMES: [&str; 6] = ["fx", "fy", "fz", "mx", "my", "mz"];

/// Per-episode data that has no LeRobot column (the `hire/episode` JSON column).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct EpisodeExtra {
    meta: EpisodeMeta,
    intervals: Vec<ContactInterval>,
    wrench_frame: Frame,
    /// The native file stem, so an import writes the same file names.
    file: String,
}

fn f32_le(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn f32_from_le(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn to_json<T: Serialize>(v: &T) -> Result<String> {
    serde_json::to_string(v).map_err(|e| InteropError::Json {
        path: "(column)".into(),
        message: e.to_string(),
    })
}

fn from_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str, s: &str) -> Result<T> {
    serde_json::from_str(s).map_err(|e| InteropError::Json {
        path: path.to_path_buf(),
        message: format!("{what}: {e}"),
    })
}

fn write_json(path: &Path, v: &Value) -> Result<()> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(io_err(d))?;
    }
    let b = serde_json::to_vec_pretty(v).map_err(|e| InteropError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    std::fs::write(path, b).map_err(io_err(path))
}

/// `meta/info.json` of a LeRobot dataset, as JSON (checks `codebase_version`).
pub fn read_info(dir: &Path) -> Result<Value> {
    let path = dir.join("meta/info.json");
    let b = std::fs::read(&path).map_err(io_err(&path))?;
    let v: Value = serde_json::from_slice(&b).map_err(|e| InteropError::Json {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let version = v["codebase_version"].as_str().unwrap_or("");
    if !version.starts_with("v3") {
        return Err(layout(
            &path,
            format!("codebase_version `{version}`: only LeRobot v3.x datasets are read (convert v2.1 with LeRobot's convert_dataset_v21_to_v30)"),
        ));
    }
    if !v["features"].is_object() {
        return Err(layout(&path, "no `features` object"));
    }
    Ok(v)
}

/// Read a LeRobot dataset into native episodes: exactly, from the `hire/` tables, when it was
/// written by [`export_episodes`] and `mapping.use_hire_extension` is set; otherwise from the
/// LeRobot frames through `mapping`.
pub fn read_lerobot(dir: &Path, mapping: &Mapping) -> Result<(Manifest, Vec<Episode>)> {
    let info = read_info(dir)?;
    if mapping.use_hire_extension && info["hire"]["format"].as_str() == Some(HIRE_EXTENSION) {
        return exact::read_exact(dir, &info);
    }
    mapping::read_foreign(dir, &info, mapping)
}

/// Import a LeRobot dataset into a native dataset dir `dest` (hire-sim's layout: what
/// `hire-bench train` and [`crate::sim_pipeline`] read). Returns the manifest written.
pub fn import_lerobot(dir: &Path, dest: &Path, mapping: &Mapping) -> Result<Manifest> {
    let (manifest, episodes) = read_lerobot(dir, mapping)?;
    write_native(dest, &manifest, &episodes)?;
    Ok(manifest)
}

/// Write episodes and their manifest as a native dataset dir.
pub fn write_native(dest: &Path, manifest: &Manifest, episodes: &[Episode]) -> Result<()> {
    std::fs::create_dir_all(dest).map_err(io_err(dest))?;
    for (e, ep) in manifest.episodes.iter().zip(episodes) {
        simdata::write_episode(&dest.join(&e.file), ep)?;
    }
    let path = dest.join("manifest.json");
    let b = serde_json::to_vec_pretty(manifest).map_err(|e| InteropError::Json {
        path: path.clone(),
        message: e.to_string(),
    })?;
    std::fs::write(&path, b).map_err(io_err(&path))
}

/// A manifest for episodes that did not come from the simulator.
pub fn manifest_for(task: &str, stage_names: Vec<String>, episodes: &[Episode]) -> Manifest {
    Manifest {
        format: simdata::FORMAT.into(),
        task: task.into(),
        stage_names,
        config: DatasetConfig {
            episodes: episodes.len(),
            progress: false,
            ..DatasetConfig::default()
        },
        expert_revision: 0,
        episodes: episodes
            .iter()
            .enumerate()
            .map(|(i, e)| ManifestEntry {
                file: simdata::episode_stem(i),
                seed: e.meta.seed,
                stages: e.meta.stages.iter().map(|s| s.success).collect(),
                duration_s: e.meta.duration_s,
            })
            .collect(),
    }
}
