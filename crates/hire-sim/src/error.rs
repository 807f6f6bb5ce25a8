//! The one error type of `hire-sim`.

use std::path::PathBuf;

/// Errors raised by the simulator, its experts and the dataset writer/reader.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A configuration value is out of range.
    #[error("invalid sim config `{key}`: {message}")]
    Config { key: String, message: String },
    /// A sim overlay file is malformed or a value is outside its documented range.
    #[error("invalid sim overlay {file}, key `{key}`: {message}")]
    Overlay {
        file: String,
        key: String,
        message: String,
    },
    /// An unknown task name.
    #[error("unknown task `{0}`; known tasks: transparent, connector, latch")]
    UnknownTask(String),
    /// File I/O failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// JSON (de)serialization failed.
    #[error("JSON error in {path}: {source}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    /// safetensors (de)serialization failed.
    #[error("safetensors error in {path}: {message}")]
    Safetensors { path: PathBuf, message: String },
    /// A dataset file is inconsistent (missing tensor, wrong shape).
    #[error("corrupt dataset {path}: {message}")]
    Corrupt { path: PathBuf, message: String },
}

impl SimError {
    /// Shorthand for [`SimError::Config`].
    pub fn config(key: impl Into<String>, message: impl Into<String>) -> Self {
        SimError::Config {
            key: key.into(),
            message: message.into(),
        }
    }
}

/// `Result` with [`SimError`].
pub type Result<T, E = SimError> = std::result::Result<T, E>;
