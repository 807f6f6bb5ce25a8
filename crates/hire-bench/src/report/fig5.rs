//! Fig. 5 — wrench-history signatures before aliased decisions: the recorded wrench traces of
//! one cell per task (`hire` with the lowest seed, see [`signature_cells`]) → one
//! [`SignatureRow`] summary per trace (peak and final ‖F‖) → Markdown section, `fig5.csv`
//! (and `fig5.png` from [`signature_traces`] through [`super::plot::fig5`]).

use super::format::{csv_field, md_header};
use super::order::task_order;
use super::Report;
use crate::cell::{CellResult, WrenchTrace};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

/// One trace of Fig. 5 (its summary; the samples are in the cell result).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignatureRow {
    /// Task.
    pub task: String,
    /// Variant and seed of the cell it came from.
    pub variant: String,
    /// Seed.
    pub seed: u64,
    /// Decision.
    pub decision: String,
    /// Class.
    pub class: String,
    /// Samples.
    pub samples: usize,
    /// Largest ‖F‖ (N).
    pub peak_force_n: f64,
    /// Time of the peak relative to the decision (s).
    pub peak_t_s: f64,
    /// ‖F‖ at the last sample (N).
    pub final_force_n: f64,
}

/// Per task, the cell whose traces Fig. 5 shows: `hire` with the lowest seed, else the first
/// cell with traces.
pub fn signature_cells<'a>(results: &[&'a CellResult]) -> Vec<&'a CellResult> {
    let mut by_task: BTreeMap<(usize, String), &'a CellResult> = BTreeMap::new();
    for r in results.iter().filter(|r| !r.wrench_traces.is_empty()) {
        let key = task_order(&r.cell.task);
        let better = |old: &CellResult| {
            let rank = |c: &CellResult| (c.cell.variant() != "hire", c.cell.seed, c.cell.id());
            rank(r) < rank(old)
        };
        match by_task.get(&key) {
            Some(old) if !better(old) => {}
            _ => {
                by_task.insert(key, r);
            }
        }
    }
    by_task.into_values().collect()
}

/// The traces Fig. 5 plots, per task: one per (decision, class) of the task's chosen cell.
pub fn signature_traces(results: &[CellResult]) -> Vec<(String, Vec<&WrenchTrace>)> {
    let refs: Vec<&CellResult> = results.iter().collect();
    signature_cells(&refs)
        .into_iter()
        .map(|r| {
            // One trace per (decision, class): the first recorded.
            let mut seen = BTreeSet::new();
            let traces = r
                .wrench_traces
                .iter()
                .filter(|t| seen.insert((t.decision.clone(), t.class.clone())))
                .collect();
            (r.cell.task.clone(), traces)
        })
        .collect()
}

/// The summary of one trace of cell `r`.
fn summary(r: &CellResult, tr: &WrenchTrace) -> SignatureRow {
    let norms: Vec<f64> = tr.force_norm();
    let (pi, peak) =
        norms.iter().enumerate().fold(
            (0, f64::NEG_INFINITY),
            |a, (i, x)| if *x > a.1 { (i, *x) } else { a },
        );
    SignatureRow {
        task: r.cell.task.clone(),
        variant: r.cell.variant(),
        seed: r.cell.seed,
        decision: tr.decision.clone(),
        class: tr.class.clone(),
        samples: tr.values.len(),
        peak_force_n: if peak.is_finite() { peak } else { 0.0 },
        peak_t_s: tr.t_s.get(pi).copied().unwrap_or(0.0),
        final_force_n: norms.last().copied().unwrap_or(0.0),
    }
}

/// The rows: every trace of every chosen cell, task by task.
pub(super) fn rows(results: &[&CellResult]) -> Vec<SignatureRow> {
    signature_cells(results)
        .into_iter()
        .flat_map(|r| r.wrench_traces.iter().map(move |tr| summary(r, tr)))
        .collect()
}

/// The Markdown section.
pub(super) fn markdown(r: &Report, s: &mut String) {
    let _ = writeln!(
        s,
        "## Fig. 5 — wrench-history signatures before aliased decisions\n"
    );
    if r.fig5.is_empty() {
        let _ = writeln!(
            s,
            "_No wrench traces recorded in the results (optional)._\n"
        );
        return;
    }
    let _ = writeln!(
        s,
        "Plot: `fig5.png` (‖F‖ over the time before the decision, one line per class).\n"
    );
    let cols = [
        "Cell",
        "Decision",
        "Class",
        "Samples",
        "Peak ‖F‖ (N)",
        "Peak at (s)",
        "Final ‖F‖ (N)",
    ];
    md_header(s, "Task", cols.map(String::from));
    for x in &r.fig5 {
        let _ = writeln!(
            s,
            "| {} | {} s{} | {} | {} | {} | {:.2} | {:.2} | {:.2} |",
            x.task,
            x.variant,
            x.seed,
            x.decision,
            x.class,
            x.samples,
            x.peak_force_n,
            x.peak_t_s,
            x.final_force_n
        );
    }
    s.push('\n');
}

/// `fig5.csv`: the trace summaries.
pub(super) fn csv(r: &Report) -> String {
    let mut s = String::from(
        "task,variant,seed,decision,class,samples,peak_force_n,peak_t_s,final_force_n\n",
    );
    for x in &r.fig5 {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{:.6},{:.6},{:.6}",
            csv_field(&x.task),
            csv_field(&x.variant),
            x.seed,
            csv_field(&x.decision),
            csv_field(&x.class),
            x.samples,
            x.peak_force_n,
            x.peak_t_s,
            x.final_force_n
        );
    }
    s
}
