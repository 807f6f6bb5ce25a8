//! The pipeline runner with fake parts: demos are made once per (task, seed) and shared by all
//! methods, checkpoints once per cell, both reused by a rerun; missing parts are clear errors.

mod common;

use hire_bench::cell::{Cell, CellResult, CellRunner};
use hire_bench::config::{Experiment, MethodConfig, Profile};
use hire_bench::matrix::{run_matrix, Plan};
use hire_bench::pipeline::{DemoSource, Evaluator, PipelineRunner, Trainer};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

#[derive(Default)]
struct Calls {
    demos: AtomicUsize,
    train: AtomicUsize,
    eval: AtomicUsize,
}

struct Fake(Arc<Calls>);

impl DemoSource for Fake {
    fn demos(&self, task: &str, seed: u64, count: usize, dir: &Path) -> hire_bench::Result<()> {
        self.0.demos.fetch_add(1, Ordering::SeqCst);
        std::thread::sleep(std::time::Duration::from_millis(20)); // widen the race window
        std::fs::write(dir.join("demos.txt"), format!("{task} {seed} {count}")).unwrap();
        Ok(())
    }
}

impl Trainer for Fake {
    fn train(
        &self,
        m: &MethodConfig,
        task: &str,
        seed: u64,
        steps: u64,
        demos: &Path,
        dir: &Path,
    ) -> hire_bench::Result<()> {
        self.0.train.fetch_add(1, Ordering::SeqCst);
        let d = std::fs::read_to_string(demos.join("demos.txt")).unwrap();
        assert_eq!(
            d,
            format!("{task} {seed} 2"),
            "trained on this task's demos"
        );
        if let Ok(prev) = std::fs::read_to_string(dir.join("partial.txt")) {
            // What an interrupted call left must still be here for the trainer to resume.
            std::fs::write(dir.join("resumed-from.txt"), prev).unwrap();
        }
        std::fs::write(dir.join("ckpt.txt"), format!("{} {steps}", m.display())).unwrap();
        Ok(())
    }
}

impl Evaluator for Fake {
    fn eval(
        &self,
        cell: &Cell,
        m: &MethodConfig,
        p: &Profile,
        ckpt: &Path,
    ) -> hire_bench::Result<CellResult> {
        self.0.eval.fetch_add(1, Ordering::SeqCst);
        let c = std::fs::read_to_string(ckpt.join("ckpt.txt")).unwrap();
        assert_eq!(c, format!("{} {}", m.display(), p.train_steps));
        let mut r = CellResult::empty(cell);
        r.episodes.push(hire_bench::cell::EpisodeResult {
            seed: cell.seed,
            split: hire_bench::cell::Split::Seen,
            object: None,
            stages: vec![],
            metrics: Default::default(),
            duration_s: 1.0,
        });
        Ok(r)
    }
}

fn runner(work: &Path, calls: &Arc<Calls>) -> PipelineRunner {
    let exp = Experiment::new(common::configs_dir());
    PipelineRunner::new(
        exp,
        common::tiny_profile(),
        work,
        Box::new(Fake(calls.clone())),
        Box::new(Fake(calls.clone())),
        Box::new(Fake(calls.clone())),
    )
}

#[test]
fn demos_are_shared_and_caches_are_reused() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = Plan::new(
        "quick",
        &["vision-only".into(), "rdp".into(), "hire".into()],
        &["no-cce".into()],
        &["latch".into(), "connector".into()],
        &[0],
    );
    let calls = Arc::new(Calls::default());
    let r = runner(&tmp.path().join("work"), &calls);
    let s = run_matrix(&plan, &r, &common::opts(&tmp.path().join("out"), 4)).unwrap();
    assert!(s.failed.is_empty(), "{:?}", s.failed);
    assert_eq!(s.ran, 8);
    assert_eq!(
        calls.demos.load(Ordering::SeqCst),
        2,
        "one demo set per task, shared by 4 variants"
    );
    assert_eq!(calls.train.load(Ordering::SeqCst), 8);
    assert_eq!(calls.eval.load(Ordering::SeqCst), 8);
    assert_eq!(r.name(), "pipeline");
    let results = hire_bench::matrix::load_results(&tmp.path().join("out")).unwrap();
    assert!(results.iter().all(|x| x.provenance.runner == "pipeline"));

    // A new output dir with the same work dir: demos and checkpoints come from the cache.
    let calls2 = Arc::new(Calls::default());
    let r2 = runner(&tmp.path().join("work"), &calls2);
    run_matrix(&plan, &r2, &common::opts(&tmp.path().join("out2"), 2)).unwrap();
    assert_eq!(calls2.demos.load(Ordering::SeqCst), 0);
    assert_eq!(calls2.train.load(Ordering::SeqCst), 0);
    assert_eq!(calls2.eval.load(Ordering::SeqCst), 8);
}

#[test]
fn the_unavailable_pipeline_names_the_missing_parts() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = Experiment::new(common::configs_dir());
    let r = PipelineRunner::unavailable(exp, common::tiny_profile(), tmp.path());
    let e = r
        .run(&Cell::new("hire", None, "latch", 0))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`demos` needs") && e.contains("hire-sim") && e.contains("DemoSource"),
        "{e}"
    );
    // The build's own pipeline refuses a reasoner type no plugin trains, before any demos,
    // and lists the registered methods.
    let configs = tempfile::tempdir().unwrap();
    copy_dir(&common::configs_dir(), configs.path());
    let bogus = configs.path().join("baselines/bogus.toml");
    let text = std::fs::read_to_string(configs.path().join("baselines/ta-vla.toml"))
        .unwrap()
        .replace("type = \"ta-vla\"", "type = \"no-such-method\"")
        .replace("name = \"ta-vla\"", "name = \"bogus\"");
    std::fs::write(&bogus, text).unwrap();
    let tmp2 = tempfile::tempdir().unwrap();
    let real = hire_bench::pipeline::default_runner(
        Experiment::new(configs.path()),
        common::tiny_profile(),
        tmp2.path(),
    )
    .unwrap();
    let e = real
        .run(&Cell::new("bogus", None, "latch", 0))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no-such-method") && e.contains("bogus.toml") && e.contains("`ta-vla`"),
        "{e}"
    );
    assert!(!real.demo_dir("latch", 0).exists());
    // A failed step leaves no "done" cache behind.
    assert!(!r.demo_dir("latch", 0).join(".done").exists());
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let dst = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            std::fs::create_dir_all(&dst).unwrap();
            copy_dir(&entry.path(), &dst);
        } else {
            std::fs::copy(entry.path(), dst).unwrap();
        }
    }
}

#[test]
fn an_interrupted_training_keeps_its_checkpoints_and_interrupted_demos_restart() {
    let tmp = tempfile::tempdir().unwrap();
    let work = tmp.path().join("work");
    let calls = Arc::new(Calls::default());
    let r = runner(&work, &calls);
    let cell = Cell::new("hire", None, "latch", 0);
    // An earlier run was killed mid-training (no completion marker) and mid-demos.
    let ckpt = r.checkpoint_dir(&cell);
    std::fs::create_dir_all(&ckpt).unwrap();
    std::fs::write(ckpt.join("partial.txt"), "step 437").unwrap();
    let demos = r.demo_dir("latch", 0);
    std::fs::create_dir_all(&demos).unwrap();
    std::fs::write(demos.join("stale.txt"), "half written").unwrap();
    let m = r.experiment.method("hire", None).unwrap();
    let dir = r.run_train(&cell, &m).unwrap();
    assert_eq!(dir, ckpt);
    assert_eq!(
        std::fs::read_to_string(ckpt.join("resumed-from.txt")).unwrap(),
        "step 437",
        "the trainer saw the interrupted run's checkpoint"
    );
    assert!(
        !demos.join("stale.txt").exists(),
        "an interrupted demo dir is regenerated from scratch"
    );
    assert_eq!(calls.train.load(Ordering::SeqCst), 1);
    // Complete now: a second call reuses it.
    r.run_train(&cell, &m).unwrap();
    assert_eq!(calls.train.load(Ordering::SeqCst), 1);
}
