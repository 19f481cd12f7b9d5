//! The SQLite job queue.
//!
//! One writer task owns the only write connection and runs every mutation inside
//! `BEGIN IMMEDIATE … COMMIT`; commands that arrive while a transaction runs are
//! grouped into the next one (group commit), so throughput follows batch size, not
//! worker count, and "database is locked" cannot happen between our own writers.
//! Reads (status, export, inputs) go through a small pool of read connections (WAL).
//!
//! Job states: `waiting` (for the baseline) → `pending` → `leased` → `done` | `failed`,
//! plus `cancelled`. Each lease increments `attempt`, the fencing token: a completion,
//! failure or heartbeat carrying another token changes nothing. An expired lease or a
//! failed attempt goes back to `pending` (with backoff) while failures < max_attempts,
//! else to `failed` with the last error; a failure the worker reports as deterministic
//! ([`FailMode::Permanent`]) goes to `failed` at once. A failed baseline fails its
//! dependents naming the baseline.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde_json::Value;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Connection, Row, SqliteConnection, SqlitePool};
use tokio::sync::{mpsc, oneshot};

pub use i2s_study::job::{ExportRow, JobState, StudyState};

use crate::spec::PreparedStudy;
use crate::{Error, Result};

/// Queue timing settings.
#[derive(Debug, Clone)]
pub struct QueueConfig {
    /// How long a lease lives without a heartbeat.
    pub lease_ttl: Duration,
    /// Backoff after the first failure; doubled per failure.
    pub retry_base: Duration,
    /// Upper bound of the backoff.
    pub retry_max: Duration,
    /// Largest study accepted, in jobs (Monte Carlo N and baselines included): a larger
    /// one is refused at submission, before anything is enumerated or stored.
    pub max_jobs_per_study: u64,
    /// What one request may carry (metrics, artifacts, names, inputs).
    pub limits: crate::limits::Limits,
    /// A worker not seen this long, holding no lease, is removed from `workers`.
    pub worker_ttl: Duration,
    /// Largest the database may grow, bytes (`--max-db-bytes`; SQLite
    /// `max_page_count`); beyond it writes fail as on a full disk. None: the disk's size.
    pub max_db_bytes: Option<u64>,
    /// This build's default `[pipeline]` settings as JSON
    /// ([`i2s_study::settings::defaults_json`]). They and their fingerprint (what its
    /// workers must announce) are stored with every study submitted; a stored study of
    /// another fingerprint (its done jobs computed with other defaults) is not resumed,
    /// leased or extended, and the refusal names the defaults that differ.
    pub pipeline_defaults: String,
}

/// Seconds between housekeeping passes (worker pruning, WAL checkpoint).
const HOUSEKEEPING_S: f64 = 60.0;

/// Default of [`QueueConfig::max_jobs_per_study`].
pub const MAX_JOBS_PER_STUDY: u64 = 1_000_000;

impl Default for QueueConfig {
    fn default() -> Self {
        QueueConfig {
            lease_ttl: Duration::from_secs(30),
            retry_base: Duration::from_millis(500),
            retry_max: Duration::from_secs(60),
            max_jobs_per_study: MAX_JOBS_PER_STUDY,
            limits: crate::limits::Limits::default(),
            worker_ttl: Duration::from_secs(24 * 3600),
            max_db_bytes: None,
            pipeline_defaults: i2s_study::settings::defaults_json(),
        }
    }
}

/// Seconds since the epoch.
pub fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Identifies one lease of one job: the job, its attempt (the fencing token) and the
/// lease's random secret, which only the holder was told.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct LeaseKey {
    pub study_id: i64,
    pub index: u64,
    pub attempt: u64,
    pub secret: u128,
}

impl LeaseKey {
    /// The secret as stored and sent: 32 lowercase hex digits.
    pub fn secret_hex(&self) -> String {
        format!("{:032x}", self.secret)
    }
    /// Parses a secret as sent; anything but 1–32 hex digits is `None`.
    pub fn parse_secret(s: &str) -> Option<u128> {
        (!s.is_empty() && s.len() <= 32)
            .then(|| u128::from_str_radix(s, 16).ok())
            .flatten()
    }
}

/// A stored job result.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StoredResult {
    pub metrics: BTreeMap<String, f64>,
    pub artifact: Option<Vec<u8>>,
    pub run_seconds: f64,
}

/// An input reference of a study.
#[derive(Debug, Clone, PartialEq)]
pub struct InputRef {
    pub role: String,
    pub name: String,
    pub sha256: String,
    pub size: u64,
}

/// Per-study data that every leased job carries.
#[derive(Debug, Clone)]
pub struct StudyMeta {
    pub id: i64,
    pub name: String,
    pub kind: String,
    pub spec_json: String,
    pub max_attempts: u32,
    pub priority: u32,
    pub inputs: Vec<InputRef>,
}

/// A job handed to a worker.
#[derive(Debug, Clone)]
pub struct LeasedJob {
    pub key: LeaseKey,
    pub seed: u64,
    pub params_json: String,
    pub study: Arc<StudyMeta>,
    /// The index of the baseline job it is compared with (its result is fetched once
    /// per worker, [`baseline_result`]).
    pub baseline: Option<u64>,
}

/// Outcome of one completion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CompletionOutcome {
    Accepted,
    Duplicate,
    Rejected,
}

/// How a worker reports a job it did not complete.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailMode {
    /// A failure of this attempt: retried with backoff up to the study's `max_attempts`.
    Retry,
    /// A deterministic failure (bad input, an unbuilt stage): failed now, not retried.
    Permanent,
    /// Given back untried (worker shutting down): pending again, no failure counted.
    Release,
}

/// Outcome of a reported failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailOutcome {
    Retry,
    Failed,
    Released,
    Rejected,
}

impl FailOutcome {
    pub fn as_str(self) -> &'static str {
        match self {
            FailOutcome::Retry => "retry",
            FailOutcome::Failed => "failed",
            FailOutcome::Released => "released",
            FailOutcome::Rejected => "rejected",
        }
    }
}

/// Result of a submission.
#[derive(Debug, Clone)]
pub struct SubmitOutcome {
    pub study_id: i64,
    pub name: String,
    pub hash: String,
    pub job_count: u64,
    pub created: bool,
    /// Stored as `enumerating`: its jobs are being stored in chunks.
    pub enumerating: bool,
}

/// A study of up to this many jobs is stored in its submission's transaction; a larger
/// one is `enumerating` while its jobs are stored in chunks of this size, each its own
/// transaction, built off the writer: memory stays bounded by a chunk, and the
/// coordinator answers heartbeats between chunks. A coordinator that stops mid-way
/// resumes at the next start, from the last stored chunk.
pub const ENUMERATE_CHUNK: u64 = 10_000;

/// Progress of one study.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StudyInfo {
    pub study_id: i64,
    pub name: String,
    pub kind: String,
    pub state: StudyState,
    pub priority: u32,
    pub job_count: u64,
    pub counts: BTreeMap<String, u64>,
    pub jobs_per_second: f64,
    /// Seconds to go at the current rate; None when unknown.
    pub eta_seconds: Option<f64>,
    pub failures: Vec<FailureInfo>,
    /// Workers seen in the last [`WORKER_SEEN_S`] seconds that run this study's kind
    /// (declared it, or declared no kinds); `None` where not known (over gRPC).
    pub live_workers_for_kind: Option<u64>,
    /// Why this build does not lease the open study's jobs: it was stored by a build of
    /// other pipeline defaults (the changed ones named). `None`: leased as usual.
    pub held: Option<String>,
}

/// A worker counts as live for status when it leased or heartbeat this recently, s.
pub const WORKER_SEEN_S: f64 = 60.0;

impl StudyInfo {
    /// Count of one state.
    pub fn count(&self, state: JobState) -> u64 {
        self.counts.get(state.as_str()).copied().unwrap_or(0)
    }
    /// Jobs in a final state.
    pub fn finished_jobs(&self) -> u64 {
        JobState::ALL
            .into_iter()
            .filter(|s| s.is_final())
            .map(|s| self.count(s))
            .sum()
    }
}

/// A failed job and its error.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FailureInfo {
    pub index: u64,
    pub error: String,
    pub attempts: u64,
}

type Reply<T> = oneshot::Sender<Result<T>>;

enum Cmd {
    Submit(Box<PreparedStudy>, Reply<SubmitOutcome>),
    Register(String, String, u32, Vec<String>, Reply<()>),
    Lease(String, u32, Reply<Vec<LeasedJob>>),
    Heartbeat(String, Vec<LeaseKey>, Reply<Vec<LeaseKey>>),
    Complete(
        String,
        Vec<(LeaseKey, StoredResult)>,
        Reply<Vec<CompletionOutcome>>,
    ),
    Fail(String, LeaseKey, String, FailMode, Reply<FailOutcome>),
    Cancel(String, Reply<u64>),
    Extend(String, u64, Reply<ExtendOutcome>),
    Delete(String, Reply<DeleteOutcome>),
    MaxDbBytes(Option<u64>, Reply<u64>),
    EnumNext(i64, Reply<Option<u64>>),
    EnumChunk(i64, Vec<i2s_study::schema::JobDef>, Reply<bool>),
    EnumDone(i64, Reply<()>),
    Reap(Reply<u64>),
}

/// What `delete` removed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeleteOutcome {
    pub jobs: u64,
    /// Stored inputs no other study uses, removed with it.
    pub inputs: u64,
    pub input_bytes: u64,
}

/// What `extend` did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExtendOutcome {
    pub study_id: i64,
    pub old_n: u64,
    pub new_n: u64,
    /// Jobs added (indexes from the stored job count on).
    pub added: u64,
    /// The study's new identity hash (the spec with the new n).
    pub hash: String,
}

/// Handle to the queue: cheap to clone.
#[derive(Clone)]
pub struct Queue {
    tx: mpsc::Sender<Cmd>,
    read: SqlitePool,
    path: String,
    /// The pipeline this coordinator stores studies with and its workers must announce.
    pipeline: Pipeline,
}

/// A build's pipeline: the fingerprint of its default settings (what workers announce)
/// and the defaults as JSON (to name the ones another build changed).
#[derive(Debug, Clone)]
struct Pipeline {
    schema: Arc<str>,
    defaults: Arc<str>,
}

impl Pipeline {
    fn of(defaults: &str) -> Self {
        Pipeline {
            schema: i2s_study::settings::fingerprint_of(defaults).into(),
            defaults: defaults.into(),
        }
    }

    /// This build's ([`i2s_study::settings::defaults_json`]), computed once.
    fn this_build() -> &'static Pipeline {
        static THIS: std::sync::LazyLock<Pipeline> =
            std::sync::LazyLock::new(|| Pipeline::of(&i2s_study::settings::defaults_json()));
        &THIS
    }

    /// Why study `name`, stored with the fingerprint `stored` and the defaults
    /// `stored_defaults`, is not `what` (resumed, extended, leased) by this pipeline, naming
    /// the defaults that differ; `None` when it is this pipeline's, or was stored before
    /// fingerprints were (migration 0005).
    fn refuses(
        &self,
        name: &str,
        stored: Option<&str>,
        stored_defaults: Option<&str>,
        what: &str,
    ) -> Option<String> {
        match stored {
            Some(s) if s != &*self.schema => {
                Some(other_pipeline(name, stored_defaults, &self.defaults, what))
            }
            _ => None,
        }
    }
}

fn options(path: &Path) -> SqliteConnectOptions {
    SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))
        .unwrap_or_else(|_| SqliteConnectOptions::new().filename(path))
        .filename(path)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .busy_timeout(Duration::from_secs(10))
        .foreign_keys(true)
        // After a checkpoint the WAL is cut back to 64 MiB rather than left at its peak.
        .pragma("journal_size_limit", "67108864")
}

/// The result of a done baseline job (`FetchBaseline`), read without the writer. A
/// metric stored as `null` by an older release reads back as NaN.
pub async fn baseline_result(pool: &SqlitePool, study: i64, idx: u64) -> Result<StoredResult> {
    let row = sqlx::query(
        "SELECT metrics, artifact, run_seconds FROM jobs
         WHERE study_id = ? AND idx = ? AND baseline = 1 AND state = 'done'",
    )
    .bind(study)
    .bind(idx as i64)
    .fetch_optional(pool)
    .await?
    .ok_or_else(|| {
        Error::NotFound(format!(
            "baseline job {idx} of study {study} is not a done baseline"
        ))
    })?;
    Ok(StoredResult {
        metrics: parse_metrics(row.get::<Option<String>, _>(0).as_deref())
            .into_iter()
            .map(|(k, v)| (k, v.unwrap_or(f64::NAN)))
            .collect(),
        artifact: row.get(1),
        run_seconds: row.get::<Option<f64>, _>(2).unwrap_or(0.0),
    })
}

/// What `backup` wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BackupOutcome {
    pub bytes: u64,
    pub studies: u64,
    pub jobs: u64,
}

/// `coordinator backup`: a consistent copy of the database by `VACUUM INTO` on a
/// read-only connection, safe while a coordinator serves it (a read transaction; the
/// writer goes on). The copy is then checked (`PRAGMA integrity_check`) and counted.
/// An existing `to` is refused, never overwritten.
pub async fn backup(db: &Path, to: &Path) -> Result<BackupOutcome> {
    if !db.exists() {
        return Err(Error::NotFound(format!(
            "{}: no such database",
            db.display()
        )));
    }
    if to.exists() {
        return Err(Error::Conflict(format!(
            "{}: exists; a backup never overwrites a file",
            to.display()
        )));
    }
    // Not a read-only connection: VACUUM INTO writes the copy through it. It only
    // reads the source, in one read transaction.
    let mut conn = SqliteConnection::connect_with(&options(db).create_if_missing(false)).await?;
    sqlx::query("VACUUM INTO ?")
        .bind(to.display().to_string())
        .execute(&mut conn)
        .await
        .map_err(|e| {
            Error::Transport(format!(
                "backup of {} into {}: {e}",
                db.display(),
                to.display()
            ))
        })?;
    sqlx::Connection::close(conn).await?;
    // Opened as the coordinator opens a database, which also puts the copy in WAL mode,
    // so that every command (export, status, serve to restore) reads it as it is.
    let copy = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options(to).create_if_missing(false))
        .await?;
    let check: String = sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_one(&copy)
        .await?;
    if check != "ok" {
        return Err(Error::Transport(format!(
            "{}: the copy fails its integrity check: {check}",
            to.display()
        )));
    }
    let studies: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM studies")
        .fetch_one(&copy)
        .await?;
    let jobs: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs")
        .fetch_one(&copy)
        .await?;
    copy.close().await;
    let bytes = std::fs::metadata(to)
        .map_err(|e| Error::Io {
            path: to.display().to_string(),
            source: e,
        })?
        .len();
    Ok(BackupOutcome {
        bytes,
        studies: studies as u64,
        jobs: jobs as u64,
    })
}

impl Queue {
    /// Opens (creating if needed) the database, runs the migrations and starts the writer.
    pub async fn open(path: &Path, config: QueueConfig) -> Result<Queue> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::Io {
                path: dir.display().to_string(),
                source: e,
            })?;
        }
        let mut conn = SqliteConnection::connect_with(&options(path))
            .await
            .map_err(|e| {
                Error::Transport(format!("{}: cannot open the database: {e}", path.display()))
            })?;
        sqlx::migrate!("../migrations").run(&mut conn).await?;
        // A restart costs no attempts: a lease held when the coordinator stopped gets one
        // full TTL from now before it can expire (its worker may still be running it and
        // will heartbeat or complete as soon as it reaches the coordinator again).
        // The leases carried through the restart are remembered: one nobody claims
        // (heartbeat, complete, fail) before its grace ends may never have reached its
        // worker (the coordinator stopped between committing the lease and sending it),
        // so it goes back untried instead of being charged as a failed attempt.
        let unclaimed: HashSet<(i64, u64, u64)> = sqlx::query_as::<_, (i64, i64, i64)>(
            "UPDATE jobs SET lease_expires = MAX(COALESCE(lease_expires, 0), ?) WHERE state = 'leased'
             RETURNING study_id, idx, attempt",
        )
        .bind(now() + config.lease_ttl.as_secs_f64())
        .fetch_all(&mut conn)
        .await?
        .into_iter()
        .map(|(s, i, a)| (s, i as u64, a as u64))
        .collect();
        if !unclaimed.is_empty() {
            tracing::info!(
                leases = unclaimed.len(),
                "restart: held leases get one TTL of grace"
            );
        }
        let read = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options(path).read_only(true))
            .await?;
        let (tx, rx) = mpsc::channel(1024);
        let pipeline = Pipeline::of(&config.pipeline_defaults);
        let writer = Writer {
            conn,
            pipeline: pipeline.clone(),
            config,
            studies: HashMap::new(),
            vtime: HashMap::new(),
            stop_rules: HashMap::new(),
            stop_checked: HashMap::new(),
            housekept: now(),
            checkpoint_due: false,
            unclaimed,
        };
        let max_db = writer.config.max_db_bytes;
        tokio::spawn(writer.run(rx));
        let q = Queue {
            tx,
            read,
            path: path.display().to_string(),
            pipeline,
        };
        if max_db.is_some() {
            q.set_max_db_bytes(max_db).await?;
        }
        // Studies whose enumeration a stop interrupted go on from their last chunk.
        let open: Vec<(i64, String, String)> = sqlx::query_as(
            "SELECT id, name, spec_json FROM studies WHERE state = 'enumerating' ORDER BY id",
        )
        .fetch_all(&q.read)
        .await?;
        for (sid, name, spec_json) in open {
            let spec = crate::spec::study_spec_from_stored(&spec_json, &name)?;
            tracing::info!(study = %name, "resuming the enumeration of its jobs");
            q.spawn_enumeration(sid, spec);
        }
        // Open studies of another build's defaults are kept but not leased: say so once.
        for s in q.status(None).await? {
            if let Some(why) = s.held {
                tracing::warn!("{why}");
            }
        }
        Ok(q)
    }

    /// Path of the database file.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The pipeline settings' fingerprint of this coordinator ([`QueueConfig::pipeline_defaults`]).
    pub fn pipeline_schema(&self) -> &str {
        &self.pipeline.schema
    }

    async fn call<T>(&self, make: impl FnOnce(Reply<T>) -> Cmd) -> Result<T> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(make(tx))
            .await
            .map_err(|_| Error::ShuttingDown)?;
        rx.await.map_err(|_| Error::ShuttingDown)?
    }

    /// Stores a prepared study (or attaches to the identical existing one). A large
    /// one comes back `enumerating`; its jobs are then stored in the background
    /// ([`ENUMERATE_CHUNK`]).
    pub async fn submit(&self, study: PreparedStudy) -> Result<SubmitOutcome> {
        // Kept for the background enumeration of a large study only.
        let spec = (study.job_count > ENUMERATE_CHUNK).then(|| study.spec.clone());
        let o = self.call(|r| Cmd::Submit(Box::new(study), r)).await?;
        if let (true, Some(spec)) = (o.enumerating, spec) {
            self.spawn_enumeration(o.study_id, spec);
        }
        Ok(o)
    }

    fn spawn_enumeration(&self, sid: i64, spec: i2s_study::schema::StudySpec) {
        let q = self.clone();
        tokio::spawn(async move {
            if let Err(e) = q.enumerate_study(sid, Arc::new(spec)).await {
                tracing::error!(
                    study = sid,
                    "enumeration stopped: {e}; it resumes when the coordinator starts again"
                );
            }
        });
    }

    /// Stores the jobs of an enumerating study chunk by chunk, each chunk built on the
    /// blocking pool, then makes it active.
    async fn enumerate_study(
        &self,
        sid: i64,
        spec: Arc<i2s_study::schema::StudySpec>,
    ) -> Result<()> {
        let total = crate::spec::job_count(&spec);
        let Some(mut next) = self.call(|r| Cmd::EnumNext(sid, r)).await? else {
            return Ok(());
        };
        while next < total {
            let end = (next + ENUMERATE_CHUNK).min(total);
            let s = spec.clone();
            let jobs =
                tokio::task::spawn_blocking(move || crate::spec::enumerate_range(&s, next..end))
                    .await
                    .map_err(|e| Error::Transport(format!("enumeration task: {e}")))?;
            if !self.call(|r| Cmd::EnumChunk(sid, jobs, r)).await? {
                return Ok(());
            }
            next = end;
        }
        self.call(|r| Cmd::EnumDone(sid, r)).await?;
        tracing::info!(study = sid, jobs = total, "study enumerated");
        Ok(())
    }
    /// Records a worker.
    /// Registers a worker with the study kinds it runs (empty: any); the queue leases it
    /// only jobs of those kinds.
    pub async fn register_worker(
        &self,
        id: &str,
        name: &str,
        threads: u32,
        kinds: Vec<String>,
    ) -> Result<()> {
        self.call(|r| Cmd::Register(id.into(), name.into(), threads, kinds, r))
            .await
    }
    /// Leases up to `max` runnable jobs, fairly across active studies.
    pub async fn lease(&self, worker: &str, max: u32) -> Result<Vec<LeasedJob>> {
        self.call(|r| Cmd::Lease(worker.into(), max, r)).await
    }
    /// Renews leases; returns those the worker no longer holds.
    pub async fn heartbeat(&self, worker: &str, leases: Vec<LeaseKey>) -> Result<Vec<LeaseKey>> {
        self.call(|r| Cmd::Heartbeat(worker.into(), leases, r))
            .await
    }
    /// Completes jobs; each completion is judged on its own token.
    pub async fn complete(
        &self,
        worker: &str,
        done: Vec<(LeaseKey, StoredResult)>,
    ) -> Result<Vec<CompletionOutcome>> {
        self.call(|r| Cmd::Complete(worker.into(), done, r)).await
    }
    /// Reports a failed attempt, or releases the job untried.
    pub async fn fail(
        &self,
        worker: &str,
        key: LeaseKey,
        error: &str,
        mode: FailMode,
    ) -> Result<FailOutcome> {
        self.call(|r| Cmd::Fail(worker.into(), key, error.into(), mode, r))
            .await
    }
    /// Cancels a study: its unfinished jobs become `cancelled`.
    /// Raises `[monte_carlo] n` of a stored study to `n`: the jobs of the new indexes are
    /// added (samples are per index, so the done ones stay valid and nothing runs twice),
    /// the stored spec and its hash become those of the spec with the new n, and the
    /// study is active again.
    pub async fn extend(&self, study: &str, n: u64) -> Result<ExtendOutcome> {
        let study = study.to_string();
        self.call(move |r| Cmd::Extend(study, n, r)).await
    }

    pub async fn cancel(&self, study: &str) -> Result<u64> {
        self.call(|r| Cmd::Cancel(study.into(), r)).await
    }
    /// Sets the database's size cap (None: none); returns the cap in pages now in force
    /// (SQLite never sets it below the current size).
    pub async fn set_max_db_bytes(&self, bytes: Option<u64>) -> Result<u64> {
        self.call(|r| Cmd::MaxDbBytes(bytes, r)).await
    }
    /// Deletes a study that is not active (cancel it first): its jobs, and the stored
    /// inputs no other study uses.
    pub async fn delete(&self, study: &str) -> Result<DeleteOutcome> {
        self.call(|r| Cmd::Delete(study.into(), r)).await
    }
    /// Returns expired leases to `pending` (or `failed`); returns how many.
    pub async fn reap(&self) -> Result<u64> {
        self.call(Cmd::Reap).await
    }

    /// Progress of one study by name, or of all studies.
    pub async fn status(&self, study: Option<&str>) -> Result<Vec<StudyInfo>> {
        status_against(&self.read, study, &self.pipeline).await
    }
    /// Every job of a study, by index.
    pub async fn export(&self, study: &str, with_artifacts: bool) -> Result<Vec<ExportRow>> {
        export(&self.read, study, with_artifacts).await
    }
    /// The read-only pool (status, export and the dashboard's aggregate queries).
    pub fn read_pool(&self) -> &SqlitePool {
        &self.read
    }
    /// The content of a stored input.
    pub async fn input(&self, sha256: &str) -> Result<Vec<u8>> {
        let row = sqlx::query("SELECT content FROM inputs WHERE sha256 = ?")
            .bind(sha256)
            .fetch_optional(&self.read)
            .await?;
        row.map(|r| r.get::<Vec<u8>, _>(0))
            .ok_or_else(|| Error::NotFound(format!("no stored input with sha256 {sha256}")))
    }
}

/// Opens a database read-only for the CLI's direct reads (status, export).
pub async fn open_read_only(path: &Path) -> Result<SqlitePool> {
    if !path.exists() {
        return Err(Error::NotFound(format!(
            "{}: no such database",
            path.display()
        )));
    }
    Ok(SqlitePoolOptions::new()
        .max_connections(2)
        .connect_with(options(path).read_only(true).create_if_missing(false))
        .await?)
}

struct Writer {
    conn: SqliteConnection,
    /// [`QueueConfig::pipeline_defaults`] and their fingerprint.
    pipeline: Pipeline,
    config: QueueConfig,
    studies: HashMap<i64, Arc<StudyMeta>>,
    /// Virtual time of each study for weighted fair leasing.
    vtime: HashMap<i64, f64>,
    /// Each study's `[monte_carlo] stop_when` rule (parsed once).
    stop_rules: HashMap<i64, Option<i2s_study::schema::StopWhen>>,
    /// Done samples at the last `stop_when` check.
    stop_checked: HashMap<i64, u64>,
    /// When the last housekeeping (worker pruning, WAL checkpoint) ran.
    housekept: f64,
    /// A WAL checkpoint is due after the current group commits.
    checkpoint_due: bool,
    /// Leases held when the coordinator started, not yet heartbeat, completed or failed
    /// by their holder (see `Queue::open`).
    unclaimed: HashSet<(i64, u64, u64)>,
}

type Finish = Box<dyn FnOnce(Option<String>) + Send>;

/// Whether SQLite said the database is full (SQLITE_FULL: the disk, or max_page_count).
fn is_full(e: &sqlx::Error) -> bool {
    matches!(e, sqlx::Error::Database(d) if d.code().as_deref() == Some("13"))
}

/// The start of the message of a transaction that failed because the database is full.
const FULL: &str = "the database is full";

fn db_message(e: &sqlx::Error) -> String {
    if is_full(e) {
        format!(
            "{FULL} (no space left on its disk, or --max-db-bytes reached): nothing of this \
             request was stored; free space or raise the limit, and send it again"
        )
    } else {
        e.to_string()
    }
}

fn finisher<T: Send + 'static>(reply: Reply<T>, r: Result<T>) -> (Finish, Option<String>) {
    let db_failed = match &r {
        Err(Error::Db(e)) => Some(db_message(e)),
        _ => None,
    };
    (
        Box::new(move |commit_err: Option<String>| {
            let _ = reply.send(match commit_err {
                None => r,
                Some(e) if e.starts_with(FULL) => Err(Error::Full(e)),
                Some(e) => Err(Error::Transport(format!(
                    "database transaction failed: {e}"
                ))),
            });
        }),
        db_failed,
    )
}

impl Writer {
    async fn run(mut self, mut rx: mpsc::Receiver<Cmd>) {
        while let Some(first) = rx.recv().await {
            let mut group = vec![first];
            while group.len() < 256 {
                match rx.try_recv() {
                    Ok(c) => group.push(c),
                    Err(_) => break,
                }
            }
            // The database cap is a connection setting, not part of any transaction: set
            // it before the group, and answer it apart, so that another command of the
            // group that fails (say, as full) cannot make it look failed. A raised cap
            // then already holds for the group's writes.
            let mut rest = Vec::with_capacity(group.len());
            for c in group {
                match c {
                    Cmd::MaxDbBytes(b, r) => {
                        let x = self.max_db_bytes(b).await;
                        let (f, _) = finisher(r, x);
                        f(None);
                    }
                    c => rest.push(c),
                }
            }
            let group = rest;
            if group.is_empty() {
                continue;
            }
            let t0 = std::time::Instant::now();
            if let Err(e) = sqlx::query("BEGIN IMMEDIATE").execute(&mut self.conn).await {
                let msg = e.to_string();
                tracing::error!("BEGIN IMMEDIATE failed: {msg}");
                for c in group {
                    let (f, _) = self.reject(c, &msg);
                    f(Some(msg.clone()));
                }
                continue;
            }
            let mut finishes = Vec::with_capacity(group.len());
            let mut failed = None;
            for c in group {
                let (f, db_failed) = self.handle(c).await;
                if let Some(e) = db_failed {
                    failed.get_or_insert(e);
                }
                finishes.push(f);
            }
            let commit_err = match failed {
                Some(e) => {
                    let _ = sqlx::query("ROLLBACK").execute(&mut self.conn).await;
                    self.studies.clear();
                    Some(e)
                }
                None => match sqlx::query("COMMIT").execute(&mut self.conn).await {
                    Ok(_) => None,
                    Err(e) => {
                        let _ = sqlx::query("ROLLBACK").execute(&mut self.conn).await;
                        self.studies.clear();
                        self.stop_rules.clear();
                        self.stop_checked.clear();
                        Some(db_message(&e))
                    }
                },
            };
            crate::telemetry::global()
                .write_tx_seconds
                .observe(t0.elapsed().as_secs_f64());
            for f in finishes {
                f(commit_err.clone());
            }
            if std::mem::take(&mut self.checkpoint_due) {
                if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)")
                    .execute(&mut self.conn)
                    .await
                {
                    tracing::warn!("WAL checkpoint failed: {e}");
                }
            }
        }
    }

    fn reject(&self, c: Cmd, msg: &str) -> (Finish, Option<String>) {
        fn e<T>(msg: &str) -> Result<T> {
            Err(Error::Transport(msg.to_string()))
        }
        match c {
            Cmd::Submit(_, r) => finisher(r, e(msg)),
            Cmd::Register(_, _, _, _, r) => finisher(r, e(msg)),
            Cmd::Lease(_, _, r) => finisher(r, e(msg)),
            Cmd::Heartbeat(_, _, r) => finisher(r, e(msg)),
            Cmd::Complete(_, _, r) => finisher(r, e(msg)),
            Cmd::Fail(_, _, _, _, r) => finisher(r, e(msg)),
            Cmd::Cancel(_, r) => finisher(r, e(msg)),
            Cmd::Extend(_, _, r) => finisher(r, e(msg)),
            Cmd::Delete(_, r) => finisher(r, e(msg)),
            Cmd::MaxDbBytes(_, r) => finisher(r, e(msg)),
            Cmd::EnumNext(_, r) => finisher(r, e(msg)),
            Cmd::EnumChunk(_, _, r) => finisher(r, e(msg)),
            Cmd::EnumDone(_, r) => finisher(r, e(msg)),
            Cmd::Reap(r) => finisher(r, e(msg)),
        }
    }

    async fn handle(&mut self, c: Cmd) -> (Finish, Option<String>) {
        match c {
            Cmd::Submit(p, r) => {
                let x = self.submit(*p).await;
                finisher(r, x)
            }
            Cmd::Register(id, name, threads, kinds, r) => {
                let t = now();
                let x = sqlx::query(
                    "INSERT INTO workers (id, name, threads, registered_at, last_seen, kinds) VALUES (?, ?, ?, ?, ?, ?)
                     ON CONFLICT(id) DO UPDATE SET last_seen = excluded.last_seen, kinds = excluded.kinds",
                )
                .bind(&id)
                .bind(&name)
                .bind(threads as i64)
                .bind(t)
                .bind(t)
                .bind(kinds.join(","))
                .execute(&mut self.conn)
                .await
                .map(|_| ())
                .map_err(Error::from);
                finisher(r, x)
            }
            Cmd::Lease(w, max, r) => {
                let x = self.lease(&w, max).await;
                finisher(r, x)
            }
            Cmd::Heartbeat(w, keys, r) => {
                let x = self.heartbeat(&w, keys).await;
                finisher(r, x)
            }
            Cmd::Complete(w, done, r) => {
                let x = self.complete(&w, done).await;
                finisher(r, x)
            }
            Cmd::Fail(w, key, err, mode, r) => {
                let x = self.fail(&w, key, &err, mode).await;
                finisher(r, x)
            }
            Cmd::Cancel(name, r) => {
                let x = self.cancel(&name).await;
                finisher(r, x)
            }
            Cmd::Extend(name, n, r) => {
                let x = self.extend(&name, n).await;
                finisher(r, x)
            }
            Cmd::Delete(name, r) => {
                let x = self.delete(&name).await;
                finisher(r, x)
            }
            Cmd::MaxDbBytes(b, r) => {
                let x = self.max_db_bytes(b).await;
                finisher(r, x)
            }
            Cmd::EnumNext(sid, r) => {
                let x = self.enum_next(sid).await;
                finisher(r, x)
            }
            Cmd::EnumChunk(sid, jobs, r) => {
                let x = self.enum_chunk(sid, jobs).await;
                finisher(r, x)
            }
            Cmd::EnumDone(sid, r) => {
                let x = self.enum_done(sid).await;
                finisher(r, x)
            }
            Cmd::Reap(r) => {
                let x = self.reap().await;
                finisher(r, x)
            }
        }
    }

    /// Refuses to go on with a stored study (`what`: resumed, extended) submitted by a
    /// build of other pipeline defaults: its done jobs were computed with them, the rest
    /// would not be. A study stored before the fingerprint was recorded passes.
    fn same_pipeline(
        &self,
        name: &str,
        stored: Option<String>,
        stored_defaults: Option<String>,
        what: &str,
    ) -> Result<()> {
        match self
            .pipeline
            .refuses(name, stored.as_deref(), stored_defaults.as_deref(), what)
        {
            Some(why) => Err(Error::Conflict(why)),
            None => Ok(()),
        }
    }

    async fn submit(&mut self, p: PreparedStudy) -> Result<SubmitOutcome> {
        if p.job_count > self.config.max_jobs_per_study {
            return Err(Error::BadRequest(format!(
                "study `{}`: {} jobs, more than this coordinator's max_jobs_per_study = {} \
                 (`--max-jobs-per-study`, env I2S_MAX_JOBS_PER_STUDY); nothing was stored. \
                 Split the study, or raise the limit if the machine can hold it.",
                p.spec.name, p.job_count, self.config.max_jobs_per_study
            )));
        }
        let existing =
            sqlx::query("SELECT id, spec_hash, job_count, pipeline_schema, pipeline_defaults FROM studies WHERE name = ?")
                .bind(&p.spec.name)
                .fetch_optional(&mut self.conn)
                .await?;
        if let Some(row) = existing {
            let id: i64 = row.get(0);
            let hash: String = row.get(1);
            let count: i64 = row.get(2);
            if hash == p.hash {
                self.same_pipeline(&p.spec.name, row.get(3), row.get(4), "resumed")?;
                return Ok(SubmitOutcome {
                    study_id: id,
                    name: p.spec.name.clone(),
                    hash,
                    job_count: count as u64,
                    created: false,
                    enumerating: false,
                });
            }
            return Err(Error::Conflict(format!(
                "study `{}` already exists with a different spec (stored hash {}, this file's hash {}); \
                 nothing was changed. To run the changed spec, give it a new `name`; to continue the \
                 stored study, submit its original file (and original input files) again.",
                p.spec.name,
                &hash[..12],
                &p.hash[..12]
            )));
        }
        let t = now();
        let chunked = p.job_count > ENUMERATE_CHUNK;
        let id: i64 = sqlx::query(
            "INSERT INTO studies (name, spec_hash, spec_json, spec_toml, kind, priority, max_attempts, state, job_count, created_at, pipeline_schema, pipeline_defaults)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(&p.spec.name)
        .bind(&p.hash)
        .bind(crate::spec::canonical_json(&p.normalized))
        .bind(&p.spec_toml)
        .bind(p.spec.kind.as_str())
        .bind(p.spec.priority as i64)
        .bind(p.spec.max_attempts as i64)
        .bind(if chunked {
            StudyState::Enumerating.as_str()
        } else {
            StudyState::Active.as_str()
        })
        .bind(p.job_count as i64)
        .bind(t)
        .bind(&*self.pipeline.schema)
        .bind(&*self.pipeline.defaults)
        .fetch_one(&mut self.conn)
        .await?
        .get(0);
        for (pos, inp) in p.inputs.iter().enumerate() {
            sqlx::query("INSERT OR IGNORE INTO inputs (sha256, size, content) VALUES (?, ?, ?)")
                .bind(&inp.sha256)
                .bind(inp.content.len() as i64)
                .bind(&inp.content)
                .execute(&mut self.conn)
                .await?;
            sqlx::query("INSERT INTO study_inputs (study_id, position, role, name, sha256) VALUES (?, ?, ?, ?, ?)")
                .bind(id)
                .bind(pos as i64)
                .bind(&inp.role)
                .bind(&inp.name)
                .bind(&inp.sha256)
                .execute(&mut self.conn)
                .await?;
        }
        if !chunked {
            let jobs = crate::spec::enumerate(&p.spec);
            self.insert_jobs(id, &jobs).await?;
        }
        tracing::info!(study = %p.spec.name, jobs = p.job_count, chunked, hash = %&p.hash[..12], "study submitted");
        Ok(SubmitOutcome {
            study_id: id,
            name: p.spec.name.clone(),
            hash: p.hash.clone(),
            job_count: p.job_count,
            created: true,
            enumerating: chunked,
        })
    }

    /// The next index to store of an enumerating study; `None` when it is not (any
    /// more) enumerating: cancelled or deleted meanwhile.
    async fn enum_next(&mut self, sid: i64) -> Result<Option<u64>> {
        let state: Option<String> = sqlx::query_scalar("SELECT state FROM studies WHERE id = ?")
            .bind(sid)
            .fetch_optional(&mut self.conn)
            .await?;
        if state.as_deref() != Some(StudyState::Enumerating.as_str()) {
            return Ok(None);
        }
        let next: i64 =
            sqlx::query_scalar("SELECT COALESCE(MAX(idx) + 1, 0) FROM jobs WHERE study_id = ?")
                .bind(sid)
                .fetch_one(&mut self.conn)
                .await?;
        Ok(Some(next as u64))
    }

    /// Stores one chunk that starts where the stored jobs end (a chunk sent twice, e.g.
    /// by a driver racing a restart, is skipped); false when the study stopped
    /// enumerating.
    async fn enum_chunk(&mut self, sid: i64, jobs: Vec<i2s_study::schema::JobDef>) -> Result<bool> {
        let Some(next) = self.enum_next(sid).await? else {
            return Ok(false);
        };
        if jobs.first().map(|j| j.index) == Some(next) {
            self.insert_jobs(sid, &jobs).await?;
        }
        Ok(true)
    }

    /// All jobs stored: the study becomes active (or finished, if nothing is left).
    async fn enum_done(&mut self, sid: i64) -> Result<()> {
        sqlx::query("UPDATE studies SET state = 'active' WHERE id = ? AND state = 'enumerating'")
            .bind(sid)
            .execute(&mut self.conn)
            .await?;
        self.maybe_finish(sid, now()).await
    }

    /// Inserts enumerated jobs (waiting for their baseline, or pending).
    async fn insert_jobs(&mut self, id: i64, jobs: &[i2s_study::schema::JobDef]) -> Result<()> {
        for chunk in jobs.chunks(200) {
            let mut sql = String::from(
                "INSERT INTO jobs (study_id, idx, params, seed, baseline, depends_on, state) VALUES ",
            );
            for (i, _) in chunk.iter().enumerate() {
                if i > 0 {
                    sql.push(',');
                }
                sql.push_str("(?, ?, ?, ?, ?, ?, ?)");
            }
            let mut q = sqlx::query(&sql);
            for j in chunk {
                q = q
                    .bind(id)
                    .bind(j.index as i64)
                    .bind(j.params.to_string())
                    .bind(j.seed as i64)
                    .bind(j.baseline as i64)
                    .bind(j.depends_on.map(|d| d as i64))
                    .bind(if j.depends_on.is_some() {
                        JobState::Waiting.as_str()
                    } else {
                        JobState::Pending.as_str()
                    });
            }
            q.execute(&mut self.conn).await?;
        }
        Ok(())
    }

    async fn extend(&mut self, name: &str, n_new: u64) -> Result<ExtendOutcome> {
        let row = study_row(
            &mut self.conn,
            name,
            "id, spec_json, job_count, state, pipeline_schema, pipeline_defaults",
        )
        .await?;
        let id: i64 = row.get(0);
        let spec_json: String = row.get(1);
        let job_count = row.get::<i64, _>(2) as u64;
        self.same_pipeline(name, row.get(4), row.get(5), "extended")?;
        // Its jobs beyond the stored ones are still being stored: the new range would
        // collide with theirs.
        if row.get::<String, _>(3) == StudyState::Enumerating.as_str() {
            return Err(Error::Conflict(format!(
                "study `{name}` is still enumerating its jobs: extend it once it is active"
            )));
        }
        let ext = crate::spec::extend_monte_carlo(&spec_json, name, n_new)?;
        let (old_n, hash) = (ext.old_n, ext.hash);
        let total = crate::spec::job_count(&ext.spec);
        if total > self.config.max_jobs_per_study {
            return Err(Error::Limit(format!(
                "study `{name}`: extended to {total} jobs, more than this coordinator's \
                 max_jobs_per_study = {} (`--max-jobs-per-study`); nothing was changed",
                self.config.max_jobs_per_study
            )));
        }
        let new = crate::spec::enumerate_range(&ext.spec, job_count..total);
        self.insert_jobs(id, &new).await?;
        // New samples whose baseline is already done are ready; one whose baseline
        // failed fails as the study's other dependents did.
        sqlx::query(
            "UPDATE jobs SET state = 'pending' WHERE study_id = ? AND state = 'waiting'
               AND depends_on IN (SELECT idx FROM jobs WHERE study_id = ? AND state = 'done')",
        )
        .bind(id)
        .bind(id)
        .execute(&mut self.conn)
        .await?;
        sqlx::query(
            "UPDATE jobs SET state = 'failed', finished_at = ?,
                 last_error = 'baseline job ' || depends_on || ' failed (before the study was extended)'
             WHERE study_id = ? AND state = 'waiting'
               AND depends_on IN (SELECT idx FROM jobs WHERE study_id = ? AND state = 'failed')",
        )
        .bind(now())
        .bind(id)
        .bind(id)
        .execute(&mut self.conn)
        .await?;
        sqlx::query(
            "UPDATE studies SET spec_hash = ?, spec_json = ?, job_count = ?, state = 'active', finished_at = NULL,
                 spec_toml = spec_toml || ? WHERE id = ?",
        )
        .bind(&hash)
        .bind(crate::spec::canonical_json(&ext.normalized))
        .bind((job_count + new.len() as u64) as i64)
        .bind(format!("\n# coordinator extend: monte_carlo.n = {n_new} (was {old_n})\n"))
        .bind(id)
        .execute(&mut self.conn)
        .await?;
        self.studies.remove(&id);
        self.stop_rules.remove(&id);
        self.stop_checked.remove(&id);
        self.maybe_finish(id, now()).await?;
        tracing::info!(
            study = name,
            old_n,
            n_new,
            added = new.len(),
            "study extended"
        );
        Ok(ExtendOutcome {
            study_id: id,
            old_n,
            new_n: n_new,
            added: new.len() as u64,
            hash,
        })
    }

    /// `[monte_carlo] stop_when`: once the rule holds over the done samples, the
    /// study's waiting and pending jobs are cancelled (leased ones finish). Checked
    /// after completions, at most once per 2 % more done samples.
    async fn maybe_stop(&mut self, sid: i64, t: f64) -> Result<()> {
        let rule = match self.stop_rules.get(&sid) {
            Some(r) => r.clone(),
            None => {
                let m = self.meta(sid).await?;
                let r = serde_json::from_str::<i2s_study::schema::StoredSpec>(&m.spec_json)
                    .ok()
                    .and_then(|s| s.monte_carlo?.stop_when);
                self.stop_rules.insert(sid, r.clone());
                r
            }
        };
        let Some(rule) = rule else {
            return Ok(());
        };
        let done = sqlx::query(
            "SELECT COUNT(*) FROM jobs WHERE study_id = ? AND state = 'done' AND baseline = 0",
        )
        .bind(sid)
        .fetch_one(&mut self.conn)
        .await?
        .get::<i64, _>(0) as u64;
        let last = self.stop_checked.get(&sid).copied().unwrap_or(0);
        if done < rule.min_samples || done < last + (done / 50).max(1) {
            return Ok(());
        }
        self.stop_checked.insert(sid, done);
        let rows = sqlx::query(
            "SELECT metrics FROM jobs WHERE study_id = ? AND state = 'done' AND baseline = 0
             ORDER BY idx",
        )
        .bind(sid)
        .fetch_all(&mut self.conn)
        .await?;
        let values: Vec<f64> = rows
            .iter()
            .filter_map(|r| {
                parse_metrics(r.get::<Option<String>, _>(0).as_deref())
                    .get(&rule.metric)
                    .copied()
                    .flatten()
                    .filter(|v| v.is_finite())
            })
            .collect();
        let Some((true, half)) = rule.check(&values) else {
            return Ok(());
        };
        let why = format!(
            "{} the 95 % CI of the mean {} over {} samples is ±{half:.4} ≤ ±{}",
            i2s_study::schema::STOP_WHEN_REASON,
            rule.metric,
            values.len(),
            rule.ci_half_width
        );
        let n = sqlx::query(
            "UPDATE jobs SET state = 'cancelled', finished_at = ?, last_error = ?
             WHERE study_id = ? AND state IN ('waiting', 'pending')",
        )
        .bind(t)
        .bind(&why)
        .bind(sid)
        .execute(&mut self.conn)
        .await?
        .rows_affected();
        if n > 0 {
            tracing::info!(study = sid, cancelled = n, "{why}");
        }
        Ok(())
    }

    async fn meta(&mut self, id: i64) -> Result<Arc<StudyMeta>> {
        if let Some(m) = self.studies.get(&id) {
            return Ok(m.clone());
        }
        let row = sqlx::query(
            "SELECT name, kind, spec_json, max_attempts, priority FROM studies WHERE id = ?",
        )
        .bind(id)
        .fetch_optional(&mut self.conn)
        .await?
        .ok_or_else(|| Error::NotFound(format!("no study with id {id}")))?;
        let inputs = sqlx::query(
            "SELECT si.role, si.name, si.sha256, i.size FROM study_inputs si JOIN inputs i ON i.sha256 = si.sha256
             WHERE si.study_id = ? ORDER BY si.position",
        )
        .bind(id)
        .fetch_all(&mut self.conn)
        .await?
        .into_iter()
        .map(|r| InputRef {
            role: r.get(0),
            name: r.get(1),
            sha256: r.get(2),
            size: r.get::<i64, _>(3) as u64,
        })
        .collect();
        let m = Arc::new(StudyMeta {
            id,
            name: row.get(0),
            kind: row.get(1),
            spec_json: row.get(2),
            max_attempts: row.get::<i64, _>(3) as u32,
            priority: row.get::<i64, _>(4) as u32,
            inputs,
        });
        self.studies.insert(id, m.clone());
        Ok(m)
    }

    async fn lease(&mut self, worker: &str, max: u32) -> Result<Vec<LeasedJob>> {
        self.reap().await?;
        if max == 0 {
            return Ok(Vec::new());
        }
        let t = now();
        // Only a registered worker is leased jobs, and only of the kinds it declared
        // ('' = any). An unknown id (e.g. after the coordinator moved to another
        // database) is told to register again rather than handed every kind.
        let kinds: Option<String> =
            sqlx::query_scalar("UPDATE workers SET last_seen = ? WHERE id = ? RETURNING kinds")
                .bind(t)
                .bind(worker)
                .fetch_optional(&mut self.conn)
                .await?;
        let Some(kinds) = kinds else {
            return Err(Error::NotFound(format!(
                "worker `{worker}` is not registered with this coordinator: register again"
            )));
        };
        let kinds: Vec<String> = kinds
            .split(',')
            .filter(|k| !k.is_empty())
            .map(String::from)
            .collect();
        let active: Vec<(i64, u32)> = sqlx::query(
            "SELECT s.id, s.priority, s.kind FROM studies s WHERE s.state = 'active'
             AND (s.pipeline_schema IS NULL OR s.pipeline_schema = ?)
             AND EXISTS (SELECT 1 FROM jobs j WHERE j.study_id = s.id AND j.state = 'pending' AND j.not_before <= ?)
             ORDER BY s.id",
        )
        .bind(&*self.pipeline.schema)
        .bind(t)
        .fetch_all(&mut self.conn)
        .await?
        .into_iter()
        .filter(|r| kinds.is_empty() || kinds.iter().any(|k| *k == r.get::<String, _>(2)))
        .map(|r| (r.get::<i64, _>(0), r.get::<i64, _>(1).max(1) as u32))
        .collect();
        if active.is_empty() {
            return Ok(Vec::new());
        }
        // Weighted fair queueing by virtual time: every leased job advances its study's
        // clock by 1/priority; each slot goes to the runnable study with the earliest clock
        // (ties: lowest id). The clocks persist across calls, so priorities hold even when
        // workers lease one job at a time. A study (re)joining starts at the current
        // minimum, so a long-idle study cannot claim a burst. The minimum is over the
        // studies this worker may run (its kinds): priorities hold among the studies the
        // same workers can run.
        let floor = active
            .iter()
            .filter_map(|(sid, _)| self.vtime.get(sid).copied())
            .fold(f64::INFINITY, f64::min);
        let floor = if floor.is_finite() { floor } else { 0.0 };
        let mut clocks: Vec<(i64, u32, f64)> = active
            .iter()
            .map(|&(sid, prio)| {
                (
                    sid,
                    prio,
                    self.vtime.get(&sid).copied().unwrap_or(floor).max(floor),
                )
            })
            .collect();
        let mut want = vec![0u64; clocks.len()];
        for _ in 0..max {
            let k = (0..clocks.len())
                .min_by(|&a, &b| clocks[a].2.total_cmp(&clocks[b].2))
                .expect("active is not empty");
            want[k] += 1;
            clocks[k].2 += 1.0 / clocks[k].1 as f64;
        }
        let mut out = Vec::new();
        let mut remaining = max as u64;
        for (k, &(sid, prio, _)) in clocks.iter().enumerate() {
            let got = self.lease_from(sid, want[k], worker, t).await?;
            remaining -= got.len() as u64;
            let clock = self.vtime.entry(sid).or_insert(floor);
            *clock = clock.max(floor) + got.len() as f64 / prio as f64;
            out.extend(got);
        }
        // What a study could not use goes to the others, in clock order.
        if remaining > 0 {
            clocks.sort_by(|a, b| a.2.total_cmp(&b.2));
            for &(sid, prio, _) in &clocks {
                if remaining == 0 {
                    break;
                }
                let got = self.lease_from(sid, remaining, worker, t).await?;
                remaining -= got.len() as u64;
                *self.vtime.entry(sid).or_insert(floor) += got.len() as f64 / prio as f64;
                out.extend(got);
            }
        }
        Ok(out)
    }

    async fn lease_from(
        &mut self,
        sid: i64,
        want: u64,
        worker: &str,
        t: f64,
    ) -> Result<Vec<LeasedJob>> {
        if want == 0 {
            return Ok(Vec::new());
        }
        let expires = t + self.config.lease_ttl.as_secs_f64();
        let rows = sqlx::query(
            "UPDATE jobs SET state = 'leased', attempt = attempt + 1, worker = ?, lease_expires = ?, leased_at = ?,
                 lease_secret = lower(hex(randomblob(16)))
             WHERE study_id = ? AND idx IN (
                 SELECT idx FROM jobs WHERE study_id = ? AND state = 'pending' AND not_before <= ? ORDER BY idx LIMIT ?)
             RETURNING idx, attempt, seed, params, depends_on, lease_secret",
        )
        .bind(worker)
        .bind(expires)
        .bind(t)
        .bind(sid)
        .bind(sid)
        .bind(t)
        .bind(want as i64)
        .fetch_all(&mut self.conn)
        .await?;
        if rows.is_empty() {
            return Ok(Vec::new());
        }
        let meta = self.meta(sid).await?;
        let mut out = Vec::with_capacity(rows.len());
        for r in rows {
            let dep: Option<i64> = r.get(4);
            let baseline = dep.map(|d| d as u64);
            out.push(LeasedJob {
                key: LeaseKey {
                    study_id: sid,
                    index: r.get::<i64, _>(0) as u64,
                    attempt: r.get::<i64, _>(1) as u64,
                    secret: LeaseKey::parse_secret(&r.get::<String, _>(5)).ok_or_else(|| {
                        Error::Transport("a lease secret did not read back".into())
                    })?,
                },
                seed: r.get::<i64, _>(2) as u64,
                params_json: r.get(3),
                study: meta.clone(),
                baseline,
            });
        }
        out.sort_by_key(|j| j.key.index);
        Ok(out)
    }

    /// Refuses a worker id this coordinator never registered (or has pruned).
    async fn registered(&mut self, worker: &str, t: f64) -> Result<()> {
        let n = sqlx::query("UPDATE workers SET last_seen = ? WHERE id = ?")
            .bind(t)
            .bind(worker)
            .execute(&mut self.conn)
            .await?
            .rows_affected();
        if n == 0 {
            return Err(Error::NotFound(format!(
                "worker `{}` is not registered with this coordinator: register again",
                crate::limits::escaped(worker)
            )));
        }
        Ok(())
    }

    /// The job's state (`Leased`, or `Done` by this attempt) when `k` is its current
    /// attempt. Then the caller must be its holder with its secret, or the whole request
    /// is refused with PERMISSION_DENIED before anything changes. A stale attempt is
    /// `None`: such a request is answered as before (rejected, lost), changing nothing.
    async fn current_lease(&mut self, worker: &str, k: &LeaseKey) -> Result<Option<JobState>> {
        let row = sqlx::query(
            "SELECT state, attempt, worker, lease_secret FROM jobs WHERE study_id = ? AND idx = ?",
        )
        .bind(k.study_id)
        .bind(k.index as i64)
        .fetch_optional(&mut self.conn)
        .await?;
        let Some(r) = row else {
            return Ok(None);
        };
        let state = match r.get::<String, _>(0).as_str() {
            "leased" => JobState::Leased,
            "done" => JobState::Done,
            _ => return Ok(None),
        };
        if r.get::<i64, _>(1) as u64 != k.attempt {
            return Ok(None);
        }
        let holder: Option<String> = r.get(2);
        let secret: Option<String> = r.get(3);
        if holder.as_deref() != Some(worker) || secret.as_deref() != Some(&k.secret_hex()) {
            tracing::warn!(
                worker = %crate::limits::escaped(worker),
                study = k.study_id,
                index = k.index,
                attempt = k.attempt,
                "refused: a lease presented by a caller that does not hold it"
            );
            return Err(Error::PermissionDenied(format!(
                "job {} of study {} (attempt {}) is not leased to worker `{}` with this secret",
                k.index,
                k.study_id,
                k.attempt,
                crate::limits::escaped(worker)
            )));
        }
        self.unclaimed.remove(&(k.study_id, k.index, k.attempt));
        Ok(Some(state))
    }

    async fn heartbeat(&mut self, worker: &str, keys: Vec<LeaseKey>) -> Result<Vec<LeaseKey>> {
        let t = now();
        let expires = t + self.config.lease_ttl.as_secs_f64();
        self.registered(worker, t).await?;
        let mut current = Vec::with_capacity(keys.len());
        for k in &keys {
            current.push(self.current_lease(worker, k).await?);
        }
        let mut lost = Vec::new();
        for (k, current) in keys.into_iter().zip(current) {
            if current != Some(JobState::Leased) {
                lost.push(k);
                continue;
            }
            sqlx::query("UPDATE jobs SET lease_expires = ? WHERE study_id = ? AND idx = ?")
                .bind(expires)
                .bind(k.study_id)
                .bind(k.index as i64)
                .execute(&mut self.conn)
                .await?;
        }
        Ok(lost)
    }

    async fn complete(
        &mut self,
        worker: &str,
        done: Vec<(LeaseKey, StoredResult)>,
    ) -> Result<Vec<CompletionOutcome>> {
        let t = now();
        self.registered(worker, t).await?;
        for (k, res) in &done {
            crate::limits::check_result(
                &self.config.limits,
                &crate::limits::ResultView {
                    job: format!("job {} of study {}", k.index, k.study_id),
                    metrics: &res.metrics,
                    artifact: res.artifact.as_deref(),
                    run_seconds: res.run_seconds,
                },
            )?;
        }
        let mut current = Vec::with_capacity(done.len());
        for (k, _) in &done {
            current.push(self.current_lease(worker, k).await?);
        }
        let mut out = Vec::with_capacity(done.len());
        let mut touched = Vec::new();
        for ((k, res), current) in done.into_iter().zip(current) {
            if current == Some(JobState::Done) {
                out.push(CompletionOutcome::Duplicate);
                continue;
            }
            if current.is_none() {
                tracing::warn!(
                    worker = %crate::limits::escaped(worker),
                    study = k.study_id,
                    index = k.index,
                    attempt = k.attempt,
                    "stale completion rejected"
                );
                out.push(CompletionOutcome::Rejected);
                continue;
            }
            let metrics = metrics_json(&res.metrics);
            let n = sqlx::query(
                "UPDATE jobs SET state = 'done', metrics = ?, artifact = ?, run_seconds = ?, finished_at = ?,
                     lease_expires = NULL, last_error = NULL
                 WHERE study_id = ? AND idx = ? AND attempt = ? AND state = 'leased'",
            )
            .bind(metrics)
            .bind(res.artifact)
            .bind(res.run_seconds)
            .bind(t)
            .bind(k.study_id)
            .bind(k.index as i64)
            .bind(k.attempt as i64)
            .execute(&mut self.conn)
            .await?
            .rows_affected();
            if n == 1 {
                if let Ok(m) = self.meta(k.study_id).await {
                    crate::telemetry::global()
                        .job_run_seconds
                        .get_or_create(&crate::telemetry::KindLabel {
                            kind: m.kind.clone(),
                        })
                        .observe(res.run_seconds);
                }
                // A finished baseline releases its dependents.
                sqlx::query("UPDATE jobs SET state = 'pending' WHERE study_id = ? AND depends_on = ? AND state = 'waiting'")
                    .bind(k.study_id)
                    .bind(k.index as i64)
                    .execute(&mut self.conn)
                    .await?;
                out.push(CompletionOutcome::Accepted);
                touched.push(k.study_id);
            } else {
                // Leased before this request, done since: the same completion twice in
                // one batch.
                out.push(CompletionOutcome::Duplicate);
            }
        }
        touched.sort_unstable();
        touched.dedup();
        for s in touched {
            self.maybe_stop(s, t).await?;
            self.maybe_finish(s, t).await?;
        }
        Ok(out)
    }

    fn backoff(&self, failures: u64) -> f64 {
        let b = self.config.retry_base.as_secs_f64()
            * 2f64.powi(failures.saturating_sub(1).min(30) as i32);
        b.min(self.config.retry_max.as_secs_f64())
    }

    /// Records a failed attempt of a leased job (already checked to hold `attempt`).
    /// The stored message says which failed attempt this was, of `max_attempts`: the same
    /// count as the `failures` column and "failed after N attempt(s)" (a release or a
    /// lease lost to a restart is not an attempt).
    async fn record_failure(
        &mut self,
        sid: i64,
        idx: u64,
        error: &str,
        t: f64,
        permanent: bool,
    ) -> Result<FailOutcome> {
        let meta = self.meta(sid).await?;
        let row = sqlx::query("SELECT failures, baseline FROM jobs WHERE study_id = ? AND idx = ?")
            .bind(sid)
            .bind(idx as i64)
            .fetch_one(&mut self.conn)
            .await?;
        let failures = row.get::<i64, _>(0) as u64 + 1;
        let is_baseline = row.get::<i64, _>(1) != 0;
        let error = &if permanent {
            format!(
                "{error}; failed attempt {failures} of {}, not retried: the failure is deterministic",
                meta.max_attempts
            )
        } else {
            format!(
                "{error}; failed attempt {failures} of {}",
                meta.max_attempts
            )
        };
        if !permanent && failures < meta.max_attempts as u64 {
            sqlx::query(
                "UPDATE jobs SET state = 'pending', failures = ?, last_error = ?, lease_expires = NULL, not_before = ?
                 WHERE study_id = ? AND idx = ?",
            )
            .bind(failures as i64)
            .bind(error)
            .bind(t + self.backoff(failures))
            .bind(sid)
            .bind(idx as i64)
            .execute(&mut self.conn)
            .await?;
            return Ok(FailOutcome::Retry);
        }
        sqlx::query(
            "UPDATE jobs SET state = 'failed', failures = ?, last_error = ?, lease_expires = NULL, finished_at = ?
             WHERE study_id = ? AND idx = ?",
        )
        .bind(failures as i64)
        .bind(error)
        .bind(t)
        .bind(sid)
        .bind(idx as i64)
        .execute(&mut self.conn)
        .await?;
        if is_baseline {
            let msg = format!("baseline job {idx} failed after {failures} attempt(s): {error}");
            sqlx::query(
                "UPDATE jobs SET state = 'failed', last_error = ?, finished_at = ?
                 WHERE study_id = ? AND depends_on = ? AND state IN ('waiting', 'pending')",
            )
            .bind(&msg)
            .bind(t)
            .bind(sid)
            .bind(idx as i64)
            .execute(&mut self.conn)
            .await?;
        }
        self.maybe_finish(sid, t).await?;
        Ok(FailOutcome::Failed)
    }

    async fn fail(
        &mut self,
        worker: &str,
        k: LeaseKey,
        error: &str,
        mode: FailMode,
    ) -> Result<FailOutcome> {
        let t = now();
        self.registered(worker, t).await?;
        if self.current_lease(worker, &k).await? != Some(JobState::Leased) {
            return Ok(FailOutcome::Rejected);
        }
        if mode == FailMode::Release {
            sqlx::query("UPDATE jobs SET state = 'pending', lease_expires = NULL WHERE study_id = ? AND idx = ?")
                .bind(k.study_id)
                .bind(k.index as i64)
                .execute(&mut self.conn)
                .await?;
            return Ok(FailOutcome::Released);
        }
        let permanent = mode == FailMode::Permanent;
        let error = format!(
            "{} (worker {})",
            crate::limits::truncated(error, self.config.limits.max_error_bytes),
            crate::limits::escaped(worker)
        );
        self.record_failure(k.study_id, k.index, &error, t, permanent)
            .await
    }

    async fn reap(&mut self) -> Result<u64> {
        let t = now();
        let expired = sqlx::query("SELECT study_id, idx, attempt, worker FROM jobs WHERE state = 'leased' AND lease_expires < ?")
            .bind(t)
            .fetch_all(&mut self.conn)
            .await?;
        let n = expired.len() as u64;
        crate::telemetry::global().leases_expired.inc_by(n);
        for r in expired {
            let sid: i64 = r.get(0);
            let idx = r.get::<i64, _>(1) as u64;
            let attempt = r.get::<i64, _>(2);
            let worker: Option<String> = r.get(3);
            if self.unclaimed.remove(&(sid, idx, attempt as u64)) {
                tracing::info!(
                    study = sid,
                    index = idx,
                    attempt,
                    "a lease carried through a restart was never claimed: given back untried"
                );
                sqlx::query(
                    "UPDATE jobs SET state = 'pending', lease_expires = NULL WHERE study_id = ? AND idx = ?",
                )
                .bind(sid)
                .bind(idx as i64)
                .execute(&mut self.conn)
                .await?;
                continue;
            }
            let msg = format!(
                "lease expired: worker {} sent no heartbeat (lease {attempt})",
                worker.unwrap_or_default()
            );
            tracing::warn!(study = sid, index = idx, "{msg}");
            self.record_failure(sid, idx, &msg, t, false).await?;
        }
        if t - self.housekept >= HOUSEKEEPING_S.min(self.config.worker_ttl.as_secs_f64()) {
            self.housekept = t;
            self.housekeeping(t).await?;
        }
        Ok(n)
    }

    /// Every [`HOUSEKEEPING_S`] (or worker TTL, if shorter): workers gone for longer than `worker_ttl` (and holding
    /// no lease) are removed, and the WAL is checkpointed (PASSIVE: it never waits for
    /// readers; `journal_size_limit` then keeps the file from staying large).
    async fn housekeeping(&mut self, t: f64) -> Result<()> {
        let pruned = sqlx::query(
            "DELETE FROM workers WHERE last_seen < ?
             AND NOT EXISTS (SELECT 1 FROM jobs WHERE state = 'leased' AND jobs.worker = workers.id)",
        )
        .bind(t - self.config.worker_ttl.as_secs_f64())
        .execute(&mut self.conn)
        .await?
        .rows_affected();
        if pruned > 0 {
            tracing::info!(
                workers = pruned,
                "pruned workers not seen for the worker TTL"
            );
        }
        // Outside the group's transaction, after its commit (see `run`).
        self.checkpoint_due = true;
        Ok(())
    }

    async fn max_db_bytes(&mut self, bytes: Option<u64>) -> Result<u64> {
        let page: i64 = sqlx::query_scalar("PRAGMA page_size")
            .fetch_one(&mut self.conn)
            .await?;
        // SQLite's own maximum when there is no cap.
        let pages = bytes.map_or(4_294_967_294, |b| (b / page.max(1) as u64).max(1));
        let now: i64 = sqlx::query_scalar(&format!("PRAGMA max_page_count = {pages}"))
            .fetch_one(&mut self.conn)
            .await?;
        Ok(now as u64)
    }

    async fn delete(&mut self, name: &str) -> Result<DeleteOutcome> {
        let row = study_row(&mut self.conn, name, "id, state").await?;
        let sid: i64 = row.get(0);
        let state = StudyState::parse(&row.get::<String, _>(1))?;
        if state.is_open() {
            return Err(Error::Conflict(format!(
                "study `{name}` is {state}: cancel it first (`coordinator cancel {name}`), \
                 then delete it"
            )));
        }
        // One transaction with the rest of the writer's group: all of it or nothing.
        let jobs = sqlx::query("DELETE FROM jobs WHERE study_id = ?")
            .bind(sid)
            .execute(&mut self.conn)
            .await?
            .rows_affected();
        // The dashboard's per-study tables (migration 0003) go with it.
        for table in ["study_inputs", "study_state_counts", "study_workers"] {
            sqlx::query(&format!("DELETE FROM {table} WHERE study_id = ?"))
                .bind(sid)
                .execute(&mut self.conn)
                .await?;
        }
        sqlx::query("DELETE FROM studies WHERE id = ?")
            .bind(sid)
            .execute(&mut self.conn)
            .await?;
        let gone = sqlx::query(
            "DELETE FROM inputs WHERE sha256 NOT IN (SELECT sha256 FROM study_inputs) RETURNING size",
        )
        .fetch_all(&mut self.conn)
        .await?;
        self.studies.remove(&sid);
        self.vtime.remove(&sid);
        self.stop_rules.remove(&sid);
        self.stop_checked.remove(&sid);
        let out = DeleteOutcome {
            jobs,
            inputs: gone.len() as u64,
            input_bytes: gone.iter().map(|r| r.get::<i64, _>(0) as u64).sum(),
        };
        tracing::info!(study = name, ?out, "study deleted");
        Ok(out)
    }

    async fn maybe_finish(&mut self, sid: i64, t: f64) -> Result<()> {
        let open = sqlx::query(
            "SELECT EXISTS (SELECT 1 FROM jobs WHERE study_id = ? AND state IN ('waiting', 'pending', 'leased'))",
        )
        .bind(sid)
        .fetch_one(&mut self.conn)
        .await?
        .get::<i64, _>(0);
        if open == 0 {
            sqlx::query("UPDATE studies SET state = 'finished', finished_at = ? WHERE id = ? AND state = 'active'")
                .bind(t)
                .bind(sid)
                .execute(&mut self.conn)
                .await?;
        }
        Ok(())
    }

    async fn cancel(&mut self, name: &str) -> Result<u64> {
        let row = study_row(&mut self.conn, name, "id").await?;
        let sid: i64 = row.get(0);
        let t = now();
        let n = sqlx::query(
            "UPDATE jobs SET state = 'cancelled', lease_expires = NULL, finished_at = ?
             WHERE study_id = ? AND state IN ('waiting', 'pending', 'leased')",
        )
        .bind(t)
        .bind(sid)
        .execute(&mut self.conn)
        .await?
        .rows_affected();
        sqlx::query("UPDATE studies SET state = 'cancelled', finished_at = ? WHERE id = ? AND state IN ('active', 'enumerating')")
            .bind(t)
            .bind(sid)
            .execute(&mut self.conn)
            .await?;
        Ok(n)
    }
}

fn metrics_json(m: &BTreeMap<String, f64>) -> String {
    let obj: serde_json::Map<String, Value> = m
        .iter()
        .map(|(k, v)| {
            (
                k.clone(),
                serde_json::Number::from_f64(*v)
                    .map(Value::Number)
                    .unwrap_or(Value::Null),
            )
        })
        .collect();
    Value::Object(obj).to_string()
}

fn parse_metrics(s: Option<&str>) -> BTreeMap<String, Option<f64>> {
    let Some(s) = s else { return BTreeMap::new() };
    serde_json::from_str::<BTreeMap<String, Option<f64>>>(s).unwrap_or_default()
}

/// Progress of studies, read from any pool (the coordinator's or a CLI's read-only one);
/// `held` as this build's pipeline defaults see it.
pub async fn status(pool: &SqlitePool, study: Option<&str>) -> Result<Vec<StudyInfo>> {
    status_against(pool, study, Pipeline::this_build()).await
}

/// [`status`], with `held` against the pipeline `here`.
async fn status_against(
    pool: &SqlitePool,
    study: Option<&str>,
    here: &Pipeline,
) -> Result<Vec<StudyInfo>> {
    let rows = match study {
        Some(name) => {
            let rows = sqlx::query("SELECT id, name, kind, state, priority, job_count, created_at, pipeline_schema, pipeline_defaults FROM studies WHERE name = ?")
                .bind(name)
                .fetch_all(pool)
                .await?;
            if rows.is_empty() {
                return Err(Error::NotFound(format!("no study named `{name}`")));
            }
            rows
        }
        None => {
            sqlx::query("SELECT id, name, kind, state, priority, job_count, created_at, pipeline_schema, pipeline_defaults FROM studies ORDER BY id")
                .fetch_all(pool)
                .await?
        }
    };
    let t = now();
    let mut out = Vec::new();
    for r in rows {
        let sid: i64 = r.get(0);
        let counts = state_counts(pool, sid).await?;
        // Rate over the last 30 s of completions (or since the first one).
        let window = 30.0;
        let rate_row = sqlx::query(
            "SELECT COUNT(*), MIN(finished_at) FROM jobs WHERE study_id = ? AND state = 'done' AND finished_at > ?",
        )
        .bind(sid)
        .bind(t - window)
        .fetch_one(pool)
        .await?;
        let recent = rate_row.get::<i64, _>(0) as f64;
        let first: Option<f64> = rate_row.get(1);
        let span = first.map(|f| (t - f).clamp(1.0, window)).unwrap_or(window);
        let rate = recent / span;
        let failures = sqlx::query("SELECT idx, last_error, attempt FROM jobs WHERE study_id = ? AND state = 'failed' ORDER BY idx LIMIT 20")
            .bind(sid)
            .fetch_all(pool)
            .await?
            .into_iter()
            .map(|f| FailureInfo {
                index: f.get::<i64, _>(0) as u64,
                error: f.get::<Option<String>, _>(1).unwrap_or_default(),
                attempts: f.get::<i64, _>(2) as u64,
            })
            .collect();
        let job_count = r.get::<i64, _>(5) as u64;
        let open = JobState::ALL
            .into_iter()
            .filter(|s| !s.is_final())
            .map(|s| counts.get(s.as_str()).copied().unwrap_or(0))
            .sum::<u64>();
        let eta = if open == 0 {
            Some(0.0)
        } else if rate > 0.0 {
            Some(open as f64 / rate)
        } else {
            None
        };
        let kind: String = r.get(2);
        let live: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM workers WHERE last_seen > ?
             AND (kinds = '' OR ',' || kinds || ',' LIKE '%,' || ? || ',%')",
        )
        .bind(t - WORKER_SEEN_S)
        .bind(&kind)
        .fetch_one(pool)
        .await?;
        let state = StudyState::parse(&r.get::<String, _>(3))?;
        let name: String = r.get(1);
        let held = if state.is_open() {
            here.refuses(
                &name,
                r.get::<Option<String>, _>(7).as_deref(),
                r.get::<Option<String>, _>(8).as_deref(),
                "leased",
            )
        } else {
            None
        };
        out.push(StudyInfo {
            live_workers_for_kind: Some(live as u64),
            held,
            study_id: sid,
            name,
            kind: r.get(2),
            state,
            priority: r.get::<i64, _>(4) as u32,
            job_count,
            counts,
            jobs_per_second: rate,
            eta_seconds: eta,
            failures,
        });
    }
    Ok(out)
}

/// The `studies` row named `name` with `columns`, or `NotFound` naming it.
/// Why a stored study of other pipeline defaults is not `what` (resumed, extended,
/// leased) by this build, naming the defaults that differ.
fn other_pipeline(name: &str, stored: Option<&str>, ours: &str, what: &str) -> String {
    let diff = stored
        .map(|s| i2s_study::settings::defaults_diff(s, ours))
        .unwrap_or_default();
    let listed = if diff.is_empty() {
        "the stored defaults are not known".to_string()
    } else {
        format!("stored → this build: {}", diff.join("; "))
    };
    format!(
        "study `{name}` was submitted by a build with other default pipeline settings \
         ({listed}), so it is not {what} by this one: its done jobs are kept, and \
         finishing it with these defaults would mix two pipelines. Resume it with the \
         build that submitted it, or submit the study under a new `name` to compute it \
         with this build (or set the changed settings in its `[pipeline]` table)"
    )
}

async fn study_row<'e, E>(ex: E, name: &str, columns: &str) -> Result<sqlx::sqlite::SqliteRow>
where
    E: sqlx::SqliteExecutor<'e>,
{
    sqlx::query(&format!("SELECT {columns} FROM studies WHERE name = ?"))
        .bind(name)
        .fetch_optional(ex)
        .await?
        .ok_or_else(|| Error::NotFound(format!("no study named `{name}`")))
}

/// Every job of a study by index, read from any pool.
pub async fn export(
    pool: &SqlitePool,
    study: &str,
    with_artifacts: bool,
) -> Result<Vec<ExportRow>> {
    let sid: i64 = study_row(pool, study, "id").await?.get(0);
    let sql = format!(
        "SELECT idx, params, baseline, state, attempt, failures, worker, leased_at, finished_at, run_seconds, last_error, metrics, {}
         FROM jobs WHERE study_id = ? ORDER BY idx",
        if with_artifacts { "artifact" } else { "NULL" }
    );
    let rows = sqlx::query(&sql).bind(sid).fetch_all(pool).await?;
    rows.into_iter()
        .map(|r| -> Result<ExportRow> {
            Ok(ExportRow {
                index: r.get::<i64, _>(0) as u64,
                params: serde_json::from_str(&r.get::<String, _>(1)).unwrap_or(Value::Null),
                baseline: r.get::<i64, _>(2) != 0,
                status: JobState::parse(&r.get::<String, _>(3))?,
                attempts: r.get::<i64, _>(4) as u64,
                failures: r.get::<i64, _>(5) as u64,
                worker: r.get(6),
                leased_at: r.get(7),
                finished_at: r.get(8),
                run_seconds: r.get(9),
                error: r.get(10),
                metrics: parse_metrics(r.get::<Option<String>, _>(11).as_deref()),
                artifact: r.get(12),
            })
        })
        .collect()
}

/// Jobs per state of one study (states with no job left out). Reads the counts the
/// triggers of migration 0003 keep; a database not yet migrated (a read-only CLI on an
/// older file) is counted the slow way.
pub async fn state_counts(pool: &SqlitePool, sid: i64) -> Result<BTreeMap<String, u64>> {
    let kept = sqlx::query("SELECT state, n FROM study_state_counts WHERE study_id = ? AND n > 0")
        .bind(sid)
        .fetch_all(pool)
        .await;
    let rows = match kept {
        Ok(rows) => rows,
        Err(sqlx::Error::Database(e)) if e.message().contains("no such table") => {
            sqlx::query("SELECT state, COUNT(*) FROM jobs WHERE study_id = ? GROUP BY state")
                .bind(sid)
                .fetch_all(pool)
                .await?
        }
        Err(e) => return Err(e.into()),
    };
    Ok(rows
        .into_iter()
        .map(|c| (c.get::<String, _>(0), c.get::<i64, _>(1) as u64))
        .collect())
}

/// Failed jobs of a study sharing one message (the message without the queue's
/// "(worker …, attempt …)" suffix).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FailureGroup {
    pub message: String,
    pub count: u64,
    pub first_index: u64,
    pub last_index: u64,
}

/// A study's failed jobs grouped by message, largest group first (at most `limit`).
pub async fn failure_groups(pool: &SqlitePool, sid: i64, limit: u32) -> Result<Vec<FailureGroup>> {
    let rows = sqlx::query(
        "SELECT CASE WHEN instr(last_error, ' (worker ') > 0
                     THEN substr(last_error, 1, instr(last_error, ' (worker ') - 1)
                     ELSE COALESCE(last_error, '') END AS msg,
                COUNT(*), MIN(idx), MAX(idx)
         FROM jobs WHERE study_id = ? AND state = 'failed'
         GROUP BY msg ORDER BY COUNT(*) DESC, MIN(idx) LIMIT ?",
    )
    .bind(sid)
    .bind(limit as i64)
    .fetch_all(pool)
    .await?;
    Ok(rows
        .into_iter()
        .map(|r| FailureGroup {
            message: r.get(0),
            count: r.get::<i64, _>(1) as u64,
            first_index: r.get::<i64, _>(2) as u64,
            last_index: r.get::<i64, _>(3) as u64,
        })
        .collect())
}

/// What one worker did for one study (kept by the triggers of migration 0003).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StudyWorker {
    pub study_id: i64,
    pub study: String,
    pub worker: String,
    /// The name the worker registered with (empty if unknown).
    pub name: String,
    /// Leases taken (attempts started).
    pub leases: u64,
    pub done: u64,
    /// Failed attempts (reported failures and expired leases).
    pub failures: u64,
    /// Jobs it holds now.
    pub leased_now: u64,
    /// When it last took a job of the study, s since the epoch.
    pub last_lease_at: Option<f64>,
}

/// The workers that ran jobs of a study (`sid`), or the studies a worker ran jobs of
/// (`worker`); most completions first.
pub async fn study_workers(
    pool: &SqlitePool,
    sid: Option<i64>,
    worker: Option<&str>,
) -> Result<Vec<StudyWorker>> {
    let rows = sqlx::query(
        "SELECT sw.study_id, s.name, sw.worker, COALESCE(w.name, ''), sw.leases, sw.done, sw.failures, sw.last_at,
                (SELECT COUNT(*) FROM jobs j WHERE j.study_id = sw.study_id AND j.state = 'leased' AND j.worker = sw.worker)
         FROM study_workers sw JOIN studies s ON s.id = sw.study_id LEFT JOIN workers w ON w.id = sw.worker
         WHERE (?1 IS NULL OR sw.study_id = ?1) AND (?2 IS NULL OR sw.worker = ?2)
         ORDER BY sw.done DESC, sw.worker",
    )
    .bind(sid)
    .bind(worker)
    .fetch_all(pool)
    .await?;
    Ok(rows
        .into_iter()
        .map(|r| StudyWorker {
            study_id: r.get(0),
            study: r.get(1),
            worker: r.get(2),
            name: r.get(3),
            leases: r.get::<i64, _>(4) as u64,
            done: r.get::<i64, _>(5) as u64,
            failures: r.get::<i64, _>(6) as u64,
            last_lease_at: r.get(7),
            leased_now: r.get::<i64, _>(8) as u64,
        })
        .collect())
}

/// A registered worker.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WorkerInfo {
    pub id: String,
    pub name: String,
    pub threads: u32,
    /// Kinds it declared (empty: any).
    pub kinds: Vec<String>,
    pub registered_at: f64,
    pub last_seen: f64,
    /// Seen within [`WORKER_SEEN_S`].
    pub live: bool,
    /// Jobs it holds now.
    pub leased_now: u64,
}

/// Every registered worker (or the one with id `only`), most recently seen first.
pub async fn workers(pool: &SqlitePool, only: Option<&str>) -> Result<Vec<WorkerInfo>> {
    let t = now();
    let mut leased: HashMap<String, u64> = HashMap::new();
    for r in sqlx::query("SELECT worker, COUNT(*) FROM jobs WHERE state = 'leased' GROUP BY worker")
        .fetch_all(pool)
        .await?
    {
        if let Some(w) = r.get::<Option<String>, _>(0) {
            leased.insert(w, r.get::<i64, _>(1) as u64);
        }
    }
    let rows = sqlx::query(
        "SELECT id, name, threads, kinds, registered_at, last_seen FROM workers
         WHERE ?1 IS NULL OR id = ?1 ORDER BY last_seen DESC, id",
    )
    .bind(only)
    .fetch_all(pool)
    .await?;
    Ok(rows
        .into_iter()
        .map(|r| {
            let id: String = r.get(0);
            let last_seen: f64 = r.get(5);
            WorkerInfo {
                leased_now: leased.get(&id).copied().unwrap_or(0),
                name: r.get(1),
                threads: r.get::<i64, _>(2) as u32,
                kinds: r
                    .get::<String, _>(3)
                    .split(',')
                    .filter(|k| !k.is_empty())
                    .map(String::from)
                    .collect(),
                registered_at: r.get(4),
                live: t - last_seen <= WORKER_SEEN_S,
                last_seen,
                id,
            }
        })
        .collect())
}
