//! i2s-sweep worker: the gRPC client loop ([`client`]) that registers with the kinds it
//! runs, leases jobs, heartbeats and reports, and runs every job through an
//! [`executor::Executor`] on a blocking pool; the production executor runs the study
//! kinds of the `i2s-study` crate. The verified input cache is [`inputs`]. The numerics
//! live in `i2s-biomech`, the studies in `i2s-study`.

pub mod auth;
pub mod client;
pub mod error;
pub mod executor;
pub mod inputs;

pub use error::{Error, Result};
