//! `ActionChunk::sample` and `interpolate_pose`: the reasoner's trajectory between and beyond
//! its waypoints.

use hire_core::{interpolate_pose, Action, ActionChunk, Instant, Pose};
use nalgebra::{UnitQuaternion, Vector3};

fn at(x: f64, g: f64) -> Action {
    Action {
        tcp_target: Pose::translation(x, 0.0, 0.0),
        gripper: g,
    }
}

fn chunk(dt: f64) -> ActionChunk {
    ActionChunk {
        t0: Instant::from_secs_f64(1.0),
        dt,
        actions: vec![at(0.0, 0.0), at(1.0, 0.5), at(3.0, 1.0)],
    }
}

fn x_g(c: &ActionChunk, t: f64) -> (f64, f64) {
    let a = c.sample(Instant::from_secs_f64(t)).unwrap();
    (a.tcp_target.translation.x, a.gripper)
}

#[test]
fn sample_interpolates_between_waypoints_and_holds_at_the_ends() {
    let c = chunk(0.1);
    let close = |(x, g): (f64, f64), (ex, eg): (f64, f64)| {
        assert!(
            (x - ex).abs() < 1e-9 && (g - eg).abs() < 1e-9,
            "{x}, {g} vs {ex}, {eg}"
        );
    };
    close(x_g(&c, 1.025), (0.25, 0.125));
    close(x_g(&c, 1.15), (2.0, 0.75));
    close(x_g(&c, 0.5), (0.0, 0.0)); // before t0: the first action
    close(x_g(&c, 1.2), (3.0, 1.0)); // the last waypoint
    close(x_g(&c, 1.25), (3.0, 1.0)); // past the last waypoint, within its period
    close(x_g(&c, 9.0), (3.0, 1.0)); // after the end: held
    assert_eq!(c.t_end(), Instant::from_secs_f64(1.2));
    assert!(ActionChunk {
        actions: vec![],
        ..chunk(0.1)
    }
    .sample(Instant::ZERO)
    .is_none());
}

#[test]
fn a_chunk_without_a_usable_spacing_is_its_first_action() {
    for dt in [0.0, -0.1, f64::NAN] {
        let c = chunk(dt);
        for t in [0.5, 1.0, 1.05, 2.0] {
            assert_eq!(x_g(&c, t), (0.0, 0.0), "dt {dt}, t {t}");
        }
    }
}

#[test]
fn interpolate_pose_slerps_and_clamps_s() {
    let a = Pose::identity();
    let b = Pose::from_parts(
        nalgebra::Translation3::new(1.0, 2.0, 3.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0),
    );
    let m = interpolate_pose(&a, &b, 0.25);
    assert!((m.translation.vector - Vector3::new(0.25, 0.5, 0.75)).norm() < 1e-12);
    assert!((m.rotation.angle() - 0.25).abs() < 1e-12);
    let lo = interpolate_pose(&a, &b, -1.0);
    assert_eq!(lo.translation, a.translation);
    assert!(lo.rotation.angle() < 1e-12);
    assert_eq!(interpolate_pose(&a, &b, 2.0).translation, b.translation);
    // Half a turn apart: the shortest-path slerp is still defined (the fallback in
    // `interpolate_pose` is for a slerp that cannot be computed).
    let c = Pose::from_parts(
        nalgebra::Translation3::new(0.0, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    );
    let h = interpolate_pose(&a, &c, 0.3);
    assert!((h.rotation.angle() - 0.3 * std::f64::consts::PI).abs() < 1e-9);
}
