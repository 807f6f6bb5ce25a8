//! Connector expert: approach the hover above the socket, descend into contact with a lateral
//! drift that it executes but does not label (the estimate's noise, within the chamfer's
//! capture; in a share of the demonstrations beyond it), and if the plug lands on the socket's
//! flat top face, search for the opening on a spiral about
//! the contact point while pressing (the search a real robot runs: driven by what the policy
//! sees, its own motion since contact and the plug's drop into the chamfer, not by the
//! simulator's truth); once the plug drops into the chamfer, push down with 5.5 N laterally
//! compliant (the chamfer and walls centre it), seat past the click, pull out, return through
//! the pre-insertion hover pose (aliased) to home. A spiral that ends without a drop backs off
//! and hands back for a new approach. The perturbation aims the first attempt beyond the
//! spiral's reach (failed acquisition), so it backs off and retries.
//!
//! Revision 3 (see [`super::EXPERT_REVISION`]): before it, the expert aimed with the noise in
//! its labels and, in contact, slid toward the true hole axis, which it read from the
//! simulator; a policy cannot see that direction on the flat face and pressed beside the
//! opening.

use super::{press_z, ExpertConfig, Fault, Path, Script, Tick};
use crate::tasks::connector::{ConnectorTruth, HOVER_ABOVE, SEATED_DEPTH, SOCKET_TOP};
use crate::tasks::tool_down;
use crate::{Sim, Truth};
use hire_core::{Action, Authority, HybridCommand, Pose};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

const GRIP: f64 = 0.125;

/// Spiral search on the socket face: radial growth per turn (m). The plug drops into the
/// chamfer when its centre is within 3 mm of the axis along both socket axes, so a 3 mm pitch
/// leaves no gap between turns.
pub const SEARCH_PITCH: f64 = 0.003;
/// Largest spiral radius (m): inside the insertion manifold's 4 mm lateral bound (δ⊥), so a
/// policy can command every point of it. Entries up to ~5 mm off the axis are found.
pub const SEARCH_MAX_R: f64 = 0.0035;
/// Lateral speed along the spiral (m/s).
pub const SEARCH_SPEED: f64 = 0.008;
/// Depth below the socket top (m) at which the plug counts as dropped into the chamfer (on the
/// flat face it stays within ~0.1 mm of the top).
pub const DROP_DEPTH: f64 = 0.0003;
/// Time on the face before the spiral starts (s): the contact settles.
const SEARCH_SETTLE_S: f64 = 0.1;
/// Lateral drift of a search demonstration's first descent (m): beyond the chamfer's capture
/// (3 mm), within the spiral's reach.
const SEARCH_DRIFT: [f64; 2] = [0.0028, 0.0048];
/// Lateral drift of the perturbation's first descent (m): beyond the spiral's reach, so the
/// attempt fails and is retried. The spiral's nearest point is then 6.5 mm off the axis, where
/// the plug's bottom still rests 3.5 mm wide on the face (nearer, it tilts into the chamfer).
const MISSED_DRIFT: f64 = 0.010;
/// Time over which a drift ramps in from the start of the descent (s): the descent reaches the
/// socket top after ~1.3 s.
const DRIFT_RAMP_S: f64 = 1.0;
/// Axial force on the environment while searching on the face (N; the insertion pushes 5.5 N):
/// light enough that the plug slides instead of sticking or tilting.
const SEARCH_PRESS: f64 = -3.0;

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
    yaw_est: f64,
    target_xy: [f64; 2],
    /// Spiral search: the plug is on the face and has not dropped into the chamfer yet.
    searching: bool,
    /// Contact point (world x, y) and the entry tool x axis (world x, y) the spiral is laid in.
    entry_xy: [f64; 2],
    entry_x_axis: [f64; 2],
    /// Spiral angle (rad): radius = pitch · θ / 2π.
    spiral_theta: f64,
    /// When the plug dropped into the chamfer (s).
    t_drop: f64,
    search_offset: bool,
    /// The first descent's executed lateral drift (world x, y, m) and when it starts to ramp in
    /// (s); not in the labels ([`Script::execute`]).
    drift: Option<([f64; 2], f64)>,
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

fn truth(sim: &Sim) -> ConnectorTruth {
    match sim.truth() {
        Truth::Connector(t) => t,
        _ => unreachable!("connector expert on a connector sim"),
    }
}

impl ConnectorExpert {
    /// A new expert for `sim`.
    pub fn new(sim: &Sim, cfg: &ExpertConfig, rng: &mut ChaCha8Rng) -> Self {
        Self::new_at(sim, cfg, rng, sim.time().as_secs_f64())
    }

    /// A new expert for `sim` whose plan starts at time `t0` (s; ≥ now), holding the current
    /// pose until then: the order decision ([`super::order`]) hands over to it after its dwell.
    pub fn new_at(sim: &Sim, cfg: &ExpertConfig, rng: &mut ChaCha8Rng, t0: f64) -> Self {
        let t = truth(sim);
        let u: f64 = rng.random();
        let pert = cfg
            .fault
            .or_else(|| (u < cfg.recovery_prob).then_some(Fault::ConnectorMissedAcquisition));
        // Drawn after the perturbation so that the perturbation draw stays what it was.
        let search_offset = pert.is_none() && rng.random::<f64>() < cfg.search_offset_prob;
        let mut e = ConnectorExpert {
            ph: Ph::Approach,
            path: Path::start(t0, sim.tcp_pose(), GRIP),
            now: t0,
            t_ph: t0,
            yaw_est: t.socket_yaw,
            target_xy: t.socket_xy,
            searching: false,
            entry_xy: t.socket_xy,
            entry_x_axis: [1.0, 0.0],
            spiral_theta: 0.0,
            t_drop: t0,
            search_offset,
            drift: None,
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
        e.start_approach(t0, sim.tcp_pose());
        e
    }

    /// A new approach from `from` at `t0` (s): the hover above the socket, then the descent,
    /// which drifts sideways by the attempt's [`Self::drift_for_attempt`].
    fn start_approach(&mut self, t0: f64, from: Pose) {
        self.new_yaw_estimate();
        let (path, descent) = self.approach_path(t0, from);
        self.path = path;
        self.drift = Some((self.drift_for_attempt(), descent));
    }

    /// The lateral drift (world x, y, m) of this attempt's descent: the estimate's noise
    /// (±1.2 mm per axis, within the chamfer's capture), on the first attempt beyond the
    /// spiral's reach for the missed acquisition, or beyond the chamfer's capture for a
    /// search demonstration. A disturbance the expert executes but does not label
    /// (DART-style): the reasoner's labels stay on the socket (so the aliased hover states are
    /// the same before and after a cycle, and from a drifted state the labels lead back),
    /// while the executor's labels show the search from wherever the plug lands.
    fn drift_for_attempt(&mut self) -> [f64; 2] {
        let n = self.noise;
        let noise = [
            n * self.rng.random_range(-0.0012..0.0012),
            n * self.rng.random_range(-0.0012..0.0012),
        ];
        let r = match (self.attempts, self.pert) {
            (0, Some(Fault::ConnectorMissedAcquisition)) => MISSED_DRIFT,
            (0, _) if self.search_offset => self.rng.random_range(SEARCH_DRIFT[0]..SEARCH_DRIFT[1]),
            _ => return noise,
        };
        let a: f64 = self.rng.random_range(0.0..std::f64::consts::TAU);
        [r * a.cos(), r * a.sin()]
    }

    /// A fresh estimate of the socket's yaw for this attempt (the position error is the
    /// descent's drift, [`Self::drift_for_attempt`]).
    fn new_yaw_estimate(&mut self) {
        let n = self.noise;
        self.yaw_est = self.truth.socket_yaw + n * self.rng.random_range(-0.008..0.008);
    }

    /// The path to the hover above the socket and down into contact, and when its descent
    /// starts (s).
    fn approach_path(&self, t0: f64, from: Pose) -> (Path, f64) {
        let hover = tool_down(
            self.truth.socket_xy[0],
            self.truth.socket_xy[1],
            SOCKET_TOP + HOVER_ABOVE,
            self.yaw_est,
        );
        let mut above = from;
        above.translation.vector.z = from.translation.vector.z.max(SOCKET_TOP + HOVER_ABOVE);
        let mut low = hover;
        // Free-space descent ends inside the detent zone: the click's resistance (or the
        // chamfer) gives the contact onset, and the executor pushes through.
        low.translation.vector.z = SOCKET_TOP - 0.0165;
        let to_hover = Path::start(t0, from, GRIP)
            .then_at(above, GRIP, 0.08, 0.05)
            .then_at(hover, GRIP, 0.08, 0.3)
            .wait(0.4);
        let descent = to_hover.end_time();
        (to_hover.then_at(low, GRIP, 0.015, 0.2).wait(10.0), descent)
    }

    fn set(&mut self, ph: Ph) {
        self.ph = ph;
        self.t_ph = self.now;
    }

    fn pose_xy(&self, xy: [f64; 2], z: f64) -> Pose {
        tool_down(xy[0], xy[1], z, self.yaw_est)
    }

    /// The spiral's point at angle `theta` (world x, y): radius pitch · θ / 2π about the
    /// contact point, angle measured from the entry tool x axis.
    fn spiral_point(&self, theta: f64) -> [f64; 2] {
        let r = SEARCH_PITCH * theta / std::f64::consts::TAU;
        let [ax, ay] = self.entry_x_axis;
        let (c, s) = (theta.cos(), theta.sin());
        // Rotate the tool x axis by θ about the world z axis (the tool points down).
        let d = [ax * c - ay * s, ax * s + ay * c];
        [self.entry_xy[0] + r * d[0], self.entry_xy[1] + r * d[1]]
    }
}

impl Script for ConnectorExpert {
    fn tick(&mut self, sim: &Sim, auth: Authority) -> Tick {
        let dt = sim.dt();
        self.now = sim.time().as_secs_f64();
        self.truth = truth(sim);
        let t = self.truth.clone();
        let mut out = Tick::default();
        match self.ph {
            Ph::Approach => {
                if auth == Authority::Executor {
                    let pose = sim.tcp_pose();
                    let p = pose.translation.vector;
                    let x = pose.rotation * nalgebra::Vector3::x();
                    let n = x.xy().norm().max(1e-9);
                    self.target_xy = [p.x, p.y];
                    self.entry_xy = [p.x, p.y];
                    self.entry_x_axis = [x.x / n, x.y / n];
                    self.spiral_theta = std::f64::consts::TAU * 0.0005 / SEARCH_PITCH; // start at r = 0.5 mm
                    self.searching = true;
                    self.drift = None;
                    self.best_depth = self.truth.depth;
                    self.t_progress = self.now;
                    self.t_drop = self.now;
                    self.set(Ph::Insert);
                }
            }
            Ph::Insert => {
                if self.searching && t.depth > DROP_DEPTH {
                    // In the chamfer: from here the chamfer and the walls guide the plug.
                    self.searching = false;
                    self.t_drop = self.now;
                    self.t_progress = self.now;
                }
                let mut exhausted = false;
                if self.searching {
                    if self.now - self.t_ph > SEARCH_SETTLE_S {
                        let r = SEARCH_PITCH * self.spiral_theta / std::f64::consts::TAU;
                        self.spiral_theta += SEARCH_SPEED * dt / r.max(0.001);
                        self.target_xy = self.spiral_point(self.spiral_theta);
                        exhausted = r >= SEARCH_MAX_R;
                    }
                } else {
                    // Laterally compliant: the command follows where the chamfer puts the plug.
                    let p = sim.tcp_pose().translation.vector;
                    self.target_xy = [p.x, p.y];
                }
                // Stall (e.g. the plug edge caught on the wall's top edge): unload briefly and
                // push laterally toward the axis ("wiggle"), then resume.
                if t.depth > self.best_depth + 0.0003 {
                    self.best_depth = t.depth;
                    self.t_progress = self.now;
                } else if !self.searching && t.depth > 0.0005 && self.now - self.t_progress > 0.4 {
                    self.wiggle_until = self.now + 0.25;
                    self.t_progress = self.now + 0.25;
                }
                if exhausted {
                    // The spiral found no opening: back off and approach anew.
                    self.attempts += 1;
                    self.set(Ph::Backoff);
                } else if t.depth >= SEATED_DEPTH && t.clicked {
                    self.set(Ph::Seat);
                } else if !self.searching
                    && ((self.now - self.t_drop > 0.8 && t.depth < 0.002)
                        || (self.now - self.t_drop > 2.5 && t.depth < SEATED_DEPTH - 0.004))
                {
                    // No entry, or jammed at the chamfer's lower edge: back off and retry.
                    self.attempts += 1;
                    self.set(Ph::Backoff);
                } else if auth == Authority::Reasoner && self.now - self.t_ph > 0.3 && t.depth < 0.0
                {
                    self.attempts += 1;
                    self.start_approach(self.now, sim.tcp_pose());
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
                        let hover = tool_down(
                            t.socket_xy[0],
                            t.socket_xy[1],
                            SOCKET_TOP + HOVER_ABOVE,
                            t.socket_yaw,
                        );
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
                    self.start_approach(self.now, sim.tcp_pose());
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
                tcp_target: self.pose_xy(self.target_xy, SOCKET_TOP + HOVER_ABOVE),
                gripper: GRIP,
            },
            _ => self.path.sample(t),
        }
    }

    fn execute(&self, mut action: Action, t: f64) -> Action {
        if let (Ph::Approach, Some((d, t0))) = (self.ph, self.drift) {
            let s = ((t - t0) / DRIFT_RAMP_S).clamp(0.0, 1.0);
            let p = &mut action.tcp_target.translation.vector;
            p.x += s * d[0];
            p.y += s * d[1];
        }
        action
    }

    fn contact(&mut self, sim: &Sim) -> HybridCommand {
        match self.ph {
            Ph::Insert | Ph::Seat => {
                // Axial push of 5.5 N. Searching on the face: the lateral axes follow the
                // spiral; in the chamfer and below: force-controlled to zero (compliant: the
                // chamfer guides).
                let mut c = press_z(
                    self.pose_xy(self.target_xy, SOCKET_TOP - SEATED_DEPTH),
                    if self.searching { SEARCH_PRESS } else { -5.5 },
                    GRIP,
                );
                if !self.searching {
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
            Ph::Backoff => {
                HybridCommand::motion(self.pose_xy(self.target_xy, SOCKET_TOP + 0.012), GRIP)
            }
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
