//! What a job is on both sides of the wire: the leased job as a kind's run sees it, what
//! it produces, the job states of the queue, and one exported row of a study's results.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use serde_json::Value;

/// One input file of a study, available locally (fetched and verified by hash).
#[derive(Debug, Clone)]
pub struct LocalInput {
    /// Role in the spec (`trial`, `model`, …).
    pub role: String,
    /// File name as written in the spec.
    pub name: String,
    /// Content hash (SHA-256, hex).
    pub sha256: String,
    /// Path of the verified local copy.
    pub path: PathBuf,
}

/// A leased job, as the executor sees it.
#[derive(Debug, Clone)]
pub struct JobInput {
    pub study_id: i64,
    pub study_name: String,
    pub index: u64,
    pub attempt: u64,
    /// Seed derived from (study seed, index).
    pub seed: u64,
    /// Study kind (`validation`, `foot_posture`, `systematic`, `monte_carlo`).
    pub kind: String,
    /// Parameters of this sample (JSON object).
    pub params: serde_json::Value,
    /// The normalized study spec (JSON).
    pub spec: crate::schema::StoredSpec,
    pub inputs: Vec<LocalInput>,
    /// Index of the baseline job and its result, when the job depends on one.
    pub baseline: Option<(u64, JobOutput)>,
}

/// What a job produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JobOutput {
    /// Named metrics.
    pub metrics: BTreeMap<String, f64>,
    /// Optional binary artifact (e.g. CSV trajectories).
    pub artifact: Option<Vec<u8>>,
}

/// A state from its stored name (the serde name, as `as_str` writes it).
fn parse_name<T: serde::de::DeserializeOwned>(s: &str, what: &str) -> crate::Result<T> {
    serde_json::from_value(Value::String(s.into()))
        .map_err(|_| crate::Error::input(format!("unknown {what} {s:?}")))
}

/// State of a job in the queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    /// Waits for its baseline job.
    Waiting,
    /// Ready to be leased (possibly after a backoff).
    Pending,
    /// Held by a worker.
    Leased,
    /// Finished with metrics.
    Done,
    /// Failed for good.
    Failed,
    /// Its study was cancelled.
    Cancelled,
}

impl JobState {
    /// Every state, in the order of a job's life.
    pub const ALL: [JobState; 6] = [
        JobState::Waiting,
        JobState::Pending,
        JobState::Leased,
        JobState::Done,
        JobState::Failed,
        JobState::Cancelled,
    ];

    /// The name stored in the database and shown to users.
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Waiting => "waiting",
            JobState::Pending => "pending",
            JobState::Leased => "leased",
            JobState::Done => "done",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
        }
    }

    /// The state of a stored name; an error names the value.
    pub fn parse(s: &str) -> crate::Result<JobState> {
        parse_name(s, "job state")
    }

    /// Whether the job will not change any more.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            JobState::Done | JobState::Failed | JobState::Cancelled
        )
    }
}

impl std::fmt::Display for JobState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// State of a study in the queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StudyState {
    /// A large study whose jobs are still being stored, in chunks; its jobs are leased
    /// once it is complete (then `active`).
    Enumerating,
    /// Has unfinished jobs.
    Active,
    /// Every job done or failed.
    Finished,
    /// Cancelled by a user; done jobs are kept.
    Cancelled,
}

impl StudyState {
    /// The name stored in the database and shown to users.
    pub fn as_str(self) -> &'static str {
        match self {
            StudyState::Enumerating => "enumerating",
            StudyState::Active => "active",
            StudyState::Finished => "finished",
            StudyState::Cancelled => "cancelled",
        }
    }

    /// Not finished or cancelled yet (enumerating or active).
    pub fn is_open(self) -> bool {
        matches!(self, StudyState::Enumerating | StudyState::Active)
    }

    /// The state of a stored name; an error names the value.
    pub fn parse(s: &str) -> crate::Result<StudyState> {
        parse_name(s, "study state")
    }
}

impl std::fmt::Display for StudyState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One row of an export: a job with its parameters, state, bookkeeping and metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExportRow {
    pub index: u64,
    pub params: Value,
    pub baseline: bool,
    pub status: JobState,
    pub attempts: u64,
    pub failures: u64,
    pub worker: Option<String>,
    pub leased_at: Option<f64>,
    pub finished_at: Option<f64>,
    pub run_seconds: Option<f64>,
    pub error: Option<String>,
    pub metrics: BTreeMap<String, Option<f64>>,
    #[serde(skip)]
    pub artifact: Option<Vec<u8>>,
}

impl ExportRow {
    /// A done job with these parameters and metrics (tests of the reports and plots).
    #[doc(hidden)]
    pub fn done(
        index: u64,
        params: Value,
        metrics: impl IntoIterator<Item = (String, f64)>,
    ) -> Self {
        ExportRow {
            index,
            params,
            baseline: false,
            status: JobState::Done,
            attempts: 1,
            failures: 0,
            worker: None,
            leased_at: None,
            finished_at: None,
            run_seconds: None,
            error: None,
            metrics: metrics.into_iter().map(|(k, v)| (k, Some(v))).collect(),
            artifact: None,
        }
    }
}
