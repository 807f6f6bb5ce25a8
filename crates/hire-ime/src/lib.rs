//! `hire-ime`: the execution math of HIRE's Interaction-Manifold Executor.
//!
//! # How it fits together
//! 1. At contact onset a [`manifolds`] plugin is instantiated from the [`ContactEntry`]
//!    (entry pose + onset wrench trace) and typed TOML parameters, or from geometry fitted to
//!    demonstrations ([`fit`]).
//! 2. Every executor tick (50 Hz) the raw command `U_nn = (ρ, δ⊥, W_ref, S)` is made feasible
//!    by a [`projection`] ([`projection::QpProjector`] with Clarabel, or the box clamp of the
//!    `cartesian` ablation) and embedded as a `HybridCommand` (`hire_core::ime_to_hybrid`).
//! 3. The 1 kHz [`controller`] turns the hybrid command into the `BackendCommand` the arm's
//!    own motion–force controller executes.
//! 4. The [`arbiter`] decides from contact evidence who commands the robot.
//!
//! The learned IME network (wrist CNN + GRU + FiLM heads, targets, training, the 50 Hz
//! executor) is [`network`]; [`method`] registers HIRE itself (ISR + IME) as the method of
//! reasoner type `isr`. Everything else here is plain math with no model weights.
//!
//! Registered plugins: manifolds `surface`, `insertion`, `rotation`, `cartesian`; controllers
//! `selection-hybrid`, `impedance`; arbiters `contact-hysteresis`, `always-reasoner`,
//! `always-both`; the method `isr` (HIRE).
//!
//! Units are SI (m, rad, s, N, N·m); poses are world ← tcp; wrenches in a task frame are the
//! wrench *exerted on the environment*.
//!
//! # One executor tick, end to end
//! ```
//! use hire_core::config::PartConfig;
//! use hire_core::registry::ManifoldPlugin;
//! use hire_core::*;
//! use hire_ime::{projector_for, QpConfig, SelectionHybrid, SelectionHybridParams};
//! use nalgebra::{DVector, Isometry3, Vector3, Vector6};
//!
//! // Contact onset on a table: the TCP points down, the sensed reaction pushes up.
//! let pose = Isometry3::new(Vector3::new(0.4, 0.0, 0.1), Vector3::new(std::f64::consts::PI, 0.0, 0.0));
//! let up_in_tcp = pose.rotation.inverse() * Vector3::new(0.0, 0.0, 2.5);
//! let entry = ContactEntry {
//!     t: Instant::from_micros(1_000_000),
//!     tcp_pose: pose,
//!     trace: vec![WrenchSample { t: Instant::from_micros(990_000),
//!                                wrench: Wrench::new(Frame::Tcp, up_in_tcp, Vector3::zeros()) }],
//! };
//! let manifold = ManifoldPlugin::build(&PartConfig::parse("type = \"surface\"").unwrap(), &entry).unwrap();
//! let mut projector = projector_for(manifold.as_ref(), &QpConfig::default());
//! projector.begin(&chart_command(manifold.as_ref(), &entry.tcp_pose));
//!
//! // The network asks to unload 5 mm at once and press 3 N: the rate limit allows 1 mm.
//! let limits = Limits::default();
//! let raw = ImeCommand { rho: 0.005, delta_perp: DVector::zeros(2),
//!                        w_ref: Vector6::new(0.0, 0.0, 3.0, 0.0, 0.0, 0.0),
//!                        s: [false, false, true, false, false, false] };
//! let cmd = projector.project(&raw, manifold.as_ref(), &limits, None, 0.02).command;
//! assert!((cmd.rho - limits.max_rho_rate * 0.02).abs() < 1e-9);
//!
//! let hybrid = ime_to_hybrid(&cmd, manifold.as_ref(), 1.0);
//! let mut controller = SelectionHybrid::new(SelectionHybridParams::default(), limits.clone()).unwrap();
//! let sent = controller.step(&hybrid, &RobotState::at_rest(entry.t, entry.tcp_pose), 1e-3);
//! assert!(limits.admits(&sent) && sent.force_axes[2]);
//! ```
//!
//! [`ContactEntry`]: hire_core::ContactEntry

pub mod arbiter;
#[doc(hidden)]
pub mod bench_support;
pub mod controller;
pub mod error;
pub mod fit;
mod geometry;
pub mod manifolds;
pub mod method;
pub mod network;
pub mod projection;

pub use arbiter::{AlwaysBoth, AlwaysReasoner, ContactHysteresis, HysteresisParams};
pub use controller::{Impedance, ImpedanceParams, SelectionHybrid, SelectionHybridParams};
pub use error::{Error, Result};
pub use manifolds::{Cartesian, Insertion, Rotation, Surface};
pub use projection::{projector_for, BoxProjector, ManifoldProjector, QpConfig, QpProjector};

/// Referenced by `hire_bench::link_plugins` so this crate's plugin registrations are linked in.
pub fn link() {}
