//! `hire-sim`: rapier3d scenes of the three visually aliased contact tasks (docs/tasks.md), with
//! an emulated Flexiv motion–force controller, a 6-axis F/T sensor, ray-cast cameras, scripted
//! experts, datasets and metrics.
//!
//! # The stepping API (what `hire-robot`'s `sim` backend drives)
//!
//! ```no_run
//! use hire_sim::{Sim, SimConfig, TaskKind, View};
//! use hire_core::Limits;
//! let mut sim = Sim::new(TaskKind::Latch, 7, SimConfig::default()).unwrap();
//! let limits = Limits::default();
//! while !sim.done() {
//!     let state = sim.robot_state();                 // TCP pose/twist (world), wrench (TCP)
//!     let cmd = limits.hold(&state.tcp_pose, 0.0);   // any hire_core::BackendCommand
//!     sim.step(&cmd);                                // one 1 ms physics step
//!     if let Some(sample) = sim.poll_wrench() {      // a new 100 Hz F/T sample (TCP frame)
//!         let _ = sample;
//!     }
//!     # break;
//! }
//! let img = sim.render(View::Wrist);                 // 48×48×2: depth (m), intensity
//! let obs = sim.observation();                       // the task's views + state + wrench
//! let stages = sim.stage_outcomes();                 // Vec<StageOutcome>
//! let metrics = sim.metrics();                       // e.g. latch precision metrics
//! # let _ = (img, obs, stages, metrics);
//! ```
//!
//! - [`Sim::new`]`(task, seed, config)`, [`Sim::reset`]`(seed)`: deterministic by seed.
//! - [`Sim::step`]`(&BackendCommand)`: one physics step of `config.physics.dt` (1 ms). The
//!   emulated arm executes the command as the Flexiv NRT_CARTESIAN_MOTION_FORCE mode does
//!   ([`controller`]); a non-finite command becomes a hold.
//! - [`Sim::robot_state`], [`Sim::poll_wrench`], [`Sim::render`], [`Sim::observation`],
//!   [`Sim::stage_outcomes`], [`Sim::current_stage`], [`Sim::metrics`], [`Sim::done`],
//!   [`Sim::failure`], [`Sim::decision_point`] (ground truth of aliased states),
//!   [`Sim::truth`] (privileged state, experts and tests only).
//!
//! Units SI; world frame z up with the work surface at z = 0; poses world ← tcp with the tool
//! z axis pointing at the work; wrenches from the sensor are what the environment exerts on
//! the tool, in the TCP frame, about the TCP (see [`sensor`]) — the Flexiv RDK convention —
//! while `BackendCommand::wrench_target` is what the tool exerts on the environment
//! (hire-core convention): a steady `wrench_target` of −3 N along world z (pressing down) reads
//! +3 N world-up at the sensor.
//!
//! # Modules
//! - [`sim`]: [`Sim`], the stepping API; [`tasks`]: the three scenes (stages, success,
//!   horizon, metrics, aliased decision points, unseen variations); [`controller`]: the
//!   emulated arm; [`sensor`]: the F/T sensor; [`camera`]: ray-cast rendering.
//! - [`expert`]: scripted experts driven through a caller-supplied
//!   [`hire_core::AuthorityArbiter`] and [`hire_core::HybridController`] ([`testing`] has
//!   minimal ones); [`expert::run_episode`] records a [`hire_core::dataset::Episode`].
//! - [`dataset`]: parallel, deterministic generation and safetensors + JSON storage
//!   ([`dataset::write_dataset`], [`dataset::read_dataset`], [`dataset::read_episode`]).
//! - [`signatures`]: latch wrench decomposition (paper Fig. 5); [`aliasing`]: pixel
//!   differences of aliased vs same-action pairs.
//!
//! # Timings and sizes (release, this 2-core machine, shared)
//! Physics only, 1 simulated s: transparent 9.9 ms, connector 3.9 ms, latch 15.3 ms (one
//! core). Full expert episodes with the 5 Hz views and 10 Hz executor wrist images on one core:
//! transparent 46×, connector 97×, latch 34× real time (`cargo bench -p hire-sim`).

pub mod aliasing;
pub mod camera;
pub mod config;
pub mod controller;
pub mod convert;
pub mod dataset;
pub mod error;
pub mod expert;
pub mod overlay;
pub mod probe;
pub mod ridge;
pub mod sensor;
pub mod signatures;
pub mod sim;
pub mod tasks;
pub mod testing;

pub use config::{
    CameraConfig, ControllerConfig, PhysicsConfig, SensorConfig, SensorFaults, SimConfig, Variation,
};
pub use error::{Result, SimError};
pub use overlay::SceneOverlay;
pub use sim::{Sim, View};
pub use tasks::{TaskKind, Truth};

/// Referenced by `hire_bench::link_plugins` so this crate's plugin registrations are linked in.
pub fn link() {}
