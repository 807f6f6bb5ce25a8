//! Latch expert: approach behind an arm, press 3 N on the plate, push the arm around the pivot
//! (rotation about the pivot, yaw following the polar angle), feel the end-stop, unload, lift,
//! return through the start hover pose (the aliased state) to home.

use super::{press_z, task_truth, ExpertConfig, Fault, Path, Script, TaskExpert, Tick};
use crate::tasks::latch::{end_stop_phi, polar_pose, LatchTruth, HOVER_Z, NORMAL_FORCE};
use crate::Sim;
use hire_core::{Action, Authority, HybridCommand, Pose};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Ph {
    Approach,
    Rotate,
    EndStop,
    Unload,
    Lift,
    Return,
    Done,
}

/// The latch expert.
pub struct LatchExpert {
    ph: Ph,
    path: Path,
    now: f64,
    t_ph: f64,
    phi_cmd: f64,
    r_cmd: f64,
    r_nom: f64,
    omega: f64,
    pert: Option<Fault>,
    drift_start: f64,
    drift_on: bool,
    recovering: bool,
    lost_since: Option<f64>,
    had_arm: bool,
    obstruct_since: Option<f64>,
    truth: LatchTruth,
    approach_noise: (f64, f64),
    /// The first approach's detour: (arc, radial) offset of the first hover from the right one
    /// (m), [`ExpertConfig::approach_offset_prob`].
    approach_offset: Option<(f64, f64)>,
}

impl TaskExpert for LatchExpert {
    fn new_at(sim: &Sim, cfg: &ExpertConfig, rng: &mut ChaCha8Rng, t0: f64) -> Self {
        let t: LatchTruth = task_truth(sim);
        let n = cfg.noise;
        let r_nom = t.polar_radius() + n * rng.random_range(-0.0008..0.0008);
        let omega = if n > 0.0 {
            rng.random_range(0.45..0.6)
        } else {
            0.5
        };
        let u: f64 = rng.random();
        let pick: bool = rng.random();
        let pert = cfg.fault.or_else(|| {
            (u < cfg.recovery_prob).then_some(if pick {
                Fault::LatchInwardDrift
            } else {
                Fault::LatchOutwardDrift
            })
        });
        let drift_start = rng.random_range(0.35..0.8);
        let approach_noise = (
            n * rng.random_range(-0.001..0.001),
            n * rng.random_range(-0.001..0.001),
        );
        // Drawn last, so that every earlier draw (and so an episode without a detour) is as
        // it was before the option existed.
        let detour: f64 = rng.random();
        let arc = rng.random_range(0.004..0.014) * if rng.random::<bool>() { 1.0 } else { -1.0 };
        let radial = rng.random_range(-0.003..0.003);
        let approach_offset = (detour < cfg.approach_offset_prob).then_some((arc, radial));
        let mut e = LatchExpert {
            ph: Ph::Approach,
            path: Path::start(t0, sim.tcp_pose(), 0.0),
            now: t0,
            t_ph: t0,
            phi_cmd: t.start_phi,
            r_cmd: r_nom,
            r_nom,
            omega,
            pert,
            drift_start,
            drift_on: false,
            recovering: false,
            lost_since: None,
            had_arm: false,
            obstruct_since: None,
            truth: t.clone(),
            approach_noise,
            approach_offset,
        };
        e.path = e.approach_path(t0, sim.tcp_pose(), t.start_phi, true);
        e
    }
}

impl LatchExpert {
    /// The hover pose above polar angle `phi` with this episode's approach noise: where the
    /// tool waits on the way in and, for the start angle, on the way back (the aliased pair
    /// must not differ in where the tool waits).
    fn noisy_hover(&self, phi: f64) -> Pose {
        let mut hover = polar_pose(&self.truth, phi, self.truth.polar_radius(), HOVER_Z);
        hover.translation.vector.x += self.approach_noise.0;
        hover.translation.vector.y += self.approach_noise.1;
        hover
    }

    fn approach_path(&self, t0: f64, from: Pose, phi: f64, first: bool) -> Path {
        let hover = self.noisy_hover(phi);
        let mut above = from;
        above.translation.vector.z = from.translation.vector.z.max(HOVER_Z);
        let mut low = hover;
        low.translation.vector.z = -0.003;
        let path = Path::start(t0, from, 0.0).then_at(above, 0.0, 0.08, 0.05);
        let path = match self.approach_offset.filter(|_| first) {
            // Stop beside the right hover, then correct at hover height (slowly, as one
            // would under the wrist view).
            Some((arc, radial)) => {
                let r = self.truth.polar_radius();
                let mut off = polar_pose(&self.truth, phi + arc / r, r + radial, HOVER_Z);
                off.translation.vector.x += self.approach_noise.0;
                off.translation.vector.y += self.approach_noise.1;
                path.then_at(off, 0.0, 0.08, 0.3)
                    .wait(0.3)
                    .then_at(hover, 0.0, 0.02, 0.3)
            }
            None => path.then_at(hover, 0.0, 0.08, 0.3),
        };
        path.wait(if first { 0.4 } else { 0.2 })
            .then_at(low, 0.0, 0.02, 0.2)
            .wait(10.0)
    }

    fn polar_of(&self, p: &Pose) -> (f64, f64) {
        let d = p.translation.vector;
        let x = d.x - self.truth.pivot[0];
        let y = d.y - self.truth.pivot[1];
        (y.atan2(x), (x * x + y * y).sqrt())
    }

    fn set(&mut self, ph: Ph) {
        self.ph = ph;
        self.t_ph = self.now;
    }
}

impl Script for LatchExpert {
    fn tick(&mut self, sim: &Sim, auth: Authority) -> Tick {
        let dt = sim.dt();
        self.now = sim.time().as_secs_f64();
        self.truth = task_truth(sim);
        let t = self.truth.clone();
        let mut out = Tick::default();
        let w = sim.true_wrench_world();
        let (phi, _r) = self.polar_of(&sim.tcp_pose());
        let rhat = nalgebra::Vector2::new(phi.cos(), phi.sin());
        let f_rad = w.force().xy().dot(&rhat);
        match self.ph {
            Ph::Approach => {
                if auth == Authority::Executor {
                    self.phi_cmd = phi;
                    self.r_cmd = self.r_nom;
                    self.had_arm = false;
                    self.lost_since = None;
                    self.set(Ph::Rotate);
                }
            }
            Ph::Rotate => {
                if auth == Authority::Reasoner && self.now - self.t_ph > 0.3 {
                    // Lost contact unexpectedly: re-approach behind the arm.
                    let phi_back = t.start_phi + t.angle;
                    self.path = self.approach_path(self.now, sim.tcp_pose(), phi_back, false);
                    self.set(Ph::Approach);
                    return out;
                }
                // Advance, with the lead over the finger bounded (≈ 3.5 mm of arc).
                let lead = self.phi_cmd - phi;
                if lead < 0.08 {
                    self.phi_cmd += self.omega * dt;
                }
                if t.arm_contact {
                    self.had_arm = true;
                    self.lost_since = None;
                }
                // Injected drift and its recovery.
                if let Some(f) = self.pert {
                    if !self.recovering && t.angle > self.drift_start {
                        self.drift_on = true;
                    }
                    if self.drift_on {
                        match f {
                            Fault::LatchInwardDrift => {
                                self.r_cmd -= 0.010 * dt;
                                if t.hub_contact {
                                    let s = *self.obstruct_since.get_or_insert(self.now);
                                    if self.now - s > 0.4 || f_rad.abs() > 4.5 {
                                        self.drift_on = false;
                                        self.recovering = true;
                                    }
                                }
                            }
                            Fault::LatchOutwardDrift => {
                                self.r_cmd += 0.025 * dt;
                                if self.had_arm && !t.arm_contact {
                                    let s = *self.lost_since.get_or_insert(self.now);
                                    if self.now - s > 0.15 {
                                        self.drift_on = false;
                                        self.recovering = true;
                                        self.r_cmd = self.r_nom;
                                        self.set(Ph::Lift);
                                        return out;
                                    }
                                }
                            }
                            _ => {}
                        }
                    }
                }
                if self.recovering && !self.drift_on {
                    let e = self.r_nom - self.r_cmd;
                    self.r_cmd += e.clamp(-0.01 * dt, 0.01 * dt);
                }
                let f_tan = w.force().xy().perp(&rhat).abs();
                if t.angle >= 89f64.to_radians() || (t.angle > 80f64.to_radians() && f_tan > 5.0) {
                    self.set(Ph::EndStop);
                }
            }
            Ph::EndStop => {
                let lead = self.phi_cmd - phi;
                if lead < 0.08 {
                    self.phi_cmd += self.omega * dt;
                }
                if self.now - self.t_ph > 0.3 {
                    self.phi_cmd = phi;
                    self.set(Ph::Unload);
                }
            }
            Ph::Unload => {
                if self.now - self.t_ph > 0.3 {
                    self.set(Ph::Lift);
                    out.request_release = true;
                }
            }
            Ph::Lift => {
                if auth == Authority::Reasoner {
                    if t.end_stop {
                        let hover = self.noisy_hover(t.start_phi);
                        let mut up = sim.tcp_pose();
                        up.translation.vector.z = HOVER_Z;
                        self.path = Path::start(self.now, sim.tcp_pose(), 0.0)
                            .then_at(up, 0.0, 0.05, 0.2)
                            .then_at(hover, 0.0, 0.06, 0.3)
                            // Long enough for the tool yaw, which turned with the handle, to
                            // settle at the start hover: the aliased state after the turn
                            // must be as still as the one before it (0.4 s left half the
                            // episodes without a settled one).
                            .wait(1.0)
                            .then_at(sim.home(), 0.0, 0.1, 0.5)
                            .wait(0.5);
                        self.set(Ph::Return);
                    } else {
                        let phi_back = t.start_phi + t.angle;
                        self.path = self.approach_path(self.now, sim.tcp_pose(), phi_back, false);
                        self.set(Ph::Approach);
                    }
                } else if self.now - self.t_ph > 0.6 {
                    out.request_release = true;
                }
            }
            Ph::Return => {
                if self.path.done(self.now) {
                    self.set(Ph::Done);
                }
            }
            Ph::Done => {}
        }
        out
    }

    fn plan(&self, t: f64) -> Action {
        match self.ph {
            Ph::Rotate | Ph::EndStop => {
                let phi = self.phi_cmd + self.omega * (t - self.now).max(0.0);
                let phi = phi.min(end_stop_phi(&self.truth) + 0.1);
                Action {
                    tcp_target: polar_pose(&self.truth, phi, self.r_cmd, -0.002),
                    gripper: 0.0,
                }
            }
            Ph::Unload | Ph::Lift => {
                let (phi, r) = (self.phi_cmd, self.r_cmd);
                Action {
                    tcp_target: polar_pose(&self.truth, phi, r, 0.03),
                    gripper: 0.0,
                }
            }
            _ => self.path.sample(t),
        }
    }

    fn contact(&mut self, sim: &Sim) -> HybridCommand {
        let t = &self.truth;
        match self.ph {
            Ph::Rotate | Ph::EndStop => press_z(
                polar_pose(t, self.phi_cmd, self.r_cmd, 0.0),
                -NORMAL_FORCE,
                0.0,
            ),
            Ph::Unload => {
                let s = ((self.now - self.t_ph) / 0.3).clamp(0.0, 1.0);
                press_z(
                    polar_pose(t, self.phi_cmd, self.r_cmd, 0.0),
                    -NORMAL_FORCE * (1.0 - s),
                    0.0,
                )
            }
            _ => {
                // Lift straight up out of contact.
                let mut p = sim.tcp_pose();
                p.translation.vector.z = 0.03;
                HybridCommand::motion(p, 0.0)
            }
        }
    }

    fn finished(&self) -> bool {
        self.ph == Ph::Done
    }

    fn manifold_params(&self, _sim: &Sim) -> BTreeMap<String, f64> {
        let t = &self.truth;
        BTreeMap::from([
            ("pivot_x".into(), t.pivot[0]),
            ("pivot_y".into(), t.pivot[1]),
            ("pivot_z".into(), t.pivot[2]),
            ("axis_x".into(), 0.0),
            ("axis_y".into(), 0.0),
            ("axis_z".into(), 1.0),
            ("radius".into(), t.polar_radius()),
            ("yaw_offset".into(), t.lag()),
            ("normal_force".into(), NORMAL_FORCE),
            ("angle_start".into(), t.start_phi),
            ("angle_end".into(), end_stop_phi(t)),
        ])
    }

    fn perturbation(&self) -> Option<Fault> {
        self.pert
    }
}
