//! The worker's gRPC client loop.
//!
//! Register (protocol check) → lease a batch sized to the free threads → fetch inputs
//! (cached by hash) → run each job on the blocking pool through the [`Executor`] →
//! report completions in batches. Leases are renewed by heartbeats from the same loop,
//! which never runs job work itself. When the coordinator is unreachable the loop
//! reconnects with exponential backoff and re-sends what it still has to report (a
//! lease that expired meanwhile is rejected by the coordinator, which is correct).
//! On shutdown it stops leasing and waits for its running jobs up to a grace period;
//! what is still running then is released.

use std::collections::HashMap;
use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use i2s_proto as pb;
use i2s_proto::coordinator_client::CoordinatorClient;
use tokio::sync::mpsc;
use tonic::Code;

use crate::auth::{Client, ClientAuth};

use crate::executor::{Executor, JobError, JobInput, JobOutput, LocalInput};
use crate::inputs::InputCache;
use crate::{Error, Result};

/// Worker settings.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// Coordinator URL, e.g. `http://127.0.0.1:7070`.
    pub coordinator: String,
    /// Jobs run at once.
    pub threads: usize,
    /// Name shown in status and export.
    pub name: String,
    /// Folder of the input cache.
    pub cache_dir: PathBuf,
    /// Protocol version announced (tests override it).
    pub protocol_version: u32,
    /// Pipeline-settings schema announced (tests override it).
    pub pipeline_schema: String,
    /// Longest wait between reconnection attempts.
    pub max_backoff: Duration,
    /// How long running jobs may finish after shutdown was asked for.
    pub shutdown_grace: Duration,
    /// Poll interval when the queue has nothing runnable.
    pub idle_poll: Duration,
    /// Token and TLS settings ([`ClientAuth::from_env`] in the binary).
    pub auth: ClientAuth,
}

impl WorkerConfig {
    /// Defaults for a coordinator URL.
    pub fn new(coordinator: impl Into<String>, threads: usize) -> Self {
        let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "worker".into());
        WorkerConfig {
            coordinator: coordinator.into(),
            threads: threads.max(1),
            name: format!("{host}-{}", std::process::id()),
            cache_dir: std::env::temp_dir().join("i2s-sweep-cache"),
            protocol_version: pb::PROTOCOL_VERSION,
            pipeline_schema: i2s_study::settings::schema_fingerprint(),
            max_backoff: Duration::from_secs(5),
            shutdown_grace: Duration::from_secs(60),
            idle_poll: Duration::from_millis(200),
            auth: ClientAuth::default(),
        }
    }
}

/// What a worker did.
#[derive(Debug, Clone, Default)]
pub struct WorkerStats {
    pub executed: u64,
    pub accepted: u64,
    pub rejected: u64,
    pub failed: u64,
    pub reconnects: u64,
}

struct Finished {
    lease: pb::LeaseRef,
    outcome: std::result::Result<JobOutput, JobError>,
    seconds: f64,
    /// Not run: give the lease back untried (its start was cut off by a lost
    /// connection), so no attempt is charged for it.
    release: bool,
}

impl Finished {
    fn released(lease: pb::LeaseRef, why: &str) -> Self {
        Finished {
            lease,
            outcome: Err(why.into()),
            seconds: 0.0,
            release: true,
        }
    }
}

enum SessionEnd {
    Stopped,
    Lost(String),
}

struct State {
    cfg: WorkerConfig,
    executor: Arc<dyn Executor>,
    cache: InputCache,
    /// Leases running on the blocking pool, with their attempt and secret.
    running: HashMap<(i64, u64), pb::LeaseRef>,
    /// Results not yet accepted by the coordinator.
    outbox: Vec<Finished>,
    tx: mpsc::UnboundedSender<Finished>,
    rx: mpsc::UnboundedReceiver<Finished>,
    stats: WorkerStats,
    stopping: bool,
    stop_deadline: Option<Instant>,
    /// The id the coordinator gave at the first registration, kept across reconnects.
    worker_id: Option<String>,
    /// Baseline results by (study, index), fetched once ([`fetch_baseline`]).
    baselines: HashMap<(i64, u64), JobOutput>,
}

/// Runs the worker until `shutdown` resolves and its jobs are finished or released.
/// Returns `Err` only for errors that retrying cannot fix (protocol mismatch).
pub async fn run(
    cfg: WorkerConfig,
    executor: Arc<dyn Executor>,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<WorkerStats> {
    let cache = InputCache::new(&cfg.cache_dir)?;
    let (tx, rx) = mpsc::unbounded_channel();
    let mut st = State {
        cfg,
        executor,
        cache,
        running: HashMap::new(),
        outbox: Vec::new(),
        tx,
        rx,
        stats: WorkerStats::default(),
        stopping: false,
        stop_deadline: None,
        worker_id: None,
        baselines: HashMap::new(),
    };
    tokio::pin!(shutdown);
    let mut backoff = Duration::from_millis(50);
    loop {
        match connect(&st.cfg, st.executor.kinds(), st.worker_id.clone()).await {
            Ok((client, reg)) => {
                backoff = Duration::from_millis(50);
                match session(&mut st, client, reg, &mut shutdown).await {
                    SessionEnd::Stopped => return Ok(st.stats),
                    SessionEnd::Lost(why) => {
                        tracing::warn!("connection to coordinator lost: {why}; reconnecting");
                    }
                }
            }
            Err(ConnectError::Fatal(e)) => return Err(e),
            Err(ConnectError::Retry(why)) => {
                tracing::debug!("coordinator not reachable: {why}");
            }
        }
        st.stats.reconnects += 1;
        if st.stopping && st.running.is_empty() && st.outbox.is_empty() {
            return Ok(st.stats);
        }
        if st.stopping && st.stop_deadline.is_some_and(|d| Instant::now() > d) {
            tracing::warn!(
                "giving up on {} unreported results at shutdown",
                st.outbox.len()
            );
            return Ok(st.stats);
        }
        tokio::select! {
            _ = tokio::time::sleep(backoff) => {}
            _ = &mut shutdown, if !st.stopping => begin_stop(&mut st),
        }
        backoff = (backoff * 2).min(st.cfg.max_backoff);
    }
}

fn begin_stop(st: &mut State) {
    st.stopping = true;
    st.stop_deadline = Some(Instant::now() + st.cfg.shutdown_grace);
    tracing::info!(
        running = st.running.len(),
        "shutdown requested: no more leasing"
    );
}

enum ConnectError {
    Fatal(Error),
    Retry(String),
}

async fn connect(
    cfg: &WorkerConfig,
    kinds: Vec<String>,
    resume: Option<String>,
) -> std::result::Result<(Client, pb::RegisterWorkerResponse), ConnectError> {
    let ep = cfg
        .auth
        .endpoint(&cfg.coordinator)
        .map_err(ConnectError::Fatal)?
        .connect_timeout(Duration::from_secs(3))
        .tcp_nodelay(true);
    let bearer = cfg.auth.interceptor().map_err(ConnectError::Fatal)?;
    let ch = ep
        .connect()
        .await
        .map_err(|e| ConnectError::Retry(e.to_string()))?;
    let mut client = CoordinatorClient::with_interceptor(ch, bearer)
        .max_decoding_message_size(pb::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(pb::MAX_MESSAGE_BYTES);
    let reg = client
        .register_worker(pb::RegisterWorkerRequest {
            protocol_version: cfg.protocol_version,
            worker_name: cfg.name.clone(),
            threads: cfg.threads as u32,
            kinds,
            pipeline_schema: cfg.pipeline_schema.clone(),
            resume_worker_id: resume.unwrap_or_default(),
        })
        .await
        .map_err(|s| match s.code() {
            // What retrying cannot fix: another release, a refused name, a wrong token.
            Code::FailedPrecondition
            | Code::InvalidArgument
            | Code::PermissionDenied
            | Code::Unauthenticated
            | Code::ResourceExhausted => ConnectError::Fatal(Error::Rpc(s.message().to_string())),
            _ => ConnectError::Retry(s.to_string()),
        })?
        .into_inner();
    Ok((client, reg))
}

fn lost(s: tonic::Status) -> SessionEnd {
    SessionEnd::Lost(format!("{}: {}", s.code(), s.message()))
}

async fn session(
    st: &mut State,
    mut client: Client,
    reg: pb::RegisterWorkerResponse,
    shutdown: &mut std::pin::Pin<&mut (impl Future<Output = ()> + Send)>,
) -> SessionEnd {
    let wid = reg.worker_id.clone();
    st.worker_id = Some(wid.clone());
    tracing::info!(worker = %wid, "registered with coordinator");
    let hb_every = Duration::from_secs_f64(reg.heartbeat_interval_s.max(0.05));
    let mut hb = tokio::time::interval(hb_every);
    hb.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut idle = Duration::from_millis(5);
    let mut next_lease = Instant::now();
    loop {
        // Report whatever finished.
        while let Ok(f) = st.rx.try_recv() {
            st.running.remove(&(f.lease.study_id, f.lease.index));
            st.outbox.push(f);
        }
        if !st.outbox.is_empty() {
            if let Err(s) = flush(st, &mut client, &wid).await {
                return lost(s);
            }
        }
        if st.stopping {
            if st.running.is_empty() && st.outbox.is_empty() {
                return SessionEnd::Stopped;
            }
            if st.stop_deadline.is_some_and(|d| Instant::now() > d) {
                release_running(st, &mut client, &wid).await;
                return SessionEnd::Stopped;
            }
        }
        // Lease when threads are free.
        let free = st.cfg.threads.saturating_sub(st.running.len());
        if !st.stopping && free > 0 && Instant::now() >= next_lease {
            match client
                .lease_jobs(pb::LeaseJobsRequest {
                    worker_id: wid.clone(),
                    max_jobs: free as u32,
                })
                .await
            {
                Ok(r) => {
                    let jobs = r.into_inner().jobs;
                    if jobs.is_empty() {
                        next_lease = Instant::now() + idle;
                        idle = (idle * 2).min(st.cfg.idle_poll);
                    } else {
                        idle = Duration::from_millis(5);
                        let mut jobs = jobs.into_iter();
                        while let Some(j) = jobs.next() {
                            if let Err(s) = start_job(st, &mut client, j).await {
                                // The connection went while this job was being
                                // started: it and the rest of the batch are given back
                                // untried once the coordinator is reachable again.
                                for j in jobs {
                                    st.outbox.push(Finished::released(
                                        lease_of(&j),
                                        "connection lost before the job started",
                                    ));
                                }
                                return lost(s);
                            }
                        }
                        continue;
                    }
                }
                Err(s) => return lost(s),
            }
        }
        let lease_wait = if st.stopping || st.cfg.threads <= st.running.len() {
            Duration::from_secs(3600)
        } else {
            next_lease.saturating_duration_since(Instant::now())
        };
        tokio::select! {
            f = st.rx.recv() => {
                if let Some(f) = f {
                    st.running.remove(&(f.lease.study_id, f.lease.index));
                    st.outbox.push(f);
                }
            }
            _ = hb.tick() => {
                if let Err(s) = heartbeat(st, &mut client, &wid).await {
                    return lost(s);
                }
            }
            _ = tokio::time::sleep(lease_wait) => {}
            _ = shutdown.as_mut(), if !st.stopping => begin_stop(st),
        }
    }
}

async fn heartbeat(
    st: &mut State,
    client: &mut Client,
    wid: &str,
) -> std::result::Result<(), tonic::Status> {
    if st.running.is_empty() {
        return Ok(());
    }
    let leases = st.running.values().cloned().collect();
    let r = client
        .heartbeat(pb::HeartbeatRequest {
            worker_id: wid.to_string(),
            leases,
        })
        .await?
        .into_inner();
    for l in r.lost {
        tracing::warn!(
            study = l.study_id,
            index = l.index,
            attempt = l.attempt,
            "lease lost (expired or cancelled); its result will be rejected"
        );
    }
    Ok(())
}

async fn flush(
    st: &mut State,
    client: &mut Client,
    wid: &str,
) -> std::result::Result<(), tonic::Status> {
    let (ok, mut failed): (Vec<Finished>, Vec<Finished>) = std::mem::take(&mut st.outbox)
        .into_iter()
        .partition(|f| f.outcome.is_ok());
    let mut keep = Vec::new();
    if !ok.is_empty() {
        match complete(client, wid, &ok).await {
            Ok(outcomes) => st.count(&outcomes),
            // A result the coordinator will not store (over a limit, a non-finite
            // metric): find which by sending them one by one, and report that job as
            // failed for good with the coordinator's reason, so nothing loops.
            Err(s) if refused(&s) => {
                let mut rest = ok.into_iter();
                for f in rest.by_ref() {
                    match complete(client, wid, std::slice::from_ref(&f)).await {
                        Ok(outcomes) => st.count(&outcomes),
                        Err(s) if refused(&s) => {
                            tracing::warn!(
                                study = f.lease.study_id,
                                index = f.lease.index,
                                "coordinator refused the result: {}",
                                s.message()
                            );
                            failed.push(Finished {
                                outcome: Err(JobError::permanent(format!(
                                    "the coordinator refused the result: {}",
                                    s.message()
                                ))),
                                ..f
                            });
                        }
                        Err(s) => {
                            st.outbox = std::iter::once(f).chain(rest).chain(failed).collect();
                            return Err(s);
                        }
                    }
                }
            }
            Err(s) => {
                st.outbox = ok.into_iter().chain(failed).collect();
                return Err(s);
            }
        }
    }
    let mut err = None;
    for f in failed {
        if err.is_some() {
            keep.push(f);
            continue;
        }
        let e = f
            .outcome
            .as_ref()
            .err()
            .cloned()
            .unwrap_or_else(|| "".into());
        match client
            .fail_job(pb::FailJobRequest {
                worker_id: wid.to_string(),
                lease: Some(f.lease.clone()),
                error: e.message,
                release: f.release,
                permanent: !e.retry,
            })
            .await
        {
            Ok(_) if f.release => {}
            Ok(_) => st.stats.failed += 1,
            Err(s) => {
                err = Some(s);
                keep.push(f);
            }
        }
    }
    st.outbox = keep;
    match err {
        Some(s) => Err(s),
        None => Ok(()),
    }
}

/// A refusal of the request itself, which resending cannot change.
fn refused(s: &tonic::Status) -> bool {
    matches!(
        s.code(),
        Code::InvalidArgument | Code::ResourceExhausted | Code::OutOfRange
    )
}

async fn complete(
    client: &mut Client,
    wid: &str,
    done: &[Finished],
) -> std::result::Result<Vec<i32>, tonic::Status> {
    let completions = done
        .iter()
        .filter_map(|f| {
            let o = f.outcome.as_ref().ok()?;
            Some(pb::Completion {
                lease: Some(f.lease.clone()),
                result: Some(pb::JobResult {
                    metrics: pb::metrics_to_pb(&o.metrics),
                    artifact: o.artifact.clone(),
                    run_seconds: f.seconds,
                }),
            })
        })
        .collect();
    Ok(client
        .complete_jobs(pb::CompleteJobsRequest {
            worker_id: wid.to_string(),
            completions,
        })
        .await?
        .into_inner()
        .outcomes)
}

impl State {
    fn count(&mut self, outcomes: &[i32]) {
        for &o in outcomes {
            if o == pb::CompletionOutcome::Rejected as i32 {
                self.stats.rejected += 1;
            } else {
                self.stats.accepted += 1;
            }
        }
    }
}

async fn release_running(st: &mut State, client: &mut Client, wid: &str) {
    for lease in st.running.values() {
        let _ = client
            .fail_job(pb::FailJobRequest {
                worker_id: wid.to_string(),
                lease: Some(lease.clone()),
                error: "worker shut down before the job finished".into(),
                release: true,
                permanent: false,
            })
            .await;
    }
    tracing::warn!(
        released = st.running.len(),
        "released unfinished jobs at shutdown"
    );
    st.running.clear();
}

async fn fetch_input(
    st: &State,
    client: &mut Client,
    r: &pb::InputRef,
) -> std::result::Result<PathBuf, tonic::Status> {
    if let Some(p) = st.cache.get(&r.sha256) {
        return Ok(p);
    }
    let mut stream = client
        .fetch_input(pb::FetchInputRequest {
            sha256: r.sha256.clone(),
        })
        .await?
        .into_inner();
    let mut bytes = Vec::with_capacity(r.size as usize);
    while let Some(chunk) = stream.message().await? {
        bytes.extend_from_slice(&chunk.data);
    }
    st.cache
        .put(&r.sha256, &bytes)
        .map_err(|e| tonic::Status::data_loss(format!("input {} ({}): {e}", r.name, r.sha256)))
}

/// A study's baseline result, from the cache or fetched once from the coordinator.
async fn fetch_baseline(
    st: &mut State,
    client: &mut Client,
    study_id: i64,
    index: u64,
) -> std::result::Result<JobOutput, tonic::Status> {
    if let Some(b) = st.baselines.get(&(study_id, index)) {
        return Ok(b.clone());
    }
    let r = client
        .fetch_baseline(pb::FetchBaselineRequest { study_id, index })
        .await?
        .into_inner();
    let b = JobOutput {
        metrics: pb::metrics_from_pb(r.metrics),
        artifact: r.artifact,
    };
    // One entry per study a worker has run; a long-lived worker forgets old ones.
    if st.baselines.len() >= 64 {
        st.baselines.clear();
    }
    st.baselines.insert((study_id, index), b.clone());
    Ok(b)
}

/// Converts a leased proto job into the executor's input; a malformed field is an error.
fn job_input(
    j: &pb::Job,
    inputs: Vec<LocalInput>,
    baseline: Option<(u64, JobOutput)>,
) -> std::result::Result<JobInput, String> {
    let params = serde_json::from_str(&j.params_json)
        .map_err(|e| format!("job {}: bad params_json: {e}", j.index))?;
    let spec: i2s_study::schema::StoredSpec = serde_json::from_str(&j.spec_json)
        .map_err(|e| format!("job {}: bad spec_json: {e}", j.index))?;
    Ok(JobInput {
        study_id: j.study_id,
        study_name: j.study_name.clone(),
        index: j.index,
        attempt: j.attempt,
        seed: j.seed,
        kind: j.kind.clone(),
        params,
        spec,
        inputs,
        baseline,
    })
}

async fn start_job(
    st: &mut State,
    client: &mut Client,
    j: pb::Job,
) -> std::result::Result<(), tonic::Status> {
    let lease = lease_of(&j);
    st.running.insert((j.study_id, j.index), lease.clone());
    match prepare_job(st, client, &j).await {
        Ok(Some(input)) => {
            run_job(st, input, lease);
            Ok(())
        }
        Ok(None) => Ok(()),
        Err(s) => {
            // Not started: no longer running (nothing would ever finish it); given
            // back untried once the coordinator is reachable again.
            st.running.remove(&(j.study_id, j.index));
            st.outbox.push(Finished::released(
                lease,
                "connection lost before the job started",
            ));
            Err(s)
        }
    }
}

fn lease_of(j: &pb::Job) -> pb::LeaseRef {
    pb::LeaseRef {
        study_id: j.study_id,
        index: j.index,
        attempt: j.attempt,
        secret: j.lease_secret.clone(),
    }
}

/// Fetches a leased job's inputs and baseline. `Ok(None)`: the job failed on them
/// (reported through the channel); `Err`: the connection failed.
async fn prepare_job(
    st: &mut State,
    client: &mut Client,
    j: &pb::Job,
) -> std::result::Result<Option<std::result::Result<JobInput, String>>, tonic::Status> {
    let lease = lease_of(j);
    let mut inputs = Vec::with_capacity(j.inputs.len());
    for r in &j.inputs {
        match fetch_input(st, client, r).await {
            Ok(path) => inputs.push(LocalInput {
                role: r.role.clone(),
                name: r.name.clone(),
                sha256: r.sha256.clone(),
                path,
            }),
            Err(s) if s.code() == Code::DataLoss || s.code() == Code::NotFound => {
                let _ = st.tx.send(Finished {
                    lease,
                    outcome: Err(format!("input {}: {}", r.name, s.message()).into()),
                    seconds: 0.0,
                    release: false,
                });
                return Ok(None);
            }
            Err(s) => return Err(s),
        }
    }
    let baseline = match j.baseline_index {
        Some(i) => match fetch_baseline(st, client, j.study_id, i).await {
            Ok(b) => Some((i, b)),
            Err(s) if s.code() == Code::NotFound => {
                let _ = st.tx.send(Finished {
                    lease,
                    outcome: Err(format!("baseline {i}: {}", s.message()).into()),
                    seconds: 0.0,
                    release: false,
                });
                return Ok(None);
            }
            Err(s) => return Err(s),
        },
        None => None,
    };
    Ok(Some(job_input(j, inputs, baseline)))
}

/// Runs a prepared job on the blocking pool; its result comes back through the channel.
fn run_job(st: &mut State, input: std::result::Result<JobInput, String>, lease: pb::LeaseRef) {
    let exec = st.executor.clone();
    let tx = st.tx.clone();
    st.stats.executed += 1;
    tokio::task::spawn_blocking(move || {
        let t0 = Instant::now();
        let outcome = match input {
            Ok(input) => match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                exec.execute(&input)
            })) {
                Ok(r) => r,
                Err(p) => Err(format!(
                    "executor panicked: {}",
                    p.downcast_ref::<&str>()
                        .map(|s| s.to_string())
                        .or_else(|| p.downcast_ref::<String>().cloned())
                        .unwrap_or_default()
                )
                .into()),
            },
            Err(e) => Err(e.into()),
        };
        let _ = tx.send(Finished {
            lease,
            outcome,
            seconds: t0.elapsed().as_secs_f64(),
            release: false,
        });
    });
}
