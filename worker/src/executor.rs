//! The executor trait: how a worker runs one job. The numeric pipeline implements it;
//! tests implement their own. Executors are called on a blocking thread, never on the
//! async runtime, and must be deterministic: the result depends only on the job
//! (study spec, index, parameters, seed) and its inputs.

use std::collections::BTreeMap;
use std::path::PathBuf;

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
    pub spec: serde_json::Value,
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

/// Why a job did not complete. `retry: true` (what a plain message converts to) is a
/// failure of this attempt, retried with backoff up to the study's `max_attempts`;
/// `retry: false` is deterministic — the same job would fail the same way (a job's result
/// depends only on its spec, index and inputs) — and fails the job at once.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JobError {
    pub message: String,
    pub retry: bool,
}

impl JobError {
    /// A deterministic failure: not retried.
    pub fn permanent(message: impl Into<String>) -> Self {
        JobError {
            message: message.into(),
            retry: false,
        }
    }
}

impl From<String> for JobError {
    fn from(message: String) -> Self {
        JobError {
            message,
            retry: true,
        }
    }
}

impl From<&str> for JobError {
    fn from(message: &str) -> Self {
        message.to_string().into()
    }
}

impl std::fmt::Display for JobError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// Runs jobs. `Err` is a failure ([`JobError`]: retried, or not when deterministic);
/// numeric outcomes belong in the metrics.
pub trait Executor: Send + Sync + 'static {
    /// Study kinds this executor runs; empty means any.
    fn kinds(&self) -> Vec<String> {
        Vec::new()
    }
    /// Runs one job.
    fn execute(&self, job: &JobInput) -> std::result::Result<JobOutput, JobError>;
}

/// The worker's production executor: dispatches on the study kind to the numeric
/// pipeline ([`crate::pipeline`]); trials and reference kinematics are cached per input.
#[derive(Default)]
pub struct PipelineExecutor {
    cache: crate::pipeline::ContextCache,
}

impl Executor for PipelineExecutor {
    fn execute(&self, job: &JobInput) -> std::result::Result<JobOutput, JobError> {
        crate::pipeline::run_job(&self.cache, job).map_err(|e| {
            // Bad input, settings and unbuilt kinds fail the same way every time; only
            // I/O and the coordinator connection can go differently on another attempt.
            let retry = matches!(e, crate::Error::Io { .. } | crate::Error::Rpc(_));
            JobError {
                message: e.to_string(),
                retry,
            }
        })
    }
}
