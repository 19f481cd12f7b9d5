//! The per-frame projected Levenberg–Marquardt solver (eq. 2.23), the whole-trial IK
//! with optional marker-offset optimisation (eq. 2.27), residuals and filtering.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::settings::SolverSettings;
use crate::model::scaling::MarkerTable;
use crate::model::{Model, ModelError};

/// A marker attached to the model.
#[derive(Debug, Clone, Serialize)]
pub struct ModelMarker {
    pub name: String,
    /// Body index.
    pub body: usize,
    /// Position in the body frame, m.
    #[serde(serialize_with = "ser_vec3")]
    pub local: Vector3<f64>,
    /// Weight w_m in eq. 2.23.
    pub weight: f64,
    /// Foot marker (weighted `foot_weight`).
    pub foot: bool,
}

fn ser_vec3<S: serde::Serializer>(v: &Vector3<f64>, s: S) -> Result<S::Ok, S::Error> {
    [v.x, v.y, v.z].serialize(s)
}

/// Which marker goes on which segment.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MarkerSpec {
    pub name: String,
    /// Model body name (`torso`/`hat` for the HAT).
    pub segment: String,
    /// Foot marker.
    #[serde(default)]
    pub foot: bool,
}

/// Outcome of one frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameSolution {
    pub iterations: usize,
    /// Weighted cost Σ w ‖e‖².
    pub cost: f64,
    /// Markers used.
    pub n_markers: usize,
}

/// Box-constrained LM solve of eq. 2.23 for one frame; `q` is the warm start and result.
/// `locked[k]` holds coordinate k at its current value.
#[allow(clippy::too_many_arguments)]
pub fn solve_frame(
    model: &Model,
    markers: &[ModelMarker],
    targets: &[Vector3<f64>],
    q: &mut [f64],
    lo: &[f64],
    hi: &[f64],
    locked: &[bool],
    s: &SolverSettings,
) -> FrameSolution {
    let nq = model.nq();
    for k in 0..nq {
        q[k] = q[k].clamp(lo[k], hi[k]);
    }
    let used: Vec<usize> = (0..markers.len())
        .filter(|&i| targets[i].iter().all(|v| v.is_finite()))
        .collect();
    let n_markers = used.len();
    if n_markers == 0 {
        return FrameSolution {
            iterations: 0,
            cost: 0.0,
            n_markers,
        };
    }
    let eval = |q: &[f64]| -> f64 {
        let poses = model.forward(q);
        used.iter()
            .map(|&i| {
                let m = &markers[i];
                m.weight * (targets[i] - model.point_world(&poses, m.body, &m.local)).norm_squared()
            })
            .sum()
    };
    let mut jac = DMatrix::<f64>::zeros(3 * n_markers, nq);
    let mut e = DVector::<f64>::zeros(3 * n_markers);
    let mut lambda = s.lambda0;
    let mut cost = f64::INFINITY;
    let mut it = 0;
    let mut qn = q.to_vec();
    while it < s.max_iterations {
        it += 1;
        let poses = model.forward(q);
        jac.fill(0.0);
        let mut c = 0.0;
        for (r, &i) in used.iter().enumerate() {
            let m = &markers[i];
            let sw = m.weight.sqrt();
            let d = (targets[i] - model.point_world(&poses, m.body, &m.local)) * sw;
            c += d.norm_squared();
            e[3 * r] = d.x;
            e[3 * r + 1] = d.y;
            e[3 * r + 2] = d.z;
            model.add_point_jacobian(&poses, m.body, &m.local, sw, &mut jac, 3 * r);
        }
        cost = c;
        let h = jac.tr_mul(&jac);
        let g = jac.tr_mul(&e);
        let free: Vec<usize> = (0..nq)
            .filter(|&k| {
                let at_lo = q[k] <= lo[k] && g[k] < 0.0;
                let at_hi = q[k] >= hi[k] && g[k] > 0.0;
                !(locked[k] || at_lo || at_hi || h[(k, k)] <= 0.0)
            })
            .collect();
        if free.is_empty() {
            break;
        }
        let nf = free.len();
        let mut accepted = false;
        let mut small = false;
        for _ in 0..12 {
            let mut a = DMatrix::<f64>::zeros(nf, nf);
            let mut b = DVector::<f64>::zeros(nf);
            for (i, &ki) in free.iter().enumerate() {
                b[i] = g[ki];
                for (j, &kj) in free.iter().enumerate() {
                    a[(i, j)] = h[(ki, kj)];
                }
                a[(i, i)] += lambda * h[(ki, ki)] + lambda * 1e-9;
            }
            let Some(ch) = a.cholesky() else {
                lambda *= 4.0;
                continue;
            };
            let delta = ch.solve(&b);
            qn.copy_from_slice(q);
            let mut maxstep: f64 = 0.0;
            for (i, &k) in free.iter().enumerate() {
                qn[k] = (q[k] + delta[i]).clamp(lo[k], hi[k]);
                maxstep = maxstep.max((qn[k] - q[k]).abs());
            }
            let cn = eval(&qn);
            if cn <= cost {
                let rel = (cost - cn) / cost.max(1e-300);
                q.copy_from_slice(&qn);
                cost = cn;
                lambda = (lambda / 3.0).max(1e-12);
                accepted = true;
                small = maxstep < s.step_tol || rel < s.cost_tol;
                break;
            }
            lambda *= 4.0;
            if maxstep < s.step_tol {
                small = true;
                break;
            }
        }
        if !accepted || small {
            break;
        }
    }
    FrameSolution {
        iterations: it,
        cost,
        n_markers,
    }
}

/// Rotation R minimising Σ ‖R a_i + t − b_i‖² (Kabsch), for centred point sets.
pub fn kabsch(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<Isometry3<f64>> {
    if a.len() < 3 || a.len() != b.len() {
        return None;
    }
    let ca = a.iter().sum::<Vector3<f64>>() / a.len() as f64;
    let cb = b.iter().sum::<Vector3<f64>>() / b.len() as f64;
    let mut h = Matrix3::zeros();
    for (x, y) in a.iter().zip(b) {
        h += (y - cb) * (x - ca).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = Rotation3::from_matrix_unchecked(u * d * vt);
    let t = cb - r * ca;
    Some(Isometry3::from_parts(
        t.into(),
        UnitQuaternion::from_rotation_matrix(&r),
    ))
}

/// Set the pelvis coordinates (first 6) so the pelvis has world pose `h`.
pub fn set_pelvis_pose(model: &Model, q: &mut [f64], h: &Isometry3<f64>) {
    let base = model.bodies[0].quat;
    let m = (base.inverse() * h.rotation).to_rotation_matrix();
    let m = m.matrix();
    // M = Ry(a) Rz(b) Rx(c): M10 = sin b, M00 = cos a cos b, M20 = −sin a cos b,
    // M11 = cos b cos c, M12 = −cos b sin c.
    let b = m[(1, 0)].clamp(-1.0, 1.0).asin();
    let a = (-m[(2, 0)]).atan2(m[(0, 0)]);
    let c = (-m[(1, 2)]).atan2(m[(1, 1)]);
    q[3] = a;
    q[4] = b;
    q[5] = c;
    // Slides are applied before the rotations, in the base frame = lab axes.
    let t = h.translation.vector - model.bodies[0].pos;
    q[0] = t.x;
    q[1] = t.y;
    q[2] = t.z;
}

/// Initial q for a frame: pelvis from a Kabsch fit of pelvis markers, the rest 0 (knee at
/// its lower bound or 0, whichever is inside the range).
pub fn initial_guess(model: &Model, markers: &[ModelMarker], targets: &[Vector3<f64>]) -> Vec<f64> {
    let (lo, hi) = model.bounds();
    let mut q: Vec<f64> = (0..model.nq())
        .map(|k| 0.0f64.clamp(lo[k], hi[k]))
        .collect();
    let mut a = Vec::new();
    let mut b = Vec::new();
    for (m, t) in markers.iter().zip(targets) {
        if m.body == 0 && t.iter().all(|v| v.is_finite()) {
            a.push(m.local);
            b.push(*t);
        }
    }
    if let Some(h) = kabsch(&a, &b) {
        set_pelvis_pose(model, &mut q, &h);
    }
    q
}

/// Result of IK over a trial.
#[derive(Debug, Clone, Serialize)]
pub struct IkResult {
    /// Time of each frame, s.
    pub time: Vec<f64>,
    pub coord_names: Vec<String>,
    /// q per frame (rad, m).
    pub q: Vec<Vec<f64>>,
    /// q filtered (5 Hz zero-phase Butterworth by default).
    pub q_filtered: Vec<Vec<f64>>,
    pub segment_names: Vec<String>,
    /// Body poses per frame: \[x, y, z, qw, qx, qy, qz\].
    pub poses: Vec<Vec<[f64; 7]>>,
    pub marker_names: Vec<String>,
    /// Residual distance ‖e_m‖ per frame and marker, m (NaN = marker missing).
    pub residuals: Vec<Vec<f64>>,
    /// Per-frame RMS of the residual distances, m.
    pub rms: Vec<f64>,
    /// Solver iterations per frame.
    pub iterations: Vec<usize>,
    /// Markers as used (after registration and offset optimisation).
    pub markers: Vec<ModelMarker>,
    /// What moved the HAT: trunk markers, or a trunk model.
    pub trunk: crate::model::trunk::TrunkSource,
    /// The `upright` trunk's pitch added to the smoothed pelvis orientation, rad (+ =
    /// backwards); 0 otherwise.
    pub trunk_pitch_rad: f64,
}

/// Body poses per frame ([`IkResult::poses`]) of coordinates `q`.
pub fn poses_of(model: &Model, q: &[Vec<f64>]) -> Vec<Vec<[f64; 7]>> {
    q.iter()
        .map(|qf| model.forward(qf).body.iter().map(pose7).collect())
        .collect()
}

pub(super) fn pose7(h: &Isometry3<f64>) -> [f64; 7] {
    let t = h.translation.vector;
    let r = h.rotation;
    [t.x, t.y, t.z, r.w, r.i, r.j, r.k]
}

/// Lock flags of the coordinates for the IK: the lumbar coordinates are locked unless the
/// trunk is measured.
pub fn locked_coords(model: &Model, trunk: crate::model::trunk::TrunkSource) -> Vec<bool> {
    let lock = !trunk.is_measured();
    model
        .coords
        .iter()
        .map(|c| lock && c.name.starts_with("lumbar_"))
        .collect()
}

/// IK of every frame with fixed marker offsets.
pub fn ik_frames(
    model: &Model,
    markers: &[ModelMarker],
    table: &MarkerTable,
    locked: &[bool],
    s: &SolverSettings,
) -> (Vec<Vec<f64>>, Vec<usize>) {
    let (lo, hi) = model.bounds();
    let idx: Vec<Option<usize>> = markers.iter().map(|m| table.index(&m.name)).collect();
    let nan = Vector3::repeat(f64::NAN);
    let mut out = Vec::with_capacity(table.n_frames);
    let mut iters = Vec::with_capacity(table.n_frames);
    let mut q: Option<Vec<f64>> = None;
    let mut targets = vec![nan; markers.len()];
    for f in 0..table.n_frames {
        for (t, i) in targets.iter_mut().zip(&idx) {
            *t = i.map(|i| table.data[i][f]).unwrap_or(nan);
        }
        let mut qf = match &q {
            Some(prev) => prev.clone(),
            None => initial_guess(model, markers, &targets),
        };
        let sol = solve_frame(model, markers, &targets, &mut qf, &lo, &hi, locked, s);
        iters.push(sol.iterations);
        q = Some(qf.clone());
        out.push(qf);
    }
    (out, iters)
}

/// Residual distances and per-frame RMS.
pub fn residuals(
    model: &Model,
    markers: &[ModelMarker],
    table: &MarkerTable,
    q: &[Vec<f64>],
) -> (Vec<Vec<f64>>, Vec<f64>) {
    let idx: Vec<Option<usize>> = markers.iter().map(|m| table.index(&m.name)).collect();
    let mut res = Vec::with_capacity(q.len());
    let mut rms = Vec::with_capacity(q.len());
    for (f, qf) in q.iter().enumerate() {
        let poses = model.forward(qf);
        let mut row = Vec::with_capacity(markers.len());
        let (mut s, mut n) = (0.0, 0usize);
        for (m, i) in markers.iter().zip(&idx) {
            let d = match i {
                Some(i) if table.data[*i][f].iter().all(|v| v.is_finite()) => {
                    (table.data[*i][f] - model.point_world(&poses, m.body, &m.local)).norm()
                }
                _ => f64::NAN,
            };
            if d.is_finite() {
                s += d * d;
                n += 1;
            }
            row.push(d);
        }
        rms.push(if n > 0 {
            (s / n as f64).sqrt()
        } else {
            f64::NAN
        });
        res.push(row);
    }
    (res, rms)
}

/// One offset update (eq. 2.27 step for P): closed-form mean in the body frame, clamped to
/// `max_change` around `calib`.
pub fn update_offsets(
    model: &Model,
    markers: &mut [ModelMarker],
    calib: &[Vector3<f64>],
    table: &MarkerTable,
    q: &[Vec<f64>],
    max_change: f64,
) {
    let poses: Vec<_> = q.iter().map(|qf| model.forward(qf)).collect();
    for (k, m) in markers.iter_mut().enumerate() {
        let Some(i) = table.index(&m.name) else {
            continue;
        };
        let mut s = Vector3::zeros();
        let mut n = 0usize;
        for (f, p) in poses.iter().enumerate() {
            let x = table.data[i][f];
            if x.iter().all(|v| v.is_finite()) {
                s += p.body[m.body].inverse_transform_point(&x.into()).coords;
                n += 1;
            }
        }
        if n == 0 {
            continue;
        }
        let mut d = s / n as f64 - calib[k];
        if d.norm() > max_change {
            d *= max_change / d.norm();
        }
        m.local = calib[k] + d;
    }
}

/// Filter each coordinate over time (zero-phase Butterworth via [`crate::numeric::filter`]).
pub fn filter_coords(
    q: &[Vec<f64>],
    cutoff_hz: f64,
    rate_hz: f64,
) -> Result<Vec<Vec<f64>>, ModelError> {
    if q.is_empty() {
        return Ok(Vec::new());
    }
    let nq = q[0].len();
    let mut out = vec![vec![0.0; nq]; q.len()];
    for k in 0..nq {
        let col: Vec<f64> = q.iter().map(|r| r[k]).collect();
        let y = crate::numeric::filter::lowpass(&col, cutoff_hz, rate_hz)
            .map_err(|e| ModelError::Input(e.to_string()))?;
        for (o, v) in out.iter_mut().zip(y) {
            o[k] = v;
        }
    }
    Ok(out)
}
