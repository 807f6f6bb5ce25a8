//! The slow–fast baselines `rdp` and `force-policy` end to end on the real sim pipeline at
//! tiny sizes: hire-sim demos → the method's own training (slow part + fast part on the shared
//! budget) → one rollout of each task through hire-robot's runtime → cell result.

use hire_bench::cell::Cell;
use hire_bench::config::{Experiment, MethodConfig, Profile};
use hire_bench::pipeline::{DemoSource, Evaluator, Trainer};
use hire_bench::sim_pipeline::{SimDemos, SimEvaluator, SimTrainer};
use std::path::Path;

mod common;

/// The method's config from `configs/baselines/`, shrunk to test sizes (same structure).
fn tiny(method: &str) -> MethodConfig {
    let cfg = Experiment::new(common::configs_dir())
        .method(method, None)
        .unwrap();
    let mut doc = cfg.doc.clone();
    let mut ints = vec![
        ("policy.reasoner.width", 16),
        ("policy.reasoner.layers", 1),
        ("policy.reasoner.heads", 2),
        ("policy.reasoner.patch", 24),
        ("policy.reasoner.flow_steps", 3),
        ("policy.reasoner.expert_layers", 1),
        ("policy.executor.gru_hidden", 16),
        ("train.batch_size", 4),
    ];
    match method {
        "rdp" => ints.push(("policy.executor.encoder_hidden", 32)),
        _ => ints.push(("policy.executor.head_hidden", 32)),
    }
    for (k, v) in ints {
        doc.set(k, toml::Value::Integer(v), "baselines_quick_exec.rs")
            .unwrap();
    }
    if method == "force-policy" {
        doc.set(
            "policy.executor.history_hz",
            toml::Value::Float(10.0),
            "baselines_quick_exec.rs",
        )
        .unwrap();
    }
    MethodConfig::from_doc(doc).unwrap()
}

/// Two demos per task, 4 training steps, one rollout per task with the `quick` profile's
/// episode horizon.
fn profile() -> Profile {
    let quick = Experiment::new(common::configs_dir())
        .profile("quick")
        .unwrap()
        .profile;
    Profile {
        name: "tiny".into(),
        demos_per_task: 2,
        rollouts_per_task: 1,
        unseen_objects: 0,
        unseen_rollouts_per_object: 0,
        train_steps: 4,
        seeds: vec![0],
        ..quick
    }
}

fn run_cell(method: &MethodConfig, task: &str, demos: &Path, work: &Path) {
    let prof = profile();
    let ck = work.join(format!("{}__{task}", method.meta.name));
    let trainer = SimTrainer::default();
    trainer.check(method).unwrap();
    trainer
        .train(method, task, 0, prof.train_steps, demos, &ck)
        .unwrap_or_else(|e| panic!("{} on {task}: {e}", method.meta.name));
    let cell = Cell {
        method: method.meta.name.clone(),
        ablation: None,
        task: task.into(),
        seed: 0,
        overlay: None,
    };
    let res = SimEvaluator::default()
        .eval(&cell, method, &prof, &ck)
        .unwrap_or_else(|e| panic!("{} on {task}: {e}", method.meta.name));
    assert_eq!(res.episodes.len(), 1, "{} on {task}", method.meta.name);
    let ep = &res.episodes[0];
    assert!(
        !ep.stages.is_empty(),
        "{} on {task}: no stages",
        method.meta.name
    );
    assert!(ep.duration_s > 0.0);
    assert!(
        !res.decisions.is_empty(),
        "{} on {task}: no decisions",
        method.meta.name
    );
    // The same checkpoint through the runtime directly: the fast part ran, nothing failed.
    let mut policy = hire_bench::sim_pipeline::load_policy(method, task, 1_000_007, &ck).unwrap();
    let kind: hire_sim::TaskKind = task.parse().unwrap();
    let mut backend =
        hire_robot::sim::hire_sim_adapter::hire_sim_backend(kind, 7, Default::default()).unwrap();
    let mut rt = hire_robot::RuntimeConfig {
        limits: method.limits_for(task).clone(),
        ..hire_robot::RuntimeConfig::default()
    };
    rt.episode.max_duration_s = 2.0;
    let rec = hire_robot::run_episode(&mut policy, &mut backend, &rt, 7).unwrap();
    assert!(
        rec.holds
            .iter()
            .all(|h| h.cause != hire_core::HoldCause::PolicyError),
        "{} on {task}: {:?}",
        method.meta.name,
        rec.holds
    );
    let exec = rec.telemetry.loops.get("executor").map_or(0, |l| l.count);
    eprintln!(
        "{} on {task}: stages {:?}; 2 s rollout: {exec} executor ticks, {} decisions, {} holds",
        method.meta.name,
        ep.stages
            .iter()
            .map(|s| (s.name.as_str(), s.success))
            .collect::<Vec<_>>(),
        rec.telemetry.reasoner_decisions,
        rec.holds.len()
    );
    if method.meta.name == "rdp" {
        // RDP's decoder runs on every 50 Hz tick, in free space too.
        assert!(exec >= 90, "rdp on {task}: {exec} executor ticks");
    }
}

#[test]
fn rdp_and_force_policy_train_and_run_one_episode_of_each_task() {
    hire_bench::link_plugins();
    let tmp = tempfile::tempdir().unwrap();
    let methods = [tiny("rdp"), tiny("force-policy")];
    for task in ["transparent", "connector", "latch"] {
        let demos = tmp.path().join("demos").join(task);
        SimDemos::default()
            .demos(task, 0, profile().demos_per_task, &demos)
            .unwrap();
        for m in &methods {
            run_cell(m, task, &demos, tmp.path());
        }
    }
    // The fast parts were trained and checkpointed next to the slow ones.
    let rdp = tmp.path().join("rdp__latch");
    assert!(rdp.join("tokenizer.safetensors").exists() && rdp.join("slow.safetensors").exists());
    let fp = tmp.path().join("force-policy__latch");
    assert!(fp.join("global").join("model.safetensors").exists());
    assert!(fp.join("local.safetensors").exists());
}
