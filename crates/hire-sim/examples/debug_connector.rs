//! Debug helper: push the plug straight down into the socket.
use hire_core::Limits;
use hire_sim::tasks::tool_down;
use hire_sim::{Sim, SimConfig, TaskKind, Truth};

fn main() {
    let arg = |i: usize| -> f64 {
        std::env::args()
            .nth(i)
            .map(|s| s.parse().unwrap())
            .unwrap_or(0.0)
    };
    let (dx, dy, dyaw) = (arg(1), arg(2), arg(3));
    let mut sim = Sim::new(TaskKind::Connector, 1, SimConfig::default()).unwrap();
    let Truth::Connector(t) = sim.truth() else {
        panic!()
    };
    let hover = tool_down(
        t.socket_xy[0] + dx,
        t.socket_xy[1] + dy,
        0.05,
        t.socket_yaw + dyaw,
    );
    let mut c = Limits::default().hold(&hover, 0.125);
    c.hold = false;
    for _ in 0..2000 {
        sim.step(&c);
    }
    let mut low = hover;
    low.translation.vector.z = 0.0;
    c.pose_target = low;
    c.max_vel = [0.02, 0.5];
    for k in 0..3000 {
        sim.step(&c);
        if k % 100 == 0 {
            let p = sim.tcp_pose();
            let w = sim.true_wrench_world();
            let Truth::Connector(t) = sim.truth() else {
                panic!()
            };
            println!("t {:.2} p [{:.4} {:.4} {:.4}] depth {:.4} touch {} f [{:.2} {:.2} {:.2}] rot {:.4}", sim.time().as_secs_f64(), p.translation.x, p.translation.y, p.translation.z, t.depth, t.touching, w.force().x, w.force().y, w.force().z, p.rotation.angle_to(&hover.rotation));
        }
    }
}
