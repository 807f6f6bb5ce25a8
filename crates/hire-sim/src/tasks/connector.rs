//! EV connector mating and demating (insertion manifold), wrist view only.
//!
//! A square plug (10 mm, held in the gripper; the TCP is the plug tip) is inserted downward
//! into a socket block whose pose is uncertain (±3 mm, ±2° yaw). The 11 mm hole (0.5 mm
//! clearance per side) has a 2.5 mm × 45° chamfer, walls with friction 0.3, and a seating
//! detent ("click"): over the last millimetres before the seat an elastic latch resists with up
//! to 4 N and then snaps free.
//!
//! Stages: **contact** (plug touches the socket, ‖F‖ < 15 N), **acquisition** (tip ≥ 2 mm inside
//! the opening, laterally within 1 mm of the axis), **insertion** (seated: depth ≥ 18.5 mm
//! past the click), **extraction-return** (pulled out and back home, out of contact).
//! Overload (‖F‖ > 15 N) fails.

use super::{mat, tool_down, GripperGeom, SceneCtx, Stages, TaskKind, TaskScene, Truth};
use crate::config::Variation;
use crate::convert::iso_to_g;
#[cfg(test)]
use crate::convert::v_to_g;
use ::nalgebra::{Isometry3, Point3, Vector3, Vector6};
use hire_core::dataset::{DecisionPoint, StageOutcome};
use hire_core::Pose;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Socket top surface height (m).
pub const SOCKET_TOP: f64 = 0.03;
/// Depth of the hole from the top to its floor (m).
pub const HOLE_DEPTH: f64 = 0.02;
/// Depth at which the plug counts as seated (m).
pub const SEATED_DEPTH: f64 = 0.0185;
/// Hole half width (m).
pub const HOLE_HALF: f64 = 0.0055;
/// Plug half width (m).
pub const PLUG_HALF: f64 = 0.005;
/// Chamfer width (m).
pub const CHAMFER: f64 = 0.0025;
/// Plug length (m).
pub const PLUG_LEN: f64 = 0.025;
/// Detent: active depth range (m) and peak force (N).
pub const DETENT: [f64; 3] = [0.014, 0.017, 4.0];
/// Hover height of the plug tip above the socket top at the aliased pre/post states (m).
pub const HOVER_ABOVE: f64 = 0.02;

/// Ground truth of the connector scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConnectorTruth {
    /// Socket hole axis position (world x, y) (m).
    pub socket_xy: [f64; 2],
    /// Socket yaw (rad).
    pub socket_yaw: f64,
    /// Insertion depth of the plug tip below the socket top (m; negative = above).
    pub depth: f64,
    /// Lateral offset of the tip from the hole axis (m).
    pub lateral: f64,
    /// Whether the detent clicked.
    pub clicked: bool,
    /// Whether the plug touches the socket now.
    pub touching: bool,
    /// Number of contact episodes that ended without acquisition (failed acquisitions).
    pub failed_acquisitions: u32,
}

/// The connector scene.
pub struct ConnectorScene {
    xy: [f64; 2],
    wall_friction: f64,
    yaw: f64,
    socket: Vec<ColliderHandle>,
    plug: Option<ColliderHandle>,
    stages: Stages,
    depth: f64,
    lateral: f64,
    clicked: bool,
    touching: bool,
    was_touching: bool,
    acquired_this_contact: bool,
    failed: u32,
    overload: bool,
    peak: f64,
    max_depth: f64,
    /// The middle of the socket position's range (world x, y; m).
    nominal: [f64; 2],
    /// The plug tip relative to the hole axis at the first touch (world x, y; m).
    first_touch: Option<::nalgebra::Vector2<f64>>,
}

impl ConnectorScene {
    /// A randomized scene (socket pose uncertain by ±3 mm and ±2°; unseen: ±5 mm, ±4°).
    ///
    /// `overlay` sets the training distribution's socket ranges and the wall friction
    /// ([`crate::overlay`]); an unseen variation keeps its own socket ranges.
    pub fn random(
        rng: &mut ChaCha8Rng,
        variation: Variation,
        overlay: &crate::overlay::ConnectorOverlay,
    ) -> Self {
        use crate::overlay::draw;
        let yaw_rad = |r: [f64; 2]| [r[0].to_radians(), r[1].to_radians()];
        let (rx, ry, ryaw) = match variation {
            Variation::Train => (
                overlay.socket_x,
                overlay.socket_y,
                yaw_rad(overlay.socket_yaw_deg),
            ),
            Variation::Unseen(_) => {
                let (d, a) = (0.005, 4f64.to_radians());
                ([-d, d], [-d, d], [-a, a])
            }
        };
        ConnectorScene {
            nominal: [0.5 * (rx[0] + rx[1]), 0.5 * (ry[0] + ry[1])],
            xy: [draw(rng, rx), draw(rng, ry)],
            yaw: draw(rng, ryaw),
            wall_friction: overlay.wall_friction,
            socket: vec![],
            plug: None,
            stages: Stages::new(TaskKind::Connector.stage_names()),
            depth: -1.0,
            lateral: 1.0,
            clicked: false,
            touching: false,
            was_touching: false,
            acquired_this_contact: false,
            failed: 0,
            overload: false,
            peak: 0.0,
            max_depth: -1.0,
            first_touch: None,
        }
    }

    fn socket_frame(&self) -> Isometry3<f64> {
        Isometry3::new(
            Vector3::new(self.xy[0], self.xy[1], 0.0),
            Vector3::new(0.0, 0.0, self.yaw),
        )
    }

    /// The aliased hover pose: plug tip `HOVER_ABOVE` above the hole, aligned.
    pub fn hover_pose(&self) -> Pose {
        tool_down(self.xy[0], self.xy[1], SOCKET_TOP + HOVER_ABOVE, self.yaw)
    }
}

/// The nominal home pose of the connector task (plug tip, world ← tcp).
pub fn home() -> Pose {
    tool_down(-0.06, 0.0, 0.13, 0.0)
}

impl TaskScene for ConnectorScene {
    fn kind(&self) -> TaskKind {
        TaskKind::Connector
    }
    fn instruction(&self) -> String {
        "plug the connector into the socket until it clicks, pull it out and return".into()
    }
    fn horizon_s(&self) -> f64 {
        25.0
    }
    fn home(&self) -> Pose {
        home()
    }
    fn views(&self) -> &'static [crate::View] {
        &[crate::View::Wrist]
    }
    fn gripper_geom(&self) -> GripperGeom {
        GripperGeom {
            tool_length: PLUG_LEN,
            initial_gap: 2.0 * PLUG_HALF,
        }
    }
    fn finger_stop(&self) -> Option<f64> {
        Some(2.0 * PLUG_HALF)
    }
    fn global_camera(&self) -> Pose {
        crate::sim::look_at(
            &Point3::new(-0.2, 0.0, 0.25),
            &Point3::new(0.0, 0.0, 0.03),
            &Vector3::z(),
        )
    }

    fn build(&mut self, world: &mut PhysicsWorld, gripper: RigidBodyHandle) {
        world.insert_collider(
            ColliderBuilder::cuboid(0.3, 0.3, 0.01)
                .translation(Vector::new(0.0, 0.0, -0.01))
                .user_data(mat(0.45)),
            None,
        );
        let sf = self.socket_frame();
        let outer = 0.03;
        let a = HOLE_HALF;
        let c = CHAMFER;
        let wall_top = SOCKET_TOP - c;
        let floor_top = SOCKET_TOP - HOLE_DEPTH;
        let friction = self.wall_friction as f32;
        let mut add = |b: ColliderBuilder, local: Isometry3<f64>, world: &mut PhysicsWorld| {
            let h = world.insert_collider(
                b.position(iso_to_g(&(sf * local)))
                    .friction(friction)
                    .user_data(mat(0.3)),
                None,
            );
            self.socket.push(h);
        };
        // Floor of the block.
        add(
            ColliderBuilder::cuboid(outer as f32, outer as f32, (floor_top / 2.0) as f32),
            Isometry3::translation(0.0, 0.0, floor_top / 2.0),
            world,
        );
        let wh = (wall_top - floor_top) / 2.0;
        let wz = floor_top + wh;
        let side = (outer - a) / 2.0;
        let uh = c / 2.0;
        let uz = wall_top + uh;
        let uside = (outer - a - c) / 2.0;
        for s in [-1.0, 1.0] {
            // Lower walls: ±x (full y), ±y (between the x walls).
            // Plain cuboids only: box–box contacts are exact (SAT), GJK-based shapes (round,
            // convex hulls) carry a ~0.5 mm tolerance that would close a 0.5 mm clearance.
            add(
                ColliderBuilder::cuboid(side as f32, outer as f32, wh as f32),
                Isometry3::translation(s * (a + side), 0.0, wz),
                world,
            );
            add(
                ColliderBuilder::cuboid(a as f32, side as f32, wh as f32),
                Isometry3::translation(0.0, s * (a + side), wz),
                world,
            );
            // Upper walls (the top c of the block), set back by the chamfer width.
            add(
                ColliderBuilder::cuboid(uside as f32, outer as f32, uh as f32),
                Isometry3::translation(s * (a + c + uside), 0.0, uz),
                world,
            );
            add(
                ColliderBuilder::cuboid((a + c) as f32, uside as f32, uh as f32),
                Isometry3::translation(0.0, s * (a + c + uside), uz),
                world,
            );
        }
        // Chamfer slabs on the four edges: a thin box whose face is the 45° slope from
        // (a, wall_top) to (a + c, top), lying in the wall material.
        let th = 0.002;
        let r2 = std::f64::consts::FRAC_1_SQRT_2;
        for k in 0..4 {
            let rot = Isometry3::rotation(Vector3::new(
                0.0,
                0.0,
                k as f64 * std::f64::consts::FRAC_PI_2,
            ));
            let mid = Vector3::new(a + c / 2.0, 0.0, (wall_top + SOCKET_TOP) / 2.0);
            let n = Vector3::new(r2, 0.0, -r2);
            let slab = Isometry3::new(
                mid + n * th,
                Vector3::new(0.0, -std::f64::consts::FRAC_PI_4, 0.0),
            );
            add(
                ColliderBuilder::cuboid(
                    (c * std::f64::consts::SQRT_2 / 2.0) as f32,
                    outer as f32,
                    th as f32,
                ),
                rot * slab,
                world,
            );
        }
        let plug = world.insert_collider(
            ColliderBuilder::cuboid(PLUG_HALF as f32, PLUG_HALF as f32, (PLUG_LEN / 2.0) as f32)
                .translation(Vector::new(0.0, 0.0, -(PLUG_LEN / 2.0) as f32))
                .density(0.0)
                .friction(friction)
                .user_data(mat(0.9)),
            Some(gripper),
        );
        self.plug = Some(plug);
    }

    fn env_wrench(&self, ctx: &SceneCtx, _world: &PhysicsWorld) -> Vector6<f64> {
        let mut w = Vector6::zeros();
        let d = SOCKET_TOP - ctx.tcp.translation.vector.z;
        let rel =
            ctx.tcp.translation.vector.xy() - ::nalgebra::Vector2::new(self.xy[0], self.xy[1]);
        if d > DETENT[0] && d < DETENT[1] && rel.norm() < 0.0015 {
            let s = ((d - DETENT[0]) / (DETENT[1] - DETENT[0]) * std::f64::consts::PI).sin();
            // Resists the motion: up while inserting, down while extracting.
            let dir = if ctx.v.z <= 0.0 { 1.0 } else { -1.0 };
            w[2] = dir * DETENT[2] * s;
        }
        w
    }

    fn update(&mut self, ctx: &SceneCtx, world: &mut PhysicsWorld, _gripper: RigidBodyHandle) {
        let p = ctx.tcp.translation.vector;
        self.depth = SOCKET_TOP - p.z;
        self.max_depth = self.max_depth.max(self.depth);
        self.lateral = (p.xy() - ::nalgebra::Vector2::new(self.xy[0], self.xy[1])).norm();
        if self.depth > DETENT[1] && self.lateral < 0.0015 {
            self.clicked = true;
        }
        self.touching = self.plug.is_some_and(|pl| {
            self.socket.iter().any(|s| {
                world
                    .contact_pair(pl, *s)
                    .is_some_and(|c| c.has_any_active_contact())
            })
        });
        if self.touching && self.first_touch.is_none() {
            self.first_touch = Some(p.xy() - ::nalgebra::Vector2::new(self.xy[0], self.xy[1]));
        }
        let f = ctx.ext_world.fixed_rows::<3>(0).norm();
        self.peak = self.peak.max(f);
        if f > 15.0 {
            self.overload = true;
        }
        if self.touching && f < 15.0 && f > 0.3 {
            self.stages.complete(0, ctx.t);
        }
        if self.depth > 0.002 && self.lateral < 0.001 {
            self.stages.complete(1, ctx.t);
            self.acquired_this_contact = true;
        }
        if self.depth >= SEATED_DEPTH && self.clicked {
            self.stages.complete(2, ctx.t);
        }
        if self.was_touching && !self.touching && self.depth < 0.0 {
            if !self.acquired_this_contact {
                self.failed += 1;
            }
            self.acquired_this_contact = false;
        }
        self.was_touching = self.touching;
        if self.stages.is_done(2)
            && self.depth < -0.005
            && (p - home().translation.vector).norm() < 0.015
            && f < 0.8
        {
            self.stages.complete(3, ctx.t);
        }
    }

    fn stages(&self) -> Vec<StageOutcome> {
        self.stages.outcomes()
    }

    fn metrics(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::from([
            ("connector.max_depth_mm".into(), self.max_depth * 1000.0),
            ("connector.failed_acquisitions".into(), self.failed as f64),
            (
                "connector.clicked".into(),
                f64::from(u8::from(self.clicked)),
            ),
            ("peak_force_n".into(), self.peak),
        ]);
        if let Some(d) = self.first_touch {
            // Where the plug first touched, from the hole axis, and how much of that lies
            // toward the middle of the socket's range: a policy that aims at where the socket
            // usually is lands with a positive share.
            m.insert("connector.touch_lateral_mm".into(), d.norm() * 1000.0);
            let to_nominal = ::nalgebra::Vector2::new(
                self.nominal[0] - self.xy[0],
                self.nominal[1] - self.xy[1],
            );
            if to_nominal.norm() > 1e-6 {
                m.insert(
                    "connector.touch_toward_nominal_mm".into(),
                    d.dot(&to_nominal.normalize()) * 1000.0,
                );
            }
        }
        m
    }

    fn finished(&self) -> bool {
        self.stages.all()
    }

    fn failed(&self) -> Option<String> {
        self.overload.then(|| "overload".into())
    }

    fn decision_point(&self, ctx: &SceneCtx) -> Option<DecisionPoint> {
        let hover = self.hover_pose();
        let d = (ctx.tcp.translation.vector - hover.translation.vector).norm();
        if d > 0.004 || !super::settled(ctx) {
            return None;
        }
        let cycle_done = self.stages.is_done(2);
        let name = if cycle_done {
            "connector.cycle-complete"
        } else if self.failed > 0 {
            "connector.failed-acquisition"
        } else {
            "connector.pre-insertion"
        };
        // Prototypes: mean TCP displacement over a 1 s chunk that starts in the hover dwell.
        let h = (home().translation.vector - hover.translation.vector).normalize() * 0.02;
        Some(DecisionPoint {
            name: name.into(),
            label: usize::from(cycle_done),
            classes: vec!["insert".into(), "return-home".into()],
            prototypes: vec![[0.0, 0.0, -0.004, 0.125], [h.x, h.y, h.z, 0.125]],
            scale: [0.01, 0.01, 0.01, 1.0],
        })
    }

    fn truth(&self, _world: &PhysicsWorld) -> Truth {
        Truth::Connector(ConnectorTruth {
            socket_xy: self.xy,
            socket_yaw: self.yaw,
            depth: self.depth,
            lateral: self.lateral,
            clicked: self.clicked,
            touching: self.touching,
            failed_acquisitions: self.failed,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_hole_is_open_down_to_its_floor() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut s = ConnectorScene::random(&mut rng, Variation::Train, &Default::default());
        let mut world = PhysicsWorld::new();
        let g =
            world.insert_body(RigidBodyBuilder::dynamic().translation(Vector::new(0.5, 0.5, 0.5)));
        s.build(&mut world, g);
        world.step();
        for (dx, expect) in [
            (0.005, 0.01),
            (0.0075, 0.0295),
            (0.006, 0.028),
            (0.0, SOCKET_TOP - HOLE_DEPTH),
            (0.0045, SOCKET_TOP - HOLE_DEPTH),
            (0.0065, SOCKET_TOP - 0.0015),
            (0.02, SOCKET_TOP),
        ] {
            let sf = s.socket_frame();
            let p = sf * Point3::new(dx, 0.0, 0.06);
            let ray = Ray::new(v_to_g(&p.coords), Vector::new(0.0, 0.0, -1.0));
            let hh = world.query_pipeline().cast_ray(&ray, 1.0, true);
            let hit = hh.map(|(_, t)| 0.06 - t as f64);
            let z = hit.unwrap();
            assert!(
                (z - expect).abs() < 0.0006,
                "dx {dx}: surface at {z}, expected {expect}"
            );
        }
    }
}
