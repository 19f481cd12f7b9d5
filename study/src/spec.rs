//! Study specs (TOML), their validation, normalization, identity hash and enumeration
//! into jobs.
//!
//! A spec names the study, its seed, its kind, its trial file(s), the sample space
//! (grid axes, or Monte Carlo N with per-parameter distributions) and the pipeline
//! settings. Unknown fields are refused; every error names the file, the field and the
//! value. The study's identity is the SHA-256 of the normalized spec, in which input
//! paths are replaced by the content hashes of the files: a moved file is the same
//! study, a changed file is a different one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use sha2::{Digest, Sha256};

use crate::kinds::{self, Kind};
use crate::settings::PipelineSettings;
use crate::{Error, Result};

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
}

/// A study spec as written in the TOML file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySpec {
    /// Study name, unique in a database.
    pub name: String,
    /// Seed from which every job's random draws derive.
    pub seed: u64,
    /// Study kind: a name of [`crate::kinds::REGISTRY`].
    pub kind: String,
    /// Trial file(s), relative to the spec file.
    pub trials: Vec<PathBuf>,
    /// Optional model files served to workers (default: the model built into the worker).
    #[serde(default)]
    pub model_files: Vec<PathBuf>,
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
    pub pipeline: PipelineSettings,
}

fn default_priority() -> u32 {
    1
}
fn default_max_attempts() -> u32 {
    3
}

/// An input file of a study, read and hashed.
#[derive(Debug, Clone)]
pub struct InputBlob {
    /// `trial` or `model`.
    pub role: String,
    /// The path as written in the spec.
    pub name: String,
    pub sha256: String,
    pub content: Vec<u8>,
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

/// A validated spec, its inputs, normalized form and hash: ready to be stored.
#[derive(Debug, Clone)]
pub struct PreparedStudy {
    pub spec: StudySpec,
    pub spec_toml: String,
    pub normalized: Value,
    pub hash: String,
    pub inputs: Vec<InputBlob>,
    pub job_count: u64,
}

/// SHA-256 of bytes, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// Parses and validates a spec's text. `file` is used in messages only.
pub fn parse_spec(text: &str, file: &str) -> Result<StudySpec> {
    let spec: StudySpec = toml::from_str(text).map_err(|e| {
        let mut msg = e.message().to_string();
        if let Some(span) = e.span() {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            let snippet = text[span.clone()].trim();
            msg = if snippet.is_empty() {
                format!("line {line}: {msg}")
            } else {
                format!("line {line}: {msg} (at `{snippet}`)")
            };
        }
        Error::Spec(format!("{file}: {msg}"))
    })?;
    validate(&spec, file)?;
    Ok(spec)
}

pub(crate) fn spec_err(file: &str, field: &str, value: impl std::fmt::Display, why: &str) -> Error {
    Error::Spec(format!("{file}: field `{field}` = {value}: {why}"))
}

/// Checks a parsed spec; every error names file, field and value.
pub fn validate(spec: &StudySpec, file: &str) -> Result<()> {
    if spec.name.trim().is_empty()
        || !spec
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    {
        return Err(spec_err(
            file,
            "name",
            format!("{:?}", spec.name),
            "must be non-empty and use only letters, digits, '-', '_' and '.'",
        ));
    }
    if spec.trials.is_empty() {
        return Err(spec_err(
            file,
            "trials",
            "[]",
            "needs at least one trial file",
        ));
    }
    if spec.priority == 0 {
        return Err(spec_err(file, "priority", 0, "must be at least 1"));
    }
    if spec.max_attempts == 0 {
        return Err(spec_err(file, "max_attempts", 0, "must be at least 1"));
    }
    if let Some(m) = spec.subject.mass_kg {
        if !(m.is_finite() && m > 0.0) {
            return Err(spec_err(file, "subject.mass_kg", m, "must be a number > 0"));
        }
    }
    if let Some(h) = spec.subject.height_m {
        if !(h.is_finite() && h > 0.3 && h < 3.0) {
            return Err(spec_err(
                file,
                "subject.height_m",
                h,
                "must be in metres, 0.3 … 3",
            ));
        }
    }
    spec.pipeline
        .validate()
        .map_err(|e| Error::Spec(format!("{file}: {e}")))?;
    let kind = spec.kind()?;
    if kind.has_baseline() && spec.trials.len() != 1 {
        return Err(spec_err(
            file,
            "trials",
            spec.trials.len(),
            &format!(
                "a `{}` study compares with its baseline on one trial: give exactly one",
                spec.kind
            ),
        ));
    }
    kind.validate(spec, file)
}

impl StudySpec {
    /// The spec's kind from the registry; an error names the field and the known kinds.
    pub fn kind(&self) -> Result<&'static dyn Kind> {
        kinds::lookup(&self.kind).ok_or_else(|| {
            Error::Spec(format!(
                "field `kind` = {:?}: unknown study kind (known: {})",
                self.kind,
                kinds::names().join(", ")
            ))
        })
    }
}

/// Checks the Monte Carlo sample space of a spec (`[monte_carlo]`, no `[grid]`).
pub(crate) fn validate_monte_carlo(spec: &StudySpec, file: &str) -> Result<()> {
    if spec.grid.is_some() {
        return Err(spec_err(
            file,
            "grid",
            "[grid]",
            &format!("a `{}` study takes [monte_carlo], not [grid]", spec.kind),
        ));
    }
    let Some(mc) = &spec.monte_carlo else {
        return Err(spec_err(
            file,
            "monte_carlo",
            "(missing)",
            &format!("a `{}` study needs [monte_carlo] with n", spec.kind),
        ));
    };
    if mc.n == 0 {
        return Err(spec_err(file, "monte_carlo.n", 0, "must be at least 1"));
    }
    for (name, d) in &mc.params {
        let field = format!("monte_carlo.params.{name}");
        match d {
            Distribution::Uniform { min, max } => {
                if !(min.is_finite() && max.is_finite() && min <= max) {
                    return Err(spec_err(
                        file,
                        &field,
                        format!("uniform [{min}, {max}]"),
                        "needs finite min ≤ max",
                    ));
                }
            }
            Distribution::Normal { mean, sd } => {
                if !(mean.is_finite() && sd.is_finite() && *sd >= 0.0) {
                    return Err(spec_err(
                        file,
                        &field,
                        format!("normal mean {mean} sd {sd}"),
                        "needs finite mean and sd ≥ 0",
                    ));
                }
            }
            Distribution::Choice { values } => {
                if values.is_empty() {
                    return Err(spec_err(
                        file,
                        &format!("{field}.values"),
                        "[]",
                        "needs at least one value",
                    ));
                }
                for v in values {
                    scalar_json(v)
                        .map_err(|why| spec_err(file, &format!("{field}.values"), v, &why))?;
                }
            }
        }
    }
    Ok(())
}

/// Checks the grid sample space of a kind that needs one (`[grid]`, no
/// `[monte_carlo]`); returns the grid.
pub(crate) fn require_grid<'a>(spec: &'a StudySpec, file: &str) -> Result<&'a Grid> {
    if spec.monte_carlo.is_some() {
        return Err(spec_err(
            file,
            "monte_carlo",
            "[monte_carlo]",
            &format!("a `{}` study takes [grid]", spec.kind),
        ));
    }
    let Some(g) = &spec.grid else {
        return Err(spec_err(
            file,
            "grid",
            "(missing)",
            &format!("a `{}` study needs [[grid.axis]] entries", spec.kind),
        ));
    };
    validate_grid(g, file)?;
    Ok(g)
}

/// The axes of a study kind whose jobs take no parameters of their own beyond `own`
/// (validation: none; foot posture: its two offsets, both required) must each name a
/// `[pipeline]` setting, and every value must make valid settings — an axis the
/// pipeline would not read must not silently run the same job N times.
pub(crate) fn validate_setting_axes(
    spec: &StudySpec,
    g: &Grid,
    file: &str,
    own: &[&str],
) -> Result<()> {
    let known = serde_json::to_value(PipelineSettings::default()).expect("settings serialize");
    let base =
        json!({ "pipeline": serde_json::to_value(&spec.pipeline).expect("settings serialize") });
    for name in own {
        if !g.axis.iter().any(|a| a.name == *name) {
            return Err(spec_err(
                file,
                "grid.axis",
                format!("(no `{name}`)"),
                &format!(
                    "a `{}` study needs a [[grid.axis]] named `{name}`",
                    spec.kind
                ),
            ));
        }
    }
    for (i, a) in g.axis.iter().enumerate() {
        if own.contains(&a.name.as_str()) {
            // The kind's own parameters are angles: numbers.
            if let Some(v) = axis_values(a, file, i)?.iter().find(|v| !v.is_number()) {
                return Err(spec_err(
                    file,
                    &format!("grid.axis[{i}] ({}).values", a.name),
                    v,
                    "must be numbers",
                ));
            }
            continue;
        }
        let field = format!("grid.axis[{i}].name");
        if known.get(&a.name).is_none() {
            let mut names: Vec<&str> = own.to_vec();
            if let Some(o) = known.as_object() {
                names.extend(o.keys().map(String::as_str));
            }
            return Err(spec_err(
                file,
                &field,
                &a.name,
                &format!(
                    "not a parameter of a `{}` study: an axis must be one of {}",
                    spec.kind,
                    names.join(", ")
                ),
            ));
        }
        // A hand-written list is checked value by value; a min/max/step range by its ends
        // and first step (the settings' checks are ranges and integrality), so that a
        // long range costs no more than a short one.
        let values = axis_values(a, file, i)?;
        let probe: Vec<&Value> = if a.values.is_some() || values.len() <= 3 {
            values.iter().collect()
        } else {
            vec![&values[0], &values[1], &values[values.len() - 1]]
        };
        for v in probe {
            let params = json!({ a.name.clone(): v.clone() });
            crate::settings::job_settings(&base, &params).map_err(|e| {
                spec_err(
                    file,
                    &format!("grid.axis[{i}] ({}).values", a.name),
                    v,
                    &e.to_string(),
                )
            })?;
        }
    }
    Ok(())
}

pub(crate) fn scalar_json(v: &toml::Value) -> std::result::Result<Value, String> {
    match v {
        toml::Value::Integer(i) => Ok(json!(*i as f64)),
        toml::Value::Float(f) if f.is_finite() => Ok(json!(*f)),
        toml::Value::Float(f) => Err(format!("{f} is not a finite number")),
        toml::Value::String(s) => Ok(json!(s)),
        toml::Value::Boolean(b) => Ok(json!(b)),
        other => Err(format!(
            "{} is not a number, string or boolean",
            other.type_str()
        )),
    }
}

/// Number of grid values an axis has (validated).
pub(crate) fn axis_values(a: &Axis, file: &str, i: usize) -> Result<Vec<Value>> {
    let field = |f: &str| format!("grid.axis[{i}] ({}).{f}", a.name);
    if let Some(values) = &a.values {
        if a.min.is_some() || a.max.is_some() || a.step.is_some() {
            return Err(spec_err(
                file,
                &field("values"),
                "values with min/max/step",
                "give either `values` or `min`, `max` and `step`",
            ));
        }
        if values.is_empty() {
            return Err(spec_err(file, &field("values"), "[]", "empty grid axis"));
        }
        return values
            .iter()
            .map(|v| scalar_json(v).map_err(|why| spec_err(file, &field("values"), v, &why)))
            .collect();
    }
    let (Some(min), Some(max), Some(step)) = (a.min, a.max, a.step) else {
        return Err(spec_err(
            file,
            &field("min/max/step"),
            "(missing)",
            "an axis needs `min`, `max` and `step`, or `values`",
        ));
    };
    for (n, v) in [("min", min), ("max", max), ("step", step)] {
        if !v.is_finite() {
            return Err(spec_err(file, &field(n), v, "must be a finite number"));
        }
    }
    if step <= 0.0 {
        return Err(spec_err(file, &field("step"), step, "must be > 0"));
    }
    if max < min {
        return Err(spec_err(
            file,
            &field("max"),
            max,
            &format!("empty grid: max < min = {min}"),
        ));
    }
    let n = ((max - min) / step + 1e-9).floor() as u64 + 1;
    if n > 10_000_000 {
        return Err(spec_err(
            file,
            &field("step"),
            step,
            "gives more than 10 million values",
        ));
    }
    Ok((0..n)
        .map(|k| {
            // Round to 1e-9 so 2.5-steps print as 2.5, not 2.4999999.
            let v = min + k as f64 * step;
            json!((v * 1e9).round() / 1e9)
        })
        .collect())
}

pub(crate) fn validate_grid(g: &Grid, file: &str) -> Result<()> {
    if g.axis.is_empty() {
        return Err(spec_err(
            file,
            "grid.axis",
            "[]",
            "empty grid: add at least one [[grid.axis]]",
        ));
    }
    let mut seen = std::collections::BTreeSet::new();
    let mut total: u64 = 1;
    for (i, a) in g.axis.iter().enumerate() {
        if a.name.trim().is_empty() {
            return Err(spec_err(
                file,
                &format!("grid.axis[{i}].name"),
                "\"\"",
                "must be non-empty",
            ));
        }
        if !seen.insert(a.name.clone()) {
            return Err(spec_err(
                file,
                &format!("grid.axis[{i}].name"),
                &a.name,
                "appears twice",
            ));
        }
        total = total.saturating_mul(axis_values(a, file, i)?.len() as u64);
    }
    if total > 10_000_000 {
        return Err(spec_err(
            file,
            "grid",
            total,
            "more than 10 million samples",
        ));
    }
    Ok(())
}

/// SplitMix64 finaliser: a well-mixed 64-bit hash of a 64-bit value.
pub fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// The seed of job `index` of a study with seed `study_seed`.
pub fn job_seed(study_seed: u64, index: u64) -> u64 {
    splitmix64(study_seed ^ splitmix64(index.wrapping_add(1)))
}

/// Enumerates a validated spec into jobs (the kind's enumeration). Deterministic:
/// depends only on the spec.
pub fn enumerate(spec: &StudySpec) -> Vec<JobDef> {
    spec.kind().map(|k| k.enumerate(spec)).unwrap_or_default()
}

/// Number of jobs a validated spec enumerates to, without building them.
pub fn job_count(spec: &StudySpec) -> u64 {
    spec.kind().map(|k| k.job_count(spec)).unwrap_or(0)
}

/// A job of index `index` with its seed from the study's.
pub(crate) fn job_def(
    spec: &StudySpec,
    index: u64,
    params: Value,
    depends_on: Option<u64>,
) -> JobDef {
    JobDef {
        index,
        baseline: is_baseline_params(&params),
        params,
        seed: job_seed(spec.seed, index),
        depends_on,
    }
}

fn is_baseline_params(p: &Value) -> bool {
    kinds::is_baseline(p)
}

/// The points of the spec's grid (first axis slowest); one empty point without a grid.
pub(crate) fn grid_points(spec: &StudySpec) -> Vec<BTreeMap<String, Value>> {
    match &spec.grid {
        Some(g) => {
            let axes: Vec<(String, Vec<Value>)> = g
                .axis
                .iter()
                .enumerate()
                .map(|(i, a)| (a.name.clone(), axis_values(a, "", i).unwrap_or_default()))
                .collect();
            cartesian(&axes)
        }
        None => vec![BTreeMap::new()],
    }
}

/// Number of points of the spec's grid (1 without a grid).
pub(crate) fn grid_size(spec: &StudySpec) -> u64 {
    spec.grid
        .as_ref()
        .map(|g| {
            g.axis
                .iter()
                .enumerate()
                .map(|(i, a)| axis_values(a, "", i).map(|v| v.len() as u64).unwrap_or(0))
                .product::<u64>()
        })
        .unwrap_or(1)
}

/// A baseline job (index 0), then one job per grid point depending on it.
pub(crate) fn baseline_then_grid(spec: &StudySpec) -> Vec<JobDef> {
    let mut jobs = vec![job_def(spec, 0, json!({ "baseline": true }), None)];
    for p in grid_points(spec) {
        let index = jobs.len() as u64;
        jobs.push(job_def(
            spec,
            index,
            Value::Object(p.into_iter().collect()),
            Some(0),
        ));
    }
    jobs
}

fn cartesian(axes: &[(String, Vec<Value>)]) -> Vec<BTreeMap<String, Value>> {
    let mut out = vec![BTreeMap::new()];
    for (name, values) in axes {
        let mut next = Vec::with_capacity(out.len() * values.len());
        for base in &out {
            for v in values {
                let mut m = base.clone();
                m.insert(name.clone(), v.clone());
                next.push(m);
            }
        }
        out = next;
    }
    out
}

/// Reads a study file and every input it names (relative to the file's folder).
/// Errors name the file, field and path; nothing is written anywhere.
pub fn read_study_file(path: &Path) -> Result<(String, BTreeMap<String, Vec<u8>>)> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let spec = parse_spec(&text, &file)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut inputs = BTreeMap::new();
    let named = spec
        .trials
        .iter()
        .enumerate()
        .map(|(i, p)| (format!("trials[{i}]"), p))
        .chain(
            spec.model_files
                .iter()
                .enumerate()
                .map(|(i, p)| (format!("model_files[{i}]"), p)),
        );
    for (field, p) in named {
        let resolved = if p.is_absolute() {
            p.clone()
        } else {
            dir.join(p)
        };
        let bytes = std::fs::read(&resolved).map_err(|e| {
            spec_err(
                &file,
                &field,
                format!("{:?}", p.display().to_string()),
                &format!("cannot read {}: {e}", resolved.display()),
            )
        })?;
        inputs.insert(p.display().to_string(), bytes);
    }
    Ok((text, inputs))
}

/// Validates a spec's text against the given input contents (keyed by the paths as
/// written), normalizes it and computes its identity hash.
pub fn prepare(
    spec_toml: &str,
    file: &str,
    contents: &BTreeMap<String, Vec<u8>>,
) -> Result<PreparedStudy> {
    let spec = parse_spec(spec_toml, file)?;
    let mut inputs = Vec::new();
    let mut add = |role: &str, field: String, p: &Path| -> Result<Value> {
        let key = p.display().to_string();
        let content = contents.get(&key).ok_or_else(|| {
            spec_err(
                file,
                &field,
                format!("{key:?}"),
                "the file's content was not supplied with the study",
            )
        })?;
        let sha = sha256_hex(content);
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| key.clone());
        inputs.push(InputBlob {
            role: role.into(),
            name: name.clone(),
            sha256: sha.clone(),
            content: content.clone(),
        });
        Ok(json!({ "name": name, "sha256": sha }))
    };
    let trials: Vec<Value> = spec
        .trials
        .iter()
        .enumerate()
        .map(|(i, p)| add("trial", format!("trials[{i}]"), p))
        .collect::<Result<_>>()?;
    let models: Vec<Value> = spec
        .model_files
        .iter()
        .enumerate()
        .map(|(i, p)| add("model", format!("model_files[{i}]"), p))
        .collect::<Result<_>>()?;
    let mut normalized =
        serde_json::to_value(&spec).map_err(|e| Error::Spec(format!("{file}: {e}")))?;
    normalized["trials"] = Value::Array(trials);
    normalized["model_files"] = Value::Array(models);
    let canonical = canonical_json(&normalized);
    let hash = sha256_hex(canonical.as_bytes());
    let job_count = job_count(&spec);
    Ok(PreparedStudy {
        spec,
        spec_toml: spec_toml.to_string(),
        normalized,
        hash,
        inputs,
        job_count,
    })
}

/// JSON with object keys sorted (serde_json's default map is ordered by key).
pub fn canonical_json(v: &Value) -> String {
    // serde_json::Map is a BTreeMap without the preserve_order feature.
    serde_json::to_string(v).expect("JSON values serialize")
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
name = "t"
seed = 7
kind = "systematic"
trials = ["walk.c3d"]
[[grid.axis]]
name = "segment"
values = ["pelvis", "thigh"]
[[grid.axis]]
name = "theta"
min = -12
max = 12
step = 2
"#;

    fn contents() -> BTreeMap<String, Vec<u8>> {
        BTreeMap::from([("walk.c3d".to_string(), b"abc".to_vec())])
    }

    #[test]
    fn grid_enumeration_has_baseline_first_and_all_points() {
        let spec = parse_spec(BASE, "s.toml").unwrap();
        let jobs = enumerate(&spec);
        assert_eq!(jobs.len(), 1 + 2 * 13);
        assert_eq!(job_count(&spec), jobs.len() as u64);
        assert!(jobs[0].baseline && jobs[0].depends_on.is_none());
        assert!(jobs[1..].iter().all(|j| j.depends_on == Some(0)));
        assert_eq!(jobs[1].params, json!({"segment": "pelvis", "theta": -12.0}));
        assert_eq!(jobs[26].params, json!({"segment": "thigh", "theta": 12.0}));
        // No duplicated samples.
        let set: std::collections::BTreeSet<String> =
            jobs.iter().map(|j| j.params.to_string()).collect();
        assert_eq!(set.len(), jobs.len());
    }

    #[test]
    fn fractional_steps_reach_the_end() {
        let t = r#"name = "f"
seed = 1
kind = "foot_posture"
trials = ["walk.c3d"]
[[grid.axis]]
name = "apf_deg"
min = -15
max = 15
step = 2.5
[[grid.axis]]
name = "sev_deg"
min = -15
max = 15
step = 2.5
"#;
        let spec = parse_spec(t, "f.toml").unwrap();
        assert_eq!(enumerate(&spec).len(), 1 + 169);
    }

    #[test]
    fn monte_carlo_is_deterministic_per_index() {
        let t = r#"name = "mc"
seed = 11
kind = "monte_carlo"
trials = ["walk.c3d"]
[monte_carlo]
n = 50
[monte_carlo.params.theta_seg_deg]
distribution = "uniform"
min = -12
max = 12
[monte_carlo.params.config]
distribution = "choice"
values = ["anterior", "lateral"]
"#;
        let spec = parse_spec(t, "mc.toml").unwrap();
        let a = enumerate(&spec);
        let b = enumerate(&spec);
        assert_eq!(a, b);
        assert_eq!(a.len(), 51);
        for j in &a[1..] {
            let th = j.params["theta_seg_deg"].as_f64().unwrap();
            assert!((-12.0..=12.0).contains(&th));
        }
        // Different indices draw differently.
        assert_ne!(a[1].params, a[2].params);
    }

    #[test]
    fn hash_ignores_paths_but_not_content() {
        let a = prepare(BASE, "s.toml", &contents()).unwrap();
        let moved = BASE.replace("walk.c3d", "../elsewhere/walk.c3d");
        let b = prepare(
            &moved,
            "s.toml",
            &BTreeMap::from([("../elsewhere/walk.c3d".to_string(), b"abc".to_vec())]),
        )
        .unwrap();
        assert_eq!(a.hash, b.hash);
        let c = prepare(
            BASE,
            "s.toml",
            &BTreeMap::from([("walk.c3d".to_string(), b"abd".to_vec())]),
        )
        .unwrap();
        assert_ne!(a.hash, c.hash);
        let d = prepare(&BASE.replace("seed = 7", "seed = 8"), "s.toml", &contents()).unwrap();
        assert_ne!(a.hash, d.hash);
    }

    fn err(t: &str) -> String {
        parse_spec(t, "bad.toml").unwrap_err().to_string()
    }

    #[test]
    fn bad_specs_name_file_field_and_value() {
        let e = err(&format!("{BASE}\nfrobnicate = 3\n"));
        assert!(e.contains("bad.toml") && e.contains("frobnicate"), "{e}");
        let e = err(&BASE.replace("step = 2", "step = 0"));
        assert!(
            e.contains("bad.toml") && e.contains("step") && e.contains("= 0"),
            "{e}"
        );
        let e = err(&BASE.replace("max = 12", "max = -20"));
        assert!(e.contains("empty grid") && e.contains("-20"), "{e}");
        let e = err(&BASE.replace("values = [\"pelvis\", \"thigh\"]", "values = []"));
        assert!(e.contains("values") && e.contains("empty"), "{e}");
        let e = err("name = \"x\"\nseed = 1\nkind = \"monte_carlo\"\ntrials = [\"a\"]\n[monte_carlo]\nn = 0\n");
        assert!(e.contains("monte_carlo.n") && e.contains("= 0"), "{e}");
        let e = err("name = \"x\"\nseed = = 1\n");
        assert!(e.contains("bad.toml") && e.contains("line 2"), "{e}");
        let e = err(&BASE.replace("kind = \"systematic\"", "kind = \"sideways\""));
        assert!(e.contains("sideways"), "{e}");
        let e = err(&format!("{BASE}\n[pipeline]\nrecruitment_exponent = 5\n"));
        assert!(
            e.contains("pipeline.recruitment_exponent") && e.contains('5'),
            "{e}"
        );
    }

    /// Every study the repository ships parses and validates (its trial files are only
    /// needed at submission).
    #[test]
    fn shipped_studies_are_valid() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                let text = std::fs::read_to_string(&p).unwrap();
                parse_spec(&text, &p.display().to_string())
                    .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                n += 1;
            }
        }
        assert!(n >= 4, "{n} studies in {}", dir.display());
    }

    #[test]
    fn validation_and_foot_posture_axes_must_be_read() {
        let validation = |axis: &str, values: &str| {
            format!(
                "name = \"v\"\nseed = 1\nkind = \"validation\"\ntrials = [\"a.c3d\"]\n\
                 [[grid.axis]]\nname = \"{axis}\"\nvalues = {values}\n"
            )
        };
        assert!(parse_spec(
            &validation("friction_model", r#"["cone", "actuators"]"#),
            "v.toml"
        )
        .is_ok());
        // A misspelt setting would run the same job twice under two labels.
        let e = err(&validation("friction_modle", r#"["cone", "actuators"]"#));
        assert!(
            e.contains("grid.axis[0].name")
                && e.contains("friction_modle")
                && e.contains("friction_model"),
            "{e}"
        );
        // A value the setting does not take names the axis and the value.
        let e = err(&validation("friction_model", r#"["cone", "sphere"]"#));
        assert!(
            e.contains("grid.axis[0] (friction_model).values") && e.contains("sphere"),
            "{e}"
        );
        let e = err(&validation("recruitment_exponent", "[3, 7]"));
        assert!(e.contains("recruitment_exponent") && e.contains('7'), "{e}");
        let posture = |axes: &str| {
            format!("name = \"f\"\nseed = 1\nkind = \"foot_posture\"\ntrials = [\"a.c3d\"]\n{axes}")
        };
        let apf = "[[grid.axis]]\nname = \"apf_deg\"\nvalues = [0, 5]\n";
        let sev = "[[grid.axis]]\nname = \"sev_deg\"\nvalues = [0, 5]\n";
        assert!(parse_spec(&posture(&format!("{apf}{sev}")), "f.toml").is_ok());
        let e = err(&posture(apf));
        assert!(e.contains("sev_deg") && e.contains("foot_posture"), "{e}");
        let e = err(&posture(&format!(
            "{apf}{sev}[[grid.axis]]\nname = \"tilt\"\nvalues = [1]\n"
        )));
        assert!(e.contains("grid.axis[2].name") && e.contains("tilt"), "{e}");
        let sev_words = "[[grid.axis]]\nname = \"sev_deg\"\nvalues = [\"x\"]\n";
        let e = err(&posture(&format!("{apf}{sev_words}")));
        assert!(
            e.contains("grid.axis[1] (sev_deg).values") && e.contains("numbers"),
            "{e}"
        );
        // A marker set this build does not ship, in [pipeline] or on an axis.
        let e = err(&format!(
            "{}[pipeline]\nmarker_set = \"nonexistent\"\n",
            validation("friction_model", r#"["cone"]"#)
        ));
        assert!(e.contains("marker_set") && e.contains("nonexistent"), "{e}");
        let e = err(&validation(
            "marker_set",
            r#"["plug_in_gait_lower_body", "nonexistent"]"#,
        ));
        assert!(
            e.contains("grid.axis[0] (marker_set).values") && e.contains("nonexistent"),
            "{e}"
        );
        // A long range is checked by its ends and first step: a non-integer step of an
        // integer setting is refused.
        let range = |step: &str| {
            format!(
                "name = \"v\"\nseed = 1\nkind = \"validation\"\ntrials = [\"a.c3d\"]\n\
                 [[grid.axis]]\nname = \"max_gap_frames\"\nmin = 0\nmax = 100000\nstep = {step}\n"
            )
        };
        let e = err(&range("0.5"));
        assert!(e.contains("max_gap_frames") && e.contains("0.5"), "{e}");
        assert!(parse_spec(&range("1"), "v.toml").is_ok());
    }
}
