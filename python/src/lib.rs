//! `hire._hire`: the Rust core of the `hire` Python package (python/hire/): hire-sim's three
//! tasks stepped at the executor's 50 Hz rate ([`env::SimEnv`]), hire-sim's scripted experts
//! as policies on them ([`expert::Expert`]), demonstration datasets as NumPy arrays
//! ([`data`]) and hire-ime's manifolds and projection ([`projection`]).
//!
//! Every error is raised in Python as `hire.HireError` (a `ValueError`) carrying the Rust
//! error's message; the GIL is released while Rust steps, renders, records or projects.

pub mod convert;
pub mod data;
pub mod env;
pub mod expert;
pub mod projection;

use pyo3::prelude::*;

pyo3::create_exception!(
    _hire,
    HireError,
    pyo3::exceptions::PyValueError,
    "An error from hire's Rust core; the message is the Rust error's."
);

/// A `HireError` carrying `e`'s message.
pub(crate) fn err(e: impl std::fmt::Display) -> PyErr {
    HireError::new_err(e.to_string())
}

#[pymodule]
fn _hire(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // Link the crates whose plugins (manifolds, controllers, arbiters) register at link time.
    hire_sim::link();
    hire_ime::link();
    m.add("HireError", m.py().get_type::<HireError>())?;
    m.add_class::<env::SimEnv>()?;
    m.add_class::<expert::Expert>()?;
    m.add_class::<projection::Manifold>()?;
    m.add_function(wrap_pyfunction!(projection::project, m)?)?;
    m.add_function(wrap_pyfunction!(projection::qp_config, m)?)?;
    m.add_function(wrap_pyfunction!(data::load_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(data::record_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(expert::run_expert_episode, m)?)?;
    m.add("CONTROL_DT", env::CONTROL_DT)?;
    m.add("WINDOW_S", env::WINDOW_S)?;
    m.add("HISTORY_RATE_HZ", env::HISTORY_RATE_HZ)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
