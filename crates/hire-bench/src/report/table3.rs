//! Table III — unseen transparent objects: unseen-split rollouts → per variant one
//! [`UnseenRow`] with `k/n` rollouts that completed every stage, per object and overall (with
//! the Wilson 95 % interval) → Markdown section and `table3.csv`.

use super::format::{csv_field, md_cell, md_header, pct};
use super::{episodes, Report};
use crate::cell::{CellResult, Split};
use crate::stats::{wilson, Z95};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

/// One row of Table III.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnseenRow {
    /// Variant.
    pub variant: String,
    /// Per object (sorted by name): (object, successes, rollouts).
    pub objects: Vec<(String, u64, u64)>,
    /// All objects: successes.
    pub k: u64,
    /// All objects: rollouts.
    pub n: u64,
    /// Wilson 95 % interval of the overall rate.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

/// The rows of the variants with unseen-object rollouts (any task).
pub(super) fn rows(results: &[&CellResult], variants: &[String]) -> Vec<UnseenRow> {
    let mut table3 = Vec::new();
    for v in variants {
        let mut objects: BTreeMap<String, (u64, u64)> = BTreeMap::new();
        for e in episodes(results, v, None, Split::Unseen) {
            let o = objects
                .entry(e.object.clone().unwrap_or_else(|| "unnamed".into()))
                .or_default();
            o.1 += 1;
            if e.success() {
                o.0 += 1;
            }
        }
        if objects.is_empty() {
            continue;
        }
        let k = objects.values().map(|x| x.0).sum();
        let n = objects.values().map(|x| x.1).sum();
        let ci = wilson(k, n, Z95);
        table3.push(UnseenRow {
            variant: v.clone(),
            objects: objects.into_iter().map(|(o, (k, n))| (o, k, n)).collect(),
            k,
            n,
            lo: ci.map_or(0.0, |c| c.lo),
            hi: ci.map_or(0.0, |c| c.hi),
        });
    }
    table3
}

/// The Markdown section.
pub(super) fn markdown(r: &Report, s: &mut String) {
    let _ = writeln!(s, "## Table III — unseen transparent objects\n");
    if r.table3.is_empty() {
        let _ = writeln!(s, "_No unseen-object rollouts in the results._\n");
        return;
    }
    let objects: Vec<String> = r
        .table3
        .iter()
        .flat_map(|x| x.objects.iter().map(|o| o.0.clone()))
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let cols = objects.iter().cloned().chain(["Overall".to_string()]);
    md_header(s, "Method", cols);
    for x in &r.table3 {
        let _ = write!(s, "| {} |", r.label(&x.variant));
        for o in &objects {
            let found = x.objects.iter().find(|y| y.0 == *o);
            md_cell(s, found.map(|(_, k, n)| format!("{k}/{n}")));
        }
        let _ = writeln!(s, " {}/{} [{}–{}] |", x.k, x.n, pct(x.lo), pct(x.hi));
    }
    s.push('\n');
}

/// `table3.csv`: one row per variant and object, plus `overall`.
pub(super) fn csv(r: &Report) -> String {
    let mut s = String::from("variant,method,object,k,n\n");
    for x in &r.table3 {
        let variant = csv_field(&x.variant);
        let method = csv_field(r.label(&x.variant));
        for (o, k, n) in &x.objects {
            let _ = writeln!(s, "{variant},{method},{},{k},{n}", csv_field(o));
        }
        let _ = writeln!(s, "{variant},{method},overall,{},{}", x.k, x.n);
    }
    s
}
