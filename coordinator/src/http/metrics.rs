//! `/metrics`: the queue's figures in the Prometheus/OpenMetrics text format
//! (prometheus-client), read from the same aggregate queries as `status`.
//!
//! - `i2s_study_jobs{study,kind,state}` gauge: jobs per state (every state, zeros too);
//! - `i2s_study_jobs_finished_total{study,kind,state}` counter: done / failed / cancelled
//!   jobs (never decrease);
//! - `i2s_study_job_count{study,kind}` gauge: jobs enumerated;
//! - `i2s_study_jobs_per_second{study,kind}` gauge: completion rate over the last 30 s;
//! - `i2s_study_active{study,kind}` gauge: 1 while the study is active;
//! - `i2s_workers{state}` gauge: registered workers, `live` (seen in the last 60 s) or
//!   `gone`; `i2s_worker_leased_jobs{worker}` gauge: jobs each live worker holds;
//! - `i2s_leases_held` gauge: jobs leased now; `i2s_leases_expired_total` counter: leases
//!   that expired since the coordinator started ([`crate::telemetry`]);
//! - `i2s_queue_write_transaction_seconds` histogram: each writer transaction;
//! - `i2s_job_run_seconds{kind}` histogram: accepted jobs' run times;
//! - `i2s_dashboard_sse_clients` gauge: open event streams.

use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;
use std::sync::atomic::AtomicU64;

use super::{HResult, HttpError, Shared};
use crate::queue::{self, JobState, StudyState};

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StudyLabels {
    study: String,
    kind: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StateLabels {
    study: String,
    kind: String,
    state: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct WorkerState {
    state: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct WorkerLabels {
    worker: String,
}

/// The metrics text.
pub(crate) async fn render(app: &super::App) -> crate::Result<String> {
    let studies = queue::status(&app.pool, None).await?;
    let workers = queue::workers(&app.pool, None).await?;
    let mut reg = Registry::with_prefix("i2s");
    let jobs = Family::<StateLabels, Gauge>::default();
    let finished = Family::<StateLabels, Counter>::default();
    let job_count = Family::<StudyLabels, Gauge>::default();
    let rate = Family::<StudyLabels, Gauge<f64, AtomicU64>>::default();
    let active = Family::<StudyLabels, Gauge>::default();
    for s in &studies {
        let sl = StudyLabels {
            study: s.name.clone(),
            kind: s.kind.clone(),
        };
        for st in JobState::ALL {
            let l = StateLabels {
                study: s.name.clone(),
                kind: s.kind.clone(),
                state: st.as_str().to_string(),
            };
            jobs.get_or_create(&l).set(s.count(st) as i64);
            if st.is_final() {
                finished.get_or_create(&l).inc_by(s.count(st));
            }
        }
        job_count.get_or_create(&sl).set(s.job_count as i64);
        rate.get_or_create(&sl).set(s.jobs_per_second);
        active
            .get_or_create(&sl)
            .set((s.state == StudyState::Active) as i64);
    }
    reg.register("study_jobs", "Jobs per state", jobs);
    reg.register(
        "study_jobs_finished",
        "Jobs that reached a final state (done, failed, cancelled)",
        finished,
    );
    reg.register(
        "study_job_count",
        "Jobs enumerated for the study",
        job_count,
    );
    reg.register(
        "study_jobs_per_second",
        "Completions per second over the last 30 s",
        rate,
    );
    reg.register("study_active", "1 while the study is active", active);
    let wstate = Family::<WorkerState, Gauge>::default();
    let leased = Family::<WorkerLabels, Gauge>::default();
    wstate
        .get_or_create(&WorkerState {
            state: "live".into(),
        })
        .set(workers.iter().filter(|w| w.live).count() as i64);
    wstate
        .get_or_create(&WorkerState {
            state: "gone".into(),
        })
        .set(workers.iter().filter(|w| !w.live).count() as i64);
    for w in workers.iter().filter(|w| w.live || w.leased_now > 0) {
        leased
            .get_or_create(&WorkerLabels {
                worker: w.id.clone(),
            })
            .set(w.leased_now as i64);
    }
    reg.register(
        "workers",
        "Registered workers: live (seen in the last 60 s) or gone",
        wstate,
    );
    reg.register("worker_leased_jobs", "Jobs a worker holds now", leased);
    let held = Gauge::<i64>::default();
    held.set(
        studies
            .iter()
            .map(|s| s.count(JobState::Leased) as i64)
            .sum(),
    );
    reg.register("leases_held", "Jobs leased to a worker now", held);
    let t = crate::telemetry::global();
    reg.register(
        "leases_expired",
        "Leases that expired without a heartbeat since this coordinator started",
        t.leases_expired.clone(),
    );
    reg.register(
        "watch_streams",
        "WatchStudy streams open now",
        t.watch_streams.clone(),
    );
    reg.register_with_unit(
        "queue_write_transaction",
        "Duration of each queue write transaction (BEGIN IMMEDIATE … COMMIT)",
        prometheus_client::registry::Unit::Seconds,
        t.write_tx_seconds.clone(),
    );
    reg.register_with_unit(
        "job_run",
        "Run time of each accepted job as its worker measured it, by study kind",
        prometheus_client::registry::Unit::Seconds,
        t.job_run_seconds.clone(),
    );
    let sse = Gauge::<i64>::default();
    sse.set(super::sse_client_count(app));
    reg.register("dashboard_sse_clients", "Open dashboard event streams", sse);
    let mut out = String::new();
    prometheus_client::encoding::text::encode(&mut out, &reg)
        .map_err(|e| crate::Error::Transport(format!("encoding the metrics: {e}")))?;
    Ok(out)
}

pub(crate) async fn metrics(State(app): State<Shared>) -> HResult<Response> {
    let text = render(&app).await.map_err(HttpError::from)?;
    Ok((
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        text,
    )
        .into_response())
}
