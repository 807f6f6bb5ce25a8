//! The `export-lerobot` and `import-lerobot` subcommands (their arguments and what they run),
//! kept here so `main.rs` only names them.

use super::{export_lerobot, import_lerobot, ExportOptions, Mapping, Result};
use clap::Args;
use std::path::{Path, PathBuf};

/// `hire-bench export-lerobot`.
#[derive(Args, Debug, Clone)]
pub struct ExportArgs {
    /// Native demo dir (hire-sim's `manifest.json` + episodes) [default: the demo cache of
    /// --task, `<out>/work/demos/<task>/s<seed>-n<count>`].
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// Task whose cached demos to export (when --demos is not given).
    #[arg(long)]
    pub task: Option<String>,
    /// Where to write the LeRobot dataset (its root: `meta/`, `data/`, `hire/`).
    #[arg(long)]
    pub dest: PathBuf,
    /// `robot_type` in `meta/info.json`.
    #[arg(long, default_value = "hire-sim")]
    pub robot_type: String,
}

/// `hire-bench import-lerobot`.
#[derive(Args, Debug, Clone)]
pub struct ImportArgs {
    /// LeRobot v3.0 dataset root (with `meta/info.json`).
    pub source: PathBuf,
    /// TOML mapping of its features (needed for datasets that hire did not write).
    #[arg(long)]
    pub mapping: Option<PathBuf>,
    /// hire task (its manifold) [default: the mapping's `task`, or the dataset's own].
    #[arg(long)]
    pub task: Option<String>,
    /// Native demo dir to write [default: the demo cache `hire-bench train --task <task>`
    /// reads, `<out>/work/demos/<task>/s<seed>-n<count>`].
    #[arg(long)]
    pub dest: Option<PathBuf>,
}

impl ExportArgs {
    /// Run the export; `cache` gives the demo cache dir of a task.
    pub fn run(&self, cache: &dyn Fn(&str) -> PathBuf) -> anyhow::Result<String> {
        let demos = match (&self.demos, &self.task) {
            (Some(d), _) => d.clone(),
            (None, Some(t)) => cache(t),
            (None, None) => anyhow::bail!(
                "export-lerobot needs --demos <DIR> or --task <TASK> (its cached demos)"
            ),
        };
        let opts = ExportOptions {
            robot_type: self.robot_type.clone(),
            ..ExportOptions::default()
        };
        let s = export_lerobot(&demos, &self.dest, &opts)?;
        Ok(format!(
            "exported {} episodes ({} frames at {} fps, {} wrench samples at 100 Hz, {} executor samples, cameras {}) from {} to {}",
            s.episodes,
            s.frames,
            s.fps,
            s.wrench_samples,
            s.executor_samples,
            s.cameras.join(","),
            demos.display(),
            self.dest.display()
        ))
    }
}

impl ImportArgs {
    /// The mapping: the file, else the hire layout for `--task` or the dataset's own task.
    pub fn mapping(&self) -> Result<Mapping> {
        let mut m = match &self.mapping {
            Some(p) => Mapping::load(p)?,
            None => {
                let task = match &self.task {
                    Some(t) => t.clone(),
                    None => dataset_task(&self.source)?,
                };
                Mapping::for_hire(&task)
            }
        };
        if let Some(t) = &self.task {
            m.task = t.clone();
        }
        Ok(m)
    }

    /// Run the import; `cache` gives the demo cache dir of a task. Writes the cache's
    /// completion marker so `train` uses the imported demos instead of generating its own.
    pub fn run(&self, cache: &dyn Fn(&str) -> PathBuf) -> anyhow::Result<String> {
        let m = self.mapping()?;
        let (dest, is_cache) = match &self.dest {
            Some(d) => (d.clone(), false),
            None => (cache(&m.task), true),
        };
        if is_cache && dest.exists() {
            std::fs::remove_dir_all(&dest)?;
        }
        let manifest = import_lerobot(&self.source, &dest, &m)?;
        if is_cache {
            std::fs::write(dest.join(".done"), b"")?;
        }
        let how = if m.use_hire_extension && has_hire_tables(&self.source) {
            "exact, from the hire/ tables"
        } else {
            "through the mapping"
        };
        Ok(format!(
            "imported {} episodes of {} ({how}) into {}",
            manifest.episodes.len(),
            manifest.task,
            dest.display()
        ))
    }
}

fn has_hire_tables(dir: &Path) -> bool {
    super::lerobot::read_info(dir)
        .map(|i| i["hire"]["format"].as_str() == Some(super::HIRE_EXTENSION))
        .unwrap_or(false)
}

fn dataset_task(dir: &Path) -> Result<String> {
    let info = super::lerobot::read_info(dir)?;
    info["hire"]["manifest"]["task"]
        .as_str()
        .map(str::to_string)
        .ok_or_else(|| super::InteropError::Mapping {
            key: "task".into(),
            feature: None,
            message: format!(
                "{} was not written by hire: pass --mapping <FILE> (see `hire_bench::interop::mapping`) or --task",
                dir.display()
            ),
        })
}

const NO_RERUN: &str = "--record needs the `rerun` feature: rebuild with `cargo build -p hire-bench --release --features rerun`";

/// `demos --record <PATH>`: record the demo dirs (`(task, dir)`) into `out` (`.rrd` file, or a
/// dir of one file per task); IME commands go through the manifolds of `hire`'s config.
pub fn record_demos(
    exp: &crate::config::Experiment,
    dirs: &[(String, PathBuf)],
    out: &Path,
) -> anyhow::Result<String> {
    #[cfg(feature = "rerun")]
    {
        let manifolds = exp.method("hire", None)?.manifolds;
        let files = super::record::record_demos(dirs, out, &manifolds)?;
        let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
        Ok(format!(
            "recorded {} demo sets into {}",
            dirs.len(),
            names.join(", ")
        ))
    }
    #[cfg(not(feature = "rerun"))]
    {
        let _ = (exp, dirs, out);
        anyhow::bail!(NO_RERUN)
    }
}

/// `run --record <FILE>`: roll out every trained cell under `work` once and record them.
pub fn record_cells(
    exp: &crate::config::Experiment,
    profile: &crate::config::Profile,
    work: &Path,
    out: &Path,
) -> anyhow::Result<String> {
    #[cfg(feature = "rerun")]
    {
        let ids = super::record::record_trained_cells(exp, profile, work, out)?;
        Ok(format!(
            "recorded {} rollouts ({}) into {}",
            ids.len(),
            ids.join(", "),
            out.display()
        ))
    }
    #[cfg(not(feature = "rerun"))]
    {
        let _ = (exp, profile, work, out);
        anyhow::bail!(NO_RERUN)
    }
}

/// Fail early (before long work) when `--record` is asked of a build without the feature.
pub fn check_record(record: Option<&Path>) -> anyhow::Result<()> {
    if record.is_some() && cfg!(not(feature = "rerun")) {
        anyhow::bail!(NO_RERUN);
    }
    Ok(())
}
