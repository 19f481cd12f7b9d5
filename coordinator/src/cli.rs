//! The logic of the CLI commands; `main.rs` only parses arguments and calls these.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use i2s_proto as pb;
use i2s_proto::coordinator_client::CoordinatorClient;
use i2s_worker::auth::{Client, ClientAuth};
use i2s_worker::client::WorkerConfig;
use i2s_worker::executor::Executor;

use crate::queue::{self, QueueConfig, StudyInfo};
use crate::queue::{JobState, StudyState};
use crate::server;
use crate::spec;
use crate::{Error, Result};

/// One line describing a study's progress.
pub fn status_line(s: &StudyInfo) -> String {
    let counts: Vec<String> = JobState::ALL
        .into_iter()
        .filter(|k| s.count(*k) > 0)
        .map(|k| format!("{k} {}", s.count(k)))
        .collect();
    let eta = match s.eta_seconds {
        Some(e) if s.state == StudyState::Active => format!(", ETA {}", crate::human::fmt_secs(e)),
        _ => String::new(),
    };
    let open = s.job_count.saturating_sub(s.finished_jobs());
    let idle = match s.live_workers_for_kind {
        Some(0) if s.state == StudyState::Active && open > 0 => format!(
            " — no worker seen in the last {:.0} s runs `{}` studies",
            crate::queue::WORKER_SEEN_S,
            s.kind
        ),
        _ => String::new(),
    };
    let held = if s.held.is_some() {
        " — not leased: stored by a build of other pipeline defaults"
    } else {
        ""
    };
    format!(
        "{} [{}] {}: {}/{} finished ({}), {:.1} jobs/s{eta}{idle}{held}",
        s.name,
        s.kind,
        s.state,
        s.finished_jobs(),
        s.job_count,
        counts.join(", "),
        s.jobs_per_second
    )
}

/// Full status text: the line plus failures with their errors.
pub fn status_text(s: &StudyInfo) -> String {
    let mut t = status_line(s);
    if let Some(why) = &s.held {
        t.push_str(&format!("\n  {why}"));
    }
    for f in &s.failures {
        t.push_str(&format!(
            "\n  failed job {} after {} attempts: {}",
            f.index, f.attempts, f.error
        ));
    }
    t
}

/// Shows progress of `name` until the study is no longer active.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    last_plain: Instant,
}

impl Progress {
    pub fn new(total: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template("{bar:40.cyan/blue} {pos}/{len} {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            b
        });
        Progress {
            bar,
            last_plain: Instant::now() - Duration::from_secs(60),
        }
    }
    pub fn update(&mut self, s: &StudyInfo) {
        match &self.bar {
            Some(b) => {
                b.set_length(s.job_count);
                b.set_position(s.finished_jobs());
                b.set_message(format!(
                    "{:.1} jobs/s, failed {}{}",
                    s.jobs_per_second,
                    s.count(JobState::Failed),
                    s.eta_seconds
                        .map(|e| format!(", ETA {}", crate::human::fmt_secs(e)))
                        .unwrap_or_default()
                ));
            }
            None => {
                if self.last_plain.elapsed() >= Duration::from_secs(2) || !s.state.is_open() {
                    eprintln!("{}", status_line(s));
                    self.last_plain = Instant::now();
                }
            }
        }
    }
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
}

/// Options of `coordinator run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub spec: PathBuf,
    pub db: PathBuf,
    pub workers: usize,
    pub listen: String,
    pub out_dir: Option<PathBuf>,
    pub queue: QueueConfig,
}

/// What `run` did.
#[derive(Debug, Clone)]
pub struct RunSummary {
    pub study: StudyInfo,
    /// Every job of the study, as exported.
    pub rows: Vec<queue::ExportRow>,
    pub results_csv: PathBuf,
    pub results_json: PathBuf,
    /// SVG plots written next to them ([`crate::plots`]).
    pub plots: Vec<PathBuf>,
}

/// `run STUDY.toml`: serve, submit, start local workers, show progress, export results
/// when the study is finished. Running the same spec again resumes it.
pub async fn run(opts: RunOptions, executor: Arc<dyn Executor>) -> Result<RunSummary> {
    run_with_http(opts, executor, None).await
}

/// [`run`], with the dashboard ([`crate::http`]) served on `http` while it runs.
pub async fn run_with_http(
    opts: RunOptions,
    executor: Arc<dyn Executor>,
    http: Option<crate::http::HttpOptions>,
) -> Result<RunSummary> {
    if let Some(h) = &http {
        crate::http::check_listen(&h.listen, h.insecure).await?;
    }
    let (text, inputs) = spec::read_study_file(&opts.spec)?;
    let prepared = spec::prepare(&text, &opts.spec.display().to_string(), &inputs)?;
    let name = prepared.spec.name.clone();
    // The local workers lease only the kinds they run: a study of another kind would
    // wait for ever.
    let kind = prepared.spec.kind()?;
    let runs = executor.kinds();
    if !runs.is_empty() && !runs.iter().any(|k| k == kind.name()) {
        return Err(Error::Spec(format!(
            "{}: study kind `{}` cannot run on this build's local workers: {}",
            opts.spec.display(),
            kind.name(),
            kind.missing().unwrap_or("not among the kinds they run")
        )));
    }
    // Every trial read and its marker set resolved before anything is stored.
    for note in spec::check_trials(&prepared)
        .map_err(|e| Error::Spec(format!("{}: {e}", opts.spec.display())))?
    {
        eprintln!("{note}");
    }
    // Local workers only, on loopback, with tokens made for this run.
    let (tokens, worker_token, _client_token) = crate::auth::Tokens::generate();
    let srv = server::start_with(
        &opts.db,
        &opts.listen,
        opts.queue.clone(),
        server::ServeOptions {
            security: crate::auth::Security {
                tokens: Some(tokens),
                ..Default::default()
            },
            health_listen: None,
        },
    )
    .await?;
    let dashboard = match &http {
        Some(h) => {
            let d = crate::http::start(srv.queue.clone(), h).await?;
            eprintln!("dashboard: {}", d.url());
            Some(d)
        }
        None => None,
    };
    let sub = srv.queue.submit(prepared).await?;
    if sub.created {
        eprintln!(
            "study `{name}`: {} jobs enumerated into {}",
            sub.job_count,
            opts.db.display()
        );
    } else {
        eprintln!(
            "study `{name}`: resuming the stored study ({} jobs) in {}",
            sub.job_count,
            opts.db.display()
        );
    }
    let cache = opts
        .db
        .parent()
        .map(|p| p.join(".i2s-cache"))
        .unwrap_or_else(|| PathBuf::from(".i2s-cache"));
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let mut handles = Vec::new();
    for i in 0..opts.workers.max(1) {
        let mut cfg = WorkerConfig::new(srv.url(), 1);
        cfg.name = format!("local-{i}");
        cfg.cache_dir = cache.clone();
        cfg.auth.token = Some(worker_token.clone());
        let ex = executor.clone();
        let mut rx = stop_rx.clone();
        handles.push(tokio::spawn(async move {
            i2s_worker::client::run(cfg, ex, async move {
                let _ = rx.changed().await;
            })
            .await
        }));
    }
    let mut progress = Progress::new(sub.job_count);
    let info = loop {
        let s = srv.queue.status(Some(&name)).await?;
        let mut s = s
            .into_iter()
            .next()
            .ok_or_else(|| Error::NotFound(name.clone()))?;
        // The local workers run this kind (checked above); they may not have registered
        // yet at the first lines.
        s.live_workers_for_kind = None;
        progress.update(&s);
        if !s.state.is_open() {
            break s;
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(200)) => {}
            _ = tokio::signal::ctrl_c() => {
                progress.finish();
                eprintln!("interrupted: finished jobs are kept; run the same command again to resume");
                let _ = stop_tx.send(true);
                for h in handles { let _ = h.await; }
                if let Some(d) = dashboard { d.stop().await; }
                srv.stop().await;
                return Err(Error::Transport("interrupted".into()));
            }
        }
    };
    progress.finish();
    let _ = stop_tx.send(true);
    for h in handles {
        if let Ok(Err(e)) = h.await {
            tracing::warn!("local worker: {e}");
        }
    }
    // Some kinds' plots draw each job's curves artifact (one per job, small).
    let with_artifacts = kind.plots_need_artifacts();
    let mut rows = srv.queue.export(&name, with_artifacts).await?;
    let out = opts.out_dir.clone().unwrap_or_else(|| {
        opts.db
            .parent()
            .unwrap_or(Path::new("."))
            .join(format!("{name}-results"))
    });
    std::fs::create_dir_all(&out).map_err(|e| Error::Io {
        path: out.display().to_string(),
        source: e,
    })?;
    let csv = out.join("results.csv");
    let json = out.join("results.json");
    for (p, text) in [
        (&csv, crate::export::to_csv(&rows)),
        (&json, crate::export::to_json(&rows)),
    ] {
        std::fs::write(p, text).map_err(|e| Error::Io {
            path: p.display().to_string(),
            source: e,
        })?;
    }
    // Plots are a by-product: failing to draw them loses nothing else.
    let plots = kind.plots(&rows, &out.join("plots")).unwrap_or_else(|e| {
        tracing::warn!("plots not written: {e}");
        Vec::new()
    });
    if with_artifacts {
        for r in &mut rows {
            r.artifact = None;
        }
    }
    if let Some(d) = dashboard {
        d.stop().await;
    }
    srv.stop().await;
    Ok(RunSummary {
        study: info,
        rows,
        results_csv: csv,
        results_json: json,
        plots,
    })
}

/// Connects a CLI client to a coordinator, with the token and TLS settings of the
/// environment (`I2S_TOKEN_FILE` or `I2S_TOKEN`, `I2S_TLS_CA`, ...; see
/// [`ClientAuth::from_env`]).
pub async fn client(url: &str) -> Result<Client> {
    let auth = ClientAuth::from_env().map_err(worker_err)?;
    client_with(url, &auth).await
}

/// Connects a CLI client to a coordinator with explicit token and TLS settings.
pub async fn client_with(url: &str, auth: &ClientAuth) -> Result<Client> {
    let ch = auth
        .endpoint(url)
        .map_err(worker_err)?
        .connect()
        .await
        .map_err(|e| Error::Transport(format!("cannot reach coordinator at {url}: {e}")))?;
    Ok(
        CoordinatorClient::with_interceptor(ch, auth.interceptor().map_err(worker_err)?)
            .max_decoding_message_size(server::MAX_MESSAGE_BYTES)
            .max_encoding_message_size(server::MAX_MESSAGE_BYTES),
    )
}

fn worker_err(e: i2s_worker::Error) -> Error {
    match e {
        i2s_worker::Error::Io { path, source } => Error::Io {
            path: path.display().to_string(),
            source,
        },
        i2s_worker::Error::Input(m) => Error::BadRequest(m),
        i2s_worker::Error::Rpc(m) => Error::Transport(m),
    }
}

fn status_err(s: tonic::Status) -> Error {
    Error::Transport(s.message().to_string())
}

/// `submit STUDY.toml --coordinator URL`: validates locally, then sends the spec and
/// its input files.
pub async fn submit(spec_path: &Path, url: &str) -> Result<pb::SubmitStudyResponse> {
    submit_with(spec_path, url, &spec::InputPolicy::default()).await
}

/// [`submit`], with the folders inputs may come from ([`spec::InputPolicy`]): only
/// the study's folder by default, since a coordinator's clients can download them.
pub async fn submit_with(
    spec_path: &Path,
    url: &str,
    policy: &spec::InputPolicy,
) -> Result<pb::SubmitStudyResponse> {
    let (text, inputs) = spec::read_study_file_within(spec_path, policy)?;
    // Validate before sending: errors name the local file.
    let prepared = spec::prepare(&text, &spec_path.display().to_string(), &inputs)?;
    let kind = prepared.spec.kind()?;
    if let Some(why) = kind.missing() {
        eprintln!(
            "note: workers of this release do not run `{}` studies ({why}); its jobs wait \
             for a worker that declares the kind",
            kind.name()
        );
    }
    // Every trial read and its marker set resolved before anything is sent.
    for note in spec::check_trials(&prepared)
        .map_err(|e| Error::Spec(format!("{}: {e}", spec_path.display())))?
    {
        eprintln!("{note}");
    }
    let mut c = client(url).await?;
    let r = c
        .submit_study(pb::SubmitStudyRequest {
            spec_toml: text,
            spec_path: spec_path.display().to_string(),
            inputs: inputs
                .into_iter()
                .map(|(name, content)| pb::InputFile {
                    role: String::new(),
                    name,
                    content,
                })
                .collect(),
        })
        .await
        .map_err(status_err)?;
    Ok(r.into_inner())
}

/// Where the status/cancel commands read from.
#[derive(Debug, Clone)]
pub enum Source {
    Db(PathBuf),
    Coordinator(String),
}

/// Status of one or all studies.
pub async fn status(src: &Source, study: Option<&str>) -> Result<Vec<StudyInfo>> {
    match src {
        Source::Db(p) => {
            let pool = queue::open_read_only(p).await?;
            queue::status(&pool, study).await
        }
        Source::Coordinator(url) => {
            let mut c = client(url).await?;
            let r = c
                .get_study_status(pb::GetStudyStatusRequest {
                    study: study.unwrap_or_default().to_string(),
                })
                .await
                .map_err(status_err)?;
            r.into_inner()
                .studies
                .into_iter()
                .map(server::info_from_pb)
                .collect()
        }
    }
}

/// `status --watch`: progress until the study is no longer active.
pub async fn watch(src: &Source, study: &str) -> Result<StudyInfo> {
    let first = status(src, Some(study))
        .await?
        .into_iter()
        .next()
        .ok_or_else(|| Error::NotFound(study.into()))?;
    let mut p = Progress::new(first.job_count);
    match src {
        Source::Coordinator(url) => {
            let mut c = client(url).await?;
            let mut stream = c
                .watch_study(pb::WatchStudyRequest {
                    study: study.into(),
                })
                .await
                .map_err(status_err)?
                .into_inner();
            let mut last = first;
            while let Some(msg) = stream.message().await.map_err(status_err)? {
                if let Some(s) = msg.studies.into_iter().next() {
                    last = server::info_from_pb(s)?;
                    p.update(&last);
                }
            }
            p.finish();
            Ok(last)
        }
        Source::Db(_) => loop {
            let s = status(src, Some(study))
                .await?
                .into_iter()
                .next()
                .ok_or_else(|| Error::NotFound(study.into()))?;
            p.update(&s);
            if !s.state.is_open() {
                p.finish();
                return Ok(s);
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        },
    }
}

/// The queue of a database that must exist already (a command on a stored study).
async fn open_existing(db: &Path) -> Result<queue::Queue> {
    if !db.exists() {
        return Err(Error::NotFound(format!(
            "{}: no such database",
            db.display()
        )));
    }
    queue::Queue::open(db, QueueConfig::default()).await
}

/// `extend`: raises a stored Monte Carlo study's N ([`queue::Queue::extend`]).
pub async fn extend(db: &Path, study: &str, n: u64) -> Result<queue::ExtendOutcome> {
    open_existing(db).await?.extend(study, n).await
}

/// `delete STUDY`: through the serving coordinator, or on a database no coordinator
/// serves.
pub async fn delete(src: &Source, study: &str) -> Result<queue::DeleteOutcome> {
    match src {
        Source::Db(p) => {
            let q = open_existing(p).await?;
            q.delete(study).await
        }
        Source::Coordinator(url) => {
            let mut c = client(url).await?;
            let r = c
                .delete_study(pb::DeleteStudyRequest {
                    study: study.into(),
                })
                .await
                .map_err(status_err)?
                .into_inner();
            Ok(queue::DeleteOutcome {
                jobs: r.jobs,
                inputs: r.inputs,
                input_bytes: r.input_bytes,
            })
        }
    }
}

/// Cancels a study.
pub async fn cancel(src: &Source, study: &str) -> Result<u64> {
    match src {
        Source::Db(p) => {
            let q = open_existing(p).await?;
            q.cancel(study).await
        }
        Source::Coordinator(url) => {
            let mut c = client(url).await?;
            let r = c
                .cancel_study(pb::CancelStudyRequest {
                    study: study.into(),
                })
                .await
                .map_err(status_err)?;
            Ok(r.into_inner().cancelled_jobs)
        }
    }
}
