//! The expert in the loop ([`hire_sim::expert::Shadow`]): the labels are the expert's, not
//! the actor's; a shadow of the expert's own actions records the expert's own episode; at the
//! latch end-stop a policy that keeps pressing is labelled "unload, then lift", under the
//! policy's own executor authority when the shadow follows the policy's arbiter.

use hire_core::dataset::Episode;
use hire_core::{ActionChunk, Authority, HybridCommand, HybridController, Limits};
use hire_sim::expert::{run_episode, ExpertConfig, RecordConfig, Shadow};
use hire_sim::testing::{HysteresisArbiter, PassThroughController};
use hire_sim::{Sim, SimConfig, TaskKind};

fn rec() -> RecordConfig {
    RecordConfig {
        images: false,
        ..Default::default()
    }
}

fn shadow(sim: &Sim) -> Shadow {
    Shadow::new(sim, &rec(), Box::new(HysteresisArbiter::default()))
}

/// Drive `sim` with `actor`'s labels exactly as `run_episode` drives it with the expert's,
/// until `freeze(sim)`; from then on the actor repeats its last command. `watcher` labels
/// every tick. Stops at the horizon, a failure, or `max_s`.
fn drive(
    sim: &mut Sim,
    actor: &mut Shadow,
    watcher: &mut Shadow,
    freeze: &dyn Fn(&Sim) -> bool,
    max_s: f64,
) {
    let mut controller = PassThroughController::default();
    let limits = Limits::default();
    let mut chunk: Option<ActionChunk> = None;
    let mut hybrid = HybridCommand::motion(sim.tcp_pose(), sim.robot_state().gripper);
    let mut frozen = false;
    while sim.time().as_secs_f64() < max_s.min(sim.horizon_s()) && sim.failure().is_none() {
        let t = sim.time();
        let samples: Vec<_> = sim.poll_wrench().into_iter().collect();
        watcher.tick(sim, &samples);
        let l = actor.tick(sim, &samples);
        frozen |= freeze(sim);
        if !frozen {
            if l.switched && l.auth == Authority::Reasoner {
                chunk = None;
            }
            match l.auth {
                Authority::Reasoner => {
                    if l.chunk.is_some() {
                        chunk = l.chunk;
                    }
                    if chunk.is_none() || l.switched {
                        chunk = Some(actor.plan_chunk(t));
                    }
                    if let Some(a) = chunk.as_ref().and_then(|c| c.sample(t)) {
                        hybrid = HybridCommand::motion(a.tcp_target, a.gripper);
                    }
                }
                Authority::Executor => {
                    if let Some(h) = l.hybrid {
                        hybrid = h;
                    }
                }
            }
        }
        let state = sim.robot_state();
        let bc = controller.step(&hybrid, &state, sim.dt());
        sim.step(
            &limits
                .clamp(&bc)
                .unwrap_or_else(|_| limits.hold(&state.tcp_pose, 0.0)),
        );
    }
}

fn well_formed(ep: &Episode) {
    let n = (ep.meta.duration_s / 0.2).floor() as usize;
    assert!(ep.reasoner.len() == n || ep.reasoner.len() == n + 1);
    assert!(ep.reasoner.iter().all(|r| r.target.actions.len() == 10));
    let want = (ep.meta.duration_s * 100.0).round() as i64;
    assert!(
        (ep.wrench.len() as i64 - want).abs() <= 1,
        "{}",
        ep.wrench.len()
    );
    assert!(ep.executor.iter().all(|s| s.interval < ep.intervals.len()));
    assert!(ep.intervals.iter().all(|iv| iv.end >= iv.start));
}

#[test]
fn a_still_robot_is_labelled_with_the_experts_plan_not_its_own_actions() {
    for task in TaskKind::ALL {
        let mut sim = Sim::new(task, 4, SimConfig::default()).unwrap();
        let start = sim.tcp_pose();
        let mut sh = shadow(&sim);
        let hold = sim.limits().hold(&start, sim.robot_state().gripper);
        while sim.time().as_secs_f64() < 3.0 {
            let s = sim.poll_wrench();
            sh.tick(&sim, s.as_slice());
            sim.step(&hold);
        }
        let ep = sh.finish(&sim);
        well_formed(&ep);
        assert_eq!(ep.meta.metrics["labels.shadow"], 1.0);
        // The robot stayed put; the labels move toward the task (the expert's approach).
        let moved = (sim.tcp_pose().translation.vector - start.translation.vector).norm();
        assert!(moved < 1e-3, "{task}: the robot moved {moved} m");
        let last = ep.reasoner.last().unwrap();
        let target = last.target.end_position().unwrap();
        let d = (target - last.obs.tcp_pose.translation.vector).norm();
        assert!(d > 0.01, "{task}: label {d} m from the robot");
    }
}

#[test]
fn shadowing_the_nominal_expert_records_the_nominal_experts_own_episode() {
    let nominal = ExpertConfig {
        noise: 0.0,
        recovery_prob: 0.0,
        fault: None,
        approach_offset_prob: 0.0,
        ..ExpertConfig::default()
    };
    let task = TaskKind::Latch;
    let own = run_episode(
        task,
        9,
        &SimConfig::default(),
        &nominal,
        &rec(),
        &mut HysteresisArbiter::default(),
        &mut PassThroughController::default(),
    )
    .unwrap();
    let mut sim = Sim::new(task, 9, SimConfig::default()).unwrap();
    let (mut actor, mut watcher) = (shadow(&sim), shadow(&sim));
    drive(
        &mut sim,
        &mut actor,
        &mut watcher,
        &|_| false,
        own.meta.duration_s,
    );
    let ep = watcher.finish(&sim);
    well_formed(&ep);
    assert!(own.meta.stages.iter().all(|s| s.success));
    assert_eq!(ep.meta.stages, own.meta.stages);
    let n = ep.wrench.len().min(own.wrench.len());
    assert!(n + 2 >= own.wrench.len(), "{n} of {}", own.wrench.len());
    assert!(
        ep.wrench[..n] == own.wrench[..n],
        "the wrench streams differ"
    );
    assert_eq!(ep.intervals.len(), own.intervals.len());
    assert!(ep.reasoner.len() + 1 >= own.reasoner.len());
    for (i, (a, b)) in ep.reasoner.iter().zip(&own.reasoner).enumerate() {
        assert!(a.target == b.target, "reasoner label {i} differs");
    }
    assert_eq!(ep.executor.len(), own.executor.len());
    for (i, (a, b)) in ep.executor.iter().zip(&own.executor).enumerate() {
        assert!(a.expert == b.expert, "executor label {i} differs");
    }
}

/// A latch episode of `seed` in which the actor (the expert) stops acting at the end-stop and
/// keeps pressing: the simulator at 12 s, the watcher's labels and the end-stop time. The
/// watcher follows the actor's arbiter when `follow`.
fn pressing_past_the_end_stop(seed: u64, follow: bool) -> (Sim, Episode, hire_core::Instant) {
    let mut sim = Sim::new(TaskKind::Latch, seed, SimConfig::default()).unwrap();
    let mut actor = shadow(&sim);
    let mut watcher = shadow(&sim);
    if follow {
        watcher = watcher.following(Box::new(HysteresisArbiter::default()));
    }
    let at_stop = |s: &Sim| s.stage_outcomes()[1].success;
    drive(&mut sim, &mut actor, &mut watcher, &at_stop, 12.0);
    let ep = watcher.finish(&sim);
    well_formed(&ep);
    let t_stop = ep.meta.stages[1].t.expect("the actor reached the end-stop");
    (sim, ep, t_stop)
}

#[test]
fn following_the_policys_arbiter_labels_its_executor_states_after_the_expert_released() {
    for seed in [2, 5] {
        let (sim, ep, t_stop) = pressing_past_the_end_stop(seed, true);
        // The actor keeps pressing (> 2 N), so the policy-side arbiter never releases: one
        // interval, open to the end, where the expert's own released after its unload.
        assert!(sim.tcp_pose().translation.vector.z < 0.005);
        assert_eq!(ep.intervals.len(), 1, "{:?}", ep.intervals.len());
        assert_eq!(ep.intervals[0].end, sim.time());
        // Executor labels run to the end: the 3 N press, the unload, then "lift straight up"
        // (no force axes, zero wrench, the target above the tool).
        let last = ep.executor.last().unwrap();
        assert!(last.state.t.as_secs_f64() > sim.time().as_secs_f64() - 0.05);
        let lifts = ep
            .executor
            .iter()
            .filter(|s| s.state.t > t_stop)
            .filter(|s| {
                !s.expert.force_axes.iter().any(|a| *a)
                    && s.expert.wrench_target.iter().all(|w| *w == 0.0)
                    && s.expert.pose_target.translation.vector.z
                        > s.state.tcp_pose.translation.vector.z + 0.01
            })
            .count();
        let after = ep.executor.iter().filter(|s| s.state.t > t_stop).count();
        assert!(
            lifts > after / 2,
            "seed {seed}: {lifts} lift labels of {after} after the end-stop"
        );
        // Under the policy's authority the 5 Hz samples of that time count as contact.
        assert!(ep
            .reasoner
            .iter()
            .filter(|r| r.obs.t > t_stop)
            .all(|r| r.in_contact));
    }
}

#[test]
fn at_the_latch_end_stop_a_policy_that_keeps_pressing_is_labelled_unload_then_lift() {
    for seed in [2, 5] {
        let (sim, ep, t_stop) = pressing_past_the_end_stop(seed, false);
        // The policy kept pressing: the tool is still on the plate at the end.
        assert!(sim.tcp_pose().translation.vector.z < 0.005);
        // Contact labels after the end-stop: first the 3 N press, then unloaded to ~0 N.
        let after: Vec<f64> = ep
            .executor
            .iter()
            .filter(|s| s.state.tcp_pose.translation.vector.z < 0.01)
            .skip_while(|s| s.expert.wrench_target[2].abs() < 2.5)
            .map(|s| s.expert.wrench_target[2].abs())
            .collect();
        assert!(after.iter().any(|f| *f < 0.3), "no unload in {after:?}");
        // Free-space labels after the unload: lift (targets above the tool).
        let lifts = ep
            .reasoner
            .iter()
            .filter(|r| r.obs.t > t_stop && !r.in_contact)
            .filter(|r| {
                let z0 = r.obs.tcp_pose.translation.vector.z;
                r.target.end_position().unwrap().z > z0 + 0.01
            })
            .count();
        assert!(lifts >= 3, "seed {seed}: {lifts} lift labels");
    }
}
