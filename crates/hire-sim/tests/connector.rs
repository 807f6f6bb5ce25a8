//! Connector: the expert mates and demates, including a failed acquisition and retry.

use hire_sim::expert::{ExpertConfig, Fault};
use hire_sim::testing::expert_episode;
use hire_sim::{SimConfig, TaskKind};

fn run(seed: u64, fault: Option<Fault>) -> hire_core::dataset::Episode {
    run_with(
        seed,
        ExpertConfig {
            fault,
            recovery_prob: 0.0,
            ..Default::default()
        },
    )
}

fn run_with(seed: u64, cfg: ExpertConfig) -> hire_core::dataset::Episode {
    expert_episode(TaskKind::Connector, seed, &SimConfig::default(), &cfg).unwrap()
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

/// The plug first touched between `lo` and `hi` mm from the hole axis, and the share of that
/// offset toward the socket's nominal position is no larger than the offset.
fn assert_touch_within(ep: &hire_core::dataset::Episode, lo: f64, hi: f64) {
    let m = &ep.meta.metrics;
    let lateral = m["connector.touch_lateral_mm"];
    assert!(
        (lo..hi).contains(&lateral),
        "first touch {lateral} mm off the axis"
    );
    let toward = m["connector.touch_toward_nominal_mm"];
    assert!(toward.abs() <= lateral + 1e-9, "{toward} of {lateral} mm");
}

#[test]
fn expert_mates_and_demates() {
    for seed in [21, 22] {
        let ep = run(seed, None);
        assert_completes(&ep, seed);
        assert_eq!(ep.meta.metrics["connector.clicked"], 1.0);
        assert_touch_within(&ep, 0.0, 2.0);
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
    // The fault aims 6.5 mm beside the socket: the first touch is that far off the axis.
    assert_touch_within(&ep, 4.0, 9.0);
    let names: Vec<&str> = ep
        .reasoner
        .iter()
        .filter_map(|r| r.decision.as_ref().map(|d| d.name.as_str()))
        .collect();
    assert!(names.contains(&"connector.failed-acquisition"), "{names:?}");
}
