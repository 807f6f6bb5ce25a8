//! Scripted experts that solve each task through the interface a policy uses.
//!
//! # How an expert episode runs ([`run_episode`])
//! 1. Every 1 ms: if the sensor produced a 100 Hz sample, it goes to the wrench stream and to
//!    the caller's [`AuthorityArbiter`].
//! 2. Authority = reasoner: every 200 ms the expert emits an [`ActionChunk`] of `H` = 10
//!    waypoints at 10 Hz sampled from its free-space plan; the chunk is interpolated at 1 kHz.
//! 3. Authority = executor: every 20 ms the expert emits a [`HybridCommand`] (pose target +
//!    wrench target on force axes in a task frame), held until the next tick.
//! 4. The caller's [`HybridController`] turns the current hybrid command into a
//!    [`hire_core::BackendCommand`], clamped by [`Limits::clamp`], which [`Sim::step`] executes.
//!
//! Experts may read privileged state ([`Sim::truth`]); they inject noise (approach offsets,
//! speeds, radial errors) and, with probability `recovery_prob`, a perturbation they then
//! recover from, so demonstrations contain off-nominal states and the aliased decision points.

pub mod connector;
pub mod latch;
pub mod order;
mod record;
mod shadow;
pub mod transparent;

pub use record::{Labels, Recorder};
pub use shadow::Shadow;

use crate::tasks::TaskTruth;
use crate::{Result, Sim, SimConfig, TaskKind};
use hire_core::dataset::Episode;
use hire_core::{
    interpolate_pose, Action, ActionChunk, Authority, AuthorityArbiter, HybridCommand,
    HybridController, Instant, Limits, Pose,
};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// An injected off-nominal behaviour (for signature tests and recovery demonstrations).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fault {
    /// Latch: drift radially inward during the turn until the hub blocks (then recover).
    LatchInwardDrift,
    /// Latch: drift radially outward during the turn until the arm is lost (then recover).
    LatchOutwardDrift,
    /// Connector: aim the first insertion off the opening (failed acquisition, then retry).
    ConnectorMissedAcquisition,
    /// Transparent: lift off early from the first probe (then re-probe).
    TransparentShallowProbe,
}

/// Revision of the scripted experts' behaviour, recorded in every dataset manifest: bump it
/// whenever a change to an expert (or to what the sim records) changes the episodes it records
/// for the same settings, so
/// that caches recorded before are recognised as stale (hire-bench refuses them).
/// 1: the latch expert waits 1 s (was 0.4 s) at the start hover on the way back.
/// 2: hire-ime's `selection-hybrid` controller, which executes the experts' contact commands,
///    keeps its motion setpoint on the measured pose along force axes (bumpless switch): the
///    connector expert's backoff after a missed acquisition no longer overloads.
/// 3: (commit 87fc5aa) the connector expert searched on a spiral on the socket face instead of
///    sliding toward the true hole axis, with an executed but unlabelled descent drift; over
///    three `standard` training seeds HIRE completed 22 of 60 cycles on its demos against 32 of
///    60 on revision 2's (results/standard-sweep/README.md, session 12).
/// 4: revision 2's connector expert again (the same episodes as revision 2 for the same
///    settings; the number moves on so that revision 3's caches are refused).
/// 5: the renderer intersects cylinders exactly (the latch hub and the transparent objects
///    render differently at their rims and caps), and the connector expert's return passes the
///    hover it came down from (above its estimate of the socket), not the one above the exact
///    hole axis. (Tried and not kept, results/standard-sweep/README.md, session 15: a
///    descent that corrects the aim onto the true axis, and a ±2 mm aim.)
pub const EXPERT_REVISION: u32 = 5;

/// Expert behaviour settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    /// Scale of the injected noise (0 = nominal script).
    pub noise: f64,
    /// Probability of a random perturbation + recovery in an episode.
    pub recovery_prob: f64,
    /// A forced perturbation (overrides the random one).
    pub fault: Option<Fault>,
    /// Latch: probability that the first approach stops at a hover beside the right one
    /// (4–14 mm of arc before or after it, ±3 mm radially), waits there and then corrects to
    /// the right hover before descending. Demonstrations then show the correction a policy
    /// needs when its own hover is off: a trained reasoner that reads the handle's angle only
    /// roughly lands on the arm instead of beside it otherwise (DART-style noise injection,
    /// labelled with the expert's corrective motion). 0 (the default) = straight to the
    /// hover; files written before the option existed read as 0. At 0.5, one training seed
    /// at width 64 did not clearly help (`results/standard-sweep/`: the landing errors lost
    /// their dependence on the handle angle but grew, and 5 of 20 rollouts wandered off), so
    /// it stays an option until measured over three seeds.
    #[serde(default)]
    pub approach_offset_prob: f64,
    /// The order-only aliased decision ([`order`], docs/tasks.md#order-decisions): before the
    /// task, the expert taps two spots beside the task's first hover, a light tap and a firm
    /// press, in an order drawn per episode (or forced), settles at the hover and marks a
    /// decision that only the order of the two contacts decides. `off` (the default, and what
    /// files written before the option read as) records exactly the episodes of before; it
    /// is not written out while off, so manifests stay as they were.
    #[serde(default, skip_serializing_if = "OrderDecision::is_off")]
    pub order_decision: OrderDecision,
}

/// Whether and how an episode starts with the order-only decision ([`order`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OrderDecision {
    /// No order decision: the task's script as before.
    #[default]
    Off,
    /// The order drawn per episode from the seed (each order with probability ½).
    Random,
    /// The firm press first, the light tap last: class 0 (proceed with the task).
    LightLast,
    /// The light tap first, the firm press last: class 1 (tap lightly again first).
    FirmLast,
}

impl OrderDecision {
    /// Whether the option is off.
    pub fn is_off(&self) -> bool {
        *self == OrderDecision::Off
    }
}

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig {
            noise: 1.0,
            recovery_prob: 0.2,
            fault: None,
            approach_offset_prob: 0.0,
            order_decision: OrderDecision::Off,
        }
    }
}

/// What to record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// Render and store images in reasoner samples.
    pub images: bool,
    /// Store the wrist view in every n-th executor sample (0 = never).
    pub executor_image_stride: usize,
    /// Chunk length `H` and spacing (s).
    pub chunk_len: usize,
    /// Spacing of chunk actions (s).
    pub chunk_dt: f64,
}

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig {
            images: true,
            executor_image_stride: 5,
            chunk_len: 10,
            chunk_dt: 0.1,
        }
    }
}

/// A piecewise-linear timed path of TCP targets (free-space plans and contact references).
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    pts: Vec<(f64, Pose, f64)>,
}

impl Path {
    /// Start at `pose` / `gripper` at time `t0` (s).
    pub fn start(t0: f64, pose: Pose, gripper: f64) -> Self {
        Path {
            pts: vec![(t0, pose, gripper)],
        }
    }
    /// Move to `pose` / `gripper` over `dur` seconds.
    pub fn then(mut self, pose: Pose, gripper: f64, dur: f64) -> Self {
        let t = self.end_time() + dur.max(1e-3);
        self.pts.push((t, pose, gripper));
        self
    }
    /// Move to `pose` at speed `v` (m/s), at least `min_dur` s.
    pub fn then_at(self, pose: Pose, gripper: f64, v: f64, min_dur: f64) -> Self {
        let d = (pose.translation.vector - self.end_pose().translation.vector).norm();
        let ang = pose.rotation.angle_to(&self.end_pose().rotation);
        let dur = (d / v.max(1e-4)).max(ang / 0.8).max(min_dur);
        self.then(pose, gripper, dur)
    }
    /// Stay for `dur` seconds.
    pub fn wait(self, dur: f64) -> Self {
        let (p, g) = (self.end_pose(), self.end_gripper());
        self.then(p, g, dur)
    }
    /// Time of the last point (s).
    pub fn end_time(&self) -> f64 {
        self.pts.last().map(|p| p.0).unwrap_or(0.0)
    }
    /// The last pose.
    pub fn end_pose(&self) -> Pose {
        self.pts.last().map(|p| p.1).unwrap_or_else(Pose::identity)
    }
    /// The last gripper value.
    pub fn end_gripper(&self) -> f64 {
        self.pts.last().map(|p| p.2).unwrap_or(1.0)
    }
    /// Whether `t` (s) is past the end.
    pub fn done(&self, t: f64) -> bool {
        t >= self.end_time()
    }
    /// The target at time `t` (s), held at the ends.
    pub fn sample(&self, t: f64) -> Action {
        let first = &self.pts[0];
        if t <= first.0 {
            return Action {
                tcp_target: first.1,
                gripper: first.2,
            };
        }
        for w in self.pts.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            if t <= b.0 {
                let s = (t - a.0) / (b.0 - a.0).max(1e-9);
                return Action {
                    tcp_target: interpolate_pose(&a.1, &b.1, s),
                    gripper: a.2 + (b.2 - a.2) * s,
                };
            }
        }
        let l = self.pts.last().unwrap_or(first);
        Action {
            tcp_target: l.1,
            gripper: l.2,
        }
    }
}

/// What an expert wants after a tick.
#[derive(Debug, Clone, Default)]
pub struct Tick {
    /// Ask the arbiter to hand authority back (unloading complete).
    pub request_release: bool,
}

/// A task's scripted expert (state machine). `plan` serves chunking in free space, `contact`
/// the 50 Hz commands during contact.
pub trait Script: Send {
    /// Advance the state machine at 1 kHz (after reading the sim).
    fn tick(&mut self, sim: &Sim, auth: Authority) -> Tick;
    /// The free-space target the expert plans for time `t` (s).
    fn plan(&self, t: f64) -> Action;
    /// The contact command now.
    fn contact(&mut self, sim: &Sim) -> HybridCommand;
    /// Whether the script has nothing left to do.
    fn finished(&self) -> bool;
    /// Manifold parameters of the current contact interval (privileged).
    fn manifold_params(&self, sim: &Sim) -> BTreeMap<String, f64>;
    /// Which perturbation this episode got, if any.
    fn perturbation(&self) -> Option<Fault>;
    /// An aliased decision the script itself stages (the order decision, [`order`]); it takes
    /// precedence over the scene's [`Sim::decision_point`]. `None` for the tasks' own scripts.
    fn decision_point(&self, _sim: &Sim) -> Option<hire_core::dataset::DecisionPoint> {
        None
    }
}

/// A task's own expert ([`task_script`] builds the one of a sim's task).
pub trait TaskExpert: Script + Sized {
    /// A new expert for `sim` whose plan starts at time `t0` (s; ≥ now), holding the current
    /// pose until then: the order decision ([`order`]) hands over to it after its dwell.
    fn new_at(sim: &Sim, cfg: &ExpertConfig, rng: &mut ChaCha8Rng, t0: f64) -> Self;

    /// A new expert for `sim`, its plan starting now.
    fn new(sim: &Sim, cfg: &ExpertConfig, rng: &mut ChaCha8Rng) -> Self {
        Self::new_at(sim, cfg, rng, sim.time().as_secs_f64())
    }
}

/// The ground truth of `sim`'s task, as that task's expert reads it (an expert runs on a sim
/// of its own task only).
fn task_truth<T: TaskTruth>(sim: &Sim) -> T {
    T::from_truth(sim.truth())
        .unwrap_or_else(|| unreachable!("{} expert on a {} sim", T::TASK, T::TASK))
}

/// Build the expert for `sim`'s task (with the order decision first where
/// [`ExpertConfig::order_decision`] asks for it).
pub fn script_for(sim: &Sim, cfg: &ExpertConfig) -> Box<dyn Script> {
    if !cfg.order_decision.is_off() {
        return Box::new(order::OrderProbe::new(sim, cfg));
    }
    task_script(sim, cfg, sim.time().as_secs_f64())
}

/// The task's own expert, its plan starting at time `t0` (s) from `sim`'s current pose.
pub(crate) fn task_script(sim: &Sim, cfg: &ExpertConfig, t0: f64) -> Box<dyn Script> {
    let mut rng =
        <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(sim.seed() ^ 0xE4_9E27);
    match sim.task() {
        TaskKind::Latch => Box::new(latch::LatchExpert::new_at(sim, cfg, &mut rng, t0)),
        TaskKind::Connector => Box::new(connector::ConnectorExpert::new_at(sim, cfg, &mut rng, t0)),
        TaskKind::Transparent => Box::new(transparent::TransparentExpert::new_at(
            sim, cfg, &mut rng, t0,
        )),
    }
}

/// Run one expert episode and record it.
///
/// `arbiter` and `controller` are the caller's (in practice hire-ime's contact-hysteresis
/// arbiter and hybrid controller; [`crate::testing`] has minimal ones). Both are reset first.
/// The expert both acts and labels; [`Shadow`] records the same labels while something else
/// acts.
pub fn run_episode(
    task: TaskKind,
    seed: u64,
    sim_cfg: &SimConfig,
    expert_cfg: &ExpertConfig,
    rec: &RecordConfig,
    arbiter: &mut dyn AuthorityArbiter,
    controller: &mut dyn HybridController,
) -> Result<Episode> {
    let mut sim_cfg = sim_cfg.clone();
    if !expert_cfg.order_decision.is_off() && sim_cfg.horizon_s.is_none() {
        // The taps before the task take up to ~15 s: the task keeps its own time.
        let task_horizon = Sim::new(task, seed, sim_cfg.clone())?.horizon_s();
        sim_cfg.horizon_s = Some(task_horizon + order::EXTRA_HORIZON_S);
    }
    let mut sim = Sim::new(task, seed, sim_cfg)?;
    let mut script = script_for(&sim, expert_cfg);
    arbiter.reset();
    controller.reset();
    let limits = Limits::default();
    let dt = sim.dt();
    let mut recorder = Recorder::new(task, rec);
    let mut chunk: Option<ActionChunk> = None;
    let mut hybrid = HybridCommand::motion(sim.tcp_pose(), sim.robot_state().gripper);
    let mut tail_after_finish = 0u32;
    loop {
        let t = sim.time();
        let sample = sim.poll_wrench();
        let labels = recorder.tick(&sim, sample.as_slice(), script.as_mut(), arbiter);
        if labels.switched {
            controller.reset();
            if labels.auth == Authority::Reasoner {
                chunk = None;
            }
        }
        match labels.auth {
            Authority::Reasoner => {
                if labels.chunk.is_some() {
                    chunk = labels.chunk;
                }
                if chunk.is_none() || labels.switched {
                    chunk = Some(make_chunk(script.as_ref(), t, rec));
                }
                if let Some(a) = chunk.as_ref().and_then(|c| c.sample(t)) {
                    hybrid = HybridCommand::motion(a.tcp_target, a.gripper);
                }
            }
            Authority::Executor => {
                if let Some(h) = labels.hybrid {
                    hybrid = h;
                }
            }
        }
        let state = sim.robot_state();
        let bc = controller.step(&hybrid, &state, dt);
        let bc = limits
            .clamp(&bc)
            .unwrap_or_else(|_| limits.hold(&state.tcp_pose, state.gripper));
        sim.step(&bc);
        if sim.done() || script.finished() {
            // Let the last sensor period complete so the stream ends cleanly.
            tail_after_finish += 1;
            if tail_after_finish > 10
                || sim.failure().is_some()
                || sim.time().as_secs_f64() >= sim.horizon_s()
            {
                break;
            }
        }
    }
    Ok(recorder.finish(&sim, script.as_ref()))
}

pub(crate) fn fault_name(f: Fault) -> &'static str {
    match f {
        Fault::LatchInwardDrift => "latch-inward-drift",
        Fault::LatchOutwardDrift => "latch-outward-drift",
        Fault::ConnectorMissedAcquisition => "connector-missed-acquisition",
        Fault::TransparentShallowProbe => "transparent-shallow-probe",
    }
}

/// The expert's chunk at `t`: `rec.chunk_len` waypoints of its plan, `rec.chunk_dt` apart
/// (what the recorder stores as the reasoner's label; also for callers that step an expert
/// themselves, such as the Python environments).
pub fn make_chunk(script: &dyn Script, t: Instant, rec: &RecordConfig) -> ActionChunk {
    let ts = t.as_secs_f64();
    ActionChunk {
        t0: t,
        dt: rec.chunk_dt,
        actions: (0..rec.chunk_len.max(1))
            .map(|k| script.plan(ts + (k + 1) as f64 * rec.chunk_dt))
            .collect(),
    }
}

/// A hybrid command regulating `force_on_env` (N, world frame) along world z and following
/// `pose` on the other axes.
pub fn press_z(pose: Pose, force_on_env_z: f64, gripper: f64) -> HybridCommand {
    let mut w = nalgebra::Vector6::zeros();
    w[2] = force_on_env_z;
    HybridCommand {
        pose_target: pose,
        wrench_target: w,
        force_axes: [false, false, true, false, false, false],
        frame: nalgebra::Isometry3::identity(),
        gripper,
    }
}
