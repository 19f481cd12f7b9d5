//! Request limits: every one a named setting (`coordinator serve --help`) with a default
//! far above what a real study needs, and an error naming the limit, the value and the
//! setting that raises it. Text from callers that reaches the logs is escaped here.

use std::collections::BTreeMap;

use crate::{Error, Result};

/// The limits a coordinator enforces on what callers send.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Largest gRPC message, either way, in bytes (`--max-message-bytes`).
    pub max_message_bytes: usize,
    /// Trials one study may name (`--max-trials-per-study`).
    pub max_trials_per_study: usize,
    /// Largest single study input (trial, model, marker set), bytes (`--max-input-bytes`).
    pub max_input_bytes: u64,
    /// Metrics one job result may carry (`--max-metrics-per-job`).
    pub max_metrics_per_job: usize,
    /// Longest metric name, bytes (`--max-metric-name-bytes`).
    pub max_metric_name_bytes: usize,
    /// Largest job artifact, bytes (`--max-artifact-bytes`).
    pub max_artifact_bytes: usize,
    /// Longest worker name, bytes (`--max-worker-name-bytes`); the charset is fixed.
    pub max_worker_name_bytes: usize,
    /// Longest failure message stored; longer ones are cut (not refused).
    pub max_error_bytes: usize,
}

/// 64 MiB: a trial of an hour at 200 Hz with 100 markers is about 30 MB.
pub const MAX_MESSAGE_BYTES: usize = i2s_proto::MAX_MESSAGE_BYTES;

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_message_bytes: MAX_MESSAGE_BYTES,
            max_trials_per_study: 64,
            max_input_bytes: 48 * 1024 * 1024,
            max_metrics_per_job: 4096,
            max_metric_name_bytes: 128,
            max_artifact_bytes: 16 * 1024 * 1024,
            max_worker_name_bytes: 64,
            max_error_bytes: 4096,
        }
    }
}

/// A worker name is 1–N characters of `A–Z a–z 0–9 . _ -` (it becomes part of the
/// worker id, the logs and the export).
pub fn check_worker_name(l: &Limits, name: &str) -> Result<()> {
    if name.is_empty() || name.len() > l.max_worker_name_bytes {
        return Err(Error::Limit(format!(
            "worker name `{}` has {} bytes; a worker name has 1 to {} (--max-worker-name-bytes)",
            escaped(name),
            name.len(),
            l.max_worker_name_bytes
        )));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-')))
    {
        return Err(Error::BadRequest(format!(
            "worker name `{}` contains {c:?}: a worker name has only letters, digits, `.`, `_` and `-`",
            escaped(name)
        )));
    }
    Ok(())
}

/// One job result as a worker sent it (`job` names it in errors).
pub struct ResultView<'a> {
    pub job: String,
    pub metrics: &'a BTreeMap<String, f64>,
    pub artifact: Option<&'a [u8]>,
    pub run_seconds: f64,
}

/// Checks one job result before anything is stored: the number and length of metric
/// names, finite values, and the artifact's size.
pub fn check_result(l: &Limits, r: &ResultView<'_>) -> Result<()> {
    let job = &r.job;
    check_metrics(l, job, r.metrics)?;
    if let Some(a) = r.artifact {
        if a.len() > l.max_artifact_bytes {
            return Err(Error::Limit(format!(
                "{job}: the artifact has {} bytes, more than the limit of {} (--max-artifact-bytes)",
                a.len(),
                l.max_artifact_bytes
            )));
        }
    }
    if !r.run_seconds.is_finite() || r.run_seconds < 0.0 {
        return Err(Error::BadRequest(format!(
            "{job}: run_seconds is {}, not a finite duration",
            r.run_seconds
        )));
    }
    Ok(())
}

/// Metric count, name length and values: a NaN or an infinity is refused with the
/// metric's name (the executors report an undefined metric by leaving it out, so a
/// non-finite value is a bug in the worker, and storing it as `null` would hide it).
pub fn check_metrics(l: &Limits, job: &str, m: &BTreeMap<String, f64>) -> Result<()> {
    if m.len() > l.max_metrics_per_job {
        return Err(Error::Limit(format!(
            "{job}: {} metrics, more than the limit of {} (--max-metrics-per-job)",
            m.len(),
            l.max_metrics_per_job
        )));
    }
    for (name, v) in m {
        if name.is_empty() || name.len() > l.max_metric_name_bytes {
            return Err(Error::Limit(format!(
                "{job}: metric name `{}…` has {} bytes; a metric name has 1 to {} (--max-metric-name-bytes)",
                escaped(truncated(name, 40)),
                name.len(),
                l.max_metric_name_bytes
            )));
        }
        if !v.is_finite() {
            return Err(Error::BadRequest(format!(
                "{job}: metric `{}` is {v}: metrics must be finite (leave an undefined metric out)",
                escaped(name)
            )));
        }
    }
    Ok(())
}

/// The inputs a submission carries: each one's size.
pub fn check_input_sizes<'a>(
    l: &Limits,
    file: &str,
    inputs: impl IntoIterator<Item = (&'a str, usize)>,
) -> Result<()> {
    for (name, size) in inputs {
        if size as u64 > l.max_input_bytes {
            return Err(Error::Limit(format!(
                "{file}: input `{}` has {size} bytes, more than the limit of {} (--max-input-bytes)",
                escaped(name),
                l.max_input_bytes
            )));
        }
    }
    Ok(())
}

/// How many trials a study names.
pub fn check_trial_count(l: &Limits, file: &str, trials: usize) -> Result<()> {
    if trials > l.max_trials_per_study {
        return Err(Error::Limit(format!(
            "{file}: `trials` names {trials} trials, more than the limit of {} per study \
             (--max-trials-per-study)",
            l.max_trials_per_study
        )));
    }
    Ok(())
}

/// `s` cut to at most `max` bytes at a character boundary.
pub fn truncated(s: &str, max: usize) -> &str {
    if s.len() <= max {
        return s;
    }
    let mut end = max;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

/// Caller-supplied text as it may appear in a log line: control characters (newlines
/// that would forge log lines, terminal escapes) are escaped, and it is cut at 200 bytes.
pub fn escaped(s: &str) -> String {
    let cut = truncated(s, 200);
    let mut out = String::with_capacity(cut.len());
    for c in cut.chars() {
        if c.is_control() || c == '\\' {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    if cut.len() < s.len() {
        out.push('…');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A result of job 7 with these metrics and artifact.
    fn check(
        l: &Limits,
        metrics: &BTreeMap<String, f64>,
        artifact: Option<Vec<u8>>,
        run_seconds: f64,
    ) -> Result<()> {
        check_result(
            l,
            &ResultView {
                job: "job 7 of study 1".into(),
                metrics,
                artifact: artifact.as_deref(),
                run_seconds,
            },
        )
    }

    #[test]
    fn non_finite_metrics_are_refused_by_name() {
        let l = Limits::default();
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let m = BTreeMap::from([("r_fz".to_string(), v)]);
            let e = check(&l, &m, None, 0.0).unwrap_err().to_string();
            assert!(e.contains("r_fz") && e.contains("job 7"), "{e}");
        }
    }

    #[test]
    fn metric_count_name_length_and_artifact_are_bounded() {
        let l = Limits {
            max_metrics_per_job: 3,
            max_metric_name_bytes: 8,
            max_artifact_bytes: 10,
            ..Default::default()
        };
        let many: BTreeMap<String, f64> = (0..4).map(|i| (format!("m{i}"), 1.0)).collect();
        let e = check(&l, &many, None, 0.0).unwrap_err().to_string();
        assert!(e.contains("--max-metrics-per-job"), "{e}");
        let long = BTreeMap::from([("a_long_name".to_string(), 1.0)]);
        let e = check(&l, &long, None, 0.0).unwrap_err().to_string();
        assert!(e.contains("--max-metric-name-bytes"), "{e}");
        let none = BTreeMap::new();
        let e = check(&l, &none, Some(vec![0; 11]), 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--max-artifact-bytes"), "{e}");
        let e = check(&l, &none, None, f64::NAN).unwrap_err().to_string();
        assert!(e.contains("run_seconds"), "{e}");
        let ok = BTreeMap::from([("m".to_string(), 0.5)]);
        check(&l, &ok, Some(vec![0; 10]), 1.0).unwrap();
    }

    #[test]
    fn worker_names_have_a_length_and_a_charset() {
        let l = Limits::default();
        check_worker_name(&l, "node-3.lab_a").unwrap();
        assert!(check_worker_name(&l, "").is_err());
        assert!(check_worker_name(&l, &"w".repeat(65)).is_err());
        let e = check_worker_name(&l, "evil\nINFO forged line")
            .unwrap_err()
            .to_string();
        assert!(e.contains("\\n") && !e.contains('\n'), "{e}");
    }

    #[test]
    fn escaping_keeps_control_characters_out_of_the_logs() {
        assert_eq!(escaped("a\nb\x1b[31m"), "a\\nb\\u{1b}[31m");
        let long = "é".repeat(300);
        let e = escaped(&long);
        assert!(e.ends_with('…') && e.len() <= 203, "{}", e.len());
        assert_eq!(truncated("héllo", 2), "h");
    }
}
