//! In-process figures of the queue that no table holds, for `/metrics`: expired leases,
//! the writer's transaction latency and the jobs' run times by kind. Process-lifetime
//! counters (Prometheus handles resets on restart); observed by the writer task.

use std::sync::OnceLock;

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};

/// Label of the run-time histogram.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct KindLabel {
    pub kind: String,
}

fn run_time_histogram() -> Histogram {
    // 10 ms … ≈ 5.5 min
    Histogram::new(exponential_buckets(0.01, 2.0, 16))
}

/// The queue's process-lifetime metrics.
pub struct Telemetry {
    /// Leases that expired without a heartbeat (and were charged a failed attempt).
    pub leases_expired: Counter,
    /// Duration of each writer transaction (`BEGIN IMMEDIATE` … `COMMIT`), s.
    pub write_tx_seconds: Histogram,
    /// Run time of each accepted job, by study kind, s (as the worker measured it).
    pub job_run_seconds: Family<KindLabel, Histogram, fn() -> Histogram>,
    /// `WatchStudy` streams open now (each ends when its study does or its client goes).
    pub watch_streams: Gauge,
}

/// The process' telemetry.
pub fn global() -> &'static Telemetry {
    static T: OnceLock<Telemetry> = OnceLock::new();
    T.get_or_init(|| Telemetry {
        leases_expired: Counter::default(),
        // 50 µs … ≈ 1.6 s
        write_tx_seconds: Histogram::new(exponential_buckets(5e-5, 2.0, 16)),
        job_run_seconds: Family::new_with_constructor(run_time_histogram),
        watch_streams: Gauge::default(),
    })
}
