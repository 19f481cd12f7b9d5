//! Kind `foot_posture` (thesis §4.1.1 substudy 2, tables 4.2–4.4): an ankle
//! plantarflexion offset `apf_deg` and a subtalar eversion offset `sev_deg` added to one
//! foot's reference kinematics (`ankle_angle −= apf`, `subtalar_angle −= sev`: MyoLeg's
//! ankle angle is dorsiflexion positive and its subtalar angle inversion positive, as in
//! Rajagopal 2016; the foot is `pipeline.foot_posture_side`). Metrics of that foot's
//! prediction against the undisturbed prediction over the frames where the undisturbed
//! foot carries ≥ 5 % BW: r and e_R per component, mean CoP deviation antero-posterior
//! and medio-lateral (mm). The baseline (job 0) is the undisturbed prediction with its
//! validation against the plates. Axes: `apf_deg` and `sev_deg` (both required), and
//! any `[pipeline]` setting.
//!
//! Report: the sample statistics per metric. Plots: heat maps of `r_fz`, `eR_fz`,
//! `r_my` and the CoP deviations over the two offsets (thesis figures 4.5–4.6 style),
//! one per combination of the other swept parameters.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::Value;

use i2s_biomech::dynamics::validate;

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
pub const HEAT_MAP_METRICS: [&str; 5] = [
    metrics::R_FZ,
    "eR_fz",
    "r_my",
    metrics::COP_DEV_AP_MM,
    metrics::COP_DEV_ML_MM,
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

    fn enumerate(&self, spec: &StudySpec) -> Vec<JobDef> {
        spec::baseline_then_grid(spec)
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
    let agreement = validate::compare_predictions(&base, &d, min_fz).per_foot[foot]
        .clone()
        .ok_or_else(|| {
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
    metrics::insert_cop(&mut m, validate::cop_deviation(&base, &d, &[foot], min_fz));
    metrics::solver_metrics(&mut m, &d);
    Ok(JobOutput {
        metrics: m,
        artifact: Some(metrics::curves_csv(ctx, &d)),
    })
}
