//! The registry listing groups plugins by trait and includes plugins registered outside
//! hire-core (as here, in a test crate) exactly like built-in ones.

use hire_core::registry::{all_registries, listing, ControllerPlugin};
use hire_core::{BackendCommand, HybridCommand, HybridController, Limits, RobotState};

struct Passthrough(Limits);
impl HybridController for Passthrough {
    fn step(&mut self, cmd: &HybridCommand, _s: &RobotState, _dt: f64) -> BackendCommand {
        let mut c = self.0.hold(&cmd.pose_target, cmd.gripper);
        c.hold = false;
        c
    }
    fn reset(&mut self) {}
}
hire_core::register_controller!("reg-test-passthrough", "copies the pose target", |_, l| {
    Ok(Box::new(Passthrough(l.clone())))
});

#[test]
fn listing_has_every_trait_in_order_and_the_test_plugin() {
    let regs = all_registries();
    let names: Vec<&str> = regs.iter().map(|(n, _)| *n).collect();
    assert_eq!(
        names,
        vec![
            "Resampler",
            "HistoryEncoder",
            "InteractionManifold",
            "HybridController",
            "AuthorityArbiter",
            "Method"
        ]
    );
    let ctrl = &regs[3].1.as_ref().unwrap();
    assert!(ctrl
        .iter()
        .any(|p| p.name == "reg-test-passthrough" && p.summary == "copies the pose target"));
    let text = listing();
    let ctrl_at = text.find("HybridController").unwrap();
    let plugin_at = text.find("reg-test-passthrough").unwrap();
    let arb_at = text.find("AuthorityArbiter").unwrap();
    assert!(ctrl_at < plugin_at && plugin_at < arb_at, "{text}");
    assert_eq!(ControllerPlugin::names(), vec!["reg-test-passthrough"]);
}

#[test]
fn built_plugin_gets_the_limits() {
    let part = hire_core::config::PartConfig::parse("type = \"reg-test-passthrough\"").unwrap();
    let limits = Limits::default();
    let mut c = ControllerPlugin::build(&part, &limits).unwrap();
    let cmd = HybridCommand::motion(hire_core::Pose::identity(), 0.5);
    let out = c.step(
        &cmd,
        &RobotState::at_rest(hire_core::Instant::ZERO, hire_core::Pose::identity()),
        1e-3,
    );
    assert!(limits.admits(&out));
    assert_eq!(out.gripper, 0.5);
}
