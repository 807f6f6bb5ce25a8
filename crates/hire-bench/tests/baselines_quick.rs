//! The `hire-baselines` methods end to end on the real sim pipeline: tiny hire-sim demos →
//! `SimTrainer` (which hands each baseline to its registered method plugin, with the same
//! budget as HIRE) → `load_policy` → one episode of each task through hire-robot's runtime.
//! Models are shrunk by config overrides so the whole file runs in well under two minutes.

use hire_bench::config::{Experiment, MethodConfig};
use hire_bench::pipeline::{DemoSource, Trainer};
use hire_bench::sim_pipeline::{load_policy, SimDemos, SimTrainer};
use hire_sim::{SimConfig, TaskKind};
use std::path::Path;
use std::time::Instant;

mod common;

const TASKS: [&str; 3] = ["transparent", "connector", "latch"];
/// Stages each task reports (Table I's columns).
const STAGES: [usize; 3] = [2, 4, 3];

/// `method`'s shipped config with a tiny backbone, expert and batch.
fn tiny(method: &str) -> MethodConfig {
    let base = Experiment::new(common::configs_dir())
        .method(method, None)
        .unwrap();
    let mut doc = base.doc.clone();
    let int = |v: i64| toml::Value::Integer(v);
    let mut set = |k: &str, v: toml::Value| doc.set(k, v, "tiny-override").unwrap();
    for (k, v) in [
        ("width", 16),
        ("layers", 1),
        ("heads", 2),
        ("patch", 24),
        ("max_words", 4),
        ("vocab", 32),
        ("chunk", 10),
        ("flow_steps", 2),
        ("expert_layers", 1),
    ] {
        set(&format!("policy.reasoner.{k}"), int(v));
    }
    let extra: &[(&str, toml::Value)] = match method {
        "vision-only" | "naive-force" => &[("window_s", toml::Value::Float(1.0))],
        "ta-vla" => &[("projector_hidden", int(16)), ("future_hidden", int(16))],
        "forcevla" => &[("expert_ffn_mult", int(1))],
        "fm-vla" => &[
            ("history_s", toml::Value::Float(4.0)),
            ("memory_tokens", int(2)),
            ("vae_latent", int(4)),
            ("vae_hidden", int(16)),
            ("state_history", int(3)),
        ],
        _ => &[],
    };
    for (k, v) in extra {
        set(&format!("policy.reasoner.{k}"), v.clone());
    }
    set("train.batch_size", int(4));
    set("train.warmup_steps", int(1));
    MethodConfig::from_doc(doc).unwrap()
}

fn demos(root: &Path) {
    let src = SimDemos {
        threads: Some(1),
        progress: false,
        ..Default::default()
    };
    for task in TASKS {
        src.demos(task, 0, 2, &root.join(task)).unwrap();
    }
}

/// Train `method` on each task's demos and run one short episode of each task.
fn train_and_roll_out(method: &str, demos: &Path, work: &Path, episode_s: f64) {
    hire_bench::link_plugins();
    let cfg = tiny(method);
    let reasoner = &cfg.parts["reasoner"].type_name;
    assert!(
        hire_baselines::MethodPlugin::names().contains(&reasoner.as_str()),
        "{method}'s reasoner `{reasoner}` is not a registered method"
    );
    let trainer = SimTrainer { progress: false };
    trainer.check(&cfg).unwrap();
    for (task, stages) in TASKS.into_iter().zip(STAGES) {
        let t0 = Instant::now();
        let ckpt = work.join(method).join(task);
        trainer
            .train(&cfg, task, 0, 3, &demos.join(task), &ckpt)
            .unwrap_or_else(|e| panic!("{method} on {task}: {e}"));
        // Trained with seed 0, loaded as the evaluator loads a rollout: with the rollout's
        // own seed (a method must not take it for its training seed).
        let mut policy = load_policy(&cfg, task, 1_000_007, &ckpt)
            .unwrap_or_else(|e| panic!("{method} on {task} loads for a rollout seed: {e}"));
        assert!(policy.executor.is_none(), "{method} has no executor");
        let kind: TaskKind = task.parse().unwrap();
        let mut backend =
            hire_robot::sim::hire_sim_adapter::hire_sim_backend(kind, 7, SimConfig::default())
                .unwrap();
        let mut rt = hire_robot::RuntimeConfig {
            limits: cfg.limits_for(task).clone(),
            ..hire_robot::RuntimeConfig::default()
        };
        rt.episode.max_duration_s = episode_s;
        let rec = hire_robot::run_episode(&mut policy, &mut backend, &rt, 7)
            .unwrap_or_else(|e| panic!("{method} episode on {task}: {e}"));
        assert!(rec.duration_s > 0.0, "{method} on {task}: empty episode");
        assert_eq!(
            rec.stages.len(),
            stages,
            "{method} on {task}: {:?}",
            rec.stages
        );
        eprintln!(
            "{method:12} {task:12} trained + {:.1} s episode in {:.2} s",
            rec.duration_s,
            t0.elapsed().as_secs_f64()
        );
    }
}

#[test]
fn every_baseline_trains_and_runs_one_episode_of_each_task() {
    // The `quick` profile's episode length.
    let quick = Experiment::new(common::configs_dir())
        .profile("quick")
        .unwrap()
        .profile;
    let tmp = tempfile::tempdir().unwrap();
    let t0 = Instant::now();
    demos(&tmp.path().join("demos"));
    eprintln!("demos in {:.2} s", t0.elapsed().as_secs_f64());
    for m in ["vision-only", "naive-force", "ta-vla", "forcevla", "fm-vla"] {
        train_and_roll_out(
            m,
            &tmp.path().join("demos"),
            &tmp.path().join("work"),
            quick.max_episode_s,
        );
    }
    // Resume: a second `train` over the same checkpoints finds every step done.
    let cfg = tiny("forcevla");
    let ck = tmp.path().join("work").join("forcevla").join("latch");
    let before = std::fs::read(ck.join("forcevla").join("model.safetensors")).unwrap();
    SimTrainer { progress: false }
        .train(
            &cfg,
            "latch",
            0,
            3,
            &tmp.path().join("demos").join("latch"),
            &ck,
        )
        .unwrap();
    let after = std::fs::read(ck.join("forcevla").join("model.safetensors")).unwrap();
    assert_eq!(before, after);
}
