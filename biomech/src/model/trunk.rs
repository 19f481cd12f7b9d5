//! The trunk when nothing measures it.
//!
//! Lower-body marker sets (and IMU sets on the legs only) carry no trunk segment, so the
//! lumbar coordinates of the HAT are not observed. Held at 0 (`rigid_with_pelvis`), the
//! HAT — about half the body's mass — rolls and turns with the pelvis, which tilts,
//! lists and rotates by a few degrees twice per stride: that injects angular momentum
//! and a medio-lateral CoM acceleration the real trunk does not have, and the GRF
//! prediction collapses (bundled walk, lower-body markers: Fy r −.03, Mx r −.32).
//!
//! In gait the trunk counter-rotates the pelvis' oscillations: on the bundled walk's
//! full-body IK the lumbar joint follows pelvic list with slope −0.96 (r −.95) and
//! pelvic rotation with slope −1.06 (r −.92), so the trunk stays upright and faces the
//! direction of travel. The `upright` model builds exactly that:
//!
//! 1. The pelvis' three orientation coordinates (rotation = heading, tilt, list; intrinsic
//!    Y–Z–X, [`crate::model`]) are smoothed by a local linear regression with the
//!    tricube kernel over ± `smoothing_s` ([`crate::numeric::filter::local_linear`]):
//!    with a window longer than a stride (≈ 1.1 s), the stride- and step-frequency
//!    oscillations average out and what is left is the mean posture and the heading
//!    of travel (a trend, kept to the trial's ends, so turns are followed).
//! 2. The HAT's lab orientation is the pelvis orientation those smoothed coordinates
//!    give, R_trunk(t) = R_pelvis(q̄(t)): the trunk keeps the pelvis' *mean* tilt and list
//!    relative to the lab (the neutral lumbar posture, as nothing says otherwise) and
//!    turns with the heading, not with the pelvis' oscillation.
//! 3. The lumbar coordinates are what yields it: with the lumbar joint's hinges about the
//!    pelvis z, x, y axes applied in that order (HAT frame = pelvis frame at L5/S1),
//!    `Rz(extension)·Rx(bending)·Ry(rotation) = R_pelvisᵀ·R_trunk`, decomposed in
//!    closed form ([`lumbar_from_relative`]).
//!
//! The lumbar translation is the pelvis' (the joint is a ball joint at L5/S1). Arms
//! without markers stay in the HAT.
//!
//! `upright` alone keeps the sagittal components (Fx, Fz, My) but not the frontal and
//! transverse ones: what carries those is the trunk's *fast* lateral bending (above
//! ≈ 1.5 Hz the measured trunk rolls against the pelvis, bending = −1.09 × list on the
//! bundled walk, −1.33 on the thesis' walk 1), which no smoothing of the pelvis gives
//! and whose gain differs between subjects. The `balanced` model (the default without
//! trunk data) adds the lateral bending that keeps the centre of pressure the
//! kinematics demand over the stance foot ([`crate::dynamics::balance`]): the body's
//! own balance, from the kinematics and the mass model, without plate data.

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::{Model, ModelError, Result, HAT};

/// How the HAT moves relative to the pelvis (setting `trunk`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TrunkModel {
    /// `measured` when the marker set puts markers on the trunk, else `balanced`.
    #[default]
    Auto,
    /// The lumbar joint tracks the trunk markers (an error if there are none).
    Measured,
    /// The lumbar joint locked at 0: the HAT rolls and turns with the pelvis.
    RigidWithPelvis,
    /// The HAT keeps the pelvis' smoothed orientation: upright, facing the heading of
    /// travel (module doc).
    Upright,
    /// `upright`, plus the lateral bending that keeps the demanded centre of pressure
    /// over the stance foot ([`crate::dynamics::balance`]; applied when the trial is
    /// assembled, since it needs the mass model).
    Balanced,
}

/// What moved the HAT in a reference or a tracked trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrunkSource {
    /// Trunk markers (or a trunk sensor).
    Measured,
    /// Rigid with the pelvis.
    RigidWithPelvis,
    /// The `upright` trunk model.
    Upright,
    /// The `balanced` trunk model.
    Balanced,
}

impl TrunkSource {
    /// Measured or modelled.
    pub fn is_measured(self) -> bool {
        self == TrunkSource::Measured
    }

    /// Words for reports.
    pub fn describe(self) -> &'static str {
        match self {
            TrunkSource::Measured => "trunk measured (markers on the trunk)",
            TrunkSource::RigidWithPelvis => "trunk modelled: HAT rigid with the pelvis",
            TrunkSource::Upright => {
                "trunk modelled: upright, facing the heading of travel (no trunk data)"
            }
            TrunkSource::Balanced => {
                "trunk modelled: upright, with the lateral bending that balances the body \
                 over the stance foot (no trunk data)"
            }
        }
    }
}

impl TrunkModel {
    /// What a trial with (`true`) or without trunk data gets; an error for `measured`
    /// without trunk data.
    pub fn resolve(self, trunk_data: bool) -> Result<TrunkSource> {
        Ok(match (self, trunk_data) {
            (TrunkModel::Auto | TrunkModel::Measured, true) => TrunkSource::Measured,
            (TrunkModel::Auto | TrunkModel::Balanced, _) => TrunkSource::Balanced,
            (TrunkModel::Upright, _) => TrunkSource::Upright,
            (TrunkModel::RigidWithPelvis, _) => TrunkSource::RigidWithPelvis,
            (TrunkModel::Measured, false) => {
                return Err(ModelError::Input(
                    "trunk = \"measured\" but the marker set puts no marker on the trunk \
                     (torso); use trunk = \"auto\" or \"upright\""
                        .into(),
                ))
            }
        })
    }
}

/// The lumbar coordinates `[extension, bending, rotation]` for the HAT-in-pelvis rotation
/// `m = Rz(e)·Rx(b)·Ry(r)`. Exact for |b| < 90°.
pub fn lumbar_from_relative(m: &Matrix3<f64>) -> [f64; 3] {
    // Rz(e)Rx(b)Ry(r): m21 = sin b, m20 = −cos b sin r, m22 = cos b cos r,
    // m01 = −sin e cos b, m11 = cos e cos b.
    let b = m[(2, 1)].clamp(-1.0, 1.0).asin();
    let r = (-m[(2, 0)]).atan2(m[(2, 2)]);
    let e = (-m[(0, 1)]).atan2(m[(1, 1)]);
    [e, b, r]
}

/// Indices of the pelvis orientation coordinates and of the lumbar coordinates.
fn coordinate_slots(model: &Model) -> Result<([usize; 3], [usize; 3])> {
    let c = |n: &str| model.coord_id(n);
    Ok((
        [c("pelvis_rotation")?, c("pelvis_tilt")?, c("pelvis_list")?],
        [
            c("lumbar_extension")?,
            c("lumbar_bending")?,
            c("lumbar_rotation")?,
        ],
    ))
}

/// How the `upright` trunk is pitched (setting `trunk_pitch`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TrunkPitch {
    /// The HAT's centre of mass over the hip joint centres on average (module doc).
    #[default]
    BalancedOverHips,
    /// The pelvis' mean tilt (zero lumbar extension on average).
    PelvisMean,
}

/// Sets the lumbar coordinates of every frame of `q` by the `upright` trunk model
/// (module doc), smoothing the pelvis orientation over ± `smoothing_s` at `rate_hz`.
/// Only the lumbar coordinates change. Returns the pitch added to the smoothed pelvis
/// orientation, rad (+ = backwards, about the pelvis' medio-lateral axis).
pub fn apply_upright(
    model: &Model,
    q: &mut [Vec<f64>],
    rate_hz: f64,
    smoothing_s: f64,
    pitch: TrunkPitch,
    counter: [f64; 3],
) -> Result<f64> {
    if !(smoothing_s.is_finite() && smoothing_s > 0.0) {
        return Err(ModelError::Input(format!(
            "trunk_smoothing_s = {smoothing_s}: must be a positive number of seconds"
        )));
    }
    if q.is_empty() {
        return Ok(0.0);
    }
    let (pelvis, lumbar) = coordinate_slots(model)?;
    let pelvis_body = model.body_id("pelvis")?;
    let hat = model.body_id(HAT)?;
    let hips = [model.body_id("femur_r")?, model.body_id("femur_l")?];
    if model.bodies[hat].parent != Some(pelvis_body) {
        return Err(ModelError::Input(
            "the HAT is not a child of the pelvis".into(),
        ));
    }
    let axes: Vec<Vector3<f64>> = model.bodies[hat]
        .joints
        .iter()
        .map(|&j| model.joints[j].axis)
        .collect();
    if axes != [Vector3::z(), Vector3::x(), Vector3::y()] {
        return Err(ModelError::Input(
            "the lumbar joint is not the z–x–y hinge sequence the trunk model assumes".into(),
        ));
    }
    let half = (smoothing_s * rate_hz).round().max(1.0) as usize;
    let smooth: Vec<Vec<f64>> = pelvis
        .iter()
        .map(|&k| {
            let col: Vec<f64> = q.iter().map(|f| f[k]).collect();
            crate::numeric::filter::local_linear(&unwrap(&col), half)
        })
        .collect();
    // Per frame: the actual and the smoothed pelvis orientation (HAT frame before the
    // lumbar hinges), the lumbar joint, the mid-hip point and the horizontal heading.
    let hat_quat = model.bodies[hat].quat.to_rotation_matrix();
    let com = model.inertia[hat].com;
    struct Frame {
        actual: Rotation3<f64>,
        target: Rotation3<f64>,
        lumbar: Vector3<f64>,
        mid_hip: Vector3<f64>,
        ahead: Vector3<f64>,
    }
    let frames: Vec<Frame> = q
        .iter()
        .enumerate()
        .map(|(f, frame)| {
            let p = model.forward(frame);
            // The trunk's lab angles: the smoothed pelvis', minus the counter-rotated
            // part of the pelvis' oscillation (counter 1 = upright, > 1 = anti-phase).
            let mut sq = frame.clone();
            for (i, &k) in pelvis.iter().enumerate() {
                sq[k] = smooth[i][f] + (1.0 - counter[i]) * (frame[k] - smooth[i][f]);
            }
            let target = model.forward(&sq).body[pelvis_body]
                .rotation
                .to_rotation_matrix()
                * hat_quat;
            let mut ahead = target * Vector3::x();
            ahead.z = 0.0;
            Frame {
                actual: p.body[pelvis_body].rotation.to_rotation_matrix() * hat_quat,
                target,
                lumbar: p.body[hat].translation.vector,
                mid_hip: 0.5
                    * (p.body[hips[0]].translation.vector + p.body[hips[1]].translation.vector),
                ahead: ahead.try_normalize(1e-9).unwrap_or_else(Vector3::x),
            }
        })
        .collect();
    // Mean anterior offset of the HAT's CoM from the mid-hip point at pitch δ.
    let offset = |d: f64| {
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), d);
        frames
            .iter()
            .map(|fr| (fr.lumbar + fr.target * rz * com - fr.mid_hip).dot(&fr.ahead))
            .sum::<f64>()
            / frames.len() as f64
    };
    let delta = match pitch {
        TrunkPitch::PelvisMean => 0.0,
        TrunkPitch::BalancedOverHips => {
            // offset(δ) falls as δ leans the HAT back; bisection within ±60°.
            let (mut lo, mut hi) = (-60f64.to_radians(), 60f64.to_radians());
            if offset(lo) < 0.0 || offset(hi) > 0.0 {
                return Err(ModelError::Input(
                    "trunk model: no trunk pitch within ±60° puts the HAT's centre of mass \
                     over the hips"
                        .into(),
                ));
            }
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if offset(mid) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            0.5 * (lo + hi)
        }
    };
    let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), delta);
    for (frame, fr) in q.iter_mut().zip(&frames) {
        let rel = fr.actual.inverse() * fr.target * rz;
        let l = lumbar_from_relative(rel.matrix());
        for (i, &k) in lumbar.iter().enumerate() {
            frame[k] = l[i];
        }
    }
    Ok(delta)
}

/// Removes 2π jumps of an angle series.
fn unwrap(x: &[f64]) -> Vec<f64> {
    use std::f64::consts::{PI, TAU};
    let mut out = Vec::with_capacity(x.len());
    let mut offset = 0.0;
    for (i, &v) in x.iter().enumerate() {
        if i > 0 {
            let d = v + offset - out[i - 1];
            if d > PI {
                offset -= TAU;
            } else if d < -PI {
                offset += TAU;
            }
        }
        out.push(v + offset);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(m: &Model, q: &mut [f64], n: &str, v: f64) {
        q[m.coord_id(n).unwrap()] = v;
    }

    #[test]
    fn lumbar_decomposition_inverts_the_model_hinges() {
        let m = Model::myoleg();
        let hat = m.body_id(HAT).unwrap();
        let mut q = vec![0.0; m.nq()];
        set(&m, &mut q, "pelvis_tilt", 0.2);
        set(&m, &mut q, "pelvis_list", -0.1);
        set(&m, &mut q, "pelvis_rotation", 0.7);
        for l in [[0.3, -0.2, 0.4], [-0.05, 0.6, -1.2], [1.0, 0.0, 0.0]] {
            set(&m, &mut q, "lumbar_extension", l[0]);
            set(&m, &mut q, "lumbar_bending", l[1]);
            set(&m, &mut q, "lumbar_rotation", l[2]);
            let p = m.forward(&q);
            let rel = p.body[0].rotation.inverse() * p.body[hat].rotation;
            let got = lumbar_from_relative(rel.to_rotation_matrix().matrix());
            for k in 0..3 {
                assert!((got[k] - l[k]).abs() < 1e-12, "{got:?} vs {l:?}");
            }
        }
    }

    #[test]
    fn upright_trunk_keeps_the_smoothed_pelvis_orientation() {
        // A pelvis that walks straight along a heading ramp while rolling ±4° and turning
        // ±5° at 0.9 Hz over 8 s: the HAT keeps the mean roll and tilt and follows the ramp.
        let m = Model::myoleg();
        let hat = m.body_id(HAT).unwrap();
        let fs = 100.0;
        let w = 2.0 * std::f64::consts::PI * 0.9;
        let mut q: Vec<Vec<f64>> = (0..800)
            .map(|i| {
                let t = i as f64 / fs;
                let mut f = vec![0.0; m.nq()];
                set(&m, &mut f, "pelvis_tx", 1.1 * t);
                set(
                    &m,
                    &mut f,
                    "pelvis_rotation",
                    0.05 * t + 0.087 * (w * t).sin(),
                );
                set(&m, &mut f, "pelvis_list", 0.07 * (w * t + 1.0).sin());
                set(&m, &mut f, "pelvis_tilt", -0.1 + 0.03 * (2.0 * w * t).sin());
                f
            })
            .collect();
        let pitch = apply_upright(&m, &mut q, fs, 2.0, TrunkPitch::PelvisMean, [1.0; 3]).unwrap();
        assert_eq!(pitch, 0.0);
        let mut worst: f64 = 0.0;
        for (i, f) in q.iter().enumerate().skip(200).take(400) {
            let t = i as f64 / fs;
            let mut want = vec![0.0; m.nq()];
            set(&m, &mut want, "pelvis_rotation", 0.05 * t);
            set(&m, &mut want, "pelvis_tilt", -0.1);
            let target = m.forward(&want).body[0].rotation;
            let got = m.forward(f).body[hat].rotation;
            worst = worst.max(got.angle_to(&target));
        }
        // Within 0.3° of upright in the interior (was up to 7° with the pelvis).
        assert!(worst.to_degrees() < 0.3, "{}°", worst.to_degrees());
    }

    #[test]
    fn balanced_trunk_puts_the_hat_over_the_hips() {
        // A pelvis tilted 12° forward, standing: balanced, the HAT's centre of mass is
        // over the mid-hip point (anterior offset 0); with the pelvis' tilt it is not.
        let m = Model::myoleg();
        let hat = m.body_id(HAT).unwrap();
        let hips = [m.body_id("femur_r").unwrap(), m.body_id("femur_l").unwrap()];
        let mut base = vec![0.0; m.nq()];
        set(&m, &mut base, "pelvis_tilt", -12f64.to_radians());
        let offset = |q: &[f64]| {
            let p = m.forward(q);
            let c = p.body[hat] * nalgebra::Point3::from(m.inertia[hat].com);
            let mid =
                0.5 * (p.body[hips[0]].translation.vector + p.body[hips[1]].translation.vector);
            c.x - mid.x
        };
        let mut q = vec![base.clone(); 50];
        let d = apply_upright(
            &m,
            &mut q,
            100.0,
            2.0,
            TrunkPitch::BalancedOverHips,
            [1.0; 3],
        )
        .unwrap();
        assert!(offset(&q[25]).abs() < 1e-6, "{}", offset(&q[25]));
        assert!(offset(&base).abs() > 0.02, "{}", offset(&base));
        // The lumbar extension is the pitch found; bending and rotation stay 0.
        let k = |n: &str| q[25][m.coord_id(n).unwrap()];
        assert!((k("lumbar_extension") - d).abs() < 1e-9);
        assert!(k("lumbar_bending").abs() < 1e-9 && k("lumbar_rotation").abs() < 1e-9);
    }

    #[test]
    fn resolution_of_the_setting() {
        assert_eq!(
            TrunkModel::Auto.resolve(true).unwrap(),
            TrunkSource::Measured
        );
        assert_eq!(
            TrunkModel::Auto.resolve(false).unwrap(),
            TrunkSource::Balanced
        );
        assert_eq!(
            TrunkModel::Balanced.resolve(true).unwrap(),
            TrunkSource::Balanced
        );
        assert_eq!(
            TrunkModel::Upright.resolve(true).unwrap(),
            TrunkSource::Upright
        );
        assert_eq!(
            TrunkModel::RigidWithPelvis.resolve(true).unwrap(),
            TrunkSource::RigidWithPelvis
        );
        let e = TrunkModel::Measured.resolve(false).unwrap_err().to_string();
        assert!(e.contains("trunk") && e.contains("measured"), "{e}");
        let u = unwrap(&[3.1, -3.1, -3.0]);
        assert!(
            (u[1] - (-3.1 + std::f64::consts::TAU)).abs() < 1e-12 && u[2] > 3.0,
            "{u:?}"
        );
    }
}
