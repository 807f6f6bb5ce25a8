//! The real pipeline end to end on a tiny profile: hire-sim demos → ISR + IME training →
//! rollouts on the simulated arm through hire-robot's runtime → cell result → report.

use std::process::Command;

mod common;

fn bench(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hire-bench"))
        .arg("--configs")
        .arg(common::configs_dir())
        .args(args)
        .arg("--no-progress")
        .output()
        .expect("hire-bench runs")
}

#[test]
fn tiny_hire_cell_trains_rolls_out_and_reports() {
    let tmp = tempfile::tempdir().unwrap();
    let profile = common::write_tiny_profile(tmp.path(), 4, 6.0);
    let out = tmp.path().join("out");
    let (p, o) = (profile.to_string_lossy(), out.to_string_lossy());
    let args = [
        "--profile",
        &p,
        "--out",
        &o,
        "--jobs",
        "1",
        "matrix",
        "--methods",
        "hire",
        "--tasks",
        "latch",
        "--ablations",
        "none",
        "--runner",
        "pipeline",
    ];
    let r = bench(&args);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    let cell = out.join("cells").join("hire__latch__s0.json");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&cell).unwrap()).unwrap();
    let eps = v["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 1);
    let stages: Vec<&str> = eps[0]["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(stages, ["contact", "end-stop", "return"]);
    assert!(eps[0]["duration_s"].as_f64().unwrap() > 0.0);
    // Held-out expert episodes pass the aliased start / end-stop states.
    let decisions = v["decisions"].as_array().unwrap();
    assert!(!decisions.is_empty());
    assert!(decisions
        .iter()
        .all(|d| d["decision"] == "latch.start-vs-end-stop"));
    // Both trained parts were checkpointed.
    let ck = out.join("work").join("checkpoints").join("hire__latch__s0");
    assert!(ck.join("isr").exists() && ck.join("ime").join("ime.safetensors").exists());
    // A rerun does nothing; the report reads the real cell.
    let again = bench(&args);
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("0 ran, 1 already done")
            || String::from_utf8_lossy(&again.stderr).contains("0 ran, 1 already done")
    );
    // `eval` of the trained cell writes beside the matrix's cells, never over them: the same
    // seeds give the same episodes.
    let before = std::fs::read(&cell).unwrap();
    let ev = bench(&[
        "--profile",
        &p,
        "--out",
        &o,
        "eval",
        "--method",
        "hire",
        "--task",
        "latch",
    ]);
    assert!(
        ev.status.success(),
        "{}",
        String::from_utf8_lossy(&ev.stderr)
    );
    let again: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out.join("eval").join("hire__latch__s0.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(again["episodes"], v["episodes"]);
    assert_eq!(std::fs::read(&cell).unwrap(), before);
    let rep = bench(&["--profile", &p, "--out", &o, "report"]);
    assert!(
        rep.status.success(),
        "{}",
        String::from_utf8_lossy(&rep.stderr)
    );
    let md = std::fs::read_to_string(out.join("report").join("report.md")).unwrap();
    assert!(md.contains("hire") && md.contains("latch"), "{md}");
    assert!(!md.contains("SYNTHETIC"), "{md}");
    // Shipped weights: the trained cell, packed, loads and rolls out as the quickstart does.
    let w = tmp.path().join("weights");
    let shipped = tmp.path().join("shipped");
    let (w, s) = (w.to_string_lossy(), shipped.to_string_lossy());
    let pack = bench(&[
        "--profile",
        &p,
        "weights",
        "pack",
        "--results",
        &o,
        "--methods",
        "hire",
        "--tasks",
        "latch",
        "--dest",
        &w,
    ]);
    assert!(
        pack.status.success(),
        "{}",
        String::from_utf8_lossy(&pack.stderr)
    );
    let ev = bench(&[
        "--out",
        &s,
        "weights",
        "eval",
        "--dir",
        &w,
        "--rollouts",
        "1",
    ]);
    let text = String::from_utf8_lossy(&ev.stdout);
    assert!(
        ev.status.success() && text.contains("1 ran"),
        "{text}{}",
        String::from_utf8_lossy(&ev.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(
        &std::fs::read(shipped.join("cells").join("hire__latch__s0.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(r["provenance"]["runner"], "shipped-weights");
    assert_eq!(r["episodes"].as_array().unwrap().len(), 1);
    assert!(shipped.join("report").join("table1.csv").exists());
}
