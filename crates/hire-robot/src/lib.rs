//! `hire-robot`: the cross-rate runtime of HIRE and its robot backends.
//!
//! | loop | rate | what |
//! |---|---|---|
//! | controller | 1 kHz | `HybridController::step`, step limiter, tracking guard, `Limits::clamp`, send |
//! | wrench | 100 Hz | F/T sample → `WrenchLog`, `AuthorityArbiter::update`, sensor checks |
//! | executor | 50 Hz | only while it has authority; CCE latched at onset |
//! | reasoner | 5 Hz | only while it has authority; chunks blended at seams |
//!
//! [`run_episode`] runs one [`hire_core::Policy`] on one [`RobotBackend`] and returns an
//! [`EpisodeRecord`] (stage outcomes, holds, telemetry), in simulated time (deterministic) or
//! on the wall clock (fixed-period loop, reasoner on its own thread).
//!
//! Backends: [`sim::SimBackend`] over any [`sim::SimWorld`] (hire-sim's behind feature `sim`,
//! a spring-wall test double always); `flexiv::FlexivBackend` over the Flexiv RDK v2.x through a
//! C-ABI shim (feature `flexiv`, or `flexiv-test-double` for a C model of the same ABI).

//! # Public API
//! - [`run_episode`]`(&mut Policy, &mut dyn RobotBackend, &RuntimeConfig, seed) -> EpisodeRecord`;
//!   [`run_episode_with_clock`] runs the wall-clock loop on a [`WallClock`] (a scripted one in tests).
//! - [`RuntimeConfig`] (`[runtime]` TOML: [`Rates`], [`Blending`], [`SafetyConfig`], `Limits`,
//!   [`EpisodeConfig`], [`RealtimeConfig`]) with [`RuntimeConfig::from_doc`] and `validate`.
//! - [`RobotBackend`] (state, poll_wrench, send, set_mode, stop, render, advance, task_status,
//!   decision_point), [`TaskMonitor`] for stage outcomes on hardware, [`BackendSpec`] to open a
//!   backend from `sim:<task>` / `spring-wall` / `flexiv:<serial>`.
//! - [`sim::SimWorld`] + [`sim::SimBackend`]; `sim::hire_sim_adapter::hire_sim_backend`
//!   (feature `sim`); [`sim::double::SpringWall`].
//! - [`FaultyBackend`] (dropout, stale, NaN, spike, NaN state) for robustness runs.
//! - [`EpisodeRecord`] (stages, success, metrics, decisions, holds, [`Telemetry`]),
//!   [`EpisodeRecord::write_json`] (atomic), [`EpisodeRecord::stage_summary`].
//!
//! # Limits of this version
//! On the wall clock the executor runs inline on the control thread: an executor step longer
//! than the control period overruns that tick (counted as a deadline miss, and held after
//! `deadline_misses_to_hold` consecutive misses). Camera views are rendered on the control
//! thread at reasoner decisions.

pub mod backend;
pub mod blend;
pub mod config;
pub mod error;
pub mod faults;
pub mod runtime;
pub mod sim;
pub mod spec;
pub mod telemetry;
pub mod tracking;

#[cfg(all(feature = "flexiv", feature = "flexiv-test-double"))]
compile_error!("features `flexiv` and `flexiv-test-double` are exclusive: pick one");

/// The Flexiv RDK backend (feature `flexiv` or `flexiv-test-double`).
#[cfg(any(feature = "flexiv", feature = "flexiv-test-double"))]
pub mod flexiv;

pub use backend::{ClockKind, ControlMode, RobotBackend, StageOutcome, TaskMonitor, TaskStatus};
pub use blend::{ChunkBlender, StepLimiter};
pub use config::{
    Blending, ClockMode, EpisodeConfig, Periods, Rates, RealtimeConfig, RuntimeConfig, SafetyConfig,
};
pub use error::{Error, Result};
pub use faults::{Fault, FaultKind, FaultyBackend};
pub use runtime::{run_episode, run_episode_with_clock, SystemClock, WallClock};
pub use spec::BackendSpec;
pub use telemetry::{
    write_json_atomic, AuthorityInterval, DecisionRecord, EndReason, EpisodeRecord, HoldRecord,
    LoopStats, Telemetry,
};
pub use tracking::TrackingGuard;
