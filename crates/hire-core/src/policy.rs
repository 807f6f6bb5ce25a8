//! Above the five traits: the slow [`Reasoner`], the fast [`Executor`], the [`Projector`] that
//! makes an executor's raw command feasible, and the [`Policy`] that holds them together.
//!
//! HIRE and every baseline are a [`Policy`]: reasoner-only methods (`vision-only`,
//! `naive-force`, `ta-vla`, `forcevla`, `fm-vla`) leave `executor` empty; RDP runs its fast
//! decoder on every tick ([`Activation::Always`], context [`ContextMode::Latest`]);
//! Force Policy emits [`ExecutorCommand::Hybrid`] with no manifold; HIRE's IME emits
//! [`ExecutorCommand::Manifold`], projected and embedded through its manifold.

use crate::{
    ActionChunk, AuthorityArbiter, Cce, ContactEntry, HybridCommand, HybridController, Image,
    ImeCommand, Instant, InteractionManifold, Limits, Observation, Pose, Result, RobotState,
    WrenchLog,
};

/// The output of one reasoner decision.
#[derive(Debug, Clone, PartialEq)]
pub struct ReasonerOutput {
    /// The action chunk to execute from the decision time.
    pub chunk: ActionChunk,
    /// The context embedding handed to the executor.
    pub cce: Cce,
}

/// The slow, history-conditioned pathway (5 Hz in free space).
pub trait Reasoner: Send {
    /// Decide from the observation and the whole wrench stream so far.
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> Result<ReasonerOutput>;
    /// Forget per-episode state.
    fn reset(&mut self) {}
}

/// When an executor runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// Only while the arbiter grants it authority (HIRE's IME, Force Policy's local policy).
    InContact,
    /// On every executor tick (RDP's fast decoder), refining the reasoner's chunk.
    Always,
}

/// Which reasoner context an executor sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContextMode {
    /// The CCE latched at contact onset, held for the interval (HIRE).
    LatchedAtOnset,
    /// The newest reasoner output (RDP's latent chunk).
    Latest,
}

/// What an executor needs at each tick.
#[derive(Debug, Clone, Copy)]
pub struct ExecutorInput<'a> {
    /// Tick time.
    pub t: Instant,
    /// The wrist view, if the robot has one.
    pub wrist: Option<&'a Image>,
    /// Measured robot state.
    pub state: &'a RobotState,
    /// The wrench stream so far.
    pub log: &'a WrenchLog,
    /// Contact entry of the current interval (for [`Activation::Always`]: the last one, or the
    /// state at episode start).
    pub entry: &'a ContactEntry,
    /// The context (latched or latest, per [`ContextMode`]).
    pub cce: &'a Cce,
    /// The reasoner's current action chunk, if any.
    pub chunk: Option<&'a ActionChunk>,
}

/// An executor's command.
#[derive(Debug, Clone, PartialEq)]
pub enum ExecutorCommand {
    /// A raw manifold command, to be projected and embedded.
    Manifold(ImeCommand),
    /// A hybrid command in Cartesian space, sent as is (after clamping).
    Hybrid(HybridCommand),
}

/// One executor tick's result.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutorOutput {
    /// The command.
    pub command: ExecutorCommand,
    /// Ask the arbiter to hand authority back to the reasoner.
    pub request_release: bool,
}

/// The fast pathway (50 Hz by default).
pub trait Executor: Send {
    /// When it runs.
    fn activation(&self) -> Activation {
        Activation::InContact
    }
    /// Which context it reads.
    fn context_mode(&self) -> ContextMode {
        ContextMode::LatchedAtOnset
    }
    /// Tick rate (Hz).
    fn rate_hz(&self) -> f64 {
        50.0
    }
    /// Start an interval (contact onset, or episode start for [`Activation::Always`]).
    fn begin(&mut self, entry: &ContactEntry, cce: &Cce) -> Result<()>;
    /// One tick.
    fn step(&mut self, input: &ExecutorInput<'_>) -> Result<ExecutorOutput>;
}

/// Result of a projection.
#[derive(Debug, Clone, PartialEq)]
pub struct Projection {
    /// The feasible command.
    pub command: ImeCommand,
    /// Whether the solve failed and the last safe command was returned instead.
    pub fell_back: bool,
}

/// What a projection makes one tick's raw command feasible against.
#[derive(Clone, Copy)]
pub struct ProjectionTick<'a> {
    /// The interval's manifold.
    pub manifold: &'a dyn InteractionManifold,
    /// The limits.
    pub limits: &'a Limits,
    /// The measured TCP pose (world ← tcp) at this tick, where the caller has one. On a
    /// monotone manifold it lets the ρ target fall back toward the measured ρ (never below
    /// it): without it the target may never decrease, so a lead built up before a hard stop
    /// could never be taken back and the tool would keep pushing against the stop.
    pub measured: Option<&'a Pose>,
    /// The executor period (s).
    pub dt: f64,
}

/// Makes a raw executor command feasible for a manifold and the limits.
pub trait Projector: Send {
    /// Project `raw` on `manifold` under `limits`, with the measured TCP pose where the caller
    /// has one; `dt` is the executor period (s). See [`ProjectionTick`].
    fn project(
        &mut self,
        raw: &ImeCommand,
        manifold: &dyn InteractionManifold,
        limits: &Limits,
        measured: Option<&Pose>,
        dt: f64,
    ) -> Projection {
        let tick = ProjectionTick {
            manifold,
            limits,
            measured,
            dt,
        };
        self.project_tick(raw, &tick)
    }
    /// [`Projector::project`] with the tick's arguments in one [`ProjectionTick`] (what an
    /// implementation provides).
    fn project_tick(&mut self, raw: &ImeCommand, tick: &ProjectionTick<'_>) -> Projection;
    /// Start a new interval from the chart coordinates of the entry pose.
    fn begin(&mut self, start: &ImeCommand);
    /// How many solves failed or were infeasible since construction.
    fn failures(&self) -> u64;
}

/// Build a manifold for a contact interval (from the contact-entry pose and trace).
pub type ManifoldFactory =
    Box<dyn Fn(&ContactEntry) -> Result<Box<dyn InteractionManifold>> + Send + Sync>;

/// The executor side of a policy.
pub struct ExecutorParts {
    /// The executor.
    pub executor: Box<dyn Executor>,
    /// Instantiates the manifold at each contact onset.
    pub manifold: ManifoldFactory,
    /// Makes manifold commands feasible.
    pub projector: Box<dyn Projector>,
}

/// A complete policy: a reasoner, an optional executor, a controller and an arbiter.
pub struct Policy {
    /// Name for reports (e.g. `hire`, `rdp`).
    pub name: String,
    /// The slow pathway.
    pub reasoner: Box<dyn Reasoner>,
    /// The fast pathway, if any.
    pub executor: Option<ExecutorParts>,
    /// The 1 kHz controller.
    pub controller: Box<dyn HybridController>,
    /// Who commands the robot.
    pub arbiter: Box<dyn AuthorityArbiter>,
}

/// Turn a (feasible) manifold command into a hybrid command: `embed(ρ, δ⊥)` gives the pose
/// target, `task_frame(ρ)` the force frame, and `W_ref` is kept on selected axes only.
pub fn ime_to_hybrid(
    cmd: &ImeCommand,
    manifold: &dyn InteractionManifold,
    gripper: f64,
) -> HybridCommand {
    let mut w = cmd.w_ref;
    for i in 0..6 {
        if !cmd.s[i] {
            w[i] = 0.0;
        }
    }
    HybridCommand {
        pose_target: manifold.embed(cmd.rho, &cmd.delta_perp),
        wrench_target: w,
        force_axes: cmd.s,
        frame: manifold.task_frame(cmd.rho),
        gripper,
    }
}

/// The chart coordinates of a pose as a zero-wrench, all-motion command (interval start).
pub fn chart_command(manifold: &dyn InteractionManifold, pose: &Pose) -> ImeCommand {
    let (rho, delta_perp) = manifold.chart(pose);
    ImeCommand {
        rho,
        delta_perp,
        w_ref: nalgebra::Vector6::zeros(),
        s: [false; 6],
    }
}

impl std::fmt::Debug for Policy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Policy")
            .field("name", &self.name)
            .field("has_executor", &self.executor.is_some())
            .finish()
    }
}

/// Convenience: the measured state is the only thing an executor-less policy needs in contact.
pub fn hold_command(state: &RobotState) -> HybridCommand {
    HybridCommand::motion(state.tcp_pose, state.gripper)
}
