//! The conditions a cell is made under, with fake pipeline parts: a sim overlay (evaluation
//! only: checkpoints shared with the plain cells, ids and provenance that keep the results
//! apart) and the training protocol (`bc` leaves the pipeline as it was; `dagger` labels,
//! aggregates and resumes round by round through the generic traits).

mod common;

use hire_bench::cell::{Cell, CellResult};
use hire_bench::config::{Experiment, MethodConfig, Profile};
use hire_bench::matrix::{load_results, run_matrix, Plan};
use hire_bench::overlay::SimOverlay;
use hire_bench::pipeline::{
    DemoSource, Evaluator, LabelRequest, Labeller, PipelineRunner, Trainer,
};
use hire_bench::protocol::Protocol;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

#[derive(Default)]
struct Log(Mutex<Vec<String>>);

impl Log {
    fn push(&self, s: String) {
        self.0.lock().unwrap().push(s);
    }
    fn lines(&self) -> Vec<String> {
        self.0.lock().unwrap().clone()
    }
}

struct Fake(Arc<Log>);

impl DemoSource for Fake {
    fn demos(&self, task: &str, seed: u64, _: usize, dir: &Path) -> hire_bench::Result<()> {
        self.0.push(format!("demos {task} {seed}"));
        std::fs::write(dir.join("demos.txt"), "demos").unwrap();
        Ok(())
    }
}

impl Trainer for Fake {
    fn train(
        &self,
        _: &MethodConfig,
        task: &str,
        _: u64,
        steps: u64,
        _: &Path,
        dir: &Path,
    ) -> hire_bench::Result<()> {
        self.0.push(format!("train {task} {steps}"));
        std::fs::write(dir.join("ckpt.txt"), format!("bc {steps}")).unwrap();
        Ok(())
    }

    fn train_aggregated(
        &self,
        _: &MethodConfig,
        task: &str,
        _: u64,
        steps: u64,
        _: &Path,
        labelled: &[PathBuf],
        dir: &Path,
    ) -> hire_bench::Result<()> {
        // The previous round's checkpoint was copied here to resume from.
        let prev = std::fs::read_to_string(dir.join("ckpt.txt")).unwrap();
        assert!(!dir.join(".done").exists());
        self.0.push(format!(
            "resume {task} {steps} from [{prev}] on {} label dirs",
            labelled.len()
        ));
        std::fs::write(dir.join("ckpt.txt"), format!("round {steps}")).unwrap();
        Ok(())
    }
}

impl Labeller for Fake {
    fn label(&self, req: &LabelRequest<'_>) -> hire_bench::Result<()> {
        let LabelRequest {
            task,
            seed,
            checkpoint: ckpt,
            seeds,
            beta,
            dir,
            ..
        } = *req;
        let c = std::fs::read_to_string(ckpt.join("ckpt.txt")).unwrap();
        for s in seeds {
            assert!(
                !(seed + 1_000_000..seed + 3_000_000).contains(s),
                "eval seed {s}"
            );
        }
        self.0.push(format!(
            "label {task} with [{c}] on {} seeds, beta {beta}",
            seeds.len()
        ));
        std::fs::write(dir.join("labels.txt"), c).unwrap();
        Ok(())
    }
}

impl Evaluator for Fake {
    fn eval(
        &self,
        c: &Cell,
        m: &MethodConfig,
        p: &Profile,
        k: &Path,
    ) -> hire_bench::Result<CellResult> {
        self.eval_under(c, m, p, k, None)
    }

    fn eval_under(
        &self,
        cell: &Cell,
        _: &MethodConfig,
        _: &Profile,
        ckpt: &Path,
        overlay: Option<&SimOverlay>,
    ) -> hire_bench::Result<CellResult> {
        let c = std::fs::read_to_string(ckpt.join("ckpt.txt")).unwrap();
        let o = overlay.map_or("none".to_string(), |o| o.name.clone());
        self.0
            .push(format!("eval {} with [{c}] under {o}", cell.id()));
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

fn runner(work: &Path, log: &Arc<Log>) -> PipelineRunner {
    let mut r = PipelineRunner::new(
        Experiment::new(common::configs_dir()),
        common::tiny_profile(),
        work,
        Box::new(Fake(log.clone())),
        Box::new(Fake(log.clone())),
        Box::new(Fake(log.clone())),
    );
    r.labeller = Some(Box::new(Fake(log.clone())));
    r
}

fn plan() -> Plan {
    Plan::new("quick", &["hire".into()], &[], &["latch".into()], &[0])
}

fn overlay(dir: &Path) -> SimOverlay {
    let p = dir.join("latch-far.toml");
    std::fs::write(&p, "[latch]\npivot_x = [0.02, 0.03]\n").unwrap();
    SimOverlay::load(&p).unwrap()
}

#[test]
fn overlay_cells_reuse_the_plain_checkpoints_and_keep_their_results_apart() {
    let tmp = tempfile::tempdir().unwrap();
    let log = Arc::new(Log::default());
    let work = tmp.path().join("work");
    let plain = tmp.path().join("out");
    let s = run_matrix(&plan(), &runner(&work, &log), &common::opts(&plain, 1)).unwrap();
    assert!(s.failed.is_empty(), "{:?}", s.failed);
    let o = overlay(tmp.path());
    let under = tmp.path().join("out/overlay-latch-far");
    let r = runner(&work, &log).with_overlay(Some(o.clone()));
    let oplan = plan().with_conditions(Some("latch-far"), "bc");
    let s = run_matrix(&oplan, &r, &common::opts(&under, 1)).unwrap();
    assert!(s.failed.is_empty(), "{:?}", s.failed);
    let lines = log.lines();
    assert_eq!(
        lines.iter().filter(|l| l.starts_with("train")).count(),
        1,
        "{lines:?}"
    );
    assert!(lines.contains(&"eval hire__latch__s0__latch-far with [bc 1] under latch-far".into()));
    let res = load_results(&under).unwrap();
    assert_eq!(res[0].cell.id(), "hire__latch__s0__latch-far");
    assert_eq!(res[0].provenance.sim_overlay, Some(o.stamp()));
    let res = load_results(&plain).unwrap();
    assert_eq!(res[0].provenance.sim_overlay, None);
    // The plain dir refuses the overlay plan; a runner without the overlay refuses its cells.
    let e = run_matrix(&oplan, &r, &common::opts(&plain, 1)).unwrap_err();
    assert!(e.to_string().contains("overlay"), "{e}");
    let other = tmp.path().join("other");
    let s = run_matrix(&oplan, &runner(&work, &log), &common::opts(&other, 1)).unwrap();
    assert_eq!(s.failed.len(), 1);
}

#[test]
fn bc_is_the_pipeline_as_before_and_records_its_name() {
    let tmp = tempfile::tempdir().unwrap();
    let log = Arc::new(Log::default());
    let out = tmp.path().join("out");
    let r = runner(&tmp.path().join("work"), &log).with_protocol(Protocol::default());
    run_matrix(&plan(), &r, &common::opts(&out, 1)).unwrap();
    assert_eq!(
        log.lines(),
        vec![
            "demos latch 0".to_string(),
            "train latch 1".into(),
            "eval hire__latch__s0 with [bc 1] under none".into()
        ]
    );
    let res = load_results(&out).unwrap();
    assert_eq!(res[0].provenance.protocol, "bc");
    let plan_json = std::fs::read_to_string(out.join("plan.json")).unwrap();
    assert!(!plan_json.contains("protocol") && !plan_json.contains("overlay"));
    let cell = std::fs::read_to_string(out.join("cells/hire__latch__s0.json")).unwrap();
    assert!(!cell.contains("\"overlay\"") && !cell.contains("sim_overlay"));
}

#[test]
fn dagger_labels_with_the_last_policy_aggregates_and_resumes_each_round() {
    let tmp = tempfile::tempdir().unwrap();
    let log = Arc::new(Log::default());
    let p: Protocol = toml::from_str(
        "kind = \"dagger\"\nrounds = 2\nrollouts_per_round = 3\nsteps_per_round = 10\nbeta = 0.25\n",
    )
    .unwrap();
    let out = tmp.path().join("out");
    let work = tmp.path().join("work");
    let r = runner(&work, &log).with_protocol(p.clone());
    let dplan = plan().with_conditions(None, &p.name());
    let s = run_matrix(&dplan, &r, &common::opts(&out, 1)).unwrap();
    assert!(s.failed.is_empty(), "{:?}", s.failed);
    assert_eq!(
        log.lines(),
        vec![
            "demos latch 0".to_string(),
            "train latch 1".into(),
            "label latch with [bc 1] on 3 seeds, beta 0.25".into(),
            "resume latch 11 from [bc 1] on 1 label dirs".into(),
            "label latch with [round 11] on 3 seeds, beta 0.25".into(),
            "resume latch 21 from [round 11] on 2 label dirs".into(),
            "eval hire__latch__s0 with [round 21] under none".into(),
        ]
    );
    let res = load_results(&out).unwrap();
    assert_eq!(
        res[0].provenance.protocol,
        "dagger(rounds=2, rollouts=3, steps=10, beta=0.25)"
    );
    // A bc plan cannot resume from (or mix with) the dagger results.
    let e = run_matrix(&plan(), &runner(&work, &log), &common::opts(&out, 1)).unwrap_err();
    assert!(e.to_string().contains("protocol"), "{e}");
    // Everything is cached: a rerun with one more round only does the new round.
    let mut p3 = p.clone();
    p3.rounds = Some(3);
    let before = log.lines().len();
    let r = runner(&work, &log).with_protocol(p3.clone());
    let out3 = tmp.path().join("out3");
    run_matrix(
        &plan().with_conditions(None, &p3.name()),
        &r,
        &common::opts(&out3, 1),
    )
    .unwrap();
    let new: Vec<String> = log.lines()[before..].to_vec();
    assert_eq!(new.len(), 3, "{new:?}");
    assert!(new[0].starts_with("label latch with [round 21]"), "{new:?}");
}
