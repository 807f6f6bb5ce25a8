//! The method registry, as the baselines use it: [`hire_core::method`] re-exported.
//!
//! A baseline is registered by its `[policy.reasoner] type` (`ta-vla`, `rdp-slow`, ...) with
//! [`register_method!`](crate::register_method), exactly as HIRE is (`isr`, in
//! `hire_ime::method`). The pipeline (`hire-bench`) hands it the method's `[policy.*]` parts,
//! the task, the demonstrations and the training budget; the baseline trains every network it
//! needs (with the same budget as HIRE) and checkpoints under the given dir; `load` rebuilds
//! the trained [`LoadedPolicy`] from that dir.

pub use hire_core::method::{
    Budget, LoadRequest, LoadedPolicy, Method, Method as BaselineMethod, MethodPlugin, Parts,
    TrainRequest,
};
