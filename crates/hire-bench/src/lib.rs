//! `hire-bench` as a library: the pieces of the CLI that examples and tests drive from Rust.

/// Make sure every plugin crate is linked, so its `inventory` registrations are present.
///
/// Registration happens at link time; a crate that is a dependency but whose symbols are never
/// referenced may be dropped by the linker. Calling this references each plugin crate.
pub fn link_plugins() {
    hire_ime::link();
    hire_isr::link();
    hire_sim::link();
    hire_baselines::link();
}
