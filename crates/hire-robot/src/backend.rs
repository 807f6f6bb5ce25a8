//! [`RobotBackend`]: the one boundary to a robot, simulated or real.
//!
//! The runtime calls, per 1 kHz control tick: [`RobotBackend::state`], every 10 ms
//! [`RobotBackend::poll_wrench`], then [`RobotBackend::send`] with a command already clamped to
//! `Limits`, then [`RobotBackend::advance`] (one control period: a simulator steps its physics,
//! hardware does nothing because time passes by itself).
//!
//! Conventions: poses are `world ← tcp` (m); twists in [`hire_core::Frame::World`]; the sensed
//! external wrench in [`hire_core::Frame::Tcp`] (N, N·m), *as sensed* (the reaction the
//! environment applies to the tool); `BackendCommand::wrench_target` is the wrench *exerted on the
//! environment* in the force-control frame, so a backend whose hardware wants the sensed
//! convention (Flexiv) negates it. Times are episode time ([`Instant`], µs since `reset`).

use crate::Result;
use hire_core::dataset::DecisionPoint;
use hire_core::{BackendCommand, Image, Instant, RobotState, WrenchSample};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Which clock a backend runs on by nature.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClockKind {
    /// Time advances only in [`RobotBackend::advance`] (simulators, test doubles).
    Simulated,
    /// Time advances by itself (hardware).
    Wall,
}

/// The robot's control mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlMode {
    /// Hold position, accept no motion commands.
    Idle,
    /// Cartesian motion–force control (Flexiv `NRT_CARTESIAN_MOTION_FORCE`, or
    /// `RT_CARTESIAN_MOTION_FORCE` when `realtime`).
    MotionForce {
        /// 1 kHz streaming (RT) instead of discrete NRT commands.
        realtime: bool,
    },
}

pub use hire_core::dataset::StageOutcome;

/// What the task knows at a tick: stage outcomes so far and whether the episode is over.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct TaskStatus {
    /// Stage outcomes in task order.
    pub stages: Vec<StageOutcome>,
    /// The episode is over (success or unrecoverable failure).
    pub done: bool,
    /// Overall success, if the task has decided.
    pub success: Option<bool>,
    /// Task metrics so far (e.g. latch precision), SI units or % as named.
    #[serde(default)]
    pub metrics: BTreeMap<String, f64>,
}

/// The hook through which stage outcomes reach the episode record: a simulated task implements
/// it inside its world; on hardware a user supplies one (a vision check, an operator's input).
pub trait TaskMonitor: Send {
    /// Observe one control tick; return the status so far.
    fn update(&mut self, t: Instant, state: &RobotState, cmd: &BackendCommand) -> TaskStatus;
}

/// A robot the runtime can drive.
pub trait RobotBackend: Send {
    /// Name for reports (`sim:<task>`, `flexiv:<serial>`).
    fn name(&self) -> &str;
    /// The backend's natural clock.
    fn clock(&self) -> ClockKind;
    /// Start an episode (a simulator re-seeds and rebuilds its scene); returns the initial state
    /// at `t = 0`.
    fn reset(&mut self, seed: u64) -> Result<RobotState>;
    /// The latest measured state.
    fn state(&mut self) -> Result<RobotState>;
    /// The next F/T sample not yet returned, oldest first (`None` when there is none). The
    /// runtime drains this every wrench period; a backend that keeps only its newest sample
    /// (hardware) returns it once. A sample is in [`hire_core::Frame::Tcp`], as sensed.
    fn poll_wrench(&mut self) -> Result<Option<WrenchSample>>;
    /// Send one command (already clamped to `Limits` by the runtime).
    fn send(&mut self, cmd: &BackendCommand) -> Result<()>;
    /// Switch the control mode.
    fn set_mode(&mut self, mode: ControlMode) -> Result<()>;
    /// Stop motion now (end of episode or after a safe hold).
    fn stop(&mut self) -> Result<()>;
    /// Render a camera view by name; `None` if the backend has no such view.
    fn render(&mut self, view: &str) -> Result<Option<Image>>;
    /// Let `dt` seconds pass: a simulator steps its physics with the last command; hardware
    /// does nothing (the default).
    fn advance(&mut self, dt: f64) -> Result<()> {
        let _ = dt;
        Ok(())
    }
    /// The task's instruction (empty if none).
    fn instruction(&self) -> String {
        String::new()
    }
    /// Stage outcomes so far (see [`TaskMonitor`]); the default knows no task.
    fn task_status(&mut self) -> TaskStatus {
        TaskStatus::default()
    }
    /// If the robot is now at one of the task's visually aliased decision states, its ground
    /// truth (simulators only; the runtime records the policy's decoded choice there).
    fn decision_point(&self) -> Option<DecisionPoint> {
        None
    }
}

/// Inside `impl RobotBackend for W`, forwards the listed [`RobotBackend`] methods to the
/// wrapped backend in field `inner`, for wrappers that change only some calls:
///
/// ```
/// use hire_core::BackendCommand;
/// use hire_robot::RobotBackend;
/// /// Counts the commands it passes on.
/// struct Counting<B> {
///     inner: B,
///     sent: usize,
/// }
/// impl<B: RobotBackend> RobotBackend for Counting<B> {
///     hire_robot::forward_backend!(inner: name, clock, reset, state, poll_wrench, set_mode,
///         stop, render, advance, instruction, task_status, decision_point);
///     fn send(&mut self, cmd: &BackendCommand) -> hire_robot::Result<()> {
///         self.sent += 1;
///         self.inner.send(cmd)
///     }
/// }
/// ```
///
/// Only the listed methods are forwarded: a method with a default that is not listed
/// (`advance`, `instruction`, `task_status`, `decision_point`) keeps the default.
#[macro_export]
macro_rules! forward_backend {
    ($inner:ident : $($method:ident),+ $(,)?) => {
        $($crate::forward_backend!(@one $inner $method);)+
    };
    (@one $inner:ident name) => {
        fn name(&self) -> &str {
            self.$inner.name()
        }
    };
    (@one $inner:ident clock) => {
        fn clock(&self) -> $crate::ClockKind {
            self.$inner.clock()
        }
    };
    (@one $inner:ident reset) => {
        fn reset(&mut self, seed: u64) -> $crate::Result<::hire_core::RobotState> {
            self.$inner.reset(seed)
        }
    };
    (@one $inner:ident state) => {
        fn state(&mut self) -> $crate::Result<::hire_core::RobotState> {
            self.$inner.state()
        }
    };
    (@one $inner:ident poll_wrench) => {
        fn poll_wrench(&mut self) -> $crate::Result<Option<::hire_core::WrenchSample>> {
            self.$inner.poll_wrench()
        }
    };
    (@one $inner:ident send) => {
        fn send(&mut self, cmd: &::hire_core::BackendCommand) -> $crate::Result<()> {
            self.$inner.send(cmd)
        }
    };
    (@one $inner:ident set_mode) => {
        fn set_mode(&mut self, mode: $crate::ControlMode) -> $crate::Result<()> {
            self.$inner.set_mode(mode)
        }
    };
    (@one $inner:ident stop) => {
        fn stop(&mut self) -> $crate::Result<()> {
            self.$inner.stop()
        }
    };
    (@one $inner:ident render) => {
        fn render(&mut self, view: &str) -> $crate::Result<Option<::hire_core::Image>> {
            self.$inner.render(view)
        }
    };
    (@one $inner:ident advance) => {
        fn advance(&mut self, dt: f64) -> $crate::Result<()> {
            self.$inner.advance(dt)
        }
    };
    (@one $inner:ident instruction) => {
        fn instruction(&self) -> String {
            self.$inner.instruction()
        }
    };
    (@one $inner:ident task_status) => {
        fn task_status(&mut self) -> $crate::TaskStatus {
            self.$inner.task_status()
        }
    };
    (@one $inner:ident decision_point) => {
        fn decision_point(&self) -> Option<::hire_core::dataset::DecisionPoint> {
            self.$inner.decision_point()
        }
    };
}

impl<B: RobotBackend + ?Sized> RobotBackend for Box<B> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn clock(&self) -> ClockKind {
        (**self).clock()
    }
    fn reset(&mut self, seed: u64) -> Result<RobotState> {
        (**self).reset(seed)
    }
    fn state(&mut self) -> Result<RobotState> {
        (**self).state()
    }
    fn poll_wrench(&mut self) -> Result<Option<WrenchSample>> {
        (**self).poll_wrench()
    }
    fn send(&mut self, cmd: &BackendCommand) -> Result<()> {
        (**self).send(cmd)
    }
    fn set_mode(&mut self, mode: ControlMode) -> Result<()> {
        (**self).set_mode(mode)
    }
    fn stop(&mut self) -> Result<()> {
        (**self).stop()
    }
    fn render(&mut self, view: &str) -> Result<Option<Image>> {
        (**self).render(view)
    }
    fn advance(&mut self, dt: f64) -> Result<()> {
        (**self).advance(dt)
    }
    fn instruction(&self) -> String {
        (**self).instruction()
    }
    fn task_status(&mut self) -> TaskStatus {
        (**self).task_status()
    }
    fn decision_point(&self) -> Option<DecisionPoint> {
        (**self).decision_point()
    }
}
