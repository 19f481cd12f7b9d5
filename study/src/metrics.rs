//! Metric names and the metric groups the kinds write, and the per-job curves artifact.
//!
//! Names: `r_<c>` and `eR_<c>` for the components `fx fy fz mx my mz` (mean over feet;
//! `_right`/`_left` per foot), `eRsingle_<c>` (the single-support part of e_R),
//! `r_whole_<c>`/`eR_whole_<c>` (the feet's sum against the plates' sum), and the
//! solver's bookkeeping below.

use std::collections::BTreeMap;

use i2s_biomech::dynamics::validate::{self, ComponentStats};
use i2s_biomech::dynamics::DynamicsResult;

use crate::context::TrialContext;
use crate::job::JobOutput;

pub use i2s_biomech::dynamics::validate::{component_label, component_name, COMPONENTS};
/// Suffixes of the per-foot metrics, `[right, left]`.
pub const FOOT_SUFFIXES: [&str; 2] = ["_right", "_left"];

/// Pearson r of the vertical force (mean over feet).
pub const R_FZ: &str = "r_fz";
/// Frames of the run.
pub const FRAMES_TOTAL: &str = "frames_total";
/// Frames that needed the pelvis residual actuators.
pub const FRAMES_WITH_RESIDUALS: &str = "frames_with_residuals";
/// Frames whose recruitment failed.
pub const FRAMES_FAILED: &str = "frames_failed";
/// Mean signed CoP deviation from the reference prediction, antero-posterior and
/// medio-lateral, mm (foot posture, I2S).
pub const COP_DEV_AP_MM: &str = "cop_dev_ap_mm";
pub const COP_DEV_ML_MM: &str = "cop_dev_ml_mm";
/// Mean absolute CoP deviation, mm.
pub const COP_DEV_ABS_AP_MM: &str = "cop_dev_abs_ap_mm";
pub const COP_DEV_ABS_ML_MM: &str = "cop_dev_abs_ml_mm";

/// The CoP deviation metrics (NaN without a frame to compare).
pub fn insert_cop(m: &mut BTreeMap<String, f64>, d: Option<validate::CopDeviation>) {
    let v = |f: fn(&validate::CopDeviation) -> f64| d.as_ref().map_or(f64::NAN, f);
    m.insert(COP_DEV_AP_MM.into(), v(|d| d.shift_ap_mm));
    m.insert(COP_DEV_ML_MM.into(), v(|d| d.shift_ml_mm));
    m.insert(COP_DEV_ABS_AP_MM.into(), v(|d| d.abs_ap_mm));
    m.insert(COP_DEV_ABS_ML_MM.into(), v(|d| d.abs_ml_mm));
}

/// Mean absolute CoP deviations over the frames both predictions balance without the
/// residual actuators (where contact forces alone place the CoP), mm.
pub const COP_DEV_ABS_AP_MM_FREE: &str = "cop_dev_abs_ap_mm_free";
pub const COP_DEV_ABS_ML_MM_FREE: &str = "cop_dev_abs_ml_mm_free";

/// `<prefix>_<component c><suffix>`, e.g. `r_fz_right`.
pub fn name(prefix: &str, c: usize, suffix: &str) -> String {
    format!("{prefix}_{}{suffix}", COMPONENTS[c])
}

/// r, e_R and the single-support part of e_R per component, and the frame counts.
pub fn insert_stats(m: &mut BTreeMap<String, f64>, s: &ComponentStats, suffix: &str) {
    for c in 0..6 {
        m.insert(name("r", c, suffix), s.r[c]);
        m.insert(name("eR", c, suffix), s.e_r[c]);
        m.insert(name("eRsingle", c, suffix), s.e_r_single[c]);
    }
    m.insert(format!("frames{suffix}"), s.n as f64);
    m.insert(format!("frames_single_support{suffix}"), s.n_single as f64);
}

/// The solver's bookkeeping of a run.
/// Residual force (fraction of body weight) above which a frame counts as carried by the
/// residual actuators ([`FRAMES_RESIDUAL_FORCE`]).
pub const RESIDUAL_FORCE_BW: f64 = 0.05;

/// Frames whose pelvis residual force exceeds [`RESIDUAL_FORCE_BW`]: the residual
/// actuators carry part of the body, not only a moment ([`FRAMES_WITH_RESIDUALS`] counts
/// every frame that needed them).
pub const FRAMES_RESIDUAL_FORCE: &str = "frames_residual_force";

/// Frames that needed the residual actuators where the reference prediction did not
/// (frame by frame; [`i2s_biomech::dynamics::validate::NewResiduals`]).
pub const FRAMES_NEW_RESIDUAL: &str = "frames_new_residual";

/// Of [`FRAMES_NEW_RESIDUAL`], the frames no forces at the loaded feet's grid points
/// balance, whatever their strength and speed
/// ([`i2s_biomech::dynamics::validate::off_soles`]).
pub const FRAMES_NEW_RESIDUAL_OFF_SOLE: &str = "frames_new_residual_off_sole";

/// The largest CoP distance (mm) of those frames from what the soles can produce.
pub const NEW_RESIDUAL_OFF_SOLE_MAX_MM: &str = "new_residual_off_sole_max_mm";

pub fn solver_metrics(m: &mut BTreeMap<String, f64>, d: &DynamicsResult) {
    m.insert(FRAMES_TOTAL.into(), d.frames.len() as f64);
    m.insert(FRAMES_WITH_RESIDUALS.into(), d.frames_with_residuals as f64);
    m.insert(FRAMES_FAILED.into(), d.frames_failed as f64);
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
    let carried = d
        .frames
        .iter()
        .filter(|f| {
            nalgebra::Vector3::from(f.residual_force_n).norm() > RESIDUAL_FORCE_BW * d.body_weight_n
        })
        .count();
    m.insert(FRAMES_RESIDUAL_FORCE.into(), carried as f64);
}

/// A number as the artifact writes it (empty when not finite).
fn num(v: f64) -> String {
    i2s_biomech::table::num(v, 6)
}

/// CSV artifact: time, per foot predicted and measured Fx … Mz and CoP, activations,
/// residual force, equation-of-motion residual and solver status per frame.
pub fn curves_csv(ctx: &TrialContext, d: &DynamicsResult) -> Vec<u8> {
    let mut head = vec!["time_s".to_string()];
    for foot in ["right", "left"] {
        for src in ["pred", "meas"] {
            for c in COMPONENTS {
                head.push(format!("{src}_{c}_{foot}"));
            }
            head.push(format!("{src}_cop_x_{foot}"));
            head.push(format!("{src}_cop_y_{foot}"));
        }
    }
    head.extend(d.muscle_names.iter().map(|n| format!("act_{n}")));
    head.extend(["residual_force_n", "eom_residual_rel", "solver_status"].map(String::from));
    let rows = d.frames.iter().enumerate().map(|(k, fr)| {
        let mut rec = vec![format!("{:.4}", ctx.trial.first_frame_time_s + fr.time_s)];
        for foot in 0..2 {
            let p = &fr.feet[foot];
            rec.extend(
                p.force
                    .iter()
                    .chain(&p.moment)
                    .chain(&p.cop)
                    .map(|v| num(*v)),
            );
            match ctx.measured[foot]
                .get(k)
                .and_then(|ms| validate::measured_in_foot_frame(d, k, foot, ms))
            {
                Some(m) => rec.extend(
                    m.force
                        .iter()
                        .chain(&m.moment)
                        .chain(&m.cop)
                        .map(|v| num(*v)),
                ),
                None => rec.extend(std::iter::repeat_n(String::new(), 8)),
            }
        }
        rec.extend(fr.activation.iter().map(|a| num(*a)));
        rec.push(num(nalgebra::Vector3::from(fr.residual_force_n).norm()));
        rec.push(num(fr.eom_residual_rel));
        rec.push(format!("{:?}", fr.solver.status));
        rec
    });
    i2s_biomech::table::write_csv(&head, rows).into_bytes()
}

/// Metrics of a prediction against the measured plates (per foot and mean, the
/// whole-body comparison), solver bookkeeping, the clean-frame rules' counts, arm swing,
/// body mass, and the curves artifact.
pub fn against_plates(ctx: &TrialContext, d: &DynamicsResult) -> JobOutput {
    let table = validate::compare(d, [&ctx.measured[0], &ctx.measured[1]]);
    let mut m = BTreeMap::new();
    if let Some(s) = &table.mean {
        insert_stats(&mut m, s, "");
    }
    for (i, suffix) in FOOT_SUFFIXES.into_iter().enumerate() {
        if let Some(s) = &table.per_foot[i] {
            insert_stats(&mut m, s, suffix);
        }
    }
    if let Some(w) = validate::compare_whole_body(d, &ctx.whole_body) {
        for c in 0..3 {
            m.insert(name("r_whole", c, ""), w.r[c]);
            m.insert(name("eR_whole", c, ""), w.e_r[c]);
        }
        m.insert("frames_whole_body".into(), w.n as f64);
    }
    solver_metrics(&mut m, d);
    for (i, suffix) in FOOT_SUFFIXES.into_iter().enumerate() {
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
    JobOutput {
        metrics: m,
        artifact: Some(curves_csv(ctx, d)),
    }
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
