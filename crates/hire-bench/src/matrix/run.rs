//! Running a plan: the cells of a shard that the output dir does not hold yet → a rayon pool
//! of `jobs` workers, each running one cell through a [`CellRunner`] → one result file per
//! cell (or `<out>/failed/<id>.txt`) → a [`MatrixSummary`].

use super::plan::{Plan, ShardSpec};
use super::store::{cell_path, finished, record_plan, write_atomic, write_json};
use super::{CELLS_DIR, FAILED_DIR};
use crate::cell::{Cell, CellResult, CellRunner, CellStamp, Provenance};
use crate::{Error, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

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
    /// The command line recorded in each result (default: this process's arguments).
    pub command: Option<String>,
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
            command: Some(crate::provenance::command_line()),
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
/// Run `cell` and stamp its result: sanitized, with its wall time and `opts`' provenance.
fn run_cell(
    plan: &Plan,
    runner: &dyn CellRunner,
    opts: &MatrixOptions,
    cell: &Cell,
    stamp: CellStamp,
) -> Result<CellResult> {
    let start = Instant::now();
    let conditions = runner.conditions();
    let overlay = conditions.sim_overlay.as_ref().map(|o| o.name.as_str());
    if cell.overlay.as_deref() != overlay {
        return Err(Error::Cell {
            cell: cell.id(),
            message: format!(
                "the cell is planned under sim overlay {:?} but the runner evaluates under {:?}",
                cell.overlay, overlay
            ),
        });
    }
    let mut r = runner.run(cell)?;
    if r.cell != *cell {
        return Err(Error::Cell {
            cell: cell.id(),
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
        config_hash: stamp.config_hash,
        profile_hash: stamp.profile_hash,
        seeds: stamp.seeds,
        sim_overlay: conditions.sim_overlay,
        protocol: conditions.protocol,
        command: opts.command.clone(),
    };
    Ok(r)
}

/// A progress bar over `len` cells, hidden unless `show`.
fn progress_bar(show: bool, len: usize) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len as u64);
    if let Ok(style) = ProgressStyle::with_template(
        "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} cells (eta {eta}) {msg}",
    ) {
        pb.set_style(style);
    }
    pb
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
        // A runner that cannot stamp a cell (its config does not load) lets the cell run and
        // fail with that error.
        let stamp = runner.stamp(c).unwrap_or_default();
        if !finished(out, c, plan, &stamp)? {
            todo.push((c.clone(), stamp));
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
    let pb = progress_bar(opts.progress, todo.len());
    let failed = Mutex::new(Vec::new());
    let ran = AtomicUsize::new(0);
    let io_error: Mutex<Option<Error>> = Mutex::new(None);
    pool.install(|| {
        todo.par_iter().for_each(|(cell, stamp)| {
            let id = cell.id();
            let failed_path = out.join(FAILED_DIR).join(format!("{id}.txt"));
            match run_cell(plan, runner, opts, cell, stamp.clone()) {
                Ok(r) => match write_json(&cell_path(out, cell), &r) {
                    Ok(()) => {
                        ran.fetch_add(1, Ordering::Relaxed);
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
