//! Shipped weights: packing a finished cell, the manifest's hash check, evaluation of the
//! matching ones, and clear errors for what is not a shipped checkpoint.

mod common;

use hire_bench::cell::{Cell, CellResult, EpisodeResult, Split};
use hire_bench::config::{Experiment, MethodConfig, Profile};
use hire_bench::matrix::{self, MatrixOptions};
use hire_bench::pipeline::Evaluator;
use hire_bench::weights::{self, Manifest, MANIFEST};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

fn exp() -> Experiment {
    Experiment::new(common::configs_dir())
}

/// A finished cell in a matrix output dir: its result (with `hash`) and a checkpoint with
/// model, config and optimizer files.
fn finished_cell(results: &Path, cell: &Cell, hash: Option<&str>) {
    let mut r = CellResult::empty(cell);
    r.wall_time_s = 12.5;
    r.provenance.profile = "standard".into();
    r.provenance.commit = "abc123".into();
    r.provenance.config_hash = hash.map(Into::into);
    r.provenance.profile_hash = Some("ffff".into());
    r.provenance.command = Some("hire-bench --profile standard matrix --seed 0".into());
    let json = serde_json::to_string(&r).unwrap();
    matrix::write_atomic(&matrix::cell_path(results, cell), json.as_bytes()).unwrap();
    let ck = results.join("work/checkpoints").join(cell.id());
    std::fs::create_dir_all(ck.join("isr")).unwrap();
    std::fs::write(ck.join("isr/model.safetensors"), b"weights").unwrap();
    std::fs::write(ck.join("isr/config.toml"), b"x = 1").unwrap();
    std::fs::write(ck.join("isr/optimizer.safetensors"), b"moments!").unwrap();
    std::fs::write(ck.join(".done"), b"").unwrap();
}

/// An evaluator that counts its calls and returns one seen rollout.
struct Counting(AtomicUsize);

impl Evaluator for Counting {
    fn eval(
        &self,
        cell: &Cell,
        _: &MethodConfig,
        profile: &Profile,
        checkpoint: &Path,
    ) -> hire_bench::Result<CellResult> {
        assert!(
            checkpoint.join(MANIFEST).exists(),
            "evaluates the shipped dir"
        );
        self.0.fetch_add(1, Ordering::Relaxed);
        let mut r = CellResult::empty(cell);
        r.episodes = (0..profile.rollouts_per_task)
            .map(|i| EpisodeResult {
                seed: 1_000_000 + i as u64,
                split: Split::Seen,
                object: None,
                stages: vec![],
                metrics: Default::default(),
                duration_s: 1.0,
            })
            .collect();
        Ok(r)
    }
}

#[test]
fn a_packed_cell_ships_without_optimizer_state_and_names_its_origin() {
    let tmp = tempfile::tempdir().unwrap();
    let (results, root) = (tmp.path().join("out"), tmp.path().join("weights"));
    let cell = Cell::new("hire", None, "latch", 0);
    finished_cell(&results, &cell, Some("0123456789abcdef"));
    let dir = weights::pack(&results, &cell, &root, "hire-bench weights pack …").unwrap();
    assert_eq!(dir, root.join("hire/latch"));
    assert!(dir.join("isr/model.safetensors").exists() && dir.join("isr/config.toml").exists());
    assert!(!dir.join("isr/optimizer.safetensors").exists() && !dir.join(".done").exists());
    let m: Manifest =
        toml::from_str(&std::fs::read_to_string(dir.join(MANIFEST)).unwrap()).unwrap();
    assert_eq!(
        (
            m.method.as_str(),
            m.task.as_str(),
            m.seed,
            m.config_hash.as_str()
        ),
        ("hire", "latch", 0, "0123456789abcdef")
    );
    assert_eq!(
        (m.profile.as_str(), m.commit.as_str()),
        ("standard", "abc123")
    );
    // The command that trained it (recorded by the matrix) and the one that packed it.
    assert_eq!(
        (m.trained_by.as_deref(), m.command.as_str()),
        (
            Some("hire-bench --profile standard matrix --seed 0"),
            "hire-bench weights pack …"
        )
    );
    assert_eq!(m.files.get("isr/model.safetensors"), Some(&7));
    assert_eq!(m.files.len(), 2);
    // Packing again replaces the dir and leaves no temporary dirs.
    weights::pack(&results, &cell, &root, "again").unwrap();
    let names: Vec<String> = std::fs::read_dir(root.join("hire"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert_eq!(names, ["latch"]);
    assert_eq!(weights::list(&root).unwrap().len(), 1);
}

#[test]
fn unhashed_or_unfinished_cells_are_not_packed() {
    let tmp = tempfile::tempdir().unwrap();
    let (results, root) = (tmp.path().join("out"), tmp.path().join("weights"));
    let old = Cell::new("hire", None, "latch", 0);
    finished_cell(&results, &old, None);
    let e = weights::pack(&results, &old, &root, "c")
        .unwrap_err()
        .to_string();
    assert!(e.contains("no config hash") && e.contains("rerun"), "{e}");
    let busy = Cell::new("hire", None, "connector", 0);
    finished_cell(&results, &busy, Some("aa"));
    std::fs::remove_file(
        results
            .join("work/checkpoints")
            .join(busy.id())
            .join(".done"),
    )
    .unwrap();
    let e = weights::pack(&results, &busy, &root, "c")
        .unwrap_err()
        .to_string();
    assert!(e.contains(".done"), "{e}");
    assert!(weights::list(&root).unwrap().is_empty());
}

#[test]
fn matching_weights_are_evaluated_and_stale_ones_skipped_with_the_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let (results, root) = (tmp.path().join("out"), tmp.path().join("weights"));
    let e = exp();
    let hash = |m: &str| hire_bench::provenance::method_hash(&e.method(m, None).unwrap());
    let fresh = Cell::new("hire", None, "latch", 0);
    let stale = Cell::new("vision-only", None, "latch", 0);
    finished_cell(&results, &fresh, Some(&hash("hire")));
    finished_cell(&results, &stale, Some("0000000000000000"));
    weights::pack(&results, &fresh, &root, "c").unwrap();
    weights::pack(&results, &stale, &root, "c").unwrap();
    let listed = weights::list(&root).unwrap();
    assert_eq!(listed.len(), 2);
    let why = listed[1].stale(&e).unwrap();
    assert!(
        why.contains("0000000000000000") && why.contains(&hash("vision-only")),
        "{why}"
    );
    assert_eq!(listed[0].stale(&e), None);

    let out = tmp.path().join("shipped");
    let evals = Box::new(Counting(AtomicUsize::new(0)));
    let s = weights::eval_shipped(&e, &root, &out, 3, evals, &MatrixOptions::new(&out)).unwrap();
    assert_eq!(s.skipped.len(), 1);
    assert_eq!(s.skipped[0].0, stale.id());
    let m = s.matrix.unwrap();
    assert_eq!((m.ran, m.failed.len()), (1, 0));
    let r = matrix::load_results(&out).unwrap();
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].episodes.len(), 3);
    assert_eq!(r[0].provenance.runner, "shipped-weights");
    assert_eq!(r[0].provenance.config_hash, Some(hash("hire")));
    // Resumable: a second call evaluates nothing again.
    let evals = Box::new(Counting(AtomicUsize::new(0)));
    let again =
        weights::eval_shipped(&e, &root, &out, 3, evals, &MatrixOptions::new(&out)).unwrap();
    assert_eq!(again.matrix.unwrap().skipped, 1);
    // No weights dir at all: nothing to do, no error.
    let none = weights::eval_shipped(
        &e,
        &tmp.path().join("nowhere"),
        &out,
        3,
        Box::new(Counting(AtomicUsize::new(0))),
        &MatrixOptions::new(&out),
    )
    .unwrap();
    assert!(none.matrix.is_none() && none.skipped.is_empty());
}

#[test]
fn a_bad_manifest_is_an_error_naming_its_file() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("weights");
    let dir = root.join("hire/latch");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(MANIFEST), "format = 3").unwrap();
    let e = weights::list(&root).unwrap_err().to_string();
    assert!(
        e.contains("hire/latch/MANIFEST.toml") && e.contains("repack"),
        "{e}"
    );
    // A manifest in another cell's dir.
    let (results, other) = (tmp.path().join("out"), tmp.path().join("other"));
    let cell = Cell::new("hire", None, "connector", 0);
    finished_cell(&results, &cell, Some("aa"));
    weights::pack(&results, &cell, &other, "c").unwrap();
    std::fs::copy(
        other.join("hire/connector").join(MANIFEST),
        dir.join(MANIFEST),
    )
    .unwrap();
    let e = weights::list(&root).unwrap_err().to_string();
    assert!(
        e.contains("hire__connector__s0") && e.contains("move it"),
        "{e}"
    );
}

#[test]
fn corrupted_manifests_and_results_give_errors_naming_the_file_never_a_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let (results, root) = (tmp.path().join("out"), tmp.path().join("weights"));
    let cell = Cell::new("hire", None, "latch", 0);
    finished_cell(&results, &cell, Some("0123456789abcdef"));
    weights::pack(&results, &cell, &root, "c").unwrap();
    let manifest = root.join("hire/latch").join(MANIFEST);
    let t = hire_core::testing::check_reader(&manifest, 0..60, || weights::list(&root));
    assert!(t.errors >= 30, "{t:?}");
    let result = matrix::cell_path(&results, &cell);
    let t = hire_core::testing::check_reader(&result, 0..60, || matrix::load_results(&results));
    assert!(t.errors >= 30, "{t:?}");
    let plan = results.join("plan.json");
    let p = hire_bench::matrix::Plan::new("quick", &["hire".into()], &[], &["latch".into()], &[0]);
    std::fs::write(&plan, serde_json::to_vec(&p).unwrap()).unwrap();
    let t = hire_core::testing::check_reader(&plan, 0..60, || matrix::read_plan(&results));
    assert!(t.errors >= 30, "{t:?}");
}

/// The repository's own `weights/`: every shipped checkpoint was trained under the config that
/// `configs/` describes now (a config change that alters a shipped method must retrain and
/// repack it, or `hire-bench run` silently stops showing it), and holds the files its manifest
/// lists, at their sizes.
#[test]
fn the_repositorys_shipped_weights_match_the_configs_and_their_manifests() {
    let e = exp();
    let root = common::configs_dir().parent().unwrap().join("weights");
    for s in weights::list(&root).unwrap() {
        let m = &s.manifest;
        assert_eq!(s.stale(&e), None, "{}", s.dir.display());
        assert!(!m.files.is_empty(), "{}", s.dir.display());
        for (file, bytes) in &m.files {
            let len = std::fs::metadata(s.dir.join(file)).map(|f| f.len());
            assert_eq!(len.ok(), Some(*bytes), "{} {file}", s.dir.display());
        }
    }
}
