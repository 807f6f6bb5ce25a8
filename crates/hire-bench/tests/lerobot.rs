//! LeRobot v3.0 interop: export → import is exact, a policy trains on an imported dataset as on
//! the native one, foreign datasets import through a mapping, and mapping errors name the key.

use hire_bench::config::Experiment;
use hire_bench::interop::{self, ExportOptions, InteropError, Mapping};
use hire_bench::pipeline::{DemoSource, Trainer};
use hire_bench::sim_pipeline::{SimDemos, SimTrainer};
use hire_sim::dataset::read_dataset;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

mod common;

/// Two latch expert episodes, generated once for all tests of this file.
fn native() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, p) = DIR.get_or_init(|| {
        hire_bench::link_plugins();
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("native");
        SimDemos {
            threads: Some(2),
            progress: false,
            ..Default::default()
        }
        .demos("latch", 7, 2, &dir)
        .unwrap();
        (tmp, dir)
    });
    p
}

/// The native dataset exported once.
fn exported() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, p) = DIR.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("lerobot");
        interop::export_lerobot(native(), &dir, &ExportOptions::default()).unwrap();
        (tmp, dir)
    });
    p
}

fn info(dir: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(dir.join("meta/info.json")).unwrap()).unwrap()
}

#[test]
fn export_writes_the_v3_layout() {
    let dir = exported();
    let i = info(dir);
    assert_eq!(i["codebase_version"], "v3.0");
    assert_eq!(i["fps"], 5);
    assert_eq!(i["total_episodes"], 2);
    let f = &i["features"];
    assert_eq!(f["observation.wrench"]["shape"], serde_json::json!([6]));
    assert_eq!(f["observation.wrench"]["info"]["frame"], "tcp");
    assert_eq!(f["observation.state"]["shape"], serde_json::json!([14]));
    assert_eq!(f["observation.images.wrist"]["dtype"], "image");
    for k in [
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ] {
        assert!(f[k].is_object(), "feature {k}");
    }
    for p in [
        "meta/tasks.parquet",
        "meta/stats.json",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
        "hire/wrench/chunk-000/file-000.parquet",
        "hire/frames/chunk-000/file-000.parquet",
        "hire/executor/chunk-000/file-000.parquet",
    ] {
        assert!(dir.join(p).is_file(), "{p}");
    }
    let stats: Value =
        serde_json::from_slice(&std::fs::read(dir.join("meta/stats.json")).unwrap()).unwrap();
    let total = i["total_frames"].as_u64().unwrap();
    assert_eq!(
        stats["observation.wrench"]["count"][0].as_u64(),
        Some(total)
    );
    assert_eq!(
        stats["observation.images.global"]["mean"]
            .as_array()
            .unwrap()
            .len(),
        3
    );
}

#[test]
fn corrupted_lerobot_files_give_errors_naming_the_file_never_a_panic() {
    // A private copy: the other tests read the shared export concurrently.
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("lerobot");
    let mut stack = vec![PathBuf::new()];
    let mut files = Vec::new();
    while let Some(rel) = stack.pop() {
        std::fs::create_dir_all(src.join(&rel)).unwrap();
        for e in std::fs::read_dir(exported().join(&rel)).unwrap().flatten() {
            let r = rel.join(e.file_name());
            if e.path().is_dir() {
                stack.push(r);
            } else {
                std::fs::copy(e.path(), src.join(&r)).unwrap();
                files.push(r);
            }
        }
    }
    files.sort();
    let dest = tmp.path().join("imported");
    let read = || {
        let _ = std::fs::remove_dir_all(&dest);
        interop::import_lerobot(&src, &dest, &Mapping::for_hire("latch"))
    };
    assert!(read().is_ok());
    // The exact import reads hire's own tables, the episode index and info.json; LeRobot's
    // `data/` table, `stats.json` and `tasks.parquet` are for other readers. Every file gets
    // corrupted (no panic allowed); the read ones must be rejected often. Parquet carries no
    // checksum, so a flipped bit inside a value can pass unnoticed (a third of these draws).
    let mut read_files = 0;
    for f in &files {
        let name = f.to_string_lossy().replace('\\', "/");
        let t = hire_core::testing::check_reader(&src.join(f), 0..24, read);
        if name.starts_with("hire/")
            || name.starts_with("meta/episodes/")
            || name == "meta/info.json"
        {
            assert!(t.errors >= 12, "{name}: {t:?}");
            read_files += 1;
        }
    }
    assert!(read_files >= 5, "{files:?}");
    assert!(read().is_ok(), "the originals are restored");
}

#[test]
fn export_then_import_gives_identical_episodes() {
    let (m0, e0) = read_dataset(native()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let dest = tmp.path().join("imported");
    let m = interop::import_lerobot(exported(), &dest, &Mapping::for_hire("latch")).unwrap();
    assert_eq!(m, m0);
    let (m1, e1) = read_dataset(&dest).unwrap();
    assert_eq!(m1, m0);
    assert_eq!(e1.len(), 2);
    assert!(e0
        .iter()
        .all(|e| !e.wrench.is_empty() && !e.executor.is_empty()));
    assert_eq!(e1, e0, "imported episodes differ from the native ones");
}

#[test]
fn a_policy_trains_on_an_imported_dataset_exactly_as_on_the_native_one() {
    hire_bench::link_plugins();
    let tmp = tempfile::tempdir().unwrap();
    let imported = tmp.path().join("imported");
    interop::import_lerobot(exported(), &imported, &Mapping::for_hire("latch")).unwrap();
    let method = Experiment::new(common::configs_dir())
        .method("hire", None)
        .unwrap();
    let trainer = SimTrainer { progress: false };
    let mut ckpts = vec![];
    for (name, demos) in [("native", native().to_path_buf()), ("imported", imported)] {
        let dir = tmp.path().join(format!("ckpt-{name}"));
        trainer.train(&method, "latch", 3, 4, &demos, &dir).unwrap();
        ckpts.push(dir);
    }
    let mut files = 0;
    for sub in ["isr", "ime"] {
        let a = ckpts[0].join(sub);
        let mut names: Vec<_> = std::fs::read_dir(&a)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        names.sort();
        for n in names {
            let (pa, pb) = (a.join(&n), ckpts[1].join(sub).join(&n));
            if n.to_string_lossy().ends_with(".safetensors") {
                assert_eq!(
                    std::fs::read(&pa).unwrap(),
                    std::fs::read(&pb).unwrap(),
                    "{} differs",
                    pa.display()
                );
                files += 1;
            }
        }
    }
    assert!(files >= 2, "both the ISR and the IME wrote weights");
}

#[test]
fn a_foreign_dataset_imports_through_a_mapping() {
    // The same export read without the hire/ tables: the path a dataset recorded elsewhere takes.
    let (_, e0) = read_dataset(native()).unwrap();
    let mut m = Mapping::for_hire("latch");
    m.use_hire_extension = false;
    let (manifest, eps) = interop::read_lerobot(exported(), &m).unwrap();
    assert_eq!(manifest.task, "latch");
    assert_eq!(eps.len(), e0.len());
    for (a, b) in eps.iter().zip(&e0) {
        // The 100 Hz stream comes from the high-rate table (float64: exact).
        assert_eq!(a.wrench.len(), b.wrench.len());
        assert_eq!(a.wrench, b.wrench);
        // One reasoner sample per 5 Hz frame; float32 state within float32 precision.
        assert_eq!(a.reasoner.len(), b.reasoner.len());
        for (ra, rb) in a.reasoner.iter().zip(&b.reasoner) {
            let d =
                (ra.obs.tcp_pose.translation.vector - rb.obs.tcp_pose.translation.vector).norm();
            assert!(d < 1e-5, "pose differs by {d} m");
            assert_eq!(ra.obs.views.len(), rb.obs.views.len());
            let (va, vb) = (&ra.obs.views[0], &rb.obs.views[0]);
            assert_eq!(
                (va.width, va.height, va.channels),
                (vb.width, vb.height, vb.channels)
            );
            let diff = va.mean_abs_diff(vb, 1).unwrap();
            assert!(diff < 0.01, "intensity differs by {diff}");
        }
        // Contact found from the wrench, executor samples inside it.
        assert!(!a.intervals.is_empty() && !a.executor.is_empty());
        assert!(a.reasoner.iter().any(|r| r.in_contact));
    }
    // LeRobot has no stage outcomes: imported demos count as complete, so the trainers use them.
    assert!(eps
        .iter()
        .all(|e| e.meta.stages.len() == 3 && e.meta.stages.iter().all(|s| s.success)));
    let tmp = tempfile::tempdir().unwrap();
    interop::lerobot::write_native(tmp.path(), &manifest, &eps).unwrap();
    assert_eq!(
        hire_bench::sim_pipeline::successful_demos(tmp.path())
            .unwrap()
            .len(),
        eps.len()
    );
    // Without a high-rate table the wrench is one sample per frame (what a plain LeRobot
    // dataset with `observation.wrench` gives).
    m.wrench.stream = None;
    m.wrench.stream_key = None;
    let (_, eps) = interop::read_lerobot(exported(), &m).unwrap();
    for (a, b) in eps.iter().zip(&e0) {
        assert_eq!(a.wrench.len(), b.reasoner.len());
        let (wa, wb) = (
            a.wrench[3].wrench.as_vector(),
            b.reasoner[3].obs.wrench.as_vector(),
        );
        assert!((wa - wb).norm() < 1e-4, "{wa} vs {wb}");
    }
}

fn expect_mapping_err(r: Result<(), InteropError>, key: &str, feature: &str) -> String {
    let e = r.expect_err("the mapping must be refused");
    let msg = e.to_string();
    assert!(matches!(e, InteropError::Mapping { .. }), "{msg}");
    assert!(
        msg.contains(key) && msg.contains(feature),
        "`{msg}` does not name `{key}`/`{feature}`"
    );
    msg
}

#[test]
fn mapping_errors_name_the_key() {
    let f = info(exported())["features"].clone();
    assert!(Mapping::for_hire("latch").validate(&f).is_ok());

    let mut m = Mapping::for_hire("latch");
    m.wrench.key = "observation.force".into();
    let msg = expect_mapping_err(m.validate(&f), "wrench.key", "observation.force");
    assert!(msg.contains("wrench"));

    let mut m = Mapping::for_hire("latch");
    m.wrench.frame = "base".into();
    expect_mapping_err(m.validate(&f), "wrench.frame", "base");

    let mut m = Mapping::for_hire("latch");
    m.wrench.torque_unit = "lbf*in".into();
    expect_mapping_err(m.validate(&f), "wrench.torque_unit", "lbf*in");

    let mut m = Mapping::for_hire("latch");
    m.wrench.key = "observation.state".into();
    expect_mapping_err(m.validate(&f), "wrench.key", "6");

    let mut video = f.clone();
    video["observation.images.wrist"]["dtype"] = "video".into();
    let msg = expect_mapping_err(
        Mapping::for_hire("latch").validate(&video),
        "cameras.wrist",
        "observation.images.wrist",
    );
    assert!(msg.contains("video"), "{msg}");

    let mut m = Mapping::for_hire("latch");
    m.state.position = 12;
    expect_mapping_err(m.validate(&f), "state.position", "observation.state");

    // A mapping file with a misspelled field is refused by name.
    let e = Mapping::from_toml(
        "task = \"latch\"\n[wrench]\nkey = \"w\"\nfram = \"tcp\"\n",
        "m.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("fram") && e.contains("m.toml"), "{e}");
}

#[test]
fn cli_exports_and_imports_for_train() {
    let tmp = tempfile::tempdir().unwrap();
    let lr = tmp.path().join("lr");
    let bench = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_hire-bench"))
            .arg("--configs")
            .arg(common::configs_dir())
            .args(args)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr),
        )
    };
    let (ok, out) = bench(&[
        "export-lerobot",
        "--demos",
        &native().to_string_lossy(),
        "--dest",
        &lr.to_string_lossy(),
    ]);
    assert!(ok, "{out}");
    assert!(out.contains("2 episodes"), "{out}");
    // Import into the demo cache `hire-bench train` reads.
    let work = tmp.path().join("out");
    let (ok, out) = bench(&[
        "--out",
        &work.to_string_lossy(),
        "import-lerobot",
        &lr.to_string_lossy(),
        "--task",
        "latch",
    ]);
    assert!(ok, "{out}");
    let cache = std::fs::read_dir(work.join("work/demos/latch"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.file_name().unwrap().to_string_lossy().starts_with("s0-n"))
        .expect("the demo cache dir of seed 0");
    assert!(
        cache.join(".done").exists() && cache.join("manifest.json").exists(),
        "{out}"
    );
    // A mapping whose wrench key is missing is refused, naming the key.
    let map = tmp.path().join("bad.toml");
    std::fs::write(
        &map,
        "task = \"latch\"\nuse_hire_extension = false\n[state]\nkey = \"observation.state\"\nposition = 0\nquaternion = 3\n\
         [action]\nkey = \"action\"\nposition = 0\nquaternion = 3\n[wrench]\nkey = \"observation.ft\"\n",
    )
    .unwrap();
    let (ok, out) = bench(&[
        "import-lerobot",
        &lr.to_string_lossy(),
        "--mapping",
        &map.to_string_lossy(),
        "--dest",
        &tmp.path().join("x").to_string_lossy(),
    ]);
    assert!(!ok);
    assert!(
        out.contains("wrench.key") && out.contains("observation.ft"),
        "{out}"
    );
}
