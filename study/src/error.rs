//! The study crate's error type: a malformed spec, a bad setting, bad input (trial,
//! marker set), a cached failure, or a job this build cannot run.

use std::path::PathBuf;

/// Result alias of the study crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What can go wrong in a study.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A study file is malformed or invalid; the message names file, field and value.
    #[error("{0}")]
    Spec(String),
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
    /// A shared computation failed earlier (its message, cached).
    #[error("job failed: {0}")]
    Job(String),
    /// The job asks for something this build cannot do (a study kind it lacks, a
    /// setting value it does not know): another build might, so it is not the job's
    /// fault.
    #[error("{0}")]
    Unsupported(String),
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

    /// Whether another attempt could go differently: I/O and what this build cannot do
    /// (another worker's build may); bad input, settings and specs fail the same way
    /// every time.
    pub fn retryable(&self) -> bool {
        matches!(self, Error::Io { .. } | Error::Unsupported(_))
    }
}

impl From<i2s_biomech::Error> for Error {
    fn from(e: i2s_biomech::Error) -> Self {
        match e {
            i2s_biomech::Error::Io { path, source } => Error::Io { path, source },
            i2s_biomech::Error::Setting {
                field,
                value,
                message,
            } => Error::Setting {
                field,
                value,
                message,
            },
            i2s_biomech::Error::Input(m) => Error::Input(m),
        }
    }
}

impl From<i2s_biomech::model::ModelError> for Error {
    fn from(e: i2s_biomech::model::ModelError) -> Self {
        Error::Input(e.to_string())
    }
}

impl From<i2s_biomech::trial::TrialError> for Error {
    fn from(e: i2s_biomech::trial::TrialError) -> Self {
        i2s_biomech::Error::from(e).into()
    }
}
