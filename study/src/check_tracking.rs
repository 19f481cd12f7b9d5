//! `check-tracking`: error-free virtual IMUs with sensor noise on a trial, tracked with
//! the nominal placement, against the marker-based reference — joint-angle RMSE per DoF,
//! the GRF/GRM prediction of the tracked kinematics against the marker-based prediction,
//! the tracker's health and speed. What a user runs before an I2S study on a new trial.

use std::time::Instant;

use serde::Serialize;

use i2s_biomech::dynamics::validate::{self, PredictionAgreement};
pub use i2s_biomech::imu::Configuration;
use i2s_biomech::tracking::pipeline::simulate_and_track;
use i2s_biomech::tracking::TrackHealth;

use crate::context::TrialContext;
use crate::metrics::COMPONENTS;
use crate::settings::PipelineSettings;
use crate::Result;

/// One joint coordinate's errors, degrees.
#[derive(Debug, Clone, Serialize)]
pub struct DofError {
    pub dof: String,
    /// Tracked and filtered (the dynamics' input) against the reference.
    pub rmse_deg: f64,
    /// The tracker's own output (before the downstream filter) against the reference.
    pub rmse_unfiltered_deg: f64,
    /// The sensors' source kinematics through the downstream filter (what a perfect
    /// tracker would give) against the reference: the floor of `rmse_deg`.
    pub filter_floor_deg: f64,
    /// Mean tracked − reference.
    pub mean_offset_deg: f64,
}

/// Everything `check-tracking` prints (`--json` writes exactly this object).
#[derive(Debug, Clone, Serialize)]
pub struct TrackingCheck {
    pub trial: String,
    pub configuration: String,
    pub seed: u64,
    pub sensors: Vec<String>,
    /// The sensors' sample rate, Hz.
    pub imu_rate_hz: f64,
    /// The low-pass of the raw IK that drove the sensors, Hz (0: the filtered reference).
    pub source_cutoff_hz: f64,
    /// How the HAT moved in the track: its sensor, or the trunk model.
    pub trunk: String,
    pub dofs: Vec<DofError>,
    /// The tracked prediction against the marker-based one (mean over feet).
    pub against_markers: PredictionAgreement,
    /// The same for the sensors' source kinematics through the downstream filter, no
    /// tracking (what a perfect tracker would give): the pipeline's floor. With the
    /// sensors driven by the filtered reference (`imu_source_cutoff_hz = 0`) this is the
    /// reference filtered twice.
    pub filter_floor: PredictionAgreement,
    /// The tracked prediction against that of the perfect tracker: the tracker's own
    /// part, both sides filtered alike.
    pub against_filtered_twice: PredictionAgreement,
    /// r against the plates of the marker-based and of the tracked prediction (mean over
    /// feet), when the trial has plates.
    pub plates_r_markers: Option<[f64; 6]>,
    pub plates_r_tracked: Option<[f64; 6]>,
    pub health: TrackHealth,
    pub samples: usize,
    pub simulate_frames_per_s: f64,
    pub track_frames_per_s: f64,
    pub dynamics_frames_per_s: f64,
}

/// The coordinates judged: the pelvis' orientation and height (its horizontal position
/// is unobservable from inertial sensors), hips, knees, ankles, subtalar joints, and the
/// lumbar joint when a sensor tracks the HAT. `pelvis_tz` is in mm, not degrees.
fn judged(name: &str, trunk_tracked: bool) -> bool {
    [
        "pelvis_tilt",
        "pelvis_list",
        "pelvis_rotation",
        "pelvis_tz",
        "hip_",
        "knee_angle_",
        "ankle_angle_",
        "subtalar_angle_",
    ]
    .iter()
    .any(|p| name.starts_with(p))
        || (trunk_tracked && name.starts_with("lumbar_"))
}

/// Runs the check on an assembled trial.
pub fn check_tracking(
    ctx: &TrialContext,
    settings: &PipelineSettings,
    config: Configuration,
    seed: u64,
) -> Result<TrackingCheck> {
    let setup = settings.imu_setup(config);
    let tracked = simulate_and_track(&ctx.data, &setup, &[], seed)?;
    let model = &ctx.reference.model;
    let reference = &ctx.reference.ik.q_filtered;
    let rate = ctx.trial.marker_rate_hz;
    let source = i2s_biomech::tracking::pipeline::sensor_source(&ctx.data, &setup)?;
    let twice = i2s_biomech::ik::filter_coords(&source, settings.filter_cutoff_hz, rate)
        .map_err(|e| crate::Error::input(e.to_string()))?;
    let trunk_tracked = tracked.sensors.iter().any(|s| s == "trunk");
    let unit = |k: usize| {
        if model.coords[k].kind == i2s_biomech::model::JointKind::Slide {
            1000.0
        } else {
            1f64.to_degrees()
        }
    };
    // Rotations are compared modulo a turn (a heading may start a turn apart), as the
    // I2S kinds do.
    let diff = |x: f64, y: f64, k: usize| {
        if model.coords[k].kind == i2s_biomech::model::JointKind::Slide {
            x - y
        } else {
            i2s_biomech::numeric::wrap_angle(x - y)
        }
    };
    let rms = |a: &[Vec<f64>], k: usize| {
        (a.iter()
            .zip(reference)
            .map(|(x, y)| diff(x[k], y[k], k).powi(2))
            .sum::<f64>()
            / reference.len() as f64)
            .sqrt()
            * unit(k)
    };
    let dofs = model
        .coords
        .iter()
        .enumerate()
        .filter(|(_, c)| judged(&c.name, trunk_tracked))
        .map(|(k, c)| DofError {
            dof: c.name.clone(),
            rmse_deg: rms(&tracked.q_filtered, k),
            rmse_unfiltered_deg: rms(&tracked.q, k),
            filter_floor_deg: rms(&twice, k),
            mean_offset_deg: (tracked
                .q_filtered
                .iter()
                .zip(reference)
                .map(|(x, y)| diff(x[k], y[k], k))
                .sum::<f64>()
                / reference.len() as f64)
                * unit(k),
        })
        .collect();
    let base = ctx.undisturbed(settings)?;
    let t0 = Instant::now();
    let d = ctx.solve(&tracked.q_filtered, settings)?;
    let dyn_s = t0.elapsed().as_secs_f64();
    let against_markers = validate::compare_predictions(&base, &d, validate::STANCE_MIN_FZ_BW);
    let twice_pred = ctx.solve(&twice, settings)?;
    let filter_floor =
        validate::compare_predictions(&base, &twice_pred, validate::STANCE_MIN_FZ_BW);
    let against_filtered_twice =
        validate::compare_predictions(&twice_pred, &d, validate::STANCE_MIN_FZ_BW);
    let plates = |r: &i2s_biomech::dynamics::DynamicsResult| {
        validate::compare(r, [&ctx.measured[0], &ctx.measured[1]])
            .mean
            .map(|m| m.r)
    };
    let n = tracked.samples as f64;
    Ok(TrackingCheck {
        trial: ctx.trial.source.clone(),
        configuration: config.name().into(),
        seed,
        sensors: tracked.sensors.clone(),
        imu_rate_hz: setup.rate_at(rate),
        source_cutoff_hz: i2s_biomech::tracking::pipeline::source_cutoff(&setup, rate)?,
        trunk: tracked.trunk.describe().into(),
        dofs,
        against_markers,
        filter_floor,
        against_filtered_twice,
        plates_r_markers: plates(&base),
        plates_r_tracked: plates(&d),
        health: tracked.health.clone(),
        samples: tracked.samples,
        simulate_frames_per_s: n / tracked.simulate_s.max(1e-12),
        track_frames_per_s: n / tracked.track_s.max(1e-12),
        dynamics_frames_per_s: d.frames.len() as f64 / dyn_s.max(1e-12),
    })
}

impl TrackingCheck {
    /// Human-readable text.
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "{}: {} configuration, seed {}, {} sensors ({}) at {} Hz, driven by {}; trunk {}\n",
            self.trial,
            self.configuration,
            self.seed,
            self.sensors.len(),
            self.sensors.join(", "),
            self.imu_rate_hz,
            if self.source_cutoff_hz > 0.0 {
                format!("the raw IK low-passed at {} Hz", self.source_cutoff_hz)
            } else {
                "the filtered reference".into()
            },
            self.trunk
        );
        s.push_str("joint angles against the marker-based reference, deg (pelvis_tz: mm)\n");
        s.push_str(&format!(
            "  {:20} {:>7} {:>10} {:>8} {:>7}\n",
            "dof", "RMSE", "unfiltered", "floor", "offset"
        ));
        for d in &self.dofs {
            s.push_str(&format!(
                "  {:20} {:7.2} {:10.2} {:8.2} {:7.2}\n",
                d.dof, d.rmse_deg, d.rmse_unfiltered_deg, d.filter_floor_deg, d.mean_offset_deg
            ));
        }
        s.push_str(
            "  (floor: the sensors' source through the downstream filter, a perfect tracker)\n",
        );
        if let Some(m) = &self.against_markers.mean {
            s.push_str(&format!(
                "GRF/GRM of the tracked kinematics against the marker-based prediction ({} foot-frames)\n",
                m.n
            ));
            let head: Vec<String> = COMPONENTS.iter().map(|c| format!("{c:>7}")).collect();
            s.push_str(&format!("  {:8}{}\n", "", head.join("")));
            let row = |v: &[f64; 6]| v.iter().map(|x| format!("{x:7.3}")).collect::<String>();
            s.push_str(&format!("  {:8}{}\n", "r", row(&m.r)));
            s.push_str(&format!(
                "  {:8}{}\n",
                "δr",
                row(&std::array::from_fn(|c| 1.0 - m.r[c]))
            ));
            s.push_str(&format!("  {:8}{}\n", "e_R", row(&m.e_r)));
            for (label, agreement) in [
                ("floor", &self.filter_floor),
                ("own", &self.against_filtered_twice),
            ] {
                if let Some(a) = &agreement.mean {
                    let dr = std::array::from_fn(|c| 1.0 - a.r[c]);
                    s.push_str(&format!("  {:8}{}\n", format!("{label} δr"), row(&dr)));
                    s.push_str(&format!("  {:8}{}\n", format!("{label} e_R"), row(&a.e_r)));
                }
            }
            if let (Some(a), Some(b)) = (self.plates_r_markers, self.plates_r_tracked) {
                s.push_str(&format!("  {:8}{}\n", "r plates", row(&a)));
                s.push_str(&format!("  {:8}{}\n", "tracked", row(&b)));
            }
        } else {
            s.push_str("GRF/GRM: fewer than 10 stance frames to compare\n");
        }
        let h = &self.health;
        s.push_str(&format!(
            "health: {}; NIS inertial {:.2}, heading {:.2}, contact {:.2}; contact samples right {}, left {}; below floor {}\n",
            if h.diverged {
                format!("DIVERGED ({})", h.reason.clone().unwrap_or_default())
            } else {
                "ok".into()
            },
            h.nis_inertial,
            h.nis_heading,
            h.nis_contact,
            h.contact_samples[0],
            h.contact_samples[1],
            h.below_floor_samples.len()
        ));
        s.push_str(&format!(
            "speed: simulation {:.0} frames/s, tracking {:.0} frames/s, dynamics {:.0} frames/s ({} samples, one core)\n",
            self.simulate_frames_per_s, self.track_frames_per_s, self.dynamics_frames_per_s, self.samples
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const C3D: &[u8] = include_bytes!("../../data/gait/overground_pig_fullbody.c3d");

    /// Error-free placement on the bundled walk (issue 12, must-show 2): the tracked
    /// prediction against the marker-based one agrees to δr < .01 on Fx, Fz and My and
    /// < .03 on the others (measured .001 .019 .001 .027 .002 .009, anterior, seed 1).
    /// With the sensors driven by the filtered reference, the track is low-passed twice
    /// and Mx misses by far (measured δr .111, of which the floor .063).
    #[test]
    fn error_free_track_predicts_what_the_markers_do() {
        let settings = PipelineSettings::default();
        let set = i2s_biomech::trial::MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let ctx = TrialContext::build(C3D, "bundled.c3d", &set, &settings, None, None).unwrap();
        let c = check_tracking(&ctx, &settings, Configuration::Anterior, 1).unwrap();
        let all = c.against_markers.mean.as_ref().unwrap();
        let own = c.against_filtered_twice.mean.as_ref().unwrap();
        println!("all r {:?}\nown r {:?}", all.r, own.r);
        for (k, (c, r)) in COMPONENTS.iter().zip(all.r).enumerate() {
            let lim = if [0, 2, 4].contains(&k) { 0.01 } else { 0.03 };
            let dr = 1.0 - r;
            assert!(dr < lim, "{c}: δr {dr:.3} (≥ {lim})");
        }
        assert!(!c.health.diverged);
        let twice = PipelineSettings {
            imu_source_cutoff_hz: 0.0,
            ..PipelineSettings::default()
        };
        let c0 = check_tracking(&ctx, &twice, Configuration::Anterior, 1).unwrap();
        let dr = |a: &PredictionAgreement| 1.0 - a.mean.as_ref().unwrap().r[3];
        println!(
            "filtered twice: Mx δr {:.3}, floor {:.3}",
            dr(&c0.against_markers),
            dr(&c0.filter_floor)
        );
        assert!(dr(&c0.against_markers) > 0.05 && dr(&c0.filter_floor) > 0.04);
        assert!(!c.health.diverged);
    }
}
