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
//! 1. Stance: the contact points' strength factors ([`super::contact::point_states`],
//!    the study's grid) on the given kinematics, with the stance windows of
//!    [`stance_contact`] — not the GRF prediction's own, more liberal ones; a frame whose
//!    active points all belong to one foot is single support. Its band reaches from those
//!    points' centroid `band` of the way to the outermost point on either side,
//!    medio-laterally.
//!
//!    Why separate windows: the prediction's windows were widened to tolerate foot
//!    posture errors (issue 13; a point counts up to 0.65 m/s), and a foot then counts
//!    as in contact well into its swing, so fewer frames are single support and the
//!    bands include rolling-off points. With the prediction's windows the bundled walk's
//!    lower-body Mx fell from r .25 to −.22 and Fy from .66 to .54
//!    (`coordinator run studies/lower_body.toml`). The band was chosen with the windows
//!    of [`stance_contact`], which the thesis prints for its model.
//! 2. Demanded CoP: the root rows of `M q̈ + h` are the external wrench the ground must
//!    supply, computed without the mass matrix as the Newton–Euler sum over the bodies
//!    ([`super::inverse::newton_euler_wrench`]: force `F = Σ m_i (a_i − g)`, moment `M_o`
//!    about the pelvis origin `o`); its CoP at the stance points' mean height is where
//!    `M_o + (o − p) × F` has no horizontal part. q, q̇, q̈ come from the interpolating
//!    spline of the coordinates ([`TrajectorySpline`]).
//! 3. β(t) = Σ c_j B_j(t), cubic B-splines with knots every [`KNOT_S`] s; the
//!    medio-lateral CoP's Jacobian in c by finite differences (step 0.01 rad); Gauss–Newton
//!    on the part of the CoP outside the band (active set re-evaluated), ridge [`RIDGE`]
//!    on c, [`ITERATIONS`] steps.
//!
//! # Cost
//! Only the lumbar coordinates change, so per stance frame the state of the other
//! coordinates and the wrench of the bodies the lumbar joint does not move (pelvis,
//! legs) are computed once; a CoP evaluation then redoes the kinematics and the wrench of
//! the trunk alone. A Jacobian column re-splines one coordinate: the spline is global, but
//! a change of the samples inside the B-spline's support (4 knots) decays by 2 − √3 per
//! frame outside it, and where it has vanished in floating point the state, hence the CoP,
//! is bit for bit the unbalanced one: those frames (most of them) are skipped as exact
//! zeros. The result is the dense finite-difference scheme's up to rounding (< 1e-13 rad
//! on the bundled walk, lateral and sagittal), in a tenth of its time or less.
//!
//! Measured with `BAND=0.75 cargo run --release -p i2s-biomech --example trunk_variants
//! [FILE]` (the row "lower upright" is the default lower-body trunk; numbers in README).

use nalgebra::{DMatrix, DVector, Vector3};

use super::contact::{point_states, ContactSet, ContactSettings};
use super::inverse::{body_motion, chain_columns, cop_at_height, newton_euler_wrench};
use crate::model::{Model, ModelError, Result};
use crate::numeric::spline::{CubicSpline, State, TrajectorySpline};

/// Knot spacing of the bending correction, s.
pub const KNOT_S: f64 = 0.1;
/// Ridge on the B-spline coefficients (m² of CoP per rad² of bending).
pub const RIDGE: f64 = 1e-2;
/// Gauss–Newton steps.
pub const ITERATIONS: usize = 6;
/// Default band (chosen on four walks of two labs, README).
pub const BAND: f64 = crate::ik::TRUNK_BALANCE_BAND;

/// The contact windows that decide stance and the bands (module docs): the height
/// window `[−0.10, 0.03]` m, the velocity limit 0.5 m/s and transition ratios `[0.5,
/// 0.5]` (the thesis' printed values), on the grid of `contact` (its point count).
pub fn stance_contact(contact: &ContactSettings) -> ContactSettings {
    ContactSettings {
        height_window_m: [-0.10, 0.03],
        velocity_limit: 0.5,
        transition_ratios: [0.5, 0.5],
        ..*contact
    }
}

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

/// Single-support frames of the trajectory `sp`. `axes` = [medio-lateral, anterior]
/// unit vectors.
fn stance(
    model: &Model,
    sp: &TrajectorySpline,
    axes: &[Vector3<f64>; 2],
    band: f64,
    settings: &ContactSettings,
) -> Result<Vec<Stance>> {
    let set = ContactSet::myoleg(model, settings.points_per_foot)?;
    let mut out = Vec::new();
    for k in 0..sp.n_frames {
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

/// One frame of [`Demand`]: the state of the unbalanced trajectory and the wrench of the
/// bodies the balanced coordinates do not move.
struct DemandFrame {
    frame: usize,
    /// Ground height: the stance points' mean height.
    z: f64,
    state: State,
    /// Root body origin at `state` (the moment's reference).
    origin: Vector3<f64>,
    /// Force and moment about `origin` the unmoved bodies need ([`newton_euler_wrench`]).
    fixed: [Vector3<f64>; 2],
}

/// The demanded CoP at a set of frames as a function of the balanced coordinates alone:
/// the other coordinates' q, q̇, q̈ are those of the unbalanced trajectory, so the bodies
/// the balanced coordinates do not move (pelvis and legs for the lumbar joint) keep
/// their part of the wrench, computed once per frame.
struct Demand<'a> {
    model: &'a Model,
    /// The balanced coordinates.
    coords: &'a [usize],
    /// Bodies a balanced coordinate moves (its joint is in their chain).
    moved: Vec<usize>,
    /// `moved` and their ancestors: the bodies whose motion is needed.
    needed: Vec<bool>,
    rate_hz: f64,
    frames: Vec<DemandFrame>,
}

impl<'a> Demand<'a> {
    /// At the frames `(frame, ground height)` of the trajectory `sp`.
    fn new(
        model: &'a Model,
        sp: &TrajectorySpline,
        coords: &'a [usize],
        at: &[(usize, f64)],
    ) -> Self {
        let moved: Vec<usize> = (0..model.bodies.len())
            .filter(|&b| chain_columns(model, b).iter().any(|c| coords.contains(c)))
            .collect();
        let mut needed = vec![false; model.bodies.len()];
        for &b in &moved {
            let mut a = Some(b);
            while let Some(i) = a {
                needed[i] = true;
                a = model.bodies[i].parent;
            }
        }
        let frames = at
            .iter()
            .map(|&(frame, z)| {
                let state = sp.state(frame);
                let poses = model.forward(&state.q);
                let motion = model.motion(&poses, &state.q, &state.qd, &state.qdd, None);
                let origin = poses.body[0].translation.vector;
                let unmoved = (0..model.bodies.len()).filter(|b| !moved.contains(b));
                let (f, m) = newton_euler_wrench(model, &poses, &motion, unmoved, &origin);
                DemandFrame {
                    frame,
                    z,
                    state,
                    origin,
                    fixed: [f, m],
                }
            })
            .collect();
        Demand {
            model,
            coords,
            moved,
            needed,
            rate_hz: sp.rate_hz,
            frames,
        }
    }

    /// The balanced coordinates' (q, q̇, q̈) at frame `i` of the unbalanced trajectory.
    fn unbalanced(&self, i: usize) -> Vec<[f64; 3]> {
        let s = &self.frames[i].state;
        self.coords
            .iter()
            .map(|&c| [s.q[c], s.qd[c], s.qdd[c]])
            .collect()
    }

    /// (q, q̇, q̈) at frame `i` of the spline `sp` of one coordinate (sampled like the
    /// trajectory: the same times as [`TrajectorySpline::state`]).
    fn splined(&self, sp: &CubicSpline, i: usize) -> [f64; 3] {
        let (v, d, dd) = sp.eval(self.frames[i].frame as f64 / self.rate_hz);
        [v, d, dd]
    }

    /// The demanded CoP (lab) at frame `i` with the balanced coordinates at `values`: the
    /// net wrench `F`, `M_o` (root rows of `M q̈ + h`, [`newton_euler_wrench`]) has no
    /// horizontal moment about the CoP at ground height, `M_o + (o − p) × F`.
    fn cop(&self, i: usize, values: &[[f64; 3]]) -> Vector3<f64> {
        let fr = &self.frames[i];
        let mut s = fr.state.clone();
        for (&c, v) in self.coords.iter().zip(values) {
            [s.q[c], s.qd[c], s.qdd[c]] = *v;
        }
        let model = self.model;
        let poses = model.forward(&s.q);
        let motion = model.motion(&poses, &s.q, &s.qd, &s.qdd, Some(&self.needed));
        let o = poses.body[0].translation.vector;
        let (fm, mm) = newton_euler_wrench(model, &poses, &motion, self.moved.iter().copied(), &o);
        let [f0, m0] = fr.fixed;
        let f = fm + f0;
        let mo = mm + m0 + (fr.origin - o).cross(&f0);
        cop_at_height(&f, &mo, &o, fr.z)
    }

    /// The demanded CoP at every frame of the unbalanced trajectory.
    fn unbalanced_cops(&self) -> Vec<Vector3<f64>> {
        (0..self.frames.len())
            .map(|i| self.cop(i, &self.unbalanced(i)))
            .collect()
    }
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
    let sp = TrajectorySpline::new(q_filtered, rate_hz);
    let ss = stance(model, &sp, &axes, band, &stance_contact(contact))?;
    if ss.is_empty() {
        return Ok(BalanceReport {
            frames: 0,
            outside_rms_m: [0.0; 2],
            max_correction_rad: 0.0,
        });
    }
    let at: Vec<(usize, f64)> = ss.iter().map(|s| (s.frame, s.z)).collect();
    let demand = Demand::new(model, &sp, &coords, &at);
    let na = coords.len();
    let knot = (KNOT_S * rate_hz).round().max(1.0);
    let nb = (n as f64 / knot).ceil() as usize + 3;
    let basis = |j: usize, k: usize| bspline(k as f64 / knot - (j as f64 - 1.0));
    // The correction of balanced coordinate `ci` at frame `k`.
    let correction = |c: &DVector<f64>, ci: usize, k: usize| -> f64 {
        (0..nb).map(|j| c[ci * nb + j] * basis(j, k)).sum()
    };
    // The spline of balanced coordinate `ci` of `q_filtered` plus `add(k)` at frame k.
    let h = 1.0 / rate_hz;
    let q0 = &*q_filtered;
    let spline_plus = |ci: usize, add: &dyn Fn(usize) -> f64| {
        let y: Vec<f64> = (0..n).map(|k| q0[k][coords[ci]] + add(k)).collect();
        CubicSpline::new(0.0, h, &y)
    };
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
    let cop0 = demand.unbalanced_cops();
    let eps = 0.01;
    let nc = na * nb;
    let mut jac = DMatrix::zeros(ss.len() * na, nc);
    for ci in 0..na {
        for j in 0..nb {
            // The interpolating spline is global, but the effect of a local change of the
            // samples decays by 2 − √3 per frame: where it has vanished in floating point
            // the state, hence the CoP, is bit for bit the unbalanced one (a zero entry).
            let spj = spline_plus(ci, &|k| eps * basis(j, k));
            for i in 0..ss.len() {
                let mut v = demand.unbalanced(i);
                let x = demand.splined(&spj, i);
                if v[ci] == x {
                    continue;
                }
                v[ci] = x;
                let c = demand.cop(i, &v);
                for a in 0..na {
                    jac[(a * ss.len() + i, ci * nb + j)] = (c - cop0[i]).dot(&axes[a]) / eps;
                }
            }
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let apply = |c: &DVector<f64>, q: &mut [Vec<f64>]| -> f64 {
        let mut worst: f64 = 0.0;
        for (k, f) in q.iter_mut().enumerate() {
            for (ci, &coord) in coords.iter().enumerate() {
                let v = correction(c, ci, k);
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
        let splines: Vec<CubicSpline> = (0..na)
            .map(|ci| spline_plus(ci, &|k| correction(&c, ci, k)))
            .collect();
        let cop: Vec<Vector3<f64>> = (0..ss.len())
            .map(|i| {
                let v: Vec<[f64; 3]> = splines.iter().map(|s| demand.splined(s, i)).collect();
                demand.cop(i, &v)
            })
            .collect();
        res = outside(&cop);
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
        let sp = TrajectorySpline::new(&frames, 100.0);
        let coords = [m.coord_id("lumbar_bending").unwrap()];
        let cop = Demand::new(&m, &sp, &coords, &[(3, 0.0), (4, 0.05)]).unbalanced_cops();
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
