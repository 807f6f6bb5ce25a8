//! The linear probe of `hire_sim::probe`: at the order decision's states, images + robot state
//! stay near chance while the ordered wrench history decodes the class; the same history
//! shuffled in time does not.

use hire_sim::dataset::generate;
use hire_sim::expert::order::decision_name;
use hire_sim::probe::{
    cross_validated_balanced_accuracy, probe_report, states_by_family, ProbeConfig,
};
use hire_sim::testing::{order_dataset_config, parts};
use hire_sim::TaskKind;
use rand::{Rng, SeedableRng};

/// The probe itself: a linearly separable signal in one of many noise features is found, and
/// labels independent of the features score near chance.
#[test]
fn the_probe_finds_a_linear_signal_and_not_a_missing_one() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let n = 120;
    let y: Vec<usize> = (0..n).map(|i| i % 2).collect();
    let groups: Vec<u64> = (0..n as u64).map(|i| i / 4).collect();
    let noise = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f64> {
        (0..400).map(|_| rng.random_range(-1.0..1.0)).collect()
    };
    let signal: Vec<Vec<f64>> = y
        .iter()
        .map(|l| {
            let mut x = noise(&mut rng);
            x[17] += if *l == 1 { 1.5 } else { -1.5 };
            x
        })
        .collect();
    let none: Vec<Vec<f64>> = (0..n).map(|_| noise(&mut rng)).collect();
    let cfg = ProbeConfig::default();
    let one_block = vec![std::ops::Range { start: 0, end: 400 }];
    let s = cross_validated_balanced_accuracy(&signal, &y, &groups, &one_block, &cfg).unwrap();
    let c = cross_validated_balanced_accuracy(&none, &y, &groups, &one_block, &cfg).unwrap();
    eprintln!("signal {s:.3}, none {c:.3}");
    assert!(s > 0.9, "signal: {s}");
    assert!((0.3..0.7).contains(&c), "no signal: {c}");
}

#[test]
fn order_decisions_are_linearly_aliased_and_the_ordered_history_is_not() {
    for task in TaskKind::ALL {
        let cfg = order_dataset_config(20, 33);
        let eps = generate(task, &cfg, &parts).unwrap();
        let rows = probe_report(&eps, &ProbeConfig::default());
        for r in &rows {
            eprintln!(
                "{task} {}: {} states / {} episodes {:?}: vision+state {:.2} (state {:.2}), \
                 ordered history {:.2}, shuffled history {:.2}",
                r.family,
                r.states,
                r.episodes,
                r.per_class,
                r.vision_state,
                r.state_only,
                r.ordered_history,
                r.shuffled_history
            );
        }
        // Every family, the presence-only ones included: the views and the robot state do not
        // tell its classes apart (the latch's hub rendered by GJK did, 0.88; the connector's
        // return at the exact hole axis did, 0.90: results/fig3-leak/).
        for r in &rows {
            assert!(
                r.vision_state < 0.75,
                "{task}: vision + state decodes {}: {r:?}",
                r.family
            );
        }
        let fam = format!("{}.proceed-vs-tap-light-again", task.name());
        assert!(decision_name(task).starts_with(task.name()));
        let r = rows
            .iter()
            .find(|r| r.family == fam)
            .unwrap_or_else(|| panic!("{task}: no {fam} in {rows:?}"));
        assert!(r.per_class.iter().all(|c| *c >= 8), "{task}: {r:?}");
        // The report's states are those `states_by_family` groups: two-class decisions with
        // views, in episode then sample order.
        let by_family = states_by_family(&eps);
        assert_eq!(by_family[&fam].len(), r.states, "{task}");
        for states in by_family.values() {
            assert!(states.windows(2).all(|w| w[0] < w[1]), "{task}: {states:?}");
            assert!(states.iter().all(|&(e, i)| {
                let s = &eps[e].reasoner[i];
                !s.obs.views.is_empty() && s.decision.as_ref().is_some_and(|d| d.classes.len() == 2)
            }));
        }
        assert!(
            r.vision_state < 0.75,
            "{task}: vision + state decodes the order decision: {r:?}"
        );
        assert!(
            r.ordered_history > 0.9,
            "{task}: the ordered history does not: {r:?}"
        );
        assert!(
            r.shuffled_history < 0.75,
            "{task}: the shuffled history decodes it: {r:?}"
        );
    }
}
