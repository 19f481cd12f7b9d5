//! Comparison of the reference kinematics with the file's own Vicon outputs (joint
//! angles, whole-body CoM), the IK report and its CSV tables.

use serde::Serialize;

use super::reference::*;
use super::solver::*;
use crate::model::scaling::ScaleReport;
use crate::model::{Model, ModelError};

/// Vicon comparisons present in a trial: `{R,L}{Hip,Knee,Ankle}Angles` component x
/// (sagittal; same sign convention as our hip flexion, knee flexion, ankle dorsiflexion)
/// against `hip_flexion_*`, `knee_angle_*`, `ankle_angle_*`.
pub fn vicon_angle_references(trial: &crate::trial::Trial) -> Vec<AngleReference> {
    let mut v = Vec::new();
    for (s, p) in [("r", "R"), ("l", "L")] {
        for (coord, label) in [
            ("hip_flexion", "HipAngles"),
            ("knee_angle", "KneeAngles"),
            ("ankle_angle", "AnkleAngles"),
        ] {
            let l = format!("{p}{label}");
            if let Some(x) = trial.model_output(&l) {
                v.push(AngleReference {
                    coordinate: format!("{coord}_{s}"),
                    label: format!("{l}[x]"),
                    degrees: x.values.iter().map(|a| a[0]).collect(),
                    sign: 1.0,
                });
            }
        }
    }
    v
}

/// Vicon `CentreOfMass` of a trial in metres (None if absent or its unit is unknown).
pub fn vicon_com(trial: &crate::trial::Trial) -> Option<Vec<[f64; 3]>> {
    let o = trial.model_output("CentreOfMass")?;
    let k = crate::trial::length_scale(&o.unit)?;
    Some(
        o.values
            .iter()
            .map(|c| [c[0] * k, c[1] * k, c[2] * k])
            .collect(),
    )
}

/// [`ik_report`] with the Vicon comparisons the trial has (hip/knee/ankle angles both
/// sides, `CentreOfMass`). Pure. Errors only if the model lacks one of those coordinates.
pub fn ik_report_for_trial(
    trial: &crate::trial::Trial,
    r: &Reference,
) -> Result<IkReport, ModelError> {
    let com = vicon_com(trial);
    ik_report(r, &vicon_angle_references(trial), com.as_deref())
}

/// CSV of the reference kinematics: header `time_s,<coord>_deg|_m,...`, one row per frame
/// (`filtered` selects q_filtered).
pub fn kinematics_csv(model: &Model, ik: &IkResult, filtered: bool) -> String {
    use crate::model::JointKind;
    let mut head = vec!["time_s".to_string()];
    head.extend(model.coords.iter().map(|c| {
        let unit = match c.kind {
            JointKind::Hinge => "deg",
            JointKind::Slide => "m",
        };
        format!("{}_{unit}", c.name)
    }));
    let q = if filtered { &ik.q_filtered } else { &ik.q };
    let rows = ik.time.iter().zip(q).map(|(t, qf)| {
        std::iter::once(format!("{t:.4}")).chain(model.coords.iter().zip(qf).map(|(c, v)| {
            match c.kind {
                JointKind::Hinge => format!("{:.4}", v.to_degrees()),
                JointKind::Slide => format!("{v:.6}"),
            }
        }))
    });
    crate::table::write_csv(&head, rows)
}

/// CSV of per-marker residual distances (mm), header `time_s,rms_mm,<marker>_mm...`;
/// empty cells where the marker is missing.
pub fn residuals_csv(ik: &IkResult) -> String {
    let mut head = vec!["time_s".to_string(), "rms_mm".to_string()];
    head.extend(ik.marker_names.iter().map(|n| format!("{n}_mm")));
    let rows = ik
        .time
        .iter()
        .zip(&ik.residuals)
        .zip(&ik.rms)
        .map(|((t, row), r)| {
            [format!("{t:.4}"), format!("{:.3}", r * 1000.0)]
                .into_iter()
                .chain(row.iter().map(|v| crate::table::num(v * 1000.0, 3)))
        });
    crate::table::write_csv(&head, rows)
}

/// Statistics of per-frame RMS residuals, m.
#[derive(Debug, Clone, Serialize)]
pub struct ResidualStats {
    pub mean_rms: f64,
    pub max_rms: f64,
    pub median_rms: f64,
    /// Mean residual per marker over frames, m.
    pub per_marker_mean: Vec<(String, f64)>,
}

/// Agreement of one of our coordinates with a reference series.
#[derive(Debug, Clone, Serialize)]
pub struct JointAgreement {
    /// Our coordinate.
    pub coordinate: String,
    /// Reference (e.g. `RKneeAngles[x]`).
    pub reference: String,
    pub pearson_r: f64,
    /// RMSE after removing the mean offset, deg.
    pub rmse_centered_deg: f64,
    /// Mean offset ours − reference, deg.
    pub mean_offset_deg: f64,
    pub frames: usize,
}

/// Serializable IK check report (for `check-trial`).
#[derive(Debug, Clone, Serialize)]
pub struct IkReport {
    pub frames: usize,
    pub residuals: ResidualStats,
    pub joints: Vec<JointAgreement>,
    /// Whole-body CoM RMSE vs the reference CoM, m (None if no reference given).
    pub com_rmse_m: Option<f64>,
    /// Per-axis CoM RMSE, m.
    pub com_rmse_xyz_m: Option<[f64; 3]>,
    pub scale: ScaleReport,
    pub mean_iterations: f64,
    pub trunk: crate::model::trunk::TrunkSource,
}

use crate::numeric::stats::{centered_rmse, pearson};

/// A reference angle series to compare against: our coordinate, its label, degrees, and
/// a sign (+1/−1) mapping the reference convention to ours.
#[derive(Debug, Clone)]
pub struct AngleReference {
    pub coordinate: String,
    pub label: String,
    pub degrees: Vec<f64>,
    pub sign: f64,
}

/// Build the report from a pipeline result and optional references (angles in degrees,
/// CoM in metres per frame).
pub fn ik_report(
    r: &Reference,
    angles: &[AngleReference],
    com_ref: Option<&[[f64; 3]]>,
) -> Result<IkReport, ModelError> {
    let ik = &r.ik;
    let fin: Vec<f64> = ik.rms.iter().copied().filter(|v| v.is_finite()).collect();
    let mut sorted = fin.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let per_marker_mean = ik
        .marker_names
        .iter()
        .enumerate()
        .map(|(k, n)| {
            let v: Vec<f64> = ik
                .residuals
                .iter()
                .map(|row| row[k])
                .filter(|x| x.is_finite())
                .collect();
            (
                n.clone(),
                if v.is_empty() {
                    f64::NAN
                } else {
                    v.iter().sum::<f64>() / v.len() as f64
                },
            )
        })
        .collect();
    let residuals = ResidualStats {
        mean_rms: fin.iter().sum::<f64>() / fin.len().max(1) as f64,
        max_rms: sorted.last().copied().unwrap_or(f64::NAN),
        median_rms: sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN),
        per_marker_mean,
    };
    let mut joints = Vec::new();
    for a in angles {
        let k = r.model.coord_id(&a.coordinate)?;
        let ours: Vec<f64> = ik.q_filtered.iter().map(|q| q[k].to_degrees()).collect();
        let theirs: Vec<f64> = a.degrees.iter().map(|v| v * a.sign).collect();
        let n = ours.len().min(theirs.len());
        let (rmse, off) = centered_rmse(&ours[..n], &theirs[..n]);
        joints.push(JointAgreement {
            coordinate: a.coordinate.clone(),
            reference: a.label.clone(),
            pearson_r: pearson(&ours[..n], &theirs[..n]),
            rmse_centered_deg: rmse,
            mean_offset_deg: off,
            frames: n,
        });
    }
    let (com_rmse_m, com_rmse_xyz_m) = match com_ref {
        None => (None, None),
        Some(c) => {
            let mut s = [0.0; 3];
            let mut n = 0usize;
            for (q, rc) in ik.q_filtered.iter().zip(c) {
                if !rc.iter().all(|v| v.is_finite()) {
                    continue;
                }
                let com = r.model.com(&r.model.forward(q));
                for k in 0..3 {
                    s[k] += (com[k] - rc[k]).powi(2);
                }
                n += 1;
            }
            if n == 0 {
                (None, None)
            } else {
                let xyz = [
                    (s[0] / n as f64).sqrt(),
                    (s[1] / n as f64).sqrt(),
                    (s[2] / n as f64).sqrt(),
                ];
                (Some(((s[0] + s[1] + s[2]) / n as f64).sqrt()), Some(xyz))
            }
        }
    };
    Ok(IkReport {
        frames: ik.q.len(),
        residuals,
        joints,
        com_rmse_m,
        com_rmse_xyz_m,
        scale: r.scale.clone(),
        mean_iterations: ik.iterations.iter().sum::<usize>() as f64
            / ik.iterations.len().max(1) as f64,
        trunk: ik.trunk,
    })
}
