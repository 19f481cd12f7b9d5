//! The per-job pipeline behind the study kinds: glue from a job (spec, parameters,
//! inputs) to the pure numeric modules and back to named metrics and an artifact.
//!
//! - `validation` (thesis §4.1.1 substudy 1, table 4.1): inverse dynamics with GRF
//!   prediction on the reference kinematics; predicted vs measured per foot over the
//!   frames where one plate carries exactly that foot; Pearson r and
//!   e_R = RMSE / (max − min of measured) for Fx Fy Fz Mx My Mz. Metrics `r_fx` … `r_mz`,
//!   `eR_fx` … `eR_mz` (mean over feet) and their `_right`/`_left` variants.
//! - `foot_posture` (substudy 2, tables 4.2–4.4): ankle plantarflexion offset `apf_deg`
//!   and subtalar eversion offset `sev_deg` added to one foot's reference kinematics
//!   (`ankle_angle −= apf`, `subtalar_angle −= sev`: MyoLeg's ankle angle is dorsiflexion
//!   positive and its subtalar angle inversion positive, as in Rajagopal 2016); metrics of
//!   that foot's prediction vs the undisturbed prediction over the frames where the
//!   undisturbed foot carries ≥ 5 % BW: r and e_R per component, mean CoP deviation
//!   antero-posterior and medio-lateral (mm).
//!
//! Grid or Monte Carlo parameters whose names are pipeline settings (e.g.
//! `friction_model`, `recruitment_exponent`) override the study's `[pipeline]` table for
//! that job. The trial, its reference kinematics and the undisturbed prediction are
//! computed once per process and input (cached), so a job's result depends only on the
//! spec and its parameters.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::sync::{Arc, Mutex, OnceLock};

use serde_json::Value;

use crate::check;
use crate::dynamics::validate::{self, MeasuredFoot, COMPONENTS};
use crate::dynamics::{self, DynamicsResult, SubjectScale};
use crate::executor::{JobInput, JobOutput};
use crate::ik::Reference;
use crate::measured::{self, DroppedFrames, PlateMass};
use crate::muscle::MuscleSet;
use crate::settings::{BodyMass, PipelineSettings};
use crate::trial::{FootOptions, GapOptions, MarkerSet, Side, Trial};
use crate::{Error, Result};

/// A value computed once and shared; `Err` keeps the message of a failed computation.
type Shared<T> = Arc<OnceLock<std::result::Result<Arc<T>, String>>>;

/// The cell of `key` in a cache map (created empty if new). The lock is held only to find
/// the cell, so computing one value never blocks the other keys.
fn shared_cell<T>(map: &Mutex<HashMap<String, Shared<T>>>, key: String) -> Shared<T> {
    map.lock()
        .expect("cache lock")
        .entry(key)
        .or_default()
        .clone()
}

/// Everything a study's jobs share: the trial, its reference kinematics, the muscles
/// and the measured per-foot reactions.
pub struct TrialContext {
    pub trial: Trial,
    pub reference: Reference,
    /// The model the dynamics run on: the reference model, with the HAT rebuilt without
    /// the arms that [`TrialContext::arms`] moves by their markers.
    pub dynamics_model: crate::model::Model,
    /// Arm segments moved by their markers (setting `arm_swing`), if the trial has them.
    pub arms: Option<dynamics::arms::ArmLoads>,
    pub muscles: MuscleSet,
    pub subject: SubjectScale,
    /// Measured reaction per frame, `[right, left]`.
    pub measured: [Vec<MeasuredFoot>; 2],
    /// The whole ground reaction force per frame where the plates measure all of it
    /// ([`measured::whole_body_force`]).
    pub whole_body: Vec<Option<[f64; 3]>>,
    /// Frames that the plate assignment found clean but the model-based rules dropped.
    pub dropped: DroppedFrames,
    /// What the force plates weigh, when the trial allows it ([`measured::plate_mass`]).
    pub plate_mass: Option<PlateMass>,
    /// The subject's mass before any `body_mass = "force_plates"` (study, else file), kg.
    pub subject_mass_kg: Option<f64>,
    /// Undisturbed prediction per recruitment/friction setting (cache).
    undisturbed: Mutex<HashMap<String, Shared<DynamicsResult>>>,
}

/// Settings of one job: the study's `[pipeline]` table with the job's parameters that
/// name settings applied on top. Errors name the parameter.
pub fn job_settings(spec: &Value, params: &Value) -> Result<PipelineSettings> {
    let mut base = spec
        .get("pipeline")
        .cloned()
        .unwrap_or(Value::Object(Default::default()));
    let known = serde_json::to_value(PipelineSettings::default()).expect("settings serialize");
    if let (Some(obj), Some(p), Some(k)) =
        (base.as_object_mut(), params.as_object(), known.as_object())
    {
        for (name, v) in p {
            if k.contains_key(name) {
                // Grid values arrive as f64; integer settings want integers.
                let v = match (v, &k[name]) {
                    (Value::Number(n), Value::Number(d)) if d.is_u64() => n
                        .as_f64()
                        .filter(|x| x.fract() == 0.0 && *x >= 0.0)
                        .map(|x| Value::from(x as u64))
                        .unwrap_or_else(|| v.clone()),
                    _ => v.clone(),
                };
                obj.insert(name.clone(), v);
            }
        }
    }
    let s: PipelineSettings = serde_json::from_value(base)
        .map_err(|e| Error::Unsupported(format!("pipeline settings of this job: {e}")))?;
    s.validate()?;
    Ok(s)
}

fn subject_overrides(spec: &Value) -> (Option<f64>, Option<f64>) {
    let s = spec.get("subject");
    (
        s.and_then(|s| s.get("mass_kg")).and_then(Value::as_f64),
        s.and_then(|s| s.get("height_m")).and_then(Value::as_f64),
    )
}

impl TrialContext {
    /// Builds the context from a trial file's bytes.
    pub fn build(
        bytes: &[u8],
        source: &str,
        settings: &PipelineSettings,
        mass_kg: Option<f64>,
        height_m: Option<f64>,
    ) -> Result<Self> {
        let set = MarkerSet::builtin(&settings.marker_set)?;
        let (mut trial, mut reference) =
            check::load_reference(bytes, source, &set, settings, mass_kg, height_m)?;
        let gaps = GapOptions {
            max_gap_frames: settings.max_gap_frames,
            ..GapOptions::default()
        };
        let prepared = trial.prepare_markers(&set, &gaps)?;
        let feet = trial.foot_forces(&set, &prepared, &FootOptions::default())?;
        let conv = |side: Side| -> Vec<MeasuredFoot> {
            feet.side(side)
                .iter()
                .map(|f| MeasuredFoot {
                    force: f.force,
                    cop: f.cop,
                    free_moment: f.free_moment,
                    clean: f.clean,
                })
                .collect()
        };
        let grid = measured::ReferenceGrid::new(&reference, trial.marker_rate_hz)?;
        let plate_mass = measured::plate_mass(&trial, &feet, &reference, &grid);
        let whole_body = measured::whole_body_force(&trial, &feet, &grid);
        let subject_mass_kg = trial.subject.mass_kg;
        if settings.body_mass == BodyMass::ForcePlates {
            // The plates' mass for the dynamics: the same reference with the segment
            // masses of that body mass (IK, the grid and the forces do not depend on it).
            let m = measured::require_plate_mass(&trial, plate_mass)?.mass_kg;
            reference.rescale_body_mass(m);
            trial.subject.mass_kg = Some(m);
            trial.subject.mass_source = crate::trial::ValueSource::Override;
        }
        let mut measured = [conv(Side::Right), conv(Side::Left)];
        let dropped = measured::clean_rules(
            &mut measured,
            &trial,
            &feet,
            &grid,
            settings.sole_plate_margin_m,
        );
        let arms = if settings.arm_swing {
            dynamics::arms::arm_loads(
                &trial,
                &reference,
                settings.filter_cutoff_hz,
                settings.max_gap_frames,
            )?
        } else {
            None
        };
        let dynamics_model = match &arms {
            Some(a) => dynamics::arms::model_without_arms(&reference, a.sides)?,
            None => reference.model.clone(),
        };
        let muscles = MuscleSet::myoleg(&reference.model)?;
        let height = height_m
            .or(trial.subject.height_m)
            .ok_or_else(|| Error::Input(format!("{source}: subject height unknown")))?;
        let subject = SubjectScale::of_model(&reference.model, height);
        Ok(TrialContext {
            dynamics_model,
            arms,
            measured,
            whole_body,
            dropped,
            plate_mass,
            subject_mass_kg,
            trial,
            reference,
            muscles,
            subject,
            undisturbed: Mutex::new(HashMap::new()),
        })
    }

    /// Inverse dynamics with GRF prediction on (possibly modified) filtered kinematics.
    pub fn solve(&self, q: &[Vec<f64>], settings: &PipelineSettings) -> Result<DynamicsResult> {
        dynamics::solve_trial_with_arms(
            &self.dynamics_model,
            &self.muscles,
            q,
            self.trial.marker_rate_hz,
            self.subject,
            settings,
            self.arms.as_ref(),
        )
        .map_err(|e| Error::Input(format!("{}: inverse dynamics: {e}", self.trial.source)))
    }

    /// Classic inverse dynamics with the measured reactions, compared with the file's
    /// Plug-in-Gait sagittal moments where it has them.
    pub fn measured_force_moments(&self) -> Result<Vec<crate::classic_id::MomentAgreement>> {
        let meas = [&self.measured[0][..], &self.measured[1][..]];
        let model = &self.reference.model;
        let tau = crate::classic_id::joint_torques(
            model,
            &self.reference.ik.q_filtered,
            self.trial.marker_rate_hz,
            meas,
        )?;
        // Normalised like the file's own moments: by the recorded mass, also when the
        // dynamics use the plates' mass.
        let mass = self
            .subject_mass_kg
            .or(self.trial.subject.mass_kg)
            .unwrap_or_else(|| model.total_mass());
        crate::classic_id::compare_with_vicon(model, &self.trial, &tau, meas, mass)
    }

    /// The undisturbed prediction for these settings, computed once.
    pub fn undisturbed(&self, settings: &PipelineSettings) -> Result<Arc<DynamicsResult>> {
        let key = serde_json::to_string(settings).expect("settings serialize");
        shared_cell(&self.undisturbed, key)
            .get_or_init(|| {
                self.solve(&self.reference.ik.q_filtered, settings)
                    .map(Arc::new)
                    .map_err(|e| e.to_string())
            })
            .clone()
            .map_err(Error::Job)
    }
}

/// Caches contexts per (input hash, settings that shape the reference, subject).
#[derive(Default)]
pub struct ContextCache {
    map: Mutex<HashMap<String, Shared<TrialContext>>>,
}

impl ContextCache {
    /// The context for a job's trial.
    pub fn get(&self, job: &JobInput, settings: &PipelineSettings) -> Result<Arc<TrialContext>> {
        let trial_index = job
            .params
            .get("trial")
            .and_then(Value::as_f64)
            .unwrap_or(0.0) as usize;
        let trials: Vec<_> = job.inputs.iter().filter(|i| i.role == "trial").collect();
        let input = trials.get(trial_index).ok_or_else(|| {
            Error::Input(format!(
                "job {}: no trial input number {trial_index}",
                job.index
            ))
        })?;
        let (mass, height) = subject_overrides(&job.spec);
        // Every setting and override, so that no setting which shapes the reference
        // (marker set, gaps, filter, corrections, mass convention, …) can be missed.
        let key = format!(
            "{}|{}|{mass:?}|{height:?}",
            input.sha256,
            serde_json::to_string(settings).expect("settings serialize")
        );
        let cell = shared_cell(&self.map, key);
        // The file is read outside the cell: an I/O error is this attempt's (retried, and
        // not cached), while what the trial's content gives — a context or a refusal of
        // bad input — is the same every time and cached either way.
        if cell.get().is_none() {
            let bytes = std::fs::read(&input.path).map_err(|source| Error::Io {
                path: input.path.clone(),
                source,
            })?;
            cell.get_or_init(|| {
                TrialContext::build(&bytes, &input.name, settings, mass, height)
                    .map(Arc::new)
                    .map_err(|e| e.to_string())
            });
        }
        cell.get()
            .expect("initialised above")
            .clone()
            .map_err(Error::Input)
    }
}

fn metric_name(prefix: &str, c: usize, suffix: &str) -> String {
    format!("{prefix}_{}{suffix}", COMPONENTS[c].to_lowercase())
}

fn insert_stats(m: &mut BTreeMap<String, f64>, s: &validate::ComponentStats, suffix: &str) {
    for c in 0..6 {
        m.insert(metric_name("r", c, suffix), s.r[c]);
        m.insert(metric_name("eR", c, suffix), s.e_r[c]);
        m.insert(metric_name("eRsingle", c, suffix), s.e_r_single[c]);
    }
    m.insert(format!("frames{suffix}"), s.n as f64);
    m.insert(format!("frames_single_support{suffix}"), s.n_single as f64);
}

fn solver_metrics(m: &mut BTreeMap<String, f64>, d: &DynamicsResult) {
    m.insert("frames_total".into(), d.frames.len() as f64);
    m.insert(
        "frames_with_residuals".into(),
        d.frames_with_residuals as f64,
    );
    m.insert("frames_failed".into(), d.frames_failed as f64);
    m.insert("solver_time_s".into(), d.solver_time_s);
    m.insert("solver_native_solved".into(), d.native_solved as f64);
    m.insert("solver_native_fallbacks".into(), d.native_fallbacks as f64);
    let max_res = d
        .frames
        .iter()
        .map(|f| f.eom_residual_rel)
        .fold(0.0, f64::max);
    m.insert("eom_residual_rel_max".into(), max_res);
    let resid = d
        .frames
        .iter()
        .map(|f| nalgebra::Vector3::from(f.residual_force_n).norm())
        .fold(0.0, f64::max);
    m.insert("residual_force_max_bw".into(), resid / d.body_weight_n);
}

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6}")
    } else {
        String::new()
    }
}

/// CSV artifact: time, per foot predicted and measured Fx … Mz and CoP, activations.
pub fn curves_csv(ctx: &TrialContext, d: &DynamicsResult) -> String {
    let mut s = String::from("time_s");
    for foot in ["right", "left"] {
        for src in ["pred", "meas"] {
            for c in COMPONENTS {
                let _ = write!(s, ",{src}_{}_{foot}", c.to_lowercase());
            }
            let _ = write!(s, ",{src}_cop_x_{foot},{src}_cop_y_{foot}");
        }
    }
    for n in &d.muscle_names {
        let _ = write!(s, ",act_{n}");
    }
    s.push_str(",residual_force_n,eom_residual_rel,solver_status\n");
    for (k, fr) in d.frames.iter().enumerate() {
        let _ = write!(s, "{:.4}", ctx.trial.first_frame_time_s + fr.time_s);
        for foot in 0..2 {
            let p = &fr.feet[foot];
            for v in p.force.iter().chain(&p.moment).chain(&p.cop) {
                let _ = write!(s, ",{}", num(*v));
            }
            match ctx.measured[foot]
                .get(k)
                .and_then(|ms| validate::measured_in_foot_frame(d, k, foot, ms))
            {
                Some(m) => {
                    for v in m.force.iter().chain(&m.moment).chain(&m.cop) {
                        let _ = write!(s, ",{}", num(*v));
                    }
                }
                None => s.push_str(",,,,,,,,"),
            }
        }
        for a in &fr.activation {
            let _ = write!(s, ",{}", num(*a));
        }
        let _ = writeln!(
            s,
            ",{},{},{:?}",
            num(nalgebra::Vector3::from(fr.residual_force_n).norm()),
            num(fr.eom_residual_rel),
            fr.solver.status
        );
    }
    s
}

/// A `validation` job.
pub fn validation_job(ctx: &TrialContext, settings: &PipelineSettings) -> Result<JobOutput> {
    let d = ctx.solve(&ctx.reference.ik.q_filtered, settings)?;
    let mut out = validation_like(ctx, &d)?;
    if !out.metrics.contains_key("r_fz") {
        return Err(Error::Input(format!(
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

/// Side of the foot-posture perturbation (`pipeline.foot_posture_side`).
fn side_suffix(settings: &PipelineSettings) -> (&'static str, usize) {
    match settings.foot_posture_side {
        crate::settings::FootSide::Right => ("r", 0),
        crate::settings::FootSide::Left => ("l", 1),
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
        return validation_like(ctx, &base);
    }
    let get = |n: &str| {
        params.get(n).and_then(Value::as_f64).ok_or_else(|| {
            Error::Input(format!(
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
    let bw_frac = 0.05;
    let mut p: [Vec<f64>; 6] = Default::default();
    let mut r: [Vec<f64>; 6] = Default::default();
    let (mut dap, mut dml, mut ncop) = (0.0, 0.0, 0usize);
    for (fb, fp) in base.frames.iter().zip(&d.frames) {
        let (b, x) = (&fb.feet[foot], &fp.feet[foot]);
        if b.force[2] < bw_frac || !fb.solver.status.ok() || !fp.solver.status.ok() {
            continue;
        }
        for c in 0..3 {
            r[c].push(b.force[c]);
            p[c].push(x.force[c]);
            r[3 + c].push(b.moment[c]);
            p[3 + c].push(x.moment[c]);
        }
        if b.cop.iter().chain(&x.cop).all(|v| v.is_finite()) {
            dap += (x.cop[0] - b.cop[0]) * 1000.0;
            dml += (x.cop[1] - b.cop[1]) * 1000.0;
            ncop += 1;
        }
    }
    if p[0].len() < 10 {
        return Err(Error::Input(format!(
            "{}: the perturbed foot carries ≥ 5 % BW in fewer than 10 frames",
            ctx.trial.source
        )));
    }
    let mut m = BTreeMap::new();
    for c in 0..6 {
        m.insert(metric_name("r", c, ""), validate::pearson(&p[c], &r[c]));
        m.insert(
            metric_name("eR", c, ""),
            validate::relative_rmse(&p[c], &r[c]),
        );
    }
    m.insert("frames".into(), p[0].len() as f64);
    m.insert(
        "cop_dev_ap_mm".into(),
        if ncop > 0 {
            dap / ncop as f64
        } else {
            f64::NAN
        },
    );
    m.insert(
        "cop_dev_ml_mm".into(),
        if ncop > 0 {
            dml / ncop as f64
        } else {
            f64::NAN
        },
    );
    solver_metrics(&mut m, &d);
    Ok(JobOutput {
        metrics: m,
        artifact: Some(curves_csv(ctx, &d).into_bytes()),
    })
}

/// Metrics of a prediction against the measured plates (per foot and mean), solver
/// bookkeeping, and the curves artifact.
fn validation_like(ctx: &TrialContext, d: &DynamicsResult) -> Result<JobOutput> {
    let table = validate::compare(d, [&ctx.measured[0], &ctx.measured[1]]);
    let mut m = BTreeMap::new();
    if let Some(s) = &table.mean {
        insert_stats(&mut m, s, "");
    }
    for (i, suffix) in [(0, "_right"), (1, "_left")] {
        if let Some(s) = &table.per_foot[i] {
            insert_stats(&mut m, s, suffix);
        }
    }
    if let Some(w) = validate::compare_whole_body(d, &ctx.whole_body) {
        for c in 0..3 {
            m.insert(metric_name("r_whole", c, ""), w.r[c]);
            m.insert(metric_name("eR_whole", c, ""), w.e_r[c]);
        }
        m.insert("frames_whole_body".into(), w.n as f64);
    }
    solver_metrics(&mut m, d);
    for (i, suffix) in [(0, "_right"), (1, "_left")] {
        m.insert(
            format!("frames_sole_off_plate{suffix}"),
            ctx.dropped.sole_off_plate[i] as f64,
        );
        m.insert(
            format!("frames_other_foot_on_floor{suffix}"),
            ctx.dropped.other_foot_on_floor[i] as f64,
        );
        let swing = ctx.arms.as_ref().is_some_and(|a| a.sides[i]);
        m.insert(format!("arm_swing{suffix}"), f64::from(u8::from(swing)));
    }
    body_mass_metrics(&mut m, ctx);
    Ok(JobOutput {
        metrics: m,
        artifact: Some(curves_csv(ctx, d).into_bytes()),
    })
}

/// `body_mass_kg` (the dynamics' mass), `body_mass_subject_kg` (study or file) and
/// `body_mass_plates_kg` (what the plates weigh, with the frames used).
fn body_mass_metrics(m: &mut BTreeMap<String, f64>, ctx: &TrialContext) {
    if let Some(v) = ctx.trial.subject.mass_kg {
        m.insert("body_mass_kg".into(), v);
    }
    if let Some(v) = ctx.subject_mass_kg {
        m.insert("body_mass_subject_kg".into(), v);
    }
    if let Some(p) = &ctx.plate_mass {
        m.insert("body_mass_plates_kg".into(), p.mass_kg);
        m.insert("body_mass_plates_first_frame".into(), p.frames.0 as f64);
        m.insert(
            "body_mass_plates_frames".into(),
            (p.frames.1 - p.frames.0) as f64,
        );
        m.insert("body_mass_plates_spread_kg".into(), p.spread_kg);
    }
}

/// Runs one job of any implemented kind.
pub fn run_job(cache: &ContextCache, job: &JobInput) -> Result<JobOutput> {
    let settings = job_settings(&job.spec, &job.params)?;
    let baseline = job
        .params
        .get("baseline")
        .and_then(Value::as_bool)
        .unwrap_or(false);
    match job.kind.as_str() {
        "validation" => {
            let ctx = cache.get(job, &settings)?;
            validation_job(&ctx, &settings)
        }
        "foot_posture" => {
            let ctx = cache.get(job, &settings)?;
            foot_posture_job(&ctx, &settings, &job.params, baseline)
        }
        other => Err(Error::Unsupported(format!(
            "study kind `{other}` needs the IMU simulation and EKF tracking stages, which this worker build does not have yet"
        ))),
    }
}

/// The bundled trial's context with the default settings, built once per test process
/// (shared by the tests of every module that needs the real trial).
#[cfg(test)]
pub(crate) fn bundled_context() -> &'static TrialContext {
    static C: OnceLock<TrialContext> = OnceLock::new();
    C.get_or_init(|| {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../data/gait/overground_pig_fullbody.c3d"
        );
        let bytes = std::fs::read(path).expect("bundled trial");
        TrialContext::build(&bytes, path, &PipelineSettings::default(), None, None)
            .expect("bundled trial context")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The other-foot rule on its own: hide plate 2 (the left foot's plate) from the
    /// assignment, so that in the double stance after left foot strike (frames 94–106)
    /// the left foot stands on "the floor"; every right-foot frame there that the marker
    /// rules would keep must be dropped by the model's contact points, and none of the
    /// right foot's single-stance frames (60–88, left swinging).
    #[test]
    fn other_foot_on_unmeasured_ground_spoils_the_frame() {
        let ctx = bundled_context();
        let (trial, reference) = (&ctx.trial, &ctx.reference);
        let set = MarkerSet::builtin(&PipelineSettings::default().marker_set).unwrap();
        let prepared = trial.prepare_markers(&set, &GapOptions::default()).unwrap();
        let mut feet = trial
            .foot_forces(&set, &prepared, &FootOptions::default())
            .unwrap();
        let plate2 = trial.plates.iter().position(|p| p.number == 2).unwrap();
        for a in &mut feet.assignment[plate2] {
            *a = None;
        }
        let n = trial.n_frames;
        let all_clean = || {
            vec![
                MeasuredFoot {
                    force: [0.0, 0.0, 500.0],
                    cop: [0.0; 3],
                    free_moment: 0.0,
                    clean: true,
                };
                n
            ]
        };
        let mut measured = [all_clean(), all_clean()];
        let grid = measured::ReferenceGrid::new(reference, trial.marker_rate_hz).unwrap();
        let d = measured::clean_rules(&mut measured, trial, &feet, &grid, 0.0);
        let right = &measured[0];
        let kept_in_double = (96..104).filter(|&k| right[k].clean).count();
        assert_eq!(kept_in_double, 0, "{d:?}");
        assert!((60..88).all(|k| right[k].clean), "{d:?}");
        assert!(d.other_foot_on_floor[0] >= 8, "{d:?}");
    }

    /// `body_mass = "force_plates"` rescales the reference instead of rebuilding it: the
    /// same segment masses and inertias as a reference built for that mass, same IK.
    #[test]
    fn rescaled_reference_equals_one_built_for_that_mass() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../data/gait/overground_pig_fullbody.c3d"
        );
        let bytes = std::fs::read(path).unwrap();
        let s = PipelineSettings::default();
        let set = MarkerSet::builtin(&s.marker_set).unwrap();
        let (_, mut a) = check::load_reference(&bytes, path, &set, &s, None, None).unwrap();
        let (_, b) = check::load_reference(&bytes, path, &set, &s, Some(60.0), None).unwrap();
        a.rescale_body_mass(60.0);
        assert!(
            (a.model.total_mass() - 60.0).abs() < 1e-9,
            "{}",
            a.model.total_mass()
        );
        for (x, y) in a.model.inertia.iter().zip(&b.model.inertia) {
            assert!(
                (x.mass - y.mass).abs() < 1e-9 * y.mass.max(1.0),
                "{x:?} {y:?}"
            );
            assert!((x.com - y.com).norm() < 1e-12);
            assert!((x.inertia - y.inertia).norm() < 1e-9 * y.inertia.norm().max(1e-3));
        }
        assert_eq!(a.ik.q_filtered, b.ik.q_filtered);
        assert_eq!(a.anthropometry.body_mass, 60.0);
    }
}
