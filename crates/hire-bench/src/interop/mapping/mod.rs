//! The TOML mapping from a user's LeRobot features to hire's episodes, and the import of
//! datasets that hire did not write.
//!
//! ```toml
//! task = "connector"            # hire task whose manifold the data is for
//! # instruction = "mate the EV connector"   # default: each frame's LeRobot task string
//! reasoner_hz = 5.0             # reasoner samples taken from the frames (nearest frame)
//! executor_hz = 50.0            # executor samples inside contact intervals
//! successful = true             # LeRobot has no stage outcomes: mark every stage as completed
//!
//! [state]                       # where the TCP pose and gripper are in the state vector
//! key = "observation.state"
//! position = 0                  # index of x (then y, z), m, world frame
//! quaternion = 3                # index of the first quaternion value
//! quaternion_order = "xyzw"     # or "wxyz"
//! twist = 7                     # optional: index of vx (vx vy vz wx wy wz, world frame)
//! gripper = 13                  # optional: index of the gripper opening (0 closed .. 1 open)
//!
//! [action]                      # the commanded absolute TCP target, same fields
//! key = "action"
//! position = 0
//! quaternion = 3
//! gripper = 7
//!
//! [wrench]
//! key = "observation.wrench"    # 6 values fx fy fz mx my mz per frame
//! frame = "tcp"                 # "tcp", or "world" (rotated into the TCP frame by the state pose)
//! force_unit = "N"              # "N" or "kN"
//! torque_unit = "N*m"           # "N*m" (also "Nm", "N·m") or "N*mm"
//! # stream = "hire/wrench"      # optional high-rate table dir: episode_index, timestamp (s), <stream_key>
//! # stream_key = "wrench"
//!
//! [cameras]
//! global = "observation.images.global"   # optional
//! wrist = "observation.images.wrist"     # optional
//! encoding = "rgb"              # "rgb": intensity = luma, depth 0; "hire": R = depth / depth_max_m, G = intensity
//! size = 48                     # views are resampled to size x size
//! ```
//!
//! # How an episode is built from frames
//! 1. The wrench stream: the `stream` table at its own rate if given (this is how the ISR gets
//!    its 100 Hz history), else one sample per frame; converted to N, N·m and the TCP frame.
//! 2. Contact intervals: hire's `contact-hysteresis` arbiter (onset ‖F‖ > 2 N for 20 ms,
//!    release < 0.8 N for 150 ms) over the stream; entry pose = the state pose at onset; the
//!    manifold is the task's, with no privileged parameters (the trainers instantiate it from
//!    the entry).
//! 3. Reasoner samples at `reasoner_hz`: the frame nearest each tick; the target chunk is the
//!    recorded actions at `t + k·chunk_dt`, k = 1..chunk_len (the last one repeated at the end).
//! 4. Executor samples at `executor_hz` inside contact: the latest frame's state and wrench;
//!    the expert command is the action pose with the measured contact wrench as `W_ref` (the
//!    force exerted on the environment, world axes) on the axes where it exceeds 1 N / 0.1 N·m.
//!    The wrist view is kept on every 5th sample.
//! 5. Stage outcomes: LeRobot has none, so every stage of the task is marked completed at the
//!    episode end (`successful = false` marks them not completed; trainers then skip them).
//!
//! One file per job: this file holds the mapping's types and its parsing; `validate.rs`
//! checks it against a dataset's features; `foreign.rs` builds episodes from the frames
//! (steps 1–5 above); `convert.rs` holds the per-value conversions (pose, PNG, views).

mod convert;
mod foreign;
mod validate;

pub use foreign::read_foreign;

use super::{InteropError, Result};
use serde::Deserialize;
use std::path::Path;

/// Which feature holds what (see the module docs for the TOML).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mapping {
    /// hire task (`transparent`, `connector`, `latch`): its manifold and stage names.
    pub task: String,
    /// Instruction for every episode (default: the frame's LeRobot task string).
    #[serde(default)]
    pub instruction: Option<String>,
    /// Read the exact `hire/` tables when the dataset was written by hire (default true).
    #[serde(default = "yes")]
    pub use_hire_extension: bool,
    /// Reasoner sample rate (Hz).
    #[serde(default = "five")]
    pub reasoner_hz: f64,
    /// Executor sample rate in contact (Hz).
    #[serde(default = "fifty")]
    pub executor_hz: f64,
    /// LeRobot episodes carry no stage outcomes; a demonstration is taken to have completed
    /// every stage of the task (at its end) unless this is `false`. The trainers use only
    /// episodes that completed every stage.
    #[serde(default = "yes")]
    pub successful: bool,
    /// Actions per target chunk.
    #[serde(default = "ten")]
    pub chunk_len: usize,
    /// Spacing of target chunk actions (s).
    #[serde(default = "tenth")]
    pub chunk_dt: f64,
    /// The robot state vector.
    pub state: PoseKeys,
    /// The action vector.
    pub action: PoseKeys,
    /// The wrench.
    pub wrench: WrenchKeys,
    /// The cameras.
    #[serde(default)]
    pub cameras: CameraKeys,
}

fn yes() -> bool {
    true
}
fn five() -> f64 {
    5.0
}
fn fifty() -> f64 {
    50.0
}
fn ten() -> usize {
    10
}
fn tenth() -> f64 {
    0.1
}
fn n_unit() -> String {
    "N".into()
}
fn nm_unit() -> String {
    "N*m".into()
}
fn tcp() -> String {
    "tcp".into()
}
fn xyzw() -> String {
    "xyzw".into()
}
fn rgb() -> String {
    "rgb".into()
}
fn size48() -> usize {
    48
}
fn depth2() -> f64 {
    2.0
}

/// Where a pose (and gripper, twist) sits inside a vector feature.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseKeys {
    /// The feature key.
    pub key: String,
    /// Index of `x` (then `y`, `z`), m.
    pub position: usize,
    /// Index of the first quaternion value.
    pub quaternion: usize,
    /// `xyzw` or `wxyz`.
    #[serde(default = "xyzw")]
    pub quaternion_order: String,
    /// Index of `vx` (6 values, world frame), if present.
    #[serde(default)]
    pub twist: Option<usize>,
    /// Index of the gripper opening (0 closed … 1 open), if present.
    #[serde(default)]
    pub gripper: Option<usize>,
}

/// The wrench feature.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WrenchKeys {
    /// The per-frame feature key (6 values `fx fy fz mx my mz`).
    pub key: String,
    /// `tcp` or `world`.
    #[serde(default = "tcp")]
    pub frame: String,
    /// `N` or `kN`.
    #[serde(default = "n_unit")]
    pub force_unit: String,
    /// `N*m` or `N*mm`.
    #[serde(default = "nm_unit")]
    pub torque_unit: String,
    /// A high-rate table dir (relative to the dataset root) with `episode_index`,
    /// `timestamp` (s) and `stream_key` (6 values).
    #[serde(default)]
    pub stream: Option<String>,
    /// The wrench column of the stream table.
    #[serde(default)]
    pub stream_key: Option<String>,
}

/// The camera features.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraKeys {
    /// The global (scene) camera.
    #[serde(default)]
    pub global: Option<String>,
    /// The wrist camera.
    #[serde(default)]
    pub wrist: Option<String>,
    /// `rgb` or `hire`.
    #[serde(default = "rgb")]
    pub encoding: String,
    /// Output side length (px).
    #[serde(default = "size48")]
    pub size: usize,
    /// Depth (m) that the red channel's 255 stands for (`hire` encoding).
    #[serde(default = "depth2")]
    pub depth_max_m: f64,
}

impl Default for CameraKeys {
    fn default() -> Self {
        CameraKeys {
            global: None,
            wrist: None,
            encoding: rgb(),
            size: size48(),
            depth_max_m: depth2(),
        }
    }
}

/// A mapping error at `key` (and `feature`, when it names one).
fn bad(key: &str, feature: Option<&str>, message: impl Into<String>) -> InteropError {
    InteropError::Mapping {
        key: key.into(),
        feature: feature.map(str::to_string),
        message: message.into(),
    }
}

impl Mapping {
    /// Parse a mapping from TOML text (`origin` names the file in errors).
    pub fn from_toml(text: &str, origin: &str) -> Result<Mapping> {
        toml::from_str(text).map_err(|e| bad("(file)", None, format!("{origin}: {e}")))
    }

    /// Read a mapping file.
    pub fn load(path: &Path) -> Result<Mapping> {
        let text = std::fs::read_to_string(path).map_err(super::io_err(path))?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The mapping of a dataset written by [`super::export_lerobot`] (the `hire/` tables are
    /// used when present; the rest is what the frames path reads).
    pub fn for_hire(task: &str) -> Mapping {
        let keys = |key: &str, twist, gripper| PoseKeys {
            key: key.into(),
            position: 0,
            quaternion: 3,
            quaternion_order: xyzw(),
            twist,
            gripper: Some(gripper),
        };
        Mapping {
            task: task.into(),
            instruction: None,
            use_hire_extension: true,
            reasoner_hz: 5.0,
            executor_hz: 50.0,
            successful: true,
            chunk_len: 10,
            chunk_dt: 0.1,
            state: keys("observation.state", Some(7), 13),
            action: keys("action", None, 7),
            wrench: WrenchKeys {
                key: "observation.wrench".into(),
                frame: tcp(),
                force_unit: n_unit(),
                torque_unit: nm_unit(),
                stream: Some("hire/wrench".into()),
                stream_key: Some("wrench".into()),
            },
            cameras: CameraKeys {
                global: Some("observation.images.global".into()),
                wrist: Some("observation.images.wrist".into()),
                encoding: "hire".into(),
                size: 48,
                depth_max_m: 2.0,
            },
        }
    }
}
