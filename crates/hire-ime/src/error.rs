//! The one error type of `hire-ime`.

/// Errors raised by manifold construction, fitting and configuration.
///
/// Every variant says what was wrong and, where it helps, how to fix it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// Too few samples for a fit.
    #[error("{what}: got {got} samples, need at least {need}")]
    TooFewSamples {
        /// Which fit.
        what: &'static str,
        /// How many samples were given.
        got: usize,
        /// How many are needed.
        need: usize,
    },
    /// The samples do not determine the geometry (collinear, coincident, no motion, ...).
    #[error("{what}: degenerate input: {detail}")]
    Degenerate {
        /// Which fit or construction.
        what: &'static str,
        /// Why.
        detail: String,
    },
    /// A parameter is outside its allowed range.
    #[error("invalid {what}: {message}")]
    Invalid {
        /// The parameter.
        what: String,
        /// What is allowed.
        message: String,
    },
    /// A numerical routine failed (SVD did not converge, non-finite data).
    #[error("{what}: numerical failure: {detail}")]
    Numerical {
        /// Which routine.
        what: &'static str,
        /// Why.
        detail: String,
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

    /// Shorthand for [`Error::Degenerate`].
    pub fn degenerate(what: &'static str, detail: impl Into<String>) -> Self {
        Error::Degenerate {
            what,
            detail: detail.into(),
        }
    }
}

impl From<Error> for hire_core::Error {
    fn from(e: Error) -> Self {
        let what = match &e {
            Error::TooFewSamples { what, .. }
            | Error::Degenerate { what, .. }
            | Error::Numerical { what, .. } => (*what).to_string(),
            Error::Invalid { what, .. } => what.clone(),
        };
        hire_core::Error::invalid(what, e.to_string())
    }
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
