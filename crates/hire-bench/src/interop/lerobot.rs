//! Export of native episodes to the LeRobot v3.0 layout, and import back (exact for datasets
//! written here, through a [`Mapping`] for others). The layout is described in [`super`].

use super::mapping::{self, Mapping};
use super::table::{layout, Columns, Table};
use super::{io_err, InteropError, Result};
use hire_core::dataset::{ContactInterval, Episode, EpisodeMeta, ExecutorSample, ReasonerSample};
use hire_core::{Frame, Image, Instant, Wrench, WrenchSample};
use hire_sim::dataset::{self as simdata, DatasetConfig, Manifest, ManifestEntry};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::collections::{BTreeMap, HashMap};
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

/// How to export.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// `robot_type` in `info.json`.
    pub robot_type: String,
    /// Depth (m) that maps to 255 in the red channel of the PNG views.
    pub depth_max_m: f64,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            robot_type: "hire-sim".into(),
            depth_max_m: 2.0,
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    /// Episodes.
    pub episodes: usize,
    /// LeRobot frames (reasoner samples).
    pub frames: usize,
    /// Frame rate in `info.json`.
    pub fps: u32,
    /// Rows of the 100 Hz wrench table.
    pub wrench_samples: usize,
    /// Rows of the executor table.
    pub executor_samples: usize,
    /// Image features written (`observation.images.<view>`).
    pub cameras: Vec<String>,
}

/// Per-episode data that has no LeRobot column (the `hire/episode` JSON column).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct EpisodeExtra {
    meta: EpisodeMeta,
    intervals: Vec<ContactInterval>,
    wrench_frame: Frame,
    /// The native file stem, so an import writes the same file names.
    file: String,
}

/// Export the native dataset in `native_dir` (hire-sim's `manifest.json` + episodes) to the
/// LeRobot layout in `out` (created; existing files of the layout are replaced).
pub fn export_lerobot(
    native_dir: &Path,
    out: &Path,
    opts: &ExportOptions,
) -> Result<ExportSummary> {
    let (manifest, episodes) = simdata::read_dataset(native_dir)?;
    export_episodes(&manifest, &episodes, out, opts)
}

fn state_row(pose: &hire_core::Pose, twist: &hire_core::Twist, gripper: f64) -> [f64; 14] {
    let t = pose.translation.vector;
    let q = pose.rotation.coords; // [qx, qy, qz, qw]
    let v = twist.as_vector();
    [
        t.x, t.y, t.z, q[0], q[1], q[2], q[3], v[0], v[1], v[2], v[3], v[4], v[5], gripper,
    ]
}

fn pose_row(pose: &hire_core::Pose, gripper: f64) -> [f64; 8] {
    let t = pose.translation.vector;
    let q = pose.rotation.coords;
    [t.x, t.y, t.z, q[0], q[1], q[2], q[3], gripper]
}

/// The RGB8 view of an image: R = depth / `depth_max`, G = B = intensity for 2-channel images;
/// gray for 1 channel; the first three channels (0..1) otherwise.
pub fn image_rgb8(img: &Image, depth_max: f64) -> Vec<u8> {
    let q = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    let n = img.width * img.height;
    let c = img.channels.max(1);
    let mut out = Vec::with_capacity(n * 3);
    for i in 0..n {
        let px = |k: usize| img.data.get(i * c + k).copied().unwrap_or(0.0) as f64;
        let rgb = match c {
            1 => [q(px(0)); 3],
            2 => {
                let g = q(px(1));
                [q(px(0) / depth_max.max(1e-9)), g, g]
            }
            _ => [q(px(0)), q(px(1)), q(px(2))],
        };
        out.extend_from_slice(&rgb);
    }
    out
}

/// Encode RGB8 pixels as PNG.
pub fn png_rgb8(width: usize, height: usize, rgb: &[u8]) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut buf, width as u32, height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let err = |e: png::EncodingError| InteropError::Layout {
            path: "png".into(),
            message: e.to_string(),
        };
        let mut w = enc.write_header().map_err(err)?;
        w.write_image_data(rgb).map_err(err)?;
    }
    Ok(buf)
}

fn f32_le(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn f32_from_le(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Per-dimension running statistics of one feature.
#[derive(Default)]
struct Stats {
    min: Vec<f64>,
    max: Vec<f64>,
    sum: Vec<f64>,
    sq: Vec<f64>,
    count: u64,
}

impl Stats {
    fn add(&mut self, v: &[f64]) {
        if self.min.is_empty() {
            self.min = vec![f64::INFINITY; v.len()];
            self.max = vec![f64::NEG_INFINITY; v.len()];
            self.sum = vec![0.0; v.len()];
            self.sq = vec![0.0; v.len()];
        }
        for (k, x) in v.iter().enumerate().take(self.min.len()) {
            self.min[k] = self.min[k].min(*x);
            self.max[k] = self.max[k].max(*x);
            self.sum[k] += x;
            self.sq[k] += x * x;
        }
        self.count += 1;
    }
    /// `image`: per channel, shaped `[c, 1, 1]` as LeRobot stores image stats.
    fn to_json(&self, image: bool) -> Value {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sq
            .iter()
            .zip(&mean)
            .map(|(q, m)| (q / n - m * m).max(0.0).sqrt())
            .collect();
        let shape = |v: &[f64]| -> Value {
            if image {
                json!(v.iter().map(|x| json!([[x]])).collect::<Vec<_>>())
            } else {
                json!(v)
            }
        };
        json!({
            "min": shape(&self.min),
            "max": shape(&self.max),
            "mean": shape(&mean),
            "std": shape(&std),
            "count": [self.count],
        })
    }
}

/// Export `episodes` (with the native `manifest` they came with) to the LeRobot layout in `out`.
pub fn export_episodes(
    manifest: &Manifest,
    episodes: &[Episode],
    out: &Path,
    opts: &ExportOptions,
) -> Result<ExportSummary> {
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    // Tasks: the distinct instructions, in first-seen order.
    let mut tasks: Vec<String> = vec![];
    for ep in episodes {
        if !tasks.contains(&ep.meta.instruction) {
            tasks.push(ep.meta.instruction.clone());
        }
    }
    // Cameras: every view name, in first-seen order, with its shape.
    let mut cameras: Vec<(String, usize, usize)> = vec![];
    for r in episodes.iter().flat_map(|e| &e.reasoner) {
        for v in &r.obs.views {
            if !cameras.iter().any(|c| c.0 == v.name) {
                cameras.push((v.name.clone(), v.height, v.width));
            }
        }
    }
    // fps: the median spacing of reasoner samples.
    let mut gaps: Vec<u64> = episodes
        .iter()
        .flat_map(|e| {
            e.reasoner
                .windows(2)
                .map(|w| w[1].obs.t.0.saturating_sub(w[0].obs.t.0))
        })
        .filter(|g| *g > 0)
        .collect();
    gaps.sort_unstable();
    let fps = gaps
        .get(gaps.len() / 2)
        .map_or(5, |g| ((1e6 / *g as f64).round() as u32).max(1));

    // Frames.
    let n: usize = episodes.iter().map(|e| e.reasoner.len()).sum();
    let mut state = Vec::with_capacity(n * 14);
    let mut wrench = Vec::with_capacity(n * 6);
    let mut action = Vec::with_capacity(n * 8);
    let mut timestamp = Vec::with_capacity(n);
    let (mut frame_index, mut episode_index, mut task_index) = (vec![], vec![], vec![]);
    let mut images: Vec<Vec<Option<Vec<u8>>>> = vec![Vec::with_capacity(n); cameras.len()];
    let mut st: BTreeMap<String, Stats> = BTreeMap::new();
    let mut img_st: Vec<Stats> = (0..cameras.len()).map(|_| Stats::default()).collect();
    let (mut hf_index, mut hf_ep, mut hf_sample, mut hf_pixels) = (vec![], vec![], vec![], vec![]);
    let mut ep_from = vec![];
    for (ei, ep) in episodes.iter().enumerate() {
        ep_from.push(timestamp.len());
        let ti = tasks
            .iter()
            .position(|t| *t == ep.meta.instruction)
            .unwrap_or(0);
        for (fi, r) in ep.reasoner.iter().enumerate() {
            let o = &r.obs;
            let s = state_row(&o.tcp_pose, &o.tcp_twist, o.gripper);
            let w: Vec<f64> = o.wrench.as_vector().iter().copied().collect();
            let a = match r.target.actions.first() {
                Some(a) => pose_row(&a.tcp_target, a.gripper),
                None => pose_row(&o.tcp_pose, o.gripper),
            };
            st.entry("observation.state".into()).or_default().add(&s);
            st.entry("observation.wrench".into()).or_default().add(&w);
            st.entry("action".into()).or_default().add(&a);
            let idx = timestamp.len();
            let ts = o.t.as_secs_f64() as f32;
            for (k, v) in [
                ("timestamp", ts as f64),
                ("frame_index", fi as f64),
                ("episode_index", ei as f64),
                ("index", idx as f64),
                ("task_index", ti as f64),
            ] {
                st.entry(k.into()).or_default().add(&[v]);
            }
            state.extend(s.iter().map(|x| *x as f32));
            wrench.extend(w.iter().map(|x| *x as f32));
            action.extend(a.iter().map(|x| *x as f32));
            timestamp.push(ts);
            frame_index.push(fi as i64);
            episode_index.push(ei as i64);
            task_index.push(ti as i64);
            for (ci, (name, _, _)) in cameras.iter().enumerate() {
                images[ci].push(match o.view(name) {
                    Some(img) => {
                        let rgb = image_rgb8(img, opts.depth_max_m);
                        for px in rgb.chunks_exact(3) {
                            let v = [
                                px[0] as f64 / 255.0,
                                px[1] as f64 / 255.0,
                                px[2] as f64 / 255.0,
                            ];
                            img_st[ci].add(&v);
                        }
                        Some(png_rgb8(img.width, img.height, &rgb)?)
                    }
                    None => None,
                });
            }
            // Exact copy.
            let mut bare = r.clone();
            let mut px = vec![];
            for v in &mut bare.obs.views {
                px.extend(f32_le(&v.data));
                v.data.clear();
            }
            hf_index.push(idx as i64);
            hf_ep.push(ei as i64);
            hf_sample.push(to_json(&bare)?);
            hf_pixels.push(px);
        }
    }
    let mut cols = Columns::default();
    cols.fixed_f32("observation.state", 14, state);
    cols.fixed_f32("observation.wrench", 6, wrench);
    cols.fixed_f32("action", 8, action);
    for (ci, (name, _, _)) in cameras.iter().enumerate() {
        cols.image(&format!("observation.images.{name}"), &images[ci]);
    }
    cols.f32("timestamp", timestamp.iter().copied());
    cols.i64("frame_index", frame_index.iter().copied());
    cols.i64("episode_index", episode_index.iter().copied());
    cols.i64("index", 0..n as i64);
    cols.i64("task_index", task_index.iter().copied());
    cols.write(&out.join(DATA_FILE), HashMap::new())?;

    // hire/frames
    let mut c = Columns::default();
    c.i64("index", hf_index);
    c.i64("episode_index", hf_ep);
    c.str("sample", &hf_sample);
    c.binary("pixels", &hf_pixels);
    c.write(
        &out.join(FRAMES_DIR).join("chunk-000/file-000.parquet"),
        HashMap::new(),
    )?;

    // hire/wrench: the 100 Hz stream.
    let mut c = Columns::default();
    let mut w_ep = vec![];
    let mut w_t = vec![];
    let mut w_v = vec![];
    for (ei, ep) in episodes.iter().enumerate() {
        for s in &ep.wrench {
            w_ep.push(ei as i64);
            w_t.push(s.t.0 as i64);
            w_v.extend(s.wrench.as_vector().iter().copied());
        }
    }
    let wrench_samples = w_ep.len();
    c.i64("episode_index", w_ep);
    c.f64("timestamp", w_t.iter().map(|t| *t as f64 * 1e-6));
    c.i64("t_us", w_t);
    c.fixed_f64("wrench", 6, w_v);
    c.write(
        &out.join(WRENCH_DIR).join("chunk-000/file-000.parquet"),
        HashMap::new(),
    )?;

    // hire/executor
    let mut c = Columns::default();
    let (mut x_ep, mut x_t, mut x_s, mut x_p) = (vec![], vec![], vec![], vec![]);
    for (ei, ep) in episodes.iter().enumerate() {
        for x in &ep.executor {
            let mut bare = x.clone();
            let px = match &mut bare.wrist {
                Some(w) => {
                    let b = f32_le(&w.data);
                    w.data.clear();
                    b
                }
                None => vec![],
            };
            x_ep.push(ei as i64);
            x_t.push(x.state.t.0 as i64);
            x_s.push(to_json(&bare)?);
            x_p.push(px);
        }
    }
    let executor_samples = x_ep.len();
    c.i64("episode_index", x_ep);
    c.i64("t_us", x_t);
    c.str("sample", &x_s);
    c.binary("pixels", &x_p);
    c.write(
        &out.join(EXECUTOR_DIR).join("chunk-000/file-000.parquet"),
        HashMap::new(),
    )?;

    // meta/episodes
    let mut c = Columns::default();
    let ne = episodes.len();
    let lens: Vec<i64> = episodes.iter().map(|e| e.reasoner.len() as i64).collect();
    let mut extras = vec![];
    for (i, ep) in episodes.iter().enumerate() {
        extras.push(to_json(&EpisodeExtra {
            meta: ep.meta.clone(),
            intervals: ep.intervals.clone(),
            wrench_frame: ep.wrench.first().map_or(Frame::Tcp, |s| s.wrench.frame),
            file: manifest
                .episodes
                .get(i)
                .map_or_else(|| simdata::episode_stem(i), |m| m.file.clone()),
        })?);
    }
    c.i64("episode_index", 0..ne as i64);
    c.str_list(
        "tasks",
        &episodes
            .iter()
            .map(|e| vec![e.meta.instruction.clone()])
            .collect::<Vec<_>>(),
    );
    c.i64("length", lens.iter().copied());
    c.i64("data/chunk_index", vec![0; ne]);
    c.i64("data/file_index", vec![0; ne]);
    c.i64("dataset_from_index", ep_from.iter().map(|x| *x as i64));
    c.i64(
        "dataset_to_index",
        ep_from.iter().zip(&lens).map(|(f, l)| *f as i64 + l),
    );
    c.i64("meta/episodes/chunk_index", vec![0; ne]);
    c.i64("meta/episodes/file_index", vec![0; ne]);
    c.str(EPISODE_COLUMN, &extras);
    c.write(&out.join(EPISODES_FILE), HashMap::new())?;

    // meta/tasks.parquet, with the pandas index `task` LeRobot reads.
    let mut c = Columns::default();
    c.i64("task_index", 0..tasks.len() as i64);
    c.str("task", &tasks);
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "hire", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.0.0"
    });
    c.write(
        &out.join(TASKS_FILE),
        HashMap::from([("pandas".to_string(), pandas.to_string())]),
    )?;

    // meta/stats.json
    let mut stats = serde_json::Map::new();
    for (k, s) in &st {
        stats.insert(k.clone(), s.to_json(false));
    }
    for (ci, (name, _, _)) in cameras.iter().enumerate() {
        stats.insert(
            format!("observation.images.{name}"),
            img_st[ci].to_json(true),
        );
    }
    write_json(&out.join("meta/stats.json"), &Value::Object(stats))?;

    // meta/info.json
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
    for (name, h, w) in &cameras {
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
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": opts.robot_type,
        "total_episodes": ne,
        "total_frames": n,
        "total_tasks": tasks.len(),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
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
    });
    write_json(&out.join("meta/info.json"), &info)?;
    Ok(ExportSummary {
        episodes: ne,
        frames: n,
        fps,
        wrench_samples,
        executor_samples,
        cameras: cameras.into_iter().map(|c| c.0).collect(),
    })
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
        return read_exact(dir, &info);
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

fn group<T>(eps: &[i64], items: Vec<T>, n: usize, path: &Path) -> Result<Vec<Vec<T>>> {
    let mut out: Vec<Vec<T>> = (0..n).map(|_| vec![]).collect();
    for (e, x) in eps.iter().zip(items) {
        let slot = usize::try_from(*e)
            .ok()
            .and_then(|i| out.get_mut(i))
            .ok_or_else(|| layout(path, format!("episode_index {e} out of range (0..{n})")))?;
        slot.push(x);
    }
    Ok(out)
}

fn take_pixels(path: &Path, img: &mut Image, px: &[u8], at: &mut usize) -> Result<()> {
    let len = img.width * img.height * img.channels * 4;
    let bytes = px
        .get(*at..*at + len)
        .ok_or_else(|| layout(path, format!("`pixels` too short for view `{}`", img.name)))?;
    img.data = f32_from_le(bytes);
    *at += len;
    Ok(())
}

fn read_exact(dir: &Path, info: &Value) -> Result<(Manifest, Vec<Episode>)> {
    let info_path = dir.join("meta/info.json");
    let manifest: Manifest =
        serde_json::from_value(info["hire"]["manifest"].clone()).map_err(|e| {
            InteropError::Json {
                path: info_path.clone(),
                message: format!("hire.manifest: {e}"),
            }
        })?;
    let eps_t = Table::read(&dir.join(EPISODES_FILE))?;
    let extras: Vec<EpisodeExtra> = eps_t
        .str(EPISODE_COLUMN)?
        .iter()
        .map(|s| from_json(&eps_t.path, EPISODE_COLUMN, s))
        .collect::<Result<_>>()?;
    let n = extras.len();
    let wt = Table::read_dir(&dir.join(WRENCH_DIR))?;
    let w_ep = wt.i64("episode_index")?;
    let w_t = wt.i64("t_us")?;
    let w_v = wt.f64_rows("wrench")?;
    let samples: Vec<(i64, Vec<f64>)> = w_t.into_iter().zip(w_v).collect();
    let wrench = group(&w_ep, samples, n, &wt.path)?;
    let ft = Table::read_dir(&dir.join(FRAMES_DIR))?;
    let f_ep = ft.i64("episode_index")?;
    let f_rows: Vec<(String, Vec<u8>)> = ft
        .str("sample")?
        .into_iter()
        .zip(ft.binary("pixels")?)
        .collect();
    let frames = group(&f_ep, f_rows, n, &ft.path)?;
    let xt = Table::read_dir(&dir.join(EXECUTOR_DIR))?;
    let x_ep = xt.i64("episode_index")?;
    let x_rows: Vec<(String, Vec<u8>)> = xt
        .str("sample")?
        .into_iter()
        .zip(xt.binary("pixels")?)
        .collect();
    let exec = group(&x_ep, x_rows, n, &xt.path)?;
    let mut episodes = Vec::with_capacity(n);
    for (((ex, ws), fs), xs) in extras.into_iter().zip(wrench).zip(frames).zip(exec) {
        let wrench = ws
            .into_iter()
            .map(|(t, v)| {
                if v.len() != 6 {
                    return Err(layout(
                        &wt.path,
                        format!("a wrench row has {} values, expected 6", v.len()),
                    ));
                }
                Ok(WrenchSample {
                    t: Instant::from_micros(t.max(0) as u64),
                    wrench: Wrench::from_vector(
                        ex.wrench_frame,
                        nalgebra::Vector6::from_column_slice(&v),
                    ),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let mut reasoner = Vec::with_capacity(fs.len());
        for (s, px) in fs {
            let mut r: ReasonerSample = from_json(&ft.path, "sample", &s)?;
            let mut at = 0;
            for v in &mut r.obs.views {
                take_pixels(&ft.path, v, &px, &mut at)?;
            }
            reasoner.push(r);
        }
        let mut executor = Vec::with_capacity(xs.len());
        for (s, px) in xs {
            let mut x: ExecutorSample = from_json(&xt.path, "sample", &s)?;
            if let Some(w) = &mut x.wrist {
                take_pixels(&xt.path, w, &px, &mut 0)?;
            }
            executor.push(x);
        }
        episodes.push(Episode {
            meta: ex.meta,
            wrench,
            reasoner,
            executor,
            intervals: ex.intervals,
        });
    }
    if manifest.episodes.len() != episodes.len() {
        return Err(layout(
            &info_path,
            format!(
                "hire.manifest lists {} episodes, {EPISODES_FILE} has {}",
                manifest.episodes.len(),
                episodes.len()
            ),
        ));
    }
    Ok((manifest, episodes))
}
