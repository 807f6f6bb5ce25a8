//! Export: native episodes (with their manifest) → the LeRobot v3.0 layout in `out`.
//!
//! # How it works
//! 1. [`Contents::of`]: the distinct instructions (tasks), the camera views with their
//!    shapes, and the frame rate (the median spacing of reasoner samples).
//! 2. [`FrameColumns::of`]: one pass over the reasoner samples (the LeRobot frames) → the
//!    `data/` columns, the exact `hire/frames` rows and the running [`Stats`].
//! 3. One writer per table: `data/`, `hire/frames`, `hire/wrench` (the 100 Hz stream),
//!    `hire/executor`, `meta/episodes`, `meta/tasks.parquet`, `meta/stats.json`, and last
//!    `meta/info.json` ([`super::info::info_json`]).

use super::image::{image_rgb8, png_rgb8};
use super::info::info_json;
use super::stats::Stats;
use super::{
    f32_le, to_json, write_json, EpisodeExtra, DATA_FILE, EPISODES_FILE, EPISODE_COLUMN,
    EXECUTOR_DIR, FRAMES_DIR, TASKS_FILE, WRENCH_DIR,
};
use crate::interop::table::Columns;
use crate::interop::{io_err, Result};
use hire_core::dataset::Episode;
use hire_core::Frame;
use hire_sim::dataset::{self as simdata, Manifest};
use serde_json::{json, Value};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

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

/// What the dataset holds, found before any frame is written.
pub(super) struct Contents {
    /// The distinct instructions, in first-seen order (`task_index` order).
    pub(super) tasks: Vec<String>,
    /// Every view name, in first-seen order, with its (height, width).
    pub(super) cameras: Vec<(String, usize, usize)>,
    /// Frame rate: the median spacing of reasoner samples (5 Hz without any).
    pub(super) fps: u32,
}

impl Contents {
    fn of(episodes: &[Episode]) -> Contents {
        let mut tasks: Vec<String> = vec![];
        for ep in episodes {
            if !tasks.contains(&ep.meta.instruction) {
                tasks.push(ep.meta.instruction.clone());
            }
        }
        let mut cameras: Vec<(String, usize, usize)> = vec![];
        for r in episodes.iter().flat_map(|e| &e.reasoner) {
            for v in &r.obs.views {
                if !cameras.iter().any(|c| c.0 == v.name) {
                    cameras.push((v.name.clone(), v.height, v.width));
                }
            }
        }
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
        Contents {
            tasks,
            cameras,
            fps,
        }
    }
}

/// The columns of one row per reasoner sample: the `data/` table, the `hire/frames` table,
/// and the statistics of both numeric and image features.
#[derive(Default)]
struct FrameColumns {
    state: Vec<f32>,
    wrench: Vec<f32>,
    action: Vec<f32>,
    timestamp: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    task_index: Vec<i64>,
    /// Per camera, per frame: the PNG, if the frame has that view.
    images: Vec<Vec<Option<Vec<u8>>>>,
    /// Statistics per numeric feature.
    stats: BTreeMap<String, Stats>,
    /// Statistics per camera (RGB 0..1).
    image_stats: Vec<Stats>,
    /// `hire/frames`: index, episode, sample JSON without pixels, the pixels.
    hf_index: Vec<i64>,
    hf_ep: Vec<i64>,
    hf_sample: Vec<String>,
    hf_pixels: Vec<Vec<u8>>,
    /// Per episode, the index of its first frame.
    ep_from: Vec<usize>,
}

impl FrameColumns {
    fn of(episodes: &[Episode], c: &Contents, opts: &ExportOptions) -> Result<FrameColumns> {
        let n: usize = episodes.iter().map(|e| e.reasoner.len()).sum();
        let mut f = FrameColumns {
            state: Vec::with_capacity(n * 14),
            wrench: Vec::with_capacity(n * 6),
            action: Vec::with_capacity(n * 8),
            timestamp: Vec::with_capacity(n),
            images: vec![Vec::with_capacity(n); c.cameras.len()],
            image_stats: (0..c.cameras.len()).map(|_| Stats::default()).collect(),
            ..FrameColumns::default()
        };
        for (ei, ep) in episodes.iter().enumerate() {
            f.ep_from.push(f.timestamp.len());
            let ti = c
                .tasks
                .iter()
                .position(|t| *t == ep.meta.instruction)
                .unwrap_or(0);
            for (fi, r) in ep.reasoner.iter().enumerate() {
                f.push(r, ei, fi, ti, c, opts)?;
            }
        }
        Ok(f)
    }

    /// Frame `fi` of episode `ei` (task `ti`).
    fn push(
        &mut self,
        r: &hire_core::dataset::ReasonerSample,
        ei: usize,
        fi: usize,
        ti: usize,
        c: &Contents,
        opts: &ExportOptions,
    ) -> Result<()> {
        let o = &r.obs;
        let s = state_row(&o.tcp_pose, &o.tcp_twist, o.gripper);
        let w: Vec<f64> = o.wrench.as_vector().iter().copied().collect();
        let a = match r.target.actions.first() {
            Some(a) => pose_row(&a.tcp_target, a.gripper),
            None => pose_row(&o.tcp_pose, o.gripper),
        };
        let st = &mut self.stats;
        st.entry("observation.state".into()).or_default().add(&s);
        st.entry("observation.wrench".into()).or_default().add(&w);
        st.entry("action".into()).or_default().add(&a);
        let idx = self.timestamp.len();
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
        self.state.extend(s.iter().map(|x| *x as f32));
        self.wrench.extend(w.iter().map(|x| *x as f32));
        self.action.extend(a.iter().map(|x| *x as f32));
        self.timestamp.push(ts);
        self.frame_index.push(fi as i64);
        self.episode_index.push(ei as i64);
        self.task_index.push(ti as i64);
        for (ci, (name, _, _)) in c.cameras.iter().enumerate() {
            self.images[ci].push(match o.view(name) {
                Some(img) => {
                    let rgb = image_rgb8(img, opts.depth_max_m);
                    for px in rgb.chunks_exact(3) {
                        let v = [
                            px[0] as f64 / 255.0,
                            px[1] as f64 / 255.0,
                            px[2] as f64 / 255.0,
                        ];
                        self.image_stats[ci].add(&v);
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
        self.hf_index.push(idx as i64);
        self.hf_ep.push(ei as i64);
        self.hf_sample.push(to_json(&bare)?);
        self.hf_pixels.push(px);
        Ok(())
    }
}

/// Write a `hire/` table as `<out>/<dir>/chunk-000/file-000.parquet`.
fn write_hire_table(out: &Path, dir: &str, c: Columns) -> Result<()> {
    c.write(
        &out.join(dir).join("chunk-000/file-000.parquet"),
        HashMap::new(),
    )
}

/// `data/`: the LeRobot frames.
fn write_data(out: &Path, f: &mut FrameColumns, c: &Contents) -> Result<()> {
    let n = f.timestamp.len();
    let mut cols = Columns::default();
    cols.fixed_f32("observation.state", 14, std::mem::take(&mut f.state));
    cols.fixed_f32("observation.wrench", 6, std::mem::take(&mut f.wrench));
    cols.fixed_f32("action", 8, std::mem::take(&mut f.action));
    for (ci, (name, _, _)) in c.cameras.iter().enumerate() {
        cols.image(&format!("observation.images.{name}"), &f.images[ci]);
    }
    cols.f32("timestamp", f.timestamp.iter().copied());
    cols.i64("frame_index", f.frame_index.iter().copied());
    cols.i64("episode_index", f.episode_index.iter().copied());
    cols.i64("index", 0..n as i64);
    cols.i64("task_index", f.task_index.iter().copied());
    cols.write(&out.join(DATA_FILE), HashMap::new())
}

/// `hire/frames`: each frame's exact sample and pixels.
fn write_frames(out: &Path, f: &FrameColumns) -> Result<()> {
    let mut c = Columns::default();
    c.i64("index", f.hf_index.iter().copied());
    c.i64("episode_index", f.hf_ep.iter().copied());
    c.str("sample", &f.hf_sample);
    c.binary("pixels", &f.hf_pixels);
    write_hire_table(out, FRAMES_DIR, c)
}

/// `hire/wrench`: the 100 Hz stream; returns its rows.
fn write_wrench(out: &Path, episodes: &[Episode]) -> Result<usize> {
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
    let rows = w_ep.len();
    c.i64("episode_index", w_ep);
    c.f64("timestamp", w_t.iter().map(|t| *t as f64 * 1e-6));
    c.i64("t_us", w_t);
    c.fixed_f64("wrench", 6, w_v);
    write_hire_table(out, WRENCH_DIR, c)?;
    Ok(rows)
}

/// `hire/executor`: the executor samples, wrist pixels apart; returns its rows.
fn write_executor(out: &Path, episodes: &[Episode]) -> Result<usize> {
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
    let rows = x_ep.len();
    c.i64("episode_index", x_ep);
    c.i64("t_us", x_t);
    c.str("sample", &x_s);
    c.binary("pixels", &x_p);
    write_hire_table(out, EXECUTOR_DIR, c)?;
    Ok(rows)
}

/// `meta/episodes`: LeRobot's episode index, with what has no LeRobot column in
/// [`EPISODE_COLUMN`].
fn write_episodes(
    out: &Path,
    manifest: &Manifest,
    episodes: &[Episode],
    ep_from: &[usize],
) -> Result<()> {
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
    c.write(&out.join(EPISODES_FILE), HashMap::new())
}

/// `meta/tasks.parquet`, with the pandas index `task` LeRobot reads.
fn write_tasks(out: &Path, tasks: &[String]) -> Result<()> {
    let mut c = Columns::default();
    c.i64("task_index", 0..tasks.len() as i64);
    c.str("task", tasks);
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
    )
}

/// `meta/stats.json`.
fn write_stats(out: &Path, f: &FrameColumns, c: &Contents) -> Result<()> {
    let mut stats = serde_json::Map::new();
    for (k, s) in &f.stats {
        stats.insert(k.clone(), s.to_json(false));
    }
    for (ci, (name, _, _)) in c.cameras.iter().enumerate() {
        stats.insert(
            format!("observation.images.{name}"),
            f.image_stats[ci].to_json(true),
        );
    }
    write_json(&out.join("meta/stats.json"), &Value::Object(stats))
}

/// Export `episodes` (with the native `manifest` they came with) to the LeRobot layout in `out`.
pub fn export_episodes(
    manifest: &Manifest,
    episodes: &[Episode],
    out: &Path,
    opts: &ExportOptions,
) -> Result<ExportSummary> {
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    let contents = Contents::of(episodes);
    let mut frames = FrameColumns::of(episodes, &contents, opts)?;
    write_data(out, &mut frames, &contents)?;
    write_frames(out, &frames)?;
    let wrench_samples = write_wrench(out, episodes)?;
    let executor_samples = write_executor(out, episodes)?;
    write_episodes(out, manifest, episodes, &frames.ep_from)?;
    write_tasks(out, &contents.tasks)?;
    write_stats(out, &frames, &contents)?;
    let n = frames.timestamp.len();
    let info = info_json(manifest, &contents, opts, episodes.len(), n);
    write_json(&out.join("meta/info.json"), &info)?;
    Ok(ExportSummary {
        episodes: episodes.len(),
        frames: n,
        fps: contents.fps,
        wrench_samples,
        executor_samples,
        cameras: contents.cameras.into_iter().map(|c| c.0).collect(),
    })
}
