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
            // Bad input and out-of-range settings fail the same way every time (the
            // result depends only on spec, index and inputs). I/O, the coordinator
            // connection, and what this build cannot do (another worker's build might)
            // can go differently on another attempt.
            let retry = matches!(
                e,
                crate::Error::Io { .. } | crate::Error::Rpc(_) | crate::Error::Unsupported(_)
            );
            JobError {
                message: e.to_string(),
                retry,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn job(kind: &str, pipeline: serde_json::Value, trial: PathBuf) -> JobInput {
        JobInput {
            study_id: 1,
            study_name: "t".into(),
            index: 0,
            attempt: 1,
            seed: 1,
            kind: kind.into(),
            params: json!({}),
            spec: json!({ "pipeline": pipeline }),
            inputs: vec![LocalInput {
                role: "trial".into(),
                name: "walk.c3d".into(),
                // The cache keys on the content hash: one per file of the test.
                sha256: format!(
                    "{:0>64}",
                    trial.to_string_lossy().bytes().map(u64::from).sum::<u64>()
                ),
                path: trial,
            }],
            baseline: None,
        }
    }

    /// What may go differently on another attempt is retried; what the job's own input
    /// decides is not.
    #[test]
    fn pipeline_errors_say_whether_to_retry() {
        let dir = tempfile::tempdir().unwrap();
        let garbage = dir.path().join("garbage.c3d");
        std::fs::write(&garbage, b"not a c3d file at all").unwrap();
        let exec = PipelineExecutor::default();
        let run = |kind: &str, pipeline: serde_json::Value, path: &std::path::Path| {
            exec.execute(&job(kind, pipeline, path.to_path_buf()))
                .expect_err("must fail")
        };
        // A corrupt trial: the same every time.
        let e = run("validation", json!({}), &garbage);
        assert!(!e.retry, "{e}");
        // An out-of-range setting: the same every time.
        let e = run("validation", json!({ "recruitment_exponent": 5 }), &garbage);
        assert!(
            !e.retry && e.message.contains("recruitment_exponent"),
            "{e}"
        );
        // A file the worker cannot read right now (I/O): retried, and not cached.
        let missing = dir.path().join("missing.c3d");
        let e = run("validation", json!({}), &missing);
        assert!(e.retry && e.message.contains("missing.c3d"), "{e}");
        std::fs::copy(&garbage, &missing).unwrap();
        let e = run("validation", json!({}), &missing);
        assert!(
            !e.retry,
            "after the file appeared, its content decides: {e}"
        );
        // What this build cannot do — another build may: retried.
        let e = run("systematic", json!({}), &garbage);
        assert!(e.retry && e.message.contains("systematic"), "{e}");
        let e = run(
            "validation",
            json!({ "friction_model": "sphere" }),
            &garbage,
        );
        assert!(e.retry && e.message.contains("sphere"), "{e}");
    }
}
