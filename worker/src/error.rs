//! The worker crate's error type: I/O of the input cache, and the coordinator
//! connection. A job's own failures are [`crate::executor::JobError`]s.

use std::path::PathBuf;

/// Result alias of the worker crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What can go wrong in the worker's client loop.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// An input from the coordinator is malformed (hash mismatch, bad field).
    #[error("{0}")]
    Input(String),
    /// The coordinator refused us or the connection failed.
    #[error("coordinator: {0}")]
    Rpc(String),
}
