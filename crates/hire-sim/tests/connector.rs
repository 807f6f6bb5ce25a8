//! Connector: the expert mates and demates, including a failed acquisition and retry.

use hire_sim::expert::{run_episode, ExpertConfig, Fault, RecordConfig};
use hire_sim::testing::{HysteresisArbiter, PassThroughController};
use hire_sim::{SimConfig, TaskKind};

fn run(seed: u64, fault: Option<Fault>) -> hire_core::dataset::Episode {
    run_with(
        seed,
        ExpertConfig {
            fault,
            recovery_prob: 0.0,
            search_offset_prob: 0.0,
            ..Default::default()
        },
    )
}

/// An unperturbed episode whose first descent drifts beyond the chamfer's capture.
fn run_search_demo(seed: u64) -> hire_core::dataset::Episode {
    run_with(
        seed,
        ExpertConfig {
            recovery_prob: 0.0,
            search_offset_prob: 1.0,
            ..Default::default()
        },
    )
}

fn run_with(seed: u64, cfg: ExpertConfig) -> hire_core::dataset::Episode {
    run_episode(
        TaskKind::Connector,
        seed,
        &SimConfig::default(),
        &cfg,
        &RecordConfig {
            images: false,
            ..Default::default()
        },
        &mut HysteresisArbiter::default(),
        &mut PassThroughController::default(),
    )
    .unwrap()
}

/// Every stage of `ep` completed, without an overload.
fn assert_completes(ep: &hire_core::dataset::Episode, seed: u64) {
    assert!(
        ep.meta.stages.iter().all(|s| s.success),
        "seed {seed}: {:?}",
        ep.meta.stages
    );
    assert!(
        ep.meta.metrics["peak_force_n"] < 15.0,
        "seed {seed}: overload"
    );
}

#[test]
fn expert_mates_and_demates() {
    for seed in [21, 22] {
        let ep = run(seed, None);
        assert_completes(&ep, seed);
        assert_eq!(ep.meta.metrics["connector.clicked"], 1.0);
        assert!(ep.intervals.iter().all(|i| i.manifold == "insertion"));
        let names: Vec<&str> = ep
            .reasoner
            .iter()
            .filter_map(|r| r.decision.as_ref().map(|d| d.name.as_str()))
            .collect();
        assert!(
            names.contains(&"connector.pre-insertion")
                && names.contains(&"connector.cycle-complete"),
            "{names:?}"
        );
    }
}

#[test]
fn failed_acquisition_is_recovered_and_marked() {
    let ep = run(23, Some(Fault::ConnectorMissedAcquisition));
    assert_completes(&ep, 23);
    assert!(ep.meta.metrics["connector.failed_acquisitions"] >= 1.0);
    let names: Vec<&str> = ep
        .reasoner
        .iter()
        .filter_map(|r| r.decision.as_ref().map(|d| d.name.as_str()))
        .collect();
    assert!(names.contains(&"connector.failed-acquisition"), "{names:?}");
}

/// Largest lateral distance (m) of the expert's contact commands from the contact entry while
/// the plug is on the socket's top face (not yet in the chamfer), over the first contact
/// interval.
fn first_interval_search_radius(ep: &hire_core::dataset::Episode) -> f64 {
    let p0 = ep.intervals[0].entry.tcp_pose.translation.vector;
    let on_face = hire_sim::tasks::connector::SOCKET_TOP - 0.0003;
    ep.executor
        .iter()
        .filter(|s| s.interval == 0 && s.state.tcp_pose.translation.vector.z > on_face)
        .map(|s| (s.expert.pose_target.translation.vector - p0).xy().norm())
        .fold(0.0, f64::max)
}

/// An aim beyond the chamfer's capture lands on the face; the spiral about the contact point
/// finds the opening without backing off, and the task completes.
#[test]
fn an_aim_off_the_opening_is_found_by_the_spiral_search() {
    let mut widest: f64 = 0.0;
    for seed in [31, 32, 33, 34] {
        let ep = run_search_demo(seed);
        assert_completes(&ep, seed);
        assert_eq!(ep.meta.metrics["connector.failed_acquisitions"], 0.0);
        let r = first_interval_search_radius(&ep);
        assert!(
            r <= 0.0037,
            "seed {seed}: the search left the spiral ({r} m)"
        );
        widest = widest.max(r);
    }
    assert!(widest > 0.001, "no search moved more than {widest} m");
}

/// A nominal aim (within the estimate noise) drops into the chamfer at once: no search.
#[test]
fn a_nominal_aim_needs_no_search() {
    for seed in [21, 22] {
        let r = first_interval_search_radius(&run(seed, None));
        assert!(r < 0.001, "seed {seed}: moved {r} m laterally on the face");
    }
}

/// The descent's drift is executed, not labelled: in a search demonstration the plug lands
/// beyond the chamfer's capture, while every free-space label of the first approach at or
/// below the hover height stays on the socket's axis.
#[test]
fn the_descent_drift_is_executed_but_not_labelled() {
    let seed = 31;
    let socket = match hire_sim::Sim::new(TaskKind::Connector, seed, SimConfig::default())
        .unwrap()
        .truth()
    {
        hire_sim::Truth::Connector(t) => t.socket_xy,
        _ => unreachable!(),
    };
    let ep = run_search_demo(seed);
    let entry = ep.intervals[0].entry.tcp_pose.translation.vector;
    let landed = ((entry.x - socket[0]).powi(2) + (entry.y - socket[1]).powi(2)).sqrt();
    assert!(landed > 0.002, "landed {landed} m off the axis");
    let start = ep.intervals[0].start;
    for r in ep.reasoner.iter().filter(|r| r.obs.t < start) {
        for a in &r.target.actions {
            let p = a.tcp_target.translation.vector;
            if p.z < 0.0501 {
                let off = ((p.x - socket[0]).powi(2) + (p.y - socket[1]).powi(2)).sqrt();
                assert!(off < 1e-6, "a label at z {} is {off} m off the socket", p.z);
            }
        }
    }
}
