//! The one error type of `hire-baselines`.

use std::path::PathBuf;

/// Errors raised while configuring, training, saving, loading or running a baseline.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An error from `hire-core` (config, registry, invalid value), boxed (it is large).
    #[error(transparent)]
    Core(Box<hire_core::Error>),
    /// An error from the shared ISR parts (`hire-isr`), boxed.
    #[error(transparent)]
    Isr(Box<hire_isr::Error>),
    /// A tensor operation failed.
    #[error("tensor error in {context}: {source}")]
    Tensor {
        /// What was being computed.
        context: String,
        /// The candle error.
        #[source]
        source: candle_core::Error,
    },
    /// A file could not be read or written.
    #[error("cannot access {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A checkpoint is missing a part, is malformed, or does not match the expected config.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The checkpoint file or directory.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A config value or an input is invalid.
    #[error("invalid {what}: {message}")]
    Invalid {
        /// What is invalid.
        what: String,
        /// Why, and how to fix it.
        message: String,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            message: message.into(),
        }
    }

    /// Shorthand for [`Error::Checkpoint`].
    pub fn checkpoint(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Checkpoint {
            path: path.into(),
            message: message.into(),
        }
    }
}

impl From<hire_core::Error> for Error {
    fn from(e: hire_core::Error) -> Self {
        Error::Core(Box::new(e))
    }
}

impl From<hire_isr::Error> for Error {
    fn from(e: hire_isr::Error) -> Self {
        Error::Isr(Box::new(e))
    }
}

impl From<candle_core::Error> for Error {
    fn from(source: candle_core::Error) -> Self {
        Error::Tensor {
            context: "baseline".into(),
            source,
        }
    }
}

impl From<Error> for hire_core::Error {
    fn from(e: Error) -> Self {
        match e {
            Error::Core(c) => *c,
            Error::Isr(i) => (*i).into(),
            Error::Tensor { context, source } => hire_core::Error::Tensor { context, source },
            other => hire_core::Error::invalid("baseline", other.to_string()),
        }
    }
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Attach a context string to a candle result.
pub trait TensorContext<T> {
    /// Wrap the error with `context`.
    fn ctx(self, context: &str) -> Result<T>;
}

impl<T> TensorContext<T> for candle_core::Result<T> {
    fn ctx(self, context: &str) -> Result<T> {
        self.map_err(|source| Error::Tensor {
            context: context.into(),
            source,
        })
    }
}

impl From<hire_core::train::Error> for Error {
    fn from(e: hire_core::train::Error) -> Self {
        use hire_core::train::Error as K;
        match e {
            K::Tensor { context, source } => Error::Tensor { context, source },
            K::Io { path, source } => Error::Io { path, source },
            K::Checkpoint { path, message } => Error::Checkpoint { path, message },
            K::Invalid { what, message } => Error::Invalid { what, message },
        }
    }
}
