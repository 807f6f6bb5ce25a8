//! The binary's `--sim-overlay` and a profile's `[protocol]`: where they apply, where they are
//! refused, and errors that name the file and key.

mod common;

use std::process::{Command, Output};

fn bench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hire-bench"))
        .arg("--configs")
        .arg(common::configs_dir())
        .args(args)
        .arg("--no-progress")
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("JOB_COMPLETION_INDEX")
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn shipped(name: &str) -> String {
    common::configs_dir()
        .join("overlays")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

#[test]
fn a_matrix_under_an_overlay_plans_overlay_cells_and_other_commands_refuse_it() {
    let o = shipped("latch-shifted.toml");
    let r = bench(&[
        "matrix",
        "--dry-run",
        "--methods",
        "hire",
        "--ablations",
        "none",
        "--tasks",
        "latch",
        "--sim-overlay",
        &o,
    ]);
    assert!(r.status.success(), "{}", text(&r));
    assert_eq!(
        String::from_utf8_lossy(&r.stdout).trim(),
        "hire__latch__s0__latch-shifted"
    );
    for cmd in [&["demos"][..], &["train", "--task", "latch"], &["run"]] {
        let mut args = cmd.to_vec();
        args.extend(["--sim-overlay", &o]);
        let r = bench(&args);
        assert!(!r.status.success());
        assert!(
            text(&r).contains("does not take --sim-overlay"),
            "{}",
            text(&r)
        );
    }
    let r = bench(&["matrix", "--runner", "synthetic", "--sim-overlay", &o]);
    assert!(!r.status.success());
    assert!(text(&r).contains("--runner pipeline"), "{}", text(&r));
}

#[test]
fn a_bad_overlay_or_protocol_names_the_file_and_key() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("wide.toml");
    std::fs::write(&bad, "[transparent]\nobject_radius = [0.02, 0.05]\n").unwrap();
    let r = bench(&[
        "matrix",
        "--dry-run",
        "--sim-overlay",
        &bad.to_string_lossy(),
    ]);
    assert!(!r.status.success());
    let t = text(&r);
    assert!(
        t.contains("wide.toml") && t.contains("transparent.object_radius"),
        "{t}"
    );
    assert!(t.contains("[0.012, 0.034]"), "{t}");

    let quick = std::fs::read_to_string(common::configs_dir().join("profiles/quick.toml")).unwrap();
    let prof = tmp.path().join("dag.toml");
    std::fs::write(
        &prof,
        format!("{quick}\n[protocol]\nkind = \"dagger\"\nrounds = 2\n"),
    )
    .unwrap();
    let r = bench(&["--profile", &prof.to_string_lossy(), "matrix", "--dry-run"]);
    assert!(!r.status.success());
    let t = text(&r);
    assert!(
        t.contains("dag.toml") && t.contains("protocol.rollouts_per_round"),
        "{t}"
    );
    std::fs::write(
        &prof,
        format!(
            "{quick}\n[protocol]\nkind = \"dagger\"\nrounds = 2\nrollouts_per_round = 2\nsteps_per_round = 20\n"
        ),
    )
    .unwrap();
    let r = bench(&[
        "--profile",
        &prof.to_string_lossy(),
        "matrix",
        "--dry-run",
        "--methods",
        "hire",
    ]);
    assert!(r.status.success(), "{}", text(&r));
}
