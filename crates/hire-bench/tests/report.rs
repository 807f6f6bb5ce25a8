//! Report tables carry the numbers of the cell results.

mod common;

use hire_bench::cell::{
    Cell, CellResult, DecisionPrediction, EpisodeResult, Provenance, Split, WrenchTrace,
};
use hire_bench::metrics;
use hire_bench::report::{self, Report};
use hire_core::dataset::StageOutcome;
use std::collections::BTreeMap;

fn stages(names: &[&str], reached: usize) -> Vec<StageOutcome> {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| StageOutcome {
            name: (*n).into(),
            success: i < reached,
            t: None,
        })
        .collect()
}

fn ep(
    names: &[&str],
    reached: usize,
    split: Split,
    object: Option<&str>,
    m: &[(&str, f64)],
) -> EpisodeResult {
    EpisodeResult {
        seed: 0,
        split,
        object: object.map(Into::into),
        stages: stages(names, reached),
        metrics: m
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect::<BTreeMap<_, _>>(),
        duration_s: 1.0,
    }
}

fn result(
    cell: Cell,
    episodes: Vec<EpisodeResult>,
    decisions: Vec<(usize, Option<usize>)>,
) -> CellResult {
    let mut r = CellResult::empty(&cell);
    r.episodes = episodes;
    r.decisions = decisions
        .into_iter()
        .map(|(label, predicted)| DecisionPrediction {
            decision: format!("{}.d", cell.task),
            label,
            predicted,
            ..Default::default()
        })
        .collect();
    r.wall_time_s = 2.5;
    r.provenance = Provenance {
        runner: "handmade".into(),
        profile: "quick".into(),
        commit: "abc123".into(),
        host: "box".into(),
        cores: 8,
        ..Provenance::default()
    };
    r
}

const LATCH: [&str; 3] = ["contact", "end-stop", "return"];

/// A seen latch rollout that reached `reached` stages, with its angular RMSE (°), radial RMSE
/// (mm) and contact retention (%).
fn latch_ep(reached: usize, [angular, radial, retention]: [f64; 3]) -> EpisodeResult {
    ep(
        &LATCH,
        reached,
        Split::Seen,
        None,
        &[
            (metrics::LATCH_ANGULAR_RMSE_DEG, angular),
            (metrics::LATCH_RADIAL_RMSE_MM, radial),
            (metrics::LATCH_CONTACT_RETENTION_PCT, retention),
        ],
    )
}
const TRANSPARENT: [&str; 2] = ["pick", "place"];

fn fixture() -> Vec<CellResult> {
    let hire_latch = result(
        Cell::new("hire", None, "latch", 0),
        vec![
            latch_ep(3, [10.0, 1.0, 95.0]),
            latch_ep(2, [20.0, 2.0, f64::NAN]),
            ep(&LATCH, 0, Split::Seen, None, &[]),
        ],
        // class 0: 2 of 3 right, class 1: 1 of 1 -> balanced 5/6.
        vec![(0, Some(0)), (0, Some(0)), (0, Some(1)), (1, Some(1))],
    );
    let hire_latch_s1 = result(
        Cell::new("hire", None, "latch", 1),
        vec![ep(
            &LATCH,
            1,
            Split::Seen,
            None,
            &[(metrics::LATCH_NORMAL_FORCE_RMSE_N, 2.5)],
        )],
        vec![],
    );
    let mut hire_tr = result(
        Cell::new("hire", None, "transparent", 0),
        vec![
            ep(&TRANSPARENT, 2, Split::Seen, None, &[]),
            ep(&TRANSPARENT, 2, Split::Unseen, Some("bottle"), &[]),
            ep(&TRANSPARENT, 1, Split::Unseen, Some("bottle"), &[]),
            ep(&TRANSPARENT, 2, Split::Unseen, Some("cup"), &[]),
        ],
        vec![],
    );
    let samples: Vec<hire_core::WrenchSample> = [
        (0.7, [9.0; 6]),
        (0.8, [0.0; 6]),
        (0.9, [3.0, 0.0, 4.0, 0.0, 0.0, 9.0]),
        (1.0, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        (1.1, [7.0; 6]),
    ]
    .iter()
    .map(|(t, w)| hire_core::WrenchSample {
        t: hire_core::Instant::from_secs_f64(*t),
        wrench: hire_core::Wrench::from_vector(
            hire_core::Frame::Tcp,
            hire_core::nalgebra::Vector6::from_row_slice(w),
        ),
    })
    .collect();
    let tr = WrenchTrace::tcp(
        "transparent.d",
        "after-contact",
        &samples,
        hire_core::Instant::from_secs_f64(1.0),
        0.25,
    );
    assert_eq!(tr.t_s.len(), 3, "only the 0.25 s before the decision");
    hire_tr.wrench_traces.push(tr);
    let vision = result(
        Cell::new("vision-only", None, "latch", 0),
        vec![
            ep(&LATCH, 1, Split::Seen, None, &[]),
            ep(&LATCH, 1, Split::Seen, None, &[]),
        ],
        // always predicts 0: balanced 50 %.
        vec![(0, Some(0)), (0, Some(0)), (1, Some(0)), (1, None)],
    );
    let nomani = result(
        Cell::new("hire", Some("no-manifold"), "latch", 0),
        vec![ep(
            &LATCH,
            3,
            Split::Seen,
            None,
            &[(metrics::LATCH_RADIAL_FORCE_P95_N, 7.0)],
        )],
        vec![],
    );
    vec![vision, hire_latch, hire_latch_s1, hire_tr, nomani]
}

#[test]
fn table_one_counts_stages_with_wilson_intervals() {
    let rs = fixture();
    let rep = Report::build(&rs, None, Default::default(), &order(), "c", "m");
    let row = |v: &str, t: &str, s: &str| {
        rep.table1
            .iter()
            .find(|r| r.variant == v && r.task == t && r.stage == s)
            .unwrap()
            .clone()
    };
    // hire latch: seeds 0 and 1 pooled: reached = [3, 2, 0, 1].
    let c = row("hire", "latch", "contact");
    assert_eq!((c.k, c.n), (3, 4));
    let e = row("hire", "latch", "end-stop");
    assert_eq!((e.k, e.n), (2, 4));
    let w = hire_bench::stats::wilson(2, 4, hire_bench::stats::Z95).unwrap();
    assert_eq!((e.lo, e.hi), (w.lo, w.hi));
    assert_eq!(row("hire", "latch", "return").k, 1);
    // Unseen rollouts are not in Table I.
    assert_eq!(
        (
            row("hire", "transparent", "pick").k,
            row("hire", "transparent", "pick").n
        ),
        (1, 1)
    );
    let md = rep.markdown();
    assert!(md.contains("| 3/4 (75.0%) [30.1–95.4] |"), "{md}");
    assert!(md.contains("2/4 (50.0%)"));
    assert!(rep
        .table1_csv()
        .contains("hire,hire,latch,end-stop,2,4,0.500000,"));
}

#[test]
fn fig_three_is_balanced_accuracy_per_task() {
    let rep = Report::build(&fixture(), None, Default::default(), &order(), "c", "m");
    let bar = |input: &str| {
        rep.fig3
            .iter()
            .find(|r| r.task == "latch" && r.input == input)
            .unwrap()
            .clone()
    };
    assert!((bar("ordered-history").balanced_accuracy - 5.0 / 6.0).abs() < 1e-12);
    assert_eq!(bar("ordered-history").n, 4);
    assert!((bar("vision").balanced_accuracy - 0.5).abs() < 1e-12);
    assert!(
        rep.fig3.iter().all(|r| r.input != "current-wrench"),
        "no such cells, no bar"
    );
    let csv = rep.fig3_csv();
    assert!(
        csv.contains("latch,ordered-history,hire,0.833333,4"),
        "{csv}"
    );
    assert!(rep.markdown().contains("83.3% (n = 4)"));
    assert!(
        rep.fig3.iter().all(|r| r.input != "shuffled-at-test"),
        "no shuffled-at-test predictions, no bar"
    );
}

#[test]
fn fig_three_reports_the_ordered_model_shuffled_at_test() {
    let mut cells = fixture();
    let hire = cells
        .iter_mut()
        .find(|c| c.cell.variant() == "hire" && c.cell.task == "latch" && c.cell.seed == 0)
        .unwrap();
    // class 0: 1 of 2 right, class 1: 0 of 2 -> balanced 1/4.
    hire.decisions_shuffled_at_test = [(0, Some(0)), (0, Some(1)), (1, Some(0)), (1, None)]
        .into_iter()
        .map(|(label, predicted)| DecisionPrediction {
            decision: "latch.d".into(),
            label,
            predicted,
            ..Default::default()
        })
        .collect();
    let rep = Report::build(&cells, None, Default::default(), &order(), "c", "m");
    let bar = rep
        .fig3
        .iter()
        .find(|r| r.task == "latch" && r.input == "shuffled-at-test")
        .expect("a shuffled-at-test bar");
    assert_eq!(bar.variant, "hire");
    assert!((bar.balanced_accuracy - 0.25).abs() < 1e-12, "{bar:?}");
    assert_eq!(bar.n, 4);
    // The ordered bar still uses the unperturbed predictions.
    let ordered = rep
        .fig3
        .iter()
        .find(|r| r.task == "latch" && r.input == "ordered-history")
        .unwrap();
    assert!((ordered.balanced_accuracy - 5.0 / 6.0).abs() < 1e-12);
    let md = rep.markdown();
    let row = md
        .lines()
        .find(|l| l.starts_with("| Ordered model, history shuffled at test (`hire`) |"))
        .expect("a markdown row");
    assert!(row.contains("25.0% (n = 4)"), "{row}");
}

#[test]
fn table_two_converts_units_and_counts_rollouts() {
    let rep = Report::build(&fixture(), None, Default::default(), &order(), "c", "m");
    let hire = rep.table2.iter().find(|r| r.variant == "hire").unwrap();
    let (ang, n_ang) = hire.values[0];
    assert!((ang.unwrap() - 15.0).abs() < 1e-9, "mean of 10° and 20°");
    assert_eq!(n_ang, 2);
    assert!((hire.values[1].0.unwrap() - 1.5).abs() < 1e-9, "mm");
    assert!(
        (hire.values[2].0.unwrap() - 2.5).abs() < 1e-9,
        "from seed 1"
    );
    assert_eq!(hire.values[3], (None, 0));
    assert_eq!(
        hire.values[4],
        (Some(95.0), 1),
        "a NaN metric is undefined, not counted"
    );
    let nm = rep
        .table2
        .iter()
        .find(|r| r.variant == "hire+no-manifold")
        .unwrap();
    assert_eq!(nm.values[3], (Some(7.0), 1));
    let md = rep.markdown();
    assert!(
        md.contains("15.00 (n = 2)") && md.contains("95.00 (n = 1)") && md.contains("7.00 (n = 1)"),
        "{md}"
    );
    assert!(
        rep.table2.iter().all(|r| r.variant != "vision-only"),
        "no metrics, no row"
    );
}

#[test]
fn table_three_counts_unseen_objects() {
    let rep = Report::build(&fixture(), None, Default::default(), &order(), "c", "m");
    assert_eq!(rep.table3.len(), 1);
    let r = &rep.table3[0];
    assert_eq!(
        r.objects,
        vec![("bottle".into(), 1, 2), ("cup".into(), 1, 1)]
    );
    assert_eq!((r.k, r.n), (2, 3));
    assert!(rep.table3_csv().contains("hire,hire,overall,2,3"));
    assert!(rep.markdown().contains("| hire | 1/2 | 1/1 | 2/3 ["));
}

#[test]
fn report_states_provenance_and_missing_cells() {
    let rs = fixture();
    let plan = hire_bench::matrix::Plan::new(
        "quick",
        &["hire".into()],
        &[],
        &["latch".into(), "connector".into()],
        &[0],
    );
    let rep = Report::build(
        &rs,
        Some(&plan),
        Default::default(),
        &order(),
        "deadbeef",
        "here (3 cores)",
    );
    assert_eq!(
        rep.meta.missing_cells,
        vec!["hire__connector__s0".to_string()]
    );
    assert_eq!(rep.meta.seeds, vec![0, 1]);
    assert!((rep.meta.total_cell_wall_s - 12.5).abs() < 1e-12);
    let md = rep.markdown();
    for s in [
        "Profile: quick",
        "Seeds: 0, 1",
        "abc123",
        "box (8 cores)",
        "deadbeef",
        "here (3 cores)",
        "hire__connector__s0",
    ] {
        assert!(md.contains(s), "missing `{s}` in\n{md}");
    }
    assert!(!md.contains("SYNTHETIC"));
}

#[test]
fn fig_five_summarizes_traces_and_files_are_written() {
    let tmp = tempfile::tempdir().unwrap();
    let rs = fixture();
    for r in &rs {
        let p = hire_bench::matrix::cell_path(tmp.path(), &r.cell);
        hire_bench::matrix::write_atomic(&p, &serde_json::to_vec(r).unwrap()).unwrap();
    }
    let exp = hire_bench::config::Experiment::new(common::configs_dir());
    let out = tmp.path().join("report");
    let (rep, files) = report::write_report(tmp.path(), &out, Some(&exp)).unwrap();
    assert_eq!(rep.fig5.len(), 1);
    assert!(
        (rep.fig5[0].peak_force_n - 5.0).abs() < 1e-12
            && (rep.fig5[0].peak_t_s + 0.1).abs() < 1e-12
    );
    assert_eq!(
        rep.label("hire"),
        "HIRE (Ours)",
        "display names come from the configs"
    );
    for name in [
        "report.md",
        "table1.csv",
        "fig3.csv",
        "table2.csv",
        "table3.csv",
        "fig5.csv",
        "report.json",
        "fig3.png",
        "fig5.png",
    ] {
        let p = out.join(name);
        assert!(files.contains(&p), "{name} not listed");
        assert!(std::fs::metadata(&p).unwrap().len() > 0, "{name} empty");
    }
    for png in ["fig3.png", "fig5.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
    }
    let json: Report =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(json, rep);
}

#[test]
fn the_embedded_font_renders_text() {
    let ink = report::plot::text_ink("Fig. 3 balanced accuracy", 320, 40).unwrap();
    assert!(ink > 100, "only {ink} dark pixels: text did not render");
    assert_eq!(report::plot::text_ink("", 320, 40).unwrap(), 0);
}

/// The table order of the repository's configs.
fn order() -> hire_bench::report::Order {
    hire_bench::report::Order::from_configs(&hire_bench::config::Experiment::new(
        common::configs_dir(),
    ))
    .unwrap()
}
