//! The executor trait: how a worker runs one job. [`PipelineExecutor`] runs the study
//! kinds; tests implement their own. Executors are called on a blocking thread, never on
//! the async runtime, and must be deterministic: the result depends only on the job
//! (study spec, index, parameters, seed) and its inputs.

pub use i2s_study::job::{JobInput, JobOutput, LocalInput};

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
    /// Study kinds this executor runs, announced at registration: the coordinator leases
    /// only jobs of these kinds. Empty means any.
    fn kinds(&self) -> Vec<String> {
        Vec::new()
    }
    /// Runs one job.
    fn execute(&self, job: &JobInput) -> std::result::Result<JobOutput, JobError>;
}

/// The worker's production executor: the study kinds of [`i2s_study::kinds`], each
/// job run by its kind; trials and reference kinematics are cached per input.
#[derive(Default)]
pub struct PipelineExecutor {
    cache: i2s_study::context::ContextCache,
}

impl Executor for PipelineExecutor {
    fn kinds(&self) -> Vec<String> {
        i2s_study::kinds::built()
            .into_iter()
            .map(String::from)
            .collect()
    }

    fn execute(&self, job: &JobInput) -> std::result::Result<JobOutput, JobError> {
        i2s_study::kinds::run_job(&self.cache, job).map_err(|e| {
            // Bad input and out-of-range settings fail the same way every time (the
            // result depends only on spec, index and inputs). I/O and what this build
            // cannot do (another worker's build might) can go differently on another
            // attempt.
            JobError {
                message: e.to_string(),
                retry: e.retryable(),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;
    use std::path::PathBuf;

    fn job(kind: &str, pipeline: serde_json::Value, trial: PathBuf) -> JobInput {
        JobInput {
            study_id: 1,
            study_name: "t".into(),
            index: 0,
            attempt: 1,
            seed: 1,
            kind: kind.into(),
            params: json!({}),
            spec: i2s_study::schema::StoredSpec::with_pipeline(kind, pipeline),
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
        // The kinds this build runs are what it announces.
        assert_eq!(
            PipelineExecutor::default().kinds(),
            ["validation", "foot_posture", "systematic", "monte_carlo"]
                .map(String::from)
                .to_vec()
        );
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
        let e = run("sideways", json!({}), &garbage);
        assert!(e.retry && e.message.contains("sideways"), "{e}");
        let e = run(
            "validation",
            json!({ "friction_model": "sphere" }),
            &garbage,
        );
        assert!(e.retry && e.message.contains("sphere"), "{e}");
    }
}
