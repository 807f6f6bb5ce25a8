//! Connector expert: approach above the (noisily estimated) socket, descend into contact,
//! push down with 6 N while sliding laterally toward the true hole axis, seat past the click,
//! pull out, return through the pre-insertion hover pose (aliased) to home. The perturbation
//! aims the first attempt off the opening (failed acquisition), backs off and retries.

use super::{press_z, task_truth, ExpertConfig, Fault, Path, Script, TaskExpert, Tick};
use crate::tasks::connector::{ConnectorTruth, HOVER_ABOVE, SEATED_DEPTH, SOCKET_TOP};
use crate::tasks::tool_down;
use crate::Sim;
use hire_core::{Action, Authority, HybridCommand, Pose};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

const GRIP: f64 = 0.125;

/// Half range of the expert's aim error per axis (m, uniform, scaled by
/// [`ExpertConfig::noise`]): where its free-space descent lands relative to the hole axis, and
/// so the lateral offsets from which its demonstrations slide to the axis in contact.
const AIM_NOISE: f64 = 0.0012;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Ph {
    Approach,
    Insert,
    Seat,
    Extract,
    Backoff,
    Return,
    Done,
}

/// The connector expert.
pub struct ConnectorExpert {
    ph: Ph,
    path: Path,
    now: f64,
    t_ph: f64,
    aim: [f64; 2],
    yaw_est: f64,
    target_xy: [f64; 2],
    extract_z: f64,
    pert: Option<Fault>,
    attempts: u32,
    best_depth: f64,
    t_progress: f64,
    wiggle_until: f64,
    truth: ConnectorTruth,
    noise: f64,
    rng: ChaCha8Rng,
}

impl TaskExpert for ConnectorExpert {
    fn new_at(sim: &Sim, cfg: &ExpertConfig, rng: &mut ChaCha8Rng, t0: f64) -> Self {
        let t: ConnectorTruth = task_truth(sim);
        let u: f64 = rng.random();
        let pert = cfg
            .fault
            .or_else(|| (u < cfg.recovery_prob).then_some(Fault::ConnectorMissedAcquisition));
        let mut e = ConnectorExpert {
            ph: Ph::Approach,
            path: Path::start(t0, sim.tcp_pose(), GRIP),
            now: t0,
            t_ph: t0,
            aim: t.socket_xy,
            yaw_est: t.socket_yaw,
            target_xy: t.socket_xy,
            extract_z: 0.0,
            pert,
            attempts: 0,
            best_depth: -1.0,
            t_progress: t0,
            wiggle_until: t0,
            truth: t.clone(),
            noise: cfg.noise,
            rng: rand::SeedableRng::seed_from_u64(rng.random()),
        };
        e.new_aim();
        e.path = e.approach_path(t0, sim.tcp_pose(), true);
        e
    }
}

impl ConnectorExpert {
    /// A draw of the expert's estimate of the socket's xy (m): the truth off by the aim error
    /// ([`AIM_NOISE`] per axis, scaled by the noise setting).
    fn estimate_xy(&mut self) -> [f64; 2] {
        let (t, n) = (&self.truth, self.noise);
        [
            t.socket_xy[0] + n * self.rng.random_range(-AIM_NOISE..AIM_NOISE),
            t.socket_xy[1] + n * self.rng.random_range(-AIM_NOISE..AIM_NOISE),
        ]
    }

    /// A draw of the expert's estimate of the socket's yaw (rad): ±0.008 rad, scaled likewise.
    fn estimate_yaw(&mut self) -> f64 {
        self.truth.socket_yaw + self.noise * self.rng.random_range(-0.008..0.008)
    }

    fn new_aim(&mut self) {
        let mut aim = self.estimate_xy();
        let t = &self.truth;
        if self.attempts == 0 && self.pert == Some(Fault::ConnectorMissedAcquisition) {
            let a: f64 = self.rng.random_range(0.0..std::f64::consts::TAU);
            aim = [
                t.socket_xy[0] + 0.0065 * a.cos(),
                t.socket_xy[1] + 0.0065 * a.sin(),
            ];
        }
        self.aim = aim;
        self.yaw_est = self.estimate_yaw();
    }

    fn approach_path(&self, t0: f64, from: Pose, first: bool) -> Path {
        let hover = tool_down(
            self.aim[0],
            self.aim[1],
            SOCKET_TOP + HOVER_ABOVE,
            self.yaw_est,
        );
        let mut above = from;
        above.translation.vector.z = from.translation.vector.z.max(SOCKET_TOP + HOVER_ABOVE);
        let mut low = hover;
        // Free-space descent ends inside the detent zone: the click's resistance (or the
        // chamfer) gives the contact onset, and the executor pushes through.
        low.translation.vector.z = SOCKET_TOP - 0.0165;
        Path::start(t0, from, GRIP)
            .then_at(above, GRIP, 0.08, 0.05)
            .then_at(hover, GRIP, 0.08, 0.3)
            .wait(if first { 0.4 } else { 0.3 })
            .then_at(low, GRIP, 0.015, 0.2)
            .wait(10.0)
    }

    fn set(&mut self, ph: Ph) {
        self.ph = ph;
        self.t_ph = self.now;
    }

    fn pose_xy(&self, xy: [f64; 2], z: f64) -> Pose {
        tool_down(xy[0], xy[1], z, self.yaw_est)
    }
}

impl Script for ConnectorExpert {
    fn tick(&mut self, sim: &Sim, auth: Authority) -> Tick {
        let dt = sim.dt();
        self.now = sim.time().as_secs_f64();
        self.truth = task_truth(sim);
        let t = self.truth.clone();
        let mut out = Tick::default();
        match self.ph {
            Ph::Approach => {
                if auth == Authority::Executor {
                    let p = sim.tcp_pose().translation.vector;
                    self.target_xy = [p.x, p.y];
                    self.best_depth = self.truth.depth;
                    self.t_progress = self.now;
                    self.set(Ph::Insert);
                }
            }
            Ph::Insert => {
                let failing =
                    self.attempts == 0 && self.pert == Some(Fault::ConnectorMissedAcquisition);
                if !failing {
                    // Compliant lateral search toward the true axis (privileged), 5 mm/s.
                    for i in 0..2 {
                        let e = t.socket_xy[i] - self.target_xy[i];
                        self.target_xy[i] += e.clamp(-0.005 * dt, 0.005 * dt);
                    }
                    self.yaw_est += (t.socket_yaw - self.yaw_est).clamp(-0.05 * dt, 0.05 * dt);
                }
                // Stall (e.g. the plug edge caught on the wall's top edge): unload briefly and
                // push laterally toward the axis ("wiggle"), then resume.
                if t.depth > self.best_depth + 0.0003 {
                    self.best_depth = t.depth;
                    self.t_progress = self.now;
                } else if !failing && t.depth > 0.0005 && self.now - self.t_progress > 0.4 {
                    self.wiggle_until = self.now + 0.25;
                    self.t_progress = self.now + 0.25;
                }
                if t.depth >= SEATED_DEPTH && t.clicked {
                    self.set(Ph::Seat);
                } else if (self.now - self.t_ph > 0.8 && t.depth < 0.002)
                    || (self.now - self.t_ph > 2.5 && t.depth < SEATED_DEPTH - 0.004)
                {
                    // No entry, or jammed at the chamfer's lower edge: back off and retry.
                    self.attempts += 1;
                    self.set(Ph::Backoff);
                } else if auth == Authority::Reasoner && self.now - self.t_ph > 0.3 && t.depth < 0.0
                {
                    self.attempts += 1;
                    self.new_aim();
                    self.path = self.approach_path(self.now, sim.tcp_pose(), false);
                    self.set(Ph::Approach);
                }
            }
            Ph::Seat => {
                if self.now - self.t_ph > 0.3 {
                    self.extract_z = sim.tcp_pose().translation.vector.z;
                    self.set(Ph::Extract);
                }
            }
            Ph::Extract => {
                self.extract_z = (self.extract_z + 0.02 * dt).min(SOCKET_TOP + 0.012);
                let out_of_hole = t.depth < -0.008;
                if out_of_hole || (auth == Authority::Reasoner && t.depth < 0.0) {
                    if auth == Authority::Executor {
                        out.request_release = true;
                    } else {
                        // The return passes the hover it came down from (its estimate of the
                        // socket, not the exact axis): the two aliased hover states are then
                        // one pose relative to the socket in each episode (at the exact axis,
                        // a linear probe on the wrist view told the return from the approach
                        // in 96 % of the states: results/fig3-leak/).
                        let hover = self.pose_xy(self.aim, SOCKET_TOP + HOVER_ABOVE);
                        self.path = Path::start(self.now, sim.tcp_pose(), GRIP)
                            .then_at(hover, GRIP, 0.04, 0.3)
                            .wait(0.4)
                            .then_at(sim.home(), GRIP, 0.1, 0.5)
                            .wait(0.5);
                        self.set(Ph::Return);
                    }
                }
            }
            Ph::Backoff => {
                if auth == Authority::Reasoner {
                    self.new_aim();
                    self.path = self.approach_path(self.now, sim.tcp_pose(), false);
                    self.set(Ph::Approach);
                } else if self.now - self.t_ph > 0.5 {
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
            Ph::Insert | Ph::Seat => Action {
                tcp_target: self.pose_xy(self.truth.socket_xy, SOCKET_TOP - SEATED_DEPTH),
                gripper: GRIP,
            },
            Ph::Extract => {
                let z = (self.extract_z + 0.02 * (t - self.now).max(0.0)).min(SOCKET_TOP + 0.012);
                Action {
                    tcp_target: self.pose_xy(self.truth.socket_xy, z),
                    gripper: GRIP,
                }
            }
            Ph::Backoff => Action {
                tcp_target: self.pose_xy(self.aim, SOCKET_TOP + HOVER_ABOVE),
                gripper: GRIP,
            },
            _ => self.path.sample(t),
        }
    }

    fn contact(&mut self, sim: &Sim) -> HybridCommand {
        match self.ph {
            Ph::Insert | Ph::Seat => {
                // Lateral axes force-controlled to zero (compliant: the chamfer guides), axial
                // push of 6 N; on a failing (off-target) attempt the lateral axes hold the aim.
                let mut c = press_z(
                    self.pose_xy(self.target_xy, SOCKET_TOP - SEATED_DEPTH),
                    -5.5,
                    GRIP,
                );
                let failing =
                    self.attempts == 0 && self.pert == Some(Fault::ConnectorMissedAcquisition);
                if !failing {
                    c.force_axes = [true, true, true, false, false, false];
                    if self.now < self.wiggle_until {
                        let p = sim.tcp_pose().translation.vector;
                        for i in 0..2 {
                            c.wrench_target[i] =
                                (3000.0 * (self.truth.socket_xy[i] - p[i])).clamp(-1.5, 1.5);
                        }
                        c.wrench_target[2] = -1.2;
                    }
                }
                c
            }
            Ph::Extract => {
                HybridCommand::motion(self.pose_xy(self.truth.socket_xy, self.extract_z), GRIP)
            }
            Ph::Backoff => HybridCommand::motion(self.pose_xy(self.aim, SOCKET_TOP + 0.012), GRIP),
            _ => {
                let mut p = sim.tcp_pose();
                p.translation.vector.z += 0.01;
                HybridCommand::motion(p, GRIP)
            }
        }
    }

    fn finished(&self) -> bool {
        self.ph == Ph::Done
    }

    fn manifold_params(&self, _sim: &Sim) -> BTreeMap<String, f64> {
        let t = &self.truth;
        BTreeMap::from([
            ("axis_point_x".into(), t.socket_xy[0]),
            ("axis_point_y".into(), t.socket_xy[1]),
            ("axis_point_z".into(), SOCKET_TOP),
            ("axis_dir_x".into(), 0.0),
            ("axis_dir_y".into(), 0.0),
            ("axis_dir_z".into(), -1.0),
            ("yaw".into(), t.socket_yaw),
            ("depth_full".into(), SEATED_DEPTH),
            (
                "clearance".into(),
                crate::tasks::connector::HOLE_HALF - crate::tasks::connector::PLUG_HALF,
            ),
        ])
    }

    fn perturbation(&self) -> Option<Fault> {
        self.pert
    }
}
