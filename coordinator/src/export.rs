//! Exports: one row per job (parameters, status, attempts, worker, timings, metrics)
//! as CSV or JSON, and every job's artifact as a file.

use std::collections::BTreeSet;
use std::path::Path;

use serde_json::{json, Value};

use crate::queue::ExportRow;
use crate::{Error, Result};

/// JSON: an array of objects with `index`, `params`, `status`, `attempts`, `metrics`
/// (name → number, null for a non-finite value) and the rest of the row.
pub fn to_json(rows: &[ExportRow]) -> String {
    let arr: Vec<Value> = rows
        .iter()
        .map(|r| {
            json!({
                "index": r.index,
                "params": r.params,
                "baseline": r.baseline,
                "status": r.status,
                "attempts": r.attempts,
                "failures": r.failures,
                "worker": r.worker,
                "leased_at": r.leased_at,
                "finished_at": r.finished_at,
                "run_seconds": r.run_seconds,
                "error": r.error,
                "metrics": r.metrics,
            })
        })
        .collect();
    serde_json::to_string_pretty(&Value::Array(arr)).expect("JSON values serialize")
}

fn num(v: Option<f64>) -> String {
    v.map(|x| format!("{x}")).unwrap_or_default()
}

/// CSV with a header row: index, baseline, status, attempts, failures, worker, timings,
/// error, then one `param.NAME` column per parameter and one `metric.NAME` per metric.
pub fn to_csv(rows: &[ExportRow]) -> String {
    let params: BTreeSet<String> = rows
        .iter()
        .filter_map(|r| r.params.as_object())
        .flat_map(|o| o.keys().cloned())
        .collect();
    let metrics: BTreeSet<String> = rows
        .iter()
        .flat_map(|r| r.metrics.keys().cloned())
        .collect();
    let mut w = csv::Writer::from_writer(Vec::new());
    let head = [
        "index",
        "baseline",
        "status",
        "attempts",
        "failures",
        "worker",
        "leased_at",
        "finished_at",
        "run_seconds",
        "error",
    ]
    .map(String::from)
    .into_iter()
    .chain(params.iter().map(|p| format!("param.{p}")))
    .chain(metrics.iter().map(|m| format!("metric.{m}")));
    w.write_record(head).expect("in-memory CSV");
    for r in rows {
        let fixed = [
            r.index.to_string(),
            r.baseline.to_string(),
            r.status.to_string(),
            r.attempts.to_string(),
            r.failures.to_string(),
            r.worker.clone().unwrap_or_default(),
            num(r.leased_at),
            num(r.finished_at),
            num(r.run_seconds),
            r.error.clone().unwrap_or_default(),
        ];
        let params = params.iter().map(|p| match r.params.get(p) {
            None | Some(Value::Null) => String::new(),
            Some(Value::String(s)) => s.clone(),
            Some(other) => other.to_string(),
        });
        let metrics = metrics
            .iter()
            .map(|m| num(r.metrics.get(m).copied().flatten()));
        w.write_record(fixed.into_iter().chain(params).chain(metrics))
            .expect("in-memory CSV");
    }
    String::from_utf8(w.into_inner().expect("in-memory CSV")).expect("UTF-8 fields")
}

/// Writes each job's artifact as `DIR/job_NNNNNN.csv`; returns how many were written.
pub fn write_artifacts(rows: &[ExportRow], dir: &Path) -> Result<usize> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Io {
        path: dir.display().to_string(),
        source: e,
    })?;
    let mut n = 0;
    for r in rows {
        if let Some(a) = &r.artifact {
            let p = dir.join(format!("job_{:06}.csv", r.index));
            std::fs::write(&p, a).map_err(|e| Error::Io {
                path: p.display().to_string(),
                source: e,
            })?;
            n += 1;
        }
    }
    Ok(n)
}
