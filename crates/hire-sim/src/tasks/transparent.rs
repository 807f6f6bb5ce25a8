//! Transparent-object pick-and-place (surface manifold).
//!
//! A transparent object of random height stands on the table: depth rays pass through it
//! (plus refraction noise) but its rim-lit silhouette stays visible. Light-touch probing on the
//! object top finds its height, unloading follows, then a grasp at the right height = **pick**
//! (grasped, lifted ≥ 2 cm, after a probe contact). The same probing with the held object on
//! the target coaster precedes the release = **place** (released ≤ 1.5 cm above the surface,
//! resting upright within 2.5 cm of the target, gripper clear). Overload (> 15 N) or a
//! release more than 1.5 cm above the surface fails.
//!
//! Unseen variations (`Variation::Unseen(i)`): 0 tall square box (13 cm), 1 short wide
//! cylinder (4 cm), 2 cylinder placed far outside the training range, 3 box yawed 35° at an
//! offset placement. Training: cylinders r 2–2.5 cm, h 5–10 cm, placed within ±2 cm.

use super::{mat, tool_down, GripperGeom, SceneCtx, Stages, TaskKind, TaskScene, Truth};
use crate::config::Variation;
use crate::convert::{iso_from_g, iso_to_g};
use ::nalgebra::{Isometry3, Point3, Vector3};
use hire_core::dataset::{DecisionPoint, StageOutcome};
use hire_core::{Instant, Pose};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Object shapes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// Cylinder of radius `r` (m).
    Cylinder {
        /// Radius (m).
        r: f64,
    },
    /// Box with half extents `hx`, `hy` (m).
    Box {
        /// Half extent along the object's x (m).
        hx: f64,
        /// Half extent along the object's y (m).
        hy: f64,
    },
}

impl Shape {
    /// Width across the fingers (m) for a grasp along the world x axis at object yaw `yaw`.
    pub fn grasp_width(&self, yaw: f64) -> f64 {
        match *self {
            Shape::Cylinder { r } => 2.0 * r,
            Shape::Box { hx, hy } => 2.0 * (hx * yaw.cos().abs() + hy * yaw.sin().abs()),
        }
    }
}

/// Hover height of the fingertips above the object top (probe start) (m).
pub const PROBE_HOVER: f64 = 0.02;
/// Hover height of the held object's bottom above the target surface (m).
pub const PLACE_HOVER: f64 = 0.02;
/// Largest allowed release height above the surface (m).
pub const MAX_RELEASE: f64 = 0.015;

/// Ground truth of the transparent scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransparentTruth {
    /// Object shape.
    pub shape: Shape,
    /// Object height (m).
    pub height: f64,
    /// Object pose (world ← object, origin at the bottom centre).
    pub object: Pose,
    /// Target centre on the coaster (world, m) and coaster top height (m).
    pub target: [f64; 3],
    /// Whether the object is held.
    pub grasped: bool,
    /// Whether the object top was probed (contact) before the grasp.
    pub probed: bool,
    /// Whether the held object touched the target surface (place probe).
    pub place_probed: bool,
    /// TCP z minus object-bottom z while held (m).
    pub grasp_offset: f64,
}

/// The transparent pick-and-place scene.
pub struct TransparentScene {
    shape: Shape,
    friction: f64,
    height: f64,
    pos: [f64; 2],
    yaw: f64,
    target: [f64; 3],
    body: Option<RigidBodyHandle>,
    coll: Option<ColliderHandle>,
    joint: Option<ImpulseJointHandle>,
    gripper: Option<RigidBodyHandle>,
    grasped: bool,
    probed: bool,
    place_probed: bool,
    grasp_offset: f64,
    released: bool,
    release_height: f64,
    settle_since: Option<Instant>,
    stages: Stages,
    failure: Option<String>,
    peak: f64,
    object_pose: Pose,
}

impl TransparentScene {
    /// A randomized scene.
    ///
    /// `overlay` sets the training distribution's object ranges and the object friction
    /// ([`crate::overlay`]); an unseen variation keeps its own object.
    pub fn random(
        rng: &mut ChaCha8Rng,
        variation: Variation,
        overlay: &crate::overlay::TransparentOverlay,
    ) -> Self {
        use crate::overlay::draw;
        let tx = 0.12 + rng.random_range(-0.02..0.02);
        let ty = rng.random_range(-0.02..0.02);
        let hp = rng.random_range(0.005..0.02);
        let (shape, height, pos, yaw) = match variation {
            Variation::Train => (
                Shape::Cylinder {
                    r: draw(rng, overlay.object_radius),
                },
                draw(rng, overlay.object_height),
                [draw(rng, overlay.object_x), draw(rng, overlay.object_y)],
                0.0,
            ),
            Variation::Unseen(0) => (
                Shape::Box {
                    hx: 0.015,
                    hy: 0.015,
                },
                0.13,
                [0.0, 0.0],
                0.0,
            ),
            Variation::Unseen(1) => (Shape::Cylinder { r: 0.03 }, 0.04, [0.01, -0.01], 0.0),
            Variation::Unseen(2) => (Shape::Cylinder { r: 0.022 }, 0.075, [-0.06, 0.05], 0.0),
            Variation::Unseen(_) => (
                Shape::Box {
                    hx: 0.02,
                    hy: 0.014,
                },
                0.08,
                [0.03, -0.04],
                35f64.to_radians(),
            ),
        };
        TransparentScene {
            shape,
            height,
            pos,
            yaw,
            friction: overlay.object_friction,
            target: [tx, ty, hp],
            body: None,
            coll: None,
            joint: None,
            gripper: None,
            grasped: false,
            probed: false,
            place_probed: false,
            grasp_offset: 0.0,
            released: false,
            release_height: f64::NAN,
            settle_since: None,
            stages: Stages::new(TaskKind::Transparent.stage_names()),
            failure: None,
            peak: 0.0,
            object_pose: Pose::identity(),
        }
    }

    fn top(&self) -> f64 {
        self.object_pose.translation.vector.z + self.height
    }

    /// Probe hover pose: fingertips `PROBE_HOVER` above the object top centre (initial pose).
    pub fn probe_hover(&self) -> Pose {
        tool_down(self.pos[0], self.pos[1], self.height + PROBE_HOVER, 0.0)
    }

    fn place_hover(&self) -> Pose {
        tool_down(
            self.target[0],
            self.target[1],
            self.target[2] + PLACE_HOVER + self.grasp_offset,
            0.0,
        )
    }

    fn surface_below(&self, x: f64, y: f64) -> f64 {
        let inside = (x - self.target[0]).abs() < 0.04 && (y - self.target[1]).abs() < 0.04;
        if inside {
            self.target[2]
        } else {
            0.0
        }
    }
}

impl TaskScene for TransparentScene {
    fn kind(&self) -> TaskKind {
        TaskKind::Transparent
    }
    fn instruction(&self) -> String {
        "pick up the transparent object and place it on the coaster".into()
    }
    fn horizon_s(&self) -> f64 {
        30.0
    }
    fn home(&self) -> Pose {
        tool_down(0.04, 0.0, 0.22, 0.0)
    }
    fn views(&self) -> &'static [crate::View] {
        &[crate::View::Global, crate::View::Wrist]
    }
    fn gripper_geom(&self) -> GripperGeom {
        GripperGeom {
            tool_length: 0.0,
            initial_gap: 0.0,
        }
    }
    fn finger_stop(&self) -> Option<f64> {
        self.grasped.then(|| self.shape.grasp_width(self.yaw))
    }
    fn global_camera(&self) -> Pose {
        crate::sim::look_at(
            &Point3::new(-0.25, 0.0, 0.32),
            &Point3::new(0.05, 0.0, 0.03),
            &Vector3::z(),
        )
    }

    fn build(&mut self, world: &mut PhysicsWorld, gripper: RigidBodyHandle) {
        self.gripper = Some(gripper);
        world.insert_collider(
            ColliderBuilder::cuboid(0.4, 0.4, 0.01)
                .translation(Vector::new(0.0, 0.0, -0.01))
                .friction(0.6)
                .user_data(mat(0.45)),
            None,
        );
        let hp = self.target[2];
        world.insert_collider(
            ColliderBuilder::cuboid(0.04, 0.04, (hp / 2.0) as f32)
                .translation(Vector::new(
                    self.target[0] as f32,
                    self.target[1] as f32,
                    (hp / 2.0) as f32,
                ))
                .friction(0.6)
                .user_data(mat(0.85)),
            None,
        );
        let h2 = self.height / 2.0;
        let pose = Isometry3::new(
            Vector3::new(self.pos[0], self.pos[1], 0.0),
            Vector3::new(0.0, 0.0, self.yaw),
        );
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(iso_to_g(&pose))
                .can_sleep(false)
                .ccd_enabled(false),
        );
        let shape = match self.shape {
            Shape::Cylinder { r } => ColliderBuilder::cylinder(h2 as f32, r as f32)
                .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0)),
            Shape::Box { hx, hy } => ColliderBuilder::cuboid(hx as f32, hy as f32, h2 as f32),
        };
        let vol = match self.shape {
            Shape::Cylinder { r } => std::f64::consts::PI * r * r * self.height,
            Shape::Box { hx, hy } => 4.0 * hx * hy * self.height,
        };
        let coll = world.insert_collider(
            shape
                .translation(Vector::new(0.0, 0.0, h2 as f32))
                .density((0.05 / vol) as f32)
                .friction(self.friction as f32)
                .user_data(crate::camera::material::encode(0.9, true)),
            Some(body),
        );
        self.body = Some(body);
        self.coll = Some(coll);
        self.object_pose = pose;
    }

    fn update(&mut self, ctx: &SceneCtx, world: &mut PhysicsWorld, gripper: RigidBodyHandle) {
        let (Some(body), Some(coll)) = (self.body, self.coll) else {
            return;
        };
        self.object_pose = iso_from_g(world.bodies[body].position());
        let f = ctx.ext_world.fixed_rows::<3>(0).norm();
        self.peak = self.peak.max(f);
        if f > 15.0 && self.failure.is_none() {
            self.failure = Some("overload".into());
        }
        let tcp = ctx.tcp;
        let obj = self.object_pose;
        let rel = obj.inverse() * Point3::from(tcp.translation.vector);
        let up = obj.rotation * Vector3::z();
        let tilt = up.z.clamp(-1.0, 1.0).acos();
        let width = self.shape.grasp_width(self.yaw);
        let gap = ctx.gripper * crate::sim::MAX_GAP;
        let tool_touch = world.bodies[gripper].colliders().iter().any(|c| {
            world
                .contact_pair(*c, coll)
                .is_some_and(|p| p.has_any_active_contact())
        });
        // Probe: the tool touches the object top with a light force before any grasp.
        if !self.grasped && !self.released && tool_touch && f > 0.5 && rel.z > self.height - 0.004 {
            self.probed = true;
        }
        if !self.grasped && !self.released && tilt > 0.5 && self.failure.is_none() {
            self.failure = Some("toppled".into());
        }
        // Grasp: fingers closed onto the object around its axis, below its top.
        if !self.grasped
            && !self.released
            && gap < width + 0.004
            && rel.x.abs() < 0.012
            && rel.y.abs() < 0.012
            && rel.z > 0.004
            && rel.z < self.height - 0.004
        {
            let frame1 = tcp.inverse() * obj;
            let j = FixedJointBuilder::new()
                .local_frame1(iso_to_g(&frame1))
                .local_frame2(iso_to_g(&Isometry3::identity()))
                .contacts_enabled(false);
            self.joint = Some(world.insert_impulse_joint(gripper, body, j));
            self.grasped = true;
            self.grasp_offset = tcp.translation.vector.z - obj.translation.vector.z;
        }
        if self.grasped {
            let bottom = obj.translation.vector.z;
            let surf = self.surface_below(obj.translation.vector.x, obj.translation.vector.y);
            if self.probed && bottom > surf + 0.02 {
                self.stages.complete(0, ctx.t);
            }
            if self.stages.is_done(0) && f > 1.2 && bottom < surf + 0.003 {
                self.place_probed = true;
            }
            if gap > width + 0.008 {
                if let Some(j) = self.joint.take() {
                    world.remove_impulse_joint(j);
                }
                self.grasped = false;
                self.released = true;
                self.release_height = bottom - surf;
                if self.stages.is_done(0)
                    && self.release_height > MAX_RELEASE
                    && self.failure.is_none()
                {
                    self.failure = Some("high-release".into());
                }
            }
        }
        if self.released && self.stages.is_done(0) {
            let v = world.bodies[body].linvel().length();
            let dxy = (obj.translation.vector.xy()
                - ::nalgebra::Vector2::new(self.target[0], self.target[1]))
            .norm();
            let resting = v < 0.01 && tilt < 0.25 && dxy < 0.025;
            let clear = tcp.translation.vector.z > self.top() + 0.02;
            if resting && self.release_height <= MAX_RELEASE {
                let s = *self.settle_since.get_or_insert(ctx.t);
                if s.secs_until(ctx.t) > 0.3 && clear {
                    self.stages.complete(1, ctx.t);
                }
            } else {
                self.settle_since = None;
            }
        }
    }

    fn stages(&self) -> Vec<StageOutcome> {
        self.stages.outcomes()
    }

    fn metrics(&self) -> BTreeMap<String, f64> {
        BTreeMap::from([
            (
                "transparent.release_height_mm".into(),
                self.release_height * 1000.0,
            ),
            ("transparent.object_height_mm".into(), self.height * 1000.0),
            ("peak_force_n".into(), self.peak),
        ])
    }

    fn finished(&self) -> bool {
        self.stages.all()
    }

    fn failed(&self) -> Option<String> {
        self.failure.clone()
    }

    fn decision_point(&self, ctx: &SceneCtx) -> Option<DecisionPoint> {
        if !super::settled(ctx) {
            return None;
        }
        let p = ctx.tcp.translation.vector;
        if !self.stages.is_done(0) && !self.grasped && ctx.gripper < 0.05 {
            let d = (p - self.probe_hover().translation.vector).norm();
            if d < 0.004 {
                return Some(DecisionPoint {
                    name: "transparent.pick-hover-before-vs-after-contact".into(),
                    label: usize::from(self.probed),
                    classes: vec!["keep-probing".into(), "retreat-to-grasp".into()],
                    prototypes: vec![[0.0, 0.0, -0.01, 0.0], [0.0, 0.0, 0.0, 1.0]],
                    scale: [0.01, 0.01, 0.01, 0.5],
                });
            }
        }
        if self.grasped && self.stages.is_done(0) {
            let d = (p - self.place_hover().translation.vector).norm();
            if d < 0.004 {
                return Some(DecisionPoint {
                    name: "transparent.place-hover-before-vs-after-contact".into(),
                    label: usize::from(self.place_probed),
                    classes: vec!["keep-probing".into(), "release".into()],
                    prototypes: vec![[0.0, 0.0, -0.003, 0.0], [0.0, 0.0, -0.008, 1.0]],
                    scale: [0.01, 0.01, 0.01, 0.5],
                });
            }
        }
        None
    }

    fn truth(&self, _world: &PhysicsWorld) -> Truth {
        Truth::Transparent(TransparentTruth {
            shape: self.shape,
            height: self.height,
            object: self.object_pose,
            target: self.target,
            grasped: self.grasped,
            probed: self.probed,
            place_probed: self.place_probed,
            grasp_offset: self.grasp_offset,
        })
    }
}
