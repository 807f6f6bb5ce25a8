//! The deploy scripts: two shards (Slurm-style and Kubernetes-style indices) + merge.sh give
//! the same cells as one unsharded run, and a report.

mod common;

use std::path::Path;
use std::process::Command;

fn script(name: &str, out: &Path, envs: &[(&str, &str)]) -> std::process::Output {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut c = Command::new("bash");
    c.arg(root.join("deploy").join(name)).current_dir(&root);
    for v in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_CPUS_PER_TASK",
        "JOB_COMPLETION_INDEX",
        "HIRE_SHARD_COUNT",
    ] {
        c.env_remove(v);
    }
    c.env("HIRE_BIN", env!("CARGO_BIN_EXE_hire-bench"))
        .env("HIRE_PROFILE", "quick")
        .env("HIRE_OUT", out)
        .env("HIRE_RUNNER", "synthetic")
        .env("HIRE_CONFIGS", common::configs_dir())
        .env("HIRE_JOBS", "2")
        .env("HIRE_MATRIX_ARGS", "--methods vision-only,hire --ablations shuffled-history --tasks latch,connector --seeds 0,1")
        .envs(envs.iter().copied());
    c.output().unwrap()
}

#[test]
fn shard_and_merge_scripts_reproduce_one_run() {
    if Command::new("bash").arg("--version").output().is_err() {
        eprintln!("no bash: skipped");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("cluster");
    // Slurm array ids 10..11 (SLURM_ARRAY_TASK_MIN = 10) and a Kubernetes index.
    let o = script(
        "shard.sh",
        &out,
        &[
            ("SLURM_ARRAY_TASK_ID", "10"),
            ("SLURM_ARRAY_TASK_MIN", "10"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = script(
        "shard.sh",
        &out,
        &[("JOB_COMPLETION_INDEX", "1"), ("HIRE_SHARD_COUNT", "2")],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("shards/0/cells").is_dir() && out.join("shards/1/cells").is_dir());
    let o = script("merge.sh", &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("merged/report/report.md").exists());

    let plan = hire_bench::matrix::Plan::new(
        "quick",
        &["vision-only".into(), "hire".into()],
        &["shuffled-history".into()],
        &["latch".into(), "connector".into()],
        &[0, 1],
    );
    let profile = hire_bench::config::Experiment::new(common::configs_dir())
        .profile("quick")
        .unwrap()
        .profile;
    let single = tmp.path().join("single");
    let runner = hire_bench::synthetic::SyntheticRunner::new(profile);
    hire_bench::matrix::run_matrix(&plan, &runner, &common::opts(&single, 2)).unwrap();
    let merged = common::outcomes(&out.join("merged"));
    assert_eq!(merged.len(), 12);
    assert_eq!(merged, common::outcomes(&single));

    // Without a scheduler index the script refuses to guess.
    let o = script("shard.sh", &out, &[]);
    assert!(!o.status.success());
}
