//! Aliased decision pairs render (near-)identically: their pixel difference is within a small
//! tolerance and far below that of a state one second later; per pixel, in both channels of
//! every view, hardly any pixel changes; and the robot state the policies see (position,
//! orientation, linear and angular twist, gripper) is the same within the hover tolerance.

use hire_core::dataset::{DecisionPoint, Episode};
use hire_sim::aliasing::{aliasing_report, check_aliased, check_moved};
use hire_sim::dataset::generate;
use hire_sim::testing::{dataset_config, parts};
use hire_sim::TaskKind;

#[test]
fn aliased_pairs_render_alike_in_every_task() {
    for task in TaskKind::ALL {
        let cfg = dataset_config(2, 77);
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
/// Recorded with a noise-free twist, so that the observed twist is the true one.
#[test]
fn decision_states_are_settled_and_both_labels_are_marked() {
    for task in TaskKind::ALL {
        let mut cfg = dataset_config(2, 5);
        cfg.sim.sensor.twist_noise = [0.0, 0.0];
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
                let w = r.obs.tcp_twist.angular().norm();
                assert!(
                    w <= hire_sim::tasks::DECISION_MAX_ANGULAR_SPEED + 1e-9,
                    "{task} {}: marked while turning at {w:.4} rad/s",
                    d.name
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

/// A decision family: the task and the class list (the connector names its label-0 states by
/// situation; they are one class).
fn family(d: &DecisionPoint) -> String {
    let task = d.name.split('.').next().unwrap_or("");
    format!("{task}.{}", d.classes.join("-vs-"))
}

/// The hardest pair of every family of an episode: the last label-0 state and the first
/// label-1 state (the same hover before and after what decides), and the label-0 state's
/// successor 1 s later for scale.
fn pairs(ep: &Episode) -> Vec<(String, usize, usize)> {
    let mut fams: Vec<String> = ep
        .reasoner
        .iter()
        .filter_map(|r| r.decision.as_ref().map(family))
        .collect();
    fams.sort();
    fams.dedup();
    let mut out = Vec::new();
    for f in fams {
        let of = |label: usize| ep.decision_samples(|d| family(d) == f && d.label == label);
        if let (Some(&a), Some(&b)) = (of(0).last(), of(1).first()) {
            out.push((f, a, b));
        }
    }
    out
}

/// Per-pixel aliasing and the proprioceptive state, over six episodes per task.
#[test]
fn aliased_pairs_match_per_pixel_and_in_the_robot_state() {
    for task in TaskKind::ALL {
        let cfg = dataset_config(6, 91);
        let eps = generate(task, &cfg, &parts).unwrap();
        let mut n = 0;
        let mut episodes_with_pairs = 0;
        for ep in &eps {
            let ps = pairs(ep);
            episodes_with_pairs += usize::from(!ps.is_empty());
            for (f, a, b) in ps {
                let (ra, rb) = (&ep.reasoner[a], &ep.reasoner[b]);
                let gap = check_aliased(ra, rb).unwrap_or_else(|e| panic!("{task} {f}: {e}"));
                eprintln!("{task} {f} ep {}: {gap}", ep.meta.seed);
                // The measure has teeth: the state 1 s after the label-0 state has moved.
                if let Some(later) = ep.reasoner.get(a + 5) {
                    let (li, ld) =
                        check_moved(ra, later, &gap).unwrap_or_else(|e| panic!("{task} {f}: {e}"));
                    eprintln!("{task} {f}: +1 s: {li} px intensity, {ld} px depth");
                    assert!(
                        check_aliased(ra, later).is_err(),
                        "{task} {f}: a state 1 s later passes as aliased"
                    );
                }
                n += 1;
            }
        }
        assert!(n >= 3, "{task}: only {n} aliased pairs");
        assert!(
            episodes_with_pairs >= 3,
            "{task}: pairs from {episodes_with_pairs} episodes only"
        );
    }
}
