//! The simulated backend: [`SimBackend`] drives any [`SimWorld`], a 1 kHz physics world that
//! executes [`BackendCommand`]s the way the Flexiv arm's motion–force controller would.
//!
//! [`SimWorld`] is the adapter between this crate and a simulator: hire-sim implements it
//! behind feature `sim` (see [`hire_sim_adapter`] when built with it); [`double::SpringWall`] is a
//! small first-order arm against a spring wall for tests and benchmarks.

pub mod double;
#[cfg(feature = "sim")]
pub mod hire_sim_adapter;

use crate::backend::{ClockKind, ControlMode, RobotBackend, TaskStatus};
use crate::{Error, Result};
use hire_core::{BackendCommand, Image, Limits, RobotState, WrenchSample};

/// A physics world stepped at a fixed rate, with an F/T sensor, cameras and a task.
///
/// Contract: after [`SimWorld::reset`] the time is 0; each [`SimWorld::step`] advances it by
/// [`SimWorld::dt`] executing `cmd` (pose target world ← tcp; `wrench_target` exerted on the
/// environment, in `cmd.force_frame`, on `cmd.force_axes`); the F/T sensor produces one sample
/// every 10 ms, returned once by [`SimWorld::poll_wrench`] (TCP frame, as sensed).
pub trait SimWorld: Send {
    /// The scene/task name.
    fn name(&self) -> &str;
    /// Rebuild the scene from `seed`; returns the initial robot state.
    fn reset(&mut self, seed: u64) -> Result<RobotState>;
    /// Physics step (s), 0.001 for 1 kHz physics.
    fn dt(&self) -> f64;
    /// One physics step executing `cmd`.
    fn step(&mut self, cmd: &BackendCommand) -> Result<()>;
    /// The robot's state now.
    fn robot_state(&self) -> RobotState;
    /// The next F/T sample not yet returned (oldest first), `None` when there is none.
    fn poll_wrench(&mut self) -> Option<WrenchSample>;
    /// Render a view by name (`None` if unknown).
    fn render(&mut self, view: &str) -> Result<Option<Image>>;
    /// The task instruction.
    fn instruction(&self) -> String {
        String::new()
    }
    /// Stage outcomes so far.
    fn task_status(&self) -> TaskStatus {
        TaskStatus::default()
    }
    /// Ground truth of the aliased decision state the robot is in, if any.
    fn decision_point(&self) -> Option<hire_core::dataset::DecisionPoint> {
        None
    }
}

/// A [`RobotBackend`] over a [`SimWorld`]: the last command is executed for every physics step
/// of [`RobotBackend::advance`]; before any command, and after [`RobotBackend::stop`], a hold
/// at the current pose.
pub struct SimBackend<W: SimWorld> {
    world: W,
    name: String,
    cmd: Option<BackendCommand>,
    limits: Limits,
    clock: ClockKind,
    stopped: bool,
    mode: ControlMode,
}

impl<W: SimWorld> SimBackend<W> {
    /// A simulated-time backend over `world`; `limits` shape its hold command.
    pub fn new(world: W, limits: Limits) -> Self {
        let name = format!("sim:{}", world.name());
        SimBackend {
            world,
            name,
            cmd: None,
            limits,
            clock: ClockKind::Simulated,
            stopped: false,
            mode: ControlMode::Idle,
        }
    }

    /// Report `clock` instead (a wall-clock run of the simulator: jitter tests, demos).
    pub fn with_clock(mut self, clock: ClockKind) -> Self {
        self.clock = clock;
        self
    }

    /// The world.
    pub fn world(&self) -> &W {
        &self.world
    }

    /// The world, mutably.
    pub fn world_mut(&mut self) -> &mut W {
        &mut self.world
    }

    /// The last command received.
    pub fn last_command(&self) -> Option<&BackendCommand> {
        self.cmd.as_ref()
    }

    /// The current control mode.
    pub fn mode(&self) -> ControlMode {
        self.mode
    }
}

impl<W: SimWorld> RobotBackend for SimBackend<W> {
    fn name(&self) -> &str {
        &self.name
    }
    fn clock(&self) -> ClockKind {
        self.clock
    }
    fn reset(&mut self, seed: u64) -> Result<RobotState> {
        self.cmd = None;
        self.stopped = false;
        self.world.reset(seed)
    }
    fn state(&mut self) -> Result<RobotState> {
        Ok(self.world.robot_state())
    }
    fn poll_wrench(&mut self) -> Result<Option<WrenchSample>> {
        Ok(self.world.poll_wrench())
    }
    fn send(&mut self, cmd: &BackendCommand) -> Result<()> {
        if !self.stopped {
            self.cmd = Some(cmd.clone());
        }
        Ok(())
    }
    fn set_mode(&mut self, mode: ControlMode) -> Result<()> {
        self.mode = mode;
        Ok(())
    }
    fn stop(&mut self) -> Result<()> {
        let s = self.world.robot_state();
        self.cmd = Some(self.limits.hold(&s.tcp_pose, s.gripper));
        self.stopped = true;
        Ok(())
    }
    fn render(&mut self, view: &str) -> Result<Option<Image>> {
        self.world.render(view)
    }
    fn advance(&mut self, dt: f64) -> Result<()> {
        let h = self.world.dt();
        if h.is_nan() || h <= 0.0 {
            return Err(Error::backend(&self.name, "world step dt must be positive"));
        }
        let n = (dt / h).round().max(1.0) as u64;
        for _ in 0..n {
            let cmd = match &self.cmd {
                Some(c) => c.clone(),
                None => {
                    let s = self.world.robot_state();
                    self.limits.hold(&s.tcp_pose, s.gripper)
                }
            };
            self.world.step(&cmd)?;
        }
        Ok(())
    }
    fn instruction(&self) -> String {
        self.world.instruction()
    }
    fn task_status(&mut self) -> TaskStatus {
        self.world.task_status()
    }
    fn decision_point(&self) -> Option<hire_core::dataset::DecisionPoint> {
        self.world.decision_point()
    }
}
