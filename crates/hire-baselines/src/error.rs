//! The one error type of `hire-baselines`.

use hire_core::train::Error as Kit;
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
    /// A tensor operation, a file, a checkpoint or a value failed: the variants every learned
    /// part shares with the training kit ([`hire_core::train::Error`]).
    #[error(transparent)]
    Kit(#[from] Kit),
}

impl Error {
    /// An invalid config value or input ([`Kit::Invalid`]): `message` says why and the fix.
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Kit(Kit::invalid(what, message))
    }

    /// A checkpoint that is missing a part, malformed, or does not match ([`Kit::Checkpoint`]).
    pub fn checkpoint(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Kit(Kit::checkpoint(path, message))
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
        Error::Kit(Kit::Tensor {
            context: "baseline".into(),
            source,
        })
    }
}

impl From<Error> for hire_core::Error {
    fn from(e: Error) -> Self {
        match e {
            Error::Core(c) => *c,
            Error::Isr(i) => (*i).into(),
            Error::Kit(Kit::Tensor { context, source }) => {
                hire_core::Error::Tensor { context, source }
            }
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
        self.map_err(|source| Error::Kit(Kit::tensor(context)(source)))
    }
}
