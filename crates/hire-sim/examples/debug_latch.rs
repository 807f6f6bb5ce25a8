//! Debug helper: trace the latch expert.
use hire_core::{Authority, AuthorityArbiter, HybridCommand, HybridController, Limits};
use hire_sim::expert::{script_for, ExpertConfig};
use hire_sim::testing::{HysteresisArbiter, PassThroughController};
use hire_sim::{Sim, SimConfig, TaskKind, Truth};

fn main() {
    let mut sim = Sim::new(TaskKind::Latch, 1, SimConfig::default()).unwrap();
    let mut script = script_for(
        &sim,
        &ExpertConfig {
            recovery_prob: 0.0,
            ..Default::default()
        },
    );
    let mut arb = HysteresisArbiter::default();
    let mut ctl = PassThroughController::default();
    let mut auth = Authority::Reasoner;
    let mut hyb = HybridCommand::motion(sim.tcp_pose(), 0.0);
    println!("truth {:?}", sim.truth());
    for k in 0..12000 {
        if let Some(s) = sim.poll_wrench() {
            auth = arb.update(&s);
        }
        let tk = script.tick(&sim, auth);
        if tk.request_release {
            arb.request_release();
        }
        let ts = sim.time().as_secs_f64();
        if auth == Authority::Reasoner {
            let a = script.plan(ts + 0.05);
            hyb = HybridCommand::motion(a.tcp_target, a.gripper);
        } else if k % 20 == 0 {
            hyb = script.contact(&sim);
        }
        let st = sim.robot_state();
        let bc = Limits::default()
            .clamp(&ctl.step(&hyb, &st, 0.001))
            .unwrap();
        sim.step(&bc);
        if k % 100 == 0 {
            let Truth::Latch(t) = sim.truth() else {
                panic!()
            };
            let p = sim.tcp_pose().translation.vector;
            let w = sim.true_wrench_world();
            let pv = nalgebra::Vector3::new(t.pivot[0], t.pivot[1], 0.0);
            let d = p - pv;
            println!("polar {:.3} r {:.4}", d.y.atan2(d.x), d.xy().norm());
            println!("t {ts:.2} auth {auth:?} p [{:.4} {:.4} {:.4}] f [{:.2} {:.2} {:.2}] ang {:.1} arm {} hub {} stage {} tgt_z {:.4}", p.x, p.y, p.z, w.force().x, w.force().y, w.force().z, t.angle.to_degrees(), t.arm_contact, t.hub_contact, sim.current_stage(), hyb.pose_target.translation.vector.z);
        }
        if sim.done() {
            println!("done {:?}", sim.failure());
            break;
        }
    }
}
