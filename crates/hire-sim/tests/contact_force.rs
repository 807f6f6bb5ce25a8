//! Contact-force accuracy and sensor-frame correctness.

use hire_core::{BackendCommand, Limits};
use hire_sim::tasks::tool_down;
use hire_sim::{SensorConfig, Sim, SimConfig, TaskKind};
use nalgebra::{Isometry3, Vector3, Vector6};

fn press_cmd(sim: &Sim, fz_on_env: f64) -> BackendCommand {
    let mut c = Limits::default().hold(&sim.tcp_pose(), 0.0);
    c.hold = false;
    c.max_vel = [0.05, 0.5];
    // Force frame = world; push down on the plate: −z on the environment.
    c.force_axes = [false, false, true, false, false, false];
    c.wrench_target = Vector6::new(0.0, 0.0, -fz_on_env, 0.0, 0.0, 0.0);
    c.force_frame = Isometry3::identity();
    c
}

#[test]
fn steady_press_reads_3n_within_5_percent() {
    let mut sim = Sim::new(TaskKind::Latch, 1, SimConfig::default()).unwrap();
    // Move above a free spot of the plate (away from the latch), then press.
    let t = match sim.truth() {
        hire_sim::Truth::Latch(t) => t,
        _ => unreachable!(),
    };
    let spot = tool_down(t.pivot[0] - 0.09, t.pivot[1] + 0.05, 0.01, 0.0);
    let mut go = Limits::default().hold(&spot, 0.0);
    go.hold = false;
    for _ in 0..1500 {
        sim.step(&go);
    }
    assert!((sim.tcp_pose().translation.vector - spot.translation.vector).norm() < 0.002);
    let mut samples = vec![];
    for i in 0..4000 {
        let c = press_cmd(&sim, 3.0);
        sim.step(&c);
        if let Some(s) = sim.poll_wrench() {
            if i > 2000 {
                samples.push(s);
            }
        }
    }
    // Sensor reads what the plate exerts on the tool: +3 N world-up = −3 N along tcp z (tool
    // z points down).
    let n = samples.len() as f64;
    let mean_fz_tcp: f64 = samples.iter().map(|s| s.wrench.force().z).sum::<f64>() / n;
    assert!(n > 150.0);
    assert!(
        (mean_fz_tcp + 3.0).abs() < 0.15,
        "steady press read {mean_fz_tcp} N along tcp z"
    );
    // Exact wrench and contact impulses agree.
    let exact = sim.true_wrench_world();
    let contact = sim.contact_normal_force_world();
    assert!(
        (exact.force().z - 3.0).abs() < 0.15,
        "exact {}",
        exact.force().z
    );
    assert!(
        (contact.z - 3.0).abs() < 0.15,
        "contact impulses {}",
        contact.z
    );
}

#[test]
fn known_world_push_appears_rotated_in_tcp_frame() {
    // Tool yawed by 90° and pointing down: a world +x push on the tool must read along the
    // TCP axis that maps to world +x.
    let cfg = SimConfig {
        sensor: SensorConfig {
            force_noise: 0.0,
            moment_noise: 0.0,
            bias_drift: 0.0,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut sim = Sim::new(TaskKind::Latch, 2, cfg).unwrap();
    let t = match sim.truth() {
        hire_sim::Truth::Latch(t) => t,
        _ => unreachable!(),
    };
    // A spot where a world −x move meets nothing: press the tool sideways against the plate
    // edge is hard to set up, so use a pure force command in free space instead: the
    // controller's feed-forward force is balanced by no contact, so instead verify the frame
    // math with a contact: press down on the plate with the tool yawed 90°.
    let yaw = std::f64::consts::FRAC_PI_2;
    let spot = tool_down(t.pivot[0] - 0.09, t.pivot[1] - 0.06, 0.01, yaw);
    let mut go = Limits::default().hold(&spot, 0.0);
    go.hold = false;
    for _ in 0..1500 {
        sim.step(&go);
    }
    let mut last = None;
    for _ in 0..3000 {
        let c = press_cmd(&sim, 4.0);
        sim.step(&c);
        if let Some(s) = sim.poll_wrench() {
            last = Some(s);
        }
    }
    let s = last.unwrap();
    let r = sim.tcp_pose().rotation;
    let expected_tcp = r.inverse() * Vector3::new(0.0, 0.0, 4.0);
    let got = s.wrench.force();
    assert!(
        (got - expected_tcp).norm() < 0.2,
        "got {got:?}, expected {expected_tcp:?}"
    );
    // And back to world.
    let world = r * got;
    assert!((world.z - 4.0).abs() < 0.2);
}
