//! Shipped weights: trained checkpoints kept in the repository (`weights/`) so that a new user
//! sees trained policies do the tasks before training anything.
//!
//! # Layout
//! `weights/<variant>/<task>/` holds one cell's checkpoint without its optimizer state (the
//! files `load_policy` reads) and `MANIFEST.toml` ([`Manifest`]): the method, task and seed,
//! the profile and the commit that trained it, the exact command, and the method-config hash
//! ([`crate::provenance::method_hash`]) it was trained under.
//!
//! # Use
//! 1. [`pack`] copies a finished matrix cell (its result and checkpoint) into the layout.
//! 2. [`list`] reads every manifest; [`Shipped::stale`] compares its hash with what the configs
//!    hash to now. Weights whose config has changed since are skipped with that reason, never
//!    an error: the model would not be the one the config describes.
//! 3. [`eval_shipped`] rolls the matching ones out on held-out seeds through the same
//!    evaluator the matrix uses ([`ShippedRunner`]), one result per cell, and writes the report.

use crate::cell::{Cell, CellResult, CellRunner, CellStamp};
use crate::config::{Experiment, Profile};
use crate::matrix::{self, MatrixOptions, MatrixSummary, Plan};
use crate::pipeline::Evaluator;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The manifest's file name in each shipped dir.
pub const MANIFEST: &str = "MANIFEST.toml";
/// The manifest format this build reads and writes.
pub const FORMAT: &str = "hire-weights/1";

/// What made one shipped checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: String,
    /// Method name (`hire`, `vision-only`, ...).
    pub method: String,
    /// Ablation of `hire`, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ablation: Option<String>,
    /// Task.
    pub task: String,
    /// The cell seed it was trained with.
    pub seed: u64,
    /// The profile it was trained under.
    pub profile: String,
    /// That profile's hash ([`crate::provenance::profile_hash`]).
    pub profile_hash: String,
    /// The method-config hash it was trained under.
    pub config_hash: String,
    /// The code that trained it.
    pub commit: String,
    /// The command that packed it.
    pub command: String,
    /// The command that trained it (the training cell's recorded command line); absent for
    /// cells that ran before command lines were recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trained_by: Option<String>,
    /// Wall time of the training cell (demos, training, evaluation) (s).
    pub cell_wall_s: f64,
    /// Shipped files (relative paths) and their sizes (bytes).
    pub files: BTreeMap<String, u64>,
}

impl Manifest {
    /// The matrix cell of these weights.
    pub fn cell(&self) -> Cell {
        Cell::new(
            &self.method,
            self.ablation.as_deref(),
            &self.task,
            self.seed,
        )
    }
}

/// One shipped checkpoint: its dir and manifest.
#[derive(Debug, Clone, PartialEq)]
pub struct Shipped {
    /// The dir `load_policy` reads.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
}

impl Shipped {
    /// Why these weights do not match the configs in `exp` (`None`: they match).
    pub fn stale(&self, exp: &Experiment) -> Option<String> {
        let m = &self.manifest;
        match exp.method(&m.method, m.ablation.as_deref()) {
            Err(e) => Some(format!("its config does not load: {e}")),
            Ok(cfg) => {
                let now = crate::provenance::method_hash(&cfg);
                (now != m.config_hash).then(|| {
                    format!(
                        "trained under a config that hashed to {}, the configs hash to {now} now \
                         (repack them with `hire-bench weights pack` after retraining)",
                        m.config_hash
                    )
                })
            }
        }
    }
}

/// The dir of `cell`'s weights under `root`.
pub fn entry_dir(root: &Path, cell: &Cell) -> PathBuf {
    root.join(cell.variant()).join(&cell.task)
}

/// Whether a checkpoint file is shipped: everything but optimizer state, temporary files and
/// cache markers.
fn shipped_file(name: &str) -> bool {
    !name.contains("optimizer") && !name.starts_with('.')
}

/// Copy the finished cell `cell` of the matrix output dir `results` (its result under
/// `cells/`, its checkpoint under `work/checkpoints/`) into `root` with its manifest; returns
/// the shipped dir. The dir is built beside its final place and renamed over it, so an
/// interrupted pack leaves the previous weights intact.
pub fn pack(results: &Path, cell: &Cell, root: &Path, command: &str) -> Result<PathBuf> {
    let result_path = matrix::cell_path(results, cell);
    let r: CellResult = matrix::read_result(&result_path)?;
    let p = &r.provenance;
    let (Some(config_hash), Some(profile_hash)) = (&p.config_hash, &p.profile_hash) else {
        return Err(Error::Invalid(format!(
            "{} records no config hash (made before hashes were recorded): rerun the cell, \
             then pack it",
            result_path.display()
        )));
    };
    let ckpt = results.join("work").join("checkpoints").join(cell.id());
    if !ckpt.join(".done").exists() {
        return Err(Error::Invalid(format!(
            "{} is not a finished checkpoint (no .done marker): finish the cell first",
            ckpt.display()
        )));
    }
    let dest = entry_dir(root, cell);
    let parent = dest.parent().unwrap_or(root);
    std::fs::create_dir_all(parent).map_err(|e| Error::io("cannot create", parent, e))?;
    let tmp = tempfile::Builder::new()
        .prefix(".tmp-")
        .tempdir_in(parent)
        .map_err(|e| Error::io("cannot create a temporary dir in", parent, e))?;
    let shipped = |rel: &Path| {
        rel.file_name()
            .is_some_and(|n| shipped_file(&n.to_string_lossy()))
    };
    let files: BTreeMap<String, u64> = matrix::copy_tree(&ckpt, tmp.path(), shipped)?
        .into_iter()
        .map(|(f, bytes)| (f.to_string_lossy().replace('\\', "/"), bytes))
        .collect();
    let manifest = Manifest {
        format: FORMAT.into(),
        method: cell.method.clone(),
        ablation: cell.ablation.clone(),
        task: cell.task.clone(),
        seed: cell.seed,
        profile: p.profile.clone(),
        profile_hash: profile_hash.clone(),
        config_hash: config_hash.clone(),
        commit: p.commit.clone(),
        command: command.into(),
        trained_by: p.command.clone(),
        cell_wall_s: r.wall_time_s,
        files,
    };
    let text = toml::to_string(&manifest).map_err(|e| Error::Invalid(e.to_string()))?;
    crate::matrix::write_atomic(&tmp.path().join(MANIFEST), text.as_bytes())?;
    let staged = tmp.keep();
    if dest.exists() {
        std::fs::remove_dir_all(&dest).map_err(|e| Error::io("cannot replace", &dest, e))?;
    }
    std::fs::rename(&staged, &dest).map_err(|e| Error::io("cannot move into place", &dest, e))?;
    Ok(dest)
}

/// Every shipped checkpoint under `root` (`root/<variant>/<task>/MANIFEST.toml`), in path
/// order. A missing `root` holds none; an unreadable manifest is an error naming its file.
pub fn list(root: &Path) -> Result<Vec<Shipped>> {
    let mut out = Vec::new();
    if !root.is_dir() {
        return Ok(out);
    }
    let mut dirs: Vec<PathBuf> = Vec::new();
    for v in std::fs::read_dir(root).map_err(|e| Error::io("cannot list", root, e))? {
        let v = v.map_err(|e| Error::io("cannot list", root, e))?.path();
        if v.is_dir() {
            for t in std::fs::read_dir(&v).map_err(|e| Error::io("cannot list", &v, e))? {
                let t = t.map_err(|e| Error::io("cannot list", &v, e))?.path();
                if t.join(MANIFEST).is_file() {
                    dirs.push(t);
                }
            }
        }
    }
    dirs.sort();
    for dir in dirs {
        let path = dir.join(MANIFEST);
        let text =
            std::fs::read_to_string(&path).map_err(|e| Error::io("cannot read", &path, e))?;
        let manifest: Manifest = toml::from_str(&text).map_err(|e| Error::Config {
            file: path.display().to_string(),
            message: format!("not a weights manifest ({e}); repack the weights"),
        })?;
        if manifest.format != FORMAT {
            return Err(Error::Config {
                file: path.display().to_string(),
                message: format!(
                    "format `{}`; this build reads `{FORMAT}`: repack the weights",
                    manifest.format
                ),
            });
        }
        if entry_dir(root, &manifest.cell()) != dir {
            return Err(Error::Config {
                file: path.display().to_string(),
                message: format!(
                    "describes {} but lies in {}: move it to {}",
                    manifest.cell().id(),
                    dir.display(),
                    entry_dir(root, &manifest.cell()).display()
                ),
            });
        }
        out.push(Shipped { dir, manifest });
    }
    Ok(out)
}

/// Evaluates shipped checkpoints as matrix cells: no demos, no training.
pub struct ShippedRunner {
    /// Method configs.
    pub experiment: Experiment,
    /// Rollout counts (the training fields are unused).
    pub profile: Profile,
    /// The shipped checkpoints by cell id.
    pub shipped: BTreeMap<String, Shipped>,
    /// The evaluator (the matrix's: hire-robot's runtime on the simulator).
    pub evaluator: Box<dyn Evaluator>,
}

impl CellRunner for ShippedRunner {
    fn name(&self) -> &str {
        "shipped-weights"
    }

    fn run(&self, cell: &Cell) -> Result<CellResult> {
        let s = self.shipped.get(&cell.id()).ok_or_else(|| Error::Cell {
            cell: cell.id(),
            message: "no shipped weights match this cell".into(),
        })?;
        let method = self
            .experiment
            .method(&cell.method, cell.ablation.as_deref())?;
        self.evaluator.eval(cell, &method, &self.profile, &s.dir)
    }

    fn stamp(&self, cell: &Cell) -> Result<CellStamp> {
        let s = self.shipped.get(&cell.id());
        let mut seeds = self.evaluator.seeds(cell);
        seeds.insert("train".into(), cell.seed);
        Ok(CellStamp {
            config_hash: s.map(|s| s.manifest.config_hash.clone()),
            profile_hash: Some(crate::provenance::profile_hash(&self.profile)),
            seeds,
        })
    }
}

/// The evaluation profile of shipped weights: `rollouts` held-out rollouts per task, no
/// unseen objects, 40 s episodes.
pub fn eval_profile(rollouts: usize) -> Profile {
    Profile {
        name: "shipped".into(),
        demos_per_task: 0,
        rollouts_per_task: rollouts,
        unseen_objects: 0,
        unseen_rollouts_per_object: 0,
        train_steps: 0,
        max_episode_s: 40.0,
        seeds: vec![],
        order_decision: Default::default(),
        decision_episodes: None,
    }
}

/// What [`eval_shipped`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct ShippedSummary {
    /// Cells evaluated (or already evaluated in `out`).
    pub matrix: Option<MatrixSummary>,
    /// Shipped checkpoints skipped, with the reason.
    pub skipped: Vec<(String, String)>,
}

/// Evaluate every shipped checkpoint under `root` whose config still matches `exp` on
/// held-out seeds with `evaluator` (`rollouts` per cell), writing one result per cell to
/// `<out>/cells/` (resumable like any matrix). Stale checkpoints are skipped with their reason.
pub fn eval_shipped(
    exp: &Experiment,
    root: &Path,
    out: &Path,
    rollouts: usize,
    evaluator: Box<dyn Evaluator>,
    opts: &MatrixOptions,
) -> Result<ShippedSummary> {
    let mut skipped = Vec::new();
    let mut fresh = BTreeMap::new();
    for s in list(root)? {
        match s.stale(exp) {
            Some(why) => skipped.push((s.manifest.cell().id(), why)),
            None => {
                fresh.insert(s.manifest.cell().id(), s);
            }
        }
    }
    if fresh.is_empty() {
        return Ok(ShippedSummary {
            matrix: None,
            skipped,
        });
    }
    let set = |f: &dyn Fn(&Manifest) -> Option<String>| -> Vec<String> {
        fresh
            .values()
            .filter_map(|s| f(&s.manifest))
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect()
    };
    let methods = set(&|m| Some(m.method.clone()));
    let ablations = set(&|m| m.ablation.clone());
    let tasks = set(&|m| Some(m.task.clone()));
    let seeds: Vec<u64> = fresh
        .values()
        .map(|s| s.manifest.seed)
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let profile = eval_profile(rollouts);
    // A cell of the product that has no shipped weights fails with that reason.
    let plan = Plan::new(&profile.name, &methods, &ablations, &tasks, &seeds);
    let runner = ShippedRunner {
        experiment: exp.clone(),
        profile,
        shipped: fresh,
        evaluator,
    };
    let mut opts = opts.clone();
    opts.out = out.to_path_buf();
    let summary = matrix::run_matrix(&plan, &runner, &opts)?;
    Ok(ShippedSummary {
        matrix: Some(summary),
        skipped,
    })
}
