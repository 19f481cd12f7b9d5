//! Kind `validation` (thesis §4.1.1 substudy 1, table 4.1): inverse dynamics with GRF
//! prediction on the reference kinematics; predicted against measured per foot over the
//! frames where one plate carries exactly that foot; Pearson r and
//! e_R = RMSE / (max − min of measured) for Fx Fy Fz Mx My Mz (metrics `r_fx` … `eR_mz`,
//! mean over feet, and `_right`/`_left`), the whole-body comparison, and classic
//! inverse dynamics with the measured reactions against the file's Plug-in-Gait
//! moments (`id_r_<coordinate>`). One job per trial × grid point; no baseline. A grid
//! axis must name a `[pipeline]` setting (e.g. `friction_model`).
//!
//! Report: one row pair (r, e_R) per job, the single-support part and the whole-body
//! lines, the mean over trials per setting, beside the thesis' table 4.1. Plots: per
//! job the predicted and measured reactions of both feet over time, from the job's
//! curves artifact (thesis figure 4.2 style).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use super::Kind;
use crate::context::{ContextCache, TrialContext};
use crate::job::{ExportRow, JobInput, JobOutput, JobState};
use crate::metrics::{self, COMPONENTS};
use crate::report::{cell, group_by_params_except, label_with, several_trials};
use crate::sample as spec;
use crate::schema::{JobDef, StudySpec};
use crate::settings::PipelineSettings;
use crate::{plots, report, Error, Result};

/// The `validation` kind.
pub struct Validation;

impl Kind for Validation {
    fn name(&self) -> &'static str {
        "validation"
    }

    fn about(&self) -> &'static str {
        "GRF prediction against the force plates (thesis table 4.1)"
    }

    fn example_toml(&self) -> &'static str {
        "name = \"validation-example\"\nseed = 1\nkind = \"validation\"\ntrials = [\"walk.c3d\"]\n\
         [[grid.axis]]\nname = \"friction_model\"\nvalues = [\"cone\", \"actuators\"]\n"
    }

    fn has_baseline(&self) -> bool {
        false
    }

    fn validate(&self, spec: &StudySpec, file: &str) -> Result<()> {
        if spec.monte_carlo.is_some() {
            return Err(spec::spec_err(
                file,
                "monte_carlo",
                "[monte_carlo]",
                "a validation study takes no Monte Carlo samples",
            ));
        }
        if let Some(g) = &spec.grid {
            spec::validate_grid(g, file)?;
            spec::validate_setting_axes(spec, g, file, &[])?;
        }
        Ok(())
    }

    /// Trial-major: job `t · points + p` is grid point p on trial t.
    fn jobs(&self, spec: &StudySpec, range: std::ops::Range<u64>) -> Vec<JobDef> {
        let grid = spec::GridIndex::new(spec);
        let points = spec::grid_size(spec).max(1);
        range
            .map(|index| {
                let mut m = grid.point(index % points);
                m.insert("trial".into(), json!((index / points) as f64));
                spec::job_def(
                    spec,
                    index,
                    Value::Object(m.into_iter().collect()),
                    None,
                    false,
                )
            })
            .collect()
    }

    fn job_count(&self, spec: &StudySpec) -> u64 {
        spec.trials.len() as u64 * spec::grid_size(spec)
    }

    fn run(
        &self,
        cache: &ContextCache,
        job: &JobInput,
        settings: &PipelineSettings,
    ) -> Result<JobOutput> {
        let ctx = cache.get(job, settings)?;
        validation_job(&ctx, settings)
    }

    fn report(&self, rows: &[ExportRow]) -> String {
        validation_table(rows)
    }

    fn plots(&self, rows: &[ExportRow], dir: &Path) -> Result<Vec<PathBuf>> {
        let mut written = Vec::new();

        for r in rows.iter().filter(|r| r.status == JobState::Done) {
            let Some(bytes) = &r.artifact else { continue };
            let table = match std::str::from_utf8(bytes)
                .map_err(|e| e.to_string())
                .and_then(plots::Table::parse)
            {
                Ok(t) => t,
                Err(why) => {
                    tracing::warn!(job = r.index, "no plot: artifact unreadable: {why}");
                    continue;
                }
            };
            plots::ensure_dir(dir)?;
            let path = dir.join(format!("grf_job_{:06}.svg", r.index));
            let title = format!(
                "job {} {} — predicted (solid) vs measured (dashed); r Fz {}",
                r.index,
                report::label_with(&r.params, true),
                r.metrics
                    .get("r_fz")
                    .copied()
                    .flatten()
                    .map_or("–".into(), |v| format!("{v:.3}"))
            );
            if plots::grf_curves(&table, &title, &path)? > 0 {
                written.push(path);
            } else {
                tracing::warn!(job = r.index, "no plot: artifact has no curves");
            }
        }
        Ok(written)
    }

    fn plots_need_artifacts(&self) -> bool {
        true
    }
}

/// A `validation` job.
pub fn validation_job(ctx: &TrialContext, settings: &PipelineSettings) -> Result<JobOutput> {
    let d = ctx.solve(&ctx.reference.ik.q_filtered, settings)?;
    let mut out = metrics::against_plates(ctx, &d);
    if !out.metrics.contains_key(metrics::R_FZ) {
        return Err(Error::input(format!(
            "{}: no foot has ≥ 10 frames alone on one force plate: nothing to validate against",
            ctx.trial.source
        )));
    }
    // Classic inverse dynamics with the measured reactions vs Plug-in-Gait's moments.
    for a in ctx.measured_force_moments()? {
        out.metrics
            .insert(format!("id_r_{}", a.coordinate), a.pearson_r);
        out.metrics.insert(
            format!("id_rmse_nm_per_kg_{}", a.coordinate),
            a.rmse_nm_per_kg,
        );
    }
    Ok(out)
}

/// Thesis table 4.1 (r, e_R for Fx Fy Fz Mx My Mz).
pub const THESIS_TABLE_4_1: ([f64; 6], [f64; 6]) = (
    [0.95, 0.74, 0.99, 0.73, 0.97, 0.78],
    [0.07, 0.27, 0.05, 0.22, 0.06, 0.18],
);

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
        if r.status != JobState::Done {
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
        let done: Vec<&ExportRow> = rows.iter().filter(|r| r.status == JobState::Done).collect();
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
    if let Some(r) = rows.iter().find(|r| r.status == JobState::Done) {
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

#[cfg(test)]
mod tests {
    use super::*;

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
