//! The three tasks (docs/tasks.md): scene construction, randomization, stage detectors, success
//! criteria, horizons, metrics and aliased decision states.
//!
//! World frame for every scene: z up, the work surface top at z = 0 (m).

pub mod connector;
pub mod latch;
pub mod transparent;

use crate::config::Variation;
use ::nalgebra::{Vector3, Vector6};
use hire_core::dataset::{DecisionPoint, StageOutcome};
use hire_core::{Instant, Pose};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The three simulated tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TaskKind {
    /// Transparent-object pick-and-place (surface manifold).
    Transparent,
    /// EV connector mating and demating (insertion manifold), wrist view only.
    Connector,
    /// Quarter-turn latch actuation (rotation manifold).
    Latch,
}

impl TaskKind {
    /// All tasks, in paper order.
    pub const ALL: [TaskKind; 3] = [TaskKind::Transparent, TaskKind::Connector, TaskKind::Latch];

    /// The task's name (`transparent`, `connector`, `latch`).
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::Transparent => "transparent",
            TaskKind::Connector => "connector",
            TaskKind::Latch => "latch",
        }
    }

    /// The manifold the task's contact intervals use.
    pub fn manifold(self) -> &'static str {
        match self {
            TaskKind::Transparent => "surface",
            TaskKind::Connector => "insertion",
            TaskKind::Latch => "rotation",
        }
    }

    /// Stage names in order.
    pub fn stage_names(self) -> &'static [&'static str] {
        match self {
            TaskKind::Transparent => &["pick", "place"],
            TaskKind::Connector => &["contact", "acquisition", "insertion", "extraction-return"],
            TaskKind::Latch => &["contact", "end-stop", "return"],
        }
    }
}

impl std::str::FromStr for TaskKind {
    type Err = crate::SimError;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "transparent" => Ok(TaskKind::Transparent),
            "connector" => Ok(TaskKind::Connector),
            "latch" => Ok(TaskKind::Latch),
            _ => Err(crate::SimError::UnknownTask(s.into())),
        }
    }
}

impl std::fmt::Display for TaskKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Gripper configuration a task asks for.
#[derive(Debug, Clone, Copy)]
pub struct GripperGeom {
    /// Distance from the fingertips to the TCP along +z_tcp (m): 0 = TCP at the fingertips;
    /// the connector task puts the TCP at the plug tip.
    pub tool_length: f64,
    /// Finger gap at start (m).
    pub initial_gap: f64,
}

/// Largest TCP speed (m/s) at which a state counts as an aliased decision state.
///
/// A state whose tool is already moving is not aliased: its twist (part of the policies'
/// robot state) shows which way the expert has begun to go. Measured on 80 latch and 80
/// transparent demos with the earlier 20 mm/s bound, the mean vertical TCP velocity at the
/// marked states was −8.8 mm/s before the latch turn vs +0.3 mm/s after it, and −4.5 vs
/// +2.2 mm/s at the transparent pick hover, so the current twist alone decoded the label.
/// Below 1 mm/s the two classes' mean twists differ by 0.2 mm/s or less.
pub const DECISION_MAX_SPEED: f64 = 0.001;

/// Largest TCP angular speed (rad/s) at which a state counts as an aliased decision state, for
/// the same reason as [`DECISION_MAX_SPEED`]: the angular twist is part of the robot state
/// too. The latch's tool yaw follows the polar angle and was still turning at 0.015–0.25 rad/s
/// at most states marked after the turn (8 demos), against ≤ 0.0003 rad/s before it: the
/// angular twist alone decoded the label. With this bound about half the latch episodes keep a
/// settled state after the turn (the return dwell is 0.2 s).
pub const DECISION_MAX_ANGULAR_SPEED: f64 = 0.005;

/// Whether the tool is settled enough for a decision state (linear and angular speed).
pub fn settled(ctx: &SceneCtx) -> bool {
    ctx.v.norm() <= DECISION_MAX_SPEED && ctx.w.norm() <= DECISION_MAX_ANGULAR_SPEED
}

/// What a scene sees of the tool after each step.
#[derive(Debug, Clone, Copy)]
pub struct SceneCtx {
    /// Time after the step.
    pub t: Instant,
    /// TCP pose.
    pub tcp: Pose,
    /// TCP linear velocity (world, m/s).
    pub v: Vector3<f64>,
    /// TCP angular velocity (world, rad/s).
    pub w: Vector3<f64>,
    /// External wrench on the tool (world, about the TCP), 5 ms low-pass.
    pub ext_world: Vector6<f64>,
    /// External wrench on the tool over the last step (world, about the TCP).
    pub ext_raw: Vector6<f64>,
    /// Gripper opening [0, 1].
    pub gripper: f64,
    /// Whether the last command was a hold.
    pub hold: bool,
}

/// Privileged ground truth of a scene (for experts and tests).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Truth {
    /// Transparent task.
    Transparent(transparent::TransparentTruth),
    /// Connector task.
    Connector(connector::ConnectorTruth),
    /// Latch task.
    Latch(latch::LatchTruth),
}

impl Truth {
    /// Where the tool first touches down (world x, y; m): the connector's hole axis, the latch
    /// finger's start point beside the arm (on the contact circle at `start_phi`), the
    /// transparent object's axis.
    pub fn touch_down_xy(&self) -> [f64; 2] {
        match self {
            Truth::Connector(t) => t.socket_xy,
            Truth::Latch(t) => {
                let r = t.polar_radius();
                [
                    t.pivot[0] + r * t.start_phi.cos(),
                    t.pivot[1] + r * t.start_phi.sin(),
                ]
            }
            Truth::Transparent(t) => [t.object.translation.x, t.object.translation.y],
        }
    }
}

/// One task's ground truth, as a [`Truth`] carries it.
pub trait TaskTruth: Sized {
    /// The task's name.
    const TASK: &'static str;
    /// The task's truth, if `truth` is of this task.
    fn from_truth(truth: Truth) -> Option<Self>;
}

macro_rules! task_truth {
    ($variant:ident, $ty:ty, $name:literal) => {
        impl TaskTruth for $ty {
            const TASK: &'static str = $name;
            fn from_truth(truth: Truth) -> Option<Self> {
                match truth {
                    Truth::$variant(t) => Some(t),
                    _ => None,
                }
            }
        }
    };
}

task_truth!(Transparent, transparent::TransparentTruth, "transparent");
task_truth!(Connector, connector::ConnectorTruth, "connector");
task_truth!(Latch, latch::LatchTruth, "latch");

/// A task scene. Implemented by the three tasks.
pub trait TaskScene: Send {
    /// Which task.
    fn kind(&self) -> TaskKind;
    /// Instruction text.
    fn instruction(&self) -> String;
    /// Maximum execution horizon (s).
    fn horizon_s(&self) -> f64;
    /// Home pose of the TCP.
    fn home(&self) -> Pose;
    /// Views the policy observes.
    fn views(&self) -> &'static [crate::View];
    /// Gripper configuration.
    fn gripper_geom(&self) -> GripperGeom;
    /// Global camera pose (world ← camera, OpenCV axes).
    fn global_camera(&self) -> Pose;
    /// Insert the scene's bodies/colliders; `gripper` is the end-effector body.
    fn build(&mut self, world: &mut PhysicsWorld, gripper: RigidBodyHandle);
    /// An environment wrench on the tool (world, about the TCP), e.g. a detent.
    fn env_wrench(&self, _ctx: &SceneCtx, _world: &PhysicsWorld) -> Vector6<f64> {
        Vector6::zeros()
    }
    /// Smallest finger gap (m) while something is held.
    fn finger_stop(&self) -> Option<f64> {
        None
    }
    /// Stage detection after a step (may change the world, e.g. attach a grasped object).
    fn update(&mut self, ctx: &SceneCtx, world: &mut PhysicsWorld, gripper: RigidBodyHandle);
    /// Stage outcomes.
    fn stages(&self) -> Vec<StageOutcome>;
    /// Metrics.
    fn metrics(&self) -> BTreeMap<String, f64>;
    /// All stages done and the task's terminal condition met.
    fn finished(&self) -> bool;
    /// A failure that ends the episode (e.g. `overload`).
    fn failed(&self) -> Option<String>;
    /// The aliased decision point at this state, if any.
    fn decision_point(&self, ctx: &SceneCtx) -> Option<DecisionPoint>;
    /// Privileged truth.
    fn truth(&self, world: &PhysicsWorld) -> Truth;
}

/// Build a scene for `kind`.
pub fn build(
    kind: TaskKind,
    rng: &mut ChaCha8Rng,
    variation: Variation,
    overlay: &crate::overlay::SceneOverlay,
) -> Box<dyn TaskScene> {
    match kind {
        TaskKind::Transparent => Box::new(transparent::TransparentScene::random(
            rng,
            variation,
            &overlay.transparent,
        )),
        TaskKind::Connector => Box::new(connector::ConnectorScene::random(
            rng,
            variation,
            &overlay.connector,
        )),
        TaskKind::Latch => Box::new(latch::LatchScene::random(rng, variation, &overlay.latch)),
    }
}

/// A cheap scene to swap in while the real one is borrowed mutably.
pub(crate) fn placeholder() -> Box<dyn TaskScene> {
    Box::new(latch::LatchScene::placeholder())
}

/// Stage bookkeeping shared by the scenes.
#[derive(Debug, Clone, Default)]
pub(crate) struct Stages {
    pub names: Vec<&'static str>,
    pub done: Vec<Option<Instant>>,
}

impl Stages {
    pub fn new(names: &[&'static str]) -> Self {
        Stages {
            names: names.to_vec(),
            done: vec![None; names.len()],
        }
    }
    /// Mark stage `i` complete at `t` (only if all earlier ones are complete).
    pub fn complete(&mut self, i: usize, t: Instant) {
        if self.done[..i].iter().all(|d| d.is_some()) && self.done[i].is_none() {
            self.done[i] = Some(t);
        }
    }
    pub fn is_done(&self, i: usize) -> bool {
        self.done[i].is_some()
    }
    pub fn all(&self) -> bool {
        self.done.iter().all(|d| d.is_some())
    }
    pub fn outcomes(&self) -> Vec<StageOutcome> {
        self.names
            .iter()
            .zip(&self.done)
            .map(|(n, d)| StageOutcome {
                name: n.to_string(),
                success: d.is_some(),
                t: *d,
            })
            .collect()
    }
}

/// A pose with the tool pointing down (tcp z = −world z), yawed by `yaw` (rad) about world z.
pub fn tool_down(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
    let r = ::nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
        * ::nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    Pose::from_parts(::nalgebra::Translation3::new(x, y, z), r)
}

/// The yaw (rad) of a tool-down pose.
pub fn yaw_of(p: &Pose) -> f64 {
    let x = p.rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// Collider user data for a visible opaque material of albedo `a`.
pub(crate) fn mat(a: f64) -> u128 {
    crate::camera::material::encode(a, false)
}
