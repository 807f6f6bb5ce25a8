//! Sim overlays: the defaults spelled out reproduce the training scenes bit for bit, the
//! shipped overlays (configs/overlays/) change the scene truth, and the experts still complete
//! every task on them.

use hire_core::dataset::Episode;
use hire_sim::expert::ExpertConfig;
use hire_sim::testing::expert_episode;
use hire_sim::{SceneOverlay, Sim, SimConfig, TaskKind, Truth};
use std::path::PathBuf;

fn shipped(name: &str) -> SceneOverlay {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs/overlays")
        .join(name);
    SceneOverlay::from_file(&p).unwrap()
}

fn cfg(overlay: SceneOverlay) -> SimConfig {
    SimConfig {
        overlay,
        ..SimConfig::default()
    }
}

fn episode(task: TaskKind, seed: u64, sim: &SimConfig) -> Episode {
    let expert = ExpertConfig {
        recovery_prob: 0.0,
        ..Default::default()
    };
    expert_episode(task, seed, sim, &expert).unwrap()
}

/// Every default value written out: a different code path (parsed ranges) to the same scenes.
const DEFAULTS_SPELLED_OUT: &str = r#"
[transparent]
object_radius = [0.02, 0.025]
object_height = [0.05, 0.10]
object_x = [-0.02, 0.02]
object_y = [-0.02, 0.02]
object_friction = 0.8
[connector]
socket_x = [-0.003, 0.003]
socket_y = [-0.003, 0.003]
socket_yaw_deg = [-2.0, 2.0]
wall_friction = 0.3
[latch]
pivot_x = [-0.01, 0.01]
pivot_y = [-0.01, 0.01]
start_angle = [-0.4, 0.4]
friction_torque = [0.02, 0.04]
arm_length = 0.045
contact_radius = 0.03
"#;

#[test]
fn the_defaults_written_out_give_the_same_episodes_and_the_config_omits_them() {
    let o = SceneOverlay::from_toml_str(DEFAULTS_SPELLED_OUT, "defaults.toml").unwrap();
    assert!(o.is_default());
    let text = serde_json::to_string(&SimConfig::default()).unwrap();
    assert!(!text.contains("overlay"), "{text}");
    for task in TaskKind::ALL {
        let a = episode(task, 5, &SimConfig::default());
        let b = episode(task, 5, &cfg(o.clone()));
        assert_eq!(a.meta.stages, b.meta.stages, "{task}");
        assert_eq!(a.wrench.len(), b.wrench.len(), "{task}");
        assert!(
            a.wrench.iter().zip(&b.wrench).all(|(x, y)| x == y),
            "{task}"
        );
        let ta = Sim::new(task, 5, SimConfig::default()).unwrap().truth();
        let tb = Sim::new(task, 5, cfg(o.clone())).unwrap().truth();
        assert_eq!(ta, tb, "{task}");
    }
}

#[test]
fn the_latch_overlay_moves_the_pivot_and_lengthens_the_arm_and_the_expert_still_turns_it() {
    let o = shipped("latch-shifted.toml");
    for seed in [1, 2, 3] {
        let sim = Sim::new(TaskKind::Latch, seed, cfg(o.clone())).unwrap();
        let Truth::Latch(t) = sim.truth() else {
            panic!("latch truth")
        };
        assert!((0.015..0.025).contains(&t.pivot[0]), "{t:?}");
        assert!((-0.02..-0.01).contains(&t.pivot[1]), "{t:?}");
        assert_eq!((t.arm_length, t.contact_radius), (0.052, 0.036));
        let Truth::Latch(d) = Sim::new(TaskKind::Latch, seed, SimConfig::default())
            .unwrap()
            .truth()
        else {
            panic!("latch truth")
        };
        assert!(t.polar_radius() > d.polar_radius() + 0.005);
        let ep = episode(TaskKind::Latch, seed, &cfg(o.clone()));
        assert!(
            ep.meta.stages.iter().all(|s| s.success),
            "seed {seed}: {:?} {:?}",
            ep.meta.stages,
            ep.meta.metrics
        );
        let r = ep.intervals[0].manifold_params["radius"];
        assert!((r - t.polar_radius()).abs() < 1e-12);
    }
}

#[test]
fn the_connector_overlay_moves_the_socket_and_the_expert_still_mates() {
    let o = shipped("connector-far.toml");
    for seed in [1, 2, 3] {
        let Truth::Connector(t) = Sim::new(TaskKind::Connector, seed, cfg(o.clone()))
            .unwrap()
            .truth()
        else {
            panic!("connector truth")
        };
        assert!((0.005..0.009).contains(&t.socket_xy[0]), "{t:?}");
        assert!((-0.008..-0.004).contains(&t.socket_xy[1]), "{t:?}");
        assert!((3f64.to_radians()..6f64.to_radians()).contains(&t.socket_yaw));
        let ep = episode(TaskKind::Connector, seed, &cfg(o.clone()));
        assert!(
            ep.meta.stages.iter().all(|s| s.success),
            "seed {seed}: {:?}",
            ep.meta.stages
        );
    }
}

#[test]
fn the_transparent_overlay_makes_taller_wider_objects_and_the_expert_still_places_them() {
    let o = shipped("transparent-tall.toml");
    let mut done = 0;
    for seed in [1, 2, 3] {
        let Truth::Transparent(t) = Sim::new(TaskKind::Transparent, seed, cfg(o.clone()))
            .unwrap()
            .truth()
        else {
            panic!("transparent truth")
        };
        assert!((0.10..0.13).contains(&t.height), "{t:?}");
        match t.shape {
            hire_sim::tasks::transparent::Shape::Cylinder { r } => {
                assert!((0.026..0.03).contains(&r), "{r}")
            }
            s => panic!("{s:?}"),
        }
        let ep = episode(TaskKind::Transparent, seed, &cfg(o.clone()));
        done += usize::from(ep.meta.stages.iter().all(|s| s.success));
    }
    // The expert places most training-distribution objects too (not all: see tasks.md).
    assert!(done >= 2, "{done} of 3");
}
