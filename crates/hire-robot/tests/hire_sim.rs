//! The runtime on a real hire-sim task (feature `sim`).
#![cfg(feature = "sim")]

mod common;

use common::*;
use hire_robot::sim::hire_sim_adapter::hire_sim_backend;
use hire_robot::{run_episode, FaultyBackend, RobotBackend, RuntimeConfig};
use hire_sim::{SimConfig, TaskKind};

#[test]
fn a_hovering_policy_runs_on_the_latch_task() {
    let inner = hire_sim_backend(TaskKind::Latch, 3, SimConfig::default()).unwrap();
    let mut b = FaultyBackend::new(inner, vec![]);
    let mut cfg = RuntimeConfig::default();
    cfg.episode.max_duration_s = 0.4;
    let limits = cfg.limits.clone();
    let reasoner = ScriptReasoner::new(hover);
    let calls = reasoner.calls.clone();
    let mut p = policy(reasoner, Some(executor_parts(RecExecutor::new())), &limits);
    let rec = run_episode(&mut p, &mut b, &cfg, 3).unwrap();
    assert_eq!(rec.ticks, 400, "{:?}", rec.end);
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    assert!(
        rec.telemetry.wrench_samples >= 38,
        "{}",
        rec.telemetry.wrench_samples
    );
    assert!(!rec.stages.is_empty(), "the task reports its stages");
    assert!(
        rec.metrics.contains_key("nonfinite_commands"),
        "{:?}",
        rec.metrics
    );
    assert!(b.sent().iter().all(|c| limits.admits(c)));
    assert_eq!(calls.lock().unwrap().len(), 2); // decisions at 0.0 and 0.2 s
    let obs_views = b.render("wrist").unwrap().unwrap();
    assert_eq!((obs_views.width, obs_views.height), (48, 48));
    assert!(b.name().contains("latch"));
}

#[test]
fn backend_specs_open_hire_sim_tasks() {
    let limits = hire_core::Limits::default();
    for task in ["transparent", "connector", "latch"] {
        let b = hire_robot::BackendSpec::parse(&format!("sim:{task}"))
            .unwrap()
            .open(1, &limits)
            .unwrap();
        assert_eq!(b.name(), format!("sim:{task}"));
    }
    let err = hire_robot::BackendSpec::parse("sim:juggling")
        .unwrap()
        .open(1, &limits)
        .err()
        .unwrap();
    assert!(
        err.to_string().contains("transparent, connector or latch"),
        "{err}"
    );
}
