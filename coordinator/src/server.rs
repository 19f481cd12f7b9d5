//! The gRPC service: converts proto messages at the edge and calls the queue.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use futures::Stream;
use i2s_proto as pb;
use i2s_proto::coordinator_server::{Coordinator, CoordinatorServer};
use tokio::net::TcpListener;
use tonic::transport::server::TcpIncoming;
use tonic::{Request, Response, Status};

use crate::auth::{require, Authenticator, Role, Security};
use crate::limits::{self, Limits};
use crate::queue::{
    self, CompletionOutcome, FailMode, LeaseKey, Queue, StoredResult, StudyInfo, StudyState,
};
use crate::spec;
use crate::{Error, Result};

/// Default largest gRPC message accepted or sent ([`Limits::max_message_bytes`]).
pub const MAX_MESSAGE_BYTES: usize = limits::MAX_MESSAGE_BYTES;
const CHUNK: usize = 256 * 1024;

/// The service state.
#[derive(Clone)]
pub struct Service {
    queue: Queue,
    lease_ttl: Duration,
    limits: Limits,
    watches: Arc<StatusHub>,
}

/// What a study's watchers see: nothing yet, or its status (or why it cannot be read)
/// and whether that is the last (the study has ended, or cannot be read).
type Snapshot = Option<(std::result::Result<pb::StudyStatus, Status>, bool)>;

/// Interval at which a watched study's status is read.
const WATCH_POLL: Duration = Duration::from_millis(250);

/// One status reader per watched study, shared by all its `WatchStudy` streams: a
/// thousand watchers of a study cost one read per [`WATCH_POLL`], not a thousand
/// (which would queue on the read pool and make each new watcher wait behind the
/// others). The reader ends with its study or when its last watcher has gone.
#[derive(Default)]
struct StatusHub {
    studies: std::sync::Mutex<
        std::collections::HashMap<String, Arc<tokio::sync::watch::Sender<Snapshot>>>,
    >,
}

impl StatusHub {
    /// A receiver of `name`'s status, starting its reader if none runs.
    fn subscribe(
        self: &Arc<Self>,
        queue: &Queue,
        name: &str,
    ) -> tokio::sync::watch::Receiver<Snapshot> {
        let mut studies = self.studies.lock().expect("status hub lock");
        if let Some(tx) = studies.get(name) {
            return tx.subscribe();
        }
        let (tx, rx) = tokio::sync::watch::channel(None);
        let tx = Arc::new(tx);
        studies.insert(name.to_string(), tx.clone());
        let (hub, queue, name) = (self.clone(), queue.clone(), name.to_string());
        tokio::spawn(async move {
            loop {
                // Nobody watches any more: stop, unless a watcher joins meanwhile (it
                // subscribes under the same lock).
                if tx.receiver_count() == 0 {
                    let mut studies = hub.studies.lock().expect("status hub lock");
                    if tx.receiver_count() == 0 {
                        studies.remove(&name);
                        return;
                    }
                }
                let (snap, end) = match queue.status(Some(&name)).await {
                    Ok(s) => {
                        let finished = s.iter().all(|i| !i.state.is_open());
                        let msg = pb::StudyStatus {
                            studies: s.iter().map(info_to_pb).collect(),
                        };
                        (Ok(msg), finished)
                    }
                    Err(e) => (Err(Status::from(e)), true),
                };
                if end {
                    // The last value stays readable by the watchers holding a receiver.
                    hub.studies.lock().expect("status hub lock").remove(&name);
                    tx.send_replace(Some((snap, true)));
                    return;
                }
                tx.send_if_modified(|cur| {
                    let changed = !matches!((&*cur, &snap), (Some((Ok(a), _)), Ok(b)) if a == b);
                    if changed {
                        *cur = Some((snap, false));
                    }
                    changed
                });
                tokio::time::sleep(WATCH_POLL).await;
            }
        });
        rx
    }
}

impl Service {
    pub fn new(queue: Queue, lease_ttl: Duration, limits: Limits) -> Self {
        Service {
            queue,
            lease_ttl,
            limits,
            watches: Arc::new(StatusHub::default()),
        }
    }
}

/// `release` wins: a worker giving a job back has not run it.
fn fail_mode(release: bool, permanent: bool) -> FailMode {
    if release {
        FailMode::Release
    } else if permanent {
        FailMode::Permanent
    } else {
        FailMode::Retry
    }
}

fn key(l: Option<pb::LeaseRef>) -> std::result::Result<LeaseKey, Status> {
    let l = l.ok_or_else(|| Status::invalid_argument("missing field `lease`"))?;
    let secret = LeaseKey::parse_secret(&l.secret).ok_or_else(|| {
        Status::permission_denied(format!(
            "job {} of study {}: the lease carries no valid secret (field `secret`, as leased)",
            l.index, l.study_id
        ))
    })?;
    Ok(LeaseKey {
        study_id: l.study_id,
        index: l.index,
        attempt: l.attempt,
        secret,
    })
}

fn lease_ref(k: &LeaseKey) -> pb::LeaseRef {
    pb::LeaseRef {
        study_id: k.study_id,
        index: k.index,
        attempt: k.attempt,
        secret: k.secret_hex(),
    }
}

fn result_from_pb(r: pb::JobResult) -> StoredResult {
    StoredResult {
        metrics: pb::metrics_from_pb(r.metrics),
        artifact: r.artifact,
        run_seconds: r.run_seconds,
    }
}

fn result_to_pb(r: &StoredResult) -> pb::JobResult {
    pb::JobResult {
        metrics: pb::metrics_to_pb(&r.metrics),
        artifact: r.artifact.clone(),
        run_seconds: r.run_seconds,
    }
}

/// Converts a study's progress to its proto form.
pub fn info_to_pb(s: &StudyInfo) -> pb::StudyInfo {
    pb::StudyInfo {
        study_id: s.study_id,
        name: s.name.clone(),
        kind: s.kind.clone(),
        state: s.state.to_string(),
        job_count: s.job_count,
        counts: s
            .counts
            .iter()
            .map(|(k, v)| pb::StateCount {
                state: k.clone(),
                count: *v,
            })
            .collect(),
        jobs_per_second: s.jobs_per_second,
        eta_seconds: s.eta_seconds.unwrap_or(-1.0),
        failures: s
            .failures
            .iter()
            .map(|f| pb::FailureInfo {
                index: f.index,
                error: f.error.clone(),
                attempts: f.attempts,
            })
            .collect(),
        priority: s.priority,
        held: s.held.clone().unwrap_or_default(),
    }
}

/// Converts a study's progress back from its proto form; an unknown state is an error.
pub fn info_from_pb(s: pb::StudyInfo) -> Result<StudyInfo> {
    Ok(StudyInfo {
        live_workers_for_kind: None,
        held: Some(s.held).filter(|h| !h.is_empty()),
        study_id: s.study_id,
        name: s.name,
        kind: s.kind,
        state: StudyState::parse(&s.state)?,
        priority: s.priority,
        job_count: s.job_count,
        counts: s.counts.into_iter().map(|c| (c.state, c.count)).collect(),
        jobs_per_second: s.jobs_per_second,
        eta_seconds: (s.eta_seconds >= 0.0).then_some(s.eta_seconds),
        failures: s
            .failures
            .into_iter()
            .map(|f| queue::FailureInfo {
                index: f.index,
                error: f.error,
                attempts: f.attempts,
            })
            .collect(),
    })
}

type ChunkStream = Pin<Box<dyn Stream<Item = std::result::Result<pb::InputChunk, Status>> + Send>>;
type StatusStream =
    Pin<Box<dyn Stream<Item = std::result::Result<pb::StudyStatus, Status>> + Send>>;

#[tonic::async_trait]
impl Coordinator for Service {
    async fn register_worker(
        &self,
        req: Request<pb::RegisterWorkerRequest>,
    ) -> std::result::Result<Response<pb::RegisterWorkerResponse>, Status> {
        require(&req, Role::Worker, "RegisterWorker")?;
        let r = req.into_inner();
        limits::check_worker_name(&self.limits, &r.worker_name)?;
        if r.protocol_version != pb::PROTOCOL_VERSION {
            return Err(Error::Protocol(format!(
                "worker `{}` speaks protocol version {}, this coordinator speaks version {}: \
                 run a worker built from the same release as the coordinator",
                r.worker_name,
                r.protocol_version,
                pb::PROTOCOL_VERSION
            ))
            .into());
        }
        let ours = self.queue.pipeline_schema();
        if r.pipeline_schema.is_empty() {
            return Err(Error::Protocol(format!(
                "worker `{}` sent no pipeline_schema: a worker must announce the pipeline \
                 settings it was built with",
                r.worker_name
            ))
            .into());
        }
        if r.pipeline_schema != ours {
            let theirs: std::collections::BTreeSet<&str> = r.pipeline_schema.split(',').collect();
            let mine: std::collections::BTreeSet<&str> = ours.split(',').collect();
            let only_here: Vec<&str> = mine.difference(&theirs).copied().collect();
            let only_there: Vec<&str> = theirs.difference(&mine).copied().collect();
            return Err(Error::Protocol(format!(
                "worker `{}` was built with other pipeline settings than this coordinator \
                 (settings only the coordinator knows: [{}]; only the worker knows: [{}]; \
                 `defaults=` differs when the default values do): run a worker built from \
                 the same release as the coordinator",
                r.worker_name,
                only_here.join(", "),
                only_there.join(", ")
            ))
            .into());
        }
        let known = i2s_study::kinds::names();
        if let Some(bad) = r.kinds.iter().find(|k| !known.contains(&k.as_str())) {
            return Err(Error::BadRequest(format!(
                "worker `{}` declares study kind {bad:?}, which this coordinator does not know \
                 (known: {})",
                r.worker_name,
                known.join(", ")
            ))
            .into());
        }
        // A reconnecting worker keeps its id (`NAME-xxxxxxxx`, as given here): its
        // leases stay its own. Taking another worker's id gains nothing without the
        // leases' secrets.
        let resumed = r
            .resume_worker_id
            .strip_prefix(&format!("{}-", r.worker_name))
            .is_some_and(|h| h.len() == 8 && h.chars().all(|c| c.is_ascii_hexdigit()));
        let id = if resumed {
            r.resume_worker_id.clone()
        } else {
            format!("{}-{:08x}", r.worker_name, rand::random::<u32>())
        };
        self.queue
            .register_worker(&id, &r.worker_name, r.threads, r.kinds.clone())
            .await?;
        tracing::info!(worker = %id, threads = r.threads, kinds = ?r.kinds, "worker registered");
        let ttl = self.lease_ttl.as_secs_f64();
        Ok(Response::new(pb::RegisterWorkerResponse {
            worker_id: id,
            protocol_version: pb::PROTOCOL_VERSION,
            lease_ttl_s: ttl,
            heartbeat_interval_s: ttl / 3.0,
        }))
    }

    async fn lease_jobs(
        &self,
        req: Request<pb::LeaseJobsRequest>,
    ) -> std::result::Result<Response<pb::LeaseJobsResponse>, Status> {
        require(&req, Role::Worker, "LeaseJobs")?;
        let r = req.into_inner();
        let leased = self.queue.lease(&r.worker_id, r.max_jobs.min(1024)).await?;
        let jobs: Vec<pb::Job> = leased
            .iter()
            .map(|j| pb::Job {
                study_id: j.key.study_id,
                study_name: j.study.name.clone(),
                index: j.key.index,
                attempt: j.key.attempt,
                seed: j.seed,
                params_json: j.params_json.clone(),
                kind: j.study.kind.clone(),
                spec_json: j.study.spec_json.clone(),
                inputs: j
                    .study
                    .inputs
                    .iter()
                    .map(|i| pb::InputRef {
                        role: i.role.clone(),
                        name: i.name.clone(),
                        sha256: i.sha256.clone(),
                        size: i.size,
                    })
                    .collect(),
                baseline_index: j.baseline,
                lease_secret: j.key.secret_hex(),
            })
            .collect();
        // Only what fits one response is handed out: the rest is given back at once,
        // untried and uncharged, instead of failing the whole response after the leases
        // were taken.
        let budget = self.limits.max_message_bytes.saturating_sub(64 * 1024);
        let mut size = 0usize;
        let mut send = Vec::with_capacity(jobs.len());
        for (job, j) in jobs.into_iter().zip(&leased) {
            let len = prost::Message::encoded_len(&job) + 16;
            if send.is_empty() || size + len <= budget {
                size += len;
                send.push(job);
            } else {
                self.queue
                    .fail(&r.worker_id, j.key, "", FailMode::Release)
                    .await?;
            }
        }
        Ok(Response::new(pb::LeaseJobsResponse { jobs: send }))
    }

    async fn heartbeat(
        &self,
        req: Request<pb::HeartbeatRequest>,
    ) -> std::result::Result<Response<pb::HeartbeatResponse>, Status> {
        require(&req, Role::Worker, "Heartbeat")?;
        let r = req.into_inner();
        let keys = r
            .leases
            .into_iter()
            .map(|l| key(Some(l)))
            .collect::<std::result::Result<_, _>>()?;
        let lost = self.queue.heartbeat(&r.worker_id, keys).await?;
        Ok(Response::new(pb::HeartbeatResponse {
            lost: lost.iter().map(lease_ref).collect(),
        }))
    }

    async fn complete_jobs(
        &self,
        req: Request<pb::CompleteJobsRequest>,
    ) -> std::result::Result<Response<pb::CompleteJobsResponse>, Status> {
        require(&req, Role::Worker, "CompleteJobs")?;
        let r = req.into_inner();
        let mut done = Vec::with_capacity(r.completions.len());
        for c in r.completions {
            let k = key(c.lease)?;
            let res = c
                .result
                .ok_or_else(|| Status::invalid_argument("completion without field `result`"))?;
            done.push((k, result_from_pb(res)));
        }
        let outcomes = self.queue.complete(&r.worker_id, done).await?;
        Ok(Response::new(pb::CompleteJobsResponse {
            outcomes: outcomes
                .into_iter()
                .map(|o| match o {
                    CompletionOutcome::Accepted => pb::CompletionOutcome::Accepted as i32,
                    CompletionOutcome::Duplicate => pb::CompletionOutcome::Duplicate as i32,
                    CompletionOutcome::Rejected => pb::CompletionOutcome::Rejected as i32,
                })
                .collect(),
        }))
    }

    async fn fail_job(
        &self,
        req: Request<pb::FailJobRequest>,
    ) -> std::result::Result<Response<pb::FailJobResponse>, Status> {
        require(&req, Role::Worker, "FailJob")?;
        let r = req.into_inner();
        let k = key(r.lease)?;
        let o = self
            .queue
            .fail(&r.worker_id, k, &r.error, fail_mode(r.release, r.permanent))
            .await?;
        Ok(Response::new(pb::FailJobResponse {
            outcome: o.as_str().to_string(),
        }))
    }

    async fn fetch_baseline(
        &self,
        req: Request<pb::FetchBaselineRequest>,
    ) -> std::result::Result<Response<pb::JobResult>, Status> {
        require(&req, Role::Worker, "FetchBaseline")?;
        let r = req.into_inner();
        let b = queue::baseline_result(self.queue.read_pool(), r.study_id, r.index).await?;
        Ok(Response::new(result_to_pb(&b)))
    }

    type FetchInputStream = ChunkStream;

    async fn fetch_input(
        &self,
        req: Request<pb::FetchInputRequest>,
    ) -> std::result::Result<Response<Self::FetchInputStream>, Status> {
        require(&req, Role::Worker, "FetchInput")?;
        let sha = req.into_inner().sha256;
        let content = self.queue.input(&sha).await?;
        let total = content.len() as u64;
        let chunks: Vec<std::result::Result<pb::InputChunk, Status>> = if content.is_empty() {
            vec![Ok(pb::InputChunk {
                data: Vec::new(),
                total_size: 0,
            })]
        } else {
            content
                .chunks(CHUNK)
                .map(|c| {
                    Ok(pb::InputChunk {
                        data: c.to_vec(),
                        total_size: total,
                    })
                })
                .collect()
        };
        Ok(Response::new(Box::pin(tokio_stream::iter(chunks))))
    }

    async fn submit_study(
        &self,
        req: Request<pb::SubmitStudyRequest>,
    ) -> std::result::Result<Response<pb::SubmitStudyResponse>, Status> {
        require(&req, Role::Client, "SubmitStudy")?;
        let r = req.into_inner();
        let file = if r.spec_path.is_empty() {
            "study.toml".to_string()
        } else {
            r.spec_path
        };
        limits::check_input_sizes(
            &self.limits,
            &file,
            r.inputs.iter().map(|i| (i.name.as_str(), i.content.len())),
        )?;
        let contents: BTreeMap<String, Vec<u8>> =
            r.inputs.into_iter().map(|i| (i.name, i.content)).collect();
        // Parsing, validating and hashing the inputs is CPU work: off the async runtime.
        let (text, f) = (r.spec_toml, file.clone());
        let prepared = tokio::task::spawn_blocking(move || spec::prepare(&text, &f, &contents))
            .await
            .map_err(|e| Error::Transport(format!("{file}: preparing the study: {e}")))?
            .map_err(Error::from)?;
        limits::check_trial_count(&self.limits, &file, prepared.spec.trials.len())?;
        if let Some(why) = prepared.spec.kind().ok().and_then(|k| k.missing()) {
            tracing::warn!(
                study = %prepared.spec.name,
                kind = %prepared.spec.kind,
                "workers of this release do not run this kind ({why}); its jobs wait for a worker that declares it"
            );
        }
        let o = self.queue.submit(prepared).await?;
        Ok(Response::new(pb::SubmitStudyResponse {
            study_id: o.study_id,
            study_name: o.name,
            spec_hash: o.hash,
            job_count: o.job_count,
            created: o.created,
        }))
    }

    async fn get_study_status(
        &self,
        req: Request<pb::GetStudyStatusRequest>,
    ) -> std::result::Result<Response<pb::StudyStatus>, Status> {
        require(&req, Role::Client, "GetStudyStatus")?;
        let s = req.into_inner().study;
        let infos = self
            .queue
            .status((!s.is_empty()).then_some(s.as_str()))
            .await?;
        Ok(Response::new(pb::StudyStatus {
            studies: infos.iter().map(info_to_pb).collect(),
        }))
    }

    type WatchStudyStream = StatusStream;

    async fn watch_study(
        &self,
        req: Request<pb::WatchStudyRequest>,
    ) -> std::result::Result<Response<Self::WatchStudyStream>, Status> {
        require(&req, Role::Client, "WatchStudy")?;
        let name = req.into_inner().study;
        // Fail early on an unknown study.
        self.queue.status(Some(&name)).await?;
        let mut status = self.watches.subscribe(&self.queue, &name);
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tokio::spawn(async move {
            // Counted while it runs; it ends with its study or as soon as its client
            // goes away (a dropped stream closes the channel), not at its next change.
            struct Open;
            impl Drop for Open {
                fn drop(&mut self) {
                    crate::telemetry::global().watch_streams.dec();
                }
            }
            crate::telemetry::global().watch_streams.inc();
            let _open = Open;
            loop {
                let snap = status.borrow_and_update().clone();
                if let Some((msg, last)) = snap {
                    if tx.send(msg).await.is_err() || last {
                        return;
                    }
                }
                tokio::select! {
                    _ = tx.closed() => return,
                    // An error only when the reader has ended and its last value was
                    // seen already (an unseen one is returned first).
                    changed = status.changed() => if changed.is_err() { return },
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn cancel_study(
        &self,
        req: Request<pb::CancelStudyRequest>,
    ) -> std::result::Result<Response<pb::CancelStudyResponse>, Status> {
        require(&req, Role::Client, "CancelStudy")?;
        let n = self.queue.cancel(&req.into_inner().study).await?;
        Ok(Response::new(pb::CancelStudyResponse { cancelled_jobs: n }))
    }

    async fn delete_study(
        &self,
        req: Request<pb::DeleteStudyRequest>,
    ) -> std::result::Result<Response<pb::DeleteStudyResponse>, Status> {
        require(&req, Role::Client, "DeleteStudy")?;
        let o = self.queue.delete(&req.into_inner().study).await?;
        Ok(Response::new(pb::DeleteStudyResponse {
            jobs: o.jobs,
            inputs: o.inputs,
            input_bytes: o.input_bytes,
        }))
    }
}

/// A running server.
pub struct ServerHandle {
    pub addr: SocketAddr,
    pub queue: Queue,
    /// Where the plaintext health-only service listens, if asked for.
    pub health_addr: Option<SocketAddr>,
    tls: bool,
    shutdown: Option<tokio::sync::watch::Sender<bool>>,
    task: tokio::task::JoinHandle<()>,
    health_task: Option<tokio::task::JoinHandle<()>>,
}

impl ServerHandle {
    /// The URL workers connect to (`https://` when the server has TLS).
    pub fn url(&self) -> String {
        format!(
            "{}://{}",
            if self.tls { "https" } else { "http" },
            self.addr
        )
    }
    /// Stops serving and waits for the server task.
    pub async fn stop(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(true);
        }
        let _ = self.task.await;
        if let Some(h) = self.health_task.take() {
            let _ = h.await;
        }
    }
}

/// How to serve, beyond the queue's settings.
#[derive(Debug, Clone, Default)]
pub struct ServeOptions {
    pub security: Security,
    /// Also serve the gRPC health service alone, in plaintext, here (for probes that
    /// cannot speak TLS, such as the kubelet's).
    pub health_listen: Option<String>,
}

async fn bind(listen: &str) -> Result<TcpListener> {
    TcpListener::bind(listen).await.map_err(|e| Error::Io {
        path: listen.to_string(),
        source: e,
    })
}

/// Binds `listen` (port 0 for any), opens the queue and serves until stopped, on
/// loopback without tokens or TLS. A background task reaps expired leases every second.
pub async fn start(
    db: &std::path::Path,
    listen: &str,
    config: queue::QueueConfig,
) -> Result<ServerHandle> {
    start_with(db, listen, config, ServeOptions::default()).await
}

/// [`start`] with tokens, TLS and a health port ([`ServeOptions`]). A non-loopback
/// `listen` without TLS and tokens is refused unless `--insecure`.
pub async fn start_with(
    db: &std::path::Path,
    listen: &str,
    config: queue::QueueConfig,
    opts: ServeOptions,
) -> Result<ServerHandle> {
    let lease_ttl = config.lease_ttl;
    let limits = config.limits.clone();
    let tls = match &opts.security.tls {
        Some(t) => Some(t.config()?),
        None => None,
    };
    let listener = bind(listen).await?;
    let addr = listener.local_addr().map_err(|e| Error::Io {
        path: listen.to_string(),
        source: e,
    })?;
    opts.security.check_exposure(listen, &[addr])?;
    let queue = Queue::open(db, config).await?;
    let svc = CoordinatorServer::new(Service::new(queue.clone(), lease_ttl, limits.clone()))
        .max_decoding_message_size(limits.max_message_bytes)
        .max_encoding_message_size(limits.max_message_bytes);
    let svc = tonic::service::interceptor::InterceptedService::new(
        svc,
        Authenticator::new(opts.security.tokens.clone()),
    );
    let (health, health_svc) = tonic_health::server::health_reporter();
    health.set_serving::<CoordinatorServer<Service>>().await;
    let (tx, rx) = tokio::sync::watch::channel(false);
    let reaper_q = queue.clone();
    let reaper = tokio::spawn(async move {
        let mut iv = tokio::time::interval(Duration::from_secs(1));
        loop {
            iv.tick().await;
            if reaper_q.reap().await.is_err() {
                return;
            }
        }
    });
    let mut builder = tonic::transport::Server::builder().tcp_nodelay(true);
    if let Some(t) = tls.clone() {
        builder = builder
            .tls_config(t)
            .map_err(|e| Error::Transport(format!("TLS settings: {e}")))?;
    }
    let router = builder.add_service(health_svc.clone()).add_service(svc);
    let mut stop_main = rx.clone();
    let task = tokio::spawn(async move {
        let r = router
            .serve_with_incoming_shutdown(
                TcpIncoming::from(listener).with_nodelay(Some(true)),
                async move {
                    let _ = stop_main.wait_for(|s| *s).await;
                },
            )
            .await;
        reaper.abort();
        if let Err(e) = r {
            tracing::error!("server stopped: {e}");
        }
    });
    let (health_addr, health_task) = match &opts.health_listen {
        Some(h) => {
            let l = bind(h).await?;
            let a = l.local_addr().map_err(|e| Error::Io {
                path: h.clone(),
                source: e,
            })?;
            let mut stop_health = rx.clone();
            let t = tokio::spawn(async move {
                let r = tonic::transport::Server::builder()
                    .add_service(health_svc)
                    .serve_with_incoming_shutdown(TcpIncoming::from(l), async move {
                        let _ = stop_health.wait_for(|s| *s).await;
                    })
                    .await;
                if let Err(e) = r {
                    tracing::error!("health server stopped: {e}");
                }
            });
            tracing::info!(addr = %a, "gRPC health service (plaintext, health only)");
            (Some(a), Some(t))
        }
        None => (None, None),
    };
    tracing::info!(
        %addr,
        db = %db.display(),
        tls = tls.is_some(),
        tokens = opts.security.tokens.as_ref().is_some_and(|t| !t.is_empty()),
        "coordinator serving"
    );
    Ok(ServerHandle {
        addr,
        queue,
        health_addr,
        tls: tls.is_some(),
        shutdown: Some(tx),
        task,
        health_task,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A released job was not run, whatever else the request says.
    #[test]
    fn release_wins_over_permanent() {
        assert_eq!(fail_mode(true, true), FailMode::Release);
        assert_eq!(fail_mode(true, false), FailMode::Release);
        assert_eq!(fail_mode(false, true), FailMode::Permanent);
        assert_eq!(fail_mode(false, false), FailMode::Retry);
    }
}
