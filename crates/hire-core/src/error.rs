//! The one error type of `hire-core`.

use std::path::PathBuf;

/// Errors raised by core types, the registry and config loading.
///
/// Every variant carries the context a user needs to fix the problem: the file, the key path,
/// what was expected, or the names that would have been accepted.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A config file could not be read.
    #[error("cannot read config file {path}: {source}")]
    ConfigIo {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A config file is not valid TOML.
    #[error("{file}: invalid TOML: {message}")]
    ConfigSyntax { file: String, message: String },
    /// A key has the wrong type, is missing, or is not allowed.
    #[error("{file}: key `{key}`: {message}")]
    ConfigKey {
        file: String,
        key: String,
        message: String,
    },
    /// A config names a plugin that is not registered.
    #[error("{0}")]
    UnknownPlugin(Box<UnknownPlugin>),
    /// Two plugins were registered under one name for the same trait.
    #[error("two {kind} plugins are registered as `{name}`: rename one of them")]
    DuplicatePlugin { kind: &'static str, name: String },
    /// A value is outside its allowed range (a config value, a limit, a dimension).
    #[error("invalid {what}: {message}")]
    Invalid { what: String, message: String },
    /// A tensor operation failed (shape mismatch, device error).
    #[error("tensor error in {context}: {source}")]
    Tensor {
        context: String,
        #[source]
        source: candle_core::Error,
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

    /// Wrap a candle error with the name of the operation that failed.
    pub fn tensor(context: impl Into<String>, source: candle_core::Error) -> Self {
        Error::Tensor {
            context: context.into(),
            source,
        }
    }
}

/// Details of [`Error::UnknownPlugin`]: where the name was found and what would be accepted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{file}: key `{key}`: unknown {kind} type `{name}`; registered {kind} types: {known}. \
     Fix the name, or register the plugin with `hire_core::register_{macro_kind}!` in a crate that is linked in."
)]
pub struct UnknownPlugin {
    /// The config file.
    pub file: String,
    /// The key path of the `type` value.
    pub key: String,
    /// The trait, e.g. `HybridController`.
    pub kind: &'static str,
    /// The registration macro suffix, e.g. `controller`.
    pub macro_kind: &'static str,
    /// The unknown name.
    pub name: String,
    /// The registered names, formatted.
    pub known: String,
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
