//! The learned Interaction-Manifold Executor (IME): network, targets, loss, training,
//! checkpoints and the 50 Hz [`hire_core::Executor`].
//!
//! # How it works
//! 1. [`dataset::ImeDataset`] turns demonstrations into samples: wrist image, the last
//!    `history_steps` ticks of `H^E` ([`features::phys_features`]), the CCE latched for the
//!    interval, and targets from the expert's commands mapped through the manifold chart
//!    ([`targets::extract_target`]), normalized by the config's physical scales.
//! 2. [`train::train_ime`] fits [`model::ImeNet`] with AdamW on [`loss::ime_loss`] and writes
//!    checkpoints atomically ([`checkpoint`]); an interrupted run resumes from the last one.
//! 3. [`executor::ImeExecutor`] runs at 50 Hz in contact: the GRU over the last
//!    `history_steps` ticks (from a zero state, as in training), the CNN on the wrist view,
//!    FiLM by the latched CCE, and returns the raw `U = (ρ, δ⊥, W_ref, S)` that the runtime
//!    projects with the Clarabel QP; with `release_head`, also a release request learned from
//!    the end of each demonstrated interval.

pub mod checkpoint;
pub mod config;
pub mod dataset;
pub mod executor;
pub mod features;
pub mod loss;
pub mod model;
pub mod targets;
pub mod train;

pub use config::{
    ImeAblation, ImeNetConfig, ImeTrainConfig, LossWeights, RhoReference, VisualEncoder,
};
pub use executor::ImeExecutor;
pub use model::{ImeNet, ImeOutputs};

/// Errors of the IME network side.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// A tensor operation failed.
    #[error("IME network: {0}")]
    Tensor(#[from] candle_core::Error),
    /// A config value is invalid.
    #[error("IME config: {0}")]
    Config(String),
    /// An input does not fit the network (wrong image size, missing data).
    #[error("IME input: {0}")]
    Input(String),
    /// A checkpoint could not be written or read.
    #[error("IME checkpoint {path}: {message}")]
    Checkpoint {
        /// The file or directory.
        path: std::path::PathBuf,
        /// What failed, and how to fix it.
        message: String,
    },
    /// A manifold could not be built for an interval.
    #[error("IME manifold: {0}")]
    Manifold(#[from] hire_core::Error),
}

impl From<NetError> for hire_core::Error {
    fn from(e: NetError) -> Self {
        match e {
            NetError::Manifold(e) => e,
            other => hire_core::Error::invalid("IME executor", other.to_string()),
        }
    }
}

impl From<hire_core::train::Error> for NetError {
    fn from(e: hire_core::train::Error) -> Self {
        use hire_core::train::Error as K;
        match e {
            K::Tensor { source, .. } => NetError::Tensor(source),
            K::Io { path, source } => NetError::Checkpoint {
                path,
                message: format!("cannot access: {source}"),
            },
            K::Checkpoint { path, message } => NetError::Checkpoint { path, message },
            K::Invalid { what, message } => NetError::Input(format!("{what}: {message}")),
        }
    }
}
