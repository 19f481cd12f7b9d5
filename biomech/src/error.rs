//! The numeric crate's error type. Numeric outcomes (solver infeasible, residual
//! actuators needed) are data in results, not errors; `Error` is for bad input and I/O.

use std::path::PathBuf;

/// Result alias of the numeric crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What can go wrong in the numeric stages.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A setting is out of range or inconsistent.
    #[error("setting `{field}` = {value}: {message}")]
    Setting {
        field: String,
        value: String,
        message: String,
    },
    /// Bad input data (trial, model, marker set); the message names file and item.
    #[error("{0}")]
    Input(String),
}

impl Error {
    /// Shorthand for a setting error naming field and value.
    pub fn setting(field: &str, value: impl ToString, message: impl Into<String>) -> Self {
        Error::Setting {
            field: field.to_string(),
            value: value.to_string(),
            message: message.into(),
        }
    }
}

impl From<crate::model::ModelError> for Error {
    fn from(e: crate::model::ModelError) -> Self {
        Error::Input(e.to_string())
    }
}
