//! Predicted versus measured ground reactions (thesis §4.1.1 substudy 1, table 4.1;
//! eq. 4.1–4.4): Pearson `r` and `e_R = RMSE / (max y − min y)` with the measured series as
//! `y`, per component Fx Fy Fz Mx My Mz in the ankle-projected frame of each foot
//! ([`super::foot_frame_output`]), over the frames where exactly one plate carries exactly
//! that foot. The two feet are averaged (the thesis' N = 3 trials are averaged likewise).

use nalgebra::Vector3;
use serde::Serialize;

use super::contact::ContactSet;
use super::{foot_frame_output, DynamicsResult, FootResult, FrameResult};
use crate::model::Model;

/// A measured per-foot reaction in one frame (lab frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredFoot {
    /// Reaction force on the foot (N).
    pub force: [f64; 3],
    /// Centre of pressure (m).
    pub cop: [f64; 3],
    /// Free moment about the vertical (N·m).
    pub free_moment: f64,
    /// Use this frame (one plate, only this foot on it).
    pub clean: bool,
}

/// r and e_R per component.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ComponentStats {
    /// Pearson r (Fx Fy Fz Mx My Mz).
    pub r: [f64; 6],
    /// RMSE / range of measured.
    pub e_r: [f64; 6],
    /// The part of `e_r` from the single-support frames — the other foot has no active
    /// contact point and no residual actuator acts, so in such a frame the equations of
    /// motion alone fix this foot's wrench, whatever the recruitment (which frames
    /// qualify depends on the contact settings): per foot `e_r² = e_r_single² + (the
    /// rest)²`, both over all `n` frames and the same measured range, so a lower bound of
    /// `e_r`. What remains is from the frames where the recruitment shares the load
    /// between the feet. For the mean over feet it is the mean of the per-foot parts.
    pub e_r_single: [f64; 6],
    /// Frames used.
    pub n: usize,
    /// Of those, single-support frames.
    pub n_single: usize,
}

/// Validation table: per foot (right, left; `None` if < 10 clean frames) and the mean.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ValidationTable {
    pub per_foot: [Option<ComponentStats>; 2],
    pub mean: Option<ComponentStats>,
}

/// The whole-body ground reaction force — the sum over the feet — predicted vs measured
/// (the sum over the plates), over the frames where the plates measure all of it and no
/// residual actuator acts. The equations of motion alone fix the predicted sum (the
/// model's m·(a_CoM − g)), so this is the kinematics and mass model against the plates,
/// whatever the recruitment: in double support, if the sum is off by E, the two feet
/// are off by E together (at best E/2 each).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WholeBodyStats {
    /// Pearson r of Fx Fy Fz (progression frame, / body weight).
    pub r: [f64; 3],
    /// e_R of Fx Fy Fz.
    pub e_r: [f64; 3],
    /// Frames used.
    pub n: usize,
}

/// [`WholeBodyStats`] of `result` against `measured[k]` (lab-frame N, `None` where the
/// plates do not measure the whole reaction); `None` with fewer than 10 frames.
pub fn compare_whole_body(
    result: &DynamicsResult,
    measured: &[Option<[f64; 3]>],
) -> Option<WholeBodyStats> {
    let ex = Vector3::from(result.progression);
    let ey = Vector3::z().cross(&ex);
    let axes = [ex, ey, Vector3::z()];
    let mut p: [Vec<f64>; 3] = Default::default();
    let mut m: [Vec<f64>; 3] = Default::default();
    for (k, fr) in result.frames.iter().enumerate() {
        let Some(Some(meas)) = measured.get(k) else {
            continue;
        };
        if !fr.residual_free() {
            continue;
        }
        let pred: Vector3<f64> = fr.feet.iter().map(|f| Vector3::from(f.force_world_n)).sum();
        let meas = Vector3::from(*meas);
        for c in 0..3 {
            p[c].push(pred.dot(&axes[c]) / result.body_weight_n);
            m[c].push(meas.dot(&axes[c]) / result.body_weight_n);
        }
    }
    let n = p[0].len();
    (n >= 10).then(|| WholeBodyStats {
        r: std::array::from_fn(|c| pearson(&p[c], &m[c])),
        e_r: std::array::from_fn(|c| e_r(&p[c], &m[c])),
        n,
    })
}

/// The six reaction components in table order, as metric names spell them: the force
/// along and the moment about the x (progression), y (left) and z (up) axes of the
/// foot's ankle-projected frame. The one definition of the component list.
pub const COMPONENTS: [&str; 6] = ["fx", "fy", "fz", "mx", "my", "mz"];

/// Display name of component `c` (`Fx` … `Mz`).
pub fn component_name(c: usize) -> String {
    let key = COMPONENTS[c];
    key[..1].to_uppercase() + &key[1..]
}

/// Axis label of component `c` as the dynamics normalise it: forces by body weight,
/// moments by body weight × height (`Fx / BW`, `Mx / (BW·H)`).
pub fn component_label(c: usize) -> String {
    let unit = if c < 3 { "BW" } else { "(BW·H)" };
    format!("{} / {unit}", component_name(c))
}

use crate::numeric::stats::{e_r, pearson};

/// A measured reaction of foot `foot` (0 right, 1 left) in frame `k`, expressed like the
/// prediction: in that frame's ankle-projected frame, forces / BW, moments about the
/// projected ankle / (BW · height). `None` unless the frame is clean with a finite CoP.
pub fn measured_in_foot_frame(
    result: &DynamicsResult,
    k: usize,
    foot: usize,
    ms: &MeasuredFoot,
) -> Option<FootResult> {
    if !ms.clean || ms.cop.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let o = Vector3::from(result.frames.get(k)?.feet[foot].origin_world);
    let f = Vector3::from(ms.force);
    let mom = (Vector3::from(ms.cop) - o).cross(&f) + Vector3::new(0.0, 0.0, ms.free_moment);
    let ex = Vector3::from(result.progression);
    Some(foot_frame_output(
        &f,
        &mom,
        &o,
        &ex,
        result.body_weight_n,
        result.height_m,
        0,
    ))
}

/// Compare a dynamics result with measured per-foot reactions (`measured[foot][frame]`,
/// right then left, same frames as `result.frames`).
pub fn compare(result: &DynamicsResult, measured: [&[MeasuredFoot]; 2]) -> ValidationTable {
    let mut per_foot: [Option<ComponentStats>; 2] = [None, None];
    for (fi, meas) in measured.iter().enumerate() {
        let mut p: [Vec<f64>; 6] = Default::default();
        let mut m: [Vec<f64>; 6] = Default::default();
        let mut single = Vec::new();
        for (k, fr) in result.frames.iter().enumerate() {
            let Some(ms) = meas.get(k) else { break };
            if !fr.solver.status.ok() {
                continue;
            }
            let Some(mo) = measured_in_foot_frame(result, k, fi, ms) else {
                continue;
            };
            let pred = &fr.feet[fi];
            single.push(fr.feet[1 - fi].active_points == 0 && fr.residual_free());
            for c in 0..3 {
                p[c].push(pred.force[c]);
                m[c].push(mo.force[c]);
                p[3 + c].push(pred.moment[c]);
                m[3 + c].push(mo.moment[c]);
            }
        }
        let n = p[0].len();
        if n >= 10 {
            per_foot[fi] = Some(ComponentStats {
                r: std::array::from_fn(|c| pearson(&p[c], &m[c])),
                e_r: std::array::from_fn(|c| e_r(&p[c], &m[c])),
                // Double-support predictions replaced by the measured values.
                e_r_single: std::array::from_fn(|c| {
                    let only: Vec<f64> = (0..n)
                        .map(|k| if single[k] { p[c][k] } else { m[c][k] })
                        .collect();
                    e_r(&only, &m[c])
                }),
                n,
                n_single: single.iter().filter(|s| **s).count(),
            });
        }
    }
    let have: Vec<&ComponentStats> = per_foot.iter().flatten().collect();
    let mean = if have.is_empty() {
        None
    } else {
        let k = have.len() as f64;
        Some(ComponentStats {
            r: std::array::from_fn(|c| have.iter().map(|s| s.r[c]).sum::<f64>() / k),
            e_r: std::array::from_fn(|c| have.iter().map(|s| s.e_r[c]).sum::<f64>() / k),
            e_r_single: std::array::from_fn(|c| {
                have.iter().map(|s| s.e_r_single[c]).sum::<f64>() / k
            }),
            n: have.iter().map(|s| s.n).sum(),
            n_single: have.iter().map(|s| s.n_single).sum(),
        })
    };
    ValidationTable { per_foot, mean }
}

impl ValidationTable {
    /// Text table (component per column).
    pub fn render(&self, title: &str) -> String {
        let mut s = format!(
            "{title}\n        {}\n",
            (0..6)
                .map(|c| format!("{:>7}", component_name(c)))
                .collect::<String>()
        );
        let rows = [
            ("right", &self.per_foot[0]),
            ("left", &self.per_foot[1]),
            ("mean", &self.mean),
        ];
        for (name, st) in rows {
            if let Some(st) = st {
                s += &format!(
                    "r   {name:<5}{}  (n={})\n",
                    st.r.map(|v| format!("{v:>7.3}")).join(""),
                    st.n
                );
                s += &format!(
                    "e_R {name:<5}{}\n",
                    st.e_r.map(|v| format!("{v:>7.3}")).join("")
                );
                s += &format!(
                    "  of which single support{}  (n={})\n",
                    st.e_r_single.map(|v| format!("{v:>7.3}")).join(""),
                    st.n_single
                );
            }
        }
        s
    }
}

/// Frames where a reference foot carries less than this, / BW, are not compared
/// between two predictions (its stance frames are).
pub const STANCE_MIN_FZ_BW: f64 = 0.05;

/// r and e_R of one prediction against another, per component.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AgreementStats {
    pub r: [f64; 6],
    pub e_r: [f64; 6],
    /// Frames compared.
    pub n: usize,
}

/// A prediction (`other`) against a reference prediction (`base`), per foot and their
/// mean, over the frames where the reference foot carries at least `min_fz_bw` of body
/// weight and both recruitments succeeded (thesis eq. 4.1–4.4 with the reference as
/// `y`). A foot with fewer than 10 such frames has no statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PredictionAgreement {
    pub per_foot: [Option<AgreementStats>; 2],
    pub mean: Option<AgreementStats>,
}

/// See [`PredictionAgreement`].
pub fn compare_predictions(
    base: &DynamicsResult,
    other: &DynamicsResult,
    min_fz_bw: f64,
) -> PredictionAgreement {
    let mut per_foot: [Option<AgreementStats>; 2] = [None, None];
    for (fi, slot) in per_foot.iter_mut().enumerate() {
        let mut y: [Vec<f64>; 6] = Default::default();
        let mut x: [Vec<f64>; 6] = Default::default();
        for (fb, fo) in base.frames.iter().zip(&other.frames) {
            let (b, o) = (&fb.feet[fi], &fo.feet[fi]);
            if b.force[2] < min_fz_bw || !fb.solver.status.ok() || !fo.solver.status.ok() {
                continue;
            }
            for c in 0..3 {
                y[c].push(b.force[c]);
                x[c].push(o.force[c]);
                y[3 + c].push(b.moment[c]);
                x[3 + c].push(o.moment[c]);
            }
        }
        let n = y[0].len();
        if n >= 10 {
            *slot = Some(AgreementStats {
                r: std::array::from_fn(|c| pearson(&x[c], &y[c])),
                e_r: std::array::from_fn(|c| e_r(&x[c], &y[c])),
                n,
            });
        }
    }
    let mean = match (&per_foot[0], &per_foot[1]) {
        (Some(a), Some(b)) => Some(AgreementStats {
            r: std::array::from_fn(|c| 0.5 * (a.r[c] + b.r[c])),
            e_r: std::array::from_fn(|c| 0.5 * (a.e_r[c] + b.e_r[c])),
            n: a.n + b.n,
        }),
        (Some(a), None) | (None, Some(a)) => Some(a.clone()),
        (None, None) => None,
    };
    PredictionAgreement { per_foot, mean }
}

/// The net external wrench a solved frame's equations of motion demand of the ground:
/// the contact forces plus the pelvis residual actuators (force at the pelvis origin
/// `pelvis_origin`, free moment), as force (N) and moment about the lab origin (N·m).
pub fn demanded_wrench(
    frame: &FrameResult,
    pelvis_origin: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let fr = Vector3::from(frame.residual_force_n);
    let (mut f, mut m) = (
        fr,
        pelvis_origin.cross(&fr) + Vector3::from(frame.residual_moment_nm),
    );
    for c in &frame.contacts {
        let fc = Vector3::from(c.force);
        f += fc;
        m += Vector3::from(c.position).cross(&fc);
    }
    (f, m)
}

/// A demanded CoP this far from what the soles can produce (m) counts as off them
/// ([`NewResiduals::outside_sole`]): far above the solver's accuracy.
pub const OFF_SOLE_TOLERANCE_M: f64 = 0.001;

/// Frames where a prediction needed the pelvis residual actuators and the reference
/// prediction did not, and how many of them no contact model on these soles could
/// have balanced.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NewResiduals {
    /// Frames solved (status ok) with residual actuators in the prediction and without
    /// in the reference.
    pub frames: usize,
    /// Of those, the frames that [`off_soles`] certifies: no forces at the loaded feet's
    /// grid points — at any height and speed, of any strength, inside a friction cone
    /// that contains every friction model's set — produce the demanded wrench to within
    /// [`OFF_SOLE_TOLERANCE_M`] of CoP. No contact model on these soles balances them.
    /// (A frame without an upward net force or a loaded foot is not counted here.)
    pub outside_sole: usize,
    /// Largest [`off_soles`] distance among them, mm (0 without one).
    pub max_outside_mm: f64,
}

/// How far the [`demanded_wrench`] of `frame` is from anything contact forces at the
/// loaded feet's grid points can produce, as a CoP distance (m): the least moment
/// residual `‖M_c − Σ (p_i − c) × f_i‖` over forces with `Σ f_i = F` divided by `F_z`
/// (a second-order cone program, Clarabel), 0 where they can. The points: every grid
/// point of a loaded foot (one with active points in `frame` or in `reference`, the
/// same frame of another prediction) where the kinematics put it — whatever its height
/// and speed, with unbounded strength and friction in the cone `‖f_t‖ ≤ √2 μ f_n`,
/// which contains the cone, the pyramid and the five actuators of coefficient `μ`:
/// the most any contact model on these soles could do, so what it cannot do no
/// thresholds or strengths change. (Shear at a point's height moves the CoP on the
/// floor, so the points' floor outline alone would not decide it.) Infinite where no
/// such forces give `F` itself (friction); `None` without an upward net force or a
/// loaded foot. `q` is the frame's coordinates, `set` the contact grid.
pub fn off_soles(
    model: &Model,
    set: &ContactSet,
    frame: &FrameResult,
    reference: &FrameResult,
    q: &[f64],
    mu: f64,
) -> crate::model::Result<Option<f64>> {
    let pelvis = model.body_id("pelvis")?;
    let poses = model.forward(q);
    let (f, m) = demanded_wrench(frame, &poses.body[pelvis].translation.vector);
    let loaded = |i: usize| frame.feet[i].active_points > 0 || reference.feet[i].active_points > 0;
    let pts: Vec<Vector3<f64>> = (0..set.points.len())
        .filter(|&i| loaded(set.points[i].foot.index()))
        .map(|i| set.world(model, &poses, i))
        .collect();
    if f.z <= 0.0 || pts.is_empty() {
        return Ok(None);
    }
    Ok(Some(
        least_moment_residual(&pts, &f, &m, mu * 2f64.sqrt()) / f.z,
    ))
}

/// `min ‖r‖` over forces `f_i` at `pts` in the cone `‖(f_x, f_y)‖ ≤ mu f_z` with `Σ f_i =
/// f` and `Σ p_i × f_i + r = m` (moments about the lab origin), N·m; infinite when no
/// such forces give `f`. Solved about the points' centroid in body-weight-free units
/// (forces / `f_z`).
fn least_moment_residual(pts: &[Vector3<f64>], f: &Vector3<f64>, m: &Vector3<f64>, mu: f64) -> f64 {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
    };
    let n = pts.len();
    let c = pts.iter().sum::<Vector3<f64>>() / n as f64;
    let s = f.z;
    let (fs, ms) = (f / s, (m - c.cross(f)) / s);
    // x = [f_1 … f_n (3 each), r (3), t]; minimise t.
    let nx = 3 * n + 4;
    let (ir, it) = (3 * n, 3 * n + 3);
    let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nx];
    // Rows 0–2: Σ f_i = f; rows 3–5: Σ (p_i − c) × f_i + r = m_c (zero cone, s = b − Ax).
    for (i, p) in pts.iter().enumerate() {
        let a = p - c;
        for k in 0..3 {
            let mut e = Vector3::zeros();
            e[k] = 1.0;
            let col = &mut cols[3 * i + k];
            col.push((k, 1.0));
            let mx = a.cross(&e);
            for j in 0..3 {
                if mx[j] != 0.0 {
                    col.push((3 + j, mx[j]));
                }
            }
        }
    }
    for k in 0..3 {
        cols[ir + k].push((3 + k, 1.0));
    }
    // Rows 6–9: (t, r) in the second-order cone.
    cols[it].push((6, -1.0));
    for k in 0..3 {
        cols[ir + k].push((7 + k, -1.0));
    }
    // Rows 10 + 3i …: (μ f_z, f_x, f_y) of each point in the second-order cone.
    for i in 0..n {
        let r0 = 10 + 3 * i;
        cols[3 * i + 2].push((r0, -mu));
        cols[3 * i].push((r0 + 1, -1.0));
        cols[3 * i + 1].push((r0 + 2, -1.0));
    }
    let rows = 10 + 3 * n;
    let mut b = vec![0.0; rows];
    b[..3].copy_from_slice(fs.as_slice());
    b[3..6].copy_from_slice(ms.as_slice());
    let a = super::recruit::csc_from_columns(rows, &mut cols);
    let p = CscMatrix::zeros((nx, nx));
    let mut qv = vec![0.0; nx];
    qv[it] = 1.0;
    let mut cones = vec![
        SupportedConeT::ZeroConeT(6),
        SupportedConeT::SecondOrderConeT(4),
    ];
    cones.extend((0..n).map(|_| SupportedConeT::SecondOrderConeT(3)));
    let settings = DefaultSettings {
        verbose: false,
        ..DefaultSettings::default()
    };
    let Ok(mut solver) = DefaultSolver::new(&p, &qv, &a, &b, &cones, settings) else {
        return f64::NAN;
    };
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => solver.solution.x[it].max(0.0) * s,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => f64::INFINITY,
        _ => f64::NAN,
    }
}

/// See [`NewResiduals`]. `q` are the prediction's coordinates per frame (the poses of
/// its soles), `set` the contact grid it was solved with and `mu` its friction
/// coefficient. The three series must have one entry per frame.
pub fn new_residual_frames(
    model: &Model,
    set: &ContactSet,
    base: &DynamicsResult,
    other: &DynamicsResult,
    q: &[Vec<f64>],
    mu: f64,
) -> crate::model::Result<NewResiduals> {
    if base.frames.len() != other.frames.len() || q.len() != other.frames.len() {
        return Err(crate::model::ModelError::Input(format!(
            "new_residual_frames: {} reference frames, {} predicted, {} coordinate rows",
            base.frames.len(),
            other.frames.len(),
            q.len()
        )));
    }
    let mut out = NewResiduals {
        frames: 0,
        outside_sole: 0,
        max_outside_mm: 0.0,
    };
    for ((fb, fo), qk) in base.frames.iter().zip(&other.frames).zip(q) {
        if fo.solver.attempts < 2 || fb.solver.attempts > 1 || !fo.solver.status.ok() {
            continue;
        }
        out.frames += 1;
        let d = off_soles(model, set, fo, fb, qk, mu)?;
        if let Some(d) = d.filter(|d| *d > OFF_SOLE_TOLERANCE_M) {
            out.outside_sole += 1;
            if d.is_finite() {
                out.max_outside_mm = out.max_outside_mm.max(d * 1000.0);
            }
        }
    }
    Ok(out)
}

/// CoP of a prediction against a reference prediction, mm, over the frames and `feet`
/// where the reference foot carries at least `min_fz_bw` and both CoPs exist: the mean
/// absolute deviation and the signed mean shift, antero-posterior and medio-lateral.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CopDeviation {
    pub abs_ap_mm: f64,
    pub abs_ml_mm: f64,
    pub shift_ap_mm: f64,
    pub shift_ml_mm: f64,
    pub n: usize,
}

/// See [`CopDeviation`]; `None` without a frame to compare.
pub fn cop_deviation(
    base: &DynamicsResult,
    other: &DynamicsResult,
    feet: &[usize],
    min_fz_bw: f64,
) -> Option<CopDeviation> {
    cop_deviation_where(base, other, feet, min_fz_bw, |_, _| true)
}

/// [`cop_deviation`] over the frames `(reference, prediction)` that `keep` accepts.
pub fn cop_deviation_where(
    base: &DynamicsResult,
    other: &DynamicsResult,
    feet: &[usize],
    min_fz_bw: f64,
    keep: impl Fn(&FrameResult, &FrameResult) -> bool,
) -> Option<CopDeviation> {
    let mut d = CopDeviation {
        abs_ap_mm: 0.0,
        abs_ml_mm: 0.0,
        shift_ap_mm: 0.0,
        shift_ml_mm: 0.0,
        n: 0,
    };
    for (fb, fo) in base.frames.iter().zip(&other.frames) {
        if !fb.solver.status.ok() || !fo.solver.status.ok() || !keep(fb, fo) {
            continue;
        }
        for &f in feet {
            let (b, o) = (&fb.feet[f], &fo.feet[f]);
            if b.force[2] < min_fz_bw || !b.cop.iter().chain(&o.cop).all(|v| v.is_finite()) {
                continue;
            }
            let (x, y) = (
                (o.cop[0] - b.cop[0]) * 1000.0,
                (o.cop[1] - b.cop[1]) * 1000.0,
            );
            d.abs_ap_mm += x.abs();
            d.abs_ml_mm += y.abs();
            d.shift_ap_mm += x;
            d.shift_ml_mm += y;
            d.n += 1;
        }
    }
    if d.n == 0 {
        return None;
    }
    let k = d.n as f64;
    d.abs_ap_mm /= k;
    d.abs_ml_mm /= k;
    d.shift_ap_mm /= k;
    d.shift_ml_mm /= k;
    Some(d)
}
