//! The study crate's error type: a malformed spec, a cached failure, a job this build
//! cannot run, or what a numeric stage reported (bad input, a setting, I/O).

use std::path::PathBuf;

/// Result alias of the study crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What can go wrong in a study.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A study file is malformed or invalid; the message names file, field and value.
    #[error("{0}")]
    Spec(String),
    /// Bad input, an out-of-range setting or I/O, as the numeric stages name them.
    #[error(transparent)]
    Stage(#[from] i2s_biomech::Error),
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
    /// Bad input data (trial, marker set); the message names file and item.
    pub fn input(message: impl Into<String>) -> Self {
        Error::Stage(i2s_biomech::Error::Input(message.into()))
    }

    /// A file that could not be read or written.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Stage(i2s_biomech::Error::Io {
            path: path.into(),
            source,
        })
    }

    /// A setting out of range, naming field and value.
    pub fn setting(field: &str, value: impl ToString, message: impl Into<String>) -> Self {
        Error::Stage(i2s_biomech::Error::setting(field, value, message))
    }

    /// Whether another attempt could go differently: I/O and what this build cannot do
    /// (another worker's build may); bad input, settings and specs fail the same way
    /// every time.
    pub fn retryable(&self) -> bool {
        matches!(
            self,
            Error::Stage(i2s_biomech::Error::Io { .. }) | Error::Unsupported(_)
        )
    }
}

impl From<i2s_biomech::model::ModelError> for Error {
    fn from(e: i2s_biomech::model::ModelError) -> Self {
        i2s_biomech::Error::from(e).into()
    }
}

impl From<i2s_biomech::trial::TrialError> for Error {
    fn from(e: i2s_biomech::trial::TrialError) -> Self {
        i2s_biomech::Error::from(e).into()
    }
}
