//! `hire-core`: the types, units, frames and traits every other `hire` crate plugs into.
//!
//! # How it fits together
//! 1. A backend reports [`RobotState`] and 100 Hz [`WrenchSample`]s, kept in a [`WrenchLog`].
//! 2. An [`AuthorityArbiter`] decides from contact evidence whether the [`Reasoner`] (5 Hz,
//!    free space) or the [`Executor`] (50 Hz, contact) commands the robot.
//! 3. The reasoner reads a [`PooledHistory`] made by a [`Resampler`] and encoded by a
//!    [`HistoryEncoder`], and returns an [`ActionChunk`] plus a [`Cce`].
//! 4. The executor returns an [`ImeCommand`] in the chart of an [`InteractionManifold`]; a
//!    [`Projector`] makes it feasible and [`ime_to_hybrid`] embeds it as a [`HybridCommand`].
//! 5. The 1 kHz [`HybridController`] turns the hybrid command into a [`BackendCommand`], which
//!    [`Limits::clamp`] bounds before any backend sees it.
//!
//! Every part is a plugin found by name from TOML ([`registry`], [`config`]), and so is every
//! method that trains them ([`method`]).
//!
//! Units are SI (m, rad, s, N, N·m); every wrench and twist carries its [`Frame`]; poses are
//! `world ← tcp` unless stated otherwise; time is [`Instant`], µs since episode start.

pub mod authority;
pub mod command;
pub mod config;
pub mod dataset;
pub mod error;
pub mod frames;
pub mod hash;
pub mod history;
pub mod method;
pub mod observation;
pub mod policy;
pub mod registry;
#[cfg(any(test, feature = "testing"))]
pub mod testing;
pub mod time;
pub mod train;
pub mod traits;
pub mod wrench_log;

pub use authority::{Authority, Cce, ContactEntry};
pub use command::{
    interpolate_pose, position, Action, ActionChunk, BackendCommand, HoldCause, HybridCommand,
    ImeCommand, Limits,
};
pub use error::{Error, Result};
pub use frames::{Frame, Pose, Selection, Twist, Wrench};
pub use history::PooledHistory;
pub use observation::{Image, Observation, RobotState};
pub use policy::{
    chart_command, hold_command, ime_to_hybrid, Activation, ContextMode, Executor, ExecutorCommand,
    ExecutorInput, ExecutorOutput, ExecutorParts, ManifoldFactory, Policy, Projection,
    ProjectionTick, Projector, Reasoner, ReasonerOutput,
};
pub use time::{Instant, Rate};
pub use traits::{
    AuthorityArbiter, FrictionCone, HistoryEncoder, HistoryTensors, HybridController,
    InteractionManifold, ManifoldConstraints, ProjectionKind, Resampler,
};
pub use wrench_log::{WrenchLog, WrenchSample, DEFAULT_WRENCH_LOG_CAPACITY};

/// Re-exports for the registration macros, so a plugin crate needs only `hire-core`.
#[doc(hidden)]
pub mod __private {
    pub use inventory;
}

pub use candle_core;
pub use candle_nn;
pub use nalgebra;
pub use toml;
