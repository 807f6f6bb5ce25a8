//! One real `dagger` round of HIRE on the latch with a handful of steps: demos → BC → the
//! trained policy's rollout labelled by the expert → training resumed on demos + labels (ISR
//! and IME continue from their checkpoints) → the final checkpoint loads.

mod common;

use hire_bench::cell::Cell;
use hire_bench::config::{Experiment, Profile};
use hire_bench::protocol::Protocol;

#[test]
fn one_dagger_round_of_hire_trains_labels_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let profile = Profile {
        demos_per_task: 2,
        train_steps: 4,
        max_episode_s: 2.0,
        ..common::tiny_profile()
    };
    let p: Protocol = toml::from_str(
        "kind = \"dagger\"\nrounds = 1\nrollouts_per_round = 1\nsteps_per_round = 2\n",
    )
    .unwrap();
    let exp = Experiment::new(common::configs_dir());
    let runner = hire_bench::pipeline::default_runner(exp.clone(), profile.clone(), tmp.path())
        .unwrap()
        .with_protocol(p.clone());
    let method = exp.method("hire", None).unwrap();
    let cell = Cell::new("hire", None, "latch", 0);
    let ckpt = runner.run_train(&cell, &method).unwrap();
    let root = hire_bench::dagger::rounds_dir(tmp.path(), &cell, &p);
    assert_eq!(ckpt, root.join("round-1"));
    let (manifest, eps) = hire_sim::dataset::read_dataset(&root.join("labels-1")).unwrap();
    assert_eq!(manifest.episodes.len(), 1);
    assert_eq!(eps[0].meta.metrics["labels.shadow"], 1.0);
    assert!(!eps[0].reasoner.is_empty());
    let seeds = hire_bench::dagger::rollout_seeds(&profile, &p, &cell, 1).unwrap();
    assert_eq!(manifest.episodes[0].seed, seeds[0]);
    // The ISR went on from its BC step count to the round's: its share of the 4 BC steps,
    // then of 4 + 2 (the split of configs/hire.toml's `executor_share`).
    let isr_steps = |n: u64| hire_bench::method::budget(&method, n).split().0 as i64;
    assert!(
        isr_steps(6) > isr_steps(4),
        "the round must train the ISR further"
    );
    let step = |d: &std::path::Path| -> i64 {
        let t: toml::Table = std::fs::read_to_string(d.join("isr/config.toml"))
            .unwrap()
            .parse()
            .unwrap();
        t["train"]["step"].as_integer().unwrap()
    };
    assert_eq!(step(&runner.checkpoint_dir(&cell)), isr_steps(4));
    assert_eq!(step(&ckpt), isr_steps(6));
    // The round's checkpoint loads as a policy.
    hire_bench::sim_pipeline::load_policy(&method, "latch", 1_000_007, &ckpt).unwrap();
    assert!(runner.checkpoint_dir(&cell).join(".done").exists());
    assert!(ckpt.join(".done").exists());
}
