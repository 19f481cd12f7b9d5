//! i2s-sweep coordinator library: the SQLite job queue, the gRPC server, exports, the
//! queue benchmark and the CLI commands' logic (the binary is thin). Study specs, kinds,
//! reports and plots come from the `i2s-study` crate (re-exported as [`spec`],
//! [`report`] and [`plots`]); this crate never reaches into the numerics.

pub mod auth;
pub mod bench;
pub mod cli;
pub mod error;
pub mod export;
pub mod http;
mod human;
pub mod limits;
pub mod queue;
pub mod server;
pub mod telemetry;

pub use error::{Error, Result};
pub use i2s_study::{kinds, plots, report, spec};
