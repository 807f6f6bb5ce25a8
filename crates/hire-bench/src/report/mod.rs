//! Reports from a results dir: the paper's Table I–III and Fig. 3 and Fig. 5, as Markdown,
//! CSV, JSON and PNG.
//!
//! # How it works
//! 1. [`Report::build`] reads only [`CellResult`]s (from `<results>/cells/*.json`) and the
//!    plan, so a merged set of shards reports the same as one run. It sorts them in table
//!    order ([`order`]), collects the variants and the tasks with their stages, and hands the
//!    sorted cells to one file per table or figure, each of which computes its rows:
//! 2. [`table1`]: per variant, task and stage, `k/n` seen rollouts that completed the stage,
//!    pooled over seeds, with a Wilson 95 % interval ([`crate::stats::wilson`]).
//! 3. [`fig3`]: balanced accuracy over the aliased-decision predictions per task (and per
//!    decision family, with a 95 % bootstrap interval over held-out episodes) for the
//!    inputs (vision = `vision-only`, current wrench = `hire+current-wrench`, clock only =
//!    `hire+clock-only`, shuffled history = `hire+shuffled-history`, ordered history =
//!    `hire`); every class of every
//!    decision of the task weighs the same.
//! 4. [`table2`]: means over seen latch rollouts of the [`crate::metrics::LATCH_PRECISION`]
//!    metrics (rollouts without a metric are left out and counted in `n`).
//! 5. [`table3`]: per unseen transparent object `k/n` rollouts that completed every stage.
//! 6. [`fig5`]: the recorded wrench traces before each aliased decision (‖F‖ per class), from
//!    the `hire` cell of each task with the lowest seed.
//! 7. The same files render their rows: [`Report::markdown`] joins the provenance
//!    ([`meta`]) and the five sections; `Report::*_csv` give one CSV each; [`plot`] draws the
//!    PNGs.
//!
//! [`write()`] renders `report.md`, `table1.csv`, `fig3.csv`, `table2.csv`, `table3.csv`,
//! `fig5.csv`, `report.json`, `fig3.png` and `fig5.png` (the last only with traces).

pub mod fig3;
pub mod fig5;
mod format;
pub mod meta;
pub mod order;
pub mod plot;
pub mod table1;
pub mod table2;
pub mod table3;

pub use fig3::{AliasRow, FIG3_INPUTS, FIG3_SHUFFLED_AT_TEST};
pub use fig5::{signature_cells, signature_traces, SignatureRow};
pub use meta::ReportMeta;
pub use table1::StageRow;
pub use table2::PrecisionRow;
pub use table3::UnseenRow;

use crate::cell::{CellResult, EpisodeResult, Split};
use crate::config::Experiment;
use crate::matrix::Plan;
use crate::{Error, Result};
use order::task_order;
pub use order::Order;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Everything a report shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Provenance.
    pub meta: ReportMeta,
    /// Display names of variants.
    pub labels: BTreeMap<String, String>,
    /// Variants in table order.
    pub variants: Vec<String>,
    /// Tasks with their stages, in order.
    pub tasks: Vec<(String, Vec<String>)>,
    /// Table I.
    pub table1: Vec<StageRow>,
    /// Fig. 3 (the figure's inputs first, then every other variant with predictions).
    pub fig3: Vec<AliasRow>,
    /// Fig. 3 per decision family (the same inputs and order as [`Report::fig3`]).
    #[serde(default)]
    pub fig3_decisions: Vec<AliasRow>,
    /// Table II.
    pub table2: Vec<PrecisionRow>,
    /// Table III.
    pub table3: Vec<UnseenRow>,
    /// Fig. 5.
    pub fig5: Vec<SignatureRow>,
}

/// Display names from the configs (`[method].display`, `[ablation].display`); variants whose
/// config cannot be loaded keep their id.
pub fn labels_from_configs(exp: &Experiment, variants: &[String]) -> BTreeMap<String, String> {
    variants
        .iter()
        .filter_map(|v| {
            let (m, a) = match v.split_once('+') {
                Some((m, a)) => (m, Some(a)),
                None => (v.as_str(), None),
            };
            let cfg = exp.method(m, a).ok()?;
            Some((v.clone(), cfg.display().to_string()))
        })
        .collect()
}

/// The episodes of `variant`'s cells (on `task`, or on every task for `None`) in `split`, in
/// the order of `results`.
fn episodes<'a>(
    results: &[&'a CellResult],
    variant: &str,
    task: Option<&str>,
    split: Split,
) -> Vec<&'a EpisodeResult> {
    results
        .iter()
        .filter(|r| r.cell.variant() == variant && task.is_none_or(|t| r.cell.task == t))
        .flat_map(|r| r.episodes.iter())
        .filter(|e| e.split == split)
        .collect()
}

/// The variants in the order of `results`, and the tasks in task order, each with its stages
/// in first-seen order.
fn variants_and_tasks(results: &[&CellResult]) -> (Vec<String>, Vec<(String, Vec<String>)>) {
    let mut variants: Vec<String> = Vec::new();
    let mut tasks: Vec<(String, Vec<String>)> = Vec::new();
    for r in results {
        let v = r.cell.variant();
        if !variants.contains(&v) {
            variants.push(v);
        }
        let idx = match tasks.iter().position(|(t, _)| *t == r.cell.task) {
            Some(i) => i,
            None => {
                tasks.push((r.cell.task.clone(), Vec::new()));
                tasks.len() - 1
            }
        };
        for e in &r.episodes {
            for s in &e.stages {
                if !tasks[idx].1.contains(&s.name) {
                    tasks[idx].1.push(s.name.clone());
                }
            }
        }
    }
    tasks.sort_by_key(|(t, _)| task_order(t));
    (variants, tasks)
}

impl Report {
    /// Build a report from results (any order), the plan (for missing cells) and labels.
    pub fn build(
        results: &[CellResult],
        plan: Option<&Plan>,
        labels: BTreeMap<String, String>,
        order: &Order,
        report_commit: &str,
        report_machine: &str,
    ) -> Report {
        let mut results: Vec<&CellResult> = results.iter().collect();
        results.sort_by_key(|r| {
            (
                order.variant(&r.cell.variant()),
                task_order(&r.cell.task),
                r.cell.seed,
            )
        });
        let meta = ReportMeta::of(&results, plan, report_commit, report_machine);
        let (variants, tasks) = variants_and_tasks(&results);
        let fig3_rows = fig3::rows(&results, &variants, &tasks);
        Report {
            meta,
            labels,
            table1: table1::rows(&results, &variants, &tasks),
            fig3_decisions: fig3::per_decision_rows(&results, &fig3_rows),
            fig3: fig3_rows,
            table2: table2::rows(&results, &variants),
            table3: table3::rows(&results, &variants),
            fig5: fig5::rows(&results),
            variants,
            tasks,
        }
    }

    /// The display name of a variant.
    pub fn label<'a>(&'a self, variant: &'a str) -> &'a str {
        self.labels.get(variant).map_or(variant, String::as_str)
    }

    /// Whether any result came from the synthetic runner.
    pub fn synthetic(&self) -> bool {
        self.meta.runners.iter().any(|r| r == "synthetic")
    }

    /// The Markdown report.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        meta::markdown(self, &mut s);
        table1::markdown(self, &mut s);
        fig3::markdown(self, &mut s);
        table2::markdown(self, &mut s);
        table3::markdown(self, &mut s);
        fig5::markdown(self, &mut s);
        s
    }

    /// Table I as CSV.
    pub fn table1_csv(&self) -> String {
        table1::csv(self)
    }

    /// Fig. 3 as CSV.
    pub fn fig3_csv(&self) -> String {
        fig3::csv(self)
    }

    /// Table II as CSV.
    pub fn table2_csv(&self) -> String {
        table2::csv(self)
    }

    /// Table III as CSV (one row per variant and object, plus `overall`).
    pub fn table3_csv(&self) -> String {
        table3::csv(self)
    }

    /// Fig. 5 summaries as CSV.
    pub fn fig5_csv(&self) -> String {
        fig5::csv(self)
    }
}
/// Build and write the report of `results_dir` into `out`; returns the files written.
/// `exp` (if given) supplies display names.
pub fn write_report(
    results_dir: &Path,
    out: &Path,
    exp: Option<&Experiment>,
) -> Result<(Report, Vec<PathBuf>)> {
    let results = crate::matrix::load_results(results_dir)?;
    if results.is_empty() {
        return Err(Error::Invalid(format!(
            "{} has no cell results under {}/: run `hire-bench matrix --out {}` first",
            results_dir.display(),
            crate::matrix::CELLS_DIR,
            results_dir.display()
        )));
    }
    check_poolable(&results)?;
    let conditions: BTreeSet<(String, Option<String>)> = results
        .iter()
        .map(|r| {
            let o = r.provenance.sim_overlay.as_ref().map(|o| o.hash.clone());
            (r.provenance.protocol.clone(), o)
        })
        .collect();
    if conditions.len() > 1 {
        return Err(Error::Conflict {
            message: format!(
                "{} mixes results of different protocols or sim overlays ({conditions:?}): \
                 report them from separate dirs",
                results_dir.display()
            ),
        });
    }
    let plan = crate::matrix::read_plan(results_dir)?;
    let variants: Vec<String> = results
        .iter()
        .map(|r| r.cell.variant())
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let labels = exp
        .map(|e| labels_from_configs(e, &variants))
        .unwrap_or_default();
    let machine = format!(
        "{} ({} cores)",
        crate::provenance::hostname(),
        crate::provenance::cores()
    );
    let order = match exp {
        Some(e) => Order::from_configs(e)?,
        None => Order::default(),
    };
    let report = Report::build(
        &results,
        plan.as_ref(),
        labels,
        &order,
        &crate::provenance::code_commit(Path::new(".")),
        &machine,
    );
    let files = write(&report, &results, out)?;
    Ok((report, files))
}

/// The report pools a variant's cells over seeds (and a method's over tasks); it refuses to
/// when they were made under different method configs or profiles (their recorded hashes
/// differ), naming both groups of cells. Cells without hashes (written before they were
/// recorded) are not compared.
pub fn check_poolable(results: &[CellResult]) -> Result<()> {
    let mut seen: BTreeMap<(String, &'static str), BTreeMap<String, Vec<String>>> = BTreeMap::new();
    for r in results {
        let p = &r.provenance;
        for (what, hash) in [
            ("method config", &p.config_hash),
            ("profile", &p.profile_hash),
        ] {
            if let Some(h) = hash {
                seen.entry((r.cell.variant(), what))
                    .or_default()
                    .entry(h.clone())
                    .or_default()
                    .push(r.cell.id());
            }
        }
    }
    for ((variant, what), by_hash) in &seen {
        if by_hash.len() > 1 {
            let groups: Vec<String> = by_hash
                .iter()
                .map(|(h, cells)| format!("{h}: {}", cells.join(", ")))
                .collect();
            return Err(Error::Conflict {
                message: format!(
                    "the cells of `{variant}` were made under different {what}s, so their \
                     results cannot be pooled ({}): rerun the stale cells into this dir, or \
                     report each group from its own dir",
                    groups.join("; ")
                ),
            });
        }
    }
    Ok(())
}

/// Write `report` (and the plots from `results`) into `out`; returns the files written.
pub fn write(report: &Report, results: &[CellResult], out: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).map_err(|e| Error::io("cannot create", out, e))?;
    let mut files = Vec::new();
    let json = serde_json::to_string_pretty(report).map_err(|source| Error::Json {
        path: out.join("report.json"),
        what: "report",
        source,
    })?;
    for (name, text) in [
        ("report.md", report.markdown()),
        ("table1.csv", report.table1_csv()),
        ("fig3.csv", report.fig3_csv()),
        ("table2.csv", report.table2_csv()),
        ("table3.csv", report.table3_csv()),
        ("fig5.csv", report.fig5_csv()),
        ("report.json", json),
    ] {
        let p = out.join(name);
        crate::matrix::write_atomic(&p, text.as_bytes())?;
        files.push(p);
    }
    if !report.fig3.is_empty() {
        let p = out.join("fig3.png");
        plot::fig3(report, &p)?;
        files.push(p);
    }
    let traces = signature_traces(results);
    if !traces.is_empty() {
        let p = out.join("fig5.png");
        plot::fig5(&traces, &p)?;
        files.push(p);
    }
    Ok(files)
}
