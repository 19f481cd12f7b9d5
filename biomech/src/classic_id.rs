//! Classic inverse dynamics with the measured ground reactions (no GRF prediction):
//! τ = M(q) q̈ + h(q, q̇) − Σ_feet [J_p(CoP)ᵀ F + J_ωᵀ (0, 0, T_z)] (thesis eq. 2.40),
//! with F the measured reaction on the foot at its centre of pressure and T_z the free
//! moment, applied to the calcaneus. In a tree-structured model the generalized force of
//! a joint coordinate depends only on the bodies distal to it and the external forces on
//! them, so the hip, knee and ankle torques of a leg need only that leg's reaction.
//!
//! The joint torques are compared with Plug-in-Gait's own moments stored in the file
//! (`{R,L}{Hip,Knee,Ankle}Moment`, component x = sagittal, internal moments, N·mm/kg):
//! PiG's sagittal moments are positive for hip extension, knee extension and ankle
//! plantarflexion, our coordinates are positive in hip flexion, knee flexion and ankle
//! dorsiflexion, so ours = −PiG (this sign is part of the comparison, not fitted).
//! Frames compared: Vicon's value finite and the foot alone on one plate, so that its
//! measured reaction is complete. (A foot with zero measured force may still stand on
//! the floor beside the plates, so "unloaded" frames are not used.)

use serde::Serialize;

use crate::dynamics::inverse::{equations_of_motion, rotational_jacobian};
use crate::dynamics::validate::MeasuredFoot;
use crate::model::Model;
use crate::numeric::spline::TrajectorySpline;
use crate::numeric::stats::pearson;
use crate::trial::Trial;
use crate::Result;

/// One joint's agreement with Plug-in-Gait.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MomentAgreement {
    /// Our coordinate, e.g. `knee_angle_r`.
    pub coordinate: String,
    /// Vicon output compared with, e.g. `RKneeMoment[x]`.
    pub reference: String,
    pub pearson_r: f64,
    /// RMSE of ours (−τ / mass) vs PiG, N·m/kg.
    pub rmse_nm_per_kg: f64,
    /// Peak |PiG| over the compared frames, N·m/kg.
    pub peak_reference_nm_per_kg: f64,
    pub frames: usize,
}

/// Generalized forces per frame (`[frame][coord]`, N or N·m) from the measured reactions
/// (`measured[foot][frame]`, right then left) on the sampled kinematics.
pub fn joint_torques(
    model: &Model,
    q: &[Vec<f64>],
    rate_hz: f64,
    measured: [&[MeasuredFoot]; 2],
) -> Result<Vec<Vec<f64>>> {
    let spline = TrajectorySpline::new(q, rate_hz);
    let feet = [model.body_id("calcn_r")?, model.body_id("calcn_l")?];
    let mut out = Vec::with_capacity(q.len());
    for k in 0..q.len() {
        let s = spline.state(k);
        let poses = model.forward(&s.q);
        let eom = equations_of_motion(model, &poses, &s.q, &s.qd);
        let qdd = nalgebra::DVector::from_column_slice(&s.qdd);
        let mut tau = &eom.mass * qdd + &eom.bias;
        for (fi, &body) in feet.iter().enumerate() {
            let Some(m) = measured[fi].get(k) else {
                continue;
            };
            if m.cop.iter().any(|v| !v.is_finite()) || m.force.iter().all(|v| *v == 0.0) {
                continue;
            }
            let pose = &poses.body[body];
            let cop = nalgebra::Vector3::from(m.cop);
            let local = pose
                .inverse_transform_point(&nalgebra::Point3::from(cop))
                .coords;
            let jp = model.point_jacobian(&poses, body, &local);
            let jw = rotational_jacobian(model, &poses, body);
            let f = nalgebra::Vector3::from(m.force);
            let tz = nalgebra::Vector3::new(
                0.0,
                0.0,
                if m.free_moment.is_finite() {
                    m.free_moment
                } else {
                    0.0
                },
            );
            for c in 0..model.nq() {
                tau[c] -= jp.column(c).dot(&f) + jw.column(c).dot(&tz);
            }
        }
        out.push(tau.iter().copied().collect());
    }
    Ok(out)
}

/// Sagittal hip, knee and ankle torques vs the file's Plug-in-Gait moments.
pub fn compare_with_vicon(
    model: &Model,
    trial: &Trial,
    tau: &[Vec<f64>],
    measured: [&[MeasuredFoot]; 2],
    mass_kg: f64,
) -> Result<Vec<MomentAgreement>> {
    let mut out = Vec::new();
    for (fi, (s, p)) in [("r", "R"), ("l", "L")].into_iter().enumerate() {
        for (coord, label) in [
            ("hip_flexion", "HipMoment"),
            ("knee_angle", "KneeMoment"),
            ("ankle_angle", "AnkleMoment"),
        ] {
            let name = format!("{p}{label}");
            let Some(v) = trial.model_output(&name) else {
                continue;
            };
            let scale = if v.unit.to_ascii_lowercase().contains("nmm") {
                1e-3
            } else {
                1.0
            };
            let c = model.coord_id(&format!("{coord}_{s}"))?;
            let (mut ours, mut theirs) = (Vec::new(), Vec::new());
            for (k, row) in tau.iter().enumerate() {
                let Some(x) = v.values.get(k).map(|x| x[0]) else {
                    break;
                };
                let m = &measured[fi][k];
                if !x.is_finite() || !m.clean {
                    continue;
                }
                ours.push(-row[c] / mass_kg);
                theirs.push(x * scale);
            }
            if ours.len() < 10 {
                continue;
            }
            let rmse = (ours
                .iter()
                .zip(&theirs)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                / ours.len() as f64)
                .sqrt();
            out.push(MomentAgreement {
                coordinate: format!("{coord}_{s}"),
                reference: format!("{name}[x]"),
                pearson_r: pearson(&ours, &theirs),
                rmse_nm_per_kg: rmse,
                peak_reference_nm_per_kg: theirs.iter().fold(0.0, |a: f64, b| a.max(b.abs())),
                frames: ours.len(),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_pose_with_measured_weight_needs_no_pelvis_force() {
        // A standing pose held still with each foot carrying half the weight at a point
        // under the CoM's projection: the pelvis translation rows balance (τ_z ≈ 0).
        let model = Model::myoleg();
        let q0 = crate::dynamics::standing_pose(&model).unwrap();
        let q = vec![q0.clone(); 20];
        let poses = model.forward(&q0);
        let com = model.com(&poses);
        let w = model.total_mass() * crate::dynamics::inverse::GRAVITY;
        let foot = |side: &str| {
            let b = model.body_id(&format!("calcn_{side}")).unwrap();
            let p = poses.body[b].translation.vector;
            MeasuredFoot {
                force: [0.0, 0.0, w / 2.0],
                cop: [com.x, p.y, 0.0],
                free_moment: 0.0,
                clean: true,
            }
        };
        let r = vec![foot("r"); 20];
        let l = vec![foot("l"); 20];
        let tau = joint_torques(&model, &q, 100.0, [&r, &l]).unwrap();
        let z = model.coord_id("pelvis_tz").unwrap();
        for t in &tau {
            assert!(t[z].abs() < 1e-6 * w, "vertical pelvis force {} N", t[z]);
        }
    }

    #[test]
    fn sagittal_moments_agree_with_plug_in_gait() {
        let ctx = crate::testdata::bundled();
        let model = &ctx.reference.model;
        let meas = [&ctx.measured[0][..], &ctx.measured[1][..]];
        let tau = joint_torques(
            model,
            &ctx.reference.ik.q_filtered,
            ctx.trial.marker_rate_hz,
            meas,
        )
        .unwrap();
        let mass = ctx.trial.subject.mass_kg.unwrap();
        let cmp = compare_with_vicon(model, &ctx.trial, &tau, meas, mass).unwrap();
        for c in &cmp {
            eprintln!(
                "{:<16} vs {:<16} r {:.3}  RMSE {:.3} N·m/kg  peak {:.3} N·m/kg  ({} frames)",
                c.coordinate,
                c.reference,
                c.pearson_r,
                c.rmse_nm_per_kg,
                c.peak_reference_nm_per_kg,
                c.frames
            );
        }
        // Issue target: sagittal knee and hip r ≥ 0.9 (both sides here), ankle too.
        for name in [
            "knee_angle_r",
            "hip_flexion_r",
            "knee_angle_l",
            "hip_flexion_l",
            "ankle_angle_r",
            "ankle_angle_l",
        ] {
            let c = cmp
                .iter()
                .find(|c| c.coordinate == name)
                .expect("Vicon moment present");
            assert!(c.pearson_r >= 0.9, "{name}: r {}", c.pearson_r);
            assert!(c.frames >= 20, "{name}: {} frames", c.frames);
        }
    }
}
