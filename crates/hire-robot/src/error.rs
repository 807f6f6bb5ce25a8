//! The one error type of `hire-robot`.

use std::path::PathBuf;

/// Errors of the runtime and the backends.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An error from a hire-core type or a policy part.
    #[error(transparent)]
    Core(#[from] hire_core::Error),
    /// The runtime config is inconsistent.
    #[error("invalid runtime config `{key}`: {message}")]
    Config {
        /// The offending key (dotted path inside `[runtime]`).
        key: String,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A backend failed (connection, command rejected, simulation error).
    #[error("backend `{backend}`: {message}")]
    Backend {
        /// The backend's name.
        backend: String,
        /// What failed.
        message: String,
    },
    /// The Flexiv RDK (through the shim) raised an exception.
    #[error("Flexiv RDK call `{call}` failed ({kind}): {message}")]
    Flexiv {
        /// The shim function that failed.
        call: &'static str,
        /// The C++ exception class (`invalid_argument`, `logic_error`, `runtime_error`, ...).
        kind: &'static str,
        /// The exception's `what()`.
        message: String,
    },
    /// The reasoner thread died or hung up.
    #[error("reasoner thread: {0}")]
    Thread(String),
    /// Writing an episode record failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Serializing an episode record failed.
    #[error("cannot serialize episode record: {0}")]
    Json(#[from] serde_json::Error),
}

impl Error {
    /// Shorthand for [`Error::Backend`].
    pub fn backend(backend: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Backend {
            backend: backend.into(),
            message: message.into(),
        }
    }

    /// Shorthand for [`Error::Config`].
    pub fn config(key: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Config {
            key: key.into(),
            message: message.into(),
        }
    }
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
