//! `check-trial`: what a user runs before launching a study on a new trial. Loads the
//! trial, checks it against a marker set, computes the reference kinematics and returns
//! one serializable report (trial, plates, contacts, IK residuals, comparisons with the
//! file's own Vicon outputs) plus the CSV tables users plot. Pure apart from taking the
//! file's bytes.

use serde::Serialize;

use i2s_biomech::assemble::load_reference;
use i2s_biomech::ik::{self, IkReport, Reference};
use i2s_biomech::trial::{self, MarkerSet, ReportOptions, Trial, TrialReport};
use i2s_biomech::{classic_id, measured, model};

use crate::context::TrialContext;
use crate::settings::PipelineSettings;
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
    pub moments: Vec<classic_id::MomentAgreement>,
    /// Whole-body CoM vs the file's `CentreOfMass` with Plug-in-Gait's mass convention
    /// (the `ik` section uses the study's convention, Dumas 2007 by default).
    pub com_plug_in_gait: Option<ComComparison>,
    /// What the force plates weigh by impulse and momentum
    /// ([`measured::plate_mass`]), if the trial has a stretch with every foot on
    /// a plate or in the air.
    pub plate_mass: Option<measured::PlateMass>,
    /// The whole-body reaction the kinematics demand against the plates' sum
    /// ([`measured::kinematics_vs_plates`]): how far any prediction from these
    /// kinematics can agree with the plates.
    pub kinematics_vs_plates: Option<i2s_biomech::dynamics::validate::WholeBodyStats>,
    /// What the trial supports: marker set, trunk, arms, trustworthy metrics.
    pub supports: Supports,
}

/// What a trial supports, for the user to judge a study's metrics.
#[derive(Debug, Clone, Serialize)]
pub struct Supports {
    /// The marker set used.
    pub marker_set: String,
    /// Chosen by `auto` (else given).
    pub marker_set_auto: bool,
    /// What moved the HAT.
    pub trunk: i2s_biomech::model::trunk::TrunkSource,
    /// Arms moved by their markers (`[right, left]`), else rigid in the HAT.
    pub arms_measured: [bool; 2],
    /// GRF/GRM components whose validation these kinematics support.
    pub trustworthy: Vec<String>,
    /// Components to read with care, and why.
    pub caveats: Vec<String>,
}

impl Supports {
    fn of(set: &MarkerSet, auto: bool, ctx: &TrialContext) -> Supports {
        let trunk = ctx.reference.ik.trunk;
        let arms_measured = ctx.arms.as_ref().map_or([false; 2], |a| a.sides);
        let mut trustworthy: Vec<String> = ["fx", "fz", "my"].map(String::from).to_vec();
        let mut caveats = Vec::new();
        if trunk.is_measured() {
            trustworthy.extend(["fy", "mz"].map(String::from));
        } else {
            caveats.push(
                "fy, mx, mz: the trunk is modelled, not measured; its lateral bending \
                 drives the medio-lateral force and the frontal moment (bundled walk, \
                 arms rigid: lower-body markers give Fy r .66, Mx .25, Mz .70 where the \
                 trunk markers give .80, .43, .85): use them for differences between \
                 jobs on the same kinematics rather than as absolute agreement"
                    .to_string(),
            );
        }
        if trunk.is_measured() {
            if arms_measured == [true, true] {
                trustworthy.push("mx".into());
            } else {
                caveats.push(
                    "mx: the arms are rigid in the HAT (no arm markers, or arm_swing = \
                     false); their swing shapes the frontal moment (bundled walk: Mx r \
                     .43 rigid vs .59 with the arms by markers)"
                        .to_string(),
                );
            }
        }
        Supports {
            marker_set: set.name.clone(),
            marker_set_auto: auto,
            trunk,
            arms_measured,
            trustworthy,
            caveats,
        }
    }

    fn to_text(&self) -> String {
        let mut s = format!(
            "what this trial supports:\n  marker set {}{}\n  {}\n  arms: {}\n  GRF/GRM validation trustworthy for: {}\n",
            self.marker_set,
            if self.marker_set_auto {
                " (chosen by marker_set = auto)"
            } else {
                ""
            },
            self.trunk.describe(),
            match self.arms_measured {
                [true, true] => "both moved by their markers".to_string(),
                [false, false] => "rigid in the HAT".to_string(),
                [r, _] => format!(
                    "{} arm by its markers, the other rigid in the HAT",
                    if r { "right" } else { "left" }
                ),
            },
            self.trustworthy.join(", ")
        );
        for c in &self.caveats {
            s.push_str(&format!("  careful with {c}\n"));
        }
        s
    }
}

/// The marker set `choice` names for `bytes`: `auto` (chosen by the trial's markers),
/// a built-in name, or the path of a marker-set file (read here). Also says whether it
/// was chosen by `auto`.
pub fn marker_set_for_check(
    choice: &str,
    bytes: &[u8],
    source: &str,
    settings: &PipelineSettings,
) -> Result<(MarkerSet, bool)> {
    let s = PipelineSettings {
        marker_set: choice.to_string(),
        ..settings.clone()
    };
    crate::settings::MarkerSetChoice::of(choice)
        .map_err(|why| Error::setting("--marker-set", format!("{choice:?}"), why))?;
    let set = s.marker_set_with(
        &|| {
            let trial = Trial::from_c3d_bytes(bytes, source, &s.trial_options())
                .map_err(i2s_biomech::Error::from)?;
            Ok(MarkerSet::auto(&trial).map_err(i2s_biomech::Error::from)?)
        },
        &|path| {
            let text = std::fs::read_to_string(path)
                .map_err(|e| Error::io(std::path::PathBuf::from(path), e))?;
            Ok((path.to_string(), text))
        },
    )?;
    Ok((set, choice == crate::settings::AUTO))
}

/// Whole-body CoM against a reference CoM series.
#[derive(Debug, Clone, Serialize)]
pub struct ComComparison {
    /// Mass convention actually applied (falls back to Dumas without upper-body markers).
    pub convention: model::bsip::MassConvention,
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

/// Runs the whole check on a C3D file's bytes.
pub fn check_trial(
    bytes: &[u8],
    source: &str,
    marker_set: &str,
    settings: &PipelineSettings,
    mass_kg: Option<f64>,
    height_m: Option<f64>,
) -> Result<CheckResult> {
    let (set, auto) = marker_set_for_check(marker_set, bytes, source, settings)?;
    let settings = &PipelineSettings {
        marker_set: crate::settings::AUTO.to_string(),
        ..settings.clone()
    };
    let ctx = TrialContext::build(bytes, source, &set, settings, mass_kg, height_m)?;
    let supports = Supports::of(&set, auto, &ctx);
    let moments = ctx.measured_force_moments()?;
    let plate_mass = ctx.plate_mass;
    let kinematics_vs_plates =
        measured::kinematics_vs_plates(&ctx.reference, ctx.trial.marker_rate_hz, &ctx.whole_body);
    let i2s_biomech::assemble::TrialData {
        trial, reference, ..
    } = ctx.data;
    let opts = ReportOptions {
        gaps: trial::GapOptions {
            max_gap_frames: settings.max_gap_frames,
            ..trial::GapOptions::default()
        },
        ..ReportOptions::default()
    };
    let trial_report = trial::report(&trial, &set, &opts)?;
    let ik_report = ik::ik_report_for_trial(&trial, &reference)
        .map_err(|e| Error::input(format!("{source}: {e}")))?;
    // The CoM once more with Plug-in-Gait's mass convention, comparable with Vicon's.
    let com_plug_in_gait = if ik::vicon_com(&trial).is_some() {
        let pig = PipelineSettings {
            mass_convention: model::bsip::MassConvention::PlugInGait,
            ..settings.clone()
        };
        let (_, r) = load_reference(
            bytes,
            source,
            &set,
            &pig.assemble_settings(),
            mass_kg,
            height_m,
        )?;
        let rep = ik::ik_report_for_trial(&trial, &r)
            .map_err(|e| Error::input(format!("{source}: {e}")))?;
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
            supports,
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
            "\nreference kinematics ({} frames, {:.1} LM iterations/frame; {})\n",
            ik.frames,
            ik.mean_iterations,
            ik.trunk.describe()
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
                if p.spread_kg > measured::MAX_WEIGH_SPREAD * p.mass_kg {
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
        s.push_str(&self.report.supports.to_text());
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
        assert_eq!(pig.convention, model::bsip::MassConvention::PlugInGait);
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
