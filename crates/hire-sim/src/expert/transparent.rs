//! Transparent pick-and-place expert: probe the object top with the closed fingertips (light
//! touch), unload and retreat to the probe hover (aliased), open, grasp at the probed height,
//! lift, probe the coaster with the held object, unload, back to the place hover (aliased),
//! release just above the surface, retreat home. The perturbation aborts the first probe
//! descent early and probes again.

use super::{press_z, task_truth, ExpertConfig, Fault, Path, Script, TaskExpert, Tick};
use crate::tasks::tool_down;
use crate::tasks::transparent::{TransparentTruth, PLACE_HOVER, PROBE_HOVER};
use crate::Sim;
use hire_core::{Action, Authority, HybridCommand, Pose};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Ph {
    Approach,
    ProbePress,
    ProbeUnload,
    ProbeLift,
    Grasp,
    PlacePress,
    PlaceUnload,
    PlaceLift,
    Release,
    Done,
}

/// The transparent expert.
pub struct TransparentExpert {
    ph: Ph,
    path: Path,
    now: f64,
    t_ph: f64,
    pert: Option<Fault>,
    truth: TransparentTruth,
    xy_noise: [f64; 2],
    speed: f64,
    depth_noise: f64,
    top_measured: f64,
    press_pose: Pose,
    gripper: f64,
}

impl TaskExpert for TransparentExpert {
    fn new_at(sim: &Sim, cfg: &ExpertConfig, rng: &mut ChaCha8Rng, t0: f64) -> Self {
        let t: TransparentTruth = task_truth(sim);
        let n = cfg.noise;
        let u: f64 = rng.random();
        let pert = cfg
            .fault
            .or_else(|| (u < cfg.recovery_prob).then_some(Fault::TransparentShallowProbe));
        let mut e = TransparentExpert {
            ph: Ph::Approach,
            path: Path::start(t0, sim.tcp_pose(), 0.0),
            now: t0,
            t_ph: t0,
            pert,
            truth: t.clone(),
            xy_noise: [
                n * rng.random_range(-0.002..0.002),
                n * rng.random_range(-0.002..0.002),
            ],
            speed: 0.015 + n * rng.random_range(-0.003..0.003),
            depth_noise: n * rng.random_range(-0.002..0.002),
            top_measured: t.height,
            press_pose: sim.tcp_pose(),
            gripper: 0.0,
        };
        let o = t.object.translation.vector;
        let hover = tool_down(o.x, o.y, t.height + PROBE_HOVER, 0.0);
        let mut noisy = hover;
        noisy.translation.vector.x += e.xy_noise[0];
        noisy.translation.vector.y += e.xy_noise[1];
        let mut low = noisy;
        low.translation.vector.z = t.height - 0.01;
        let mut above = sim.tcp_pose();
        above.translation.vector.x = o.x;
        above.translation.vector.y = o.y;
        above.translation.vector.z = above.translation.vector.z.max(t.height + 0.06);
        let mut p = Path::start(t0, sim.tcp_pose(), 0.0)
            .then_at(above, 0.0, 0.1, 0.3)
            .then_at(hover, 0.0, 0.06, 0.3)
            .wait(0.6);
        if pert == Some(Fault::TransparentShallowProbe) {
            let mut shallow = noisy;
            shallow.translation.vector.z = t.height + 0.006;
            p = p
                .then_at(shallow, 0.0, e.speed, 0.2)
                .wait(0.2)
                .then_at(hover, 0.0, 0.03, 0.2)
                .wait(0.6);
        }
        e.path = p
            .then_at(noisy, 0.0, 0.03, 0.1)
            .then_at(low, 0.0, e.speed, 0.2)
            .wait(10.0);
        e
    }
}

impl TransparentExpert {
    fn set(&mut self, ph: Ph) {
        self.ph = ph;
        self.t_ph = self.now;
    }

    fn surface(&self) -> f64 {
        self.truth.target[2]
    }

    fn place_hover(&self) -> Pose {
        let t = &self.truth;
        tool_down(
            t.target[0],
            t.target[1],
            t.target[2] + PLACE_HOVER + t.grasp_offset,
            0.0,
        )
    }
}

impl Script for TransparentExpert {
    fn tick(&mut self, sim: &Sim, auth: Authority) -> Tick {
        self.now = sim.time().as_secs_f64();
        self.truth = task_truth(sim);
        let mut out = Tick::default();
        let here = sim.tcp_pose();
        match self.ph {
            Ph::Approach => {
                if auth == Authority::Executor {
                    self.top_measured = here.translation.vector.z;
                    self.press_pose = here;
                    self.set(Ph::ProbePress);
                }
            }
            Ph::ProbePress => {
                if self.now - self.t_ph > 0.2 {
                    self.set(Ph::ProbeUnload);
                }
            }
            Ph::ProbeUnload => {
                if self.now - self.t_ph > 0.2 {
                    self.set(Ph::ProbeLift);
                    out.request_release = true;
                }
            }
            Ph::ProbeLift => {
                if auth == Authority::Reasoner {
                    let t = &self.truth;
                    let o = t.object.translation.vector;
                    let hover = tool_down(o.x, o.y, t.height + PROBE_HOVER, 0.0);
                    let depth = (0.025f64).min(t.height - 0.012) + self.depth_noise;
                    let grasp = tool_down(o.x, o.y, self.top_measured - depth, 0.0);
                    let mut lift = grasp;
                    lift.translation.vector.z = self.top_measured + 0.06;
                    let ph = self.place_hover_from(
                        self.top_measured - depth - t.object.translation.vector.z,
                    );
                    let mut ph_above = ph;
                    ph_above.translation.vector.z =
                        ph.translation.vector.z.max(lift.translation.vector.z);
                    let mut low = ph;
                    low.translation.vector.z -= PLACE_HOVER + 0.01;
                    self.path = Path::start(self.now, here, 0.0)
                        .then_at(hover, 0.0, 0.03, 0.2)
                        .wait(0.5)
                        .then(hover, 1.0, 0.5)
                        .then_at(grasp, 1.0, 0.05, 0.3)
                        .wait(0.1)
                        .then(grasp, 0.0, 0.6)
                        .then_at(lift, 0.0, 0.06, 0.3)
                        .then_at(ph_above, 0.0, 0.1, 0.3)
                        .then_at(ph, 0.0, 0.06, 0.3)
                        .wait(0.6)
                        .then_at(low, 0.0, self.speed, 0.2)
                        .wait(10.0);
                    self.set(Ph::Grasp);
                } else if self.now - self.t_ph > 0.6 {
                    out.request_release = true;
                }
            }
            Ph::Grasp => {
                if auth == Authority::Executor && self.truth.grasped && self.now - self.t_ph > 2.0 {
                    let t = &self.truth;
                    let bottom = here.translation.vector.z - t.grasp_offset;
                    if bottom < self.surface() + 0.006 {
                        self.press_pose = here;
                        self.set(Ph::PlacePress);
                    }
                }
            }
            Ph::PlacePress => {
                if self.now - self.t_ph > 0.2 {
                    self.set(Ph::PlaceUnload);
                }
            }
            Ph::PlaceUnload => {
                if self.now - self.t_ph > 0.2 {
                    self.set(Ph::PlaceLift);
                    out.request_release = true;
                }
            }
            Ph::PlaceLift => {
                if auth == Authority::Reasoner {
                    let hover = self.place_hover();
                    let mut rel = hover;
                    rel.translation.vector.z = self.surface() + self.truth.grasp_offset + 0.004;
                    let mut up = rel;
                    up.translation.vector.z += 0.08;
                    self.path = Path::start(self.now, here, 0.0)
                        .then_at(hover, 0.0, 0.03, 0.2)
                        .wait(0.4)
                        .then_at(rel, 0.0, 0.04, 0.3)
                        .then(rel, 1.0, 0.4)
                        .wait(0.2)
                        .then_at(up, 1.0, 0.05, 0.3)
                        .then_at(sim.home(), 1.0, 0.1, 0.5)
                        .wait(0.5);
                    self.set(Ph::Release);
                } else if self.now - self.t_ph > 0.6 {
                    out.request_release = true;
                }
            }
            Ph::Release => {
                if self.path.done(self.now) {
                    self.set(Ph::Done);
                }
            }
            Ph::Done => {}
        }
        self.gripper = self.plan(self.now).gripper;
        out
    }

    fn plan(&self, t: f64) -> Action {
        match self.ph {
            Ph::ProbePress | Ph::ProbeUnload | Ph::PlacePress | Ph::PlaceUnload => Action {
                tcp_target: self.press_pose,
                gripper: 0.0,
            },
            Ph::ProbeLift | Ph::PlaceLift => {
                let mut p = self.press_pose;
                p.translation.vector.z += 0.01;
                Action {
                    tcp_target: p,
                    gripper: 0.0,
                }
            }
            _ => self.path.sample(t),
        }
    }

    fn contact(&mut self, sim: &Sim) -> HybridCommand {
        match self.ph {
            Ph::ProbePress | Ph::PlacePress => press_z(self.press_pose, -1.5, 0.0),
            Ph::ProbeUnload | Ph::PlaceUnload => {
                let s = ((self.now - self.t_ph) / 0.2).clamp(0.0, 1.0);
                press_z(self.press_pose, -1.5 * (1.0 - s), 0.0)
            }
            Ph::ProbeLift | Ph::PlaceLift => {
                let mut p = self.press_pose;
                p.translation.vector.z += 0.012;
                HybridCommand::motion(p, 0.0)
            }
            _ => {
                // Contact during a free-space leg (e.g. the held object's weight, a brush):
                // keep following the plan.
                let _ = sim;
                let a = self.path.sample(self.now + 0.02);
                HybridCommand::motion(a.tcp_target, a.gripper)
            }
        }
    }

    fn finished(&self) -> bool {
        self.ph == Ph::Done
    }

    fn manifold_params(&self, _sim: &Sim) -> BTreeMap<String, f64> {
        let t = &self.truth;
        let o = t.object.translation.vector;
        let (px, py, pz) = if self.ph == Ph::Grasp || t.grasped {
            (t.target[0], t.target[1], t.target[2])
        } else {
            (o.x, o.y, t.height)
        };
        BTreeMap::from([
            ("point_x".into(), px),
            ("point_y".into(), py),
            ("point_z".into(), pz),
            ("normal_x".into(), 0.0),
            ("normal_y".into(), 0.0),
            ("normal_z".into(), 1.0),
            ("friction".into(), 0.6),
        ])
    }

    fn perturbation(&self) -> Option<Fault> {
        self.pert
    }
}

impl TransparentExpert {
    fn place_hover_from(&self, grasp_offset: f64) -> Pose {
        let t = &self.truth;
        tool_down(
            t.target[0],
            t.target[1],
            t.target[2] + PLACE_HOVER + grasp_offset,
            0.0,
        )
    }
}
