//! The balanced trunk: lateral bending chosen so the body can stand on its stance foot.
//!
//! With no trunk data the `upright` model ([`crate::model::trunk`]) keeps the HAT level,
//! but the real trunk's lateral bending is what keeps the whole-body frontal-plane
//! dynamics consistent with the single stance foot: on the bundled walk the centre of
//! pressure the upright kinematics demand lies 46 mm (rms) from the stance foot's
//! centre line, the measured trunk's 14 mm, and the prediction needs residual
//! actuators in 201 of 337 frames instead of 38.
//!
//! `balance_trunk` adds a smooth lumbar-bending correction β(t) that moves the demanded
//! CoP back under the stance foot, using the kinematics and the mass model only (no
//! plate data):
//!
//! 1. Stance: the contact points' strength factors of the contact model
//!    ([`super::contact::point_states`], default [`ContactSettings`]) on the given
//!    kinematics; a frame whose active points all belong to one foot is single support.
//!    Its band reaches from those points' centroid `band` of the way to the outermost
//!    point on either side, medio-laterally.
//! 2. Demanded CoP: the root rows of `M q̈ + h` are the external wrench the ground must
//!    supply (force `F`, moment `M_o` about the pelvis origin, via the pelvis' rotational
//!    Jacobian); its CoP at the stance points' mean height is where `M_o + (o − p) × F`
//!    has no horizontal part.
//! 3. β(t) = Σ c_j B_j(t), cubic B-splines with knots every [`KNOT_S`] s; the
//!    medio-lateral CoP's Jacobian in c by finite differences; Gauss–Newton on the
//!    part of the CoP outside the band (active set re-evaluated), ridge
//!    [`RIDGE`] on c, [`ITERATIONS`] steps.
//!
//! Measured with `BAND=0.75 cargo run --release -p i2s-biomech --example trunk_variants
//! [FILE]` (the row "lower upright" is the default lower-body trunk; numbers in README).

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use super::contact::{point_states, ContactSet, ContactSettings};
use super::inverse::{body_motion, equations_of_motion, rotational_jacobian};
use crate::model::{Model, ModelError, Result};
use crate::numeric::spline::TrajectorySpline;

/// Knot spacing of the bending correction, s.
pub const KNOT_S: f64 = 0.1;
/// Ridge on the B-spline coefficients (m² of CoP per rad² of bending).
pub const RIDGE: f64 = 1e-2;
/// Gauss–Newton steps.
pub const ITERATIONS: usize = 6;
/// Default band (chosen on four walks of two labs, README).
pub const BAND: f64 = crate::ik::TRUNK_BALANCE_BAND;

/// What the balancing did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BalanceReport {
    /// Single-support frames.
    pub frames: usize,
    /// RMS distance of the demanded CoP outside the band, before and after, m.
    pub outside_rms_m: [f64; 2],
    /// Largest bending correction, rad.
    pub max_correction_rad: f64,
}

/// A single-support frame: its index, the medio-lateral and anterior bands of the
/// demanded CoP, and the stance points' mean height.
struct Stance {
    frame: usize,
    bands: [[f64; 2]; 2],
    z: f64,
}

/// Single-support frames. `axes` = [medio-lateral, anterior] unit vectors.
fn stance(
    model: &Model,
    q: &[Vec<f64>],
    rate_hz: f64,
    axes: &[Vector3<f64>; 2],
    band: f64,
    settings: &ContactSettings,
) -> Result<Vec<Stance>> {
    let set = ContactSet::myoleg(model, settings.points_per_foot)?;
    let sp = TrajectorySpline::new(q, rate_hz);
    let mut out = Vec::new();
    for k in 0..q.len() {
        let s = sp.state(k);
        let poses = model.forward(&s.q);
        let motion = body_motion(model, &poses, &s.q, &s.qd);
        let pts = point_states(model, &set, &poses, &motion, 1.0, settings);
        let active: Vec<usize> = (0..pts.len()).filter(|&i| pts[i].strength > 0.0).collect();
        let feet: Vec<usize> = active.iter().map(|&i| set.points[i].foot.index()).collect();
        if active.is_empty() || feet.iter().any(|&f| f != feet[0]) {
            continue;
        }
        // Around the points' centroid (where the grid's weight is), `band` of the way
        // to the outermost points on either side.
        let bands = axes.map(|a| {
            let ys: Vec<f64> = active.iter().map(|&i| pts[i].position.dot(&a)).collect();
            let (lo, hi) = ys
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &y| {
                    (l.min(y), h.max(y))
                });
            let c = ys.iter().sum::<f64>() / ys.len() as f64;
            [c - band * (c - lo), c + band * (hi - c)]
        });
        let z = active.iter().map(|&i| pts[i].position.z).sum::<f64>() / active.len() as f64;
        out.push(Stance { frame: k, bands, z });
    }
    Ok(out)
}

/// The demanded CoP (lab) in the frames `(frame, ground height)`.
fn demanded_cop(
    model: &Model,
    q: &[Vec<f64>],
    rate_hz: f64,
    ss: &[(usize, f64)],
) -> Vec<Vector3<f64>> {
    let sp = TrajectorySpline::new(q, rate_hz);
    ss.iter()
        .map(|&(k, zg)| {
            let s = sp.state(k);
            let poses = model.forward(&s.q);
            let e = equations_of_motion(model, &poses, &s.q, &s.qd);
            let tau = &e.mass * DVector::from_column_slice(&s.qdd) + &e.bias;
            let f = Vector3::new(tau[0], tau[1], tau[2]);
            let jw = rotational_jacobian(model, &poses, 0);
            let e3 = Matrix3::from_fn(|r, c| jw[(r, 3 + c)]);
            let mo = e3
                .transpose()
                .try_inverse()
                .map(|inv| inv * Vector3::new(tau[3], tau[4], tau[5]))
                .unwrap_or_else(Vector3::zeros);
            let o = poses.body[0].translation.vector;
            let dz = o.z - zg;
            Vector3::new(
                o.x - (mo.y + dz * f.x) / f.z,
                o.y - (dz * f.y - mo.x) / f.z,
                zg,
            )
        })
        .collect()
}

/// Cubic B-spline of unit knot spacing, centred at 0.
fn bspline(u: f64) -> f64 {
    let a = u.abs();
    if a < 1.0 {
        2.0 / 3.0 - a * a + 0.5 * a * a * a
    } else if a < 2.0 {
        (2.0 - a).powi(3) / 6.0
    } else {
        0.0
    }
}

/// Adds the balancing correction to `q_filtered` (and the same to `q`, the unfiltered
/// coordinates, when given): lateral bending against the medio-lateral CoP and, with
/// `sagittal`, lumbar extension against the anterior CoP. `model` is the dynamics model
/// (its inertias).
pub fn balance_trunk(
    model: &Model,
    q_filtered: &mut [Vec<f64>],
    q: Option<&mut [Vec<f64>]>,
    rate_hz: f64,
    band: f64,
    sagittal: bool,
    contact: &ContactSettings,
) -> Result<BalanceReport> {
    if !(0.0..=1.0).contains(&band) {
        return Err(ModelError::Input(format!(
            "trunk_balance_band = {band}: must be in [0, 1]"
        )));
    }
    let n = q_filtered.len();
    if n < 4 {
        return Err(ModelError::Input(
            "balanced trunk: fewer than 4 frames".into(),
        ));
    }
    let coords: Vec<usize> = if sagittal {
        vec![
            model.coord_id("lumbar_bending")?,
            model.coord_id("lumbar_extension")?,
        ]
    } else {
        vec![model.coord_id("lumbar_bending")?]
    };
    let (px, py) = (model.coord_id("pelvis_tx")?, model.coord_id("pelvis_ty")?);
    let d = Vector3::new(
        q_filtered[n - 1][px] - q_filtered[0][px],
        q_filtered[n - 1][py] - q_filtered[0][py],
        0.0,
    );
    let prog = d.try_normalize(1e-6).unwrap_or_else(Vector3::x);
    let axes = [Vector3::z().cross(&prog), prog];
    let ss = stance(model, q_filtered, rate_hz, &axes, band, contact)?;
    if ss.is_empty() {
        return Ok(BalanceReport {
            frames: 0,
            outside_rms_m: [0.0; 2],
            max_correction_rad: 0.0,
        });
    }
    let at: Vec<(usize, f64)> = ss.iter().map(|s| (s.frame, s.z)).collect();
    let na = coords.len();
    let knot = (KNOT_S * rate_hz).round().max(1.0);
    let nb = (n as f64 / knot).ceil() as usize + 3;
    let basis = |j: usize, k: usize| bspline(k as f64 / knot - (j as f64 - 1.0));
    // Residual: the CoP's distance outside its band, per frame and balanced axis.
    let outside = |cop: &[Vector3<f64>]| -> Vec<f64> {
        let mut r = Vec::with_capacity(cop.len() * na);
        for (a, axis) in axes.iter().enumerate().take(na) {
            for (p, s) in cop.iter().zip(&ss) {
                let y = p.dot(axis);
                let [lo, hi] = s.bands[a];
                r.push(if y < lo {
                    y - lo
                } else if y > hi {
                    y - hi
                } else {
                    0.0
                });
            }
        }
        r
    };
    let q0 = q_filtered.to_vec();
    let cop0 = demanded_cop(model, &q0, rate_hz, &at);
    let eps = 0.01;
    let nc = na * nb;
    let mut jac = DMatrix::zeros(ss.len() * na, nc);
    for (ci, &coord) in coords.iter().enumerate() {
        for j in 0..nb {
            let mut qj = q0.clone();
            for (k, f) in qj.iter_mut().enumerate() {
                f[coord] += eps * basis(j, k);
            }
            let c = demanded_cop(model, &qj, rate_hz, &at);
            for a in 0..na {
                for i in 0..ss.len() {
                    jac[(a * ss.len() + i, ci * nb + j)] = (c[i] - cop0[i]).dot(&axes[a]) / eps;
                }
            }
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let apply = |c: &DVector<f64>, q: &mut [Vec<f64>]| -> f64 {
        let mut worst: f64 = 0.0;
        for (k, f) in q.iter_mut().enumerate() {
            for (ci, &coord) in coords.iter().enumerate() {
                let v: f64 = (0..nb).map(|j| c[ci * nb + j] * basis(j, k)).sum();
                f[coord] += v;
                worst = worst.max(v.abs());
            }
        }
        worst
    };
    let mut res = outside(&cop0);
    let before = rms(&res);
    let mut c = DVector::zeros(nc);
    for _ in 0..ITERATIONS {
        let mut jj = jac.clone();
        for (i, r) in res.iter().enumerate() {
            if *r == 0.0 {
                jj.row_mut(i).fill(0.0);
            }
        }
        let a = jj.transpose() * &jj + DMatrix::identity(nc, nc) * RIDGE;
        let b = -(jj.transpose() * DVector::from_vec(res.clone())) - &c * RIDGE;
        let Some(dc) = a.lu().solve(&b) else {
            break;
        };
        c += dc;
        let mut qc = q0.clone();
        apply(&c, &mut qc);
        res = outside(&demanded_cop(model, &qc, rate_hz, &at));
    }
    let worst = apply(&c, q_filtered);
    if let Some(q) = q {
        apply(&c, q);
    }
    Ok(BalanceReport {
        frames: ss.len(),
        outside_rms_m: [before, rms(&res)],
        max_correction_rad: worst,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::trunk::TrunkSource;

    /// Standing still (any posture, no motion): the demanded CoP is the whole-body
    /// centre of mass projected on the ground, whatever the ground height.
    #[test]
    fn static_posture_demands_the_cop_under_the_centre_of_mass() {
        let m = Model::myoleg();
        let mut q = vec![0.0; m.nq()];
        for (n, v) in [
            ("pelvis_tz", 0.95),
            ("pelvis_list", 0.08),
            ("lumbar_bending", -0.2),
            ("hip_adduction_r", 0.1),
            ("knee_angle_l", 0.4),
        ] {
            q[m.coord_id(n).unwrap()] = v;
        }
        let frames = vec![q.clone(); 8];
        let cop = demanded_cop(&m, &frames, 100.0, &[(3, 0.0), (4, 0.05)]);
        let com = m.com(&m.forward(&q));
        for c in cop {
            assert!(
                (c.x - com.x).abs() < 1e-9 && (c.y - com.y).abs() < 1e-9,
                "{c:?} vs {com:?}"
            );
        }
    }

    /// The bundled walk with the lower-body set (trunk modelled): balancing brings the
    /// demanded CoP within the stance band (outside part down by 3× or more) with a
    /// bending correction of a few degrees, and changes only the lumbar bending.
    #[test]
    fn balancing_the_bundled_walk_keeps_the_demanded_cop_over_the_stance_foot() {
        let set = crate::trial::MarkerSet::builtin("plug_in_gait_lower_body").unwrap();
        let build = |s: &crate::assemble::AssembleSettings| {
            let (b, p) = (crate::testdata::bytes(), crate::testdata::PATH);
            crate::assemble::TrialData::build(b, p, &set, s, None, None).unwrap()
        };
        let s = crate::assemble::AssembleSettings {
            arm_swing: false,
            ..Default::default()
        };
        let d = build(&s);
        assert_eq!(d.reference.ik.trunk, TrunkSource::Balanced);
        let r = d.trunk_balance.expect("balanced");
        assert!(r.frames > 100, "{r:?}");
        assert!(r.outside_rms_m[1] < r.outside_rms_m[0] / 3.0, "{r:?}");
        assert!(r.max_correction_rad.to_degrees() < 10.0, "{r:?}");
        // The same walk, upright: identical but for the lumbar bending.
        let up = crate::assemble::AssembleSettings {
            ik: crate::ik::IkSettings {
                trunk: crate::model::trunk::TrunkModel::Upright,
                ..Default::default()
            },
            ..s
        };
        let u = build(&up);
        let bend = d.reference.model.coord_id("lumbar_bending").unwrap();
        for (a, b) in d
            .reference
            .ik
            .q_filtered
            .iter()
            .zip(&u.reference.ik.q_filtered)
        {
            for k in 0..a.len() {
                if k != bend {
                    assert_eq!(a[k], b[k], "coordinate {k}");
                }
            }
        }
    }
}
