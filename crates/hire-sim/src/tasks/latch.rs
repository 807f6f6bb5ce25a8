//! Quarter-turn latch (rotation manifold).
//!
//! A cross-shaped (90°-symmetric) handle turns about a vertical pivot on an aluminium plate.
//! The closed fingertips press on the plate with 3 N beside one arm and push the arm
//! tangentially around the pivot; a revolute joint with a friction motor resists, a joint limit
//! at +90° is the end-stop. The hub is the inner obstruction (a radial contact when the finger
//! drifts inward); beyond the arm's tip (outward drift) the finger loses the arm.
//!
//! Stages: **contact** (fingertip on the plate with 1–6 N beside the arm), **end-stop** (handle
//! at ≥ 88°), **return** (back home, out of contact). Overload (‖F‖ > 15 N) fails.
//!
//! Precision metrics over the rotation interval (first handle motion → end-stop or departure):
//! `latch.angular_rmse_deg` (TCP polar angle about the pivot vs handle angle, both relative to
//! the interval start), `latch.radial_rmse_mm` (TCP polar radius vs the nominal contact
//! radius [`contact_polar_radius`] of the scene's contact radius),
//! `latch.normal_force_rmse_n` (plate normal force vs 3 N), `latch.radial_force_p95_n` (|radial
//! force|, 95th percentile), `latch.contact_retention_pct` (steps with plate normal > 0.5 N and
//! the arm touched, %). At the end: `latch.final_angle_deg`, and the joint's error,
//! `latch.final_drift_mm` (the handle off its pivot) and `latch.final_tilt_deg`.

use super::{mat, tool_down, GripperGeom, SceneCtx, Stages, TaskKind, TaskScene, Truth};
use crate::config::Variation;
use crate::convert::{iso_to_g, q_from_g};
use ::nalgebra::{Point3, Vector3};
use hire_core::dataset::{DecisionPoint, StageOutcome};
use hire_core::Pose;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::FRAC_PI_2;

/// Handle geometry (m).
pub const HUB_RADIUS: f64 = 0.012;
/// Arm length from the pivot (m), unless an overlay sets `latch.arm_length`.
pub const ARM_RADIUS: f64 = 0.045;
/// Arm half width (m).
pub const ARM_HALF_WIDTH: f64 = 0.004;
/// Handle bottom / top above the plate (m).
pub const HANDLE_Z: [f64; 2] = [0.001, 0.016];
/// Distance along the arm from the pivot to the finger centre (m), unless an overlay sets
/// `latch.contact_radius`.
pub const CONTACT_RADIUS: f64 = 0.03;
/// Offset of the finger centre from the arm's axis when its face touches the arm side (m):
/// finger half width 8 mm + arm half width 4 mm.
pub const CONTACT_OFFSET: f64 = 0.012;
/// Gap between the finger and the arm at the start, measured along the contact circle (arc
/// length at [`contact_polar_radius`], m). The finger starts on the contact circle, this far
/// behind the arm, and closes the gap under the executor after touching down on the plate.
///
/// 10 mm: the learned reasoners' approach error at medium budgets is 2 mm median / 6.5 mm p90
/// (hire-bench `chunk_error` example); with the 3 mm gap of earlier versions they landed on top
/// of the arm.
pub const START_GAP: f64 = 0.010;

/// Polar radius of the finger centre about the pivot in contact (m) for a finger centre
/// `contact_radius` along the arm: the rotation manifold's nominal radius.
pub fn contact_polar_radius(contact_radius: f64) -> f64 {
    (contact_radius * contact_radius + CONTACT_OFFSET * CONTACT_OFFSET).sqrt()
}

/// Angle by which the finger centre trails the arm in contact (rad); the tool yaw is the
/// polar angle plus this, so the finger face stays parallel to the arm.
pub fn contact_lag(contact_radius: f64) -> f64 {
    CONTACT_OFFSET.atan2(contact_radius)
}
/// Hover height of the TCP above the plate before/after the turn (m).
pub const HOVER_Z: f64 = 0.035;
/// Normal-force reference (N).
pub const NORMAL_FORCE: f64 = 3.0;

/// Ground truth of the latch scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatchTruth {
    /// Pivot on the plate surface (world, m).
    pub pivot: [f64; 3],
    /// Angle of the pushed arm at start (rad, world yaw).
    pub theta0: f64,
    /// Handle angle relative to start (rad), 0..π/2.
    pub angle: f64,
    /// Polar angle (world) of the finger start position about the pivot (rad).
    pub start_phi: f64,
    /// Whether the end-stop was reached.
    pub end_stop: bool,
    /// Whether the tool touches the handle now.
    pub arm_contact: bool,
    /// Whether the tool touches the hub (inner obstruction) now.
    pub hub_contact: bool,
    /// Friction torque of the latch (N·m).
    pub friction_torque: f64,
    /// Arm length from the pivot (m).
    #[serde(default = "default_arm_length")]
    pub arm_length: f64,
    /// Distance along the arm from the pivot to the finger centre in contact (m).
    #[serde(default = "default_contact_radius")]
    pub contact_radius: f64,
}

fn default_arm_length() -> f64 {
    ARM_RADIUS
}

fn default_contact_radius() -> f64 {
    CONTACT_RADIUS
}

impl LatchTruth {
    /// Polar radius of the finger centre about the pivot in contact (m).
    pub fn polar_radius(&self) -> f64 {
        contact_polar_radius(self.contact_radius)
    }
    /// Angle by which the finger trails the arm in contact (rad).
    pub fn lag(&self) -> f64 {
        contact_lag(self.contact_radius)
    }
}

/// The latch scene.
pub struct LatchScene {
    pivot: Vector3<f64>,
    arm_length: f64,
    contact_radius: f64,
    theta0: f64,
    friction: f64,
    handle: Option<RigidBodyHandle>,
    hub: Option<ColliderHandle>,
    arms: Vec<ColliderHandle>,
    tool: Vec<ColliderHandle>,
    angle: f64,
    /// The handle body's displacement from its pivot (m) and its tilt off the vertical (rad),
    /// now: the joint's error.
    drift: f64,
    tilt: f64,
    arm_contact: bool,
    hub_contact: bool,
    stages: Stages,
    overload: bool,
    // rotation interval
    rot_active: bool,
    rot_done: bool,
    rot_phi0: f64,
    acc_ang: Vec<f64>,
    acc_rad: Vec<f64>,
    acc_fn: Vec<f64>,
    acc_fr: Vec<f64>,
    acc_keep: Vec<bool>,
    peak_force: f64,
}

impl LatchScene {
    /// A randomized scene.
    ///
    /// `overlay` sets the training distribution's ranges and the handle geometry
    /// ([`crate::overlay`]); an unseen variation keeps its own pivot spread and friction.
    pub fn random(
        rng: &mut ChaCha8Rng,
        variation: Variation,
        overlay: &crate::overlay::LatchOverlay,
    ) -> Self {
        use crate::overlay::draw;
        let (px, py, fr) = match variation {
            Variation::Train => (overlay.pivot_x, overlay.pivot_y, overlay.friction_torque),
            Variation::Unseen(_) => ([-0.02, 0.02], [-0.02, 0.02], [0.04, 0.06]),
        };
        let pivot = Vector3::new(draw(rng, px), draw(rng, py), 0.0);
        let theta0 = draw(rng, overlay.start_angle);
        let friction = draw(rng, fr);
        LatchScene {
            pivot,
            theta0,
            friction,
            arm_length: overlay.arm_length,
            contact_radius: overlay.contact_radius,
            ..Self::placeholder()
        }
    }

    pub(crate) fn placeholder() -> Self {
        LatchScene {
            pivot: Vector3::zeros(),
            arm_length: ARM_RADIUS,
            contact_radius: CONTACT_RADIUS,
            theta0: 0.0,
            friction: 0.03,
            handle: None,
            hub: None,
            arms: vec![],
            tool: vec![],
            angle: 0.0,
            drift: 0.0,
            tilt: 0.0,
            arm_contact: false,
            hub_contact: false,
            stages: Stages::new(TaskKind::Latch.stage_names()),
            overload: false,
            rot_active: false,
            rot_done: false,
            rot_phi0: 0.0,
            acc_ang: vec![],
            acc_rad: vec![],
            acc_fn: vec![],
            acc_fr: vec![],
            acc_keep: vec![],
            peak_force: 0.0,
        }
    }

    /// Polar angle (about the pivot) where the finger starts: on the contact circle,
    /// [`START_GAP`] of arc behind the arm.
    pub fn start_phi(&self) -> f64 {
        self.theta0 - contact_lag(self.contact_radius) - start_gap_angle(self.contact_radius)
    }

    fn hover_pose(&self) -> Pose {
        hover_pose(&self.truth_now())
    }

    fn truth_now(&self) -> LatchTruth {
        LatchTruth {
            pivot: [self.pivot.x, self.pivot.y, self.pivot.z],
            theta0: self.theta0,
            angle: self.angle,
            start_phi: self.start_phi(),
            end_stop: self.stages.is_done(1),
            arm_contact: self.arm_contact,
            hub_contact: self.hub_contact,
            friction_torque: self.friction,
            arm_length: self.arm_length,
            contact_radius: self.contact_radius,
        }
    }
}

fn touching(world: &PhysicsWorld, a: ColliderHandle, bs: &[ColliderHandle]) -> bool {
    bs.iter().any(|b| {
        world
            .contact_pair(a, *b)
            .map(|p| p.has_any_active_contact())
            .unwrap_or(false)
    })
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// 95th percentile of |v|.
pub(crate) fn p95(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
    a.sort_by(|x, y| x.total_cmp(y));
    a[((a.len() as f64 * 0.95).ceil() as usize).clamp(1, a.len()) - 1]
}

impl TaskScene for LatchScene {
    fn kind(&self) -> TaskKind {
        TaskKind::Latch
    }
    fn instruction(&self) -> String {
        "press the latch handle against the plate and turn it a quarter turn to its stop".into()
    }
    fn horizon_s(&self) -> f64 {
        20.0
    }
    fn home(&self) -> Pose {
        tool_down(self.pivot.x - 0.05, self.pivot.y, 0.15, 0.0)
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
    fn global_camera(&self) -> Pose {
        let t = Point3::from(self.pivot);
        crate::sim::look_at(&(t + Vector3::new(-0.22, 0.0, 0.28)), &t, &Vector3::z())
    }

    fn build(&mut self, world: &mut PhysicsWorld, gripper: RigidBodyHandle) {
        let plate = world.insert_body(RigidBodyBuilder::fixed());
        world.insert_collider(
            ColliderBuilder::cuboid(0.15, 0.15, 0.005)
                .translation(Vector::new(0.0, 0.0, -0.005))
                .friction(0.05)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .user_data(mat(0.7)),
            Some(plate),
        );
        let zc = (HANDLE_Z[0] + HANDLE_Z[1]) / 2.0;
        let hz = (HANDLE_Z[1] - HANDLE_Z[0]) / 2.0;
        let handle = world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(
                    self.pivot.x as f32,
                    self.pivot.y as f32,
                    zc as f32,
                ))
                .can_sleep(false)
                .angular_damping(0.0),
        );
        let hub = world.insert_collider(
            ColliderBuilder::cylinder(hz as f32, HUB_RADIUS as f32)
                .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .density(300.0)
                .friction(0.1)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .user_data(mat(0.35)),
            Some(handle),
        );
        self.arms.clear();
        for k in 0..4 {
            let a = self.theta0 + k as f64 * FRAC_PI_2;
            let mid = (HUB_RADIUS + self.arm_length) / 2.0 - 0.002;
            let half_len = (self.arm_length - HUB_RADIUS) / 2.0 + 0.002;
            let pose = ::nalgebra::Isometry3::new(
                Vector3::new(mid * a.cos(), mid * a.sin(), 0.0),
                Vector3::new(0.0, 0.0, a),
            );
            let c = world.insert_collider(
                ColliderBuilder::cuboid(half_len as f32, ARM_HALF_WIDTH as f32, hz as f32)
                    .position(iso_to_g(&pose))
                    .density(300.0)
                    .friction(0.1)
                    .friction_combine_rule(CoefficientCombineRule::Min)
                    .user_data(mat(0.35)),
                Some(handle),
            );
            self.arms.push(c);
        }
        let joint = RevoluteJointBuilder::new(Vector::Z)
            .local_anchor1(Vector::new(
                self.pivot.x as f32,
                self.pivot.y as f32,
                zc as f32,
            ))
            .local_anchor2(Vector::ZERO)
            .limits([0.0, std::f32::consts::FRAC_PI_2])
            .motor_model(MotorModel::ForceBased)
            .motor_velocity(0.0, 1.0)
            .motor_max_force(self.friction as f32);
        world.insert_impulse_joint(plate, handle, joint);
        self.handle = Some(handle);
        self.hub = Some(hub);
        self.tool = world.bodies[gripper].colliders().to_vec();
    }

    fn update(&mut self, ctx: &SceneCtx, world: &mut PhysicsWorld, _gripper: RigidBodyHandle) {
        let Some(h) = self.handle else { return };
        let q = q_from_g(*world.bodies[h].rotation());
        let x = q * Vector3::x();
        self.angle = x.y.atan2(x.x);
        self.tilt = (q * Vector3::z()).angle(&Vector3::z());
        let p = crate::convert::v_from_g(world.bodies[h].translation());
        let zc = (HANDLE_Z[0] + HANDLE_Z[1]) / 2.0;
        self.drift = (p - Vector3::new(self.pivot.x, self.pivot.y, zc)).norm();
        let mut arms = self.arms.clone();
        if let Some(hub) = self.hub {
            arms.push(hub);
        }
        self.arm_contact = self.tool.iter().any(|t| touching(world, *t, &self.arms));
        self.hub_contact = self
            .hub
            .map(|hub| self.tool.iter().any(|t| touching(world, *t, &[hub])))
            .unwrap_or(false);
        let f = ctx.ext_world.fixed_rows::<3>(0).into_owned();
        self.peak_force = self.peak_force.max(f.norm());
        if f.norm() > 15.0 {
            self.overload = true;
        }
        let rel = ctx.tcp.translation.vector - self.pivot;
        let r_contact = contact_polar_radius(self.contact_radius);
        let r = rel.xy().norm();
        let phi = rel.y.atan2(rel.x);
        let normal = f.z;
        let tip_z = ctx.tcp.translation.vector.z;
        // Stage 1: contact.
        if normal > 1.0 && normal < 6.0 && tip_z < 0.004 && (r - r_contact).abs() < 0.012 {
            self.stages.complete(0, ctx.t);
        }
        // Rotation interval.
        if self.stages.is_done(0) && !self.rot_done {
            if !self.rot_active && self.angle > 0.5f64.to_radians() {
                self.rot_active = true;
                self.rot_phi0 = phi - self.angle;
            }
            if self.rot_active {
                let rhat = if r > 1e-6 {
                    rel.xy() / r
                } else {
                    ::nalgebra::Vector2::x()
                };
                let fr = f.xy().dot(&rhat);
                let dphi = (phi - self.rot_phi0 - self.angle + std::f64::consts::PI)
                    .rem_euclid(2.0 * std::f64::consts::PI)
                    - std::f64::consts::PI;
                self.acc_ang.push(dphi.to_degrees());
                self.acc_rad.push((r - r_contact) * 1000.0);
                self.acc_fn.push(normal - NORMAL_FORCE);
                self.acc_fr.push(fr);
                self.acc_keep.push(normal > 0.5 && self.arm_contact);
                if self.angle >= 88f64.to_radians() || tip_z > 0.02 {
                    self.rot_done = true;
                }
            }
        }
        if self.angle >= 88f64.to_radians() {
            self.stages.complete(1, ctx.t);
        }
        if self.stages.is_done(1) {
            let home = self.home().translation.vector;
            if (ctx.tcp.translation.vector - home).norm() < 0.015 && f.norm() < 0.8 {
                self.stages.complete(2, ctx.t);
            }
        }
    }

    fn stages(&self) -> Vec<StageOutcome> {
        self.stages.outcomes()
    }

    fn metrics(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        m.insert("latch.angular_rmse_deg".into(), rms(&self.acc_ang));
        m.insert("latch.radial_rmse_mm".into(), rms(&self.acc_rad));
        m.insert("latch.normal_force_rmse_n".into(), rms(&self.acc_fn));
        m.insert("latch.radial_force_p95_n".into(), p95(&self.acc_fr));
        let keep = if self.acc_keep.is_empty() {
            f64::NAN
        } else {
            100.0 * self.acc_keep.iter().filter(|k| **k).count() as f64 / self.acc_keep.len() as f64
        };
        m.insert("latch.contact_retention_pct".into(), keep);
        m.insert("latch.final_angle_deg".into(), self.angle.to_degrees());
        m.insert("latch.final_drift_mm".into(), self.drift * 1e3);
        m.insert("latch.final_tilt_deg".into(), self.tilt.to_degrees());
        m.insert("peak_force_n".into(), self.peak_force);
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
        // Prototypes: mean TCP displacement over a 1 s chunk that starts in the hover dwell.
        let to_home = self.home().translation.vector - hover.translation.vector;
        let h = to_home.normalize() * 0.02;
        Some(DecisionPoint {
            name: "latch.start-vs-end-stop".into(),
            label: usize::from(self.stages.is_done(1)),
            classes: vec!["press-and-turn".into(), "return-home".into()],
            prototypes: vec![[0.0, 0.0, -0.004, 0.0], [h.x, h.y, h.z, 0.0]],
            scale: [0.01, 0.01, 0.01, 1.0],
        })
    }

    fn truth(&self, _world: &PhysicsWorld) -> Truth {
        Truth::Latch(self.truth_now())
    }
}

/// The TCP pose at polar angle `phi` and polar radius `r` about the pivot, height `z`, with
/// the finger face parallel to the arm (yaw = `phi` + [`LatchTruth::lag`]).
pub fn polar_pose(t: &LatchTruth, phi: f64, r: f64, z: f64) -> Pose {
    tool_down(
        t.pivot[0] + r * phi.cos(),
        t.pivot[1] + r * phi.sin(),
        z,
        phi + t.lag(),
    )
}

/// The start gap as an angle about the pivot (rad): [`START_GAP`] /
/// [`contact_polar_radius`]`(contact_radius)`.
pub fn start_gap_angle(contact_radius: f64) -> f64 {
    START_GAP / contact_polar_radius(contact_radius)
}

/// Polar angle of the finger centre (world, rad) when the handle is at its end-stop: the
/// start angle plus the gap plus the quarter turn.
pub fn end_stop_phi(t: &LatchTruth) -> f64 {
    t.start_phi + start_gap_angle(t.contact_radius) + FRAC_PI_2
}

/// The hover pose above the finger's start position (same before and after the turn); the
/// finger starts on the contact circle.
pub fn hover_pose(t: &LatchTruth) -> Pose {
    polar_pose(t, t.start_phi, t.polar_radius(), HOVER_Z)
}
