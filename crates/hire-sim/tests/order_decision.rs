//! The order-only aliased decision (`ExpertConfig::order_decision`, docs/tasks.md#order-decisions):
//! both classes are preceded by the same contact events (one light tap, one firm press) in a
//! different order, they look alike at the decision state, and the expert still completes the
//! task.
//!
//! A contact event is a recorded contact interval (executor authority) classified by the
//! peak sensed force over it (`hire_sim::expert::order::contact_events`).

use hire_core::dataset::{Episode, ReasonerSample};
use hire_sim::expert::order::{contact_events, decision_name, ContactKind, CLASSES};
use hire_sim::expert::{run_episode, ExpertConfig, OrderDecision, RecordConfig};
use hire_sim::testing::{HysteresisArbiter, PassThroughController};
use hire_sim::{SimConfig, TaskKind};

fn episode(task: TaskKind, seed: u64, order: OrderDecision, images: bool) -> Episode {
    let rec = RecordConfig {
        images,
        executor_image_stride: 0,
        ..Default::default()
    };
    run_episode(
        task,
        seed,
        &SimConfig::default(),
        &ExpertConfig {
            order_decision: order,
            recovery_prob: 0.0,
            ..Default::default()
        },
        &rec,
        &mut HysteresisArbiter::default(),
        &mut PassThroughController::default(),
    )
    .unwrap()
}

/// The reasoner samples marked with the order decision.
fn marked(ep: &Episode, task: TaskKind) -> Vec<&ReasonerSample> {
    ep.reasoner
        .iter()
        .filter(|r| {
            r.decision
                .as_ref()
                .is_some_and(|d| d.name == decision_name(task))
        })
        .collect()
}

/// The kinds of the contact events that ended before `t`, in order.
fn kinds_before(ep: &Episode, t: hire_core::Instant) -> Vec<ContactKind> {
    contact_events(ep)
        .into_iter()
        .filter(|e| e.end <= t)
        .map(|e| e.kind)
        .collect()
}

#[test]
fn order_decision_classes_share_the_contact_multiset_in_a_different_order() {
    for task in TaskKind::ALL {
        for seed in [3u64, 8] {
            let mut seqs = vec![];
            for (order, label) in [(OrderDecision::LightLast, 0), (OrderDecision::FirmLast, 1)] {
                let ep = episode(task, seed, order, false);
                let ev = contact_events(&ep);
                eprintln!(
                    "{task} seed {seed} {order:?}: events {:?}, stages {:?}, failure {:?}, {:.1} s",
                    ev.iter()
                        .map(|e| (e.kind, e.start.as_secs_f64(), e.peak_n))
                        .collect::<Vec<_>>(),
                    ep.meta.stages.iter().map(|s| s.success).collect::<Vec<_>>(),
                    ep.meta
                        .metrics
                        .keys()
                        .filter(|k| k.starts_with("failure"))
                        .collect::<Vec<_>>(),
                    ep.meta.duration_s
                );
                let m = marked(&ep, task);
                assert!(
                    !m.is_empty(),
                    "{task} seed {seed} {order:?}: no order decision state"
                );
                for r in &m {
                    let d = r.decision.as_ref().unwrap();
                    assert_eq!(d.label, label, "{task} seed {seed} {order:?}");
                    assert_eq!(d.classes, CLASSES);
                    assert!(d.decode(&r.obs.tcp_pose, &r.target).is_some());
                }
                let first = m[0].obs.t;
                let kinds = kinds_before(&ep, first);
                // The decision comes after exactly the two contacts, the last one deciding.
                assert_eq!(kinds.len(), 2, "{task} seed {seed} {order:?}: {kinds:?}");
                let last = if label == 1 {
                    ContactKind::Firm
                } else {
                    ContactKind::Light
                };
                assert_eq!(kinds[1], last, "{task} seed {seed} {order:?}: {kinds:?}");
                // Every marked state of the episode has the same contacts behind it.
                for r in &m {
                    assert_eq!(kinds_before(&ep, r.obs.t), kinds);
                }
                // The expert completes the task after the decision.
                assert!(
                    ep.meta.stages.iter().all(|s| s.success),
                    "{task} seed {seed} {order:?}: stages {:?}",
                    ep.meta.stages
                );
                seqs.push(kinds);
            }
            // Same multiset, different order.
            let mut a = seqs[0].clone();
            let mut b = seqs[1].clone();
            assert_ne!(a, b, "{task} seed {seed}: the same order in both classes");
            a.sort();
            b.sort();
            assert_eq!(a, b, "{task} seed {seed}: different contact multisets");
        }
    }
}
