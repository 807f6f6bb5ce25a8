//! The matrix: sharding + merge equals one run; interrupted runs resume only missing cells.

mod common;

use common::*;
use hire_bench::matrix::{self, run_matrix, ShardSpec};
use hire_bench::report::Report;
use hire_bench::synthetic::SyntheticRunner;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// A temporary dir, the tiny plan, and `<tmp>/out` for its results.
fn scratch_out() -> (tempfile::TempDir, matrix::Plan, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    (tmp, tiny_plan(), out)
}

/// The failed-cell files under `out`.
fn failed_files(out: &Path) -> usize {
    std::fs::read_dir(out.join(matrix::FAILED_DIR))
        .unwrap()
        .count()
}

#[test]
fn two_shards_plus_merge_equal_one_unsharded_run() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = tiny_plan();
    let runner = SyntheticRunner::new(tiny_profile());
    let full = tmp.path().join("full");
    let s = run_matrix(&plan, &runner, &opts(&full, 2)).unwrap();
    assert_eq!((s.planned, s.in_shard, s.ran, s.skipped), (12, 12, 12, 0));
    assert!(s.failed.is_empty());

    let mut shard_dirs = Vec::new();
    let mut seen = BTreeSet::new();
    for i in 0..2 {
        let dir = tmp.path().join(format!("shard{i}"));
        let mut o = opts(&dir, 2);
        o.shard = Some(ShardSpec::parse(&format!("{i}/2")).unwrap());
        let s = run_matrix(&plan, &runner, &o).unwrap();
        assert_eq!(s.in_shard, 6, "round robin splits 12 cells 6/6");
        assert_eq!(s.ran, 6);
        for r in matrix::load_results(&dir).unwrap() {
            assert!(
                seen.insert(r.cell.id()),
                "cell {} in two shards",
                r.cell.id()
            );
        }
        shard_dirs.push(dir);
    }
    assert_eq!(seen.len(), 12);

    let merged = tmp.path().join("merged");
    let m = matrix::merge(&shard_dirs, &merged).unwrap();
    assert_eq!((m.inputs, m.copied, m.identical), (2, 12, 0));
    assert_eq!(outcomes(&merged), outcomes(&full));
    assert_eq!(matrix::read_plan(&merged).unwrap(), Some(plan.clone()));

    // The reports agree too.
    let rep = |dir: &Path| {
        let rs = matrix::load_results(dir).unwrap();
        Report::build(
            &rs,
            matrix::read_plan(dir).unwrap().as_ref(),
            Default::default(),
            &order(),
            "c",
            "m",
        )
    };
    let (a, b) = (rep(&full), rep(&merged));
    assert_eq!(a.table1_csv(), b.table1_csv());
    assert_eq!(a.fig3_csv(), b.fig3_csv());
    assert_eq!(a.table2_csv(), b.table2_csv());
    assert_eq!(a.table3_csv(), b.table3_csv());
    assert!(a.meta.missing_cells.is_empty() && b.meta.missing_cells.is_empty());

    // Merging again is idempotent; a conflicting result is refused.
    let again = matrix::merge(&shard_dirs, &merged).unwrap();
    assert_eq!((again.copied, again.identical), (0, 12));
    let victim = matrix::load_results(&shard_dirs[0]).unwrap().remove(0);
    let mut bad = victim.clone();
    bad.episodes.pop();
    let p = matrix::cell_path(&shard_dirs[0], &bad.cell);
    std::fs::write(&p, serde_json::to_vec(&bad).unwrap()).unwrap();
    let err = matrix::merge(&shard_dirs, &merged).unwrap_err().to_string();
    assert!(
        err.contains("two different results") && err.contains(&bad.cell.id()),
        "{err}"
    );
}

#[test]
fn every_shard_count_covers_each_cell_once() {
    let plan = hire_bench::matrix::Plan::new(
        "quick",
        &["a".into(), "b".into(), "c".into()],
        &["x".into()],
        &["transparent".into(), "connector".into(), "latch".into()],
        &[0, 1, 2],
    );
    let all: Vec<String> = plan.cells().iter().map(|c| c.id()).collect();
    assert_eq!(all.len(), 36);
    for n in 1..=7 {
        let mut got: Vec<String> = (0..n)
            .flat_map(|i| plan.shard_cells(Some(ShardSpec::new(i, n).unwrap())))
            .map(|c| c.id())
            .collect();
        got.sort();
        let mut want = all.clone();
        want.sort();
        assert_eq!(got, want, "{n} shards");
    }
}

#[test]
fn an_interrupted_run_resumes_only_the_missing_cells() {
    let (tmp, plan, out) = scratch_out();
    // First run: the runner "dies" after 5 cells; the rest fail.
    let first = Counting::new(Some(5), false);
    let s = run_matrix(&plan, &first, &opts(&out, 2)).unwrap();
    assert_eq!(s.ran, 5);
    assert_eq!(s.failed.len(), 7);
    assert_eq!(matrix::load_results(&out).unwrap().len(), 5);
    assert_eq!(failed_files(&out), 7);

    // Debris a killed writer could leave: a temp file and a truncated result.
    std::fs::write(out.join("cells/.tmp-deadbeef"), b"{\"cell\":").unwrap();
    let done = matrix::load_results(&out).unwrap();
    let truncated = matrix::cell_path(&out, &done[0].cell);
    let text = std::fs::read(&truncated).unwrap();
    std::fs::write(&truncated, &text[..text.len() / 2]).unwrap();

    // Second run: only the 7 failed cells and the truncated one run.
    let second = Counting::new(None, false);
    let s = run_matrix(&plan, &second, &opts(&out, 2)).unwrap();
    assert_eq!(second.count(), 8);
    assert_eq!((s.ran, s.skipped), (8, 4));
    assert!(s.failed.is_empty());
    assert_eq!(failed_files(&out), 0);

    // Third run: nothing to do.
    let third = Counting::new(None, false);
    let s = run_matrix(&plan, &third, &opts(&out, 2)).unwrap();
    assert_eq!((third.count(), s.ran, s.skipped), (0, 0, 12));

    // Same outcome as a clean run.
    let clean = tmp.path().join("clean");
    run_matrix(
        &plan,
        &SyntheticRunner::new(tiny_profile()),
        &opts(&clean, 1),
    )
    .unwrap();
    assert_eq!(outcomes(&out), outcomes(&clean));
}

#[test]
fn a_crash_mid_matrix_leaves_complete_results_and_a_rerun_finishes() {
    let (_tmp, plan, out) = scratch_out();
    let crashing = Counting::new(Some(3), true);
    let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_matrix(&plan, &crashing, &opts(&out, 1))
    }));
    assert!(caught.is_err(), "the crash propagates");
    let done = matrix::load_results(&out).unwrap().len();
    assert_eq!(done, 3, "cells finished before the crash are on disk");
    let rerun = Counting::new(None, false);
    let s = run_matrix(&plan, &rerun, &opts(&out, 2)).unwrap();
    assert_eq!(rerun.count(), 12 - done);
    assert_eq!(s.skipped, done);
    assert_eq!(matrix::load_results(&out).unwrap().len(), 12);
}

#[test]
fn an_output_dir_of_another_profile_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let runner = SyntheticRunner::new(tiny_profile());
    run_matrix(&tiny_plan(), &runner, &opts(tmp.path(), 1)).unwrap();
    let mut other = tiny_plan();
    other.profile = "paper".into();
    let err = run_matrix(&other, &runner, &opts(tmp.path(), 1))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("profile `quick`") && err.contains("paper"),
        "{err}"
    );
}

#[test]
fn shard_specs_from_flags_and_schedulers() {
    assert_eq!(
        ShardSpec::parse("1/4").unwrap(),
        ShardSpec { index: 1, count: 4 }
    );
    for bad in ["4/4", "1", "a/2", "0/0", "-1/2"] {
        assert!(ShardSpec::parse(bad).is_err(), "{bad}");
    }
    let env = |pairs: &'static [(&'static str, &'static str)]| {
        move |k: &str| {
            pairs
                .iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    };
    let slurm = env(&[
        ("SLURM_ARRAY_TASK_ID", "3"),
        ("SLURM_ARRAY_TASK_COUNT", "4"),
    ]);
    assert_eq!(
        ShardSpec::from_env_with(slurm, None).unwrap(),
        Some(ShardSpec { index: 3, count: 4 })
    );
    let offset = env(&[
        ("SLURM_ARRAY_TASK_ID", "11"),
        ("SLURM_ARRAY_TASK_MIN", "10"),
        ("SLURM_ARRAY_TASK_COUNT", "2"),
    ]);
    assert_eq!(
        ShardSpec::from_env_with(offset, None).unwrap(),
        Some(ShardSpec { index: 1, count: 2 })
    );
    let k8s = env(&[("JOB_COMPLETION_INDEX", "2")]);
    assert_eq!(
        ShardSpec::from_env_with(k8s, Some(3)).unwrap(),
        Some(ShardSpec { index: 2, count: 3 })
    );
    let err = ShardSpec::from_env_with(env(&[("JOB_COMPLETION_INDEX", "2")]), None).unwrap_err();
    assert!(err.to_string().contains("--shard-count"), "{err}");
    assert!(ShardSpec::from_env_with(env(&[("JOB_COMPLETION_INDEX", "3")]), Some(3)).is_err());
    assert_eq!(ShardSpec::from_env_with(env(&[]), None).unwrap(), None);
}

#[test]
fn atomic_writes_leave_no_temporary_files() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("a/b.json");
    matrix::write_atomic(&p, b"one").unwrap();
    matrix::write_atomic(&p, b"two").unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), b"two");
    let names: Vec<_> = std::fs::read_dir(tmp.path().join("a"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

/// A runner whose results hold NaN (an undefined metric, a sensor dropout in a trace).
struct WithNan(SyntheticRunner);

impl hire_bench::cell::CellRunner for WithNan {
    fn name(&self) -> &str {
        "synthetic"
    }
    fn run(
        &self,
        cell: &hire_bench::cell::Cell,
    ) -> hire_bench::Result<hire_bench::cell::CellResult> {
        let mut r = self.0.run(cell)?;
        r.episodes[0]
            .metrics
            .insert("latch.contact_retention_pct".into(), f64::NAN);
        r.episodes[0].metrics.insert("ok".into(), 1.0);
        if let Some(tr) = r.wrench_traces.first_mut() {
            tr.values[3][2] = f64::NAN;
        }
        Ok(r)
    }
}

#[test]
fn non_finite_values_do_not_break_result_files() {
    let tmp = tempfile::tempdir().unwrap();
    let plan =
        hire_bench::matrix::Plan::new("quick", &["hire".into()], &[], &["latch".into()], &[0]);
    let s = run_matrix(
        &plan,
        &WithNan(SyntheticRunner::new(tiny_profile())),
        &opts(tmp.path(), 1),
    )
    .unwrap();
    assert_eq!(s.ran, 1);
    let r = matrix::load_results(tmp.path()).unwrap().remove(0);
    assert!(!r.episodes[0]
        .metrics
        .contains_key("latch.contact_retention_pct"));
    assert_eq!(r.episodes[0].metrics.get("ok"), Some(&1.0));
    let tr = &r.wrench_traces[0];
    assert_eq!(tr.values.len(), 99, "the NaN sample is dropped");
    assert_eq!(tr.t_s.len(), 99);
    // A rerun treats it as finished.
    let again = run_matrix(
        &plan,
        &SyntheticRunner::new(tiny_profile()),
        &opts(tmp.path(), 1),
    )
    .unwrap();
    assert_eq!(again.skipped, 1);
}

/// The table order of the repository's configs.
fn order() -> hire_bench::report::Order {
    hire_bench::report::Order::from_configs(&hire_bench::config::Experiment::new(
        common::configs_dir(),
    ))
    .unwrap()
}

/// A synthetic runner that stamps every cell with the given method-config hash.
struct Stamped(SyntheticRunner, &'static str);

impl hire_bench::cell::CellRunner for Stamped {
    fn name(&self) -> &str {
        "synthetic"
    }
    fn run(
        &self,
        cell: &hire_bench::cell::Cell,
    ) -> hire_bench::Result<hire_bench::cell::CellResult> {
        self.0.run(cell)
    }
    fn stamp(
        &self,
        cell: &hire_bench::cell::Cell,
    ) -> hire_bench::Result<hire_bench::cell::CellStamp> {
        Ok(hire_bench::cell::CellStamp {
            config_hash: Some(self.1.into()),
            profile_hash: Some("p0".into()),
            seeds: [("demos".to_string(), cell.seed)].into(),
        })
    }
}

#[test]
fn a_cell_made_under_another_config_is_neither_resumed_nor_pooled() {
    let tmp = tempfile::tempdir().unwrap();
    let plan =
        hire_bench::matrix::Plan::new("quick", &["hire".into()], &[], &["latch".into()], &[0, 1]);
    let old = Stamped(SyntheticRunner::new(tiny_profile()), "aaaa");
    run_matrix(&plan, &old, &opts(tmp.path(), 1)).unwrap();
    let r = matrix::load_results(tmp.path()).unwrap();
    assert_eq!(r[1].provenance.config_hash.as_deref(), Some("aaaa"));
    assert_eq!(r[1].provenance.seeds.get("demos"), Some(&1));
    // The command line that ran it (here the test binary's).
    assert!(r[1]
        .provenance
        .command
        .as_deref()
        .is_some_and(|c| !c.is_empty()));
    // Same hash: finished. Another hash: the matrix refuses, naming both hashes.
    assert_eq!(
        run_matrix(&plan, &old, &opts(tmp.path(), 1))
            .unwrap()
            .skipped,
        2
    );
    let new = Stamped(SyntheticRunner::new(tiny_profile()), "bbbb");
    let err = run_matrix(&plan, &new, &opts(tmp.path(), 1))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("aaaa") && err.contains("bbbb") && err.contains("--out"),
        "{err}"
    );
    // A hand-mixed dir (seed 1 redone under the new config): the report refuses to pool.
    std::fs::remove_file(tmp.path().join("cells/hire__latch__s1.json")).unwrap();
    let one =
        hire_bench::matrix::Plan::new("quick", &["hire".into()], &[], &["latch".into()], &[1]);
    run_matrix(&one, &new, &opts(tmp.path(), 1)).unwrap();
    let err = hire_bench::report::write_report(tmp.path(), &tmp.path().join("report"), None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("hire__latch__s0")
            && err.contains("hire__latch__s1")
            && err.contains("pooled"),
        "{err}"
    );
    // Results without hashes (older files) are not compared.
    let plain = tempfile::tempdir().unwrap();
    run_matrix(
        &plan,
        &SyntheticRunner::new(tiny_profile()),
        &opts(plain.path(), 1),
    )
    .unwrap();
    assert_eq!(
        run_matrix(&plan, &new, &opts(plain.path(), 1))
            .unwrap()
            .skipped,
        2
    );
}
