//! Reports from a results dir: the paper's Table I–III and Fig. 3 and Fig. 5, as Markdown,
//! CSV, JSON and PNG.
//!
//! # How it works
//! 1. [`Report::build`] reads only [`CellResult`]s (from `<results>/cells/*.json`) and the
//!    plan, so a merged set of shards reports the same as one run.
//! 2. Table I: per variant, task and stage, `k/n` seen rollouts that completed the stage,
//!    pooled over seeds, with a Wilson 95 % interval ([`crate::stats::wilson`]).
//! 3. Fig. 3: balanced accuracy over the aliased-decision predictions per task for the
//!    four inputs (vision = `vision-only`, current wrench = `hire+current-wrench`, shuffled
//!    history = `hire+shuffled-history`, ordered history = `hire`); every class of every
//!    decision of the task weighs the same.
//! 4. Table II: means over seen latch rollouts of the [`crate::metrics::LATCH_PRECISION`]
//!    metrics (rollouts without a metric are left out and counted in `n`).
//! 5. Table III: per unseen transparent object `k/n` rollouts that completed every stage.
//! 6. Fig. 5: the recorded wrench traces before each aliased decision (‖F‖ per class), from
//!    the `hire` cell of each task with the lowest seed.
//!
//! [`write`] renders `report.md`, `table1.csv`, `fig3.csv`, `table2.csv`, `table3.csv`,
//! `fig5.csv`, `report.json`, `fig3.png` and `fig5.png` (the last only with traces).

pub mod plot;

use crate::cell::{CellResult, Split, WrenchTrace};
use crate::config::{Experiment, METHODS};
use crate::matrix::Plan;
use crate::metrics::LATCH_PRECISION;
use crate::stats::{balanced_accuracy, mean, wilson, Z95};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A class of a decision: (decision name, class index).
type ClassKey = (String, usize);

/// Fig. 3's four inputs: (key, label, variant whose predictions are used).
pub const FIG3_INPUTS: [(&str, &str, &str); 4] = [
    ("vision", "Vision only", "vision-only"),
    ("current-wrench", "Current wrench", "hire+current-wrench"),
    (
        "shuffled-history",
        "Shuffled history",
        "hire+shuffled-history",
    ),
    ("ordered-history", "Ordered history (HIRE)", "hire"),
];

/// The extra Fig. 3 input: HIRE's model (trained on ordered histories) evaluated on the same
/// states with the history window's samples permuted at test time
/// ([`crate::perturb::shuffle_window`]). `shuffled-history` retrains on shuffled histories and
/// asks whether the order is needed; this asks whether the trained model uses it.
pub const FIG3_SHUFFLED_AT_TEST: (&str, &str, &str) = (
    "shuffled-at-test",
    "Ordered model, history shuffled at test",
    "hire",
);

/// Provenance of a report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReportMeta {
    /// Profiles of the results (one, unless dirs were mixed by hand).
    pub profiles: Vec<String>,
    /// Seeds present.
    pub seeds: Vec<u64>,
    /// Runners that produced the results (`synthetic` means the numbers mean nothing).
    pub runners: Vec<String>,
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

/// One bar of Fig. 3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AliasRow {
    /// Task.
    pub task: String,
    /// Input key (`vision`, `current-wrench`, `shuffled-history`, `ordered-history`), or the
    /// variant itself for variants outside the figure.
    pub input: String,
    /// Variant whose predictions were used.
    pub variant: String,
    /// Balanced accuracy (0..1).
    pub balanced_accuracy: f64,
    /// Predictions.
    pub n: usize,
}

/// One row of Table II (values in the shown units, see [`LATCH_PRECISION`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrecisionRow {
    /// Variant.
    pub variant: String,
    /// Per column: mean value (shown units) and the number of rollouts that had it.
    pub values: Vec<(Option<f64>, usize)>,
}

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
    /// Fig. 3 (the four inputs first, then every other variant with predictions).
    pub fig3: Vec<AliasRow>,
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

fn variant_order(v: &str) -> (usize, String) {
    let (m, a) = match v.split_once('+') {
        Some((m, a)) => (m, Some(a)),
        None => (v, None),
    };
    let mi = METHODS
        .iter()
        .position(|x| *x == m)
        .unwrap_or(METHODS.len());
    let ai = a.map_or(0, |a| {
        1 + crate::config::ABLATIONS
            .iter()
            .position(|x| *x == a)
            .unwrap_or(crate::config::ABLATIONS.len())
    });
    (mi * 100 + ai, v.to_string())
}

fn task_order(t: &str) -> (usize, String) {
    (
        crate::config::TASKS
            .iter()
            .position(|x| *x == t)
            .unwrap_or(99),
        t.to_string(),
    )
}

impl Report {
    /// Build a report from results (any order), the plan (for missing cells) and labels.
    pub fn build(
        results: &[CellResult],
        plan: Option<&Plan>,
        labels: BTreeMap<String, String>,
        report_commit: &str,
        report_machine: &str,
    ) -> Report {
        let mut results: Vec<&CellResult> = results.iter().collect();
        results.sort_by_key(|r| {
            (
                variant_order(&r.cell.variant()),
                task_order(&r.cell.task),
                r.cell.seed,
            )
        });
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
        let meta = ReportMeta {
            profiles: set(&|r| r.provenance.profile.clone()),
            seeds: results
                .iter()
                .map(|r| r.cell.seed)
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect(),
            runners: set(&|r| r.provenance.runner.clone()),
            commits: set(&|r| r.provenance.commit.clone()),
            machines: set(&|r| format!("{} ({} cores)", r.provenance.host, r.provenance.cores)),
            report_commit: report_commit.into(),
            report_machine: report_machine.into(),
            cells: results.len(),
            missing_cells,
            total_cell_wall_s: walls.iter().sum(),
            max_cell_wall_s: walls.iter().copied().fold(0.0, f64::max),
        };

        let mut variants: Vec<String> = Vec::new();
        let mut tasks: Vec<(String, Vec<String>)> = Vec::new();
        for r in &results {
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

        // Table I.
        let mut table1 = Vec::new();
        for v in &variants {
            for (task, stages) in &tasks {
                let eps: Vec<_> = results
                    .iter()
                    .filter(|r| r.cell.variant() == *v && r.cell.task == *task)
                    .flat_map(|r| r.episodes.iter())
                    .filter(|e| e.split == Split::Seen)
                    .collect();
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

        // Fig. 3.
        let alias_of = |variant: &str, task: &str, at_test: bool| -> Option<(f64, usize)> {
            let pairs: Vec<(ClassKey, Option<ClassKey>)> = results
                .iter()
                .filter(|r| r.cell.variant() == variant && r.cell.task == task)
                .flat_map(|r| {
                    if at_test {
                        r.decisions_shuffled_at_test.iter()
                    } else {
                        r.decisions.iter()
                    }
                })
                .map(|d| {
                    (
                        (d.decision.clone(), d.label),
                        d.predicted.map(|p| (d.decision.clone(), p)),
                    )
                })
                .collect();
            balanced_accuracy(&pairs).map(|b| (b, pairs.len()))
        };
        let alias = |variant: &str, task: &str| alias_of(variant, task, false);
        let mut fig3 = Vec::new();
        for (task, _) in &tasks {
            for (key, _, variant) in FIG3_INPUTS {
                if let Some((b, n)) = alias(variant, task) {
                    fig3.push(AliasRow {
                        task: task.clone(),
                        input: key.into(),
                        variant: variant.into(),
                        balanced_accuracy: b,
                        n,
                    });
                }
            }
            let (key, _, variant) = FIG3_SHUFFLED_AT_TEST;
            if let Some((b, n)) = alias_of(variant, task, true) {
                fig3.push(AliasRow {
                    task: task.clone(),
                    input: key.into(),
                    variant: variant.into(),
                    balanced_accuracy: b,
                    n,
                });
            }
            for v in &variants {
                if FIG3_INPUTS.iter().any(|(_, _, fv)| fv == v) {
                    continue;
                }
                if let Some((b, n)) = alias(v, task) {
                    fig3.push(AliasRow {
                        task: task.clone(),
                        input: v.clone(),
                        variant: v.clone(),
                        balanced_accuracy: b,
                        n,
                    });
                }
            }
        }

        // Table II.
        let mut table2 = Vec::new();
        for v in &variants {
            let eps: Vec<_> = results
                .iter()
                .filter(|r| r.cell.variant() == *v && r.cell.task == "latch")
                .flat_map(|r| r.episodes.iter())
                .filter(|e| e.split == Split::Seen)
                .collect();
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

        // Table III.
        let mut table3 = Vec::new();
        for v in &variants {
            let mut objects: BTreeMap<String, (u64, u64)> = BTreeMap::new();
            for e in results
                .iter()
                .filter(|r| r.cell.variant() == *v)
                .flat_map(|r| r.episodes.iter())
                .filter(|e| e.split == Split::Unseen)
            {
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

        // Fig. 5.
        let fig5 = signature_cells(&results)
            .into_iter()
            .flat_map(|r| {
                r.wrench_traces.iter().map(move |tr| {
                    let norms: Vec<f64> = tr.force_norm();
                    let (pi, peak) =
                        norms
                            .iter()
                            .enumerate()
                            .fold(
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
                })
            })
            .collect();

        Report {
            meta,
            labels,
            variants,
            tasks,
            table1,
            fig3,
            table2,
            table3,
            fig5,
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

fn pct(x: f64) -> String {
    format!("{:.1}", 100.0 * x)
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or("–".into(), |v| format!("{v:.digits$}"))
}

impl Report {
    /// The Markdown report.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let m = &self.meta;
        let _ = writeln!(s, "# HIRE evaluation report\n");
        if self.synthetic() {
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

        // Table I.
        let _ = writeln!(s, "## Table I — stage-wise completion\n");
        let _ = writeln!(
            s,
            "k/n seen rollouts (pooled over seeds) that completed each stage, with the Wilson 95 % interval in %.\n"
        );
        let cols: Vec<(String, String)> = self
            .tasks
            .iter()
            .flat_map(|(t, st)| st.iter().map(move |x| (t.clone(), x.clone())))
            .collect();
        if cols.is_empty() {
            let _ = writeln!(s, "_No rollouts._\n");
        } else {
            let _ = write!(s, "| Method |");
            for (t, st) in &cols {
                let _ = write!(s, " {t}: {st} |");
            }
            let _ = write!(s, "\n|---|");
            for _ in &cols {
                let _ = write!(s, "---|");
            }
            s.push('\n');
            for v in &self.variants {
                if !self.table1.iter().any(|r| r.variant == *v) {
                    continue;
                }
                let _ = write!(s, "| {} |", self.label(v));
                for (t, st) in &cols {
                    match self
                        .table1
                        .iter()
                        .find(|r| r.variant == *v && r.task == *t && r.stage == *st)
                    {
                        Some(r) => {
                            let _ = write!(
                                s,
                                " {}/{} ({}%) [{}–{}] |",
                                r.k,
                                r.n,
                                pct(r.rate),
                                pct(r.lo),
                                pct(r.hi)
                            );
                        }
                        None => s.push_str(" – |"),
                    }
                }
                s.push('\n');
            }
            s.push('\n');
        }

        // Fig. 3.
        let _ = writeln!(
            s,
            "## Fig. 3 — balanced accuracy on aliased decision states\n"
        );
        let _ = writeln!(
            s,
            "Decisions decoded from the predicted action chunks (no auxiliary classifier); \
             balanced accuracy = mean per-class recall over all classes of the task's decisions. \
             Plot: `fig3.png`.\n"
        );
        let _ = write!(s, "| Input (variant) |");
        for (t, _) in &self.tasks {
            let _ = write!(s, " {t} |");
        }
        let _ = write!(s, "\n|---|");
        for _ in &self.tasks {
            s.push_str("---|");
        }
        s.push('\n');
        let mut inputs: Vec<(String, String)> = FIG3_INPUTS
            .iter()
            .chain(std::iter::once(&FIG3_SHUFFLED_AT_TEST))
            .map(|(k, l, v)| (k.to_string(), format!("{l} (`{v}`)")))
            .collect();
        for r in &self.fig3 {
            if !inputs.iter().any(|(k, _)| *k == r.input) {
                inputs.push((
                    r.input.clone(),
                    format!("{} (`{}`)", self.label(&r.variant), r.variant),
                ));
            }
        }
        for (key, label) in &inputs {
            let _ = write!(s, "| {label} |");
            for (t, _) in &self.tasks {
                match self.fig3.iter().find(|r| r.input == *key && r.task == *t) {
                    Some(r) => {
                        let _ = write!(s, " {}% (n = {}) |", pct(r.balanced_accuracy), r.n);
                    }
                    None => s.push_str(" – |"),
                }
            }
            s.push('\n');
        }
        s.push('\n');

        // Table II.
        let _ = writeln!(
            s,
            "## Table II — contact-critical execution precision (latch rotation)\n"
        );
        let _ = writeln!(
            s,
            "Means over seen latch rollouts that reached the rotation phase (n per column).\n"
        );
        if self.table2.is_empty() {
            let _ = writeln!(s, "_No latch precision metrics in the results._\n");
        } else {
            let _ = write!(s, "| Method |");
            for c in LATCH_PRECISION {
                let _ = write!(
                    s,
                    " {} {} |",
                    c.header,
                    if c.lower_is_better { "↓" } else { "↑" }
                );
            }
            let _ = write!(s, "\n|---|");
            for _ in LATCH_PRECISION {
                s.push_str("---|");
            }
            s.push('\n');
            for r in &self.table2 {
                let _ = write!(s, "| {} |", self.label(&r.variant));
                for (v, n) in &r.values {
                    let _ = write!(s, " {} (n = {n}) |", opt(*v, 2));
                }
                s.push('\n');
            }
            s.push('\n');
        }

        // Table III.
        let _ = writeln!(s, "## Table III — unseen transparent objects\n");
        if self.table3.is_empty() {
            let _ = writeln!(s, "_No unseen-object rollouts in the results._\n");
        } else {
            let objects: Vec<String> = self
                .table3
                .iter()
                .flat_map(|r| r.objects.iter().map(|o| o.0.clone()))
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect();
            let _ = write!(s, "| Method |");
            for o in &objects {
                let _ = write!(s, " {o} |");
            }
            let _ = write!(s, " Overall |\n|---|");
            for _ in &objects {
                s.push_str("---|");
            }
            s.push_str("---|\n");
            for r in &self.table3 {
                let _ = write!(s, "| {} |", self.label(&r.variant));
                for o in &objects {
                    match r.objects.iter().find(|x| x.0 == *o) {
                        Some((_, k, n)) => {
                            let _ = write!(s, " {k}/{n} |");
                        }
                        None => s.push_str(" – |"),
                    }
                }
                let _ = writeln!(s, " {}/{} [{}–{}] |", r.k, r.n, pct(r.lo), pct(r.hi));
            }
            s.push('\n');
        }

        // Fig. 5.
        let _ = writeln!(
            s,
            "## Fig. 5 — wrench-history signatures before aliased decisions\n"
        );
        if self.fig5.is_empty() {
            let _ = writeln!(
                s,
                "_No wrench traces recorded in the results (optional)._\n"
            );
        } else {
            let _ = writeln!(
                s,
                "Plot: `fig5.png` (‖F‖ over the time before the decision, one line per class).\n"
            );
            let _ = writeln!(s, "| Task | Cell | Decision | Class | Samples | Peak ‖F‖ (N) | Peak at (s) | Final ‖F‖ (N) |");
            let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
            for r in &self.fig5 {
                let _ = writeln!(
                    s,
                    "| {} | {} s{} | {} | {} | {} | {:.2} | {:.2} | {:.2} |",
                    r.task,
                    r.variant,
                    r.seed,
                    r.decision,
                    r.class,
                    r.samples,
                    r.peak_force_n,
                    r.peak_t_s,
                    r.final_force_n
                );
            }
            s.push('\n');
        }
        s
    }

    /// Table I as CSV.
    pub fn table1_csv(&self) -> String {
        let mut s = String::from("variant,method,task,stage,k,n,rate,wilson_lo,wilson_hi\n");
        for r in &self.table1 {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{:.6},{:.6},{:.6}",
                csv_field(&r.variant),
                csv_field(self.label(&r.variant)),
                csv_field(&r.task),
                csv_field(&r.stage),
                r.k,
                r.n,
                r.rate,
                r.lo,
                r.hi
            );
        }
        s
    }

    /// Fig. 3 as CSV.
    pub fn fig3_csv(&self) -> String {
        let mut s = String::from("task,input,variant,balanced_accuracy,n\n");
        for r in &self.fig3 {
            let _ = writeln!(
                s,
                "{},{},{},{:.6},{}",
                csv_field(&r.task),
                csv_field(&r.input),
                csv_field(&r.variant),
                r.balanced_accuracy,
                r.n
            );
        }
        s
    }

    /// Table II as CSV.
    pub fn table2_csv(&self) -> String {
        let mut s = String::from("variant,method");
        for c in LATCH_PRECISION {
            let _ = write!(s, ",{},n_{}", csv_field(c.header), c.key);
        }
        s.push('\n');
        for r in &self.table2 {
            let _ = write!(
                s,
                "{},{}",
                csv_field(&r.variant),
                csv_field(self.label(&r.variant))
            );
            for (v, n) in &r.values {
                let _ = write!(s, ",{},{n}", v.map_or(String::new(), |v| format!("{v:.6}")));
            }
            s.push('\n');
        }
        s
    }

    /// Table III as CSV (one row per variant and object, plus `overall`).
    pub fn table3_csv(&self) -> String {
        let mut s = String::from("variant,method,object,k,n\n");
        for r in &self.table3 {
            for (o, k, n) in &r.objects {
                let _ = writeln!(
                    s,
                    "{},{},{},{k},{n}",
                    csv_field(&r.variant),
                    csv_field(self.label(&r.variant)),
                    csv_field(o)
                );
            }
            let _ = writeln!(
                s,
                "{},{},overall,{},{}",
                csv_field(&r.variant),
                csv_field(self.label(&r.variant)),
                r.k,
                r.n
            );
        }
        s
    }

    /// Fig. 5 summaries as CSV.
    pub fn fig5_csv(&self) -> String {
        let mut s = String::from(
            "task,variant,seed,decision,class,samples,peak_force_n,peak_t_s,final_force_n\n",
        );
        for r in &self.fig5 {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{:.6},{:.6},{:.6}",
                csv_field(&r.task),
                csv_field(&r.variant),
                r.seed,
                csv_field(&r.decision),
                csv_field(&r.class),
                r.samples,
                r.peak_force_n,
                r.peak_t_s,
                r.final_force_n
            );
        }
        s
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
    let report = Report::build(
        &results,
        plan.as_ref(),
        labels,
        &crate::provenance::code_commit(Path::new(".")),
        &machine,
    );
    let files = write(&report, &results, out)?;
    Ok((report, files))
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
