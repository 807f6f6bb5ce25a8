//! Aliased decision pairs render (near-)identically: their pixel difference is within a small
//! tolerance and far below that of a state one second later.

use hire_core::{AuthorityArbiter, HybridController};
use hire_sim::aliasing::aliasing_report;
use hire_sim::dataset::{generate, DatasetConfig};
use hire_sim::testing::{HysteresisArbiter, PassThroughController};
use hire_sim::TaskKind;

fn parts() -> (Box<dyn AuthorityArbiter>, Box<dyn HybridController>) {
    (
        Box::new(HysteresisArbiter::default()),
        Box::new(PassThroughController::default()),
    )
}

#[test]
fn aliased_pairs_render_alike_in_every_task() {
    for task in TaskKind::ALL {
        let cfg = DatasetConfig {
            episodes: 2,
            seed: 77,
            progress: false,
            threads: Some(1),
            ..Default::default()
        };
        let eps = generate(task, &cfg, &parts).unwrap();
        let rows = aliasing_report(&eps);
        assert!(!rows.is_empty(), "{task}: no decision points");
        for r in rows.iter().filter(|r| r.aliased.pairs > 0) {
            // Tolerance: mean |Δintensity| < 0.012 and mean |Δdepth| < 5 mm per pixel.
            assert!(
                r.aliased.intensity < 0.012 && r.aliased.depth_m < 0.005,
                "{task} {}: {:?}",
                r.decision,
                r.aliased
            );
            assert!(
                r.one_second_later.intensity > 1.5 * r.aliased.intensity,
                "{task} {}: aliased {:?} vs +1 s {:?}",
                r.decision,
                r.aliased,
                r.one_second_later
            );
        }
        assert!(
            rows.iter().any(|r| r.aliased.pairs > 0),
            "{task}: no aliased pair {rows:?}"
        );
    }
}

/// A marked state is one where the tool waits: the robot state (its twist included) must not
/// show which way the expert is about to go. Both labels of every decision keep being marked.
#[test]
fn decision_states_are_settled_and_both_labels_are_marked() {
    for task in TaskKind::ALL {
        let cfg = DatasetConfig {
            episodes: 2,
            seed: 5,
            progress: false,
            threads: Some(1),
            ..Default::default()
        };
        let eps = generate(task, &cfg, &parts).unwrap();
        let mut labels = std::collections::BTreeSet::new();
        for ep in &eps {
            for r in &ep.reasoner {
                let Some(d) = &r.decision else { continue };
                let v = r.obs.tcp_twist.linear();
                assert!(
                    v.norm() <= hire_sim::tasks::DECISION_MAX_SPEED + 1e-9,
                    "{task} {}: marked while moving at {:.2} mm/s",
                    d.name,
                    v.norm() * 1e3
                );
                labels.insert((d.name.clone(), d.label));
            }
        }
        let names: std::collections::BTreeSet<_> = labels.iter().map(|(n, _)| n.clone()).collect();
        if task != TaskKind::Connector {
            for n in &names {
                assert!(
                    labels.contains(&(n.clone(), 0)) && labels.contains(&(n.clone(), 1)),
                    "{task} {n}: only {labels:?}"
                );
            }
        }
        assert!(!names.is_empty(), "{task}: no decision states");
    }
}

#[test]
fn sim_is_send_for_the_runtime() {
    fn is_send<T: Send>() {}
    is_send::<hire_sim::Sim>();
}
