//! The study kinds (DESIGN §5), one file each, and their registry.
//!
//! A kind holds everything that differs between studies: the checks of its sample space
//! ([`Kind::validate`]), the enumeration into jobs with or without a baseline
//! ([`Kind::enumerate`]), a job's run ([`Kind::run`]), its report table
//! ([`Kind::report`]), its plots ([`Kind::plots`]) and whether those read the job
//! artifacts. The coordinator and the workers only ever go through [`lookup`] and
//! [`REGISTRY`]; no kind name is matched anywhere else.
//!
//! **Adding a kind** is one new file here (a unit struct implementing [`Kind`]) plus one
//! line in [`REGISTRY`]; the registry test checks that every kind answers every method.

use std::path::{Path, PathBuf};

use crate::context::ContextCache;
use crate::job::{ExportRow, JobInput, JobOutput};
use crate::schema::{JobDef, StudySpec};
use crate::settings::PipelineSettings;
use crate::{Error, Result};

pub mod foot_posture;
pub mod monte_carlo;
pub mod systematic;
pub mod validation;

/// What a study kind does. Implementations are stateless unit structs.
pub trait Kind: Sync {
    /// The name as written in specs (`kind = "…"`) and stored in the queue.
    fn name(&self) -> &'static str;
    /// What a study of this kind computes (one line).
    fn about(&self) -> &'static str;
    /// `None` if this build runs the kind's jobs; else why not (the message a job gets).
    fn missing(&self) -> Option<&'static str> {
        None
    }
    /// A minimal study file of this kind (documentation and the registry test).
    fn example_toml(&self) -> &'static str;
    /// Whether jobs are compared with a baseline job (index 0) that they depend on.
    fn has_baseline(&self) -> bool;
    /// The kind's checks of a parsed spec (its sample space); errors name file, field
    /// and value.
    fn validate(&self, spec: &StudySpec, file: &str) -> Result<()>;
    /// The jobs with indexes in `range` of a validated spec, in index order (the
    /// baseline, index 0, first if any). Deterministic: job k depends only on the spec
    /// and k, so a study can be enumerated in chunks of bounded memory.
    fn jobs(&self, spec: &StudySpec, range: std::ops::Range<u64>) -> Vec<JobDef>;
    /// Number of jobs [`Kind::enumerate`] gives, without building them.
    fn job_count(&self, spec: &StudySpec) -> u64;
    /// Runs one job with its settings (the study's `[pipeline]` and the job's setting
    /// parameters).
    fn run(
        &self,
        cache: &ContextCache,
        job: &JobInput,
        settings: &PipelineSettings,
    ) -> Result<JobOutput>;
    /// The report printed after a run and by `report` (default: the sample statistics).
    fn report(&self, rows: &[ExportRow]) -> String {
        crate::report::sample_stats(rows)
    }
    /// SVG plots into `dir`; returns the files written (default: none).
    fn plots(&self, _rows: &[ExportRow], _dir: &Path) -> Result<Vec<PathBuf>> {
        Ok(Vec::new())
    }
    /// Whether [`Kind::plots`] reads the job artifacts (exports then load them).
    fn plots_need_artifacts(&self) -> bool {
        false
    }
}

/// Every study kind this build knows, built or not.
pub static REGISTRY: &[&dyn Kind] = &[
    &validation::Validation,
    &foot_posture::FootPosture,
    &systematic::Systematic,
    &monte_carlo::MonteCarlo,
];

/// The kind of that name.
pub fn lookup(name: &str) -> Option<&'static dyn Kind> {
    REGISTRY.iter().copied().find(|k| k.name() == name)
}

/// The kind of that name, or an error listing the known kinds.
pub fn require(name: &str) -> Result<&'static dyn Kind> {
    lookup(name).ok_or_else(|| {
        Error::Unsupported(format!(
            "study kind `{name}` is not known to this build (known: {})",
            names().join(", ")
        ))
    })
}

/// Names of every known kind, in registry order.
pub fn names() -> Vec<&'static str> {
    REGISTRY.iter().map(|k| k.name()).collect()
}

/// Names of the kinds whose jobs this build runs: what a worker announces.
pub fn built() -> Vec<&'static str> {
    REGISTRY
        .iter()
        .filter(|k| k.missing().is_none())
        .map(|k| k.name())
        .collect()
}

/// The report of a study of `kind` (its kind's table; the sample statistics for a kind
/// this build does not know).
pub fn report(kind: &str, rows: &[ExportRow]) -> String {
    match lookup(kind) {
        Some(k) => k.report(rows),
        None => crate::report::sample_stats(rows),
    }
}

/// Plots of a study of `kind` into `dir` (none for a kind this build does not know).
/// A job whose plot cannot be drawn (an unreadable artifact) is skipped with a warning:
/// plots are a by-product, never a reason to lose a study's other results.
pub fn plots(kind: &str, rows: &[ExportRow], dir: &Path) -> Result<Vec<PathBuf>> {
    match lookup(kind) {
        Some(k) => k.plots(rows, dir),
        None => Ok(Vec::new()),
    }
}

/// Runs one job of any kind: its settings from the spec and parameters, then the kind.
pub fn run_job(cache: &ContextCache, job: &JobInput) -> Result<JobOutput> {
    let kind = require(&job.kind)?;
    if kind.missing().is_some() {
        return Err(not_built(kind));
    }
    let settings = crate::settings::job_settings(&job.spec.pipeline, &job.params)?;
    let mut out = kind.run(cache, job, &settings)?;
    leave_out_undefined(&mut out.metrics);
    Ok(out)
}

/// Name of the metric counting the metrics a job left out as undefined.
pub const METRICS_UNDEFINED: &str = "metrics_undefined";

/// An undefined metric (a correlation of a constant series, a ratio over no frames) is
/// left out of the result, and their number is the metric [`METRICS_UNDEFINED`]: the
/// coordinator refuses non-finite values rather than storing them as `null`.
pub fn leave_out_undefined(m: &mut std::collections::BTreeMap<String, f64>) {
    let before = m.len();
    m.retain(|_, v| v.is_finite());
    if m.len() < before {
        m.insert(METRICS_UNDEFINED.to_string(), (before - m.len()) as f64);
    }
}

pub use crate::sample::is_baseline;

/// The error of a job of a kind this build does not run: `Unsupported` (another build
/// may), with the kind's reason.
pub(crate) fn not_built(kind: &dyn Kind) -> Error {
    Error::Unsupported(format!(
        "study kind `{}` {}",
        kind.name(),
        kind.missing().unwrap_or("is not built")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undefined_metrics_are_left_out_and_counted() {
        let mut m = std::collections::BTreeMap::from([
            ("r_fz".to_string(), f64::NAN),
            ("eR_fz".to_string(), f64::INFINITY),
            ("r_fx".to_string(), 0.9),
        ]);
        leave_out_undefined(&mut m);
        assert_eq!(m.len(), 2, "{m:?}");
        assert_eq!(m["r_fx"], 0.9);
        assert_eq!(m[METRICS_UNDEFINED], 2.0);
        let mut clean = std::collections::BTreeMap::from([("r_fx".to_string(), 0.9)]);
        leave_out_undefined(&mut clean);
        assert_eq!(clean.len(), 1);
    }

    /// Every kind of the registry answers every method, names are unique, and this build
    /// runs every kind.
    #[test]
    fn registry_lists_every_kind_with_all_its_parts() {
        let mut seen = std::collections::BTreeSet::new();
        let dir = tempfile::tempdir().unwrap();
        for k in REGISTRY {
            assert!(seen.insert(k.name()), "{} twice", k.name());
            assert!(!k.about().is_empty());
            assert!(std::ptr::eq(*k, lookup(k.name()).unwrap()));
            // A minimal spec of the kind: validation and enumeration agree.
            let spec = crate::spec::parse_spec(k.example_toml(), "example.toml")
                .unwrap_or_else(|e| panic!("{}: {e}", k.name()));
            assert_eq!(spec.kind, k.name());
            let jobs = k.jobs(&spec, 0..k.job_count(&spec));
            assert_eq!(jobs.len() as u64, k.job_count(&spec), "{}", k.name());
            assert!(!jobs.is_empty());
            assert_eq!(jobs[0].baseline, k.has_baseline(), "{}", k.name());
            // Report and plots of an empty result set: no panic, no files.
            let _ = k.report(&[]);
            assert!(k.plots(&[], dir.path()).unwrap().is_empty(), "{}", k.name());
            let _ = k.plots_need_artifacts();
        }
        assert_eq!(
            built(),
            vec!["validation", "foot_posture", "systematic", "monte_carlo"]
        );
        assert!(lookup("sideways").is_none());
        let e = require("sideways").err().expect("unknown kind");
        assert!(e.to_string().contains("validation"), "{e}");
    }
}
