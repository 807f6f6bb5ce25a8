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
//! The learned IME network (wrist CNN + GRU + FiLM heads) is a separate module of this crate
//! (`network`, its own issue); everything here is plain math with no model weights.
//!
//! Registered plugins: manifolds `surface`, `insertion`, `rotation`, `cartesian`; controllers
//! `selection-hybrid`, `impedance`; arbiters `contact-hysteresis`, `always-reasoner`,
//! `always-both`.
//!
//! Units are SI (m, rad, s, N, N·m); poses are world ← tcp; wrenches in a task frame are the
//! wrench *exerted on the environment*.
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
pub mod projection;

pub use arbiter::{AlwaysBoth, AlwaysReasoner, ContactHysteresis, HysteresisParams};
pub use controller::{Impedance, ImpedanceParams, SelectionHybrid, SelectionHybridParams};
pub use error::{Error, Result};
pub use manifolds::{Cartesian, Insertion, Rotation, Surface};
pub use projection::{projector_for, BoxProjector, QpConfig, QpProjector};

/// Referenced by `hire_bench::link_plugins` so this crate's plugin registrations are linked in.
pub fn link() {}
