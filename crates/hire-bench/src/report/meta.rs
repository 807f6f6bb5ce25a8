//! The report's provenance: cell results and the plan → [`ReportMeta`] (profiles, seeds,
//! runners, commits, machines, missing cells, wall times) → the Markdown preamble.

use super::Report;
use crate::cell::CellResult;
use crate::matrix::Plan;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::fmt::Write as _;

/// Provenance of a report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReportMeta {
    /// Profiles of the results (one, unless dirs were mixed by hand).
    pub profiles: Vec<String>,
    /// Seeds present.
    pub seeds: Vec<u64>,
    /// Runners that produced the results (`synthetic` means the numbers mean nothing).
    pub runners: Vec<String>,
    /// Training protocols of the results (`bc`, `dagger(…)`).
    #[serde(default)]
    pub protocols: Vec<String>,
    /// Sim overlays the results were evaluated under, `name (hash)`; `none` is the training
    /// distribution.
    #[serde(default)]
    pub sim_overlays: Vec<String>,
    /// Commits that produced the results.
    pub commits: Vec<String>,
    /// Machines that produced the results, `host (N cores)`.
    pub machines: Vec<String>,
    /// Commit the report was generated at.
    pub report_commit: String,
    /// Machine the report was generated on.
    pub report_machine: String,
    /// Result cells read.
    pub cells: usize,
    /// Planned cells without a result.
    pub missing_cells: Vec<String>,
    /// Sum of the cells' wall times (s).
    pub total_cell_wall_s: f64,
    /// Longest cell wall time (s).
    pub max_cell_wall_s: f64,
}

impl ReportMeta {
    /// The provenance of `results` (sorted in table order); `plan` names the missing cells.
    pub(super) fn of(
        results: &[&CellResult],
        plan: Option<&Plan>,
        report_commit: &str,
        report_machine: &str,
    ) -> ReportMeta {
        let set = |f: &dyn Fn(&CellResult) -> String| -> Vec<String> {
            results
                .iter()
                .map(|r| f(r))
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect()
        };
        let have: BTreeSet<String> = results.iter().map(|r| r.cell.id()).collect();
        let missing_cells = plan
            .map(|p| {
                p.cells()
                    .into_iter()
                    .map(|c| c.id())
                    .filter(|id| !have.contains(id))
                    .collect()
            })
            .unwrap_or_default();
        let walls: Vec<f64> = results.iter().map(|r| r.wall_time_s).collect();
        ReportMeta {
            profiles: set(&|r| r.provenance.profile.clone()),
            seeds: results
                .iter()
                .map(|r| r.cell.seed)
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect(),
            runners: set(&|r| r.provenance.runner.clone()),
            protocols: set(&|r| r.provenance.protocol.clone()),
            sim_overlays: set(&|r| {
                r.provenance
                    .sim_overlay
                    .as_ref()
                    .map_or("none".into(), |o| format!("{} ({})", o.name, o.hash))
            }),
            commits: set(&|r| r.provenance.commit.clone()),
            machines: set(&|r| format!("{} ({} cores)", r.provenance.host, r.provenance.cores)),
            report_commit: report_commit.into(),
            report_machine: report_machine.into(),
            cells: results.len(),
            missing_cells,
            total_cell_wall_s: walls.iter().sum(),
            max_cell_wall_s: walls.iter().copied().fold(0.0, f64::max),
        }
    }
}

/// The Markdown title, the synthetic warning and the provenance list.
pub(super) fn markdown(r: &Report, s: &mut String) {
    let m = &r.meta;
    let _ = writeln!(s, "# HIRE evaluation report\n");
    if r.synthetic() {
        let _ = writeln!(
            s,
            "> **SYNTHETIC RESULTS.** Some or all cells were produced by the `synthetic` test \
             runner, which fabricates outcomes from a hash of the cell. These numbers exercise \
             the machinery and mean nothing about any method.\n"
        );
    }
    let list = |v: &[String]| {
        if v.is_empty() {
            "–".to_string()
        } else {
            v.join(", ")
        }
    };
    let seeds: Vec<String> = m.seeds.iter().map(|x| x.to_string()).collect();
    let _ = writeln!(s, "- Profile: {}", list(&m.profiles));
    let _ = writeln!(s, "- Seeds: {}", list(&seeds));
    let _ = writeln!(s, "- Runner: {}", list(&m.runners));
    let _ = writeln!(s, "- Training protocol: {}", list(&m.protocols));
    let _ = writeln!(
        s,
        "- Sim overlay: {}",
        if m.sim_overlays.iter().all(|o| o == "none") {
            "none (the training distribution)".to_string()
        } else {
            format!(
                "{} (evaluated on layouts outside the training distribution)",
                list(&m.sim_overlays)
            )
        }
    );
    let _ = writeln!(s, "- Results produced at commit: {}", list(&m.commits));
    let _ = writeln!(s, "- Results produced on: {}", list(&m.machines));
    let _ = writeln!(
        s,
        "- Report generated at commit {} on {}",
        m.report_commit, m.report_machine
    );
    let _ = writeln!(
        s,
        "- Cells: {} read, {} planned cells missing{}",
        m.cells,
        m.missing_cells.len(),
        if m.missing_cells.is_empty() {
            String::new()
        } else {
            format!(" ({})", m.missing_cells.join(", "))
        }
    );
    let _ = writeln!(
        s,
        "- Wall time: {:.1} s summed over cells, longest cell {:.1} s\n",
        m.total_cell_wall_s, m.max_cell_wall_s
    );
}
