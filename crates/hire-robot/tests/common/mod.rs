//! Small scripted policy parts for the runtime tests.
#![allow(dead_code)]

use hire_core::{
    Authority, AuthorityArbiter, BackendCommand, Cce, ContactEntry, Executor, ExecutorCommand,
    ExecutorInput, ExecutorOutput, ExecutorParts, HybridCommand, HybridController, ImeCommand,
    Instant, InteractionManifold, Limits, ManifoldConstraints, Observation, Policy, Pose,
    Projection, ProjectionTick, Projector, Reasoner, ReasonerOutput, RobotState, WrenchLog,
    WrenchSample,
};
use hire_robot::sim::double::{SpringWall, SpringWallConfig, WrenchScript};
use hire_robot::sim::SimBackend;
use nalgebra::{DVector, Isometry3, Vector6};
use std::sync::{Arc, Mutex};

/// What the reasoner saw at one call.
#[derive(Debug, Clone)]
pub struct ReasonCall {
    pub t: Instant,
    pub log: Vec<WrenchSample>,
    pub cce: Vec<f32>,
}

/// A goal pose per decision (call index, observation).
pub type GoalFn = Box<dyn Fn(usize, &Observation) -> Pose + Send>;

/// Emits chunks toward `goal(k)` (k = call index), records every call.
pub struct ScriptReasoner {
    pub calls: Arc<Mutex<Vec<ReasonCall>>>,
    pub goal: GoalFn,
    pub latency: std::time::Duration,
}

impl ScriptReasoner {
    pub fn new(goal: impl Fn(usize, &Observation) -> Pose + Send + 'static) -> Self {
        ScriptReasoner {
            calls: Arc::new(Mutex::new(Vec::new())),
            goal: Box::new(goal),
            latency: std::time::Duration::ZERO,
        }
    }
}

impl Reasoner for ScriptReasoner {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        if !self.latency.is_zero() {
            std::thread::sleep(self.latency);
        }
        let mut calls = self.calls.lock().unwrap();
        let k = calls.len();
        let goal = (self.goal)(k, obs);
        let cce = vec![k as f32, obs.t.as_secs_f64() as f32];
        calls.push(ReasonCall {
            t: obs.t,
            log: log.iter().copied().collect(),
            cce: cce.clone(),
        });
        // 10 actions at 10 Hz moving linearly from the current pose to the goal.
        let target = |k| hire_core::interpolate_pose(&obs.tcp_pose, &goal, k as f64 / 10.0);
        let cce = Cce {
            t: obs.t,
            data: cce,
        };
        Ok(hire_core::testing::scripted_output(obs, 1.0, target, cce))
    }
}

/// Contact hysteresis: onset when ‖F‖ > on_n for on_s, release when ‖F‖ < off_n for off_s.
pub struct HystArbiter {
    pub on_n: f64,
    pub on_s: f64,
    pub off_n: f64,
    pub off_s: f64,
    auth: Authority,
    since: Option<Instant>,
    release: bool,
}

impl Default for HystArbiter {
    fn default() -> Self {
        HystArbiter {
            on_n: 2.0,
            on_s: 0.02,
            off_n: 0.8,
            off_s: 0.15,
            auth: Authority::Reasoner,
            since: None,
            release: false,
        }
    }
}

impl AuthorityArbiter for HystArbiter {
    fn update(&mut self, s: &WrenchSample) -> Authority {
        let f = s.wrench.force_norm();
        if self.release && self.auth == Authority::Executor {
            self.release = false;
            self.auth = Authority::Reasoner;
            self.since = None;
            return self.auth;
        }
        let cond = match self.auth {
            Authority::Reasoner => f > self.on_n,
            Authority::Executor => f < self.off_n,
        };
        if !cond {
            self.since = None;
            return self.auth;
        }
        let since = *self.since.get_or_insert(s.t);
        let need = match self.auth {
            Authority::Reasoner => self.on_s,
            Authority::Executor => self.off_s,
        };
        if since.secs_until(s.t) >= need - 1e-9 {
            self.auth = match self.auth {
                Authority::Reasoner => Authority::Executor,
                Authority::Executor => Authority::Reasoner,
            };
            self.since = None;
        }
        self.auth
    }
    fn authority(&self) -> Authority {
        self.auth
    }
    fn request_release(&mut self) {
        self.release = true;
    }
    fn reset(&mut self) {
        self.auth = Authority::Reasoner;
        self.since = None;
        self.release = false;
    }
}

/// Passes the hybrid command through (motion + force axes), velocity caps from `limits`.
pub struct PassController {
    pub limits: Limits,
    /// Ticks after which each step sleeps `sleep` (deadline tests).
    pub slow_after: Option<(u64, std::time::Duration)>,
    pub ticks: u64,
    /// Emit a NaN pose at this tick.
    pub nan_at: Option<u64>,
}

impl PassController {
    pub fn new(limits: Limits) -> Self {
        PassController {
            limits,
            slow_after: None,
            ticks: 0,
            nan_at: None,
        }
    }
}

impl HybridController for PassController {
    fn step(&mut self, cmd: &HybridCommand, _state: &RobotState, _dt: f64) -> BackendCommand {
        self.ticks += 1;
        if let Some((after, d)) = self.slow_after {
            if self.ticks > after {
                std::thread::sleep(d);
            }
        }
        let mut pose = cmd.pose_target;
        if self.nan_at == Some(self.ticks) {
            pose.translation.x = f64::NAN;
        }
        BackendCommand {
            pose_target: pose,
            ..self.limits.command(cmd)
        }
    }
    fn reset(&mut self) {}
}

/// What the executor saw.
#[derive(Debug, Clone, Default)]
pub struct ExecLog {
    pub begins: Vec<(Instant, Vec<f32>)>,
    pub steps: Vec<(Instant, Vec<f32>)>,
}

impl ExecLog {
    /// Record an interval's start: the onset time and the CCE.
    pub fn begin(log: &Mutex<ExecLog>, entry: &ContactEntry, cce: &Cce) {
        log.lock().unwrap().begins.push((entry.t, cce.data.clone()));
    }

    /// Record a step: its time and the CCE it was given.
    pub fn step(log: &Mutex<ExecLog>, input: &ExecutorInput<'_>) {
        log.lock()
            .unwrap()
            .steps
            .push((input.t, input.cce.data.clone()));
    }
}

/// A wrench of `fz` along z alone, and z as the only force axis.
fn z_force(fz: f64) -> (Vector6<f64>, [bool; 6]) {
    let mut w = Vector6::zeros();
    w[2] = fz;
    let mut s = [false; 6];
    s[2] = true;
    (w, s)
}

/// Presses with `press_n` along world −z (exerted) at the entry pose; optional release request
/// after `release_after` steps.
pub struct RecExecutor {
    pub log: Arc<Mutex<ExecLog>>,
    pub press_n: f64,
    pub release_after: Option<usize>,
    steps_in_interval: usize,
    entry: Option<Pose>,
}

impl RecExecutor {
    pub fn new() -> Self {
        RecExecutor {
            log: Arc::new(Mutex::new(ExecLog::default())),
            press_n: 3.0,
            release_after: None,
            steps_in_interval: 0,
            entry: None,
        }
    }
}

impl Executor for RecExecutor {
    fn begin(&mut self, entry: &ContactEntry, cce: &Cce) -> hire_core::Result<()> {
        ExecLog::begin(&self.log, entry, cce);
        self.entry = Some(entry.tcp_pose);
        self.steps_in_interval = 0;
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        ExecLog::step(&self.log, input);
        self.steps_in_interval += 1;
        let pose = self.entry.unwrap_or(input.state.tcp_pose);
        let (w, s) = z_force(-self.press_n);
        Ok(ExecutorOutput {
            command: ExecutorCommand::Hybrid(HybridCommand {
                pose_target: pose,
                wrench_target: w,
                force_axes: s,
                frame: Isometry3::identity(),
                gripper: 1.0,
            }),
            request_release: self
                .release_after
                .is_some_and(|n| self.steps_in_interval >= n),
        })
    }
}

/// ρ = z, δ⊥ = (x, y), task frame = world at the point.
pub struct ZManifold;

impl InteractionManifold for ZManifold {
    fn name(&self) -> &str {
        "test-z"
    }
    fn transverse_dim(&self) -> usize {
        2
    }
    fn chart(&self, pose: &Pose) -> (f64, DVector<f64>) {
        let p = pose.translation.vector;
        (p.z, DVector::from_vec(vec![p.x, p.y]))
    }
    fn embed(&self, rho: f64, d: &DVector<f64>) -> Pose {
        Isometry3::translation(d[0], d[1], rho)
    }
    fn task_frame(&self, rho: f64) -> Isometry3<f64> {
        Isometry3::translation(0.0, 0.0, rho)
    }
    fn constraints(&self) -> ManifoldConstraints {
        ManifoldConstraints {
            rho_min: -1.0,
            rho_max: 1.0,
            monotone: false,
            max_rho_rate: 0.05,
            max_delta_perp: 0.005,
            friction: None,
        }
    }
}

/// Box clamping; non-finite input falls back to the last command.
pub struct BoxProjector {
    last: Option<ImeCommand>,
    failures: u64,
}

impl Projector for BoxProjector {
    fn project_tick(&mut self, raw: &ImeCommand, _tick: &ProjectionTick<'_>) -> Projection {
        let ok = raw.rho.is_finite() && raw.delta_perp.iter().all(|x| x.is_finite());
        if ok {
            self.last = Some(raw.clone());
            Projection {
                command: raw.clone(),
                fell_back: false,
            }
        } else {
            self.failures += 1;
            Projection {
                command: self.last.clone().unwrap_or_else(|| raw.clone()),
                fell_back: true,
            }
        }
    }
    fn begin(&mut self, start: &ImeCommand) {
        self.last = Some(start.clone());
    }
    fn failures(&self) -> u64 {
        self.failures
    }
}

pub fn executor_parts(exec: impl Executor + 'static) -> ExecutorParts {
    ExecutorParts {
        executor: Box::new(exec),
        manifold: Box::new(|_e: &ContactEntry| {
            Ok(Box::new(ZManifold) as Box<dyn InteractionManifold>)
        }),
        projector: Box::new(BoxProjector {
            last: None,
            failures: 0,
        }),
    }
}

pub fn policy(
    reasoner: impl Reasoner + 'static,
    exec: Option<ExecutorParts>,
    limits: &Limits,
) -> Policy {
    Policy {
        name: "test".into(),
        reasoner: Box::new(reasoner),
        executor: exec,
        controller: Box::new(PassController::new(limits.clone())),
        arbiter: Box::new(HystArbiter::default()),
    }
}

/// A spring-wall backend whose sensed force is `fz(t)` along TCP z (scripted).
pub fn scripted_backend(fz: impl Fn(f64) -> f64 + Send + 'static) -> SimBackend<SpringWall> {
    let script: WrenchScript = Box::new(move |t: Instant| {
        let mut w = Vector6::zeros();
        w[2] = fz(t.as_secs_f64());
        w
    });
    let world = SpringWall::new(SpringWallConfig::default()).with_script(script);
    SimBackend::new(world, Limits::default())
}

/// A goal that hovers at the start pose.
pub fn hover(_k: usize, obs: &Observation) -> Pose {
    obs.tcp_pose
}

pub fn in_window(t: f64, lo: f64, hi: f64) -> bool {
    t >= lo - 1e-9 && t < hi + 1e-9
}

/// Emits raw manifold commands (ρ = entry z − 1 mm, δ⊥ = 0, 2 N along task z); every
/// `nan_every`-th command has a NaN ρ (the projector must fall back).
pub struct ManifoldExecutor {
    pub nan_every: usize,
    pub activation: hire_core::Activation,
    pub context: hire_core::ContextMode,
    pub log: Arc<Mutex<ExecLog>>,
    n: usize,
    rho0: f64,
}

impl ManifoldExecutor {
    pub fn new(nan_every: usize) -> Self {
        ManifoldExecutor {
            nan_every,
            activation: hire_core::Activation::InContact,
            context: hire_core::ContextMode::LatchedAtOnset,
            log: Arc::new(Mutex::new(ExecLog::default())),
            n: 0,
            rho0: 0.0,
        }
    }
}

impl Executor for ManifoldExecutor {
    fn activation(&self) -> hire_core::Activation {
        self.activation
    }
    fn context_mode(&self) -> hire_core::ContextMode {
        self.context
    }
    fn begin(&mut self, entry: &ContactEntry, cce: &Cce) -> hire_core::Result<()> {
        ExecLog::begin(&self.log, entry, cce);
        self.rho0 = entry.tcp_pose.translation.z;
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        ExecLog::step(&self.log, input);
        self.n += 1;
        let rho = if self.nan_every > 0 && self.n.is_multiple_of(self.nan_every) {
            f64::NAN
        } else {
            self.rho0 - 0.001
        };
        let (w, s) = z_force(2.0);
        Ok(ExecutorOutput {
            command: ExecutorCommand::Manifold(ImeCommand {
                rho,
                delta_perp: DVector::zeros(2),
                w_ref: w,
                s,
            }),
            request_release: false,
        })
    }
}

// ---- far outside the limits: non-default limits, wild policy parts, a recording backend ----

/// Limits far tighter than [`Limits::default`] on every axis (and different per axis), so a
/// runtime that ignores `cfg.limits` or does not clamp is caught.
pub fn tight_limits() -> Limits {
    Limits {
        max_wrench: [4.0, 5.0, 6.0, 0.2, 0.3, 0.4],
        max_twist: [0.03, 0.04, 0.05, 0.2, 0.3, 0.4],
        max_delta_perp: 0.002,
        max_rho_rate: 0.02,
        max_acc: [0.5, 1.5],
        max_tracking_error: [0.004, 0.05],
        max_contact_tracking_error: [0.002, 0.02],
        contact_force_n: 0.5,
    }
}

/// Changes the `i`-th state a [`Recorder`] reads.
pub type CorruptFn = Box<dyn Fn(usize, &mut RobotState) + Send>;

/// A backend wrapper that records, in order, every state the runtime read and every command
/// it sent (with how many states had been read before it).
pub struct Recorder<B> {
    pub inner: B,
    pub init: Option<RobotState>,
    pub states: Vec<RobotState>,
    /// `(states read before this command, the command)`.
    pub sent: Vec<(usize, BackendCommand)>,
    /// `(states read before this poll, the F/T sample)`, every sample polled.
    pub samples: Vec<(usize, WrenchSample)>,
    pub stops: usize,
    /// Applied to the `i`-th state read before it is recorded and returned.
    pub corrupt: Option<CorruptFn>,
}

impl<B> Recorder<B> {
    pub fn new(inner: B) -> Self {
        Recorder {
            inner,
            init: None,
            states: Vec::new(),
            sent: Vec::new(),
            samples: Vec::new(),
            stops: 0,
            corrupt: None,
        }
    }

    pub fn commands(&self) -> Vec<BackendCommand> {
        self.sent.iter().map(|(_, c)| c.clone()).collect()
    }

    /// Whether the runtime saw contact at the `i`-th sent command: the latest F/T sample polled
    /// before it reads more than `limits.contact_force_n`.
    pub fn contact_before(&self, i: usize, limits: &Limits) -> bool {
        let n = self.sent[i].0;
        self.samples
            .iter()
            .rev()
            .find(|(k, _)| *k <= n)
            .is_some_and(|(_, s)| s.wrench.force_norm() > limits.contact_force_n)
    }

    /// The last finite measured pose before the `i`-th sent command (the reset state counts).
    pub fn last_finite_pose_before(&self, i: usize) -> Pose {
        let n = self.sent[i].0;
        self.init
            .iter()
            .chain(&self.states[..n])
            .rev()
            .find(|s| {
                let p = &s.tcp_pose;
                p.translation.vector.iter().all(|x| x.is_finite())
                    && p.rotation.coords.iter().all(|x| x.is_finite())
            })
            .map(|s| s.tcp_pose)
            .expect("a finite state was read")
    }
}

impl<B: hire_robot::RobotBackend> hire_robot::RobotBackend for Recorder<B> {
    hire_robot::forward_backend!(inner: name, clock, set_mode, render, advance, task_status);
    fn reset(&mut self, seed: u64) -> hire_robot::Result<RobotState> {
        self.states.clear();
        self.sent.clear();
        self.samples.clear();
        let s = self.inner.reset(seed)?;
        self.init = Some(s.clone());
        Ok(s)
    }
    fn state(&mut self) -> hire_robot::Result<RobotState> {
        let mut s = self.inner.state()?;
        if let Some(f) = &self.corrupt {
            f(self.states.len(), &mut s);
        }
        self.states.push(s.clone());
        Ok(s)
    }
    fn poll_wrench(&mut self) -> hire_robot::Result<Option<WrenchSample>> {
        let s = self.inner.poll_wrench()?;
        if let Some(s) = s {
            self.samples.push((self.states.len(), s));
        }
        Ok(s)
    }
    fn send(&mut self, cmd: &BackendCommand) -> hire_robot::Result<()> {
        self.sent.push((self.states.len(), cmd.clone()));
        self.inner.send(cmd)
    }
    fn stop(&mut self) -> hire_robot::Result<()> {
        self.stops += 1;
        self.inner.stop()
    }
}

/// A non-finite value to plant in a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Poison {
    Nan,
    PosInf,
    NegInf,
}

impl Poison {
    pub const ALL: [Poison; 3] = [Poison::Nan, Poison::PosInf, Poison::NegInf];
    pub fn value(self) -> f64 {
        match self {
            Poison::Nan => f64::NAN,
            Poison::PosInf => f64::INFINITY,
            Poison::NegInf => f64::NEG_INFINITY,
        }
    }
}

/// Which field of the controller's output is poisoned at a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Field {
    Twist,
    MaxVel,
    MaxAcc,
    Gripper,
    ForceFrame,
}

/// A 1 kHz controller that asks for far more than any limit allows: it passes the hybrid
/// command's pose, wrench, axes, frame and gripper through, adds a ±1 m/s (±5 rad/s) twist
/// that flips sign every tick, caps of 1 m/s, 8 rad/s, 40 m/s², 90 rad/s², and at
/// `poison = (tick, field, value)` a non-finite field. Every output is recorded.
pub struct WildController {
    pub raw: Arc<Mutex<Vec<Raw>>>,
    pub poison: Option<(usize, Field, Poison)>,
}

impl WildController {
    pub fn new() -> Self {
        WildController {
            raw: Arc::new(Mutex::new(Vec::new())),
            poison: None,
        }
    }
}

impl HybridController for WildController {
    fn step(&mut self, cmd: &HybridCommand, _state: &RobotState, _dt: f64) -> BackendCommand {
        let mut raw = self.raw.lock().unwrap();
        let k = raw.len();
        let hybrid_gripper = cmd.gripper;
        let s = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
        let mut out = BackendCommand {
            pose_target: cmd.pose_target,
            twist_target: Vector6::new(s, -s, s, 5.0 * s, -5.0 * s, 5.0 * s),
            wrench_target: cmd.wrench_target,
            force_axes: cmd.force_axes,
            force_frame: cmd.frame,
            max_vel: [1.0, 8.0],
            max_acc: [40.0, 90.0],
            gripper: cmd.gripper,
            hold: false,
        };
        if let Some((at, field, p)) = self.poison {
            if at == k {
                let v = p.value();
                match field {
                    Field::Twist => out.twist_target[1] = v,
                    Field::MaxVel => out.max_vel[0] = v,
                    Field::MaxAcc => out.max_acc[1] = v,
                    Field::Gripper => out.gripper = v,
                    Field::ForceFrame => out.force_frame.translation.z = v,
                }
            }
        }
        raw.push(Raw {
            hybrid_gripper,
            cmd: out.clone(),
        });
        out
    }
    fn reset(&mut self) {}
}

/// One controller call: the hybrid command's gripper and the controller's output.
#[derive(Debug, Clone)]
pub struct Raw {
    pub hybrid_gripper: f64,
    pub cmd: BackendCommand,
}

/// What a [`WildExecutor`] plants at one of its steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ExecPoison {
    /// A non-finite wrench target on z (a force axis).
    Wrench(Poison),
    /// A non-finite pose target (x).
    Pose(Poison),
}

/// An executor (always active) that commands far outside the limits: ±40 N and ±4 N·m on
/// alternating force axes (40 N on unselected axes too), pose targets that jump ±1 m and
/// ±90° every step, a gripper at 1.7 or −0.5; at `poison = (step, what)` a non-finite value.
pub struct WildExecutor {
    pub poison: Option<(usize, ExecPoison)>,
    pub steps: usize,
    entry: Option<Pose>,
}

impl WildExecutor {
    pub fn new() -> Self {
        WildExecutor {
            poison: None,
            steps: 0,
            entry: None,
        }
    }
}

impl Executor for WildExecutor {
    fn activation(&self) -> hire_core::Activation {
        hire_core::Activation::Always
    }
    fn context_mode(&self) -> hire_core::ContextMode {
        hire_core::ContextMode::Latest
    }
    fn begin(&mut self, entry: &ContactEntry, _cce: &Cce) -> hire_core::Result<()> {
        self.entry = Some(entry.tcp_pose);
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        let n = self.steps;
        self.steps += 1;
        let s = if n.is_multiple_of(2) { 1.0 } else { -1.0 };
        let entry = self.entry.unwrap_or(input.state.tcp_pose);
        let jump = Isometry3::from_parts(
            nalgebra::Translation3::new(s, -s, 0.5 * s),
            nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Vector3::z_axis(),
                s * std::f64::consts::FRAC_PI_2,
            ),
        );
        let mut pose = entry * jump;
        let mut w = Vector6::new(40.0 * s, -40.0 * s, 40.0 * s, 4.0 * s, -4.0 * s, 4.0 * s);
        let axes = if n.is_multiple_of(2) {
            [true, false, true, false, true, false]
        } else {
            [false, true, true, true, false, true]
        };
        if let Some((at, what)) = self.poison {
            if at == n {
                match what {
                    ExecPoison::Wrench(p) => w[2] = p.value(),
                    ExecPoison::Pose(p) => pose.translation.x = p.value(),
                }
            }
        }
        Ok(ExecutorOutput {
            command: ExecutorCommand::Hybrid(HybridCommand {
                pose_target: pose,
                wrench_target: w,
                force_axes: axes,
                frame: Isometry3::rotation(nalgebra::Vector3::new(0.0, 0.0, 0.3)),
                gripper: if n.is_multiple_of(2) { 1.7 } else { -0.5 },
            }),
            request_release: false,
        })
    }
}

/// The SpringWall world (sensed force `fz(t)` scripted) as a recorded backend shaped by
/// `limits`.
pub fn recorded_backend(
    limits: &Limits,
    fz: impl Fn(f64) -> f64 + Send + 'static,
) -> Recorder<SimBackend<SpringWall>> {
    let script: WrenchScript = Box::new(move |t: Instant| {
        let mut w = Vector6::zeros();
        w[2] = fz(t.as_secs_f64());
        w
    });
    let world = SpringWall::new(SpringWallConfig::default()).with_script(script);
    Recorder::new(SimBackend::new(world, limits.clone()))
}

/// What [`check_commands`] found.
#[derive(Debug)]
pub struct Checked {
    /// Index of the first hold command (`None`: no hold).
    pub hold_at: Option<usize>,
    /// Commands checked against `clamp(track(step_limit(raw)))`.
    pub clamped: usize,
    /// Indices of the commands whose target the tracking guard changed.
    pub tracked: Vec<usize>,
}

/// The core safety check, tick by tick: the `k`-th command sent equals `limits.clamp` of the
/// controller's `k`-th output after the step limiter and the tracking guard (replayed here from
/// the reset pose at `limits`, against the last finite measured pose), for every tick the
/// controller ran; a tick whose clamp fails, and every tick after
/// the first hold, sends `limits.hold` at the last finite *measured* pose with the last finite
/// gripper. Panics with the tick and both commands on the first difference.
pub fn check_commands(
    limits: &Limits,
    rec: &Recorder<impl Sized>,
    raw: &[Raw],
    dt: f64,
) -> Checked {
    let sent = rec.commands();
    let init = rec.init.as_ref().expect("reset was called");
    let mut lim = hire_robot::StepLimiter::default();
    lim.reset(Some(init.tcp_pose));
    let mut guard = hire_robot::TrackingGuard::default();
    let mut gripper = init.gripper;
    let mut hold_at = None;
    let mut clamped = 0;
    let mut tracked = Vec::new();
    for (k, cmd) in sent.iter().enumerate() {
        if hold_at.is_none() && k < raw.len() {
            let mut r = raw[k].cmd.clone();
            if raw[k].hybrid_gripper.is_finite() {
                gripper = raw[k].hybrid_gripper.clamp(0.0, 1.0);
            }
            r.pose_target = lim.limit(&r.pose_target, limits, dt);
            let measured = rec.last_finite_pose_before(k);
            let contact = rec.contact_before(k, limits);
            if guard.limit(&mut r, &measured, contact, limits, dt) {
                lim.reset(Some(r.pose_target));
                tracked.push(k);
            }
            match limits.clamp(&r) {
                Ok(expect) => {
                    assert_eq!(
                        *cmd, expect,
                        "tick {k}: sent ≠ clamp(raw)\nraw: {:?}",
                        raw[k].cmd
                    );
                    clamped += 1;
                    continue;
                }
                Err(_) => hold_at = Some(k),
            }
        }
        let h = *hold_at.get_or_insert(k);
        let pose = rec.last_finite_pose_before(h);
        assert!(cmd.hold, "tick {k}: expected a hold, sent {cmd:?}");
        assert_eq!(
            *cmd,
            limits.hold(&pose, gripper),
            "tick {k}: not the hold at the last finite measured pose (hold began at {h})"
        );
    }
    Checked {
        hold_at,
        clamped,
        tracked,
    }
}
