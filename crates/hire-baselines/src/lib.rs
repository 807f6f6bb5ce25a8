//! `hire-baselines`: the comparison policies of the HIRE paper, each a registered
//! [`method::BaselineMethod`] assembled from the shared parts of `hire-isr` and `hire-ime`.

pub mod method;

pub use method::{BaselineMethod, Budget, LoadRequest, LoadedPolicy, MethodPlugin, TrainRequest};

#[doc(hidden)]
pub use hire_core::__private::inventory as __inventory;

/// Referenced by `hire_bench::link_plugins` so this crate's plugin registrations are linked in.
pub fn link() {}
