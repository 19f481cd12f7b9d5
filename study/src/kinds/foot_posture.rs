//! Kind `foot_posture` (thesis §4.1.1 substudy 2, tables 4.2–4.4): an ankle
//! plantarflexion offset `apf_deg` and a subtalar eversion offset `sev_deg` added to one
//! foot's reference kinematics (`ankle_angle −= apf`, `subtalar_angle −= sev`: MyoLeg's
//! ankle angle is dorsiflexion positive and its subtalar angle inversion positive, as in
//! Rajagopal 2016; the foot is `pipeline.foot_posture_side`). Metrics of that foot's
//! prediction against the undisturbed prediction over the frames where the undisturbed
//! foot carries ≥ 5 % BW: r and e_R per component, mean CoP deviation antero-posterior
//! and medio-lateral (mm); the same r and e_R of the other foot as `r_<c>_other`,
//! `eR_<c>_other` (in double support the recruitment shares the load, so what the
//! perturbed foot stops carrying the other one carries; table 4.2 adds both feet's
//! mean, the I2S kinds' headline form). The baseline (job 0) is the undisturbed prediction with its
//! validation against the plates. Axes: `apf_deg` and `sev_deg` (both required), and
//! any `[pipeline]` setting.
//!
//! Frame by frame, the frames that newly need the residual actuators
//! (`frames_new_residual`) and of those the ones no forces on the loaded feet's grid
//! points could balance (`frames_new_residual_off_sole`, the largest CoP distance
//! `new_residual_off_sole_max_mm`; `validate::new_residual_frames`).
//!
//! Report: tables 4.2–4.4 beside the thesis', the residual-actuator counts, and the
//! sample statistics per metric. Plots: heat maps of `r_fz`, `eR_fz`, `r_my`, the CoP
//! deviations and the two residual counts over the two offsets (thesis figures 4.5–4.6
//! style), one per combination of the other swept parameters.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::Value;

use i2s_biomech::dynamics::contact::ContactSet;
use i2s_biomech::dynamics::validate;
use i2s_biomech::dynamics::FrameResult;

use super::Kind;
use crate::context::{ContextCache, TrialContext};
use crate::job::{ExportRow, JobInput, JobOutput};
use crate::metrics;
use crate::sample as spec;
use crate::schema::{JobDef, StudySpec};
use crate::settings::{FootSide, PipelineSettings};
use crate::{plots, report, Error, Result};

/// The grid axes of the kind's own parameters: the two offsets, degrees.
pub const OFFSET_AXES: [&str; 2] = ["apf_deg", "sev_deg"];

/// Metrics drawn as heat maps over the two offsets.
pub const HEAT_MAP_METRICS: [&str; 7] = [
    metrics::R_FZ,
    "eR_fz",
    "r_my",
    metrics::COP_DEV_AP_MM,
    metrics::COP_DEV_ML_MM,
    metrics::FRAMES_NEW_RESIDUAL,
    metrics::FRAMES_NEW_RESIDUAL_OFF_SOLE,
];

/// The `foot_posture` kind.
pub struct FootPosture;

impl Kind for FootPosture {
    fn name(&self) -> &'static str {
        "foot_posture"
    }

    fn about(&self) -> &'static str {
        "ankle plantarflexion × subtalar eversion offsets against the undisturbed prediction (thesis tables 4.2–4.4)"
    }

    fn example_toml(&self) -> &'static str {
        "name = \"foot-posture-example\"\nseed = 1\nkind = \"foot_posture\"\ntrials = [\"walk.c3d\"]\n\
         [[grid.axis]]\nname = \"apf_deg\"\nvalues = [-5, 0, 5]\n\
         [[grid.axis]]\nname = \"sev_deg\"\nvalues = [0, 5]\n"
    }

    fn has_baseline(&self) -> bool {
        true
    }

    fn validate(&self, spec: &StudySpec, file: &str) -> Result<()> {
        let g = spec::require_grid(spec, file)?;
        spec::validate_setting_axes(spec, g, file, &OFFSET_AXES)
    }

    fn jobs(&self, spec: &StudySpec, range: std::ops::Range<u64>) -> Vec<JobDef> {
        spec::baseline_then_grid(spec, range)
    }

    fn job_count(&self, spec: &StudySpec) -> u64 {
        1 + spec::grid_size(spec)
    }

    fn run(
        &self,
        cache: &ContextCache,
        job: &JobInput,
        settings: &PipelineSettings,
    ) -> Result<JobOutput> {
        let ctx = cache.get(job, settings)?;
        foot_posture_job(&ctx, settings, &job.params, super::is_baseline(&job.params))
    }

    fn report(&self, rows: &[ExportRow]) -> String {
        let mut s = thesis_tables(rows);
        s.push_str(&report::sample_stats(rows));
        s
    }

    fn plots(&self, rows: &[ExportRow], dir: &Path) -> Result<Vec<PathBuf>> {
        let mut written = Vec::new();

        // One map per combination of the other parameters (e.g. a swept setting).
        let samples: Vec<&ExportRow> = rows
            .iter()
            .filter(|r| {
                !r.baseline
                    && r.params.get("apf_deg").is_some()
                    && r.params.get("sev_deg").is_some()
            })
            .collect();
        let groups = report::group_by_params_except(&samples, &OFFSET_AXES);
        let several = groups.len() > 1;
        for (gi, (key, group)) in groups.iter().enumerate() {
            for m in HEAT_MAP_METRICS {
                plots::ensure_dir(dir)?;
                let (name, title) = if several {
                    (
                        format!("foot_posture_{m}_{}.svg", gi + 1),
                        format!("{m} over apf_deg × sev_deg, {key}"),
                    )
                } else {
                    (
                        format!("foot_posture_{m}.svg"),
                        format!("{m} over apf_deg × sev_deg"),
                    )
                };
                let path = dir.join(name);
                if plots::heat_map(group, "apf_deg", "sev_deg", m, &title, &path)? {
                    written.push(path);
                }
            }
        }
        Ok(written)
    }
}

/// Thesis table 4.2 (mean x̄, median x̃, min x̌, max x̂ and sd s of r and e_R per
/// component over the grid, thesis Laufer 2017 p. 51).
const THESIS_4_2: [(&str, [f64; 6]); 8] = [
    ("r x̄", [0.99, 0.99, 0.99, 0.86, 0.99, 0.98]),
    ("r x̃", [0.99, 0.99, 0.99, 0.92, 0.99, 0.99]),
    ("r x̌", [0.98, 0.97, 0.99, 0.18, 0.98, 0.78]),
    ("r s", [0.0018, 0.0054, 0.0002, 0.166, 0.0032, 0.0334]),
    ("e_R x̄", [0.0066, 0.0352, 0.0054, 0.1343, 0.0179, 0.0653]),
    ("e_R x̃", [0.0051, 0.0341, 0.0050, 0.1383, 0.0159, 0.0543]),
    ("e_R x̂", [0.0432, 0.1036, 0.0215, 0.2435, 0.0794, 0.2456]),
    ("e_R s", [0.0059, 0.0203, 0.0031, 0.0616, 0.0134, 0.0488]),
];

/// Thesis table 4.3: r(|θ_APF|, r), r(|θ_APF|, e_R), r(|θ_SEV|, r), r(|θ_SEV|, e_R).
const THESIS_4_3: [[f64; 6]; 4] = [
    [-0.42, -0.28, -0.65, -0.12, -0.53, -0.21],
    [0.69, 0.17, 0.82, 0.13, 0.61, 0.14],
    [-0.18, -0.59, -0.24, -0.54, -0.20, -0.39],
    [0.22, 0.77, 0.30, 0.70, 0.36, 0.59],
];

/// Thesis table 4.4: r(|θ|, CoP mean deviation), rows APF, SEV; columns AP, ML.
const THESIS_4_4: [[f64; 2]; 2] = [[0.82, 0.27], [0.23, 0.69]];

/// Tables 4.2–4.4 beside the thesis' numbers and the residual-actuator count, one block
/// per combination of the parameters other than the two offsets (e.g. per trial).
fn thesis_tables(rows: &[ExportRow]) -> String {
    use i2s_biomech::numeric::stats::summary;
    use std::fmt::Write;
    let metric = |r: &ExportRow, k: &str| r.metrics.get(k).copied().flatten();
    let samples: Vec<&ExportRow> = rows
        .iter()
        .filter(|r| {
            !r.baseline
                && r.status == crate::job::JobState::Done
                && r.params.get("apf_deg").is_some()
        })
        .collect();
    let mut s = String::new();
    let head = |s: &mut String| s.push_str(&report::components_head(28, 9));
    let line = |s: &mut String, label: &str, v: [f64; 6]| {
        s.push_str(&report::components_line(label, &v, 28, 9, 4));
    };
    for (key, group) in report::group_by_params_except(&samples, &OFFSET_AXES) {
        let col = |k: &str| -> Vec<f64> { group.iter().filter_map(|r| metric(r, k)).collect() };
        let r_with = |p: &str, k: &str| report::r_abs_param(&group, p, k);
        let title = if key.is_empty() {
            String::new()
        } else {
            format!(" ({key})")
        };
        let _ = writeln!(
            s,
            "Foot posture{title}: {} grid points, the perturbed foot against the undisturbed prediction",
            group.len()
        );
        let _ = writeln!(s, "table 4.2 (ours, then the thesis'):");
        head(&mut s);
        let stats = |kind: &str| -> Vec<[f64; 5]> {
            (0..6)
                .map(|c| summary(&col(&metrics::name(kind, c, ""))))
                .collect()
        };
        let (sr, se) = (stats("r"), stats("eR"));
        for (i, lab) in ["x̄", "x̃", "x̌", "x̂", "s"].iter().enumerate() {
            line(
                &mut s,
                &format!("r {lab}"),
                std::array::from_fn(|c| sr[c][i]),
            );
        }
        for (i, lab) in ["x̄", "x̃", "x̌", "x̂", "s"].iter().enumerate() {
            line(
                &mut s,
                &format!("e_R {lab}"),
                std::array::from_fn(|c| se[c][i]),
            );
        }
        // The other foot, and both feet's mean (the I2S kinds' headline form): what the
        // perturbed foot stops carrying in double support the other one carries.
        for (kind, own) in [("r", &sr), ("eR", &se)] {
            let other: [f64; 6] =
                std::array::from_fn(|c| summary(&col(&metrics::name(kind, c, "_other")))[0]);
            let own: [f64; 6] = std::array::from_fn(|c| own[c][0]);
            let label = if kind == "r" { "r" } else { "e_R" };
            line(&mut s, &format!("{label} x̄ the other foot"), other);
            line(
                &mut s,
                &format!("{label} x̄ both feet"),
                std::array::from_fn(|c| 0.5 * (own[c] + other[c])),
            );
        }
        for (lab, v) in THESIS_4_2 {
            line(&mut s, &format!("thesis {lab}"), v);
        }
        let _ = writeln!(
            s,
            "table 4.3: r(|θ|, r) and r(|θ|, e_R) (ours, then the thesis'):"
        );
        head(&mut s);
        let rows43 = [
            ("apf_deg", "r", "r(|θ_APF|, r)"),
            ("apf_deg", "eR", "r(|θ_APF|, e_R)"),
            ("sev_deg", "r", "r(|θ_SEV|, r)"),
            ("sev_deg", "eR", "r(|θ_SEV|, e_R)"),
        ];
        for (p, kind, lab) in rows43 {
            line(
                &mut s,
                lab,
                std::array::from_fn(|c| r_with(p, &metrics::name(kind, c, ""))),
            );
        }
        for (i, (_, _, lab)) in rows43.iter().enumerate() {
            line(&mut s, &format!("thesis {lab}"), THESIS_4_3[i]);
        }
        let _ = writeln!(
            s,
            "table 4.4: r(|θ|, mean absolute CoP deviation)   AP ours  thesis   ML ours  thesis"
        );
        for (i, (p, lab)) in [("apf_deg", "|θ_APF|"), ("sev_deg", "|θ_SEV|")]
            .iter()
            .enumerate()
        {
            let _ = writeln!(
                s,
                "  {lab:<46}{:>8.2}{:>8.2}{:>10.2}{:>8.2}",
                r_with(p, metrics::COP_DEV_ABS_AP_MM),
                THESIS_4_4[i][0],
                r_with(p, metrics::COP_DEV_ABS_ML_MM),
                THESIS_4_4[i][1]
            );
            let ci = |m: &str| report::r_abs_param_ci(&group, p, m, 11 + i as u64);
            let (ap, ml) = (
                ci(metrics::COP_DEV_ABS_AP_MM),
                ci(metrics::COP_DEV_ABS_ML_MM),
            );
            let iv = |(lo, hi): (f64, f64)| format!("[{lo:.2}, {hi:.2}]");
            let _ = writeln!(
                s,
                "  {:<38}{:>16}{:>18}",
                "  bootstrap 95 % interval",
                iv(ap),
                iv(ml)
            );
            let _ = writeln!(
                s,
                "  {:<46}{:>8.2}{:>18.2}",
                "  frames without residual actuators only",
                r_with(p, metrics::COP_DEV_ABS_AP_MM_FREE),
                r_with(p, metrics::COP_DEV_ABS_ML_MM_FREE)
            );
        }
        // Residual actuators against the undisturbed prediction of the same group.
        let base = rows.iter().find(|r| {
            r.baseline && {
                let mut p = r.params.clone();
                if let Some(o) = p.as_object_mut() {
                    o.remove("baseline");
                }
                report::label_with(&p, false) == key
            }
        });
        if let Some(b) = base {
            let b_all = metric(b, metrics::FRAMES_WITH_RESIDUALS).unwrap_or(0.0);
            let b_force = metric(b, metrics::FRAMES_RESIDUAL_FORCE).unwrap_or(0.0);
            let total = metric(b, metrics::FRAMES_TOTAL).unwrap_or(f64::NAN);
            // The largest value of `f` over the grid, and where.
            let most = |f: &dyn Fn(&ExportRow) -> Option<f64>| {
                group
                    .iter()
                    .filter_map(|r| f(r).map(|v| (v, *r)))
                    .max_by(|a, b| a.0.total_cmp(&b.0))
            };
            let more_than =
                |k: &'static str, base: f64| move |r: &ExportRow| Some(metric(r, k)? - base);
            let at = |r: &ExportRow| {
                let g = |p: &str| r.params.get(p).and_then(Value::as_f64).unwrap_or(f64::NAN);
                format!("apf {:+} sev {:+}", g("apf_deg"), g("sev_deg"))
            };
            let _ = writeln!(
                s,
                "residual actuators: undisturbed {b_all} of {total} frames ({b_force} with a residual force > {:.0} % BW)",
                100.0 * metrics::RESIDUAL_FORCE_BW
            );
            if let (Some((n_all, r_all)), Some((n_force, r_force))) = (
                most(&more_than(metrics::FRAMES_WITH_RESIDUALS, b_all)),
                most(&more_than(metrics::FRAMES_RESIDUAL_FORCE, b_force)),
            ) {
                let _ = writeln!(
                    s,
                    "  most more frames with them than undisturbed: {n_all} ({:.1} %, {}); with a residual force > {:.0} % BW: {n_force} ({:.1} %, {})",
                    100.0 * n_all / total,
                    at(r_all),
                    100.0 * metrics::RESIDUAL_FORCE_BW,
                    100.0 * n_force / total,
                    at(r_force)
                );
            }
            // Frame by frame, and the frames no forces on the loaded soles can balance.
            let new = |r: &ExportRow| metric(r, metrics::FRAMES_NEW_RESIDUAL);
            let off = |r: &ExportRow| metric(r, metrics::FRAMES_NEW_RESIDUAL_OFF_SOLE);
            let far = |r: &ExportRow| metric(r, metrics::NEW_RESIDUAL_OFF_SOLE_MAX_MM);
            if let (Some((n, r_n)), Some((k, r_k)), Some((mm, r_mm))) = (
                most(&new),
                most(&|r: &ExportRow| Some(new(r)? - off(r)?)),
                most(&far),
            ) {
                let _ = writeln!(
                    s,
                    "  frame by frame, most newly needing them: {n} ({:.1} %, {}); {} of them off the soles (no forces on the loaded feet's grid points, at any height, speed and strength, balance them), up to {:.0} mm there",
                    100.0 * n / total,
                    at(r_n),
                    off(r_n).unwrap_or(f64::NAN),
                    far(r_n).unwrap_or(f64::NAN)
                );
                let _ = writeln!(
                    s,
                    "  the most newly needing them that forces on the soles could balance: {k} ({:.1} %, {}); farthest off the soles on the grid: {mm:.0} mm ({})",
                    100.0 * k / total,
                    at(r_k),
                    at(r_mm)
                );
            }
        }
        s.push('\n');
    }
    s
}

/// Side of the foot-posture perturbation (`pipeline.foot_posture_side`).
fn side_suffix(settings: &PipelineSettings) -> (&'static str, usize) {
    match settings.foot_posture_side {
        FootSide::Right => ("r", 0),
        FootSide::Left => ("l", 1),
    }
}

/// A `foot_posture` job (the baseline is the undisturbed prediction itself).
pub fn foot_posture_job(
    ctx: &TrialContext,
    settings: &PipelineSettings,
    params: &Value,
    baseline: bool,
) -> Result<JobOutput> {
    let base = ctx.undisturbed(settings)?;
    if baseline {
        // The undisturbed prediction, with its validation against the plates.
        return Ok(metrics::against_plates(ctx, &base));
    }
    let get = |n: &str| {
        params.get(n).and_then(Value::as_f64).ok_or_else(|| {
            Error::input(format!(
                "foot_posture job needs a numeric parameter `{n}` (grid axis)"
            ))
        })
    };
    let (apf, sev) = (get("apf_deg")?, get("sev_deg")?);
    let (s, foot) = side_suffix(settings);
    let model = &ctx.reference.model;
    let ia = model.coord_id(&format!("ankle_angle_{s}"))?;
    let is = model.coord_id(&format!("subtalar_angle_{s}"))?;
    let mut q = ctx.reference.ik.q_filtered.clone();
    for row in &mut q {
        row[ia] -= apf.to_radians();
        row[is] -= sev.to_radians();
    }
    let d = ctx.solve(&q, settings)?;
    let min_fz = validate::STANCE_MIN_FZ_BW;
    let both = validate::compare_predictions(&base, &d, min_fz);
    let agreement = both.per_foot[foot].clone().ok_or_else(|| {
        Error::input(format!(
            "{}: the perturbed foot carries ≥ 5 % BW in fewer than 10 frames",
            ctx.trial.source
        ))
    })?;
    let mut m = BTreeMap::new();
    for c in 0..6 {
        m.insert(metrics::name("r", c, ""), agreement.r[c]);
        m.insert(metrics::name("eR", c, ""), agreement.e_r[c]);
    }
    m.insert("frames".into(), agreement.n as f64);
    // The other foot: in double support the recruitment shares the load between the
    // feet, so what the perturbed foot loses the other one carries.
    if let Some(other) = &both.per_foot[1 - foot] {
        for c in 0..6 {
            m.insert(metrics::name("r", c, "_other"), other.r[c]);
            m.insert(metrics::name("eR", c, "_other"), other.e_r[c]);
        }
    }
    metrics::insert_cop(&mut m, validate::cop_deviation(&base, &d, &[foot], min_fz));
    // The same over the frames contact forces alone balance in both: where the
    // disturbed sole cannot carry the demanded CoP, its CoP sits at the sole's edge.
    let free = |fb: &FrameResult, fo: &FrameResult| fb.residual_free() && fo.residual_free();
    let cf = validate::cop_deviation_where(&base, &d, &[foot], min_fz, free);
    m.insert(
        metrics::COP_DEV_ABS_AP_MM_FREE.into(),
        cf.map_or(f64::NAN, |c| c.abs_ap_mm),
    );
    m.insert(
        metrics::COP_DEV_ABS_ML_MM_FREE.into(),
        cf.map_or(f64::NAN, |c| c.abs_ml_mm),
    );
    metrics::solver_metrics(&mut m, &d);
    // Frame by frame: which frames newly need the residual actuators, and how many of
    // them no forces on the loaded soles could balance.
    let model = &ctx.dynamics_model;
    let set = ContactSet::myoleg(model, settings.contact_points_per_foot)
        .map_err(|e| Error::input(format!("{}: contact grid: {e}", ctx.trial.source)))?;
    let new = validate::new_residual_frames(model, &set, &base, &d, &q, settings.friction_mu)
        .map_err(|e| Error::input(format!("{}: {e}", ctx.trial.source)))?;
    m.insert(metrics::FRAMES_NEW_RESIDUAL.into(), new.frames as f64);
    m.insert(
        metrics::FRAMES_NEW_RESIDUAL_OFF_SOLE.into(),
        new.outside_sole as f64,
    );
    m.insert(
        metrics::NEW_RESIDUAL_OFF_SOLE_MAX_MM.into(),
        new.max_outside_mm,
    );
    Ok(JobOutput {
        metrics: m,
        artifact: Some(metrics::curves_csv(ctx, &d)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// The other foot's rows are the means of its `_other` metrics, and "both feet" the
    /// mean of the two feet's means.
    #[test]
    fn table_4_2_shows_the_other_foot_and_both_feet() {
        let rows: Vec<ExportRow> = (0..4)
            .map(|i| {
                let mut m = Vec::new();
                for c in 0..6 {
                    m.push((metrics::name("r", c, ""), 0.9));
                    m.push((metrics::name("eR", c, ""), 0.02 + 0.01 * i as f64));
                    m.push((metrics::name("r", c, "_other"), 0.95));
                    m.push((metrics::name("eR", c, "_other"), 0.01));
                }
                ExportRow::done(
                    i,
                    json!({"apf_deg": i as f64 * 5.0, "sev_deg": -(i as f64)}),
                    m,
                )
            })
            .collect();
        let text = thesis_tables(&rows);
        let row_of = |label: &str| -> Vec<f64> {
            let line = text
                .lines()
                .find(|l| l.starts_with(label))
                .unwrap_or_else(|| panic!("no row {label:?} in\n{text}"));
            line[label.len()..]
                .split_whitespace()
                .map(|v| v.parse().unwrap())
                .collect()
        };
        assert_eq!(row_of("r x̄ the other foot"), vec![0.95; 6]);
        assert_eq!(row_of("r x̄ both feet"), vec![0.925; 6]);
        // Perturbed foot: mean e_R .035; the other .01; both .0225.
        assert_eq!(row_of("e_R x̄ the other foot"), vec![0.01; 6]);
        assert_eq!(row_of("e_R x̄ both feet"), vec![0.0225; 6]);
    }
}
