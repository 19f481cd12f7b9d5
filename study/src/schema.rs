//! The study spec as written in its TOML file, and an enumerated job. Plain data with
//! serde; the checks are in [`crate::spec::validate`] and the kinds.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::settings::PipelineSettings;

/// Subject data that overrides what the trial file says.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SubjectOverrides {
    /// Body mass, kg (default: the trial's PROCESSING:Bodymass).
    pub mass_kg: Option<f64>,
    /// Height, m (default: the trial's PROCESSING:Height).
    pub height_m: Option<f64>,
}

/// One grid axis: numeric `min`/`max`/`step`, or explicit `values`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// Parameter name, e.g. `theta_seg_deg` or `segment`.
    pub name: String,
    /// Lower end (inclusive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    /// Upper end (inclusive when reached by whole steps).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    /// Step, > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<f64>,
    /// Explicit values (numbers or strings) instead of min/max/step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub values: Option<Vec<toml::Value>>,
}

/// A grid sample space: the cartesian product of its axes (first axis slowest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// The axes.
    #[serde(default)]
    pub axis: Vec<Axis>,
}

/// A distribution of one Monte Carlo parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "distribution", rename_all = "snake_case", deny_unknown_fields)]
pub enum Distribution {
    /// Uniform on [min, max].
    Uniform { min: f64, max: f64 },
    /// Normal with mean and standard deviation.
    Normal { mean: f64, sd: f64 },
    /// One of the values, equally likely.
    Choice { values: Vec<toml::Value> },
}

/// A Monte Carlo sample space.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarlo {
    /// Number of samples, ≥ 1.
    pub n: u64,
    /// Per-parameter distributions, drawn in name order from the job's seed.
    #[serde(default)]
    pub params: BTreeMap<String, Distribution>,
    /// Stop early once the mean of a metric is known well enough: the remaining
    /// samples are cancelled (done ones are kept; `coordinator extend` can add more).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_when: Option<StopWhen>,
}

/// `[monte_carlo] stop_when = { metric = "r_fz", ci_half_width = 0.005 }`: once at
/// least `min_samples` samples are done and the half-width of the 95 % bootstrap CI of
/// the metric's mean over them ([`STOP_WHEN_RESAMPLES`] resamples, seed
/// [`STOP_WHEN_SEED`], as the report's CI) is at most `ci_half_width`, the study's
/// pending samples are cancelled. Jobs without the metric (a diverged track) do not count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StopWhen {
    /// A metric every sample job writes (e.g. `r_fz`, `r_activation_total`).
    pub metric: String,
    /// Target half-width of the 95 % CI of the mean, > 0.
    pub ci_half_width: f64,
    /// Samples needed before the rule is checked (default 20).
    #[serde(default = "default_min_samples")]
    pub min_samples: u64,
}

fn default_min_samples() -> u64 {
    20
}

/// How the message of a sample cancelled by `stop_when` begins (the queue writes it, the
/// report recognises it).
pub const STOP_WHEN_REASON: &str = "stop_when:";

/// Bootstrap resamples of the `stop_when` CI (the report uses the same).
pub const STOP_WHEN_RESAMPLES: usize = 1000;
/// Seed of the `stop_when` bootstrap (the report uses the same).
pub const STOP_WHEN_SEED: u64 = 7;

impl StopWhen {
    /// Whether the rule is met by these values of the metric (the done samples');
    /// returns the CI half-width when it is checked at all.
    pub fn check(&self, values: &[f64]) -> Option<(bool, f64)> {
        if (values.len() as u64) < self.min_samples.max(2) {
            return None;
        }
        let (lo, hi) =
            i2s_biomech::numeric::stats::bootstrap_ci(values, STOP_WHEN_RESAMPLES, STOP_WHEN_SEED);
        let half = 0.5 * (hi - lo);
        Some((half <= self.ci_half_width, half))
    }
}

/// A study spec: as written in its TOML file ([`StudySpec`]: input paths, typed
/// settings) or as the queue stores it and a worker receives it with every job
/// ([`StoredSpec`]). The two differ only in how inputs and the `[pipeline]` table are
/// held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spec<I, P> {
    /// Study name, unique in a database.
    pub name: String,
    /// Seed from which every job's random draws derive.
    pub seed: u64,
    /// Study kind: a name of [`crate::kinds::REGISTRY`].
    pub kind: String,
    /// Trial file(s): paths relative to the spec file, or stored inputs.
    pub trials: Vec<I>,
    /// Optional model files served to workers (default: the model built into the worker).
    #[serde(default = "Vec::new")]
    pub model_files: Vec<I>,
    /// Leasing priority relative to other active studies (≥ 1).
    #[serde(default = "default_priority")]
    pub priority: u32,
    /// Attempts before a job is failed (≥ 1).
    #[serde(default = "default_max_attempts")]
    pub max_attempts: u32,
    /// Subject overrides.
    #[serde(default)]
    pub subject: SubjectOverrides,
    /// Grid sample space (validation, foot_posture, systematic).
    #[serde(default)]
    pub grid: Option<Grid>,
    /// Monte Carlo sample space (monte_carlo).
    #[serde(default)]
    pub monte_carlo: Option<MonteCarlo>,
    /// Pipeline settings.
    #[serde(default)]
    pub pipeline: P,
}

/// A study spec as written in its TOML file.
pub type StudySpec = Spec<PathBuf, PipelineSettings>;

/// An input file as the stored spec names it: its file name and content hash.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StoredInput {
    pub name: String,
    pub sha256: String,
}

/// A study spec as the queue stores it and a worker receives it with every job: the
/// spec with its input paths replaced by names and content hashes
/// ([`crate::spec::prepare`]). The `[pipeline]` table stays a table: a job's settings
/// are it with the job's setting parameters on top ([`crate::settings::job_settings`]),
/// so a value this build does not know is that job's `Unsupported`, not a refusal of
/// the whole lease.
pub type StoredSpec = Spec<StoredInput, serde_json::Map<String, Value>>;

impl Spec<StoredInput, serde_json::Map<String, Value>> {
    /// The stored form of a bare `[pipeline]` table (tests and tools that run one job).
    pub fn with_pipeline(kind: &str, pipeline: Value) -> StoredSpec {
        StoredSpec {
            name: "job".into(),
            seed: 0,
            kind: kind.into(),
            trials: Vec::new(),
            model_files: Vec::new(),
            priority: default_priority(),
            max_attempts: default_max_attempts(),
            subject: SubjectOverrides::default(),
            grid: None,
            monte_carlo: None,
            pipeline: match pipeline {
                Value::Object(m) => m,
                _ => serde_json::Map::new(),
            },
        }
    }
}

fn default_priority() -> u32 {
    1
}
fn default_max_attempts() -> u32 {
    3
}

/// One enumerated job.
#[derive(Debug, Clone, PartialEq)]
pub struct JobDef {
    pub index: u64,
    /// JSON object of parameters.
    pub params: Value,
    pub seed: u64,
    /// Baseline job index this job depends on.
    pub depends_on: Option<u64>,
    /// Whether this is the study's baseline job.
    pub baseline: bool,
}
