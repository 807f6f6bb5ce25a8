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

use super::lerobot::manifest_for;
use super::table::{layout, Table};
use super::{InteropError, Result};
use hire_core::config::PartConfig;
use hire_core::dataset::{
    ContactInterval, Episode, EpisodeMeta, ExecutorSample, ReasonerSample, StageOutcome,
};
use hire_core::registry::ArbiterPlugin;
use hire_core::{
    Action, ActionChunk, Authority, ContactEntry, Frame, HybridCommand, Image, Instant,
    Observation, Pose, RobotState, Twist, Wrench, WrenchSample,
};
use hire_sim::dataset::Manifest;
use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::Deserialize;
use serde_json::Value;
use std::collections::BTreeMap;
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

    /// Check the mapping against a dataset's `features` (from `meta/info.json`) before
    /// anything is read; errors name the mapping key and the feature.
    pub fn validate(&self, features: &Value) -> Result<()> {
        if self.task.parse::<hire_sim::TaskKind>().is_err() {
            return Err(bad(
                "task",
                None,
                format!(
                    "unknown task `{}`; tasks: transparent, connector, latch",
                    self.task
                ),
            ));
        }
        for (k, v) in [
            ("reasoner_hz", self.reasoner_hz),
            ("executor_hz", self.executor_hz),
            ("chunk_dt", self.chunk_dt),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(k, None, format!("must be a positive number, got {v}")));
            }
        }
        let numeric = |mk: &str, key: &str| -> Result<usize> {
            let f = &features[key];
            if f.is_null() {
                let known: Vec<&String> = features
                    .as_object()
                    .map(|o| o.keys().collect())
                    .unwrap_or_default();
                return Err(bad(
                    mk,
                    Some(key),
                    format!("the dataset has no feature `{key}`; its features: {known:?}"),
                ));
            }
            let dt = f["dtype"].as_str().unwrap_or("");
            if !dt.starts_with("float") && !dt.starts_with("int") {
                return Err(bad(mk, Some(key), format!("dtype `{dt}` is not numeric")));
            }
            let shape: Vec<u64> = f["shape"]
                .as_array()
                .map(|a| a.iter().filter_map(|x| x.as_u64()).collect())
                .unwrap_or_default();
            if shape.len() != 1 {
                return Err(bad(
                    mk,
                    Some(key),
                    format!("shape {shape:?}: expected a vector"),
                ));
            }
            Ok(shape[0] as usize)
        };
        for (name, p) in [("state", &self.state), ("action", &self.action)] {
            let len = numeric(&format!("{name}.key"), &p.key)?;
            let need = |field: &str, at: Option<usize>, n: usize| -> Result<()> {
                match at {
                    Some(i) if i + n > len => Err(bad(
                        &format!("{name}.{field}"),
                        Some(&p.key),
                        format!("index {i} needs {n} values but the feature has {len}"),
                    )),
                    _ => Ok(()),
                }
            };
            need("position", Some(p.position), 3)?;
            need("quaternion", Some(p.quaternion), 4)?;
            need("twist", p.twist, 6)?;
            need("gripper", p.gripper, 1)?;
            if p.quaternion_order != "xyzw" && p.quaternion_order != "wxyz" {
                return Err(bad(
                    &format!("{name}.quaternion_order"),
                    Some(&p.key),
                    format!(
                        "unknown order `{}`; use `xyzw` or `wxyz`",
                        p.quaternion_order
                    ),
                ));
            }
        }
        let w = &self.wrench;
        let len = numeric("wrench.key", &w.key).map_err(|e| match e {
            InteropError::Mapping {
                key,
                feature,
                message,
            } => InteropError::Mapping {
                key,
                feature,
                message: format!(
                    "{message}. hire needs the F/T wrench: name its feature in `[wrench] key`"
                ),
            },
            e => e,
        })?;
        if len != 6 {
            return Err(bad(
                "wrench.key",
                Some(&w.key),
                format!("{len} values; a wrench has 6 (fx fy fz mx my mz)"),
            ));
        }
        if w.frame != "tcp" && w.frame != "world" {
            return Err(bad(
                "wrench.frame",
                Some(&w.key),
                format!(
                    "unknown frame `{}`; use `tcp` (sensor/TCP frame) or `world` (robot base)",
                    w.frame
                ),
            ));
        }
        force_scale(&w.force_unit).ok_or_else(|| {
            bad(
                "wrench.force_unit",
                Some(&w.key),
                format!("unknown unit `{}`; use `N` or `kN`", w.force_unit),
            )
        })?;
        torque_scale(&w.torque_unit).ok_or_else(|| {
            bad(
                "wrench.torque_unit",
                Some(&w.key),
                format!("unknown unit `{}`; use `N*m` or `N*mm`", w.torque_unit),
            )
        })?;
        if w.stream.is_some() != w.stream_key.is_some() {
            return Err(bad(
                "wrench.stream",
                w.stream.as_deref(),
                "`stream` and `stream_key` go together",
            ));
        }
        let c = &self.cameras;
        if c.encoding != "rgb" && c.encoding != "hire" {
            return Err(bad(
                "cameras.encoding",
                None,
                format!("unknown encoding `{}`; use `rgb` or `hire`", c.encoding),
            ));
        }
        if c.size == 0 {
            return Err(bad("cameras.size", None, "must be at least 1"));
        }
        for (mk, key) in [("cameras.global", &c.global), ("cameras.wrist", &c.wrist)] {
            let Some(key) = key else { continue };
            let f = &features[key.as_str()];
            match f["dtype"].as_str() {
                None => return Err(bad(mk, Some(key), format!("the dataset has no feature `{key}`"))),
                Some("image") => {}
                Some("video") => {
                    return Err(bad(mk, Some(key), "video-only frames: this build has no video decoder; re-encode the camera as an `image` feature (PNG frames in parquet) or leave the camera out of the mapping"))
                }
                Some(d) => return Err(bad(mk, Some(key), format!("dtype `{d}` is not an image"))),
            }
        }
        Ok(())
    }
}

fn force_scale(u: &str) -> Option<f64> {
    match u {
        "N" => Some(1.0),
        "kN" => Some(1e3),
        _ => None,
    }
}

fn torque_scale(u: &str) -> Option<f64> {
    match u {
        "N*m" | "Nm" | "N·m" | "N.m" => Some(1.0),
        "N*mm" | "Nmm" | "N·mm" => Some(1e-3),
        _ => None,
    }
}

fn pose_of(v: &[f64], p: &PoseKeys) -> Pose {
    let t = Vector3::new(v[p.position], v[p.position + 1], v[p.position + 2]);
    let q = &v[p.quaternion..p.quaternion + 4];
    let (x, y, z, w) = if p.quaternion_order == "wxyz" {
        (q[1], q[2], q[3], q[0])
    } else {
        (q[0], q[1], q[2], q[3])
    };
    let uq = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    Pose::from_parts(Translation3::from(t), uq)
}

/// Decode PNG bytes into RGB8 `(width, height, pixels)`.
fn decode_png(bytes: &[u8]) -> std::result::Result<(usize, usize, Vec<u8>), String> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut r = dec.read_info().map_err(|e| e.to_string())?;
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).map_err(|e| e.to_string())?;
    let (w, h) = (info.width as usize, info.height as usize);
    let c = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err("indexed PNG after expansion".into()),
    };
    let mut out = Vec::with_capacity(w * h * 3);
    for px in buf[..w * h * c].chunks_exact(c) {
        match c {
            1 | 2 => out.extend_from_slice(&[px[0]; 3]),
            _ => out.extend_from_slice(&px[..3]),
        }
    }
    Ok((w, h, out))
}

/// RGB8 → a hire view `[depth (m), intensity (0..1)]`, box-resampled to `size × size`.
fn to_view(name: &str, w: usize, h: usize, rgb: &[u8], cam: &CameraKeys) -> Image {
    let s = cam.size;
    let mut img = Image::zeros(name, s, s, 2);
    for y in 0..s {
        for x in 0..s {
            let (x0, x1) = (x * w / s, ((x + 1) * w / s).max(x * w / s + 1).min(w));
            let (y0, y1) = (y * h / s, ((y + 1) * h / s).max(y * h / s + 1).min(h));
            let (mut d, mut i, mut n) = (0.0f64, 0.0f64, 0.0f64);
            for yy in y0..y1 {
                for xx in x0..x1 {
                    let p = &rgb[(yy * w + xx) * 3..(yy * w + xx) * 3 + 3];
                    let (r, g, b) = (
                        p[0] as f64 / 255.0,
                        p[1] as f64 / 255.0,
                        p[2] as f64 / 255.0,
                    );
                    if cam.encoding == "hire" {
                        d += r * cam.depth_max_m;
                        i += g;
                    } else {
                        i += 0.299 * r + 0.587 * g + 0.114 * b;
                    }
                    n += 1.0;
                }
            }
            let k = (y * s + x) * 2;
            img.data[k] = (d / n.max(1.0)) as f32;
            img.data[k + 1] = (i / n.max(1.0)) as f32;
        }
    }
    img
}

/// A high-rate wrench table by episode: `(time (s), 6 values)` rows.
type StreamTable = BTreeMap<i64, Vec<(f64, Vec<f64>)>>;

struct Frames {
    ep: Vec<i64>,
    t: Vec<f64>,
    task: Vec<i64>,
    state: Vec<Vec<f64>>,
    action: Vec<Vec<f64>>,
    wrench: Vec<Vec<f64>>,
    global: Option<Vec<Option<Vec<u8>>>>,
    wrist: Option<Vec<Option<Vec<u8>>>>,
}

/// Import a dataset that hire did not write, through `m` (see the module docs).
pub fn read_foreign(dir: &Path, info: &Value, m: &Mapping) -> Result<(Manifest, Vec<Episode>)> {
    m.validate(&info["features"])?;
    let kind: hire_sim::TaskKind = m
        .task
        .parse()
        .map_err(|_| bad("task", None, format!("unknown task `{}`", m.task)))?;
    let data = Table::read_dir(&dir.join("data"))?;
    let img_col = |key: &Option<String>| -> Result<Option<Vec<Option<Vec<u8>>>>> {
        key.as_ref().map(|k| data.image_bytes(k)).transpose()
    };
    let f = Frames {
        ep: data.i64("episode_index")?,
        t: data
            .f64_rows("timestamp")?
            .into_iter()
            .map(|v| v.first().copied().unwrap_or(0.0))
            .collect(),
        task: if data.has("task_index") {
            data.i64("task_index")?
        } else {
            vec![0; data.rows]
        },
        state: data.f64_rows(&m.state.key)?,
        action: data.f64_rows(&m.action.key)?,
        wrench: data.f64_rows(&m.wrench.key)?,
        global: img_col(&m.cameras.global)?,
        wrist: img_col(&m.cameras.wrist)?,
    };
    let tasks = read_task_names(dir);
    // Frames by episode, in time order.
    let mut by_ep: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
    for (i, e) in f.ep.iter().enumerate() {
        by_ep.entry(*e).or_default().push(i);
    }
    for rows in by_ep.values_mut() {
        rows.sort_by(|a, b| f.t[*a].total_cmp(&f.t[*b]));
    }
    // Optional high-rate wrench table.
    let stream: Option<StreamTable> = match (&m.wrench.stream, &m.wrench.stream_key) {
        (Some(s), Some(k)) => {
            let p = dir.join(s);
            if !p.is_dir() {
                return Err(bad(
                    "wrench.stream",
                    Some(s),
                    format!("no table dir {}", p.display()),
                ));
            }
            let t = Table::read_dir(&p)?;
            if !t.has(k) {
                return Err(bad(
                    "wrench.stream_key",
                    Some(k),
                    format!("the stream table {} has no column `{k}`", p.display()),
                ));
            }
            let eps = t.i64("episode_index")?;
            let ts = t.f64_rows("timestamp")?;
            let vs = t.f64_rows(k)?;
            let mut out: BTreeMap<i64, Vec<(f64, Vec<f64>)>> = BTreeMap::new();
            for ((e, tt), v) in eps.into_iter().zip(ts).zip(vs) {
                out.entry(e)
                    .or_default()
                    .push((tt.first().copied().unwrap_or(0.0), v));
            }
            Some(out)
        }
        _ => None,
    };
    let fs = force_scale(&m.wrench.force_unit).unwrap_or(1.0);
    let ms = torque_scale(&m.wrench.torque_unit).unwrap_or(1.0);
    let arb_part = PartConfig::inline("contact-hysteresis", toml::Table::new());
    let mut episodes = vec![];
    for (ei, rows) in &by_ep {
        let pose_at = |i: usize| pose_of(&f.state[i], &m.state);
        let frame_at = |t: f64| -> usize {
            // The latest frame at or before t (the first one before the episode starts).
            let k = rows.partition_point(|r| f.t[*r] <= t + 1e-9);
            rows[k.saturating_sub(1)]
        };
        let nearest = |t: f64| -> usize {
            *rows
                .iter()
                .min_by(|a, b| (f.t[**a] - t).abs().total_cmp(&(f.t[**b] - t).abs()))
                .unwrap_or(&rows[0])
        };
        let to_tcp = |v: &[f64], at: usize| -> Result<Wrench> {
            if v.len() != 6 {
                return Err(bad(
                    "wrench.key",
                    Some(&m.wrench.key),
                    format!("a row has {} values, expected 6", v.len()),
                ));
            }
            let w = Vector6::new(
                v[0] * fs,
                v[1] * fs,
                v[2] * fs,
                v[3] * ms,
                v[4] * ms,
                v[5] * ms,
            );
            Ok(if m.wrench.frame == "world" {
                // world -> tcp: rotate both parts by the inverse orientation (no lever arm).
                let r = pose_at(at).rotation.inverse();
                let f3 = r * Vector3::new(w[0], w[1], w[2]);
                let m3 = r * Vector3::new(w[3], w[4], w[5]);
                Wrench::new(Frame::Tcp, f3, m3)
            } else {
                Wrench::from_vector(Frame::Tcp, w)
            })
        };
        // 1. The wrench stream.
        let mut wrench = vec![];
        match stream.as_ref().and_then(|s| s.get(ei)) {
            Some(st) => {
                let mut st = st.clone();
                st.sort_by(|a, b| a.0.total_cmp(&b.0));
                for (t, v) in &st {
                    wrench.push(WrenchSample {
                        t: Instant::from_secs_f64(t.max(0.0)),
                        wrench: to_tcp(v, frame_at(*t))?,
                    });
                }
            }
            None => {
                for r in rows {
                    wrench.push(WrenchSample {
                        t: Instant::from_secs_f64(f.t[*r].max(0.0)),
                        wrench: to_tcp(&f.wrench[*r], *r)?,
                    });
                }
            }
        }
        // 2. Contact intervals.
        let mut arb = ArbiterPlugin::build(&arb_part).map_err(|e| layout(dir, e.to_string()))?;
        let mut intervals: Vec<ContactInterval> = vec![];
        let mut open: Option<usize> = None;
        for (k, s) in wrench.iter().enumerate() {
            let a = arb.update(s);
            match (a, open) {
                (Authority::Executor, None) => {
                    open = Some(intervals.len());
                    let lo = s.t.0.saturating_sub(50_000);
                    intervals.push(ContactInterval {
                        start: s.t,
                        end: s.t,
                        entry: ContactEntry {
                            t: s.t,
                            tcp_pose: pose_at(frame_at(s.t.as_secs_f64())),
                            trace: wrench[..=k]
                                .iter()
                                .filter(|x| x.t.0 > lo)
                                .copied()
                                .collect(),
                        },
                        manifold: kind.manifold().into(),
                        manifold_params: BTreeMap::new(),
                    });
                }
                (Authority::Reasoner, Some(j)) => {
                    intervals[j].end = s.t;
                    open = None;
                }
                _ => {}
            }
        }
        let t_end = f.t[*rows.last().unwrap_or(&rows[0])]
            .max(wrench.last().map_or(0.0, |s| s.t.as_secs_f64()));
        if let Some(j) = open {
            intervals[j].end = Instant::from_secs_f64(t_end);
        }
        let in_contact = |t: Instant| intervals.iter().position(|iv| iv.start <= t && t < iv.end);
        let latest_wrench = |t: Instant| -> Wrench {
            let k = wrench.partition_point(|s| s.t <= t);
            wrench
                .get(k.saturating_sub(1))
                .map_or(Wrench::zero(Frame::Tcp), |s| s.wrench)
        };
        let state_of = |i: usize, t: Instant| -> RobotState {
            let s = &f.state[i];
            RobotState {
                t,
                tcp_pose: pose_at(i),
                tcp_twist: m.state.twist.map_or(Twist::zero(Frame::World), |k| {
                    Twist::new(
                        Frame::World,
                        Vector3::new(s[k], s[k + 1], s[k + 2]),
                        Vector3::new(s[k + 3], s[k + 4], s[k + 5]),
                    )
                }),
                wrench_tcp: latest_wrench(t),
                gripper: m.state.gripper.map_or(1.0, |k| s[k]),
            }
        };
        let action_at = |i: usize| -> Action {
            let a = &f.action[i];
            Action {
                tcp_target: pose_of(a, &m.action),
                gripper: m.action.gripper.map_or(1.0, |k| a[k]),
            }
        };
        let view = |col: &Option<Vec<Option<Vec<u8>>>>,
                    key: &Option<String>,
                    name: &str,
                    i: usize|
         -> Result<Option<Image>> {
            let (Some(col), Some(key)) = (col, key) else {
                return Ok(None);
            };
            let Some(bytes) = &col[i] else {
                return Ok(None);
            };
            let (w, h, rgb) = decode_png(bytes).map_err(|e| {
                bad(if name == "global" { "cameras.global" } else { "cameras.wrist" }, Some(key), format!("frame {i}: cannot decode the image as PNG ({e}); only PNG image features are read"))
            })?;
            Ok(Some(to_view(name, w, h, &rgb, &m.cameras)))
        };
        let instruction = m.instruction.clone().unwrap_or_else(|| {
            let ti = f.task[rows[0]];
            tasks.get(ti as usize).cloned().unwrap_or_default()
        });
        // 3. Reasoner samples.
        let mut reasoner = vec![];
        let period = 1.0 / m.reasoner_hz;
        let t0 = f.t[rows[0]];
        let mut k = 0usize;
        while t0 + k as f64 * period <= t_end + 1e-9 {
            let tt = t0 + k as f64 * period;
            k += 1;
            let i = nearest(tt);
            let t = Instant::from_secs_f64(f.t[i].max(0.0));
            if reasoner
                .last()
                .is_some_and(|r: &ReasonerSample| r.obs.t == t)
            {
                continue;
            }
            let st = state_of(i, t);
            let mut views = vec![];
            views.extend(view(&f.global, &m.cameras.global, "global", i)?);
            views.extend(view(&f.wrist, &m.cameras.wrist, "wrist", i)?);
            let actions = (1..=m.chunk_len.max(1))
                .map(|j| action_at(frame_at(f.t[i] + j as f64 * m.chunk_dt)))
                .collect();
            reasoner.push(ReasonerSample {
                obs: Observation {
                    t,
                    views,
                    instruction: instruction.clone(),
                    tcp_pose: st.tcp_pose,
                    tcp_twist: st.tcp_twist,
                    gripper: st.gripper,
                    wrench: st.wrench_tcp,
                },
                target: ActionChunk {
                    t0: t,
                    dt: m.chunk_dt,
                    actions,
                },
                stage: String::new(),
                decision: None,
                in_contact: in_contact(t).is_some(),
            });
        }
        // 4. Executor samples.
        let mut executor = vec![];
        let step = 1.0 / m.executor_hz;
        for (j, iv) in intervals.iter().enumerate() {
            let (a, b) = (iv.start.as_secs_f64(), iv.end.as_secs_f64());
            let mut n = 0usize;
            while a + n as f64 * step < b {
                let t = Instant::from_secs_f64(a + n as f64 * step);
                let i = frame_at(t.as_secs_f64());
                let st = state_of(i, t);
                let act = action_at(i);
                // The exerted wrench (world axes) is minus the sensed one, rotated out of the TCP frame.
                let r = st.tcp_pose.rotation;
                let sensed = st.wrench_tcp.as_vector();
                let fw = r * Vector3::new(-sensed[0], -sensed[1], -sensed[2]);
                let mw = r * Vector3::new(-sensed[3], -sensed[4], -sensed[5]);
                let w = Vector6::new(fw.x, fw.y, fw.z, mw.x, mw.y, mw.z);
                let mut axes = [false; 6];
                for (q, ax) in axes.iter_mut().enumerate() {
                    *ax = w[q].abs() > if q < 3 { 1.0 } else { 0.1 };
                }
                let wrist = if n.is_multiple_of(5) {
                    view(&f.wrist, &m.cameras.wrist, "wrist", i)?
                } else {
                    None
                };
                executor.push(ExecutorSample {
                    state: st,
                    wrist,
                    expert: HybridCommand {
                        pose_target: act.tcp_target,
                        wrench_target: Vector6::from_fn(|q, _| if axes[q] { w[q] } else { 0.0 }),
                        force_axes: axes,
                        frame: nalgebra::Isometry3::identity(),
                        gripper: act.gripper,
                    },
                    interval: j,
                });
                n += 1;
            }
        }
        episodes.push(Episode {
            meta: EpisodeMeta {
                task: m.task.clone(),
                seed: *ei as u64,
                instruction,
                stages: kind
                    .stage_names()
                    .iter()
                    .map(|n| StageOutcome {
                        name: n.to_string(),
                        success: m.successful,
                        t: m.successful.then(|| Instant::from_secs_f64(t_end.max(0.0))),
                    })
                    .collect(),
                metrics: BTreeMap::new(),
                duration_s: t_end - t0,
            },
            wrench,
            reasoner,
            executor,
            intervals,
        });
    }
    if episodes.is_empty() {
        return Err(layout(&dir.join("data"), "no frames"));
    }
    let stages = kind.stage_names().iter().map(|s| s.to_string()).collect();
    let manifest = manifest_for(&m.task, stages, &episodes);
    Ok((manifest, episodes))
}

/// Task strings by `task_index` from `meta/tasks.parquet` (empty if unreadable).
fn read_task_names(dir: &Path) -> Vec<String> {
    let Ok(t) = Table::read(&dir.join("meta/tasks.parquet")) else {
        return vec![];
    };
    let (Ok(idx), Ok(names)) = (
        t.i64("task_index"),
        t.str("task").or_else(|_| t.str("__index_level_0__")),
    ) else {
        return vec![];
    };
    let mut out = vec![String::new(); idx.iter().map(|i| *i as usize + 1).max().unwrap_or(0)];
    for (i, n) in idx.into_iter().zip(names) {
        if let Some(s) = out.get_mut(i as usize) {
            *s = n;
        }
    }
    out
}
