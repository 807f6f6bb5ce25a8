//! hire-isr — under construction; see the crate description.

/// Referenced by `hire_bench::link_plugins` so this crate's plugin registrations are linked in.
pub fn link() {}
