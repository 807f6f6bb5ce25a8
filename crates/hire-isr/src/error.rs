//! The one error type of `hire-isr`.

use hire_core::train::Error as Kit;
use std::path::PathBuf;

/// Errors raised while building, training, saving, loading or running the ISR.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An error from `hire-core` (config, registry, invalid value).
    #[error(transparent)]
    Core(#[from] hire_core::Error),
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

impl From<candle_core::Error> for Error {
    fn from(source: candle_core::Error) -> Self {
        Error::Kit(Kit::Tensor {
            context: "isr".into(),
            source,
        })
    }
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Attach a context string to a candle result.
pub(crate) trait TensorContext<T> {
    fn ctx(self, context: &str) -> Result<T>;
}

impl<T> TensorContext<T> for candle_core::Result<T> {
    fn ctx(self, context: &str) -> Result<T> {
        self.map_err(|source| Error::Kit(Kit::tensor(context)(source)))
    }
}

impl From<Error> for hire_core::Error {
    fn from(e: Error) -> Self {
        match e {
            Error::Core(c) => c,
            Error::Kit(Kit::Tensor { context, source }) => {
                hire_core::Error::Tensor { context, source }
            }
            other => hire_core::Error::invalid("isr", other.to_string()),
        }
    }
}
