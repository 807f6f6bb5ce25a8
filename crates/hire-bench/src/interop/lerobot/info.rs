//! `meta/info.json`: the LeRobot header of an export (codebase version, counts, fps, the
//! features with their names, frames and units) and the `hire` section that describes the
//! extra `hire/` tables and carries the native manifest.

use super::export::{Contents, ExportOptions};
use super::{
    ACTION_NAMES, CODEBASE_VERSION, EPISODES_FILE, EPISODE_COLUMN, EXECUTOR_DIR, FRAMES_DIR,
    HIRE_EXTENSION, STATE_NAMES, WRENCH_DIR, WRENCH_NAMES,
};
use hire_sim::dataset::Manifest;
use serde_json::{json, Value};

/// The `info.json` of an export of `ne` episodes and `n` frames.
pub(super) fn info_json(
    manifest: &Manifest,
    c: &Contents,
    opts: &ExportOptions,
    ne: usize,
    n: usize,
) -> Value {
    let mut features = serde_json::Map::new();
    features.insert(
        "observation.state".into(),
        json!({"dtype": "float32", "shape": [14], "names": STATE_NAMES,
               "info": {"frame": "world", "units": "m, unit quaternion (x y z w, world <- tcp), m/s, rad/s, gripper opening 0..1"}}),
    );
    features.insert(
        "observation.wrench".into(),
        json!({"dtype": "float32", "shape": [6], "names": WRENCH_NAMES,
               "info": {"frame": "tcp", "force_unit": "N", "torque_unit": "N*m",
                        "stream": WRENCH_DIR, "stream_rate_hz": 100,
                        "meaning": "latest sensed external wrench at the TCP at the frame time; the full 100 Hz stream is the table in `stream`"}}),
    );
    features.insert(
        "action".into(),
        json!({"dtype": "float32", "shape": [8], "names": ACTION_NAMES,
               "info": {"frame": "world", "meaning": "the expert's next absolute TCP target (world <- tcp) and gripper opening; the full chunk is in hire/frames"}}),
    );
    for (name, h, w) in &c.cameras {
        features.insert(
            format!("observation.images.{name}"),
            json!({"dtype": "image", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                   "info": {"encoding": format!("PNG RGB8: R = depth / {} m (clamped), G = B = intensity; exact f32 pixels in hire/frames", opts.depth_max_m)}}),
        );
    }
    features.insert(
        "timestamp".into(),
        json!({"dtype": "float32", "shape": [1], "names": null}),
    );
    for k in ["frame_index", "episode_index", "index", "task_index"] {
        features.insert(
            k.into(),
            json!({"dtype": "int64", "shape": [1], "names": null}),
        );
    }
    json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": opts.robot_type,
        "total_episodes": ne,
        "total_frames": n,
        "total_tasks": c.tasks.len(),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": c.fps,
        "splits": {"train": format!("0:{ne}")},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": null,
        "features": features,
        "hire": {
            "format": HIRE_EXTENSION,
            "about": "Tables beyond LeRobot's, for an exact round trip into hire's native episodes.",
            "tables": {
                WRENCH_DIR: {"rate_hz": 100, "frame": "tcp", "columns": {
                    "episode_index": "int64", "t_us": "int64, microseconds since episode start",
                    "timestamp": "float64, s", "wrench": "float64 x6: fx fy fz (N) mx my mz (N*m), TCP frame"}},
                FRAMES_DIR: {"rows": "one per data frame, same order", "columns": {
                    "index": "int64, the frame's `index`", "episode_index": "int64",
                    "sample": "JSON hire_core::dataset::ReasonerSample with image data removed (target action chunk, stage, decision point, in_contact)",
                    "pixels": "binary: the sample's views' f32 pixels, little-endian, views in `sample.obs.views` order, each height x width x channels"}},
                EXECUTOR_DIR: {"rate_hz": 50, "columns": {
                    "episode_index": "int64", "t_us": "int64",
                    "sample": "JSON hire_core::dataset::ExecutorSample with image data removed (robot state, expert hybrid command, contact interval index)",
                    "pixels": "binary: the wrist view's f32 pixels (empty if none)"}},
                EPISODES_FILE: {"columns": {EPISODE_COLUMN: "JSON: stage outcomes, metrics, seed, duration, contact intervals (entry pose and wrench trace, manifold, privileged manifold parameters), wrench frame, native file stem"}}
            },
            "manifest": manifest,
        }
    })
}
