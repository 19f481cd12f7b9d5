//! Study reports: the tables printed at the end of `run` and by `report`.
//!
//! - `validation`: one row pair (r, e_R) per job for Fx Fy Fz Mx My Mz, labelled by the
//!   job's parameters, beside the thesis' table 4.1 (Laufer 2017).
//! - other kinds: per metric the thesis' statistics x̄ (mean), x̃ (median), x̌ (min),
//!   x̂ (max), s (standard deviation) over the done sample jobs, plus a bootstrap 95 %
//!   confidence interval of the mean (2,000 resamples from a fixed seed, so the report
//!   is reproducible), and for grid studies Pearson r between |parameter| and each
//!   metric (thesis tables 4.3, 4.7, 4.8).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

use crate::queue::ExportRow;

const COMPONENTS: [&str; 6] = ["fx", "fy", "fz", "mx", "my", "mz"];
/// Thesis table 4.1 (r, e_R for Fx Fy Fz Mx My Mz).
pub const THESIS_TABLE_4_1: ([f64; 6], [f64; 6]) = (
    [0.95, 0.74, 0.99, 0.73, 0.97, 0.78],
    [0.07, 0.27, 0.05, 0.22, 0.06, 0.18],
);

/// `name=value` of a job's parameters; `trial` only if `with_trial` (several trials) or
/// it is the only one.
pub(crate) fn label_with(params: &Value, with_trial: bool) -> String {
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
pub(crate) fn group_by_params_except<'a>(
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
fn several_trials(rows: &[ExportRow]) -> bool {
    let mut seen = Vec::new();
    for r in rows {
        let t = r.params.get("trial").and_then(Value::as_f64).unwrap_or(0.0);
        if !seen.contains(&t) {
            seen.push(t);
        }
    }
    seen.len() > 1
}

fn cell(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:>7.3}"),
        _ => format!("{:>7}", "–"),
    }
}

/// The validation table.
pub fn validation_table(rows: &[ExportRow]) -> String {
    let mut s = String::new();
    let multi = several_trials(rows);
    let label = |p: &Value| label_with(p, multi);
    let width = rows
        .iter()
        .map(|r| label(&r.params).len() + if multi { 14 } else { 0 })
        .max()
        .unwrap_or(0)
        .max(24);
    let _ = writeln!(
        s,
        "{:width$}     {}",
        "GRF/GRM prediction vs force plates",
        COMPONENTS
            .map(|c| format!("{:>7}", c.to_uppercase()))
            .join("")
    );
    for r in rows {
        if r.status != "done" {
            let _ = writeln!(
                s,
                "{:width$}     {} ({})",
                label(&r.params),
                r.status,
                r.error.clone().unwrap_or_default()
            );
            continue;
        }
        let head = label(&r.params);
        let lines: [(&str, &str, &str, &[&str]); 5] = [
            (&head, "r", "r", &COMPONENTS),
            (&head, "e_R", "eR", &COMPONENTS),
            ("  of e_R: from single support", "", "eRsingle", &COMPONENTS),
            (
                "  whole body (sum of feet)",
                "r",
                "r_whole",
                &COMPONENTS[..3],
            ),
            (
                "  whole body (sum of feet)",
                "e_R",
                "eR_whole",
                &COMPONENTS[..3],
            ),
        ];
        for (head, name, prefix, comps) in lines {
            // Rows whose metrics the job has (older results lack the newer ones).
            if prefix == "r" || prefix == "eR" || r.metrics.contains_key(&format!("{prefix}_fx")) {
                let vals: String = comps
                    .iter()
                    .map(|c| cell(r.metrics.get(&format!("{prefix}_{c}")).copied().flatten()))
                    .collect();
                let _ = writeln!(s, "{head:width$} {name:>4}{vals}");
            }
        }
        if let Some(Some(n)) = r.metrics.get("frames_with_residuals") {
            let bw = r
                .metrics
                .get("residual_force_max_bw")
                .copied()
                .flatten()
                .unwrap_or(f64::NAN);
            let _ = writeln!(
                s,
                "{:width$}      frames with pelvis residual actuators: {n:.0} (max residual force {bw:.3} BW)",
                ""
            );
        }
        let flag = |k: &str| r.metrics.get(k).copied().flatten();
        if let (Some(fr), Some(fl)) = (flag("arm_swing_right"), flag("arm_swing_left")) {
            let arms = match (fr > 0.5, fl > 0.5) {
                (true, true) => "both moved by their markers",
                (true, false) => "right moved by its markers, left rigid in the HAT",
                (false, true) => "left moved by its markers, right rigid in the HAT",
                (false, false) => "rigid in the HAT",
            };
            let sum = |k: &str| {
                flag(&format!("{k}_right")).unwrap_or(0.0)
                    + flag(&format!("{k}_left")).unwrap_or(0.0)
            };
            let off = sum("frames_sole_off_plate");
            let floor = sum("frames_other_foot_on_floor");
            let _ = writeln!(
                s,
                "{:width$}      arms: {arms}; frames left out: sole past its plate {off:.0}, other foot possibly on the floor {floor:.0}",
                ""
            );
        }
        if let Some(used) = flag("body_mass_kg") {
            let subject = flag("body_mass_subject_kg")
                .map_or("unknown".to_string(), |v| format!("{v:.1} kg"));
            let plates = match (flag("body_mass_plates_kg"), flag("body_mass_plates_frames")) {
                (Some(p), Some(n)) => format!(
                    "{p:.1} kg (impulse–momentum over {n:.0} frames, 10–90 % spread {:.1} kg)",
                    flag("body_mass_plates_spread_kg").unwrap_or(f64::NAN)
                ),
                _ => "n/a (no stretch with every foot on a plate or in the air)".into(),
            };
            let _ = writeln!(
                s,
                "{:width$}      body mass in the dynamics {used:.1} kg; subject {subject}; the plates weigh {plates}",
                ""
            );
        }
    }
    if multi {
        // Means over trials per setting (the thesis' table 4.1 is the mean of N = 3 walks).
        // The setting: every parameter but the trial.
        let done: Vec<&ExportRow> = rows.iter().filter(|r| r.status == "done").collect();
        let groups = group_by_params_except(&done, &["trial"]);
        for (key, g) in groups.iter().filter(|(_, g)| g.len() > 1) {
            for (name, prefix) in [("r", "r"), ("e_R", "eR"), ("", "eRsingle")] {
                if !g
                    .iter()
                    .all(|r| r.metrics.contains_key(&format!("{prefix}_fx")))
                {
                    continue;
                }
                let vals: String = COMPONENTS
                    .iter()
                    .map(|c| {
                        let v: Vec<f64> = g
                            .iter()
                            .filter_map(|r| {
                                r.metrics.get(&format!("{prefix}_{c}")).copied().flatten()
                            })
                            .collect();
                        cell(
                            (v.len() == g.len() && !v.is_empty())
                                .then(|| v.iter().sum::<f64>() / v.len() as f64),
                        )
                    })
                    .collect();
                let head = if prefix == "eRsingle" {
                    "  of e_R: from single support".to_string()
                } else {
                    format!("mean of {} trials {key}", g.len())
                };
                let _ = writeln!(s, "{head:width$} {name:>4}{vals}");
            }
        }
    }
    for (name, vals) in [("r", THESIS_TABLE_4_1.0), ("e_R", THESIS_TABLE_4_1.1)] {
        let v: String = vals.iter().map(|x| cell(Some(*x))).collect();
        let _ = writeln!(s, "{:width$} {name:>4}{v}", "thesis table 4.1");
    }
    if rows.iter().any(|r| r.metrics.contains_key("eRsingle_fx")) {
        let _ = writeln!(
            s,
            "\n\"of e_R: from single support\" is the part of e_R from the frames where the other foot has no \
             active contact point and no residual acts: in such a frame the equations of motion alone fix the \
             foot's wrench, whatever the recruitment (which frames qualify depends on the contact settings). Per \
             foot e_R² = that² + the part from the frames the recruitment shares between the feet, so per foot it \
             is a lower bound of e_R; the rows show means over the feet (and trials), still lower bounds of the \
             mean e_R."
        );
    }
    if rows.iter().any(|r| r.metrics.contains_key("eR_whole_fx")) {
        let _ = writeln!(
            s,
            "\"whole body (sum of feet)\" compares the two feet's sum with the plates' sum over the frames where the \
             plates measure the whole ground reaction (no residual): the equations of motion alone fix that sum, so \
             its error is the kinematics and mass model's; in double support the two feet share it (at best half each)."
        );
    }
    // Classic inverse dynamics with the measured forces (independent of the variant).
    if let Some(r) = rows.iter().find(|r| r.status == "done") {
        let ids: Vec<(&String, f64)> = r
            .metrics
            .iter()
            .filter(|(k, _)| k.starts_with("id_r_"))
            .filter_map(|(k, v)| v.map(|v| (k, v)))
            .collect();
        if !ids.is_empty() {
            let _ = writeln!(s, "\nJoint moments by classic inverse dynamics with the measured forces vs the file's Plug-in-Gait moments (r):");
            for (k, v) in ids {
                let coord = &k["id_r_".len()..];
                let rmse = r
                    .metrics
                    .get(&format!("id_rmse_nm_per_kg_{coord}"))
                    .copied()
                    .flatten()
                    .unwrap_or(f64::NAN);
                let _ = writeln!(s, "  {coord:<16} r {v:.3}  RMSE {rmse:.3} N·m/kg");
            }
        }
    }
    s
}

/// mean, median, min, max, sd.
pub fn stats(v: &[f64]) -> [f64; 5] {
    let n = v.len();
    if n == 0 {
        return [f64::NAN; 5];
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let mean = s.iter().sum::<f64>() / n as f64;
    let median = if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    };
    let sd = if n > 1 {
        (s.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    [mean, median, s[0], s[n - 1], sd]
}

/// Bootstrap 95 % CI of the mean (percentile method, fixed seed).
pub fn bootstrap_ci(v: &[f64], resamples: usize, seed: u64) -> (f64, f64) {
    if v.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| {
            (0..v.len())
                .map(|_| v[rng.gen_range(0..v.len())])
                .sum::<f64>()
                / v.len() as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (resamples - 1) as f64).round() as usize).min(resamples - 1)];
    (at(0.025), at(0.975))
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    i2s_worker::trial::pearson(a, b).unwrap_or(f64::NAN)
}

/// Statistics of every metric over the done sample jobs.
pub fn sample_stats(rows: &[ExportRow]) -> String {
    let samples: Vec<&ExportRow> = rows
        .iter()
        .filter(|r| !r.baseline && r.status == "done")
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
        let [mean, med, min, max, sd] = stats(v);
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
            for (p, pv) in &params {
                let pairs: Vec<(f64, f64)> = samples
                    .iter()
                    .zip(pv)
                    .filter_map(|(r, x)| {
                        r.metrics
                            .get(*k)
                            .copied()
                            .flatten()
                            .filter(|v| v.is_finite())
                            .map(|v| (*x, v))
                    })
                    .collect();
                let (a, b): (Vec<f64>, Vec<f64>) = pairs.into_iter().unzip();
                let _ = p;
                line.push_str(&format!("{:>12.3}", pearson(&a, &b)));
            }
            let _ = writeln!(s, "{line}");
        }
    }
    s
}

/// The report of a study of `kind`.
pub fn render(kind: &str, rows: &[ExportRow]) -> String {
    match kind {
        "validation" => validation_table(rows),
        _ => sample_stats(rows),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_of_known_samples() {
        let [mean, med, min, max, sd] = stats(&[1.0, 2.0, 3.0, 4.0]);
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

    /// Several trials: rows labelled by trial (1-based), and one mean row pair per
    /// setting over the trials (the thesis' table 4.1 is a mean over N = 3 walks).
    #[test]
    fn validation_means_over_trials() {
        let row = |trial: u64, mass: &str, r_fz: f64| {
            ExportRow::done(
                trial,
                serde_json::json!({"trial": trial as f64, "body_mass": mass}),
                COMPONENTS.iter().flat_map(|c| {
                    [
                        (format!("r_{c}"), if *c == "fz" { r_fz } else { 0.5 }),
                        (format!("eR_{c}"), 0.1),
                    ]
                }),
            )
        };
        let rows = [
            row(0, "subject", 0.90),
            row(1, "subject", 0.96),
            row(2, "subject", 0.99),
            row(0, "force_plates", 0.5),
        ];
        let t = validation_table(&rows);
        assert!(t.contains("body_mass=subject trial=3"), "{t}");
        let mean = t
            .lines()
            .find(|l| l.starts_with("mean of 3 trials body_mass=subject") && l.contains(" r "))
            .unwrap_or_else(|| panic!("{t}"));
        // Fz column: (0.90 + 0.96 + 0.99) / 3 = 0.950
        assert!(mean.contains("  0.950"), "{mean}");
        assert!(
            !t.contains("force_plates") || !t.contains("mean of 1"),
            "{t}"
        );
        // Several trials and no other parameter: one mean row pair over all of them.
        let plain: Vec<ExportRow> = rows[..3]
            .iter()
            .map(|r| ExportRow {
                params: serde_json::json!({"trial": r.params["trial"]}),
                ..r.clone()
            })
            .collect();
        let t = validation_table(&plain);
        assert!(t.contains("mean of 3 trials"), "{t}");
        // One trial only: no trial in the labels, no mean rows.
        let single = validation_table(&rows[..1]);
        assert!(
            !single.contains("trial=") && !single.contains("mean of"),
            "{single}"
        );
        assert!(!single.contains("single support"), "{single}");
        // The single-support part of e_R: under each row and each mean, and explained.
        let with_single: Vec<ExportRow> = rows[..3]
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let mut r = r.clone();
                for c in COMPONENTS {
                    let v = if c == "mz" {
                        0.03 * (k + 1) as f64
                    } else {
                        0.01
                    };
                    r.metrics.insert(format!("eRsingle_{c}"), Some(v));
                }
                for c in &COMPONENTS[..3] {
                    r.metrics.insert(format!("r_whole_{c}"), Some(0.9));
                    r.metrics.insert(format!("eR_whole_{c}"), Some(0.12));
                }
                r
            })
            .collect();
        let t = validation_table(&with_single);
        let lines: Vec<&str> = t
            .lines()
            .filter(|l| l.starts_with("  of e_R: from single support"))
            .collect();
        assert_eq!(lines.len(), 4, "{t}");
        // Mz column of the mean: (0.03 + 0.06 + 0.09) / 3 = 0.060.
        assert!(lines[3].ends_with("  0.060"), "{}", lines[3]);
        assert!(t.contains("equations of motion alone"), "{t}");
        let whole: Vec<&str> = t
            .lines()
            .filter(|l| l.starts_with("  whole body (sum of feet)"))
            .collect();
        assert_eq!(whole.len(), 6, "{t}");
        // Force columns only: three values, no moment columns.
        assert!(whole[1].ends_with("  0.120  0.120  0.120"), "{}", whole[1]);
        assert!(t.contains("the plates' sum"), "{t}");
    }
}
