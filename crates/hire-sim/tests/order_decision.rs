//! The order-only aliased decision (`ExpertConfig::order_decision`, docs/tasks.md#order-decisions):
//! both classes are preceded by the same contact events (one light tap, one firm press) in a
//! different order and in the same time slots, they look alike at the decision state (per
//! pixel and in the robot state, as in tests/aliasing.rs), and the expert still completes the
//! task.
//!
//! A contact event is a recorded contact interval (executor authority) classified by the
//! peak sensed force over it: light ≤ 4.25 N < firm (`hire_sim::expert::order::contact_events`).

use hire_core::dataset::{Episode, ReasonerSample};
use hire_sim::aliasing::{check_aliased, check_moved};
use hire_sim::dataset::generate;
use hire_sim::expert::order::{contact_events, decision_name, ContactEvent, ContactKind, CLASSES};
use hire_sim::expert::{run_episode, ExpertConfig, OrderDecision, RecordConfig};
use hire_sim::testing::{order_dataset_config, parts, HysteresisArbiter, PassThroughController};
use hire_sim::{SimConfig, TaskKind};

/// One episode with the order forced, recorded with images.
fn forced(task: TaskKind, seed: u64, order: OrderDecision) -> Episode {
    let rec = RecordConfig {
        executor_image_stride: 0,
        ..Default::default()
    };
    run_episode(
        task,
        seed,
        &SimConfig::default(),
        &ExpertConfig {
            order_decision: order,
            ..Default::default()
        },
        &rec,
        &mut HysteresisArbiter::default(),
        &mut PassThroughController::default(),
    )
    .unwrap()
}

/// The reasoner samples marked with the order decision, by index.
fn marked(ep: &Episode, task: TaskKind) -> Vec<usize> {
    ep.decision_samples(|d| d.name == decision_name(task))
}

/// The contact events that ended before `t`, in order.
fn events_before(ep: &Episode, t: hire_core::Instant) -> Vec<ContactEvent> {
    contact_events(ep)
        .into_iter()
        .filter(|e| e.end <= t)
        .collect()
}

fn kinds(ev: &[ContactEvent]) -> Vec<ContactKind> {
    ev.iter().map(|e| e.kind).collect()
}

fn completed(ep: &Episode) -> bool {
    !ep.meta.stages.is_empty() && ep.meta.stages.iter().all(|s| s.success)
}

/// Over generated episodes (the order drawn per episode, the default noise and perturbations):
/// both classes occur, every marked state has exactly two contacts behind it, one light and
/// one firm (the same multiset in both classes), the last one gives the label (so the order
/// differs between the classes), and the expert completes the task after the decision.
#[test]
fn classes_share_the_contact_multiset_in_a_different_order() {
    for task in TaskKind::ALL {
        let mut cfg = order_dataset_config(6, 21);
        cfg.record.images = false;
        let eps = generate(task, &cfg, &parts).unwrap();
        let mut orders = std::collections::BTreeMap::new();
        let mut complete = 0;
        for ep in &eps {
            let m = marked(ep, task);
            eprintln!(
                "{task} ep {}: {} marked, events {:?}, complete {}, {:.1} s",
                ep.meta.seed,
                m.len(),
                contact_events(ep)
                    .iter()
                    .map(|e| (e.kind, (e.start.as_secs_f64() * 100.0).round() / 100.0))
                    .collect::<Vec<_>>(),
                completed(ep),
                ep.meta.duration_s
            );
            assert!(
                !m.is_empty(),
                "{task} ep {}: no order decision state",
                ep.meta.seed
            );
            let label = ep.reasoner[m[0]].decision.as_ref().unwrap().label;
            let before = kinds(&events_before(ep, ep.reasoner[m[0]].obs.t));
            for &i in &m {
                let r = &ep.reasoner[i];
                let d = r.decision.as_ref().unwrap();
                assert_eq!(d.classes, CLASSES);
                assert_eq!(d.label, label, "{task}: one label per episode");
                assert_eq!(kinds(&events_before(ep, r.obs.t)), before);
            }
            let mut sorted = before.clone();
            sorted.sort();
            assert_eq!(
                sorted,
                [ContactKind::Light, ContactKind::Firm],
                "{task} ep {}: contacts before the decision {before:?}",
                ep.meta.seed
            );
            let last = [ContactKind::Light, ContactKind::Firm][label];
            assert_eq!(before[1], last, "{task} ep {}: {before:?}", ep.meta.seed);
            orders.insert(label, before);
            complete += usize::from(completed(ep));
        }
        assert_eq!(orders.len(), 2, "{task}: only {orders:?}");
        assert_ne!(orders[&0], orders[&1]);
        // The default perturbations (recovery_prob 0.2) stay on: the expert completes at
        // least 5 of 6.
        assert!(complete >= 5, "{task}: {complete} of 6 episodes complete");
    }
}

/// The two orders of one scene (same seed): the contacts fall in the same time slots, the
/// decision comes at the same time, the expert completes both, and the decision states alike
/// per pixel (≤ 1 % of the pixels of any view change by more than 0.1 in intensity or 1 cm in
/// depth) and in the robot state (position within 8 mm, orientation within 1°, settled, same
/// gripper), while the state 1 s later changes visibly.
#[test]
fn the_two_orders_alias_per_pixel_and_in_the_robot_state() {
    for task in TaskKind::ALL {
        for seed in [4u64, 15] {
            let a = forced(task, seed, OrderDecision::LightLast);
            let b = forced(task, seed, OrderDecision::FirmLast);
            for (ep, label) in [(&a, 0), (&b, 1)] {
                assert!(
                    completed(ep),
                    "{task} seed {seed} label {label}: {:?}",
                    ep.meta.stages
                );
                let m = marked(ep, task);
                assert!(
                    !m.is_empty(),
                    "{task} seed {seed} label {label}: none marked"
                );
                assert!(m
                    .iter()
                    .all(|&i| ep.reasoner[i].decision.as_ref().unwrap().label == label));
            }
            let (ma, mb) = (marked(&a, task), marked(&b, task));
            let (ea, eb) = (
                events_before(&a, a.reasoner[ma[0]].obs.t),
                events_before(&b, b.reasoner[mb[0]].obs.t),
            );
            assert_eq!(kinds(&ea), [ContactKind::Firm, ContactKind::Light]);
            assert_eq!(kinds(&eb), [ContactKind::Light, ContactKind::Firm]);
            // Same time slots: elapsed time does not tell the order.
            for (x, y) in ea.iter().zip(&eb) {
                let dt = (x.start.as_secs_f64() - y.start.as_secs_f64()).abs();
                assert!(dt < 0.3, "{task} seed {seed}: contacts {dt:.2} s apart");
            }
            let dt = (a.reasoner[ma[0]].obs.t.as_secs_f64()
                - b.reasoner[mb[0]].obs.t.as_secs_f64())
            .abs();
            assert!(
                dt <= 0.41,
                "{task} seed {seed}: first marks {dt:.2} s apart"
            );
            // The hardest pair: the last marked state of each order.
            let (ia, ib) = (*ma.last().unwrap(), *mb.last().unwrap());
            let (ra, rb): (&ReasonerSample, &ReasonerSample) = (&a.reasoner[ia], &b.reasoner[ib]);
            let gap = check_aliased(ra, rb).unwrap_or_else(|e| panic!("{task} seed {seed}: {e}"));
            eprintln!("{task} seed {seed}: {gap}");
            // The measure has teeth: 1 s after the class-1 state the tool is on its way.
            if let Some(later) = b.reasoner.get(ib + 5) {
                let (li, ld) = check_moved(rb, later, &gap)
                    .unwrap_or_else(|e| panic!("{task} seed {seed}: {e}"));
                eprintln!("{task} seed {seed}: +1 s: {li} px intensity, {ld} px depth");
            }
            // The expert's own chunk at the last marked state decodes to its class.
            for (r, label) in [(ra, 0), (rb, 1)] {
                let d = r.decision.as_ref().unwrap();
                assert_eq!(
                    d.decode(&r.obs.tcp_pose, &r.target),
                    Some(label),
                    "{task} seed {seed}: the expert's chunk at the last class-{label} state"
                );
            }
        }
    }
}

/// Off by default, and expert settings written before the option read as off.
#[test]
fn the_order_decision_is_off_by_default_and_in_old_settings() {
    assert_eq!(ExpertConfig::default().order_decision, OrderDecision::Off);
    let old: ExpertConfig = serde_json::from_str(
        r#"{"noise": 1.0, "recovery_prob": 0.2, "fault": null, "approach_offset_prob": 0.0}"#,
    )
    .unwrap();
    assert_eq!(old, ExpertConfig::default());
    // Not written while off, so manifests keep their bytes.
    let json = serde_json::to_string(&ExpertConfig::default()).unwrap();
    assert!(!json.contains("order_decision"), "{json}");
    let on: ExpertConfig = serde_json::from_str(r#"{"order_decision": "random"}"#).unwrap();
    assert_eq!(on.order_decision, OrderDecision::Random);
}
