//! `hire-robot`: the cross-rate runtime of HIRE and its robot backends.
//!
//! | loop | rate | what |
//! |---|---|---|
//! | controller | 1 kHz | `HybridController::step`, step limiter, `Limits::clamp`, send |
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

pub mod backend;
pub mod blend;
pub mod config;
pub mod error;
pub mod faults;
pub mod runtime;
pub mod sim;
pub mod spec;
pub mod telemetry;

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
pub use runtime::run_episode;
pub use spec::BackendSpec;
pub use telemetry::{
    write_json_atomic, AuthorityInterval, DecisionRecord, EndReason, EpisodeRecord, HoldRecord,
    LoopStats, Telemetry,
};
