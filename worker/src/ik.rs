//! Marker-based inverse kinematics (thesis §2.3.1, §3.2.4): the reference kinematics.
//!
//! # Per-frame problem (eq. 2.23)
//! `q̂(t) = argmin_q Σ_m w_m ‖r_m^exp(t) − r_m(q)‖²` subject to `q_lo ≤ q ≤ q_hi`
//! (the MyoLeg joint ranges; eq. 2.3 as hard box constraints), with `r_m(q) = H_b(q)·p_m`
//! the model position of marker m fixed at `p_m` on body b, and `w_m = foot_weight` (3 by
//! default) for foot markers, 1 otherwise. Missing (NaN) markers drop out of that frame.
//!
//! Solver: projected Levenberg–Marquardt. With the residual `e = r^exp − r(q)`, the
//! analytic Jacobian `J = ∂r/∂q` ([`Model::point_jacobian`]) and `W = diag(w)`, each step
//! solves `(JᵀWJ + λ diag(JᵀWJ) + λ ε I) δ = JᵀW e` over the free coordinates — those not
//! locked and not sitting on a bound with the gradient pushing outward — then projects
//! `q + δ` onto the box; a step is kept if the cost drops (λ ÷ 3), else λ × 4.
//! Warm start from the previous frame; the first frame starts from a Kabsch fit of the
//! pelvis markers. Convergence: ‖δ‖∞ < `step_tol` or relative cost decrease <
//! `cost_tol`.
//!
//! # Marker offsets (eq. 2.27, optional)
//! Alternation over the whole trial: IK of all frames with the offsets P fixed, then for
//! each marker the closed-form minimiser of Σ_t ‖r^exp(t) − H_b(q̂(t))·p‖², i.e.
//! `p = mean_t H_b(q̂(t))⁻¹ r^exp(t)`, constrained (Π(P)) to stay within
//! `max_offset_change` of its calibrated position; repeated `offset_iterations` times.
//!
//! # Output
//! q(t) with names, segment poses, per-marker residual distances, per-frame RMS
//! `√(Σ_m ‖e_m‖² / n_m)` (unweighted, metres), and q filtered with the same 5 Hz
//! 2nd-order zero-phase Butterworth used downstream ([`crate::filter::lowpass`]).
//! Angles are radians inside, degrees in CSV; translations metres.

use crate::model::registration::{self, RegistrationOptions};
use crate::model::scaling::{Anthropometry, JointCentres, Landmarks, MarkerTable, ScaleReport};
use crate::model::{Model, ModelError, HAT};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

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

/// Per-frame solver settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverSettings {
    /// Maximum LM iterations per frame.
    pub max_iterations: usize,
    /// Stop when the largest step component is below this (rad or m).
    pub step_tol: f64,
    /// Stop when the relative cost decrease is below this.
    pub cost_tol: f64,
    /// Initial damping λ.
    pub lambda0: f64,
}

impl Default for SolverSettings {
    fn default() -> Self {
        SolverSettings {
            max_iterations: 100,
            step_tol: 1e-9,
            cost_tol: 1e-12,
            lambda0: 1e-3,
        }
    }
}

/// IK settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IkSettings {
    /// Weight of foot markers (thesis: 3).
    pub foot_weight: f64,
    /// Weight of all other markers.
    pub marker_weight: f64,
    /// Per-frame solver.
    pub solver: SolverSettings,
    /// Marker registration (calibration frames).
    pub registration: RegistrationOptions,
    /// Alternations of the marker-offset optimisation (eq. 2.27); 0 = off.
    pub offset_iterations: usize,
    /// Largest allowed move of a marker from its calibrated position, m (Π(P)).
    pub max_offset_change: f64,
    /// Low-pass cutoff for the filtered coordinates, Hz.
    pub filter_cutoff_hz: f64,
    /// Lock the lumbar joint (HAT rigid on the pelvis). `None` = lock iff no marker is on the
    /// torso.
    pub lock_lumbar: Option<bool>,
    /// Place the HAT's head, thorax and arm segments (Dumas 2007) by the upper-body markers
    /// at the calibration frames when the trial has them (C7 and CLAV at least); else, or
    /// when false, the neutral default HAT.
    pub hat_from_markers: bool,
    /// Segment mass convention. `dumas2007` (default, for dynamics) or `plug_in_gait`:
    /// Vicon Plug-in-Gait's Dempster masses and CoM positions for all segments, the thorax
    /// on PiG's thorax axis through CLAV ([`crate::model::bsip::plug_in_gait_inertias`]),
    /// so that the whole-body CoM is comparable with Vicon's `CentreOfMass`. Applied only
    /// with `hat_from_markers` and C7, CLAV, T10, STRN registered on the torso; else Dumas
    /// (see [`ScaleReport::mass_convention`]).
    pub mass_convention: crate::model::bsip::MassConvention,
}

impl Default for IkSettings {
    fn default() -> Self {
        IkSettings {
            foot_weight: 3.0,
            marker_weight: 1.0,
            solver: SolverSettings::default(),
            registration: RegistrationOptions::default(),
            offset_iterations: 0,
            max_offset_change: 0.03,
            filter_cutoff_hz: 5.0,
            lock_lumbar: None,
            hat_from_markers: true,
            mass_convention: crate::model::bsip::MassConvention::Dumas2007,
        }
    }
}

impl IkSettings {
    /// Check ranges; names the bad field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |f: &str| Err(ModelError::Input(format!("ik.{f} out of range")));
        if !(self.foot_weight > 0.0 && self.foot_weight.is_finite()) {
            return bad("foot_weight");
        }
        if !(self.marker_weight > 0.0 && self.marker_weight.is_finite()) {
            return bad("marker_weight");
        }
        if self.solver.max_iterations == 0 {
            return bad("solver.max_iterations");
        }
        if self.solver.lambda0.is_nan() || self.solver.lambda0 <= 0.0 {
            return bad("solver.lambda0");
        }
        if self.max_offset_change.is_nan() || self.max_offset_change < 0.0 {
            return bad("max_offset_change");
        }
        if self.filter_cutoff_hz.is_nan() || self.filter_cutoff_hz <= 0.0 {
            return bad("filter_cutoff_hz");
        }
        Ok(())
    }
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
    /// Whether the lumbar joint was locked (HAT rigid with the pelvis).
    pub hat_rigid: bool,
}

fn pose7(h: &Isometry3<f64>) -> [f64; 7] {
    let t = h.translation.vector;
    let r = h.rotation;
    [t.x, t.y, t.z, r.w, r.i, r.j, r.k]
}

/// Lumbar lock flags for a marker list.
pub fn locked_coords(
    model: &Model,
    markers: &[ModelMarker],
    lock_lumbar: Option<bool>,
) -> Vec<bool> {
    let torso = model.body_id(HAT).ok();
    let lock = lock_lumbar.unwrap_or_else(|| !markers.iter().any(|m| Some(m.body) == torso));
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

/// Filter each coordinate over time (zero-phase Butterworth via [`crate::filter`]).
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
        let y = crate::filter::lowpass(&col, cutoff_hz, rate_hz)
            .map_err(|e| ModelError::Input(e.to_string()))?;
        for (o, v) in out.iter_mut().zip(y) {
            o[k] = v;
        }
    }
    Ok(out)
}

/// The subject model and its IK.
#[derive(Debug, Clone)]
pub struct Reference {
    pub model: Model,
    pub joint_centres: JointCentres,
    pub scale: ScaleReport,
    pub ik: IkResult,
    /// HAT landmarks from the upper-body markers (calibration frames), if the trial has
    /// them: what placed the HAT's parts ([`crate::model::bsip::hat_inertia`]).
    pub upper_body: Option<crate::model::bsip::UpperBody>,
    /// The subject measurements the model was scaled with.
    pub anthropometry: Anthropometry,
    /// The landmark marker names used.
    pub landmarks: Landmarks,
    /// The trial's markers outside the marker set (head, arms) in the frame of the IK
    /// (same ground correction), not gap-filled; filled by
    /// [`crate::check::load_reference`], empty otherwise.
    pub upper_markers: Vec<crate::trial::MarkerTrack>,
}

impl Reference {
    /// The same reference for body mass `mass_kg`: every segment mass and inertia scales
    /// with the body mass (Dumas 2007 and the Plug-in-Gait fractions are fractions of it,
    /// on unchanged segment lengths), and nothing else depends on it — no new IK.
    pub fn rescale_body_mass(&mut self, mass_kg: f64) {
        let k = mass_kg / self.anthropometry.body_mass;
        for b in &mut self.model.inertia {
            b.mass *= k;
            b.inertia *= k;
        }
        self.anthropometry.body_mass = mass_kg;
    }
}

/// Full reference-kinematics pipeline on marker data: scale, register markers, IK (with
/// optional offset optimisation), residuals, filtering.
#[allow(clippy::too_many_arguments)]
pub fn reference_kinematics(
    base: &Model,
    table: &MarkerTable,
    specs: &[MarkerSpec],
    landmarks: &Landmarks,
    anthro: &Anthropometry,
    rate_hz: f64,
    first_frame_time: f64,
    s: &IkSettings,
) -> Result<Reference, ModelError> {
    s.validate()?;
    if table.n_frames == 0 {
        return Err(ModelError::Input("no frames".into()));
    }
    let frames = s.registration.frames(table.n_frames);
    let mut anthro = anthro.clone();
    anthro.mass_fractions = s.mass_convention.fractions();
    let anthro = &anthro;
    let (model, jc, mut scale) =
        crate::model::scaling::scale_to_subject(base, table, landmarks, anthro, &frames)?;
    if s.mass_convention == crate::model::bsip::MassConvention::Winter2009 {
        scale.mass_convention = s.mass_convention;
    }
    // Upper-body markers that are not IK markers are registered on the HAT too, only to
    // place its segments (mass distribution of the HAT, [`crate::model::bsip::hat_inertia`]).
    let mut all_specs = specs.to_vec();
    if s.hat_from_markers {
        for n in registration::upper_body_names(landmarks) {
            if table.index(&n).is_some() && !all_specs.iter().any(|x| x.name == n) {
                all_specs.push(MarkerSpec {
                    name: n,
                    segment: HAT.into(),
                    foot: false,
                });
            }
        }
    }
    let registered = registration::register_markers(
        &model, table, &all_specs, &jc, landmarks, anthro, &frames, s,
    )?;
    let mut model = model;
    let mut upper_body = None;
    if s.hat_from_markers {
        if let Some(ub) = registration::upper_body(&model, &registered, landmarks, anthro) {
            upper_body = Some(ub.clone());
            let hat = model.body_id(HAT)?;
            let bo = anthro.bsip();
            model.inertia[hat] = crate::model::bsip::hat_inertia(&bo, Some(&ub));
            scale.hat_from_markers = true;
            if s.mass_convention == crate::model::bsip::MassConvention::PlugInGait {
                if let Some(v) =
                    crate::model::bsip::plug_in_gait_inertias(&model, &bo, &model.inertia, &ub)
                {
                    model.inertia = v;
                    scale.mass_convention = crate::model::bsip::MassConvention::PlugInGait;
                }
            }
        }
    }
    scale.hat_com = {
        let h = model.inertia[model.body_id(HAT)?];
        [h.com.x, h.com.y, h.com.z]
    };
    let mut markers: Vec<ModelMarker> = registered
        .into_iter()
        .filter(|m| specs.iter().any(|x| x.name == m.name))
        .collect();
    let locked = locked_coords(&model, &markers, s.lock_lumbar);
    let (mut q, mut iters) = ik_frames(&model, &markers, table, &locked, &s.solver);
    let calib: Vec<Vector3<f64>> = markers.iter().map(|m| m.local).collect();
    for _ in 0..s.offset_iterations {
        update_offsets(&model, &mut markers, &calib, table, &q, s.max_offset_change);
        (q, iters) = ik_frames(&model, &markers, table, &locked, &s.solver);
    }
    let (res, rms) = residuals(&model, &markers, table, &q);
    let q_filtered = filter_coords(&q, s.filter_cutoff_hz, rate_hz)?;
    let poses = q
        .iter()
        .map(|qf| model.forward(qf).body.iter().map(pose7).collect())
        .collect();
    let ik = IkResult {
        time: (0..table.n_frames)
            .map(|f| first_frame_time + f as f64 / rate_hz)
            .collect(),
        coord_names: model.coords.iter().map(|c| c.name.clone()).collect(),
        q,
        q_filtered,
        segment_names: model.bodies.iter().map(|b| b.name.clone()).collect(),
        poses,
        marker_names: markers.iter().map(|m| m.name.clone()).collect(),
        residuals: res,
        rms,
        iterations: iters,
        hat_rigid: locked.iter().any(|&l| l),
        markers,
    };
    Ok(Reference {
        model,
        joint_centres: jc,
        scale,
        ik,
        upper_body,
        anthropometry: anthro.clone(),
        landmarks: landmarks.clone(),
        upper_markers: Vec::new(),
    })
}

/// Marker specs from a [`crate::trial::MarkerSet`] (segment and foot flag per marker).
/// The set's per-marker `weight` and `foot_weight` are not used here: IK weights come from
/// [`IkSettings`].
pub fn specs_from_markerset(ms: &crate::trial::MarkerSet) -> Vec<MarkerSpec> {
    ms.markers
        .iter()
        .map(|(name, d)| MarkerSpec {
            name: name.clone(),
            segment: d.segment.clone(),
            foot: d.foot,
        })
        .collect()
}

/// Marker table from trial marker tracks (m, NaN = missing).
pub fn table_from_tracks(tracks: &[crate::trial::MarkerTrack]) -> Result<MarkerTable, ModelError> {
    MarkerTable::from_tracks(
        tracks
            .iter()
            .map(|t| (t.name.as_str(), t.positions.as_slice())),
    )
}

/// Anthropometry from a trial's subject data (mass, height from `PROCESSING`). Knee and
/// ankle widths are not kept by [`crate::trial::Trial`]; pass the file's parameter table
/// (`trial::c3d::ParamTable::parse(bytes)`) to read `PROCESSING:{R,L}KneeWidth` /
/// `{R,L}AnkleWidth` (mm), else they stay `None` and [`Anthropometry`]'s defaults apply.
/// Sex is not recorded in C3D: the default (male) table is used.
pub fn anthropometry_from_trial(
    trial: &crate::trial::Trial,
    params: Option<&crate::trial::c3d::ParamTable>,
) -> Anthropometry {
    let d = Anthropometry::default();
    let w = |n: &str| {
        params
            .and_then(|p| p.float("PROCESSING", n))
            .filter(|v| v.is_finite() && *v > 0.0)
            .map(|v| v / 1000.0)
    };
    Anthropometry {
        body_mass: trial.subject.mass_kg.unwrap_or(d.body_mass),
        stature: trial.subject.height_m.unwrap_or(d.stature),
        knee_width: [w("RKneeWidth"), w("LKneeWidth")],
        ankle_width: [w("RAnkleWidth"), w("LAnkleWidth")],
        ..d
    }
}

/// Scaling landmarks from a marker set's `[landmarks]` (thigh/shank markers as the set
/// names them, else Plug-in-Gait's THI/TIB; the upper-body names keep the Plug-in-Gait
/// defaults of [`Landmarks`]).
pub fn landmarks_from_markerset(ms: &crate::trial::MarkerSet) -> Landmarks {
    let l = &ms.landmarks;
    let pair = |r: &str, l: &str| [r.to_string(), l.to_string()];
    let d = Landmarks::default();
    let or = |v: &Option<String>, default: &String| v.clone().unwrap_or_else(|| default.clone());
    Landmarks {
        thigh: [or(&l.r_thigh, &d.thigh[0]), or(&l.l_thigh, &d.thigh[1])],
        tibia: [or(&l.r_tibia, &d.tibia[0]), or(&l.l_tibia, &d.tibia[1])],
        asis: pair(&l.r_asis, &l.l_asis),
        psis: match (&l.r_psis, &l.l_psis) {
            (Some(r), Some(lp)) => Some(pair(r, lp)),
            _ => None,
        },
        sacrum: l.sacrum.clone(),
        knee: pair(&l.r_knee, &l.l_knee),
        ankle: pair(&l.r_ankle, &l.l_ankle),
        heel: pair(&l.r_heel, &l.l_heel),
        toe: pair(&l.r_toe, &l.l_toe),
        ..Landmarks::default()
    }
}

/// The reference pipeline on a loaded trial (pure): markers via [`table_from_tracks`],
/// specs via [`specs_from_markerset`], landmarks via [`landmarks_from_markerset`],
/// anthropometry via [`anthropometry_from_trial`] without widths (defaults), bundled
/// MyoLeg model. Use [`reference_from_trial_with`] to pass measured widths or another model.
pub fn reference_from_trial(
    trial: &crate::trial::Trial,
    markerset: &crate::trial::MarkerSet,
    settings: &IkSettings,
) -> Result<Reference, ModelError> {
    reference_from_trial_with(
        &Model::myoleg(),
        trial,
        markerset,
        &anthropometry_from_trial(trial, None),
        settings,
    )
}

/// [`reference_from_trial`] with an explicit base model and anthropometry.
pub fn reference_from_trial_with(
    base: &Model,
    trial: &crate::trial::Trial,
    markerset: &crate::trial::MarkerSet,
    anthro: &Anthropometry,
    settings: &IkSettings,
) -> Result<Reference, ModelError> {
    let table = table_from_tracks(&trial.markers)?;
    reference_kinematics(
        base,
        &table,
        &specs_from_markerset(markerset),
        &landmarks_from_markerset(markerset),
        anthro,
        trial.marker_rate_hz,
        trial.first_frame_time_s,
        settings,
    )
}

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
    let mut s = String::from("time_s");
    for c in &model.coords {
        let unit = match c.kind {
            crate::model::JointKind::Hinge => "deg",
            crate::model::JointKind::Slide => "m",
        };
        s.push_str(&format!(",{}_{unit}", c.name));
    }
    s.push('\n');
    let q = if filtered { &ik.q_filtered } else { &ik.q };
    for (t, qf) in ik.time.iter().zip(q) {
        s.push_str(&format!("{t:.4}"));
        for (c, v) in model.coords.iter().zip(qf) {
            match c.kind {
                crate::model::JointKind::Hinge => s.push_str(&format!(",{:.4}", v.to_degrees())),
                crate::model::JointKind::Slide => s.push_str(&format!(",{v:.6}")),
            }
        }
        s.push('\n');
    }
    s
}

/// CSV of per-marker residual distances (mm), header `time_s,rms_mm,<marker>_mm...`;
/// empty cells where the marker is missing.
pub fn residuals_csv(ik: &IkResult) -> String {
    let mut s = String::from("time_s,rms_mm");
    for n in &ik.marker_names {
        s.push_str(&format!(",{n}_mm"));
    }
    s.push('\n');
    for ((t, row), r) in ik.time.iter().zip(&ik.residuals).zip(&ik.rms) {
        s.push_str(&format!("{t:.4},{:.3}", r * 1000.0));
        for v in row {
            if v.is_finite() {
                s.push_str(&format!(",{:.3}", v * 1000.0));
            } else {
                s.push(',');
            }
        }
        s.push('\n');
    }
    s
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
    pub hat_rigid: bool,
}

/// Pearson r of two equally long series (NaN pairs skipped).
pub fn pearson(a: &[f64], b: &[f64]) -> f64 {
    crate::trial::pearson(a, b).unwrap_or(f64::NAN)
}

/// RMSE after removing the mean difference, and the mean difference a − b.
pub fn centered_rmse(a: &[f64], b: &[f64]) -> (f64, f64) {
    let d: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(x, y)| x - y)
        .filter(|v| v.is_finite())
        .collect();
    if d.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = d.iter().sum::<f64>() / d.len() as f64;
    (
        (d.iter().map(|v| (v - m).powi(2)).sum::<f64>() / d.len() as f64).sqrt(),
        m,
    )
}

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
        hat_rigid: ik.hat_rigid,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn synthetic_markers(m: &Model) -> Vec<ModelMarker> {
        let mut v = Vec::new();
        let pts = [
            Vector3::new(0.05, 0.02, 0.03),
            Vector3::new(-0.03, -0.1, -0.04),
            Vector3::new(0.02, -0.2, 0.05),
            Vector3::new(0.1, 0.05, -0.02),
        ];
        for (bi, b) in m.bodies.iter().enumerate() {
            if b.name.starts_with("patella") || b.name.starts_with("toes") {
                continue;
            }
            for (k, p) in pts.iter().enumerate() {
                v.push(ModelMarker {
                    name: format!("{}_{k}", b.name),
                    body: bi,
                    local: *p,
                    weight: if b.name.starts_with("calcn") {
                        3.0
                    } else {
                        1.0
                    },
                    foot: b.name.starts_with("calcn"),
                });
            }
        }
        v
    }

    fn targets(m: &Model, mk: &[ModelMarker], q: &[f64]) -> Vec<Vector3<f64>> {
        let p = m.forward(q);
        mk.iter()
            .map(|x| m.point_world(&p, x.body, &x.local))
            .collect()
    }

    fn true_q(m: &Model) -> Vec<f64> {
        let mut q = vec![0.0; m.nq()];
        let set = |q: &mut Vec<f64>, n: &str, v: f64| q[m.coord_id(n).unwrap()] = v;
        set(&mut q, "pelvis_tx", 0.4);
        set(&mut q, "pelvis_ty", 0.2);
        set(&mut q, "pelvis_tz", 0.93);
        set(&mut q, "pelvis_rotation", 0.3);
        set(&mut q, "pelvis_tilt", -0.1);
        set(&mut q, "pelvis_list", 0.05);
        set(&mut q, "lumbar_extension", 0.1);
        set(&mut q, "lumbar_bending", -0.05);
        set(&mut q, "lumbar_rotation", 0.08);
        set(&mut q, "hip_flexion_r", 0.5);
        set(&mut q, "hip_adduction_r", 0.05);
        set(&mut q, "hip_rotation_r", -0.1);
        set(&mut q, "knee_angle_r", 0.8);
        set(&mut q, "ankle_angle_r", 0.15);
        set(&mut q, "subtalar_angle_r", 0.05);
        set(&mut q, "hip_flexion_l", -0.2);
        set(&mut q, "hip_adduction_l", -0.03);
        set(&mut q, "hip_rotation_l", 0.1);
        set(&mut q, "knee_angle_l", 0.2);
        set(&mut q, "ankle_angle_l", -0.2);
        set(&mut q, "subtalar_angle_l", -0.08);
        q
    }

    #[test]
    fn ik_recovers_known_q() {
        let m = Model::myoleg();
        let mk = synthetic_markers(&m);
        let qt = true_q(&m);
        let tg = targets(&m, &mk, &qt);
        // Cold start from the Kabsch pelvis guess.
        let mut q = initial_guess(&m, &mk, &tg);
        let (lo, hi) = m.bounds();
        let locked = vec![false; m.nq()];
        let sol = solve_frame(
            &m,
            &mk,
            &tg,
            &mut q,
            &lo,
            &hi,
            &locked,
            &SolverSettings::default(),
        );
        for k in 0..m.nq() {
            assert!(
                (q[k] - qt[k]).abs() <= 1e-6,
                "{}: {} vs {} ({sol:?})",
                m.coords[k].name,
                q[k],
                qt[k]
            );
        }
        assert!(sol.cost < 1e-12);
    }

    #[test]
    fn ik_respects_joint_limits() {
        let m = Model::myoleg();
        let mk = synthetic_markers(&m);
        let mut qt = true_q(&m);
        let k = m.coord_id("knee_angle_r").unwrap();
        let a = m.coord_id("ankle_angle_l").unwrap();
        qt[k] = -0.3; // hyperextension beyond the 0 bound
        qt[a] = 0.9; // dorsiflexion beyond 0.5236
        let tg = targets(&m, &mk, &qt);
        let mut q = qt.clone();
        q[k] = 0.5;
        q[a] = 0.0;
        let (lo, hi) = m.bounds();
        let sol = solve_frame(
            &m,
            &mk,
            &tg,
            &mut q,
            &lo,
            &hi,
            &vec![false; m.nq()],
            &SolverSettings::default(),
        );
        for i in 0..m.nq() {
            assert!(
                q[i] >= lo[i] && q[i] <= hi[i],
                "{} out of range",
                m.coords[i].name
            );
        }
        assert_eq!(q[k], 0.0);
        assert!((q[a] - hi[a]).abs() < 1e-12);
        assert!(
            sol.cost > 1e-6,
            "targets are unreachable, cost must stay positive"
        );
    }

    #[test]
    fn locked_coordinates_stay() {
        let m = Model::myoleg();
        let mk = synthetic_markers(&m);
        let qt = true_q(&m);
        let tg = targets(&m, &mk, &qt);
        let mut q = qt.clone();
        let lumbar = m.coord_id("lumbar_extension").unwrap();
        q[lumbar] = 0.0;
        let locked: Vec<bool> = m
            .coords
            .iter()
            .map(|c| c.name.starts_with("lumbar"))
            .collect();
        let (lo, hi) = m.bounds();
        solve_frame(
            &m,
            &mk,
            &tg,
            &mut q,
            &lo,
            &hi,
            &locked,
            &SolverSettings::default(),
        );
        assert_eq!(q[lumbar], 0.0);
    }

    #[test]
    fn pelvis_pose_roundtrip() {
        let m = Model::myoleg();
        let qt = true_q(&m);
        let h = m.forward(&qt).body[0];
        let mut q = vec![0.0; m.nq()];
        set_pelvis_pose(&m, &mut q, &h);
        for k in 0..6 {
            assert!((q[k] - qt[k]).abs() < 1e-9, "{k}");
        }
    }

    #[test]
    fn stats_helpers() {
        let a = [1.0, 2.0, 3.0, 4.0];
        let b = [2.0, 4.0, 6.0, 8.0];
        assert!((pearson(&a, &b) - 1.0).abs() < 1e-12);
        let (r, off) = centered_rmse(&a, &[0.0, 1.0, 2.0, 3.0]);
        assert!(r.abs() < 1e-12 && (off - 1.0).abs() < 1e-12);
    }

    pub(crate) const BUNDLED: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../data/gait/overground_pig_fullbody.c3d"
    );

    /// The bundled trial via [`crate::trial::Trial`] and the knee/ankle widths of its
    /// parameter table.
    pub(crate) fn load_bundled() -> (crate::trial::Trial, Anthropometry) {
        let bytes = std::fs::read(BUNDLED).expect("bundled c3d");
        let t = crate::trial::Trial::from_c3d_bytes(&bytes, BUNDLED, &Default::default())
            .expect("bundled trial");
        let p = crate::trial::c3d::ParamTable::parse(&bytes).unwrap();
        let a = anthropometry_from_trial(&t, Some(&p));
        (t, a)
    }

    pub(crate) fn run_bundled(offset_iterations: usize) -> (Reference, IkReport) {
        run_bundled_with(&IkSettings {
            offset_iterations,
            ..IkSettings::default()
        })
    }

    pub(crate) fn run_bundled_with(s: &IkSettings) -> (Reference, IkReport) {
        let (t, a) = load_bundled();
        let ms = crate::trial::MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let r = reference_from_trial_with(&Model::myoleg(), &t, &ms, &a, s).unwrap();
        let rep = ik_report_for_trial(&t, &r).unwrap();
        (r, rep)
    }

    #[test]
    fn mass_convention_setting() {
        let s: IkSettings = serde_json::from_str(r#"{"mass_convention":"plug_in_gait"}"#).unwrap();
        assert_eq!(
            s.mass_convention,
            crate::model::bsip::MassConvention::PlugInGait
        );
        assert_eq!(
            IkSettings::default().mass_convention,
            crate::model::bsip::MassConvention::Dumas2007
        );
    }

    #[test]
    fn trial_adapters() {
        let (t, a) = load_bundled();
        assert!((a.body_mass - 63.6).abs() < 1e-3 && (a.stature - 1.58).abs() < 1e-9);
        let ms = crate::trial::MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let specs = specs_from_markerset(&ms);
        let rk = specs.iter().find(|s| s.name == "RTOE").unwrap();
        assert!(rk.foot && rk.segment == "calcn_r");
        assert!(specs.iter().any(|s| s.name == "C7" && s.segment == "torso"));
        let table = table_from_tracks(&t.markers).unwrap();
        assert_eq!(table.n_frames, t.n_frames);
        let rasi = table.get("RASI").unwrap();
        assert_eq!(rasi[10].x, t.marker("RASI").unwrap().positions[10][0]);
        let lm = landmarks_from_markerset(&ms);
        assert_eq!(lm.asis, ["RASI".to_string(), "LASI".to_string()]);
        assert_eq!(vicon_angle_references(&t).len(), 6);
        let com = vicon_com(&t).unwrap();
        assert!(
            com[0][2] > 0.5 && com[0][2] < 1.5,
            "CoM height in m: {:?}",
            com[0]
        );
        // The convenience entry point (default widths) runs and reports.
        let r = reference_from_trial(&t, &ms, &IkSettings::default()).unwrap();
        let rep = ik_report_for_trial(&t, &r).unwrap();
        assert_eq!(rep.joints.len(), 6);
        assert!(rep.com_rmse_m.is_some() && r.scale.hat_from_markers);
    }

    #[test]
    fn bundled_trial_meets_targets() {
        let (r, rep) = run_bundled(0);
        eprintln!("{}", serde_json::to_string_pretty(&rep).unwrap());
        assert_eq!(rep.frames, 337);
        assert!(
            rep.residuals.mean_rms < 0.015,
            "mean RMS {}",
            rep.residuals.mean_rms
        );
        assert!(
            rep.residuals.max_rms < 0.03,
            "max RMS {}",
            rep.residuals.max_rms
        );
        assert_eq!(rep.joints.len(), 6);
        for j in &rep.joints {
            let rmin = if j.coordinate.starts_with("ankle") {
                0.90
            } else {
                0.95
            };
            assert!(j.pearson_r >= rmin, "{j:?}");
            assert!(j.rmse_centered_deg <= 5.0, "{j:?}");
        }
        // Default (Dumas) convention: ≈ 6 cm vs Vicon's PiG CoM; the 2 cm target with the
        // PiG convention is `bundled_trial_com`.
        assert!(
            rep.com_rmse_m.unwrap() <= 0.10,
            "CoM RMSE {:?}",
            rep.com_rmse_xyz_m
        );
        assert!(!r.ik.hat_rigid);
        let csv = kinematics_csv(&r.model, &r.ik, true);
        assert!(csv.starts_with("time_s,pelvis_tx_m"));
        assert_eq!(csv.lines().count(), 338);
        let rc = residuals_csv(&r.ik);
        assert!(rc.lines().next().unwrap().contains("RKNE_mm"));
    }

    /// Target: whole-body CoM vs Vicon `CentreOfMass` RMSE ≤ 2 cm, with the Plug-in-Gait
    /// mass convention (`IkSettings::mass_convention = PlugInGait`): 1.89 cm (x 1.49, y
    /// 0.32, z 1.11 cm; mean bias 1.6 cm posterior, 1.0 cm low). With the default Dumas
    /// convention it is 5.96 cm, almost all antero-posterior: a convention difference, not a
    /// placement bug (see `scratch_diag::hat_diag`). Our knee/ankle centres match PiG's
    /// within 3 mm; Plug-in-Gait puts the thorax (35.5 % of mass) on an axis through its
    /// origin at CLAV (jugular notch) parallel to mid(T10,STRN)→mid(C7,CLAV), i.e. at the
    /// front of the trunk, and the pelvis CoM near the hips, whereas Dumas puts the thorax
    /// on the L5/S1→C7/T1 axis.
    #[test]
    fn bundled_trial_com() {
        let (r, rep) = run_bundled_with(&IkSettings {
            mass_convention: crate::model::bsip::MassConvention::PlugInGait,
            ..IkSettings::default()
        });
        eprintln!(
            "PiG CoM RMSE {:?} xyz {:?} convention {:?}",
            rep.com_rmse_m, rep.com_rmse_xyz_m, r.scale.mass_convention
        );
        let tot: f64 = r.model.inertia.iter().map(|b| b.mass).sum();
        assert!((tot - 63.6).abs() < 1e-4, "{tot}");
        {
            let c = vicon_com(&load_bundled().0).unwrap();
            let mut b = Vector3::zeros();
            for (f, q) in r.ik.q_filtered.iter().enumerate() {
                let p = r.model.forward(q);
                let d = r.model.com(&p) - Vector3::new(c[f][0], c[f][1], c[f][2]);
                b += p.body[0].rotation.inverse() * d / c.len() as f64;
            }
            eprintln!("mean bias (pelvis axes) {b:?}");
        }
        assert!(
            rep.com_rmse_m.unwrap() <= 0.02,
            "CoM RMSE {:?}",
            rep.com_rmse_xyz_m
        );
    }

    #[test]
    #[ignore = "diagnostic printout"]
    fn debug_com() {
        let (r, _) = run_bundled(0);
        let (t, _) = load_bundled();
        let c: Vec<[f64; 3]> = t.model_output("CentreOfMass").unwrap().values.clone();
        let mut mean = Vector3::zeros();
        for (f, q) in r.ik.q_filtered.iter().enumerate() {
            let p = r.model.forward(q);
            let d = r.model.com(&p) - Vector3::new(c[f][0], c[f][1], c[f][2]) / 1000.0;
            mean += d / 337.0;
            if f % 60 == 0 {
                let pr = p.body[0].rotation;
                eprintln!("f{f} d {:?} local {:?}", d, pr.inverse() * d);
            }
        }
        eprintln!("mean {mean:?}");
        // Antero-posterior position (pelvis x axis) of both CoMs relative to the T10–STRN
        // midpoint and to STRN.
        let mm = |n: &str| -> Vec<[f64; 3]> {
            t.marker(n)
                .unwrap()
                .positions
                .iter()
                .map(|p| [p[0] * 1e3, p[1] * 1e3, p[2] * 1e3])
                .collect()
        };
        let (t10, strn) = (mm("T10"), mm("STRN"));
        let (mut ours, mut vic, mut st) = (0.0, 0.0, 0.0);
        for (f, q) in r.ik.q_filtered.iter().enumerate() {
            let p = r.model.forward(q);
            let ax = p.body[0].rotation * Vector3::x();
            let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]) / 1000.0;
            let mid = 0.5 * (v(t10[f]) + v(strn[f]));
            ours += (r.model.com(&p) - mid).dot(&ax) / 337.0;
            vic += (v(c[f]) - mid).dot(&ax) / 337.0;
            st += (v(strn[f]) - mid).dot(&ax) / 337.0;
        }
        eprintln!("AP vs mid(T10,STRN): ours {ours:.4} vicon {vic:.4} strn {st:.4}");
        for (i, b) in r.model.bodies.iter().enumerate() {
            eprintln!(
                "{} m {:.2} com {:?}",
                b.name, r.model.inertia[i].mass, r.model.inertia[i].com
            );
        }
    }

    #[test]
    fn bundled_trial_with_offset_optimisation() {
        let (_, rep) = run_bundled(3);
        eprintln!(
            "offsets: mean {} max {}",
            rep.residuals.mean_rms, rep.residuals.max_rms
        );
        assert!(
            rep.residuals.mean_rms < 0.01,
            "mean RMS {}",
            rep.residuals.mean_rms
        );
        for j in &rep.joints {
            let rmin = if j.coordinate.starts_with("ankle") {
                0.90
            } else {
                0.95
            };
            assert!(j.pearson_r >= rmin && j.rmse_centered_deg <= 5.0, "{j:?}");
        }
    }
}
#[cfg(test)]
mod scratch_diag {
    use nalgebra::{Matrix3, Vector3};
    #[test]
    #[ignore]
    fn hat_diag() {
        let (r, _) = super::tests::run_bundled(0);
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../data/gait/overground_pig_fullbody.c3d"
        );
        let t = crate::trial::Trial::from_c3d_file(p, &Default::default()).unwrap();
        let mk = |n: &str, f: usize| {
            let a = t.marker(n).unwrap().positions[f];
            Vector3::new(a[0], a[1], a[2])
        };
        let out = |n: &str, f: usize| {
            let a = t.model_output(n).unwrap().values[f];
            Vector3::new(a[0], a[1], a[2]) / 1000.0
        };
        let m = &r.model;
        let hat = m.body_id("torso").unwrap();
        let n = t.n_frames;
        let mut acc = std::collections::BTreeMap::<String, Vector3<f64>>::new();
        let mut add = |k: &str, v: Vector3<f64>| {
            *acc.entry(k.to_string()).or_insert(Vector3::zeros()) += v / n as f64
        };
        let mut dist = std::collections::BTreeMap::<String, f64>::new();
        let mut addd = |k: &str, v: f64| *dist.entry(k.to_string()).or_insert(0.0) += v / n as f64;
        for f in 0..n {
            let q = &r.ik.q_filtered[f];
            let ps = m.forward(q);
            let pel = ps.body[0];
            let rot = pel.rotation.inverse();
            let ljc = ps.body[hat].translation.vector;
            // local (pelvis axes) coords relative to LJC
            let loc = |v: Vector3<f64>| rot * (v - ljc);
            let com = m.com(&ps);
            add("com_ours", loc(com));
            add("com_vicon", loc(out("CentreOfMass", f)));
            add(
                "hat_com_ours",
                loc(m.point_world(&ps, hat, &m.inertia[hat].com)),
            );
            add(
                "pelvis_com_ours",
                loc(m.point_world(&ps, 0, &m.inertia[0].com)),
            );
            for (i, b) in m.bodies.iter().enumerate() {
                if m.inertia[i].mass > 0.0 && i != 0 && i != hat {
                    add(
                        &format!("seg_{}", b.name),
                        loc(m.point_world(&ps, i, &m.inertia[i].com)),
                    );
                }
            }
            let c7 = mk("C7", f);
            let clav = mk("CLAV", f);
            add("C7", loc(c7));
            add("CLAV", loc(clav));
            add("T10", loc(mk("T10", f)));
            add("STRN", loc(mk("STRN", f)));
            let head = (mk("LFHD", f) + mk("RFHD", f) + mk("LBHD", f) + mk("RBHD", f)) / 4.0;
            add("head_c", loc(head));
            add("RSHO", loc(mk("RSHO", f)));
            add("LSHO", loc(mk("LSHO", f)));
            add("RELB", loc(mk("RELB", f)));
            add("RWR", loc(0.5 * (mk("RWRA", f) + mk("RWRB", f))));
            add("RFIN", loc(mk("RFIN", f)));
            for o in [
                "PELO", "TRXO", "HEDO", "RCLO", "LCLO", "RHUO", "RRAO", "RHNO", "RFEO", "RTIO",
                "RFOO",
            ] {
                add(&format!("pig_{o}"), loc(out(o, f)));
            }
            addd("|C7-CLAV|", (c7 - clav).norm());
            addd("|LJC-midC7CLAV|", (ljc - 0.5 * (c7 + clav)).norm());
            addd("|head_c - midC7CLAV|", (head - 0.5 * (c7 + clav)).norm());
            addd("|RSHO-RCLO|", (mk("RSHO", f) - out("RCLO", f)).norm());
            addd("|RELB-RHUO|", (mk("RELB", f) - out("RHUO", f)).norm());
            addd(
                "|RWR-RRAO|",
                (0.5 * (mk("RWRA", f) + mk("RWRB", f)) - out("RRAO", f)).norm(),
            );
            addd("|RFIN-RHNO|", (mk("RFIN", f) - out("RHNO", f)).norm());
            addd("|PELO-LJC|", (out("PELO", f) - ljc).norm());
            // PiG-like reconstruction (Dempster, PiG joint centres).
            let jc = &r.joint_centres;
            let mid_hip = 0.5 * (jc.hip[0][f] + jc.hip[1][f]);
            let pz = pel.rotation * Vector3::y();
            let l5 = mid_hip + pz * (jc.hip[0][f] - jc.hip[1][f]).norm() * 0.925;
            add("pig_L5", loc(l5));
            add("midHJC", loc(mid_hip));
            let upper = 0.5 * (c7 + clav);
            let lower = 0.5 * (mk("STRN", f) + mk("T10", f));
            let u = (upper - lower).normalize();
            let base_pt = if std::env::var("TRX").is_ok() {
                out("TRXO", f)
            } else {
                lower
            };
            let proj = |p: Vector3<f64>| base_pt + u * (p - base_pt).dot(&u);
            add(
                "knee_ours_minus_pig",
                loc(jc.knee[0][f]) - loc(out("RFEO", f)),
            );
            add(
                "ankle_ours_minus_pig",
                loc(jc.ankle[0][f]) - loc(out("RTIO", f)),
            );
            let (c7p, l5p) = (proj(c7), proj(l5));
            let fh = 0.5 * (mk("LFHD", f) + mk("RFHD", f));
            let bh = 0.5 * (mk("LBHD", f) + mk("RBHD", f));
            let mut variants = Vec::new();
            for (tv, tf) in [("t.63", 0.63), ("t.37", 0.37)] {
                for (pv, pf) in [("p.105", 0.105), ("p.895", 0.895)] {
                    let mut s = Vector3::zeros();
                    let mut w = 0.0;
                    let mut seg = |m: f64, c: Vector3<f64>| {
                        s += c * m;
                        w += m;
                    };
                    seg(0.355, c7p + (l5p - c7p) * tf);
                    seg(0.142, l5 + (mid_hip - l5) * pf);
                    seg(0.081, 0.5 * (fh + bh));
                    for (k, sd) in ["R", "L"].iter().enumerate() {
                        let pj = std::env::var("PJ").is_ok();
                        let kj = if pj {
                            out(&format!("{sd}FEO"), f)
                        } else {
                            jc.knee[k][f]
                        };
                        let aj = if pj {
                            out(&format!("{sd}TIO"), f)
                        } else {
                            jc.ankle[k][f]
                        };
                        seg(0.1, jc.hip[k][f] + (kj - jc.hip[k][f]) * 0.433);
                        seg(0.0465, kj + (aj - kj) * 0.433);
                        seg(0.0145, 0.5 * (aj + mk(&format!("{sd}TOE"), f)));
                        let sj = out(&format!("{sd}CLO"), f);
                        let ej = out(&format!("{sd}HUO"), f);
                        let wj = out(&format!("{sd}RAO"), f);
                        let hj = out(&format!("{sd}HNO"), f);
                        seg(0.028, sj + (ej - sj) * 0.436);
                        seg(0.016, ej + (wj - ej) * 0.43);
                        seg(0.006, wj + (hj - wj) * 0.506);
                    }
                    variants.push((format!("pigcom_{tv}_{pv}"), s / w));
                }
            }
            for (k, v) in variants {
                add(
                    &format!("{k}_minus_vicon"),
                    rot * (v - out("CentreOfMass", f)),
                );
            }
            let _ = Matrix3::<f64>::identity();
        }
        for (k, v) in &acc {
            eprintln!("{k:24} x {:+.4} y {:+.4} z {:+.4}", v.x, v.y, v.z);
        }
        for (k, v) in &dist {
            eprintln!("D {k:24} {v:.4}");
        }
        eprintln!("scale {:?}", r.scale.scales);
    }
}
