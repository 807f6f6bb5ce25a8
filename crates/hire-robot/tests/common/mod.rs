//! Small scripted policy parts for the runtime tests.
#![allow(dead_code)]

use hire_core::{
    Action, ActionChunk, Authority, AuthorityArbiter, BackendCommand, Cce, ContactEntry, Executor,
    ExecutorCommand, ExecutorInput, ExecutorOutput, ExecutorParts, HybridCommand, HybridController,
    ImeCommand, Instant, InteractionManifold, Limits, ManifoldConstraints, Observation, Policy,
    Pose, Projection, Projector, Reasoner, ReasonerOutput, RobotState, WrenchLog, WrenchSample,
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
        let actions = (1..=10)
            .map(|i| Action {
                tcp_target: hire_core::interpolate_pose(&obs.tcp_pose, &goal, i as f64 / 10.0),
                gripper: 1.0,
            })
            .collect();
        Ok(ReasonerOutput {
            chunk: ActionChunk {
                t0: obs.t,
                dt: 0.1,
                actions,
            },
            cce: Cce {
                t: obs.t,
                data: cce,
            },
        })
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
            twist_target: Vector6::zeros(),
            wrench_target: cmd.wrench_target,
            force_axes: cmd.force_axes,
            force_frame: cmd.frame,
            max_vel: [
                self.limits.linear_speed_cap(),
                self.limits.angular_speed_cap(),
            ],
            max_acc: self.limits.max_acc,
            gripper: cmd.gripper,
            hold: false,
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
        self.log
            .lock()
            .unwrap()
            .begins
            .push((entry.t, cce.data.clone()));
        self.entry = Some(entry.tcp_pose);
        self.steps_in_interval = 0;
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        self.log
            .lock()
            .unwrap()
            .steps
            .push((input.t, input.cce.data.clone()));
        self.steps_in_interval += 1;
        let pose = self.entry.unwrap_or(input.state.tcp_pose);
        let mut w = Vector6::zeros();
        w[2] = -self.press_n;
        let mut s = [false; 6];
        s[2] = true;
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
    fn project(
        &mut self,
        raw: &ImeCommand,
        _m: &dyn InteractionManifold,
        _l: &Limits,
        _dt: f64,
    ) -> Projection {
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
        self.log
            .lock()
            .unwrap()
            .begins
            .push((entry.t, cce.data.clone()));
        self.rho0 = entry.tcp_pose.translation.z;
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        self.log
            .lock()
            .unwrap()
            .steps
            .push((input.t, input.cce.data.clone()));
        self.n += 1;
        let rho = if self.nan_every > 0 && self.n.is_multiple_of(self.nan_every) {
            f64::NAN
        } else {
            self.rho0 - 0.001
        };
        let mut w = Vector6::zeros();
        w[2] = 2.0;
        let mut s = [false; 6];
        s[2] = true;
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
