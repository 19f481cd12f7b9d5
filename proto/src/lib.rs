//! Generated gRPC types and the protocol version shared by coordinator and workers.
//!
//! Proto types stay at the gRPC edge: the coordinator and worker convert them into
//! their own domain types with `TryFrom`, where a missing field is an error.

#![allow(clippy::all, missing_docs)]

/// Version of the wire protocol. A worker whose version differs is refused at
/// registration with FAILED_PRECONDITION naming both versions.
pub const PROTOCOL_VERSION: u32 = 2;

/// Default largest gRPC message either way, bytes (the coordinator's
/// `--max-message-bytes`): far below tonic's 256 MiB, so that no single request can make
/// the coordinator buffer much. Inputs are streamed in chunks.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

pub mod v1 {
    tonic::include_proto!("i2s.v1");
}

pub use v1::*;

/// A result's metrics as sent (name order).
pub fn metrics_to_pb(m: &std::collections::BTreeMap<String, f64>) -> Vec<Metric> {
    m.iter()
        .map(|(k, v)| Metric {
            name: k.clone(),
            value: *v,
        })
        .collect()
}

/// A result's metrics as received.
pub fn metrics_from_pb(m: Vec<Metric>) -> std::collections::BTreeMap<String, f64> {
    m.into_iter().map(|m| (m.name, m.value)).collect()
}
