//! The coordinator crate's error type and its mapping onto gRPC statuses.

/// Result alias of the coordinator crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the coordinator library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A study file is malformed or invalid; the message names file, field and value.
    #[error("{0}")]
    Spec(String),
    /// A study of that name exists with another spec.
    #[error("{0}")]
    Conflict(String),
    /// No such study / job / input.
    #[error("{0}")]
    NotFound(String),
    /// A worker speaks another protocol version.
    #[error("{0}")]
    Protocol(String),
    /// A request is malformed (missing field, bad value).
    #[error("{0}")]
    BadRequest(String),
    /// The caller presented no valid token.
    #[error("{0}")]
    Unauthenticated(String),
    /// The caller may not do this: a token of the other role, or a lease that is not its.
    #[error("{0}")]
    PermissionDenied(String),
    /// A request exceeds a configured limit; the message names the limit and its setting.
    #[error("{0}")]
    Limit(String),
    /// The database cannot grow (the disk is full, or `--max-db-bytes`): nothing of the
    /// request was stored; it can be sent again once there is space.
    #[error("{0}")]
    Full(String),
    /// SQLite failed.
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    /// Migrations failed.
    #[error("database migration: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// File I/O.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// Transport or server failure.
    #[error("{0}")]
    Transport(String),
    /// The writer task is gone (coordinator shutting down).
    #[error("coordinator is shutting down")]
    ShuttingDown,
}

impl From<i2s_study::Error> for Error {
    fn from(e: i2s_study::Error) -> Self {
        use i2s_study::biomech::Error as B;
        use i2s_study::Error as S;
        match e {
            S::Stage(B::Io { path, source }) => Error::Io {
                path: path.display().to_string(),
                source,
            },
            // What a study file or request got wrong.
            S::Spec(_) | S::Stage(B::Setting { .. }) => Error::Spec(e.to_string()),
            // What this release cannot do.
            S::Unsupported(_) => Error::Protocol(e.to_string()),
            // Stored data that does not read back (the database, not the caller).
            S::Stage(B::Input(_)) | S::Job(_) => Error::Transport(e.to_string()),
        }
    }
}

impl From<Error> for tonic::Status {
    fn from(e: Error) -> Self {
        let msg = e.to_string();
        match e {
            Error::Spec(_) | Error::BadRequest(_) => tonic::Status::invalid_argument(msg),
            Error::Conflict(_) => tonic::Status::already_exists(msg),
            Error::Unauthenticated(_) => tonic::Status::unauthenticated(msg),
            Error::PermissionDenied(_) => tonic::Status::permission_denied(msg),
            Error::Limit(_) => tonic::Status::resource_exhausted(msg),
            // Transient: workers keep their results and send them again.
            Error::Full(_) => tonic::Status::unavailable(msg),
            Error::NotFound(_) => tonic::Status::not_found(msg),
            Error::Protocol(_) => tonic::Status::failed_precondition(msg),
            Error::ShuttingDown => tonic::Status::unavailable(msg),
            Error::Db(_) | Error::Migrate(_) | Error::Io { .. } | Error::Transport(_) => {
                tonic::Status::internal(msg)
            }
        }
    }
}
