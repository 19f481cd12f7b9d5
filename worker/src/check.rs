//! `check-trial`: what a user runs before launching a study on a new trial. Loads the
//! trial, checks it against a marker set, computes the reference kinematics and returns
//! one serializable report (trial, plates, contacts, IK residuals, comparisons with the
//! file's own Vicon outputs) plus the CSV tables users plot. Pure apart from taking the
//! file's bytes.

use serde::Serialize;

use crate::ik::{self, IkReport, Reference};
use crate::model::Model;
use crate::settings::PipelineSettings;
use crate::trial::{self, MarkerSet, ReportOptions, Trial, TrialOptions, TrialReport};
use crate::{Error, Result};

/// Everything `check-trial` prints (`--json` writes exactly this object).
#[derive(Debug, Clone, Serialize)]
pub struct CheckReport {
    /// Trial, markers, plates, contacts vs events, per-foot GRF vs Vicon.
    pub trial: TrialReport,
    /// Reference kinematics: residuals, angles and CoM vs Vicon, scaling.
    pub ik: IkReport,
    /// Classic inverse dynamics with the measured reactions: sagittal hip, knee and
    /// ankle moments vs the file's Plug-in-Gait moments (plate frames).
    pub moments: Vec<crate::classic_id::MomentAgreement>,
    /// Whole-body CoM vs the file's `CentreOfMass` with Plug-in-Gait's mass convention
    /// (the `ik` section uses the study's convention, Dumas 2007 by default).
    pub com_plug_in_gait: Option<ComComparison>,
    /// What the force plates weigh by impulse and momentum
    /// ([`crate::measured::plate_mass`]), if the trial has a stretch with every foot on
    /// a plate or in the air.
    pub plate_mass: Option<crate::measured::PlateMass>,
    /// The whole-body reaction the kinematics demand against the plates' sum
    /// ([`crate::measured::kinematics_vs_plates`]): how far any prediction from these
    /// kinematics can agree with the plates.
    pub kinematics_vs_plates: Option<crate::dynamics::validate::WholeBodyStats>,
}

/// Whole-body CoM against a reference CoM series.
#[derive(Debug, Clone, Serialize)]
pub struct ComComparison {
    /// Mass convention actually applied (falls back to Dumas without upper-body markers).
    pub convention: crate::model::bsip::MassConvention,
    /// RMSE, m.
    pub rmse_m: Option<f64>,
    /// Per-axis RMSE (lab x, y, z), m.
    pub rmse_xyz_m: Option<[f64; 3]>,
}

/// The report plus the data behind it.
pub struct CheckResult {
    pub report: CheckReport,
    pub trial: Trial,
    pub reference: Reference,
}

/// Trial options from pipeline settings and subject overrides.
pub fn trial_options(
    settings: &PipelineSettings,
    mass_kg: Option<f64>,
    height_m: Option<f64>,
) -> TrialOptions {
    let mut o = TrialOptions {
        mass_kg,
        height_m,
        ..TrialOptions::default()
    };
    o.plate.loaded_threshold_n = settings.plate_threshold_n;
    o.vertical_axis = settings.vertical_axis;
    o.plate.lowpass_hz = settings.plate_lowpass_hz;
    o
}

/// IK settings from pipeline settings.
pub fn ik_settings(settings: &PipelineSettings) -> ik::IkSettings {
    ik::IkSettings {
        foot_weight: settings.foot_marker_weight,
        offset_iterations: if settings.optimise_marker_offsets {
            3
        } else {
            0
        },
        filter_cutoff_hz: settings.filter_cutoff_hz,
        mass_convention: settings.mass_convention,
        ..ik::IkSettings::default()
    }
}

/// Ground-plane and foot-marker plane corrections of the gap-filled markers before IK
/// (thesis §3.2.4), as enabled in `settings`:
/// - ground: the per-marker-centred SVD plane of the foot markers' contact candidates
///   ([`trial::estimate_ground`] with `centre_per_marker`; heel and toe markers sit at
///   different heights above the sole, so pooling them would tilt the normal) is levelled
///   by rotating the whole marker volume about the candidates' centroid. The vertical
///   offset is kept: the force plates (and the contact model's ground `z = 0`) stay
///   where the lab calibration puts them; only the slope of the marker volume goes.
/// - foot-marker plane: each foot's contact markers are moved by constant foot-fixed
///   offsets onto `z = 0` in its flat-foot frames
///   ([`trial::PreparedMarkers::correct_foot_marker_planes`]).
///
/// Returns whether the foot-marker plane correction was applied (then the model's heel
/// and toe registration points go onto the sole,
/// [`crate::model::registration::RegistrationOptions::foot_points_on_sole`]).
pub fn correct_markers(
    prepared: &mut trial::PreparedMarkers,
    set: &MarkerSet,
    rate_hz: f64,
    settings: &PipelineSettings,
) -> (bool, Option<trial::ground::GroundCorrection>) {
    let opts = trial::GroundOptions {
        centre_per_marker: true,
        ..trial::GroundOptions::default()
    };
    let mut applied = None;
    if settings.ground_correction {
        let tracks: Vec<&[[f64; 3]]> = set
            .all_foot_markers()
            .iter()
            .filter_map(|m| prepared.track(m).map(|t| t.positions.as_slice()))
            .collect();
        if let Some(mut g) = trial::ground::estimate_ground(&tracks, rate_hz, &opts) {
            // Rotate about the centroid: t = c − R c.
            let c = g.centroid;
            let rc = g.apply_vector(c);
            g.translation = [c[0] - rc[0], c[1] - rc[1], c[2] - rc[2]];
            prepared.apply_ground(&g);
            applied = Some(g);
        }
    }
    let on_sole = settings.foot_marker_plane_correction
        && prepared
            .correct_foot_marker_planes(set, rate_hz, opts.max_speed_m_s)
            .is_ok();
    (on_sole, applied)
}

/// Loads a trial and builds its reference kinematics: gap filling per the marker set
/// (a required marker missing too long is an error naming marker and frames), subject
/// anthropometry from PROCESSING (knee/ankle widths when present), scaling, IK, filter.
pub fn load_reference(
    bytes: &[u8],
    source: &str,
    set: &MarkerSet,
    settings: &PipelineSettings,
    mass_kg: Option<f64>,
    height_m: Option<f64>,
) -> Result<(Trial, Reference)> {
    settings.validate()?;
    let opts = trial_options(settings, mass_kg, height_m);
    let mut trial = Trial::from_c3d_bytes(bytes, source, &opts)?;
    let gaps = trial::GapOptions {
        max_gap_frames: settings.max_gap_frames,
        ..trial::GapOptions::default()
    };
    if settings.trim_to_markers {
        let (a, b) = trial.usable_frames(set, &gaps).ok_or_else(|| {
            Error::Input(format!(
                "{source}: no frame has every required marker of {}",
                set.name
            ))
        })?;
        trial.trim(a, b);
    }
    let mut prepared = trial.prepare_markers(set, &gaps)?;
    let (on_sole, ground) = correct_markers(&mut prepared, set, trial.marker_rate_hz, settings);
    let mut filled = trial.clone();
    // The set's markers gap-filled (and corrected); the trial's other markers (head,
    // arms: they place the HAT's mass and move the prescribed arms) with the same ground
    // correction, not gap-filled.
    let extra: Vec<trial::MarkerTrack> = trial
        .markers
        .iter()
        .filter(|m| !prepared.tracks.iter().any(|p| p.name == m.name))
        .map(|m| trial::MarkerTrack {
            name: m.name.clone(),
            positions: match &ground {
                Some(g) => g.apply_track(&m.positions),
                None => m.positions.clone(),
            },
        })
        .collect();
    filled.markers = prepared.tracks.clone();
    filled.markers.extend(extra.iter().cloned());
    let params = trial::c3d::ParamTable::parse(bytes).ok();
    let mut anthro = ik::anthropometry_from_trial(&trial, params.as_ref());
    if anthro.body_mass.is_nan()
        || anthro.body_mass <= 0.0
        || anthro.stature.is_nan()
        || anthro.stature <= 0.0
    {
        return Err(Error::Input(format!(
            "{source}: subject mass and height are needed (PROCESSING:Bodymass/Height, or [subject] mass_kg/height_m in the study)"
        )));
    }
    if let Some(m) = mass_kg {
        anthro.body_mass = m;
    }
    if let Some(h) = height_m {
        anthro.stature = h;
    }
    let mut iks = ik_settings(settings);
    iks.registration.foot_points_on_sole = on_sole;
    let reference = ik::reference_from_trial_with(&Model::myoleg(), &filled, set, &anthro, &iks)
        .map_err(|e| Error::Input(format!("{source}: reference kinematics: {e}")))?;
    let mut reference = reference;
    reference.upper_markers = extra;
    if settings.sole_from_stance {
        for (k, side) in [trial::Side::Right, trial::Side::Left]
            .into_iter()
            .enumerate()
        {
            let tracks: Vec<&[[f64; 3]]> = set
                .foot_markers(side)
                .iter()
                .filter_map(|m| prepared.track(m).map(|t| t.positions.as_slice()))
                .collect();
            let frames = trial::ground::flat_foot_frames(
                &tracks,
                trial.marker_rate_hz,
                trial::GroundOptions::default().max_speed_m_s,
            );
            if let Some(h) = stance_sole_height(&reference, k, &frames) {
                reference.model.sole_offset_m[k] =
                    h.clamp(-settings.max_sole_offset_m, settings.max_sole_offset_m);
            }
        }
    }
    Ok((trial, reference))
}

/// Median over `frames` of the mean height of foot `k`'s contact grid (25 points) in the
/// filtered reference kinematics; `None` without frames.
fn stance_sole_height(reference: &Reference, k: usize, frames: &[usize]) -> Option<f64> {
    use crate::dynamics::contact::ContactSet;
    let model = &reference.model;
    let set = ContactSet::myoleg(model, 25).ok()?;
    let q = &reference.ik.q_filtered;
    let mut h: Vec<f64> = frames
        .iter()
        .filter_map(|&f| q.get(f))
        .map(|qf| {
            let poses = model.forward(qf);
            let pts: Vec<f64> = (25 * k..25 * (k + 1))
                .map(|i| set.world(model, &poses, i).z)
                .collect();
            pts.iter().sum::<f64>() / pts.len() as f64
        })
        .filter(|v| v.is_finite())
        .collect();
    if h.is_empty() {
        return None;
    }
    h.sort_by(f64::total_cmp);
    Some(h[h.len() / 2])
}

/// Runs the whole check on a C3D file's bytes.
pub fn check_trial(
    bytes: &[u8],
    source: &str,
    marker_set: &str,
    settings: &PipelineSettings,
    mass_kg: Option<f64>,
    height_m: Option<f64>,
) -> Result<CheckResult> {
    let set = MarkerSet::builtin(marker_set)?;
    let settings = &PipelineSettings {
        marker_set: marker_set.to_string(),
        ..settings.clone()
    };
    let ctx = crate::pipeline::TrialContext::build(bytes, source, settings, mass_kg, height_m)?;
    let moments = ctx.measured_force_moments()?;
    let plate_mass = ctx.plate_mass;
    let kinematics_vs_plates = crate::measured::kinematics_vs_plates(
        &ctx.reference,
        ctx.trial.marker_rate_hz,
        &ctx.whole_body,
    );
    let crate::pipeline::TrialContext {
        trial, reference, ..
    } = ctx;
    let opts = ReportOptions {
        gaps: trial::GapOptions {
            max_gap_frames: settings.max_gap_frames,
            ..trial::GapOptions::default()
        },
        ..ReportOptions::default()
    };
    let trial_report = trial::report(&trial, &set, &opts)?;
    let ik_report = ik::ik_report_for_trial(&trial, &reference)
        .map_err(|e| Error::Input(format!("{source}: {e}")))?;
    // The CoM once more with Plug-in-Gait's mass convention, comparable with Vicon's.
    let com_plug_in_gait = if ik::vicon_com(&trial).is_some() {
        let pig = PipelineSettings {
            mass_convention: crate::model::bsip::MassConvention::PlugInGait,
            ..settings.clone()
        };
        let (_, r) = load_reference(bytes, source, &set, &pig, mass_kg, height_m)?;
        let rep = ik::ik_report_for_trial(&trial, &r)
            .map_err(|e| Error::Input(format!("{source}: {e}")))?;
        Some(ComComparison {
            convention: r.scale.mass_convention,
            rmse_m: rep.com_rmse_m,
            rmse_xyz_m: rep.com_rmse_xyz_m,
        })
    } else {
        None
    };
    Ok(CheckResult {
        report: CheckReport {
            trial: trial_report,
            ik: ik_report,
            moments,
            com_plug_in_gait,
            plate_mass,
            kinematics_vs_plates,
        },
        trial,
        reference,
    })
}

impl CheckResult {
    /// Human-readable text: the trial report, then the IK summary.
    pub fn to_text(&self) -> String {
        let mut s = self.report.trial.to_text();
        let ik = &self.report.ik;
        s.push_str(&format!(
            "\nreference kinematics ({} frames, {:.1} LM iterations/frame{})\n",
            ik.frames,
            ik.mean_iterations,
            if ik.hat_rigid {
                ", HAT rigid with pelvis"
            } else {
                ""
            }
        ));
        s.push_str(&format!(
            "  marker residual per-frame RMS: mean {:.2} cm, median {:.2} cm, max {:.2} cm\n",
            ik.residuals.mean_rms * 100.0,
            ik.residuals.median_rms * 100.0,
            ik.residuals.max_rms * 100.0
        ));
        let mut worst = ik.residuals.per_marker_mean.clone();
        worst.sort_by(|a, b| b.1.total_cmp(&a.1));
        let list: Vec<String> = worst
            .iter()
            .take(5)
            .map(|(n, v)| format!("{n} {:.1} mm", v * 1000.0))
            .collect();
        s.push_str(&format!(
            "  largest mean marker residuals: {}\n",
            list.join(", ")
        ));
        if !ik.joints.is_empty() {
            s.push_str("  sagittal angles vs the file's Vicon outputs (r, RMSE after removing the mean offset, offset):\n");
            for j in &ik.joints {
                s.push_str(&format!(
                    "    {:<16} vs {:<16} r {:.3}  RMSE {:.2}°  offset {:+.1}°\n",
                    j.coordinate, j.reference, j.pearson_r, j.rmse_centered_deg, j.mean_offset_deg
                ));
            }
        }
        if let (Some(c), Some(xyz)) = (ik.com_rmse_m, ik.com_rmse_xyz_m) {
            s.push_str(&format!(
                "  whole-body CoM vs CentreOfMass: RMSE {:.1} cm (x {:.1}, y {:.1}, z {:.1} cm)\n",
                c * 100.0,
                xyz[0] * 100.0,
                xyz[1] * 100.0,
                xyz[2] * 100.0
            ));
        }
        if let Some(c) = &self.report.com_plug_in_gait {
            if let (Some(r), Some(xyz)) = (c.rmse_m, c.rmse_xyz_m) {
                s.push_str(&format!(
                    "  whole-body CoM vs CentreOfMass with the {:?} mass convention: RMSE {:.1} cm (x {:.1}, y {:.1}, z {:.1} cm)\n",
                    c.convention,
                    r * 100.0,
                    xyz[0] * 100.0,
                    xyz[1] * 100.0,
                    xyz[2] * 100.0
                ));
            }
        }
        if let Some(k) = &self.report.kinematics_vs_plates {
            s.push_str(&format!(
                "  whole-body reaction the kinematics demand, m(a_CoM − g) (arms rigid in the HAT), vs the plates' sum ({} frames with the whole reaction on plates): r Fx {:.3} Fy {:.3} Fz {:.3}, e_R {:.3} {:.3} {:.3} — about what the feet of any prediction from these kinematics sum to (a study moves the arms by their markers and may use the plates' mass)\n",
                k.n, k.r[0], k.r[1], k.r[2], k.e_r[0], k.e_r[1], k.e_r[2]
            ));
        }
        match &self.report.plate_mass {
            Some(p) => s.push_str(&format!(
                "  body mass the plates weigh (impulse–momentum, frames {}–{}): {:.1} kg (10–90 % spread {:.1} kg{}) vs {} recorded\n",
                p.frames.0,
                p.frames.1,
                p.mass_kg,
                p.spread_kg,
                if p.spread_kg > crate::measured::MAX_WEIGH_SPREAD * p.mass_kg {
                    ": inconsistent plates, not usable as the body mass"
                } else {
                    ""
                },
                self.report
                    .trial
                    .subject
                    .mass_kg
                    .map_or("none".to_string(), |m| format!("{m:.1} kg"))
            )),
            None => s.push_str(
                "  body mass the plates weigh: n/a (no 0.5 s with every foot on a plate or in the air)\n",
            ),
        }
        if !self.report.moments.is_empty() {
            s.push_str("  joint moments from the measured forces vs the file's Plug-in-Gait moments (frames with the foot alone on a plate):\n");
            for m in &self.report.moments {
                s.push_str(&format!(
                    "    {:<16} vs {:<17} r {:.3}  RMSE {:.3} N·m/kg  (peak {:.3} N·m/kg, {} frames)\n",
                    m.coordinate, m.reference, m.pearson_r, m.rmse_nm_per_kg, m.peak_reference_nm_per_kg, m.frames
                ));
            }
        }
        if !s.ends_with('\n') {
            s.push('\n');
        }
        s
    }

    /// The CSV files of `--out`: (file name, contents).
    pub fn csv_files(&self) -> Vec<(String, String)> {
        vec![
            (
                "kinematics.csv".into(),
                ik::kinematics_csv(&self.reference.model, &self.reference.ik, true),
            ),
            (
                "kinematics_unfiltered.csv".into(),
                ik::kinematics_csv(&self.reference.model, &self.reference.ik, false),
            ),
            (
                "marker_residuals.csv".into(),
                ik::residuals_csv(&self.reference.ik),
            ),
            (
                "plates.csv".into(),
                trial::plate_csv(
                    &self.trial.plate_series(),
                    self.trial.marker_rate_hz,
                    self.trial.first_frame,
                ),
            ),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const C3D: &[u8] = include_bytes!("../../data/gait/overground_pig_fullbody.c3d");

    #[test]
    fn bundled_trial_check_meets_the_issue_targets() {
        let r = check_trial(
            C3D,
            "overground_pig_fullbody.c3d",
            "plug_in_gait_full_body",
            &PipelineSettings::default(),
            None,
            None,
        )
        .unwrap();
        let ik = &r.report.ik;
        assert!(
            ik.residuals.mean_rms < 0.015 && ik.residuals.max_rms < 0.03,
            "{:?}",
            ik.residuals.mean_rms
        );
        assert_eq!(ik.joints.len(), 6);
        for j in &ik.joints {
            let r_min = if j.coordinate.starts_with("ankle") {
                0.90
            } else {
                0.95
            };
            assert!(j.pearson_r >= r_min, "{} r {}", j.coordinate, j.pearson_r);
            assert!(
                j.rmse_centered_deg <= 5.0,
                "{} rmse {}",
                j.coordinate,
                j.rmse_centered_deg
            );
        }
        let text = r.to_text();
        assert!(
            text.contains("marker residual") && text.contains("knee_angle_r"),
            "{text}"
        );
        // Issue target: CoM vs CentreOfMass ≤ 2 cm, met with Plug-in-Gait's mass convention.
        let pig = r
            .report
            .com_plug_in_gait
            .as_ref()
            .expect("file has CentreOfMass");
        assert_eq!(
            pig.convention,
            crate::model::bsip::MassConvention::PlugInGait
        );
        assert!(pig.rmse_m.unwrap() <= 0.02, "{:?}", pig.rmse_m);
        let json = serde_json::to_value(&r.report).unwrap();
        assert!(
            json["trial"]["plates"].is_array() && json["ik"]["residuals"]["mean_rms"].is_number()
        );
        // Kinematics against plates, before any prediction (measured on this walk:
        // 104 frames, r .951 .956 .832): horizontal forces agree well, the vertical less
        // (the heel-strike peaks the 5 Hz kinematics smooth away).
        let k = r
            .report
            .kinematics_vs_plates
            .as_ref()
            .expect("whole-body frames");
        assert!(k.n >= 90, "{k:?}");
        assert!(k.r[0] > 0.93 && k.r[1] > 0.93 && k.r[2] > 0.8, "{k:?}");
        assert!(json["kinematics_vs_plates"]["e_r"].is_array());
        for (name, csv) in r.csv_files() {
            let mut lines = csv.lines();
            let header = lines.next().unwrap();
            assert!(
                header.starts_with("time") || header.contains("frame"),
                "{name}: {header}"
            );
            assert!(lines.count() >= 300, "{name} rows");
        }
    }

    #[test]
    fn unknown_marker_set_and_truncated_file_are_clear_errors() {
        let e = check_trial(
            C3D,
            "t.c3d",
            "no_such_set",
            &PipelineSettings::default(),
            None,
            None,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("no_such_set"), "{e}");
        let e = check_trial(
            &C3D[..C3D.len() / 2],
            "half.c3d",
            "plug_in_gait_full_body",
            &PipelineSettings::default(),
            None,
            None,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("half.c3d"), "{e}");
    }
}
