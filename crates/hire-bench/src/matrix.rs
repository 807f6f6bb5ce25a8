//! The experiment matrix: methods × tasks × ablations × seeds as [`Cell`]s, run in parallel,
//! each result written atomically, resumable, splittable across machines, and mergeable.
//!
//! # How it works
//! 1. [`Plan::new`] lists the cells in a fixed order: for each method (then each ablation of
//!    `hire`), each task, each seed.
//! 2. A [`ShardSpec`] `i/n` keeps the cells whose position `p` in that order has `p % n == i`
//!    (round robin, so every shard gets a mix of methods); `--shard`, Slurm's
//!    `SLURM_ARRAY_TASK_ID`/`SLURM_ARRAY_TASK_COUNT` or Kubernetes' `JOB_COMPLETION_INDEX`
//!    (with a count) choose it.
//! 3. [`run_matrix`] skips cells whose `<out>/cells/<id>.json` already holds a result of the
//!    same cell and profile, runs the rest on a rayon pool of `jobs` threads, and writes each
//!    result to a temporary file in the same directory that is then renamed over the final
//!    name, so an interrupted run leaves only complete results behind.
//! 4. [`merge`] copies the cells of several output dirs into one, refusing two different
//!    results for the same cell.

use crate::cell::{Cell, CellResult, CellRunner, Provenance};
use crate::{Error, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// Sub-directory of an output dir holding one JSON file per finished cell.
pub const CELLS_DIR: &str = "cells";
/// Sub-directory holding the error of each failed cell (removed when the cell succeeds).
pub const FAILED_DIR: &str = "failed";
/// The plan of the matrix that wrote an output dir.
pub const PLAN_FILE: &str = "plan.json";

/// Which cells a matrix runs.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// Profile name; every result in an output dir must share it.
    pub profile: String,
    /// Methods, each run without ablation.
    pub methods: Vec<String>,
    /// Ablations of `hire`.
    pub ablations: Vec<String>,
    /// Tasks.
    pub tasks: Vec<String>,
    /// Seeds.
    pub seeds: Vec<u64>,
}

impl Plan {
    /// A plan; duplicates are dropped, order is kept.
    pub fn new(
        profile: &str,
        methods: &[String],
        ablations: &[String],
        tasks: &[String],
        seeds: &[u64],
    ) -> Plan {
        fn dedup<T: PartialEq + Clone>(v: &[T]) -> Vec<T> {
            let mut out: Vec<T> = Vec::new();
            for x in v {
                if !out.contains(x) {
                    out.push(x.clone());
                }
            }
            out
        }
        Plan {
            profile: profile.into(),
            methods: dedup(methods),
            ablations: dedup(ablations),
            tasks: dedup(tasks),
            seeds: dedup(seeds),
        }
    }

    /// All cells, in the plan's fixed order.
    pub fn cells(&self) -> Vec<Cell> {
        let mut variants: Vec<(String, Option<String>)> =
            self.methods.iter().map(|m| (m.clone(), None)).collect();
        variants.extend(
            self.ablations
                .iter()
                .map(|a| ("hire".to_string(), Some(a.clone()))),
        );
        let mut out = Vec::new();
        for (m, a) in &variants {
            for t in &self.tasks {
                for s in &self.seeds {
                    out.push(Cell::new(m, a.as_deref(), t, *s));
                }
            }
        }
        out
    }

    /// The cells of one shard (all cells when `shard` is `None`).
    pub fn shard_cells(&self, shard: Option<ShardSpec>) -> Vec<Cell> {
        self.cells()
            .into_iter()
            .enumerate()
            .filter(|(p, _)| shard.is_none_or(|s| s.contains(*p)))
            .map(|(_, c)| c)
            .collect()
    }
}

/// Shard `index` of `count` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardSpec {
    /// This shard, `0..count`.
    pub index: usize,
    /// Number of shards, ≥ 1.
    pub count: usize,
}

impl std::fmt::Display for ShardSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl ShardSpec {
    /// A checked shard.
    pub fn new(index: usize, count: usize) -> Result<Self> {
        if count == 0 || index >= count {
            return Err(Error::Shard {
                spec: format!("{index}/{count}"),
                message: "need 0 ≤ i < n and n ≥ 1".into(),
            });
        }
        Ok(ShardSpec { index, count })
    }

    /// Parse `i/n`.
    pub fn parse(spec: &str) -> Result<Self> {
        let bad = |m: &str| Error::Shard {
            spec: spec.into(),
            message: m.into(),
        };
        let (i, n) = spec
            .split_once('/')
            .ok_or_else(|| bad("expected `i/n`, e.g. `0/4`"))?;
        let i: usize = i.trim().parse().map_err(|_| bad("i is not a number"))?;
        let n: usize = n.trim().parse().map_err(|_| bad("n is not a number"))?;
        ShardSpec::new(i, n).map_err(|_| bad("need 0 ≤ i < n and n ≥ 1"))
    }

    /// Whether the cell at `position` of the plan belongs to this shard.
    pub fn contains(&self, position: usize) -> bool {
        position % self.count == self.index
    }

    /// The shard given by a job scheduler's environment, read through `var`:
    /// Slurm job arrays (`SLURM_ARRAY_TASK_ID` minus `SLURM_ARRAY_TASK_MIN` if set, of
    /// `SLURM_ARRAY_TASK_COUNT`), or a Kubernetes Indexed Job (`JOB_COMPLETION_INDEX`, of
    /// `count`, or `HIRE_SHARD_COUNT` when `count` is `None`). `None` when neither is set.
    pub fn from_env_with(
        var: impl Fn(&str) -> Option<String>,
        count: Option<usize>,
    ) -> Result<Option<Self>> {
        let num = |name: &str| -> Result<Option<usize>> {
            match var(name) {
                None => Ok(None),
                Some(v) if v.trim().is_empty() => Ok(None),
                Some(v) => v.trim().parse().map(Some).map_err(|_| Error::Shard {
                    spec: format!("{name}={v}"),
                    message: "not a non-negative integer".into(),
                }),
            }
        };
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let n = match count {
                Some(n) => n,
                None => num("SLURM_ARRAY_TASK_COUNT")?.ok_or_else(|| Error::Shard {
                    spec: format!("SLURM_ARRAY_TASK_ID={id}"),
                    message: "SLURM_ARRAY_TASK_COUNT is not set: pass --shard-count".into(),
                })?,
            };
            let index = id.checked_sub(min).ok_or_else(|| Error::Shard {
                spec: format!("SLURM_ARRAY_TASK_ID={id}"),
                message: format!("below SLURM_ARRAY_TASK_MIN={min}"),
            })?;
            return ShardSpec::new(index, n)
                .map(Some)
                .map_err(|_| Error::Shard {
                    spec: format!("SLURM_ARRAY_TASK_ID={id} (min {min}) of {n}"),
                    message: "index out of range: use a contiguous array `--array=0-(n-1)`".into(),
                });
        }
        if let Some(index) = num("JOB_COMPLETION_INDEX")? {
            let n = match count {
                Some(n) => n,
                None => num("HIRE_SHARD_COUNT")?.ok_or_else(|| Error::Shard {
                    spec: format!("JOB_COMPLETION_INDEX={index}"),
                    message: "the shard count is unknown: pass --shard-count (the Job's \
                              `completions`) or set HIRE_SHARD_COUNT"
                        .into(),
                })?,
            };
            return ShardSpec::new(index, n).map(Some);
        }
        Ok(None)
    }

    /// [`ShardSpec::from_env_with`] on the process environment.
    pub fn from_env(count: Option<usize>) -> Result<Option<Self>> {
        Self::from_env_with(|k| std::env::var(k).ok(), count)
    }
}

/// How to run a matrix.
#[derive(Debug, Clone)]
pub struct MatrixOptions {
    /// Output dir (cells go to `<out>/cells/`).
    pub out: PathBuf,
    /// Worker threads; 0 = one per core.
    pub jobs: usize,
    /// Run only this shard.
    pub shard: Option<ShardSpec>,
    /// Draw a progress bar on stderr (hidden anyway when stderr is not a terminal).
    pub progress: bool,
    /// Provenance recorded in each result (runner name is taken from the runner).
    pub commit: String,
    /// Host name recorded in each result.
    pub host: String,
    /// Cores recorded in each result.
    pub cores: usize,
}

impl MatrixOptions {
    /// Options for `out` with this machine's provenance, all cores, no shard, no progress bar.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        MatrixOptions {
            out: out.into(),
            jobs: 0,
            shard: None,
            progress: false,
            commit: crate::provenance::code_commit(Path::new(".")),
            host: crate::provenance::hostname(),
            cores: crate::provenance::cores(),
        }
    }
}

/// What a matrix run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MatrixSummary {
    /// Cells in the whole plan.
    pub planned: usize,
    /// Cells in this shard.
    pub in_shard: usize,
    /// Cells already finished before this run.
    pub skipped: usize,
    /// Cells run and written by this run.
    pub ran: usize,
    /// Cells that failed: (cell id, error).
    pub failed: Vec<(String, String)>,
    /// Wall time of this run (s).
    pub wall_s: f64,
}

impl std::fmt::Display for MatrixSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of {} cells in this shard: {} ran, {} already done, {} failed, in {:.1} s",
            self.in_shard,
            self.planned,
            self.ran,
            self.skipped,
            self.failed.len(),
            self.wall_s
        )
    }
}

/// Write `bytes` to `path` atomically: a temporary file in the same directory, flushed and
/// synced, then renamed over `path`. Readers never see a partial file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
    let mut tmp = tempfile::Builder::new()
        .prefix(".tmp-")
        .tempfile_in(dir)
        .map_err(|e| Error::io("cannot create a temporary file in", dir, e))?;
    tmp.write_all(bytes)
        .and_then(|_| tmp.as_file().sync_all())
        .map_err(|e| Error::io("cannot write", tmp.path().to_path_buf(), e))?;
    tmp.persist(path)
        .map_err(|e| Error::io("cannot rename a temporary file to", path, e.error))?;
    Ok(())
}

/// Path of a cell's result in an output dir.
pub fn cell_path(out: &Path, cell: &Cell) -> PathBuf {
    out.join(CELLS_DIR).join(format!("{}.json", cell.id()))
}

/// Read one result file.
pub fn read_result(path: &Path) -> Result<CellResult> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("cannot read", path, e))?;
    serde_json::from_str(&text).map_err(|source| Error::Json {
        path: path.into(),
        what: "cell result",
        source,
    })
}

fn result_files(out: &Path) -> Result<Vec<PathBuf>> {
    let dir = out.join(CELLS_DIR);
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| Error::io("cannot list", &dir, e))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.extension().is_some_and(|e| e == "json")
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    files.sort();
    Ok(files)
}

/// Every result under `<out>/cells/`, sorted by cell id. A file whose name is not its cell's
/// id is an error (it would be skipped or duplicated by reruns).
pub fn load_results(out: &Path) -> Result<Vec<CellResult>> {
    let mut v = Vec::new();
    for p in result_files(out)? {
        let r = read_result(&p)?;
        let expect = format!("{}.json", r.cell.id());
        if p.file_name().is_none_or(|n| n.to_string_lossy() != expect) {
            return Err(Error::Conflict {
                message: format!(
                    "{} holds the result of cell {}; it should be named {expect}",
                    p.display(),
                    r.cell.id()
                ),
            });
        }
        v.push(r);
    }
    v.sort_by_key(|r| r.cell.id());
    Ok(v)
}

/// Read the plan an output dir was written with, if it has one.
pub fn read_plan(out: &Path) -> Result<Option<Plan>> {
    let p = out.join(PLAN_FILE);
    if !p.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io("cannot read", &p, e))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|source| Error::Json {
            path: p,
            what: "matrix plan",
            source,
        })
}

fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let bytes = serde_json::to_vec_pretty(v).map_err(|source| Error::Json {
        path: path.into(),
        what: "JSON value",
        source,
    })?;
    write_atomic(path, &bytes)
}

/// Record the plan in `out`, refusing to mix experiments: an existing plan must have the same
/// profile. (A different selection of cells under the same profile is allowed: the plan is
/// then widened to the union.)
fn record_plan(out: &Path, plan: &Plan) -> Result<()> {
    let merged = match read_plan(out)? {
        None => plan.clone(),
        Some(old) if old.profile != plan.profile => {
            return Err(Error::Conflict {
                message: format!(
                    "{} holds results of profile `{}`, not `{}`: use another --out",
                    out.display(),
                    old.profile,
                    plan.profile
                ),
            })
        }
        Some(old) => union_plan(&old, plan),
    };
    write_json(&out.join(PLAN_FILE), &merged)
}

fn union_plan(a: &Plan, b: &Plan) -> Plan {
    let cat = |x: &[String], y: &[String]| -> Vec<String> { x.iter().chain(y).cloned().collect() };
    let seeds: Vec<u64> = a.seeds.iter().chain(&b.seeds).copied().collect();
    Plan::new(
        &a.profile,
        &cat(&a.methods, &b.methods),
        &cat(&a.ablations, &b.ablations),
        &cat(&a.tasks, &b.tasks),
        &seeds,
    )
}

/// Whether `out` already holds a finished result for `cell` under `profile`.
fn finished(out: &Path, cell: &Cell, profile: &str) -> Result<bool> {
    let path = cell_path(out, cell);
    if !path.exists() {
        return Ok(false);
    }
    match read_result(&path) {
        Ok(r) if r.cell == *cell && r.provenance.profile == profile => Ok(true),
        Ok(r) if r.cell == *cell => Err(Error::Conflict {
            message: format!(
                "{} was produced with profile `{}`, not `{profile}`: use another --out",
                path.display(),
                r.provenance.profile
            ),
        }),
        // A foreign or unreadable file cannot be a result of this cell: run it again.
        _ => Ok(false),
    }
}

/// Run the cells of `plan` in `opts.shard` that `opts.out` does not hold yet, `opts.jobs` at a
/// time. A failing cell is recorded under `<out>/failed/<id>.txt` and reported in the summary;
/// the others go on. Errors only for problems with the output dir itself.
pub fn run_matrix(
    plan: &Plan,
    runner: &dyn CellRunner,
    opts: &MatrixOptions,
) -> Result<MatrixSummary> {
    let t0 = Instant::now();
    let out = &opts.out;
    std::fs::create_dir_all(out.join(CELLS_DIR))
        .map_err(|e| Error::io("cannot create", out.join(CELLS_DIR), e))?;
    record_plan(out, plan)?;
    let planned = plan.cells().len();
    let cells = plan.shard_cells(opts.shard);
    let mut todo = Vec::new();
    for c in &cells {
        if !finished(out, c, &plan.profile)? {
            todo.push(c.clone());
        }
    }
    let skipped = cells.len() - todo.len();
    let jobs = if opts.jobs == 0 {
        crate::provenance::cores()
    } else {
        opts.jobs
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .thread_name(|i| format!("hire-cell-{i}"))
        .build()
        .map_err(|e| Error::Invalid(format!("cannot start {jobs} worker threads: {e}")))?;
    let pb = if opts.progress {
        let pb = ProgressBar::new(todo.len() as u64);
        if let Ok(style) = ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} cells (eta {eta}) {msg}",
        ) {
            pb.set_style(style);
        }
        pb
    } else {
        ProgressBar::hidden()
    };
    let failed = Mutex::new(Vec::new());
    let ran = std::sync::atomic::AtomicUsize::new(0);
    let io_error: Mutex<Option<Error>> = Mutex::new(None);
    pool.install(|| {
        todo.par_iter().for_each(|cell| {
            let id = cell.id();
            let start = Instant::now();
            let outcome = runner.run(cell).and_then(|mut r| {
                if r.cell != *cell {
                    return Err(Error::Cell {
                        cell: id.clone(),
                        message: format!("the runner returned a result for cell {}", r.cell.id()),
                    });
                }
                r.sanitize();
                r.wall_time_s = start.elapsed().as_secs_f64();
                r.provenance = Provenance {
                    runner: runner.name().to_string(),
                    profile: plan.profile.clone(),
                    commit: opts.commit.clone(),
                    host: opts.host.clone(),
                    cores: opts.cores,
                };
                Ok(r)
            });
            let failed_path = out.join(FAILED_DIR).join(format!("{id}.txt"));
            match outcome {
                Ok(r) => match write_json(&cell_path(out, cell), &r) {
                    Ok(()) => {
                        ran.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let _ = std::fs::remove_file(&failed_path);
                    }
                    Err(e) => {
                        let mut slot = io_error.lock().unwrap_or_else(|p| p.into_inner());
                        slot.get_or_insert(e);
                    }
                },
                Err(e) => {
                    let msg = e.to_string();
                    let _ = write_atomic(&failed_path, msg.as_bytes());
                    pb.println(format!("cell {id} failed: {msg}"));
                    failed
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .push((id.clone(), msg));
                }
            }
            pb.set_message(id);
            pb.inc(1);
        });
    });
    pb.finish_and_clear();
    if let Some(e) = io_error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    let mut failed = failed.into_inner().unwrap_or_else(|p| p.into_inner());
    failed.sort();
    Ok(MatrixSummary {
        planned,
        in_shard: cells.len(),
        skipped,
        ran: ran.into_inner(),
        failed,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// What [`merge`] did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MergeSummary {
    /// Input dirs read.
    pub inputs: usize,
    /// Results copied into the output.
    pub copied: usize,
    /// Results already present with the same outcome (not copied again).
    pub identical: usize,
}

impl std::fmt::Display for MergeSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "merged {} dirs: {} cells copied, {} already present",
            self.inputs, self.copied, self.identical
        )
    }
}

/// Join the `<input>/cells/` of several output dirs (shards) into `out`. Two results for one
/// cell must have the same outcome (wall time and machine may differ), and all inputs must
/// share one profile; plans are joined into one.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<MergeSummary> {
    if inputs.is_empty() {
        return Err(Error::Invalid("merge needs at least one input dir".into()));
    }
    std::fs::create_dir_all(out.join(CELLS_DIR))
        .map_err(|e| Error::io("cannot create", out.join(CELLS_DIR), e))?;
    let mut copied = 0;
    let mut identical = 0;
    let mut plan: Option<Plan> = read_plan(out)?;
    let mut profile: Option<String> = plan.as_ref().map(|p| p.profile.clone());
    for input in inputs {
        if !input.join(CELLS_DIR).is_dir() {
            return Err(Error::Invalid(format!(
                "{} has no {CELLS_DIR}/ dir: not a matrix output",
                input.display()
            )));
        }
        if let Some(p) = read_plan(input)? {
            plan = Some(match plan {
                None => p,
                Some(old) if old.profile == p.profile => union_plan(&old, &p),
                Some(old) => {
                    return Err(Error::Conflict {
                        message: format!(
                            "{} is profile `{}`, other inputs are `{}`",
                            input.display(),
                            p.profile,
                            old.profile
                        ),
                    })
                }
            });
        }
        for r in load_results(input)? {
            match &profile {
                None => profile = Some(r.provenance.profile.clone()),
                Some(p) if *p != r.provenance.profile => {
                    return Err(Error::Conflict {
                        message: format!(
                            "cell {} in {} is profile `{}`, expected `{p}`",
                            r.cell.id(),
                            input.display(),
                            r.provenance.profile
                        ),
                    })
                }
                _ => {}
            }
            let dst = cell_path(out, &r.cell);
            if dst.exists() {
                let old = read_result(&dst)?;
                if old.outcome() == r.outcome() {
                    identical += 1;
                    continue;
                }
                return Err(Error::Conflict {
                    message: format!(
                        "two different results for cell {}: {} and {}",
                        r.cell.id(),
                        dst.display(),
                        cell_path(input, &r.cell).display()
                    ),
                });
            }
            write_json(&dst, &r)?;
            copied += 1;
        }
    }
    if let Some(p) = plan {
        write_json(&out.join(PLAN_FILE), &p)?;
    }
    Ok(MergeSummary {
        inputs: inputs.len(),
        copied,
        identical,
    })
}
