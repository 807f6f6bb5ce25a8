//! Test fixtures shared by the baselines' tests: tiny press-down episodes (8 × 8 views, a 3 N
//! contact between 1.0 and 2.5 s) and a backend wrapper that checks every command against the
//! limits.

use crate::method::Budget;
use hire_core::config::PartConfig;
use hire_core::dataset::{ContactInterval, Episode, EpisodeMeta, ExecutorSample, ReasonerSample};
use hire_core::{
    Action, ActionChunk, BackendCommand, ContactEntry, Frame, HybridCommand, Image, Instant,
    Limits, Observation, Pose, RobotState, Twist, Wrench, WrenchSample,
};
use hire_robot::backend::RobotBackend;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::collections::BTreeMap;

/// TCP height (m) of the fixture trajectory at time `t` (s): down at 2 cm/s, 1.5 s in contact
/// at 3 cm, then up.
pub(crate) fn z_at(t: f64) -> f64 {
    if t < 1.0 {
        0.05 - 0.02 * t
    } else if t < 2.5 {
        0.03
    } else {
        0.03 + 0.02 * (t - 2.5)
    }
}

pub(crate) fn pose_at(t: f64) -> Pose {
    Isometry3::from_parts(
        Translation3::new(0.4, 0.0, z_at(t)),
        UnitQuaternion::identity(),
    )
}

pub(crate) fn fz_at(t: f64, seed: u64) -> f64 {
    let noise = 0.05 * ((t * 37.0 + seed as f64).sin());
    let f = if (1.0..2.5).contains(&t) {
        3.0 * ((t - 1.0) / 0.2).min(1.0)
    } else {
        0.0
    };
    f + noise
}

pub(crate) fn view(name: &str, t: f64) -> Image {
    let mut img = Image::zeros(name, 8, 8, 2);
    for (i, v) in img.data.iter_mut().enumerate() {
        *v = ((i % 13) as f32 / 13.0) * z_at(t) as f32 * 10.0;
    }
    img
}

/// One tiny press-down episode (seeded noise on the wrench).
pub(crate) fn episode(seed: u64) -> Episode {
    let wrench: Vec<WrenchSample> = (0..300)
        .map(|k| {
            let t = k as f64 * 0.01;
            WrenchSample {
                t: Instant::from_secs_f64(t),
                wrench: Wrench::new(
                    Frame::Tcp,
                    Vector3::new(0.0, 0.0, fz_at(t, seed)),
                    Vector3::zeros(),
                ),
            }
        })
        .collect();
    let state_at = |t: f64| {
        let mut s = RobotState::at_rest(Instant::from_secs_f64(t), pose_at(t));
        s.wrench_tcp = Wrench::new(
            Frame::Tcp,
            Vector3::new(0.0, 0.0, fz_at(t, seed)),
            Vector3::zeros(),
        );
        s
    };
    let reasoner = (0..14)
        .map(|k| {
            let t = k as f64 * 0.2;
            let obs = Observation {
                t: Instant::from_secs_f64(t),
                views: vec![view("global", t), view("wrist", t)],
                instruction: "press the plate".into(),
                tcp_pose: pose_at(t),
                tcp_twist: Twist::zero(Frame::World),
                gripper: 1.0,
                wrench: state_at(t).wrench_tcp,
            };
            ReasonerSample {
                target: ActionChunk {
                    t0: obs.t,
                    dt: 0.1,
                    actions: (1..=10)
                        .map(|j| Action {
                            tcp_target: pose_at(t + 0.1 * j as f64),
                            gripper: 1.0,
                        })
                        .collect(),
                },
                obs,
                stage: "press".into(),
                decision: None,
                in_contact: (1.0..2.5).contains(&t),
            }
        })
        .collect();
    let frame = Isometry3::from_parts(
        Translation3::new(0.4, 0.0, 0.03),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 0.0, 0.0)),
    );
    let executor = (50..125)
        .map(|k| {
            let t = k as f64 * 0.02;
            ExecutorSample {
                state: state_at(t),
                wrist: None,
                expert: HybridCommand {
                    pose_target: pose_at(t + 0.02),
                    wrench_target: nalgebra::Vector6::new(0.0, 0.0, 3.0, 0.0, 0.0, 0.0),
                    force_axes: [false, false, true, false, false, false],
                    frame,
                    gripper: 1.0,
                },
                interval: 0,
            }
        })
        .collect();
    Episode {
        meta: EpisodeMeta {
            task: "latch".into(),
            seed,
            instruction: "press the plate".into(),
            stages: vec![],
            metrics: Default::default(),
            duration_s: 3.0,
        },
        wrench,
        reasoner,
        executor,
        intervals: vec![ContactInterval {
            start: Instant::from_secs_f64(1.0),
            end: Instant::from_secs_f64(2.5),
            entry: ContactEntry {
                t: Instant::from_secs_f64(1.0),
                tcp_pose: pose_at(1.0),
                trace: vec![],
            },
            manifold: "surface".into(),
            manifold_params: Default::default(),
        }],
    }
}

/// A few fixture episodes.
pub(crate) fn episodes() -> Vec<Episode> {
    (0..3).map(episode).collect()
}

/// Parts from `[policy.<key>]` TOML snippets.
pub(crate) fn parts(entries: &[(&str, &str)]) -> BTreeMap<String, PartConfig> {
    entries
        .iter()
        .map(|(k, text)| {
            (
                (*k).to_string(),
                PartConfig::parse(text).expect("part parses"),
            )
        })
        .collect()
}

/// A tiny budget.
pub(crate) fn budget(steps: usize) -> Budget {
    Budget {
        steps,
        batch_size: 4,
        learning_rate: 1e-3,
        weight_decay: 0.0,
        warmup_steps: 0,
        grad_clip: 1.0,
        executor_share: 0.5,
    }
}

/// A backend that checks every command against `limits` before passing it on.
pub(crate) struct Checked<B> {
    pub inner: B,
    pub limits: Limits,
    pub sent: usize,
    pub violations: usize,
}

impl<B: RobotBackend> RobotBackend for Checked<B> {
    hire_robot::forward_backend!(
        inner: name, clock, reset, state, poll_wrench, set_mode, stop, render, advance
    );
    fn send(&mut self, cmd: &BackendCommand) -> hire_robot::Result<()> {
        self.sent += 1;
        let finite = cmd
            .pose_target
            .translation
            .vector
            .iter()
            .all(|x| x.is_finite());
        if !(finite && self.limits.admits(cmd)) {
            self.violations += 1;
        }
        self.inner.send(cmd)
    }
}

/// A spring-wall world with 8 × 8 views, wrapped in [`Checked`].
pub(crate) fn spring_wall(limits: &Limits) -> Checked<impl RobotBackend> {
    use hire_robot::sim::double::{SpringWall, SpringWallConfig};
    let world = SpringWall::new(SpringWallConfig {
        image_px: 8,
        wall_z: 0.03,
        ..SpringWallConfig::default()
    });
    Checked {
        inner: hire_robot::sim::SimBackend::new(world, limits.clone()),
        limits: limits.clone(),
        sent: 0,
        violations: 0,
    }
}
