//! Demonstration datasets on disk: one `episode_NNNNNN.json` (metadata, stages, decision
//! points, samples without images) plus one `episode_NNNNNN.safetensors` (the 100 Hz wrench
//! stream and all images) per episode, and a `manifest.json`.
//!
//! The in-memory format is [`hire_core::dataset::Episode`]; [`read_episode`] returns exactly
//! what [`write_episode`] was given (images `f32`, wrench `f64`, bit-exact).
//!
//! Tensors in an episode file:
//! - `wrench.t_us` `[N]` i64 (µs), `wrench.values` `[N, 6]` f64 (N, N·m, TCP frame);
//! - `reasoner.<view>` `[M, H, W, C]` f32 for the reasoner samples that carry `<view>`, in
//!   sample order (channel 0 depth in m, channel 1 intensity);
//! - `executor.wrist` `[K, H, W, C]` f32 for the executor samples that carry a wrist image.
//!
//! Generation ([`generate`], [`write_dataset`]) runs episodes in parallel with rayon; episode
//! `i` of a dataset with seed `s` uses the sim seed [`episode_seed`]`(s, task, i)`, so the bytes
//! depend only on the configuration, not on scheduling.

use crate::expert::{run_episode, ExpertConfig, RecordConfig};
use crate::{Result, SimConfig, SimError, TaskKind};
use hire_core::dataset::{ContactInterval, Episode, EpisodeMeta, ExecutorSample, ReasonerSample};
use hire_core::{AuthorityArbiter, Frame, HybridController, Image, Instant, Wrench, WrenchSample};
use rayon::prelude::*;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Format tag written to every manifest.
pub const FORMAT: &str = "hire-sim-dataset/1";

/// What to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetConfig {
    /// Episodes per task.
    pub episodes: usize,
    /// Dataset seed.
    pub seed: u64,
    /// Simulator settings.
    pub sim: SimConfig,
    /// Expert settings.
    pub expert: ExpertConfig,
    /// Recording settings.
    pub record: RecordConfig,
    /// Worker threads (`None` = rayon's default).
    pub threads: Option<usize>,
    /// Show a progress bar.
    pub progress: bool,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            episodes: 300,
            seed: 0,
            sim: SimConfig::default(),
            expert: ExpertConfig::default(),
            record: RecordConfig::default(),
            threads: None,
            progress: true,
        }
    }
}

impl DatasetConfig {
    /// The `quick` profile: 20 episodes per task.
    pub fn quick() -> Self {
        DatasetConfig {
            episodes: 20,
            ..Default::default()
        }
    }
    /// The `paper` profile: 300 episodes per task.
    pub fn paper() -> Self {
        DatasetConfig::default()
    }
}

/// One manifest row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManifestEntry {
    /// File stem (`episode_000000`).
    pub file: String,
    /// Sim seed of the episode.
    pub seed: u64,
    /// Stage successes in task order.
    pub stages: Vec<bool>,
    /// Duration (s).
    pub duration_s: f64,
}

/// `manifest.json` of a dataset directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: String,
    /// Task name.
    pub task: String,
    /// Stage names.
    pub stage_names: Vec<String>,
    /// The generating configuration.
    pub config: DatasetConfig,
    /// [`crate::expert::EXPERT_REVISION`] of the experts that recorded it (0: before the
    /// revision was recorded, or not recorded by hire-sim's experts).
    #[serde(default)]
    pub expert_revision: u32,
    /// Episodes in index order.
    pub episodes: Vec<ManifestEntry>,
}

impl Manifest {
    /// Per-stage success counts `(successes, episodes)`, in task order.
    pub fn stage_success(&self) -> Vec<(String, usize, usize)> {
        self.stage_names
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let k = self
                    .episodes
                    .iter()
                    .filter(|e| e.stages.get(i) == Some(&true))
                    .count();
                (n.clone(), k, self.episodes.len())
            })
            .collect()
    }
}

/// The sim seed of episode `index` in a dataset of `task` with seed `seed`.
pub fn episode_seed(seed: u64, task: TaskKind, index: usize) -> u64 {
    let t = match task {
        TaskKind::Transparent => 1u64,
        TaskKind::Connector => 2,
        TaskKind::Latch => 3,
    };
    let mut x = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(t << 56)
        .wrapping_add(index as u64);
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^ (x >> 29)
}

/// Builds a fresh arbiter and controller for one episode (called once per episode, from
/// worker threads).
pub type PartsFactory<'a> =
    dyn Fn() -> (Box<dyn AuthorityArbiter>, Box<dyn HybridController>) + Sync + 'a;

fn pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        b = b.num_threads(n.max(1));
    }
    b.build()
        .map_err(|e| SimError::config("threads", format!("cannot start worker threads: {e}")))
}

fn progress(n: usize, on: bool, task: TaskKind) -> indicatif::ProgressBar {
    if !on {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(n as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{prefix:>12} [{bar:30}] {pos}/{len} episodes ({elapsed}, eta {eta})",
    ) {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_prefix(task.name());
    pb
}

/// Generate `cfg.episodes` expert episodes of `task` in memory (parallel, deterministic).
pub fn generate(
    task: TaskKind,
    cfg: &DatasetConfig,
    parts: &PartsFactory<'_>,
) -> Result<Vec<Episode>> {
    let pb = progress(cfg.episodes, cfg.progress, task);
    let out = pool(cfg.threads)?.install(|| {
        (0..cfg.episodes)
            .into_par_iter()
            .map(|i| {
                let (mut arb, mut ctl) = parts();
                let ep = run_episode(
                    task,
                    episode_seed(cfg.seed, task, i),
                    &cfg.sim,
                    &cfg.expert,
                    &cfg.record,
                    arb.as_mut(),
                    ctl.as_mut(),
                );
                pb.inc(1);
                ep
            })
            .collect::<Result<Vec<_>>>()
    });
    pb.finish_and_clear();
    out
}

/// Generate and write a dataset of `task` into `dir` (created if missing); episodes are
/// written as they finish, so memory stays bounded.
pub fn write_dataset(
    dir: &Path,
    task: TaskKind,
    cfg: &DatasetConfig,
    parts: &PartsFactory<'_>,
) -> Result<Manifest> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let pb = progress(cfg.episodes, cfg.progress, task);
    let entries = pool(cfg.threads)?.install(|| {
        (0..cfg.episodes)
            .into_par_iter()
            .map(|i| {
                let (mut arb, mut ctl) = parts();
                let seed = episode_seed(cfg.seed, task, i);
                let ep = run_episode(
                    task,
                    seed,
                    &cfg.sim,
                    &cfg.expert,
                    &cfg.record,
                    arb.as_mut(),
                    ctl.as_mut(),
                )?;
                let file = episode_stem(i);
                write_episode(&dir.join(&file), &ep)?;
                pb.inc(1);
                Ok(ManifestEntry {
                    file,
                    seed,
                    stages: ep.meta.stages.iter().map(|s| s.success).collect(),
                    duration_s: ep.meta.duration_s,
                })
            })
            .collect::<Result<Vec<_>>>()
    })?;
    pb.finish_and_clear();
    let manifest = Manifest {
        format: FORMAT.into(),
        task: task.name().into(),
        stage_names: task.stage_names().iter().map(|s| s.to_string()).collect(),
        config: cfg.clone(),
        expert_revision: crate::expert::EXPERT_REVISION,
        episodes: entries,
    };
    let path = dir.join("manifest.json");
    let bytes = serde_json::to_vec_pretty(&manifest).map_err(|e| json(&path, e))?;
    std::fs::write(&path, bytes).map_err(|e| io(&path, e))?;
    Ok(manifest)
}

/// Read `manifest.json` and every episode of a dataset directory.
pub fn read_dataset(dir: &Path) -> Result<(Manifest, Vec<Episode>)> {
    let manifest = read_manifest(dir)?;
    let eps = manifest
        .episodes
        .iter()
        .map(|e| read_episode(&dir.join(&e.file)))
        .collect::<Result<Vec<_>>>()?;
    Ok((manifest, eps))
}

/// Read only `manifest.json`.
pub fn read_manifest(dir: &Path) -> Result<Manifest> {
    let path = dir.join("manifest.json");
    let bytes = std::fs::read(&path).map_err(|e| io(&path, e))?;
    let m: Manifest = serde_json::from_slice(&bytes).map_err(|e| json(&path, e))?;
    if m.format != FORMAT {
        return Err(SimError::Corrupt {
            path,
            message: format!("format `{}`, expected `{FORMAT}`", m.format),
        });
    }
    Ok(m)
}

/// The file stem of episode `i`.
pub fn episode_stem(i: usize) -> String {
    format!("episode_{i:06}")
}

#[derive(Serialize, Deserialize)]
struct EpisodeJson {
    meta: EpisodeMeta,
    intervals: Vec<ContactInterval>,
    reasoner: Vec<ReasonerSample>,
    reasoner_views: Vec<Vec<String>>,
    executor: Vec<ExecutorSample>,
    executor_wrist: Vec<bool>,
    wrench_frame: Frame,
    wrench_len: usize,
}

fn io(path: &Path, source: std::io::Error) -> SimError {
    SimError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn json(path: &Path, source: serde_json::Error) -> SimError {
    SimError::Json {
        path: path.to_path_buf(),
        source,
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Write one episode as `<stem>.json` + `<stem>.safetensors` (`stem` without extension).
pub fn write_episode(stem: &Path, ep: &Episode) -> Result<()> {
    let json_path = stem.with_extension("json");
    let st_path = stem.with_extension("safetensors");
    // Images grouped by view name, in sample order.
    let mut images: BTreeMap<String, (Vec<usize>, Vec<f32>)> = BTreeMap::new();
    let mut add_img = |key: String, img: &Image| -> Result<()> {
        let e = images
            .entry(key.clone())
            .or_insert_with(|| (vec![0, img.height, img.width, img.channels], vec![]));
        if e.0[1..] != [img.height, img.width, img.channels] || !img.is_consistent() {
            return Err(SimError::Corrupt {
                path: st_path.clone(),
                message: format!("images of `{key}` differ in shape"),
            });
        }
        e.0[0] += 1;
        e.1.extend_from_slice(&img.data);
        Ok(())
    };
    let mut reasoner = Vec::with_capacity(ep.reasoner.len());
    let mut reasoner_views = Vec::with_capacity(ep.reasoner.len());
    for r in &ep.reasoner {
        let mut names = vec![];
        for v in &r.obs.views {
            add_img(format!("reasoner.{}", v.name), v)?;
            names.push(v.name.clone());
        }
        let mut r2 = r.clone();
        r2.obs.views.clear();
        reasoner.push(r2);
        reasoner_views.push(names);
    }
    let mut executor = Vec::with_capacity(ep.executor.len());
    let mut executor_wrist = Vec::with_capacity(ep.executor.len());
    for e in &ep.executor {
        if let Some(w) = &e.wrist {
            add_img("executor.wrist".into(), w)?;
        }
        executor_wrist.push(e.wrist.is_some());
        let mut e2 = e.clone();
        e2.wrist = None;
        executor.push(e2);
    }
    let t_us: Vec<u8> = ep
        .wrench
        .iter()
        .flat_map(|s| (s.t.as_micros() as i64).to_le_bytes())
        .collect();
    let vals: Vec<u8> = ep
        .wrench
        .iter()
        .flat_map(|s| {
            s.wrench
                .as_vector()
                .iter()
                .flat_map(|x| x.to_le_bytes())
                .collect::<Vec<u8>>()
        })
        .collect();
    let img_bytes: Vec<(String, Vec<usize>, Vec<u8>)> = images
        .into_iter()
        .map(|(k, (shape, data))| (k, shape, f32_bytes(&data)))
        .collect();
    let st_err = |e: safetensors::SafeTensorError| SimError::Safetensors {
        path: st_path.clone(),
        message: e.to_string(),
    };
    let n = ep.wrench.len();
    let mut tensors: Vec<(String, TensorView<'_>)> = vec![
        (
            "wrench.t_us".into(),
            TensorView::new(Dtype::I64, vec![n], &t_us).map_err(st_err)?,
        ),
        (
            "wrench.values".into(),
            TensorView::new(Dtype::F64, vec![n, 6], &vals).map_err(st_err)?,
        ),
    ];
    for (k, shape, data) in &img_bytes {
        tensors.push((
            k.clone(),
            TensorView::new(Dtype::F32, shape.clone(), data).map_err(st_err)?,
        ));
    }
    let bytes = safetensors::serialize(tensors, None).map_err(st_err)?;
    std::fs::write(&st_path, bytes).map_err(|e| io(&st_path, e))?;
    let ej = EpisodeJson {
        meta: ep.meta.clone(),
        intervals: ep.intervals.clone(),
        reasoner,
        reasoner_views,
        executor,
        executor_wrist,
        wrench_frame: ep
            .wrench
            .first()
            .map(|s| s.wrench.frame)
            .unwrap_or(Frame::Tcp),
        wrench_len: n,
    };
    let jb = serde_json::to_vec(&ej).map_err(|e| json(&json_path, e))?;
    std::fs::write(&json_path, jb).map_err(|e| io(&json_path, e))?;
    Ok(())
}

/// Read one episode written by [`write_episode`] (`stem` without extension).
pub fn read_episode(stem: &Path) -> Result<Episode> {
    let json_path = stem.with_extension("json");
    let st_path: PathBuf = stem.with_extension("safetensors");
    let jb = std::fs::read(&json_path).map_err(|e| io(&json_path, e))?;
    let ej: EpisodeJson = serde_json::from_slice(&jb).map_err(|e| json(&json_path, e))?;
    let sb = std::fs::read(&st_path).map_err(|e| io(&st_path, e))?;
    let corrupt = |m: String| SimError::Corrupt {
        path: st_path.clone(),
        message: m,
    };
    let st = SafeTensors::deserialize(&sb).map_err(|e| corrupt(e.to_string()))?;
    let get = |name: &str, dtype: Dtype| -> Result<TensorView<'_>> {
        let t = st
            .tensor(name)
            .map_err(|e| corrupt(format!("{name}: {e}")))?;
        if t.dtype() != dtype {
            return Err(corrupt(format!(
                "{name}: dtype {:?}, expected {dtype:?}",
                t.dtype()
            )));
        }
        Ok(t)
    };
    let t = get("wrench.t_us", Dtype::I64)?;
    let v = get("wrench.values", Dtype::F64)?;
    let n = ej.wrench_len;
    if t.shape() != [n] || v.shape() != [n, 6] {
        return Err(corrupt(format!("wrench tensors do not hold {n} samples")));
    }
    let ts: Vec<i64> = t
        .data()
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
        .collect();
    let vs: Vec<f64> = v
        .data()
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
        .collect();
    let wrench: Vec<WrenchSample> = (0..n)
        .map(|i| WrenchSample {
            t: Instant::from_micros(ts[i].max(0) as u64),
            wrench: Wrench::from_vector(
                ej.wrench_frame,
                nalgebra::Vector6::from_column_slice(&vs[i * 6..i * 6 + 6]),
            ),
        })
        .collect();
    // Image stacks.
    let mut cursors: BTreeMap<String, usize> = BTreeMap::new();
    let mut take = |key: &str, name: &str| -> Result<Image> {
        // The view name comes from the JSON: a missing tensor may be either file's fault.
        if st.tensor(key).is_err() {
            return Err(corrupt(format!(
                "{key}: no such tensor (the view `{name}` is named by {})",
                json_path.display()
            )));
        }
        let t = get(key, Dtype::F32)?;
        let shape = t.shape().to_vec();
        if shape.len() != 4 {
            return Err(corrupt(format!("{key}: rank {} (expected 4)", shape.len())));
        }
        let k = cursors.entry(key.to_string()).or_insert(0);
        if *k >= shape[0] {
            return Err(corrupt(format!("{key}: fewer images than samples")));
        }
        let per = shape[1] * shape[2] * shape[3];
        let bytes = &t.data()[*k * per * 4..(*k + 1) * per * 4];
        *k += 1;
        Ok(Image {
            name: name.to_string(),
            width: shape[2],
            height: shape[1],
            channels: shape[3],
            data: bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap_or([0; 4])))
                .collect(),
        })
    };
    let mut reasoner = ej.reasoner;
    for (r, names) in reasoner.iter_mut().zip(&ej.reasoner_views) {
        for name in names {
            let img = take(&format!("reasoner.{name}"), name)?;
            r.obs.views.push(img);
        }
    }
    let mut executor = ej.executor;
    for (e, has) in executor.iter_mut().zip(&ej.executor_wrist) {
        if *has {
            e.wrist = Some(take("executor.wrist", "wrist")?);
        }
    }
    Ok(Episode {
        meta: ej.meta,
        wrench,
        reasoner,
        executor,
        intervals: ej.intervals,
    })
}
