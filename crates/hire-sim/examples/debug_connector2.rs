//! Debug: run the connector expert and dump contacts while stuck.
use hire_core::{Authority, AuthorityArbiter, HybridCommand, HybridController, Limits};
use hire_sim::expert::{script_for, ExpertConfig};
use hire_sim::testing::{HysteresisArbiter, PassThroughController};
use hire_sim::{Sim, SimConfig, TaskKind};

fn main() {
    let seed: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(2);
    let mut sim = Sim::new(TaskKind::Connector, seed, SimConfig::default()).unwrap();
    let mut script = script_for(&sim, &ExpertConfig::default());
    let mut arb = HysteresisArbiter::default();
    let mut ctl = PassThroughController::default();
    let mut auth = Authority::Reasoner;
    let mut hyb = HybridCommand::motion(sim.tcp_pose(), 0.0);
    for k in 0..8000 {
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
        if k == 4500 {
            for (i, mn, mx) in sim.collider_aabbs() {
                println!("aabb {i}: {mn:.5?} .. {mx:.5?}");
            }
        }
        if k % 500 == 0 && k > 3500 && k < 7000 {
            let p = sim.tcp_pose();
            println!("t {ts:.2} {auth:?} p {:.4} {:.4} {:.4} rot {:?} contacts {:?} fingers? gripper {:.3}", p.translation.x, p.translation.y, p.translation.z, p.rotation.euler_angles(), sim.gripper_contacts(), st.gripper);
        }
    }
}
