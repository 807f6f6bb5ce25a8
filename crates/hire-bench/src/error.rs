//! The one error type of the `hire-bench` library.

use std::path::PathBuf;

/// Errors of the experiment machinery: configs, the matrix, result files, reports.
///
/// Each variant names what a user needs to fix the problem: the file, the cell, the missing part.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A config or plugin error from `hire-core` (names file and key).
    #[error(transparent)]
    Core(#[from] hire_core::Error),
    /// A file or directory could not be read or written.
    #[error("{action} {path}: {source}")]
    Io {
        action: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A result file is not valid JSON of the expected shape.
    #[error("{path}: not a valid {what}: {source}")]
    Json {
        path: PathBuf,
        what: &'static str,
        #[source]
        source: serde_json::Error,
    },
    /// A config is well-formed TOML but says something inconsistent.
    #[error("{file}: {message}")]
    Config { file: String, message: String },
    /// A `--shard` value or shard environment variable is malformed.
    #[error("invalid shard `{spec}`: {message}")]
    Shard { spec: String, message: String },
    /// A part of the pipeline this build does not provide yet.
    #[error(
        "`{step}` needs {part}, which this build does not provide yet ({detail}). \
         `matrix --runner synthetic`, `merge`, `report` and `plugins` work without it."
    )]
    Missing {
        step: &'static str,
        part: &'static str,
        detail: String,
    },
    /// A pipeline step (demos, training, evaluation) failed in one of the library crates.
    #[error("{step}: {message}")]
    Step {
        /// Which step (`demos`, `train ISR`, `train IME`, `eval`).
        step: &'static str,
        /// What failed, from the crate that failed.
        message: String,
    },
    /// A cell's runner returned an error.
    #[error("cell {cell}: {message}")]
    Cell { cell: String, message: String },
    /// Two result files for the same cell disagree, or a results dir mixes experiments.
    #[error("{message}")]
    Conflict { message: String },
    /// A plot could not be drawn.
    #[error("plot {path}: {message}")]
    Plot { path: PathBuf, message: String },
    /// Anything else the user asked for that cannot be done, with the reason.
    #[error("{0}")]
    Invalid(String),
}

impl Error {
    /// An I/O error on `path` while doing `action` (e.g. "cannot write").
    pub fn io(action: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            action,
            path: path.into(),
            source,
        }
    }
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
