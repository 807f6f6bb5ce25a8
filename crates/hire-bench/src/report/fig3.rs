//! Fig. 3 — balanced accuracy on aliased decision states: the cells' decision predictions →
//! one [`AliasRow`] per (task, input) → Markdown section, `fig3.csv` (and `fig3.png` through
//! [`super::plot::fig3`]).
//!
//! The four inputs are [`FIG3_INPUTS`] (vision = `vision-only`, current wrench =
//! `hire+current-wrench`, shuffled history = `hire+shuffled-history`, ordered history =
//! `hire`), then [`FIG3_SHUFFLED_AT_TEST`], then every other variant with predictions. Every
//! class of every decision of the task weighs the same
//! ([`crate::stats::balanced_accuracy`]).

use super::format::{csv_field, md_cell, md_header, pct};
use super::Report;
use crate::cell::CellResult;
use crate::stats::balanced_accuracy;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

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

/// Balanced accuracy and count of the predictions of `variant` on `task` (`at_test`: those
/// with the history shuffled at test time); `None` without predictions.
fn alias_of(
    results: &[&CellResult],
    variant: &str,
    task: &str,
    at_test: bool,
) -> Option<(f64, usize)> {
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
}

/// The bars, task by task: the figure's inputs first, then every other variant.
pub(super) fn rows(
    results: &[&CellResult],
    variants: &[String],
    tasks: &[(String, Vec<String>)],
) -> Vec<AliasRow> {
    let mut fig3 = Vec::new();
    let mut push = |task: &str, input: &str, variant: &str, at_test: bool| {
        if let Some((b, n)) = alias_of(results, variant, task, at_test) {
            fig3.push(AliasRow {
                task: task.into(),
                input: input.into(),
                variant: variant.into(),
                balanced_accuracy: b,
                n,
            });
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
         balanced accuracy = mean per-class recall over all classes of the task's decisions. \
         Plot: `fig3.png`.\n"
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
            md_cell(
                s,
                bar.map(|x| format!("{}% (n = {})", pct(x.balanced_accuracy), x.n)),
            );
        }
        s.push('\n');
    }
    s.push('\n');
}

/// `fig3.csv`.
pub(super) fn csv(r: &Report) -> String {
    let mut s = String::from("task,input,variant,balanced_accuracy,n\n");
    for x in &r.fig3 {
        let _ = writeln!(
            s,
            "{},{},{},{:.6},{}",
            csv_field(&x.task),
            csv_field(&x.input),
            csv_field(&x.variant),
            x.balanced_accuracy,
            x.n
        );
    }
    s
}
