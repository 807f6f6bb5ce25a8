//! Hybrid controllers against simple plant models of the arm's own motion–force controller.
//!
//! Force plant (1-D, along the task z axis): a mass m on a contact spring k with damping c,
//! driven by the arm's inner force loop `u = g·W_cmd + bias` (gain error g, bias), sensed at
//! 100 Hz (sample and hold) with 0.05 N noise. Stated bound: the measured force converges to
//! W_ref within 2 % + 0.05 N in 4 s, and its peak stays below 1.1·W_ref + 0.2 N plus the
//! excess the inner loop alone would produce (`max(0, (g − 1)·W_ref + bias)`): the outer loop
//! adds at most 10 % + 0.2 N of overshoot (no integrator windup).

mod common;

use hire_core::{
    Frame, HybridCommand, HybridController, Instant, Limits, RobotState, Twist, Wrench,
};
use hire_ime::controller::{Impedance, ImpedanceParams, SelectionHybrid, SelectionHybridParams};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Plant {
    m: f64,
    k: f64,
    c: f64,
    g: f64,
    bias: f64,
    x: f64,
    v: f64,
}

impl Plant {
    fn force(&self) -> f64 {
        self.k * self.x.max(0.0)
    }
    fn step(&mut self, w_cmd: f64, dt: f64) {
        // Semi-implicit Euler at 10 kHz inside each 1 kHz control tick.
        let h = dt / 10.0;
        for _ in 0..10 {
            let a = (self.g * w_cmd + self.bias - self.force() - self.c * self.v) / self.m;
            self.v += a * h;
            self.x += self.v * h;
        }
    }
}

fn force_cmd(w_ref: f64) -> HybridCommand {
    HybridCommand {
        pose_target: Isometry3::identity(),
        wrench_target: Vector6::new(0.0, 0.0, w_ref, 0.0, 0.0, 0.0),
        force_axes: [false, false, true, false, false, false],
        frame: Isometry3::identity(),
        gripper: 0.5,
    }
}

fn state_at(x: f64, sensed: f64) -> RobotState {
    let mut s = RobotState::at_rest(Instant::ZERO, Isometry3::translation(0.0, 0.0, x));
    // The environment pushes back on the tool: sensed external force along -z.
    s.wrench_tcp = Wrench::new(
        Frame::Tcp,
        Vector3::new(0.0, 0.0, -sensed),
        Vector3::zeros(),
    );
    s
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn force_loop_converges_without_overshoot(
        k in 300.0f64..3000.0, zeta in 0.7f64..1.5, g in 0.6f64..1.4, bias in -1.0f64..1.0,
        w_ref in 1.0f64..10.0, seed in any::<u64>(),
    ) {
        let limits = Limits::default();
        // W_ref must be reachable within the wrench limit through the inner loop's gain error.
        prop_assume!(w_ref - bias <= 0.9 * g * limits.max_wrench[2]);
        let mut c = SelectionHybrid::new(SelectionHybridParams::default(), limits.clone()).unwrap();
        let m = 2.0;
        let mut plant = Plant { m, k, c: 2.0 * zeta * (k * m).sqrt(), g, bias: 0.0, x: 0.0, v: 0.0 };
        // Settle at first contact with the bias only.
        plant.bias = bias.max(0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let dt = 1e-3;
        let cmd = force_cmd(w_ref);
        let mut sensed = 0.0;
        let (mut peak, mut tail_sum, mut tail_n) = (0.0f64, 0.0, 0);
        for step in 0..4000 {
            if step % 10 == 0 {
                sensed = plant.force() + 0.05 * (rng.random::<f64>() * 2.0 - 1.0) * 3f64.sqrt();
            }
            let out = c.step(&cmd, &state_at(plant.x, sensed), dt);
            prop_assert!(limits.admits(&out) && !out.hold);
            prop_assert_eq!(out.force_axes, cmd.force_axes);
            prop_assert!(out.wrench_target[0] == 0.0 && out.wrench_target[1] == 0.0);
            plant.bias = bias;
            plant.step(out.wrench_target[2], dt);
            peak = peak.max(plant.force());
            if step >= 3500 {
                tail_sum += plant.force();
                tail_n += 1;
            }
        }
        let final_f = tail_sum / tail_n as f64;
        prop_assert!((final_f - w_ref).abs() < 0.02 * w_ref + 0.05, "final force {} vs W_ref {}", final_f, w_ref);
        // The inner loop alone would settle at g·W_ref + bias: its own static error is not ours.
        let inner_excess = ((g - 1.0) * w_ref + bias).max(0.0);
        prop_assert!(peak <= 1.1 * w_ref + 0.2 + inner_excess, "overshoot: peak {} for W_ref {} (inner excess {})", peak, w_ref, inner_excess);
    }

    /// Motion axes: the setpoint reaches the target, never faster than the twist caps, and a
    /// backend tracking it (first-order, 20 ms) converges too.
    #[test]
    fn motion_axes_converge(d in common::vec3(0.1), rot in common::vec3(0.5), hybrid in any::<bool>()) {
        let limits = Limits::default();
        let mut c: Box<dyn HybridController> = if hybrid {
            Box::new(SelectionHybrid::new(SelectionHybridParams::default(), limits.clone()).unwrap())
        } else {
            Box::new(Impedance::new(ImpedanceParams::default(), limits.clone()).unwrap())
        };
        let start = Isometry3::translation(0.3, 0.0, 0.2);
        let target = Isometry3::from_parts(Translation3::from(start.translation.vector + d), UnitQuaternion::from_scaled_axis(rot));
        let mut cmd = HybridCommand::motion(target, 1.0);
        if hybrid {
            // Force control on task z (zero wrench target, no contact): motion on the others.
            cmd.force_axes = [false, false, true, false, false, false];
        }
        let mut pose = start;
        let dt = 1e-3;
        let mut last_sp = start;
        for _ in 0..3000 {
            let mut s = RobotState::at_rest(Instant::ZERO, pose);
            s.tcp_twist = Twist::zero(Frame::World);
            let out = c.step(&cmd, &s, dt);
            prop_assert!(limits.admits(&out) && !out.hold);
            let dp = (out.pose_target.translation.vector - last_sp.translation.vector).norm();
            let dr = out.pose_target.rotation.angle_to(&last_sp.rotation);
            prop_assert!(dp <= limits.linear_speed_cap() * dt + 1e-12, "setpoint jumped {} m", dp);
            prop_assert!(dr <= limits.angular_speed_cap() * dt + 1e-12, "setpoint turned {} rad", dr);
            last_sp = out.pose_target;
            let a = 1.0 - (-dt / 0.02f64).exp();
            let p = pose.translation.vector + (out.pose_target.translation.vector - pose.translation.vector) * a;
            let r = pose.rotation.slerp(&out.pose_target.rotation, a);
            pose = Isometry3::from_parts(Translation3::from(p), r);
        }
        // Along a force axis the setpoint stays on the measured pose (bumpless switch back to
        // motion): with no contact the tool stays at its start height there.
        let reached = if hybrid { start.translation.vector + Vector3::new(d.x, d.y, 0.0) } else { target.translation.vector };
        prop_assert!((last_sp.translation.vector - reached).norm() < 1e-9);
        prop_assert!(last_sp.rotation.angle_to(&target.rotation) < 1e-9);
        prop_assert!((pose.translation.vector - reached).norm() < 1e-4);
        prop_assert!(pose.rotation.angle_to(&target.rotation) < 1e-3);
    }
}

#[test]
fn non_finite_input_holds() {
    let limits = Limits::default();
    let mut c = SelectionHybrid::new(SelectionHybridParams::default(), limits.clone()).unwrap();
    let good = state_at(0.0, 0.0);
    let out = c.step(&force_cmd(3.0), &good, 1e-3);
    assert!(!out.hold);
    let mut bad = force_cmd(3.0);
    bad.wrench_target[2] = f64::NAN;
    let out = c.step(&bad, &good, 1e-3);
    assert!(out.hold && limits.admits(&out));
    assert_eq!(out.wrench_target, Vector6::zeros());
    let mut nan_state = good.clone();
    nan_state.wrench_tcp.v[2] = f64::INFINITY;
    let out = c.step(&force_cmd(3.0), &nan_state, 1e-3);
    assert!(
        out.hold,
        "a non-finite wrench reading on a force axis holds"
    );
    let mut bad_pose = HybridCommand::motion(Isometry3::identity(), 1.0);
    bad_pose.pose_target.translation.x = f64::NAN;
    let mut imp = Impedance::new(ImpedanceParams::default(), limits.clone()).unwrap();
    let out = imp.step(&bad_pose, &good, 1e-3);
    assert!(
        out.hold
            && out
                .pose_target
                .translation
                .vector
                .iter()
                .all(|x| x.is_finite())
    );
}

#[test]
fn wrench_targets_are_clamped_and_integrator_bounded() {
    let limits = Limits::default();
    let p = SelectionHybridParams::default();
    let mut c = SelectionHybrid::new(p.clone(), limits.clone()).unwrap();
    // No contact ever: the error never closes; the integrator must stay bounded.
    let cmd = force_cmd(1e3);
    for _ in 0..20_000 {
        let out = c.step(&cmd, &state_at(0.0, 0.0), 1e-3);
        assert!(out.wrench_target[2] <= limits.max_wrench[2]);
        assert!(limits.admits(&out));
    }
    assert!(c.integrator()[2].abs() <= p.integral_limit * limits.max_wrench[2] + 1e-12);
}

#[test]
fn controllers_build_from_the_registry() {
    use hire_core::config::PartConfig;
    use hire_core::registry::ControllerPlugin;
    let limits = Limits::default();
    for name in ["selection-hybrid", "impedance"] {
        let part = PartConfig::parse(&format!("type = \"{name}\"")).unwrap();
        assert!(ControllerPlugin::build(&part, &limits).is_ok());
    }
    let build_error = |toml: &str| {
        ControllerPlugin::build(&PartConfig::parse(toml).unwrap(), &limits)
            .err()
            .unwrap()
            .to_string()
    };
    assert!(build_error("type = \"selection-hybrid\"\nkp = -1.0").contains("kp"));
    assert!(build_error("type = \"impedance\"\nki = 1.0").contains("ki"));
}

/// A force axis whose pose target lies inside the surface (the connector: a target 11.6 mm
/// below the socket top while the axis pressed 5.5 N) switches back to motion: the setpoint
/// starts at the measured pose and moves toward the target at the twist cap, so the impedance
/// force grows at most by k·v_max·dt per tick instead of jumping by k·11.6 mm.
#[test]
fn force_to_motion_switch_is_bumpless() {
    let limits = Limits::default();
    let mut c = SelectionHybrid::new(SelectionHybridParams::default(), limits.clone()).unwrap();
    let surface = 0.10;
    let deep = Isometry3::translation(0.3, 0.0, surface - 0.0116);
    let mut press = force_cmd(5.5);
    press.pose_target = deep;
    let dt = 1e-3;
    // Pressing: the tool rests on the surface (the plant is rigid here), the sensed force is
    // the commanded one.
    let at_surface = |sensed: f64| {
        let mut s = state_at(surface, sensed);
        s.tcp_pose.translation.vector.x = 0.3;
        s
    };
    for _ in 0..2000 {
        let out = c.step(&press, &at_surface(5.5), dt);
        assert!(limits.admits(&out) && !out.hold);
        assert!(
            (out.pose_target.translation.z - surface).abs() < 1e-12,
            "the setpoint follows the measured pose along the force axis: {}",
            out.pose_target.translation.z
        );
    }
    // Every axis to motion, the same (deep) target.
    let motion = HybridCommand::motion(deep, press.gripper);
    let mut last_z = surface;
    for k in 0..50 {
        let out = c.step(&motion, &at_surface(5.5), dt);
        let z = out.pose_target.translation.z;
        assert!(
            (last_z - z) <= limits.linear_speed_cap() * dt + 1e-12,
            "tick {k}: the setpoint stepped {} m",
            last_z - z
        );
        last_z = z;
    }
    // Accelerating from rest at the cap: ½·a·t² after 50 ms (2.5 mm at 2 m/s²), not 11.6 mm.
    let t = 0.05;
    let reach = 0.5 * limits.max_acc[0] * t * t + limits.linear_speed_cap() * dt;
    assert!(
        surface - last_z <= reach,
        "50 ms after the switch: {} m below",
        surface - last_z
    );
}
