//! Table I — stage-wise completion: cell results → one [`StageRow`] per (variant, task,
//! stage) with `k/n` seen rollouts that completed the stage, pooled over seeds, and the Wilson
//! 95 % interval ([`crate::stats::wilson`]) → Markdown section and `table1.csv`.

use super::format::{csv_field, md_cell, md_header, pct};
use super::{episodes, Report};
use crate::cell::{CellResult, Split};
use crate::stats::{wilson, Z95};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// One cell of Table I.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageRow {
    /// Method with ablation (`hire`, `hire+no-cce`, `rdp`).
    pub variant: String,
    /// Task.
    pub task: String,
    /// Stage.
    pub stage: String,
    /// Rollouts that completed the stage.
    pub k: u64,
    /// Rollouts.
    pub n: u64,
    /// `k/n`.
    pub rate: f64,
    /// Wilson 95 % lower bound.
    pub lo: f64,
    /// Wilson 95 % upper bound.
    pub hi: f64,
}

/// The rows, variant by variant, then task and stage in table order.
pub(super) fn rows(
    results: &[&CellResult],
    variants: &[String],
    tasks: &[(String, Vec<String>)],
) -> Vec<StageRow> {
    let mut table1 = Vec::new();
    for v in variants {
        for (task, stages) in tasks {
            let eps = episodes(results, v, Some(task), Split::Seen);
            if eps.is_empty() {
                continue;
            }
            for stage in stages {
                let n = eps.len() as u64;
                let k = eps
                    .iter()
                    .filter(|e| e.stages.iter().any(|s| s.name == *stage && s.success))
                    .count() as u64;
                if let Some(p) = wilson(k, n, Z95) {
                    table1.push(StageRow {
                        variant: v.clone(),
                        task: task.clone(),
                        stage: stage.clone(),
                        k,
                        n,
                        rate: p.p,
                        lo: p.lo,
                        hi: p.hi,
                    });
                }
            }
        }
    }
    table1
}

/// The Markdown section.
pub(super) fn markdown(r: &Report, s: &mut String) {
    let _ = writeln!(s, "## Table I — stage-wise completion\n");
    let _ = writeln!(
        s,
        "k/n seen rollouts (pooled over seeds) that completed each stage, with the Wilson 95 % interval in %.\n"
    );
    let cols: Vec<(String, String)> = r
        .tasks
        .iter()
        .flat_map(|(t, st)| st.iter().map(move |x| (t.clone(), x.clone())))
        .collect();
    if cols.is_empty() {
        let _ = writeln!(s, "_No rollouts._\n");
        return;
    }
    md_header(s, "Method", cols.iter().map(|(t, st)| format!("{t}: {st}")));
    for v in &r.variants {
        if !r.table1.iter().any(|x| x.variant == *v) {
            continue;
        }
        let _ = write!(s, "| {} |", r.label(v));
        for (t, st) in &cols {
            let row = r
                .table1
                .iter()
                .find(|x| x.variant == *v && x.task == *t && x.stage == *st);
            md_cell(
                s,
                row.map(|x| {
                    format!(
                        "{}/{} ({}%) [{}–{}]",
                        x.k,
                        x.n,
                        pct(x.rate),
                        pct(x.lo),
                        pct(x.hi)
                    )
                }),
            );
        }
        s.push('\n');
    }
    s.push('\n');
}

/// `table1.csv`.
pub(super) fn csv(r: &Report) -> String {
    let mut s = String::from("variant,method,task,stage,k,n,rate,wilson_lo,wilson_hi\n");
    for x in &r.table1 {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{:.6},{:.6},{:.6}",
            csv_field(&x.variant),
            csv_field(r.label(&x.variant)),
            csv_field(&x.task),
            csv_field(&x.stage),
            x.k,
            x.n,
            x.rate,
            x.lo,
            x.hi
        );
    }
    s
}
