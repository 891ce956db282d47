//! Typed errors of the library. Every variant names the file, method or call it is about
//! and says what to do; the CLI adds context and turns them into a non-zero exit code.
use std::path::PathBuf;

/// Result alias used throughout the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the harness, by where it comes from.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A protocol file is malformed or inconsistent.
    #[error("protocol {}: {message}", path.display())]
    Protocol { path: PathBuf, message: String },

    /// `datasets.toml` is malformed, or a dataset entry cannot be opened.
    #[error("datasets file {}: {message}", path.display())]
    DatasetsFile { path: PathBuf, message: String },

    /// A dataset failed to list or load frames.
    #[error("dataset `{dataset}`: {message}")]
    Dataset { dataset: String, message: String },

    /// A method name is unknown or its parameters are invalid.
    #[error("method `{method}`: {message}")]
    Method { method: String, message: String },

    /// A learner failed during one call of the `Learner` trait.
    #[error("method `{method}` failed in `{call}`: {message}")]
    Learner { method: String, call: String, message: String },

    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// A run directory is inconsistent with the protocol asked to resume it.
    #[error("run {}: {message}", path.display())]
    Run { path: PathBuf, message: String },

    /// Invalid arguments to a library function (shapes, sizes).
    #[error("{0}")]
    Invalid(String),
}

impl Error {
    /// Wraps an I/O error with the path it happened on.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }

    /// A learner error for `method` in trait call `call`.
    pub fn learner(method: &str, call: &str, message: impl Into<String>) -> Self {
        Error::Learner { method: method.to_string(), call: call.to_string(), message: message.into() }
    }
}

/// A checkpoint error of the nn crate keeps its message (it names the checkpoint's
/// tensor or header at fault); the caller adds the cell or file it came from.
impl From<crate::nn::Error> for Error {
    fn from(e: crate::nn::Error) -> Self {
        Error::Invalid(e.0)
    }
}
