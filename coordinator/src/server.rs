//! The gRPC service: converts proto messages at the edge and calls the queue.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::pin::Pin;
use std::time::Duration;

use futures::Stream;
use i2s_proto as pb;
use i2s_proto::coordinator_server::{Coordinator, CoordinatorServer};
use tokio::net::TcpListener;
use tonic::transport::server::TcpIncoming;
use tonic::{Request, Response, Status};

use crate::queue::{
    self, CompletionOutcome, FailMode, LeaseKey, Queue, StoredResult, StudyInfo, StudyState,
};
use crate::spec;
use crate::{Error, Result};

/// Largest gRPC message accepted or sent (study submissions carry trial files).
pub const MAX_MESSAGE_BYTES: usize = 256 * 1024 * 1024;
const CHUNK: usize = 256 * 1024;

/// The service state.
#[derive(Clone)]
pub struct Service {
    queue: Queue,
    lease_ttl: Duration,
}

impl Service {
    pub fn new(queue: Queue, lease_ttl: Duration) -> Self {
        Service { queue, lease_ttl }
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
    Ok(LeaseKey {
        study_id: l.study_id,
        index: l.index,
        attempt: l.attempt,
    })
}

fn lease_ref(k: &LeaseKey) -> pb::LeaseRef {
    pb::LeaseRef {
        study_id: k.study_id,
        index: k.index,
        attempt: k.attempt,
    }
}

fn result_from_pb(r: pb::JobResult) -> StoredResult {
    StoredResult {
        metrics: r.metrics.into_iter().map(|m| (m.name, m.value)).collect(),
        artifact: r.artifact,
        run_seconds: r.run_seconds,
    }
}

fn result_to_pb(r: &StoredResult) -> pb::JobResult {
    pb::JobResult {
        metrics: r
            .metrics
            .iter()
            .map(|(k, v)| pb::Metric {
                name: k.clone(),
                value: *v,
            })
            .collect(),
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
    }
}

/// Converts a study's progress back from its proto form; an unknown state is an error.
pub fn info_from_pb(s: pb::StudyInfo) -> Result<StudyInfo> {
    Ok(StudyInfo {
        live_workers_for_kind: None,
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
        let r = req.into_inner();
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
        let ours = i2s_study::settings::schema_fingerprint();
        if !r.pipeline_schema.is_empty() && r.pipeline_schema != ours {
            let theirs: std::collections::BTreeSet<&str> = r.pipeline_schema.split(',').collect();
            let mine: std::collections::BTreeSet<&str> = ours.split(',').collect();
            let only_here: Vec<&str> = mine.difference(&theirs).copied().collect();
            let only_there: Vec<&str> = theirs.difference(&mine).copied().collect();
            return Err(Error::Protocol(format!(
                "worker `{}` was built with other pipeline settings than this coordinator \
                 (settings only the coordinator knows: [{}]; only the worker knows: [{}]): \
                 run a worker built from the same release as the coordinator",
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
        let id = format!("{}-{:08x}", r.worker_name, rand::random::<u32>());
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
        let r = req.into_inner();
        let jobs = self.queue.lease(&r.worker_id, r.max_jobs.min(1024)).await?;
        let jobs = jobs
            .into_iter()
            .map(|j| pb::Job {
                study_id: j.key.study_id,
                study_name: j.study.name.clone(),
                index: j.key.index,
                attempt: j.key.attempt,
                seed: j.seed,
                params_json: j.params_json,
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
                baseline_index: j.baseline.as_ref().map(|b| b.0),
                baseline_result: j.baseline.as_ref().map(|b| result_to_pb(&b.1)),
            })
            .collect();
        Ok(Response::new(pb::LeaseJobsResponse { jobs }))
    }

    async fn heartbeat(
        &self,
        req: Request<pb::HeartbeatRequest>,
    ) -> std::result::Result<Response<pb::HeartbeatResponse>, Status> {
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

    type FetchInputStream = ChunkStream;

    async fn fetch_input(
        &self,
        req: Request<pb::FetchInputRequest>,
    ) -> std::result::Result<Response<Self::FetchInputStream>, Status> {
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
        let r = req.into_inner();
        let contents: BTreeMap<String, Vec<u8>> =
            r.inputs.into_iter().map(|i| (i.name, i.content)).collect();
        let file = if r.spec_path.is_empty() {
            "study.toml".to_string()
        } else {
            r.spec_path
        };
        let prepared = spec::prepare(&r.spec_toml, &file, &contents).map_err(Error::from)?;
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
        let name = req.into_inner().study;
        // Fail early on an unknown study.
        self.queue.status(Some(&name)).await?;
        let queue = self.queue.clone();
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
            let mut last = None;
            loop {
                if tx.is_closed() {
                    return;
                }
                let s = match queue.status(Some(&name)).await {
                    Ok(s) => s,
                    Err(e) => {
                        let _ = tx.send(Err(Status::from(e))).await;
                        return;
                    }
                };
                let finished = s.iter().all(|i| i.state != StudyState::Active);
                let msg = pb::StudyStatus {
                    studies: s.iter().map(info_to_pb).collect(),
                };
                if last.as_ref() != Some(&msg) || finished {
                    if tx.send(Ok(msg.clone())).await.is_err() {
                        return;
                    }
                    last = Some(msg);
                }
                if finished {
                    return;
                }
                tokio::select! {
                    _ = tx.closed() => return,
                    _ = tokio::time::sleep(Duration::from_millis(250)) => {}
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
        let n = self.queue.cancel(&req.into_inner().study).await?;
        Ok(Response::new(pb::CancelStudyResponse { cancelled_jobs: n }))
    }
}

/// A running server.
pub struct ServerHandle {
    pub addr: SocketAddr,
    pub queue: Queue,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
}

impl ServerHandle {
    /// The URL workers connect to.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }
    /// Stops serving and waits for the server task.
    pub async fn stop(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        let _ = self.task.await;
    }
}

/// Binds `listen` (port 0 for any), opens the queue and serves until stopped. A
/// background task reaps expired leases every second.
pub async fn start(
    db: &std::path::Path,
    listen: &str,
    config: queue::QueueConfig,
) -> Result<ServerHandle> {
    let lease_ttl = config.lease_ttl;
    let queue = Queue::open(db, config).await?;
    let listener = TcpListener::bind(listen).await.map_err(|e| Error::Io {
        path: listen.to_string(),
        source: e,
    })?;
    let addr = listener.local_addr().map_err(|e| Error::Io {
        path: listen.to_string(),
        source: e,
    })?;
    let svc = CoordinatorServer::new(Service::new(queue.clone(), lease_ttl))
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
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
    let task = tokio::spawn(async move {
        let r = tonic::transport::Server::builder()
            .tcp_nodelay(true)
            .add_service(svc)
            .serve_with_incoming_shutdown(
                TcpIncoming::from(listener).with_nodelay(Some(true)),
                async {
                    let _ = rx.await;
                },
            )
            .await;
        reaper.abort();
        if let Err(e) = r {
            tracing::error!("server stopped: {e}");
        }
    });
    tracing::info!(%addr, db = %db.display(), "coordinator serving");
    Ok(ServerHandle {
        addr,
        queue,
        shutdown: Some(tx),
        task,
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
