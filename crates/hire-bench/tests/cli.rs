//! The binary: matrix, merge, report and plugins work; missing parts give clear errors.

mod common;

use std::path::Path;
use std::process::{Command, Output};

fn bench(args: &[&str], envs: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_hire-bench"));
    c.arg("--configs")
        .arg(common::configs_dir())
        .args(args)
        .arg("--no-progress");
    for v in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
        "JOB_COMPLETION_INDEX",
        "HIRE_SHARD_COUNT",
    ] {
        c.env_remove(v);
    }
    c.envs(envs.iter().copied());
    c.output().unwrap()
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn plugins_lists_the_registries() {
    let o = bench(&["plugins"], &[]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    for t in [
        "Resampler",
        "HistoryEncoder",
        "InteractionManifold",
        "HybridController",
        "AuthorityArbiter",
    ] {
        assert!(out.contains(t), "{t} missing from\n{out}");
    }
}

#[test]
fn sharded_matrix_via_scheduler_env_merge_and_report() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |s: &str| tmp.path().join(s).to_string_lossy().into_owned();
    let sel = [
        "--runner",
        "synthetic",
        "--methods",
        "vision-only,hire",
        "--tasks",
        "latch,transparent",
        "--ablations",
        "current-wrench",
        "--seeds",
        "0,1",
    ];
    // Slurm array task 1 of 2 and a Kubernetes indexed job 0 of 2.
    let mut a: Vec<&str> = vec!["matrix"];
    a.extend(sel);
    let s1 = d("s1");
    let o = bench(
        &[&a[..], &["--out", &s1]].concat(),
        &[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
        ],
    );
    assert!(o.status.success(), "{:?}", text(&o));
    assert!(
        text(&o).0.contains("shard 1/2") && text(&o).0.contains("6 of 12 cells"),
        "{:?}",
        text(&o)
    );
    let s0 = d("s0");
    let o = bench(
        &[&a[..], &["--out", &s0, "--shard-count", "2"]].concat(),
        &[("JOB_COMPLETION_INDEX", "0")],
    );
    assert!(o.status.success(), "{:?}", text(&o));
    let merged = d("merged");
    let o = bench(&["merge", &s0, &s1, "--out", &merged], &[]);
    assert!(o.status.success(), "{:?}", text(&o));
    assert!(text(&o).0.contains("12 cells copied"), "{:?}", text(&o));
    let o = bench(&["report", "--out", &merged], &[]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("0 missing"), "{out}");
    assert!(
        err.contains("synthetic"),
        "the report warns about synthetic numbers: {err}"
    );
    let md = std::fs::read_to_string(Path::new(&merged).join("report/report.md")).unwrap();
    assert!(
        md.contains("SYNTHETIC RESULTS") && md.contains("Table I") && md.contains("Current wrench")
    );
    assert!(Path::new(&merged).join("report/fig3.png").exists());
    // Rerunning a finished shard does nothing.
    let o = bench(&[&a[..], &["--out", &s0, "--shard", "0/2"]].concat(), &[]);
    assert!(
        text(&o).0.contains("0 ran, 6 already done"),
        "{:?}",
        text(&o)
    );
}

#[test]
fn missing_parts_are_clear_errors_not_panics() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().to_string_lossy().into_owned();
    // Unknown names fail at once, naming what was asked for and what exists.
    for (args, needle) in [
        (
            vec![
                "train",
                "--method",
                "no-such-method",
                "--task",
                "latch",
                "--out",
                &out,
            ],
            "known: fm-vla, force-policy, forcevla, hire",
        ),
        (
            vec![
                "matrix",
                "--methods",
                "hire",
                "--tasks",
                "nowhere",
                "--out",
                &out,
            ],
            "unknown task `nowhere`; tasks: transparent, connector, latch",
        ),
        (
            vec![
                "eval",
                "--method",
                "hire",
                "--ablation",
                "no-such-ablation",
                "--task",
                "latch",
                "--out",
                &out,
            ],
            "no-such-ablation",
        ),
    ] {
        let o = bench(&args, &[]);
        let (_, err) = text(&o);
        assert!(!o.status.success(), "{args:?} should fail");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    let o = bench(&["report", "--out", &out], &[]);
    assert!(!o.status.success());
    assert!(text(&o).1.contains("no cell results"), "{:?}", text(&o));
    let o = bench(
        &[
            "matrix",
            "--runner",
            "synthetic",
            "--shard",
            "2/2",
            "--out",
            &out,
        ],
        &[],
    );
    assert!(
        !o.status.success() && text(&o).1.contains("invalid shard"),
        "{:?}",
        text(&o)
    );
    let o = bench(&["matrix", "--profile", "nope", "--out", &out], &[]);
    assert!(
        !o.status.success() && text(&o).1.contains("nope.toml"),
        "{:?}",
        text(&o)
    );
}
