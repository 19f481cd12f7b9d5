//! Arm swing: the arms as prescribed-motion segments moved by their own markers.
//!
//! The MyoLeg model ends at a rigid HAT (head-arms-trunk). With the arms frozen into it,
//! the model has no arm swing, so the angular momentum that the swinging arms carry about
//! the vertical (opposite to the legs') is missing and the ground has to supply it, as a
//! predicted free moment several times the measured one. Where the trial has
//! the arm markers, each arm segment (upper arm, forearm, hand; Dumas 2007 parameters,
//! [`crate::model::bsip`]) is taken out of the HAT and moved along its markers instead:
//!
//! - joint centres per frame as in [`crate::ik::registration::upper_body`]:
//!   gleno-humeral = SHO − y_HAT·(SHOULDER_DEPTH·k + r), elbow = ELB ∓
//!   z_HAT·(ELBOW_HALF_WIDTH·k + r) (medial), wrist = mid(WRA, WRB), hand end = FIN, with
//!   the HAT axes of that frame of the reference kinematics (`k` = stature / reference
//!   stature, `r` = marker radius);
//! - the segment frame: Y from the distal to the proximal joint, X the HAT's anterior axis
//!   made orthogonal to Y, Z = X × Y (Dumas' axes); segment length = its mean over the
//!   trial; CoM and inertia from the table;
//! - the CoM positions `c` and the long-axis unit vectors `e_y` are low-passed with the
//!   pipeline's zero-phase Butterworth filter (`filter_cutoff_hz`) and differentiated by
//!   the same not-a-knot splines as `q` ([`crate::numeric::spline`]);
//! - the segment needs the force `F = m (c̈ − g)` and, about its CoM, the moment
//!   `M = Θ α + ω × Θ ω` with `ω = e_y × ė_y`, `α = e_y × ë_y` (the angular velocity normal
//!   to the long axis; the spin about the long axis, whose moment of inertia is an order of
//!   magnitude smaller, is not observable from the markers used and is left out).
//!
//! The HAT supplies that wrench through the shoulder, so it feels `−F` at `c` and `−M`:
//! in generalized coordinates `d = M(q) q̈ + h(q, q̇) + Σ_seg [J_v(c)ᵀ F + J_ωᵀ M]` with
//! the HAT's point Jacobian at `c` and its rotational Jacobian. The arms' mass stays part
//! of the body weight. An arm lacking any of its five markers, or with a gap longer than
//! `max_gap_frames`, or with a frame where a segment axis is undefined, stays in the HAT
//! (reported per side).

use nalgebra::{Matrix3, Vector3};

use crate::ik::registration::{ELBOW_HALF_WIDTH, SHOULDER_DEPTH};
use crate::ik::Reference;
use crate::model::bsip::{self, Segment};
use crate::model::{Model, ModelError, Result, HAT};
use crate::numeric::spline::TrajectorySpline;
use crate::trial::Trial;

/// The wrench one prescribed segment needs in one frame (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentLoad {
    /// Centre of mass (m).
    pub com: Vector3<f64>,
    /// Force the segment needs, `m (c̈ − g)` (N).
    pub force: Vector3<f64>,
    /// Moment about its CoM, `Θα + ω×Θω` (N·m).
    pub moment: Vector3<f64>,
}

/// Prescribed arm segments of a trial.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmLoads {
    /// Which arms are moved by markers (`[right, left]`); the others stay in the HAT.
    pub sides: [bool; 2],
    /// The HAT body (index in `Model::bodies`) the arms hang on.
    pub hat: usize,
    /// Mass of the prescribed segments (kg).
    pub mass_kg: f64,
    /// Per frame, the loads of the prescribed segments.
    pub frames: Vec<Vec<SegmentLoad>>,
}

impl ArmLoads {
    /// Generalized force `Σ_seg J_v(c)ᵀ F + J_ωᵀ M` of frame `frame` on the HAT of
    /// `model` at `poses` (added to `d = M q̈ + h`). Zero past the last frame.
    pub fn generalized_force(
        &self,
        model: &Model,
        poses: &crate::model::Poses,
        frame: usize,
    ) -> nalgebra::DVector<f64> {
        let mut tau = nalgebra::DVector::zeros(model.nq());
        let Some(loads) = self.frames.get(frame) else {
            return tau;
        };
        let hat = self.hat;
        let pose = &poses.body[hat];
        let jw = super::inverse::rotational_jacobian(model, poses, hat);
        for l in loads {
            let local = pose.rotation.inverse() * (l.com - pose.translation.vector);
            let jv = model.point_jacobian(poses, hat, &local);
            tau += jv.transpose() * l.force + jw.transpose() * l.moment;
        }
        tau
    }
}

/// Gap-filled copy of a marker track; `None` if it is missing, empty or has a gap longer
/// than `max_gap` frames (interior gaps by splines, edge gaps only up to `max_gap`).
fn filled(
    tracks: &[crate::trial::MarkerTrack],
    name: &str,
    max_gap: usize,
) -> Option<Vec<Vector3<f64>>> {
    let t = tracks.iter().find(|m| m.name == name)?;
    let mut p = t.positions.clone();
    let gaps = crate::trial::gaps::find_gaps(&p);
    if gaps.iter().any(|(a, b)| b - a + 1 > max_gap)
        || gaps.len() == 1 && gaps[0] == (0, p.len().saturating_sub(1))
    {
        return None;
    }
    for (a, b) in gaps {
        crate::trial::gaps::fill_gap(&mut p, a, b, 8);
    }
    if p.iter().any(|x| x.iter().any(|v| !v.is_finite())) {
        return None;
    }
    Some(p.iter().map(|x| Vector3::new(x[0], x[1], x[2])).collect())
}

/// The prescribed arms of `trial` under `reference` (module docs), from the arm markers
/// of [`Reference::upper_markers`] (in the IK's frame); `None` when no arm has its
/// markers (or the trial has no upper-body landmarks). The filtered reference
/// coordinates give the HAT axes per frame.
pub fn arm_loads(
    trial: &Trial,
    reference: &Reference,
    cutoff_hz: f64,
    max_gap_frames: usize,
) -> Result<Option<ArmLoads>> {
    let lm = &reference.landmarks;
    let (Some(sho), Some(elb), Some(wri), Some(fin)) =
        (&lm.shoulder, &lm.elbow, &lm.wrist, &lm.finger)
    else {
        return Ok(None);
    };
    // The HAT is rebuilt without the arms from the same landmarks and mass fractions;
    // that is exact only for a HAT placed by markers with Dumas' geometry.
    if reference.upper_body.is_none()
        || !reference.scale.hat_from_markers
        || reference.scale.mass_convention == bsip::MassConvention::PlugInGait
    {
        return Ok(None);
    }
    let model = &reference.model;
    let a = &reference.anthropometry;
    let opts = a.bsip();
    let k = a.stature / bsip::reference_stature(a.sex);
    let r = 0.5 * a.marker_diameter;
    let rate = trial.marker_rate_hz;
    let q = &reference.ik.q_filtered;
    let n = q.len();
    let hat = model.body_id(HAT)?;
    // HAT axes (world) per frame.
    let axes: Vec<Matrix3<f64>> = q
        .iter()
        .map(|qf| {
            model.forward(qf).body[hat]
                .rotation
                .to_rotation_matrix()
                .into_inner()
        })
        .collect();
    let mut sides = [false; 2];
    // (segment, mirrored, mean length, origin (proximal joint centre) and segment axes per
    // frame)
    type Placed = (Segment, bool, f64, Vec<Vector3<f64>>, Vec<Matrix3<f64>>);
    let mut segments: Vec<Placed> = Vec::new();
    for s in 0..2 {
        let tracks = [&sho[s], &elb[s], &wri[s][0], &wri[s][1], &fin[s]]
            .map(|name| filled(&reference.upper_markers, name, max_gap_frames));
        let [Some(sh), Some(el), Some(wa), Some(wb), Some(fi)] = tracks else {
            continue;
        };
        if sh.len() != n {
            continue;
        }
        let side = if s == 0 { 1.0 } else { -1.0 };
        let mut gh = Vec::with_capacity(n);
        let mut elbow = Vec::with_capacity(n);
        let mut wrist = Vec::with_capacity(n);
        for f in 0..n {
            let (y, z) = (
                axes[f].column(1).into_owned(),
                axes[f].column(2).into_owned(),
            );
            gh.push(sh[f] - y * (SHOULDER_DEPTH * k + r));
            elbow.push(el[f] - z * side * (ELBOW_HALF_WIDTH * k + r));
            wrist.push(0.5 * (wa[f] + wb[f]));
        }
        // A frame where a segment has no axes (joint centres coincide, or the segment
        // lies along the HAT's anterior axis) keeps this arm in the HAT, like a missing
        // marker.
        let parts: Option<Vec<_>> = [
            (Segment::Arm, &gh, &elbow),
            (Segment::Forearm, &elbow, &wrist),
            (Segment::Hand, &wrist, &fi),
        ]
        .into_iter()
        .map(|(seg, prox, dist)| {
            let rots: Option<Vec<Matrix3<f64>>> = (0..n)
                .map(|f| bsip::segment_axes(prox[f], dist[f], axes[f].column(0).into_owned()))
                .collect();
            let len = prox
                .iter()
                .zip(dist)
                .map(|(p, d)| (p - d).norm())
                .sum::<f64>()
                / n as f64;
            Some((seg, s == 1, len, prox.clone(), rots?))
        })
        .collect();
        let Some(parts) = parts else {
            continue;
        };
        sides[s] = true;
        segments.extend(parts);
    }
    if !sides.iter().any(|&x| x) {
        return Ok(None);
    }
    let mut mass = 0.0;
    let mut per_segment: Vec<Vec<SegmentLoad>> = Vec::new();
    for (seg, mirror, len, origin, rots) in &segments {
        let body = bsip::segment_local(*seg, &opts, *len, *mirror);
        mass += body.mass;
        // CoM and long axis per frame, then filtered and differentiated.
        let mut series: Vec<Vec<f64>> = (0..6).map(|_| Vec::with_capacity(n)).collect();
        for (o, rot) in origin.iter().zip(rots) {
            let c = o + rot * body.com;
            let y = rot.column(1);
            for d in 0..3 {
                series[d].push(c[d]);
                series[3 + d].push(y[d]);
            }
        }
        crate::numeric::filter::lowpass_series(&mut series, cutoff_hz, rate)
            .map_err(|e| ModelError::Input(format!("arm filter: {e}")))?;
        let samples: Vec<Vec<f64>> = (0..n)
            .map(|f| series.iter().map(|s| s[f]).collect())
            .collect();
        let spline = TrajectorySpline::new(&samples, rate);
        let mut loads = Vec::with_capacity(n);
        for (f, axes_f) in axes.iter().enumerate() {
            let st = spline.state(f);
            let c = Vector3::new(st.q[0], st.q[1], st.q[2]);
            let acc = Vector3::new(st.qdd[0], st.qdd[1], st.qdd[2]);
            let ey = Vector3::new(st.q[3], st.q[4], st.q[5]).normalize();
            let eyd = Vector3::new(st.qd[3], st.qd[4], st.qd[5]);
            let eydd = Vector3::new(st.qdd[3], st.qdd[4], st.qdd[5]);
            let omega = ey.cross(&eyd);
            let alpha = ey.cross(&eydd);
            // World inertia: the filtered axis with the frame's anterior reference.
            let rot = bsip::segment_axes(ey, Vector3::zeros(), axes_f.column(0).into_owned())
                .unwrap_or_else(Matrix3::identity);
            let theta = rot * body.inertia * rot.transpose();
            loads.push(SegmentLoad {
                com: c,
                force: body.mass * (acc + Vector3::new(0.0, 0.0, super::inverse::GRAVITY)),
                moment: theta * alpha + omega.cross(&(theta * omega)),
            });
        }
        per_segment.push(loads);
    }
    let frames = (0..n)
        .map(|f| per_segment.iter().map(|s| s[f]).collect())
        .collect();
    Ok(Some(ArmLoads {
        sides,
        hat,
        mass_kg: mass,
        frames,
    }))
}

/// `model` with the prescribed arms taken out of its HAT (the HAT rebuilt from the same
/// landmarks without them, [`bsip::hat_inertia_without_arms`]).
pub fn model_without_arms(reference: &Reference, sides: [bool; 2]) -> Result<Model> {
    let mut m = reference.model.clone();
    let a = &reference.anthropometry;
    let opts = a.bsip();
    let hat = m.body_id(HAT)?;
    m.inertia[hat] = bsip::hat_inertia_without_arms(&opts, reference.upper_body.as_ref(), sides);
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::inverse;
    use nalgebra::DVector;

    fn bundled() -> &'static crate::assemble::TrialData {
        crate::testdata::bundled()
    }

    /// Standing still with the arms where the calibration placed them, the prescribed
    /// arms (only their weight, at their CoM) give the same `M q̈ + h` as arms rigid in
    /// the HAT: the rebuilt HAT plus the arm loads is the same body.
    #[test]
    fn static_prescribed_arms_equal_rigid_arms() {
        let ctx = bundled();
        let rigid = &ctx.reference.model;
        let sides = [true, true];
        let without = model_without_arms(&ctx.reference, sides).unwrap();
        let hat = rigid.body_id(HAT).unwrap();
        let (full, rest) = (rigid.inertia[hat], without.inertia[hat]);
        let m_arms = full.mass - rest.mass;
        assert!((4.0..8.0).contains(&m_arms), "arm mass {m_arms}");
        let com_arms = (full.com * full.mass - rest.com * rest.mass) / m_arms;
        let q = &ctx.reference.ik.q_filtered[150];
        let zero = vec![0.0; q.len()];
        let d = |m: &Model| {
            let poses = m.forward(q);
            let eom = inverse::equations_of_motion(m, &poses, q, &zero);
            (eom.bias.clone(), poses)
        };
        let (d_rigid, poses) = d(rigid);
        let (d_without, _) = d(&without);
        let pose = &poses.body[hat];
        let loads = ArmLoads {
            sides,
            hat,
            mass_kg: m_arms,
            frames: vec![vec![SegmentLoad {
                com: (pose * nalgebra::Point3::from(com_arms)).coords,
                force: Vector3::new(0.0, 0.0, m_arms * inverse::GRAVITY),
                moment: Vector3::zeros(),
            }]],
        };
        let extra = loads.generalized_force(&without, &poses, 0);
        let diff: DVector<f64> = &d_rigid - (&d_without + &extra);
        assert!(
            diff.amax() < 1e-9 * d_rigid.amax(),
            "{:.3e} of {:.3e}",
            diff.amax(),
            d_rigid.amax()
        );
        // Past the last frame: no load.
        assert_eq!(loads.generalized_force(&without, &poses, 5).amax(), 0.0);
    }

    /// On the bundled walk both arms have their markers; the loads carry the arms'
    /// weight on average (the arms neither fall nor fly away), and the arm mass is the
    /// Dumas fraction of the body mass (2 × (0.024 + 0.017 + 0.006) ≈ 9.4 %).
    #[test]
    fn bundled_arms_are_prescribed_and_carry_their_weight() {
        let ctx = bundled();
        let a = ctx.arms.as_ref().expect("full-body trial has arm markers");
        assert_eq!(a.sides, [true, true]);
        let bm = ctx.reference.anthropometry.body_mass;
        assert!((a.mass_kg / bm - 0.094).abs() < 0.01, "{}", a.mass_kg / bm);
        let n = a.frames.len();
        let mean_fz: f64 = a
            .frames
            .iter()
            .map(|f| f.iter().map(|l| l.force.z).sum::<f64>())
            .sum::<f64>()
            / n as f64;
        let w = a.mass_kg * inverse::GRAVITY;
        assert!(
            (mean_fz - w).abs() < 0.03 * w,
            "mean Fz {mean_fz} vs weight {w}"
        );
        // Six segments per frame, every value finite.
        assert!(a.frames.iter().all(|f| f.len() == 6));
        assert!(a.frames.iter().flatten().all(|l| l
            .force
            .iter()
            .chain(l.moment.iter())
            .all(|v| v.is_finite())));
    }

    /// The arm markers live in the IK's frame: with the ground-plane correction on (the
    /// marker volume rotated by ≈ 0.3° about its centroid) the upper arms sit where they
    /// sit without it, relative to the HAT (mean over the trial within 2 mm), rather than
    /// offset by the rotation.
    #[test]
    fn arms_follow_the_ground_correction() {
        let mean_in_hat = |ground_correction: bool| {
            let s = crate::assemble::AssembleSettings {
                ground_correction,
                ..Default::default()
            };
            let ctx = crate::testdata::assemble(&s);
            let a = ctx.arms.as_ref().unwrap();
            let m = &ctx.reference.model;
            let hat = m.body_id(HAT).unwrap();
            let n = a.frames.len();
            let mut sum = Vector3::zeros();
            for (f, q) in ctx.reference.ik.q_filtered.iter().enumerate() {
                let pose = m.forward(q).body[hat];
                sum += pose
                    .inverse_transform_point(&a.frames[f][0].com.into())
                    .coords;
            }
            sum / n as f64
        };
        let d = (mean_in_hat(true) - mean_in_hat(false)).norm();
        assert!(
            d < 0.002,
            "right upper arm CoM moved {d} m in the HAT frame"
        );
    }

    /// An arm without its markers stays in the HAT.
    #[test]
    fn missing_arm_marker_keeps_that_arm_in_the_hat() {
        let ctx = bundled();
        let mut reference = ctx.reference.clone();
        let name = reference.landmarks.finger.as_ref().unwrap()[1].clone();
        reference.upper_markers.retain(|m| m.name != name);
        let a = arm_loads(&ctx.trial, &reference, 5.0, 10).unwrap().unwrap();
        assert_eq!(a.sides, [true, false]);
        assert!(a.frames.iter().all(|f| f.len() == 3));
    }
}
