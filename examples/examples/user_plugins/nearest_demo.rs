//! A user baseline, `nearest-demo`: nearest-neighbour behaviour cloning. Training stores, for
//! every demonstrated decision, the TCP position and gripper opening (the key) and the
//! demonstrated chunk relative to that pose (the value); at run time the reasoner returns the
//! chunk of the nearest key, re-anchored at the current pose. No network, no executor.
//!
//! All it takes: this file (the [`Method`] and its reasoner, registered under the reasoner
//! type `nearest-demo`) and `user-configs/baselines/nearest-demo.toml`.

use hire_core::method::{LoadRequest, LoadedPolicy, Method, Parts, TrainRequest};
use hire_core::{Action, ActionChunk, Cce, Observation, Pose, Reasoner, ReasonerOutput, WrenchLog};
use serde::{Deserialize, Serialize};

/// `[policy.reasoner]` of `nearest-demo`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
    /// Weight of the gripper opening (0..1) against the position (m) in the distance.
    #[serde(default = "default_gripper_weight")]
    gripper_weight: f64,
}

fn default_gripper_weight() -> f64 {
    0.05
}

/// One remembered decision: key and relative chunk.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Memory {
    position: [f64; 3],
    gripper: f64,
    dt: f64,
    /// Per action: translation (m, world) and rotation (scaled axis, rad) relative to the
    /// decision pose, and the gripper target.
    relative: Vec<([f64; 3], [f64; 3], f64)>,
}

const FILE: &str = "memory.json";

fn params(parts: &Parts) -> hire_core::Result<Params> {
    parts
        .get("reasoner")
        .ok_or_else(|| hire_core::Error::invalid("nearest-demo", "`[policy.reasoner]` is missing"))?
        .params()
}

fn io_err(path: &std::path::Path, e: impl std::fmt::Display) -> hire_core::Error {
    hire_core::Error::invalid(path.display().to_string(), e.to_string())
}

struct NearestDemo;

impl Method for NearestDemo {
    fn check(&self, parts: &Parts) -> hire_core::Result<()> {
        params(parts).map(|_| ())
    }

    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        params(req.parts)?;
        let memory: Vec<Memory> = req
            .episodes
            .iter()
            .flat_map(|e| e.reasoner.iter())
            .filter(|s| !s.target.actions.is_empty())
            .map(|s| {
                let at = s.obs.tcp_pose;
                let relative = s
                    .target
                    .actions
                    .iter()
                    .map(|a| {
                        let d = a.tcp_target.translation.vector - at.translation.vector;
                        let r = (at.rotation.inverse() * a.tcp_target.rotation).scaled_axis();
                        ([d.x, d.y, d.z], [r.x, r.y, r.z], a.gripper)
                    })
                    .collect();
                let p = at.translation.vector;
                Memory {
                    position: [p.x, p.y, p.z],
                    gripper: s.obs.gripper,
                    dt: s.target.dt,
                    relative,
                }
            })
            .collect();
        if memory.is_empty() {
            return Err(hire_core::Error::invalid(
                "nearest-demo training data",
                "the demos have no decision with a target chunk: generate demos first",
            ));
        }
        std::fs::create_dir_all(req.dir).map_err(|e| io_err(req.dir, e))?;
        let path = req.dir.join(FILE);
        let text = serde_json::to_string(&memory).map_err(|e| io_err(&path, e))?;
        // Atomic: a crash leaves the old file or none, never half of one.
        let tmp = req.dir.join(format!("{FILE}.tmp"));
        std::fs::write(&tmp, text).map_err(|e| io_err(&tmp, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| io_err(&path, e))
    }

    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        let p = params(req.parts)?;
        let path = req.dir.join(FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
        let memory: Vec<Memory> = serde_json::from_str(&text).map_err(|e| io_err(&path, e))?;
        Ok(LoadedPolicy {
            reasoner: Box::new(NearestReasoner {
                memory,
                gripper_weight: p.gripper_weight,
            }),
            executor: None,
        })
    }
}

struct NearestReasoner {
    memory: Vec<Memory>,
    gripper_weight: f64,
}

impl Reasoner for NearestReasoner {
    fn reason(&mut self, obs: &Observation, _: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        let p = obs.tcp_pose.translation.vector;
        let dist = |m: &Memory| {
            let d = nalgebra::Vector3::from(m.position) - p;
            d.norm_squared() + (self.gripper_weight * (m.gripper - obs.gripper)).powi(2)
        };
        let best = self
            .memory
            .iter()
            .min_by(|a, b| dist(a).total_cmp(&dist(b)))
            .ok_or_else(|| hire_core::Error::invalid("nearest-demo", "empty memory"))?;
        let at = obs.tcp_pose;
        let actions = best
            .relative
            .iter()
            .map(|(d, r, g)| {
                let rot = at.rotation * nalgebra::UnitQuaternion::from_scaled_axis((*r).into());
                let tr = at.translation.vector + nalgebra::Vector3::from(*d);
                Action {
                    tcp_target: Pose::from_parts(tr.into(), rot),
                    gripper: *g,
                }
            })
            .collect();
        Ok(ReasonerOutput {
            chunk: ActionChunk {
                t0: obs.t,
                dt: best.dt,
                actions,
            },
            cce: Cce {
                t: obs.t,
                data: Vec::new(),
            },
        })
    }
}

hire_core::register_method!(
    "nearest-demo",
    "user example: nearest-neighbour behaviour cloning of the demonstrated chunks",
    |_| Ok(Box::new(NearestDemo))
);
