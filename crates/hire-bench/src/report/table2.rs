//! Table II — contact-critical execution precision: seen latch rollouts → per variant one
//! [`PrecisionRow`] of means of the [`LATCH_PRECISION`] metrics (in the shown units; rollouts
//! without a metric are left out and counted in `n`) → Markdown section and `table2.csv`.

use super::format::{csv_field, md_header, opt};
use super::{episodes, Report};
use crate::cell::{CellResult, Split};
use crate::metrics::LATCH_PRECISION;
use crate::stats::mean;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// One row of Table II (values in the shown units, see [`LATCH_PRECISION`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrecisionRow {
    /// Variant.
    pub variant: String,
    /// Per column: mean value (shown units) and the number of rollouts that had it.
    pub values: Vec<(Option<f64>, usize)>,
}

/// The rows of the variants with any latch precision metric.
pub(super) fn rows(results: &[&CellResult], variants: &[String]) -> Vec<PrecisionRow> {
    let mut table2 = Vec::new();
    for v in variants {
        let eps = episodes(results, v, Some("latch"), Split::Seen);
        let values: Vec<(Option<f64>, usize)> = LATCH_PRECISION
            .iter()
            .map(|c| {
                let xs: Vec<f64> = eps
                    .iter()
                    .filter_map(|e| e.metrics.get(c.key).copied())
                    .filter(|x| x.is_finite())
                    .collect();
                (mean(&xs).map(|m| m * c.scale), xs.len())
            })
            .collect();
        if values.iter().any(|(m, _)| m.is_some()) {
            table2.push(PrecisionRow {
                variant: v.clone(),
                values,
            });
        }
    }
    table2
}

/// The Markdown section.
pub(super) fn markdown(r: &Report, s: &mut String) {
    let _ = writeln!(
        s,
        "## Table II — contact-critical execution precision (latch rotation)\n"
    );
    let _ = writeln!(
        s,
        "Means over seen latch rollouts that reached the rotation phase (n per column).\n"
    );
    if r.table2.is_empty() {
        let _ = writeln!(s, "_No latch precision metrics in the results._\n");
        return;
    }
    let cols = LATCH_PRECISION.iter().map(|c| {
        let arrow = if c.lower_is_better { "↓" } else { "↑" };
        format!("{} {arrow}", c.header)
    });
    md_header(s, "Method", cols);
    for x in &r.table2 {
        let _ = write!(s, "| {} |", r.label(&x.variant));
        for (v, n) in &x.values {
            let _ = write!(s, " {} (n = {n}) |", opt(*v, 2));
        }
        s.push('\n');
    }
    s.push('\n');
}

/// `table2.csv`.
pub(super) fn csv(r: &Report) -> String {
    let mut s = String::from("variant,method");
    for c in LATCH_PRECISION {
        let _ = write!(s, ",{},n_{}", csv_field(c.header), c.key);
    }
    s.push('\n');
    for x in &r.table2 {
        let _ = write!(
            s,
            "{},{}",
            csv_field(&x.variant),
            csv_field(r.label(&x.variant))
        );
        for (v, n) in &x.values {
            let _ = write!(s, ",{},{n}", v.map_or(String::new(), |v| format!("{v:.6}")));
        }
        s.push('\n');
    }
    s
}
