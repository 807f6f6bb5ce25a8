//! Fig. 3 — balanced accuracy on aliased decision states: the cells' decision predictions →
//! one [`AliasRow`] per (task, input) and one per (task, input, decision family) → Markdown
//! section, `fig3.csv` (and `fig3.png` through [`super::plot::fig3`]).
//!
//! The inputs are [`FIG3_INPUTS`] (vision = `vision-only`, current wrench =
//! `hire+current-wrench`, clock only = `hire+clock-only`, shuffled history =
//! `hire+shuffled-history`, ordered history = `hire`), then [`FIG3_SHUFFLED_AT_TEST`], then
//! every other variant with predictions.
//!
//! How a bar is computed:
//! 1. Classes are keyed by **(decision family, label)** ([`crate::cell::decision_family`]:
//!    the task and its class list), not by the situation a state is named after, so every
//!    two-way decision has exactly two classes and a constant predictor scores 50 % on it.
//! 2. Balanced accuracy = the mean per-class recall over every class of every family of the
//!    task ([`crate::stats::balanced_accuracy`]); per-family rows do the same for one family.
//! 3. The 95 % interval is a percentile bootstrap over **held-out episodes**, stratified by
//!    training seed ([`crate::stats::bootstrap_balanced_accuracy`], [`BOOTSTRAP_REPS`]
//!    replicates, seed [`BOOTSTRAP_SEED`]): the states of one episode are correlated, so the
//!    episode is the unit that is resampled. Results without episode ids (written before they
//!    were recorded) fall back to one cluster per cell.

use super::format::{csv_field, md_cell, md_header, pct};
use super::Report;
use crate::cell::CellResult;
use crate::stats::{balanced_accuracy, bootstrap_balanced_accuracy};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// A class of a decision: (decision family, class index).
type ClassKey = (String, usize);

/// Bootstrap replicates per interval.
pub const BOOTSTRAP_REPS: usize = 2000;

/// Seed of the bootstrap (the report is deterministic).
pub const BOOTSTRAP_SEED: u64 = 0x0F16_0003;

/// Fig. 3's inputs: (key, label, variant whose predictions are used).
pub const FIG3_INPUTS: [(&str, &str, &str); 5] = [
    ("vision", "Vision only", "vision-only"),
    ("current-wrench", "Current wrench", "hire+current-wrench"),
    (
        "clock-only",
        "Clock only (mask and stamps, wrench zeroed)",
        "hire+clock-only",
    ),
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
    /// The decision family of a per-decision row; `None` for the task's bar (every family).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decision: Option<String>,
    /// Balanced accuracy (0..1).
    pub balanced_accuracy: f64,
    /// Lower end of the 95 % bootstrap interval over episodes (0..1).
    #[serde(default)]
    pub ci_lo: f64,
    /// Upper end of the 95 % bootstrap interval over episodes (0..1).
    #[serde(default)]
    pub ci_hi: f64,
    /// Predictions (aliased states).
    pub n: usize,
    /// Held-out episodes the states come from (clusters of the bootstrap).
    #[serde(default)]
    pub episodes: usize,
    /// Training seeds (cells) pooled.
    #[serde(default)]
    pub seeds: usize,
}

/// The row of the predictions of `variant` on `task` (`at_test`: those with the history
/// shuffled at test time), restricted to decision family `family` when given; `None`
/// without predictions.
pub fn alias_row(
    results: &[&CellResult],
    variant: &str,
    task: &str,
    at_test: bool,
    family: Option<&str>,
) -> Option<AliasRow> {
    // One cluster per (seed, held-out episode), stratified by seed.
    type Cluster = Vec<(ClassKey, Option<ClassKey>)>;
    let mut clusters: std::collections::BTreeMap<(u64, Option<u64>), Cluster> = Default::default();
    for r in results
        .iter()
        .filter(|r| r.cell.variant() == variant && r.cell.task == task)
    {
        let preds = if at_test {
            &r.decisions_shuffled_at_test
        } else {
            &r.decisions
        };
        for d in preds
            .iter()
            .filter(|d| family.is_none_or(|f| d.family() == f))
        {
            let f = d.family().to_string();
            clusters
                .entry((r.cell.seed, d.episode))
                .or_default()
                .push(((f.clone(), d.label), d.predicted.map(|p| (f, p))));
        }
    }
    let strat: Vec<(u64, Cluster)> = clusters.into_iter().map(|((s, _), c)| (s, c)).collect();
    let pairs: Cluster = strat.iter().flat_map(|(_, c)| c.clone()).collect();
    let b = balanced_accuracy(&pairs)?;
    let (lo, hi) =
        bootstrap_balanced_accuracy(&strat, 0.95, BOOTSTRAP_REPS, BOOTSTRAP_SEED).unwrap_or((b, b));
    let mut seeds: Vec<u64> = strat.iter().map(|(s, _)| *s).collect();
    seeds.dedup();
    Some(AliasRow {
        task: task.into(),
        input: String::new(),
        variant: variant.into(),
        decision: family.map(Into::into),
        balanced_accuracy: b,
        ci_lo: lo,
        ci_hi: hi,
        n: pairs.len(),
        episodes: strat.len(),
        seeds: seeds.len(),
    })
}

/// The decision families of `task` that `variant`'s predictions hold, sorted.
fn families(results: &[&CellResult], variant: &str, task: &str, at_test: bool) -> Vec<String> {
    let mut f: Vec<String> = results
        .iter()
        .filter(|r| r.cell.variant() == variant && r.cell.task == task)
        .flat_map(|r| {
            if at_test {
                r.decisions_shuffled_at_test.iter()
            } else {
                r.decisions.iter()
            }
        })
        .map(|d| d.family().to_string())
        .collect();
    f.sort();
    f.dedup();
    f
}

/// Per-family rows of every input that has the task's bar, in the bars' order.
pub(super) fn per_decision_rows(results: &[&CellResult], bars: &[AliasRow]) -> Vec<AliasRow> {
    let mut out = Vec::new();
    for bar in bars {
        let at_test = bar.input == FIG3_SHUFFLED_AT_TEST.0;
        for f in families(results, &bar.variant, &bar.task, at_test) {
            if let Some(mut r) = alias_row(results, &bar.variant, &bar.task, at_test, Some(&f)) {
                r.input = bar.input.clone();
                out.push(r);
            }
        }
    }
    out
}

/// The bars, task by task: the figure's inputs first, then every other variant.
pub(super) fn rows(
    results: &[&CellResult],
    variants: &[String],
    tasks: &[(String, Vec<String>)],
) -> Vec<AliasRow> {
    let mut fig3 = Vec::new();
    let mut push = |task: &str, input: &str, variant: &str, at_test: bool| {
        if let Some(mut r) = alias_row(results, variant, task, at_test, None) {
            r.input = input.into();
            fig3.push(r);
        }
    };
    for (task, _) in tasks {
        for (key, _, variant) in FIG3_INPUTS {
            push(task, key, variant, false);
        }
        let (key, _, variant) = FIG3_SHUFFLED_AT_TEST;
        push(task, key, variant, true);
        for v in variants {
            if FIG3_INPUTS.iter().any(|(_, _, fv)| fv == v) {
                continue;
            }
            push(task, v, v, false);
        }
    }
    fig3
}

/// The Markdown section.
pub(super) fn markdown(r: &Report, s: &mut String) {
    let _ = writeln!(
        s,
        "## Fig. 3 — balanced accuracy on aliased decision states\n"
    );
    let _ = writeln!(
        s,
        "Decisions decoded from the predicted action chunks (no auxiliary classifier); \
         balanced accuracy = mean per-class recall over every (decision family, class) of the \
         task, so chance is 50 %. [lo–hi]: 95 % bootstrap interval over held-out episodes \
         (stratified by seed); n = aliased states, ep. = episodes. The clock-only control sees \
         the history's mask and time stamps with every wrench zeroed: it must stay near \
         chance, or the history carries a clock. Plot: `fig3.png`.\n"
    );
    md_header(s, "Input (variant)", r.tasks.iter().map(|(t, _)| t.clone()));
    let mut inputs: Vec<(String, String)> = FIG3_INPUTS
        .iter()
        .chain(std::iter::once(&FIG3_SHUFFLED_AT_TEST))
        .map(|(k, l, v)| (k.to_string(), format!("{l} (`{v}`)")))
        .collect();
    for x in &r.fig3 {
        if !inputs.iter().any(|(k, _)| *k == x.input) {
            inputs.push((
                x.input.clone(),
                format!("{} (`{}`)", r.label(&x.variant), x.variant),
            ));
        }
    }
    for (key, label) in &inputs {
        let _ = write!(s, "| {label} |");
        for (t, _) in &r.tasks {
            let bar = r.fig3.iter().find(|x| x.input == *key && x.task == *t);
            md_cell(s, bar.map(cell_text));
        }
        s.push('\n');
    }
    s.push('\n');
    if r.fig3_decisions.is_empty() {
        return;
    }
    let _ = writeln!(s, "Per decision family:\n");
    md_header(
        s,
        "Task",
        ["Decision family", "Input (variant)", "Balanced accuracy"]
            .into_iter()
            .map(String::from),
    );
    for x in &r.fig3_decisions {
        let label = inputs
            .iter()
            .find(|(k, _)| *k == x.input)
            .map_or(x.variant.clone(), |(_, l)| l.clone());
        let _ = write!(
            s,
            "| {} | `{}` | {} |",
            x.task,
            x.decision.as_deref().unwrap_or(""),
            label
        );
        md_cell(s, Some(cell_text(x)));
        s.push('\n');
    }
    s.push('\n');
}

/// `83.3% (n = 120) [71.0–92.5], 20 ep.`
fn cell_text(x: &AliasRow) -> String {
    format!(
        "{}% (n = {}) [{}–{}], {} ep.",
        pct(x.balanced_accuracy),
        x.n,
        pct(x.ci_lo),
        pct(x.ci_hi),
        x.episodes
    )
}

/// `fig3.csv`: the task bars (`decision` = `all`), then the per-family rows.
pub(super) fn csv(r: &Report) -> String {
    let mut s = String::from(
        "task,input,variant,balanced_accuracy,n,ci_lo,ci_hi,episodes,seeds,decision\n",
    );
    for x in r.fig3.iter().chain(&r.fig3_decisions) {
        let _ = writeln!(
            s,
            "{},{},{},{:.6},{},{:.6},{:.6},{},{},{}",
            csv_field(&x.task),
            csv_field(&x.input),
            csv_field(&x.variant),
            x.balanced_accuracy,
            x.n,
            x.ci_lo,
            x.ci_hi,
            x.episodes,
            x.seeds,
            csv_field(x.decision.as_deref().unwrap_or("all"))
        );
    }
    s
}
