//! An interrupted run loses nothing finished: `hire-bench matrix` killed with SIGKILL in the
//! middle of training, then run again, ends with the same cell result and the same weights
//! as a run that was never interrupted.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;

const CELL: &str = "hire__latch__s0";

fn matrix(profile: &Path, out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_hire-bench"));
    c.arg("--configs")
        .arg(common::configs_dir())
        .arg("--profile")
        .arg(profile)
        .arg("--out")
        .arg(out)
        .args([
            "--jobs",
            "1",
            "--no-progress",
            "matrix",
            "--runner",
            "pipeline",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

fn finish(mut c: Command) {
    let r = c.output().expect("hire-bench runs");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

/// Wait until `path` exists (or the child exits, or a minute passes).
fn wait_for(child: &mut Child, path: &Path) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(300) {
        if path.exists() {
            return true;
        }
        if child.try_wait().ok().flatten().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

#[test]
fn sigkill_mid_training_then_rerun_equals_an_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    let profile = common::write_tiny_profile(tmp.path(), 40, 4.0);
    let (whole, killed) = (tmp.path().join("whole"), tmp.path().join("killed"));
    finish(matrix(&profile, &whole));

    // Kill as soon as the ISR's first periodic checkpoint is on disk: training is under way,
    // the cell is not finished.
    let mut child = matrix(&profile, &killed).spawn().unwrap();
    let ckpt = killed.join("work/checkpoints").join(CELL);
    let first = wait_for(&mut child, &ckpt.join("isr/model.safetensors"));
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    assert!(first, "the run ended before its first checkpoint");
    assert!(
        !killed.join("cells").join(format!("{CELL}.json")).exists(),
        "the kill came too late to interrupt anything"
    );
    assert!(!ckpt.join(".done").exists());
    finish(matrix(&profile, &killed));

    let read = |dir: &Path| -> serde_json::Value {
        let text = std::fs::read(dir.join("cells").join(format!("{CELL}.json"))).unwrap();
        let mut v: serde_json::Value = serde_json::from_slice(&text).unwrap();
        v["wall_time_s"] = serde_json::Value::Null;
        // The two runs' command lines differ in their --out dir.
        v["provenance"]["command"] = serde_json::Value::Null;
        v
    };
    let (a, b) = (read(&whole), read(&killed));
    assert_eq!(
        a["episodes"], b["episodes"],
        "rollouts differ after the resume"
    );
    assert_eq!(a["decisions"], b["decisions"]);
    assert_eq!(a["provenance"], b["provenance"]);
    for f in ["isr/model.safetensors", "ime/ime.safetensors"] {
        let w = |d: &Path| std::fs::read(d.join("work/checkpoints").join(CELL).join(f)).unwrap();
        assert!(w(&whole) == w(&killed), "{f} differs after the resume");
    }
}
