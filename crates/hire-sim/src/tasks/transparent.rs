//! Transparent task (being written).

use super::{mat, tool_down, GripperGeom, SceneCtx, Stages, TaskKind, TaskScene, Truth};
use crate::config::Variation;
use ::nalgebra::{Point3, Vector3};
use hire_core::dataset::{DecisionPoint, StageOutcome};
use hire_core::Pose;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Ground truth of the scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransparentTruth {}

/// The scene.
pub struct TransparentScene {
    stages: Stages,
}

impl TransparentScene {
    /// A randomized scene.
    pub fn random(_rng: &mut ChaCha8Rng, _variation: Variation) -> Self {
        TransparentScene {
            stages: Stages::new(TaskKind::Transparent.stage_names()),
        }
    }
}

impl TaskScene for TransparentScene {
    fn kind(&self) -> TaskKind {
        TaskKind::Transparent
    }
    fn instruction(&self) -> String {
        "todo".into()
    }
    fn horizon_s(&self) -> f64 {
        20.0
    }
    fn home(&self) -> Pose {
        tool_down(0.0, 0.0, 0.15, 0.0)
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
        crate::sim::look_at(
            &Point3::new(-0.22, 0.0, 0.28),
            &Point3::origin(),
            &Vector3::z(),
        )
    }
    fn build(&mut self, world: &mut PhysicsWorld, _gripper: RigidBodyHandle) {
        world.insert_collider(
            ColliderBuilder::cuboid(0.3, 0.3, 0.01)
                .translation(Vector::new(0.0, 0.0, -0.01))
                .user_data(mat(0.5)),
            None,
        );
    }
    fn update(&mut self, _ctx: &SceneCtx, _world: &mut PhysicsWorld, _gripper: RigidBodyHandle) {}
    fn stages(&self) -> Vec<StageOutcome> {
        self.stages.outcomes()
    }
    fn metrics(&self) -> BTreeMap<String, f64> {
        BTreeMap::new()
    }
    fn finished(&self) -> bool {
        false
    }
    fn failed(&self) -> Option<String> {
        None
    }
    fn decision_point(&self, _ctx: &SceneCtx) -> Option<DecisionPoint> {
        None
    }
    fn truth(&self, _world: &PhysicsWorld) -> Truth {
        Truth::Transparent(TransparentTruth {})
    }
}
