//! The order-only aliased decision (docs/tasks.md#order-decisions), opt-in through
//! [`ExpertConfig::order_decision`].
//!
//! Every other decision hire-sim marks is decided by *whether* a contact happened; a history
//! shuffled in time keeps that contact. Here both classes are preceded by the same two
//! contacts — a **light tap** ([`LIGHT_TAP_N`]) and a **firm press** ([`FIRM_PRESS_N`]), both
//! straight down (world −z) on a flat surface beside the task's first hover — and only their
//! order differs:
//!
//! - firm press, then light tap → class 0 `proceed` (go on with the task from the hover);
//! - light tap, then firm press → class 1 `tap-light-again` (the light tap must come last:
//!   move to the light-tap spot, tap it again, come back, then go on).
//!
//! # How an episode runs ([`OrderProbe`])
//! 1. From home at the hover height `D.z` over the first spot; down at 0.1 m/s to 5 mm above the
//!    surface, then at 20 mm/s until the arbiter hands the executor authority (contact).
//! 2. The executor presses the surface with the tap's force along world −z for
//!    [`PRESS_S`], unloads over [`UNLOAD_S`] and asks for the reasoner back; the reasoner lifts
//!    to `D.z`.
//! 3. The same at the second spot; then to the decision hover `D`, where the tool waits
//!    [`DWELL_S`]: the settled states there (within 4 mm of `D`,
//!    [`crate::tasks::settled`]) are the marked decision states.
//! 4. Class 0: the task's own expert takes over from `D` (built then, with the same random
//!    draws as in a plain episode). Class 1: the light tap again, up to the hover height, then
//!    the same. Between the two spots the tool moves 2 cm above the surface.
//!
//! [`super::run_episode`] gives such an episode the task's horizon plus [`EXTRA_HORIZON_S`].
//!
//! The two spots lie symmetrically about `D` (same distance, same surface height), the legs
//! take the same time in either order, the way into `D` passes the same via point in both, and the taps leave the scene as it was, so the two
//! classes are the same at `D` in the images and the robot state; a shuffled wrench window
//! holds one light and one firm contact in both. The label is read from the forces measured
//! during the taps (the last contact's peak force), not from the plan.
//!
//! Spots (world frame, m): **latch** both on the plate, outward from the pivot past the arm
//! tips (polar radius ≥ arm length + 18 mm), ±12 mm along the tangent, `D` the start hover;
//! **transparent** both on the table ±60 mm along world y from the object, `D` 6 cm above
//! the object top (where the task's expert starts its descent); **connector** both on the
//! socket block's top face ±18 mm along the socket's x axis (between the chamfer, 8 mm, and
//! the block edge, 30 mm), `D` the pre-insertion hover.

use super::{press_z, task_script, ExpertConfig, Fault, OrderDecision, Path, Script, Tick};
use crate::tasks::{self, tool_down};
use crate::{Sim, TaskKind, Truth};
use hire_core::dataset::{DecisionPoint, Episode};
use hire_core::{Action, Authority, HybridCommand, Instant, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

/// Force of the light tap on the surface (N).
pub const LIGHT_TAP_N: f64 = 2.5;
/// Force of the firm press on the surface (N).
pub const FIRM_PRESS_N: f64 = 6.0;
/// A contact whose peak force is above this counts as a firm press (N): midway.
pub const FIRM_THRESHOLD_N: f64 = 0.5 * (LIGHT_TAP_N + FIRM_PRESS_N);
/// How long the executor holds each tap's force (s).
pub const PRESS_S: f64 = 0.5;
/// Unloading ramp after each tap (s).
pub const UNLOAD_S: f64 = 0.25;
/// Wait at the decision hover after the second contact (s).
pub const DWELL_S: f64 = 1.0;
/// Time added to the task's horizon in an episode with the order decision, unless the sim
/// config sets the horizon (s): the taps, the dwell and the repeated tap take up to ~15 s.
pub const EXTRA_HORIZON_S: f64 = 15.0;
/// Classes of the order decision.
pub const CLASSES: [&str; 2] = ["proceed", "tap-light-again"];
/// Height of the move between the two spots above the surface (m).
const TRANSIT_ABOVE: f64 = 0.02;
/// Which way a tap is approached.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Leg {
    /// From home, over the spot at the hover height.
    FromHome,
    /// From the decision hover, over the spot at the hover height.
    FromHover,
    /// From the other spot, [`TRANSIT_ABOVE`] over the surface.
    BetweenSpots,
}
/// Duration of every horizontal leg between the hover and a spot, and between the spots (s):
/// fixed, so the two orders take the same time.
const LEG_S: f64 = 0.8;

/// The decision name of `task`'s order decision.
pub fn decision_name(task: TaskKind) -> String {
    format!("{}.order-light-vs-firm-last", task.name())
}

/// The kind of a recorded contact ([`contact_events`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ContactKind {
    /// Peak force at or below [`FIRM_THRESHOLD_N`].
    Light,
    /// Peak force above [`FIRM_THRESHOLD_N`].
    Firm,
}

/// One contact event of an episode: a recorded contact interval (executor authority,
/// [`Episode::intervals`]) classified by the peak of the sensed force magnitude over it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactEvent {
    /// Light or firm.
    pub kind: ContactKind,
    /// Interval start and end.
    pub start: Instant,
    /// Interval end.
    pub end: Instant,
    /// Peak ‖F‖ of the 100 Hz wrench samples inside the interval (N).
    pub peak_n: f64,
}

/// The episode's contact events in time order.
pub fn contact_events(ep: &Episode) -> Vec<ContactEvent> {
    ep.intervals
        .iter()
        .map(|iv| {
            let peak_n = ep
                .wrench
                .iter()
                .filter(|s| s.t >= iv.start && s.t <= iv.end)
                .map(|s| s.wrench.force().norm())
                .fold(0.0, f64::max);
            ContactEvent {
                kind: if peak_n > FIRM_THRESHOLD_N {
                    ContactKind::Firm
                } else {
                    ContactKind::Light
                },
                start: iv.start,
                end: iv.end,
                peak_n,
            }
        })
        .collect()
}

/// Where the two taps go and where the decision is taken.
#[derive(Debug, Clone)]
struct Spots {
    /// The decision hover `D`.
    hover: Pose,
    /// Light-tap and firm-press spots (the TCP pose on the surface; x, y, surface z).
    light: Pose,
    firm: Pose,
    /// The via point at the hover height that both orders pass on the way to `D`, as far from
    /// either spot: the last leg into `D` is the same in both, so is the way the tool settles
    /// (a linear probe read the arrival direction from the residual twist otherwise).
    via: Pose,
    gripper: f64,
}

fn spots(sim: &Sim) -> Spots {
    let gripper = sim.gripper_opening();
    // Horizontal offsets (world, m) of the light and the firm spot and of the via point from
    // the hover: the spots mirror each other about the line through the hover and the via.
    let (hover, d_light, d_firm, d_via, yaw) = match sim.truth() {
        Truth::Latch(t) => {
            let hover = crate::tasks::latch::hover_pose(&t);
            // Outward along the radius through the start position, past the arm tips, ±12 mm
            // along the tangent.
            let (c, s) = (t.start_phi.cos(), t.start_phi.sin());
            let out = (t.arm_length + 0.018 - t.polar_radius()).max(0.02);
            let at = |k: f64| [out * c - k * 0.012 * s, out * s + k * 0.012 * c];
            (hover, at(1.0), at(-1.0), at(0.0), tasks::yaw_of(&hover))
        }
        Truth::Transparent(t) => {
            // Beside the object along +y (the coaster lies along +x), ±15 mm along x.
            let o = t.object.translation.vector;
            let hover = tool_down(o.x, o.y, t.height + 0.06, 0.0);
            (hover, [0.015, 0.06], [-0.015, 0.06], [0.0, 0.06], 0.0)
        }
        Truth::Connector(t) => {
            // On the block's top face, ±18 mm along the socket's x axis; the via 18 mm along its
            // y axis (over the block, at the hover height).
            let z = crate::tasks::connector::SOCKET_TOP + crate::tasks::connector::HOVER_ABOVE;
            let (c, s) = (t.socket_yaw.cos(), t.socket_yaw.sin());
            let hover = tool_down(t.socket_xy[0], t.socket_xy[1], z, t.socket_yaw);
            (
                hover,
                [0.018 * c, 0.018 * s],
                [-0.018 * c, -0.018 * s],
                [-0.018 * s, 0.018 * c],
                t.socket_yaw,
            )
        }
    };
    let h = hover.translation.vector;
    let at = |d: [f64; 2]| {
        let (x, y) = (h.x + d[0], h.y + d[1]);
        let z = sim.surface_height(x, y).unwrap_or(0.0);
        tool_down(x, y, z, yaw)
    };
    let mut via = at(d_via);
    via.translation.vector.z = h.z;
    Spots {
        hover,
        light: at(d_light),
        firm: at(d_firm),
        via,
        gripper,
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Ph {
    /// Reasoner: to the next spot and down into contact.
    Descend,
    /// Executor: hold the tap's force.
    Press,
    /// Executor: ramp the force down, then ask for the reasoner.
    Unload,
    /// Waiting for the reasoner, then lifting to the next leg.
    Lift,
    /// At the decision hover.
    Dwell,
    /// Up to the hover height after the repeated light tap.
    Back,
    /// The task's own expert acts.
    Task,
}

/// The order-decision prelude in front of a task's own expert ([`OrderDecision`]).
pub struct OrderProbe {
    task: TaskKind,
    cfg: ExpertConfig,
    spots: Spots,
    /// Taps still to do before the decision (true = firm).
    todo: Vec<bool>,
    /// Peak contact force of each finished tap (N), in order.
    peaks: Vec<f64>,
    /// The tap in progress (true = firm).
    current: bool,
    ph: Ph,
    path: Path,
    now: f64,
    t_ph: f64,
    press_pose: Pose,
    peak: f64,
    /// Whether the decision dwell is still to come or running (the only one marked).
    first_dwell: bool,
    /// End of the decision dwell (s).
    dwell_end: f64,
    /// Class 0: the task's expert, built on arrival at the hover and planned from the end of
    /// the dwell on (so the recorded chunks in the dwell show what follows it).
    pending: Option<Box<dyn Script>>,
    inner: Option<Box<dyn Script>>,
}

impl OrderProbe {
    /// The prelude for `sim`'s task; the order from `cfg.order_decision` (drawn from the sim
    /// seed for [`OrderDecision::Random`], on a stream of its own so the task's expert keeps
    /// its draws).
    pub fn new(sim: &Sim, cfg: &ExpertConfig) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(sim.seed() ^ 0x0DE2_D3C1_5104);
        let firm_last = match cfg.order_decision {
            OrderDecision::FirmLast => true,
            OrderDecision::LightLast | OrderDecision::Off => false,
            OrderDecision::Random => rng.random::<bool>(),
        };
        let spots = spots(sim);
        let now = sim.time().as_secs_f64();
        let start = Path::start(now, sim.tcp_pose(), spots.gripper);
        let mut e = OrderProbe {
            task: sim.task(),
            cfg: ExpertConfig {
                order_decision: OrderDecision::Off,
                ..cfg.clone()
            },
            todo: vec![!firm_last, firm_last],
            peaks: vec![],
            current: false,
            ph: Ph::Descend,
            path: start.clone(),
            now,
            t_ph: now,
            press_pose: sim.tcp_pose(),
            peak: 0.0,
            first_dwell: true,
            dwell_end: f64::INFINITY,
            pending: None,
            inner: None,
            spots,
        };
        let firm = e.todo.remove(0);
        e.current = firm;
        e.path = e.tap_path(start, firm, Leg::FromHome);
        e
    }

    fn set(&mut self, ph: Ph) {
        self.ph = ph;
        self.t_ph = self.now;
    }

    fn spot(&self, firm: bool) -> Pose {
        if firm {
            self.spots.firm
        } else {
            self.spots.light
        }
    }

    fn at_hover_height(&self, p: &Pose) -> Pose {
        let mut q = *p;
        q.translation.vector.z = self.spots.hover.translation.vector.z;
        q
    }

    /// `path` extended over the spot of a tap (`firm` or light) and down into contact.
    fn tap_path(&self, path: Path, firm: bool, leg: Leg) -> Path {
        let g = self.spots.gripper;
        let spot = self.spot(firm);
        let above = match leg {
            Leg::BetweenSpots => {
                let mut p = spot;
                p.translation.vector.z += TRANSIT_ABOVE;
                p
            }
            _ => self.at_hover_height(&spot),
        };
        let mut near = spot;
        near.translation.vector.z += 0.005;
        let mut low = spot;
        low.translation.vector.z -= 0.006;
        let path = match leg {
            Leg::FromHome => path.then_at(above, g, 0.1, 0.3),
            _ => path.then(above, g, LEG_S),
        };
        path.wait(0.2)
            .then_at(near, g, 0.1, 0.1)
            .then_at(low, g, 0.02, 0.2)
            .wait(10.0)
    }

    /// The label the measured contacts give: 1 if the last one was firm.
    fn label(&self) -> Option<usize> {
        self.peaks
            .last()
            .map(|p| usize::from(*p > FIRM_THRESHOLD_N))
    }
}

impl Script for OrderProbe {
    fn tick(&mut self, sim: &Sim, auth: Authority) -> Tick {
        self.now = sim.time().as_secs_f64();
        if let Some(inner) = self.inner.as_mut() {
            return inner.tick(sim, auth);
        }
        let mut out = Tick::default();
        let here = sim.tcp_pose();
        let g = self.spots.gripper;
        match self.ph {
            Ph::Descend => {
                if auth == Authority::Executor {
                    self.press_pose = here;
                    self.peak = 0.0;
                    self.set(Ph::Press);
                }
            }
            Ph::Press | Ph::Unload => {
                self.peak = self.peak.max(sim.true_wrench_world().force().z);
                if self.ph == Ph::Press && self.now - self.t_ph > PRESS_S {
                    self.set(Ph::Unload);
                } else if self.ph == Ph::Unload && self.now - self.t_ph > UNLOAD_S {
                    self.peaks.push(self.peak);
                    self.set(Ph::Lift);
                    out.request_release = true;
                }
            }
            Ph::Lift => {
                if auth == Authority::Reasoner {
                    if !self.todo.is_empty() {
                        // Up a little and over to the other spot.
                        let mut up = here;
                        up.translation.vector.z =
                            self.press_pose.translation.vector.z + TRANSIT_ABOVE;
                        let lift = Path::start(self.now, here, g).then_at(up, g, 0.1, 0.2);
                        let firm = self.todo.remove(0);
                        self.current = firm;
                        self.path = self.tap_path(lift, firm, Leg::BetweenSpots);
                        self.set(Ph::Descend);
                    } else if self.first_dwell {
                        // To the decision hover and wait; what follows is planned now.
                        let up = self.at_hover_height(&here);
                        let dwell = Path::start(self.now, here, g)
                            .then_at(up, g, 0.1, 0.2)
                            .then(self.spots.via, g, 0.5 * LEG_S)
                            .then(self.spots.hover, g, LEG_S)
                            .wait(DWELL_S);
                        self.dwell_end = dwell.end_time();
                        self.path = if self.label() == Some(1) {
                            self.tap_path(dwell, false, Leg::FromHover)
                        } else {
                            dwell
                        };
                        self.set(Ph::Dwell);
                    } else {
                        // After the repeated light tap: up to the hover height, and the
                        // task's expert takes over from there.
                        let up = self.at_hover_height(&here);
                        self.path = Path::start(self.now, here, g).then_at(up, g, 0.1, 0.2);
                        self.set(Ph::Back);
                    }
                } else if self.now - self.t_ph > 0.6 {
                    out.request_release = true;
                }
            }
            Ph::Dwell => {
                let proceed = self.label() != Some(1);
                if proceed && self.pending.is_none() && self.now >= self.dwell_end - DWELL_S {
                    // At the hover: the task's expert plans from here, from the dwell's end.
                    self.pending = Some(task_script(sim, &self.cfg, self.dwell_end));
                }
                if self.now >= self.dwell_end {
                    self.first_dwell = false;
                    match self.pending.take() {
                        Some(inner) => {
                            self.inner = Some(inner);
                            self.set(Ph::Task);
                        }
                        None => {
                            // The repeated light tap (already planned).
                            self.current = false;
                            self.set(Ph::Descend);
                        }
                    }
                }
            }
            Ph::Back => {
                if self.path.done(self.now) {
                    self.inner = Some(task_script(sim, &self.cfg, self.now));
                    self.set(Ph::Task);
                }
            }
            Ph::Task => {}
        }
        out
    }

    fn plan(&self, t: f64) -> Action {
        match &self.inner {
            Some(inner) => inner.plan(t),
            None => match (self.ph, &self.pending) {
                (Ph::Dwell, Some(next)) if t > self.dwell_end => next.plan(t),
                (Ph::Press | Ph::Unload | Ph::Lift, _) => {
                    let mut p = self.press_pose;
                    p.translation.vector.z += 0.01;
                    Action {
                        tcp_target: p,
                        gripper: self.spots.gripper,
                    }
                }
                _ => self.path.sample(t),
            },
        }
    }

    fn contact(&mut self, sim: &Sim) -> HybridCommand {
        if let Some(inner) = self.inner.as_mut() {
            return inner.contact(sim);
        }
        let g = self.spots.gripper;
        let f = if self.current {
            FIRM_PRESS_N
        } else {
            LIGHT_TAP_N
        };
        match self.ph {
            Ph::Press => {
                // Ramp up over the first 0.15 s.
                let s = ((self.now - self.t_ph) / 0.15).clamp(0.0, 1.0);
                press_z(self.press_pose, -(LIGHT_TAP_N + (f - LIGHT_TAP_N) * s), g)
            }
            Ph::Unload => {
                let s = ((self.now - self.t_ph) / UNLOAD_S).clamp(0.0, 1.0);
                press_z(self.press_pose, -f * (1.0 - s), g)
            }
            _ => {
                let mut p = self.press_pose;
                p.translation.vector.z += 0.01;
                HybridCommand::motion(p, g)
            }
        }
    }

    fn finished(&self) -> bool {
        self.inner.as_ref().is_some_and(|i| i.finished())
    }

    fn manifold_params(&self, sim: &Sim) -> BTreeMap<String, f64> {
        match &self.inner {
            Some(inner) => inner.manifold_params(sim),
            None => {
                let p = self.press_pose.translation.vector;
                BTreeMap::from([
                    ("order_tap".into(), 1.0),
                    ("order_tap_firm".into(), f64::from(u8::from(self.current))),
                    ("surface_z".into(), p.z),
                ])
            }
        }
    }

    fn perturbation(&self) -> Option<Fault> {
        self.inner.as_ref().and_then(|i| i.perturbation())
    }

    fn decision_point(&self, sim: &Sim) -> Option<DecisionPoint> {
        if let Some(inner) = &self.inner {
            return inner.decision_point(sim);
        }
        if self.ph != Ph::Dwell || !self.first_dwell {
            return None;
        }
        let label = self.label()?;
        let ctx = sim.scene_ctx();
        let hover = self.spots.hover.translation.vector;
        if (ctx.tcp.translation.vector - hover).norm() > 0.004 || !tasks::settled(&ctx) {
            return None;
        }
        // Prototypes: mean TCP displacement over a 1 s chunk from the end of the dwell: the
        // task's expert starts with its own slow descent (a wait first on the latch and the
        // connector); the repeated light tap starts with the leg toward the light spot.
        let down = match self.task {
            TaskKind::Transparent => -0.01,
            _ => -0.004,
        };
        let to_light = self.spots.light.translation.vector - hover;
        let side = ::nalgebra::Vector2::new(to_light.x, to_light.y).normalize() * 0.015;
        let g = self.spots.gripper;
        Some(DecisionPoint {
            name: decision_name(self.task),
            label,
            classes: CLASSES.iter().map(|c| c.to_string()).collect(),
            prototypes: vec![[0.0, 0.0, down, g], [side.x, side.y, 0.0, g]],
            scale: [0.01, 0.01, 0.01, 1.0],
        })
    }
}
