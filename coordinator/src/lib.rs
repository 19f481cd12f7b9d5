//! i2s-sweep coordinator library: study specs, the SQLite job queue, the gRPC server,
//! exports, the queue benchmark and the CLI commands' logic (the binary is thin).

pub mod bench;
pub mod cli;
pub mod error;
pub mod export;
pub mod plots;
pub mod queue;
pub mod report;
pub mod server;
pub mod spec;

pub use error::{Error, Result};
