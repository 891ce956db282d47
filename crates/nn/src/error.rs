//! The one error of this crate: a checkpoint that cannot be written or read back.
//! Everything else here works on shapes its caller guarantees and panics on a
//! programming error (a shape mismatch), like any tensor library.

/// A checkpoint failed to serialize, or bytes given to [`crate::checkpoint::load`] are
/// not a checkpoint of this parameter store (truncated, wrong tensor names, shapes or
/// dtypes, missing Adam state). The message starts with `checkpoint`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Error(pub String);

/// `Result` with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
