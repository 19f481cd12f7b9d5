//! Study reports — the tables printed at the end of `run` and by `report` — are their
//! kind's (`kinds::Kind::report`). This module holds what the kinds draw them with:
//! job labels, grouping by parameters, cells, and the statistics table of the sample
//! kinds: per metric the thesis' statistics x̄ (mean), x̃ (median), x̌ (min), x̂ (max),
//! s (standard deviation) over the done sample jobs, a bootstrap 95 % confidence
//! interval of the mean (2,000 resamples from a fixed seed, so the report is
//! reproducible), and for grid studies Pearson r between |parameter| and each metric
//! (thesis tables 4.3, 4.7, 4.8).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde_json::Value;

use crate::job::{ExportRow, JobState};
pub use crate::metrics::COMPONENTS;

/// `name=value` of a job's parameters; `trial` only if `with_trial` (several trials) or
/// it is the only one.
pub fn label_with(params: &Value, with_trial: bool) -> String {
    params
        .as_object()
        .map(|o| {
            o.iter()
                .filter(|(k, _)| k.as_str() != "trial" || with_trial || o.len() == 1)
                .map(|(k, v)| match v {
                    Value::String(s) => format!("{k}={s}"),
                    Value::Number(n) if k.as_str() == "trial" => {
                        format!("trial={}", n.as_f64().unwrap_or(0.0) as i64 + 1)
                    }
                    other => format!("{k}={other}"),
                })
                .collect::<Vec<_>>()
                .join(" ")
        })
        .unwrap_or_default()
}

/// `rows` grouped by their parameters other than `except` (in first-seen order), each
/// group labelled by those parameters.
pub fn group_by_params_except<'a>(
    rows: &[&'a ExportRow],
    except: &[&str],
) -> Vec<(String, Vec<&'a ExportRow>)> {
    let mut groups: Vec<(String, Vec<&ExportRow>)> = Vec::new();
    for &r in rows {
        let mut p = r.params.clone();
        if let Some(o) = p.as_object_mut() {
            for k in except {
                o.remove(*k);
            }
        }
        let key = label_with(&p, false);
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, g)) => g.push(r),
            None => groups.push((key, vec![r])),
        }
    }
    groups
}

/// Whether the rows come from more than one trial.
pub fn several_trials(rows: &[ExportRow]) -> bool {
    let mut seen = Vec::new();
    for r in rows {
        let t = r.params.get("trial").and_then(Value::as_f64).unwrap_or(0.0);
        if !seen.contains(&t) {
            seen.push(t);
        }
    }
    seen.len() > 1
}

/// The head of a per-component table: `label_w` blank columns, then the component
/// names right-aligned in `col_w` columns (a newline ends it).
pub fn components_head(label_w: usize, col_w: usize) -> String {
    let names: String = COMPONENTS.iter().map(|c| format!("{c:>col_w$}")).collect();
    format!("{:<label_w$}{names}\n", "")
}

/// One row of a per-component table: `label` in `label_w` columns, then the six values
/// right-aligned in `col_w` columns with `prec` decimals (a newline ends it).
pub fn components_line(
    label: &str,
    v: &[f64; 6],
    label_w: usize,
    col_w: usize,
    prec: usize,
) -> String {
    let cells: String = v.iter().map(|x| format!("{x:>col_w$.prec$}")).collect();
    format!("{label:<label_w$}{cells}\n")
}

pub fn cell(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:>7.3}"),
        _ => format!("{:>7}", "–"),
    }
}

use i2s_biomech::numeric::stats::{bootstrap_ci, pearson, summary};

/// `(|param|, metric)` of the rows that have both (finite).
fn abs_param_pairs(rows: &[&ExportRow], param: &str, metric: &str) -> (Vec<f64>, Vec<f64>) {
    rows.iter()
        .filter_map(|r| {
            let th = r.params.get(param)?.as_f64()?.abs();
            let m = r.metrics.get(metric).copied().flatten()?;
            m.is_finite().then_some((th, m))
        })
        .unzip()
}

/// Pearson r between `|param|` and `metric` over the rows that have both (finite).
pub fn r_abs_param(rows: &[&ExportRow], param: &str, metric: &str) -> f64 {
    let (a, b) = abs_param_pairs(rows, param, metric);
    pearson(&a, &b)
}

/// Bootstrap 95 % interval of [`r_abs_param`] (the rows resampled with replacement,
/// [`i2s_biomech::numeric::stats::bootstrap_stat_ci`], 2,000 resamples from `seed`).
pub fn r_abs_param_ci(rows: &[&ExportRow], param: &str, metric: &str, seed: u64) -> (f64, f64) {
    let (a, b) = abs_param_pairs(rows, param, metric);
    i2s_biomech::numeric::stats::bootstrap_stat_ci(a.len(), 2000, seed, |idx| {
        let x: Vec<f64> = idx.iter().map(|&i| a[i]).collect();
        let y: Vec<f64> = idx.iter().map(|&i| b[i]).collect();
        pearson(&x, &y)
    })
}

/// Statistics of every metric over the done sample jobs.
pub fn sample_stats(rows: &[ExportRow]) -> String {
    let samples: Vec<&ExportRow> = rows
        .iter()
        .filter(|r| !r.baseline && r.status == JobState::Done)
        .collect();
    let mut metrics: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    for r in &samples {
        for (k, v) in &r.metrics {
            if let Some(v) = v.filter(|x| x.is_finite()) {
                metrics.entry(k.as_str()).or_default().push(v);
            }
        }
    }
    let keep = |k: &str| k.starts_with("r_") || k.starts_with("eR_") || k.starts_with("cop_dev");
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} sample jobs done; statistics per metric (x̄ mean, x̃ median, x̌ min, x̂ max, s sd, 95% bootstrap CI of x̄)",
        samples.len()
    );
    let _ = writeln!(
        s,
        "{:<16}{:>9}{:>9}{:>9}{:>9}{:>9}   {:>19}",
        "metric", "x̄", "x̃", "x̌", "x̂", "s", "CI95(x̄)"
    );
    for (k, v) in metrics.iter().filter(|(k, _)| keep(k)) {
        let [mean, med, min, max, sd] = summary(v);
        let (lo, hi) = bootstrap_ci(v, 2000, 7);
        let _ = writeln!(
            s,
            "{k:<16}{mean:>9.3}{med:>9.3}{min:>9.3}{max:>9.3}{sd:>9.3}   [{lo:>8.3}, {hi:>8.3}]"
        );
    }
    // r(|θ|, metric) for numeric parameters.
    let mut params: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for r in &samples {
        if let Some(o) = r.params.as_object() {
            for (k, v) in o {
                if let Some(x) = v.as_f64() {
                    params.entry(k.clone()).or_default().push(x.abs());
                }
            }
        }
    }
    let params: Vec<(String, Vec<f64>)> = params
        .into_iter()
        .filter(|(_, v)| v.len() == samples.len() && v.iter().any(|x| *x != v[0]))
        .collect();
    if !params.is_empty() {
        let _ = writeln!(s, "Pearson r between |parameter| and metric:");
        let _ = writeln!(
            s,
            "{:<16}{}",
            "metric",
            params
                .iter()
                .map(|(p, _)| format!("{:>12}", format!("|{p}|")))
                .collect::<String>()
        );
        for k in metrics.keys().filter(|k| keep(k)) {
            let mut line = format!("{k:<16}");
            for (p, _) in &params {
                line.push_str(&format!("{:>12.3}", r_abs_param(&samples, p, k)));
            }
            let _ = writeln!(s, "{line}");
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_of_r_with_a_parameter_brackets_it() {
        use serde_json::json;
        // metric = |θ| exactly: every resample gives r = 1.
        let exact: Vec<ExportRow> = (0..30)
            .map(|i| {
                let t = (i as f64 - 15.0) * 0.5;
                ExportRow::done(i, json!({"t": t}), [("m".to_string(), t.abs())])
            })
            .collect();
        let refs: Vec<&ExportRow> = exact.iter().collect();
        assert_eq!(r_abs_param_ci(&refs, "t", "m", 3), (1.0, 1.0));
        // With a wobble: r below 1, inside its interval, the interval narrower than ±.3.
        let noisy: Vec<ExportRow> = (0..60)
            .map(|i| {
                let t = (i as f64 - 30.0) * 0.5;
                let m = t.abs() + 4.0 * ((i * 37 % 11) as f64 / 11.0 - 0.5);
                ExportRow::done(i, json!({"t": t}), [("m".to_string(), m)])
            })
            .collect();
        let refs: Vec<&ExportRow> = noisy.iter().collect();
        let r = r_abs_param(&refs, "t", "m");
        let (lo, hi) = r_abs_param_ci(&refs, "t", "m", 3);
        assert!(
            r < 0.99 && lo < r && r < hi && hi - lo < 0.6,
            "{r} [{lo}, {hi}]"
        );
    }

    #[test]
    fn statistics_of_known_samples() {
        let [mean, med, min, max, sd] = summary(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!((mean, med, min, max), (2.5, 2.5, 1.0, 4.0));
        assert!((sd - 1.290_994_448_735_805_6).abs() < 1e-12);
        let v: Vec<f64> = (0..200).map(|i| (i % 10) as f64).collect();
        let (lo, hi) = bootstrap_ci(&v, 2000, 1);
        // Mean 4.5, standard error 2.87/√200 ≈ 0.203: CI ≈ 4.5 ± 0.40.
        assert!(
            lo < 4.5 && hi > 4.5 && (hi - lo - 0.80).abs() < 0.12,
            "{lo} {hi}"
        );
        assert_eq!(bootstrap_ci(&v, 2000, 1), (lo, hi), "reproducible");
        assert!((pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]) - 1.0).abs() < 1e-12);
    }
}
