//! `hire-baselines`: the comparison policies of the HIRE paper, each a registered
//! [`hire_core::method::Method`] assembled from the shared parts of `hire-isr` and `hire-ime`.
//!
//! | method | module | force input | fusion point |
//! |---|---|---|---|
//! | `vision-only` | [`isr_family`] | none | — |
//! | `naive-force` | [`isr_family`] | current wrench | state token |
//! | `ta-vla` | [`isr_family`] | 10 frames over 2 s | prefix tokens |
//! | `forcevla` | [`forcevla`] | current wrench | MoE after the prefix, added to the expert |
//! | `fm-vla` | [`fm_vla`] | 20 s through a pretrained VAE + state history | action-expert tokens |
//! | `rdp` | [`rdp`] | current wrench | fast GRU decoder of the slow latent chunk (every tick) |
//! | `force-policy` | [`force_policy`] | 2 s history, min–max normalized | 50 Hz local policy in contact |
//!
//! Every method trains on the same demos with the same [`Budget`] and the same backbone and
//! action-expert sizes as HIRE's ISR ([`common`]); the crate README has the full table.

pub mod common;
pub mod error;
pub mod fm_vla;
pub mod force_policy;
pub mod forcevla;
pub mod isr_family;
pub mod method;
pub mod rdp;
#[cfg(test)]
mod train_probe;

pub use error::{Error, Result};
/// Register a method: [`hire_core::register_method!`], re-exported for the baselines.
pub use hire_core::register_method;
pub use method::{BaselineMethod, Budget, LoadRequest, LoadedPolicy, MethodPlugin, TrainRequest};

#[doc(hidden)]
pub use hire_core::__private::inventory as __inventory;

/// Referenced by `hire_bench::link_plugins` so this crate's plugin registrations are linked in.
pub fn link() {}
