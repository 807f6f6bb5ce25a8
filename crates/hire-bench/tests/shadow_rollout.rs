//! An expert-labelled rollout through the evaluation's runtime ([`shadow_rollout`]) with a
//! cheap scripted policy that only descends: the episode is well formed, and its targets are
//! the latch expert's (approach, then "press 3 N and turn" once the policy touches down), not
//! the policy's own straight-down motion.

mod common;

use hire_bench::config::Profile;
use hire_bench::shadow::shadow_rollout;
use hire_core::config::PartConfig;
use hire_core::registry::{ArbiterPlugin, ControllerPlugin};
use hire_core::{Cce, Observation, Policy, Reasoner, ReasonerOutput, WrenchLog};
use hire_sim::{Sim, SimConfig, TaskKind, Truth};

/// Goes straight down at ≤ 8 cm/s to 6 mm below the plate (≈ 12 N at most) from wherever the tool is.
struct Descend;

impl Reasoner for Descend {
    fn reason(&mut self, obs: &Observation, _: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        let mut goal = obs.tcp_pose;
        let z = goal.translation.vector.z;
        goal.translation.vector.z = (z - 0.08).max(-0.006);
        let target = |k| hire_core::interpolate_pose(&obs.tcp_pose, &goal, k as f64 / 10.0);
        Ok(hire_core::testing::scripted_output(
            obs,
            0.0,
            target,
            Cce::default(),
        ))
    }
}

#[test]
fn the_labels_of_a_descending_policy_are_the_latch_experts() {
    hire_bench::link_plugins();
    let task = TaskKind::Latch;
    // A scene whose handle has no arm under the home pose (the policy lands on the plate).
    let arm_under_home = |s: u64| {
        let Truth::Latch(t) = Sim::new(task, s, SimConfig::default()).unwrap().truth() else {
            unreachable!()
        };
        let a = (t.theta0 - std::f64::consts::PI).rem_euclid(std::f64::consts::FRAC_PI_2);
        a.min(std::f64::consts::FRAC_PI_2 - a) < 0.35
    };
    let seed = (0..100).find(|s| !arm_under_home(*s)).unwrap();
    let limits = Sim::new(task, seed, SimConfig::default()).unwrap().limits();
    let mut policy = Policy {
        name: "descend".into(),
        reasoner: Box::new(Descend),
        executor: None,
        controller: ControllerPlugin::build(
            &PartConfig::inline("selection-hybrid", toml::Table::new()),
            &limits,
        )
        .unwrap(),
        arbiter: ArbiterPlugin::build(&PartConfig::inline("always-reasoner", toml::Table::new()))
            .unwrap(),
    };
    let profile = Profile {
        max_episode_s: 5.0,
        ..common::tiny_profile()
    };
    // The labels' authority follows a contact-hysteresis replica (HIRE's arbiter), although
    // this policy's own never hands over: every contact it makes gets executor labels.
    let actor = Box::new(|| {
        Ok(ArbiterPlugin::build(&PartConfig::inline(
            "contact-hysteresis",
            toml::Table::new(),
        ))?)
    });
    let (rec, ep) = shadow_rollout(&mut policy, actor, task, seed, &profile, &limits).unwrap();
    assert!(rec.holds.is_empty(), "{:?} {:?}", rec.end, rec.holds);
    assert_eq!(ep.meta.metrics["labels.shadow"], 1.0);
    assert!(
        (ep.meta.duration_s - 5.0).abs() < 0.01,
        "{} {:?} {:?}",
        ep.meta.duration_s,
        rec.end,
        ep.meta.metrics
    );
    assert!(
        (ep.reasoner.len() as i64 - 25).abs() <= 1,
        "{}",
        ep.reasoner.len()
    );
    assert!(
        (ep.wrench.len() as i64 - 500).abs() <= 2,
        "{}",
        ep.wrench.len()
    );
    assert!(ep.reasoner.iter().all(|r| r.obs.views.len() == 2));
    // The first label is the expert's approach toward the hover behind the arm: sideways,
    // where the policy went straight down.
    let first = &ep.reasoner[0];
    let d = first.target.end_position().unwrap() - first.obs.tcp_pose.translation.vector;
    assert!(d.xy().norm() > 0.005, "lateral {d:?}");
    // The policy touched down (its own arbiter never handed over: pure motion) and the expert
    // labelled the contact, under the replica's authority, with its own 3 N press.
    let last = ep.reasoner.last().unwrap();
    assert!(last.obs.tcp_pose.translation.vector.z < 0.01);
    let peak = ep
        .wrench
        .iter()
        .map(|w| w.wrench.force().norm())
        .fold(0.0, f64::max);
    assert!(
        !ep.intervals.is_empty(),
        "the expert's arbiter saw no contact: peak {peak} N, z {}",
        last.obs.tcp_pose.translation.vector.z
    );
    assert!(!ep.executor.is_empty());
    assert!(ep
        .executor
        .iter()
        .any(|s| (s.expert.wrench_target[2].abs() - 3.0).abs() < 1e-9 && s.expert.force_axes[2]));
    assert!(ep.executor.iter().all(|s| s.interval < ep.intervals.len()));
}
