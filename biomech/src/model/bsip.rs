//! Body segment inertial parameters from Dumas, Chèze & Verriest 2007 (J Biomech 40:543–553,
//! with corrigendum; table in `data/bsip/dumas2007.md`) — thesis §2.1.4 "Dynamic Segment
//! Properties".
//!
//! Per segment of length L (joint centre to joint centre, see the table) and subject mass M:
//! `m = f_m · M`, `c = origin + L · (x, y, z)_rel`, `I = m L² [r_ij²]` with the products of
//! inertia negative where the paper marks them `i` (imaginary r). Segment frames (Dumas):
//! X anterior, Y superior (distal→proximal), Z right — the MyoLeg body frames at q = 0, so the
//! tables are applied in the body frames directly; for left segments Z is mirrored
//! (z, I_xz, I_yz change sign).
//!
//! Choices (stated, all settings in [`BsipOptions`]):
//! - Sex: default **male** (a setting; the bundled trial's sex is not recorded).
//! - Male leg (shank) mass fraction **0.048** as printed in the paper (the kineticstoolkit
//!   table lists 0.045). Mass fractions are renormalised to sum to 1 (male table sums to
//!   1.002, female 0.999).
//! - Thigh, shank and foot lengths come from the (scaled) model geometry: thigh =
//!   hip→knee body offset, shank = knee→ankle offset, foot = ankle→MTP (toes origin). The
//!   foot mass is carried by `calcn_*`; talus, toes and patella are massless.
//! - Pelvis: the table's length (L5/S1 → projected hip centres, 0.094 m male) scaled by the
//!   pelvis scale factor, with the Dumas origin (L5/S1) on the line from the mid-hip point
//!   towards the model's lumbar joint. The MyoLeg/Rajagopal back joint is ≈ 0.17 m above
//!   the hips, so using it as the Dumas origin (as before) put the pelvis CoM ≈ 5 cm too
//!   high and 2 cm too posterior.
//! - HAT = head-neck + thorax(+abdomen) + both arms, forearms, hands ([`hat_inertia`]).
//!   With upper-body markers (full-body set) each part is placed by the markers at the
//!   calibration frames ([`UpperBody`], built in [`crate::ik::registration::upper_body`]);
//!   otherwise a neutral posture (arms hanging): C7/T1 at `L_thorax` above the lumbar
//!   joint, gleno-humeral centres at C7/T1 + (0, −0.06, ±0.175)·(S/S_ref) m. Upper-body
//!   lengths not given by markers are the table's mean lengths scaled by stature S / S_ref
//!   (S_ref = 1.77 m male, 1.61 m female, the approximate mean statures of the source
//!   samples).
//! - Optional [`MassConvention::Winter2009`]: the same geometry (CoM positions, radii of
//!   gyration) with Winter 2009's (Dempster's) mass fractions, one table for both sexes
//!   ([`winter_fraction`]).
//! - Optional [`MassConvention::PlugInGait`] ([`plug_in_gait_inertias`]): Dempster masses
//!   and Plug-in-Gait CoM positions for every segment (thorax on PiG's thorax axis through
//!   CLAV), only to compare the whole-body CoM with Vicon's `CentreOfMass`; Dumas stays the
//!   default for dynamics.

use super::{BodyInertia, Model, ModelError, Result, HAT};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Sex for the BSIP table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Sex {
    #[default]
    Male,
    Female,
}

/// Options for [`segment_inertias`].
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BsipOptions {
    /// Which Dumas table to use (default male).
    pub sex: Sex,
    /// Subject body mass, kg (default 75).
    pub body_mass: f64,
    /// Subject stature, m (default 1.77); scales the upper-body segment lengths.
    pub stature: f64,
    /// Which table gives the segment masses (default Dumas 2007; the geometry — CoM
    /// positions, radii of gyration — is Dumas' either way).
    pub fractions: MassFractions,
}

/// Source of the segment mass fractions.
///
/// - `Dumas2007`: the fractions of the Dumas table itself.
/// - `Winter2009`: Winter 2009 Table 4.1 (Dempster's cadaver fractions), the mass
///   distribution the thesis' AnyBody model used (§4.1.2): lighter thighs (0.100 of body
///   mass against Dumas' 0.123), a heavier trunk. Each segment keeps Dumas' CoM position
///   and radii of gyration; only its mass changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MassFractions {
    #[default]
    Dumas2007,
    Winter2009,
}

/// Winter 2009 Table 4.1 mass fraction of `seg` (thorax = thorax + abdomen). They sum to 1.
pub fn winter_fraction(seg: Segment) -> f64 {
    use Segment::*;
    match seg {
        HeadNeck => pig::HEAD,
        Thorax => pig::THORAX,
        Arm => pig::UPPER_ARM,
        Forearm => pig::FOREARM,
        Hand => pig::HAND,
        Pelvis => pig::PELVIS,
        Thigh => pig::THIGH,
        Leg => pig::SHANK,
        Foot => pig::FOOT,
    }
}

impl Default for BsipOptions {
    fn default() -> Self {
        BsipOptions {
            sex: Sex::Male,
            body_mass: 75.0,
            stature: 1.77,
            fractions: MassFractions::Dumas2007,
        }
    }
}

impl BsipOptions {
    /// Check ranges; names the bad field.
    pub fn validate(&self) -> Result<()> {
        if !(self.body_mass.is_finite() && self.body_mass > 0.0) {
            return Err(ModelError::Input("bsip.body_mass must be > 0".into()));
        }
        if !(self.stature.is_finite() && self.stature > 0.5 && self.stature < 2.6) {
            return Err(ModelError::Input(
                "bsip.stature must be in (0.5, 2.6) m".into(),
            ));
        }
        Ok(())
    }
}

/// One row of the table: length, mass fraction, CoM / L, radii of gyration (signed squares:
/// negative = the paper's imaginary entries) ordered xx yy zz xy xz yz.
#[derive(Debug, Clone, Copy)]
pub struct DumasRow {
    pub length: f64,
    pub mass: f64,
    pub com: [f64; 3],
    /// r_xx, r_yy, r_zz, r_xy, r_xz, r_yz; a negative value marks an imaginary entry.
    pub r: [f64; 6],
}

const fn row(length: f64, mass: f64, com: [f64; 3], r: [f64; 6]) -> DumasRow {
    DumasRow {
        length,
        mass,
        com,
        r,
    }
}

/// Segments of the Dumas table used here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Segment {
    HeadNeck,
    Thorax,
    Arm,
    Forearm,
    Hand,
    Pelvis,
    Thigh,
    Leg,
    Foot,
}

/// The table (negative r = paper's `i`).
pub fn dumas(seg: Segment, sex: Sex) -> DumasRow {
    use Segment::*;
    match (sex, seg) {
        (Sex::Male, HeadNeck) => row(
            0.277,
            0.067,
            [0.020, 0.536, 0.001],
            [0.28, 0.21, 0.30, -0.07, -0.02, 0.03],
        ),
        (Sex::Male, Thorax) => row(
            0.477,
            0.333,
            [-0.036, -0.420, -0.002],
            [0.27, 0.25, 0.28, 0.18, 0.02, -0.04],
        ),
        (Sex::Male, Arm) => row(
            0.271,
            0.024,
            [0.017, -0.452, -0.026],
            [0.31, 0.14, 0.32, 0.06, 0.05, 0.02],
        ),
        (Sex::Male, Forearm) => row(
            0.253,
            0.017,
            [0.010, -0.417, 0.014],
            [0.28, 0.11, 0.27, 0.03, 0.02, -0.08],
        ),
        (Sex::Male, Hand) => row(
            0.080,
            0.006,
            [0.082, -0.839, 0.074],
            [0.61, 0.38, 0.56, 0.22, 0.15, -0.20],
        ),
        (Sex::Male, Pelvis) => row(
            0.094,
            0.142,
            [0.028, -0.280, -0.006],
            [1.01, 1.06, 0.95, -0.25, -0.12, -0.08],
        ),
        (Sex::Male, Thigh) => row(
            0.432,
            0.123,
            [-0.041, -0.429, 0.033],
            [0.29, 0.15, 0.30, 0.07, -0.02, -0.07],
        ),
        // Paper value 0.048 (the kineticstoolkit table prints 0.045).
        (Sex::Male, Leg) => row(
            0.433,
            0.048,
            [-0.048, -0.410, 0.007],
            [0.28, 0.10, 0.28, -0.04, -0.02, 0.05],
        ),
        (Sex::Male, Foot) => row(
            0.183,
            0.012,
            [0.382, -0.151, 0.026],
            [0.17, 0.37, 0.36, 0.13, -0.08, 0.0],
        ),
        (Sex::Female, HeadNeck) => row(
            0.253,
            0.067,
            [0.016, 0.575, 0.001],
            [0.29, 0.23, 0.30, -0.04, -0.01, 0.0],
        ),
        (Sex::Female, Thorax) => row(
            0.429,
            0.304,
            [-0.016, -0.436, -0.006],
            [0.29, 0.27, 0.29, 0.22, 0.05, -0.05],
        ),
        (Sex::Female, Arm) => row(
            0.243,
            0.022,
            [-0.073, -0.454, -0.028],
            [0.33, 0.17, 0.33, 0.03, -0.05, 0.14],
        ),
        (Sex::Female, Forearm) => row(
            0.247,
            0.013,
            [0.021, -0.411, 0.019],
            [0.26, 0.14, 0.25, 0.10, 0.04, -0.13],
        ),
        (Sex::Female, Hand) => row(
            0.071,
            0.005,
            [0.077, -0.768, 0.048],
            [0.63, 0.43, 0.58, 0.29, 0.23, -0.28],
        ),
        (Sex::Female, Pelvis) => row(
            0.107,
            0.146,
            [-0.009, -0.232, 0.002],
            [0.91, 1.00, 0.79, -0.34, -0.01, -0.01],
        ),
        (Sex::Female, Thigh) => row(
            0.379,
            0.146,
            [-0.077, -0.377, 0.009],
            [0.31, 0.19, 0.32, 0.07, -0.02, -0.07],
        ),
        (Sex::Female, Leg) => row(
            0.388,
            0.045,
            [-0.049, -0.404, 0.031],
            [0.28, 0.10, 0.28, 0.02, 0.01, 0.06],
        ),
        (Sex::Female, Foot) => row(
            0.165,
            0.010,
            [0.270, -0.218, 0.039],
            [0.17, 0.36, 0.35, -0.10, 0.06, -0.04],
        ),
    }
}

/// Reference stature of the table's sample, m.
pub fn reference_stature(sex: Sex) -> f64 {
    match sex {
        Sex::Male => 1.77,
        Sex::Female => 1.61,
    }
}

fn mass_sum(sex: Sex) -> f64 {
    use Segment::*;
    let d = |s| dumas(s, sex).mass;
    d(HeadNeck)
        + d(Thorax)
        + d(Pelvis)
        + 2.0 * (d(Arm) + d(Forearm) + d(Hand) + d(Thigh) + d(Leg) + d(Foot))
}

/// Inertia tensor m L² [r²] with signs, about the CoM, in segment axes; `mirror` flips Z.
fn tensor(r: &[f64; 6], m: f64, l: f64, mirror: bool) -> Matrix3<f64> {
    let s = |v: f64| v.signum() * v * v;
    let (xx, yy, zz, xy, mut xz, mut yz) = (
        r[0] * r[0],
        r[1] * r[1],
        r[2] * r[2],
        s(r[3]),
        s(r[4]),
        s(r[5]),
    );
    if mirror {
        xz = -xz;
        yz = -yz;
    }
    // xy is unchanged by mirroring Z.
    Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz) * (m * l * l)
}

fn component(
    seg: Segment,
    opts: &BsipOptions,
    l: f64,
    origin: Vector3<f64>,
    mirror: bool,
) -> BodyInertia {
    let d = dumas(seg, opts.sex);
    let fraction = match opts.fractions {
        MassFractions::Dumas2007 => d.mass / mass_sum(opts.sex),
        MassFractions::Winter2009 => winter_fraction(seg),
    };
    let m = fraction * opts.body_mass;
    let mut c = Vector3::new(d.com[0], d.com[1], d.com[2]) * l;
    if mirror {
        c.z = -c.z;
    }
    BodyInertia {
        mass: m,
        com: origin + c,
        inertia: tensor(&d.r, m, l, mirror),
    }
}

/// Mass properties of Dumas segment `seg` of length `l` in its own frame (origin at the
/// segment origin, X anterior, Y distal→proximal, Z right; `mirror` for left segments).
pub fn segment_local(seg: Segment, opts: &BsipOptions, l: f64, mirror: bool) -> BodyInertia {
    component(seg, opts, l, Vector3::zeros(), mirror)
}

/// Combine rigid components into one body (parallel-axis theorem).
pub fn combine(parts: &[BodyInertia]) -> BodyInertia {
    let m: f64 = parts.iter().map(|p| p.mass).sum();
    if m <= 0.0 {
        return BodyInertia::zero();
    }
    let c = parts
        .iter()
        .fold(Vector3::zeros(), |a, p| a + p.com * p.mass)
        / m;
    let mut i = Matrix3::zeros();
    for p in parts {
        let d = p.com - c;
        i += p.inertia + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * p.mass;
    }
    BodyInertia {
        mass: m,
        com: c,
        inertia: i,
    }
}

/// Inter-ASIS distance of the unscaled MyoLeg pelvis (sites RASI/LASI), m.
pub const MYOLEG_INTER_ASIS: f64 = 0.257;

/// Segment lengths (m) used to apply the table.
#[derive(Debug, Clone, Serialize)]
pub struct SegmentLengths {
    /// Pelvis size factor: model inter-ASIS / [`MYOLEG_INTER_ASIS`] (the pelvis scale);
    /// the Dumas pelvis length is the table's mean length times this factor.
    pub pelvis: f64,
    /// \[right, left\]
    pub thigh: [f64; 2],
    pub shank: [f64; 2],
    /// Ankle centre → MTP (toes origin).
    pub foot: [f64; 2],
}

impl SegmentLengths {
    /// Lengths from the model geometry at q = 0.
    pub fn of_model(m: &Model) -> Result<Self> {
        let pos = |n: &str| -> Result<Vector3<f64>> { Ok(m.bodies[m.body_id(n)?].pos) };
        let hat = pos(HAT)?;
        let hip_y = 0.5 * (pos("femur_r")?.y + pos("femur_l")?.y);
        let foot = |s: &str| -> Result<f64> {
            Ok((pos(&format!("calcn_{s}"))? + pos(&format!("toes_{s}"))?).norm())
        };
        let pw = (m.site("RASI")?.pos - m.site("LASI")?.pos).norm();
        let _ = (hat, hip_y);
        Ok(SegmentLengths {
            pelvis: pw / MYOLEG_INTER_ASIS,
            thigh: [pos("tibia_r")?.norm(), pos("tibia_l")?.norm()],
            shank: [pos("talus_r")?.norm(), pos("talus_l")?.norm()],
            foot: [foot("r")?, foot("l")?],
        })
    }
}

/// Mass properties of every body of `m` (indexed like `m.bodies`).
pub fn segment_inertias(
    m: &Model,
    opts: &BsipOptions,
    len: &SegmentLengths,
) -> Result<Vec<BodyInertia>> {
    opts.validate()?;
    let mut out = vec![BodyInertia::zero(); m.bodies.len()];
    let hat_id = m.body_id(HAT)?;
    let lumbar = m.bodies[hat_id].pos;
    // Pelvis: Dumas origin (L5/S1) on the line mid-HJC → model lumbar joint, at the
    // table's pelvis length (scaled with the pelvis) from mid-HJC. The MyoLeg lumbar joint
    // itself sits ≈ 0.17 m above the hips, much higher than a Dumas L5/S1 (0.094 m).
    let pelvis = m.body_id("pelvis")?;
    let hip_mid = 0.5 * (m.bodies[m.body_id("femur_r")?].pos + m.bodies[m.body_id("femur_l")?].pos);
    let lp = dumas(Segment::Pelvis, opts.sex).length * len.pelvis;
    let to_lumbar = lumbar - hip_mid;
    let ljc = hip_mid + to_lumbar * (lp / to_lumbar.norm().max(1e-9));
    out[pelvis] = component(Segment::Pelvis, opts, lp, ljc, false);
    for (si, s) in ["r", "l"].iter().enumerate() {
        let mirror = si == 1;
        out[m.body_id(&format!("femur_{s}"))?] = component(
            Segment::Thigh,
            opts,
            len.thigh[si],
            Vector3::zeros(),
            mirror,
        );
        out[m.body_id(&format!("tibia_{s}"))?] =
            component(Segment::Leg, opts, len.shank[si], Vector3::zeros(), mirror);
        // Foot: origin at the ankle centre (talus origin), expressed in the calcn frame.
        let calcn = m.body_id(&format!("calcn_{s}"))?;
        let origin = -(m.bodies[calcn].quat.inverse() * m.bodies[calcn].pos);
        let mut f = component(Segment::Foot, opts, len.foot[si], Vector3::zeros(), mirror);
        f.com = origin + m.bodies[calcn].quat.inverse() * f.com;
        let r = m.bodies[calcn].quat.inverse().to_rotation_matrix();
        f.inertia = r.matrix() * f.inertia * r.matrix().transpose();
        out[calcn] = f;
    }
    out[hat_id] = hat_inertia(opts, None);
    Ok(out)
}

/// Upper-body landmarks in the HAT (torso) frame — origin the lumbar joint, x anterior,
/// y superior, z right — averaged over the calibration frames. Side arrays `[right, left]`;
/// `None` = not available (that part falls back to the default posture).
#[derive(Debug, Clone, Default)]
pub struct UpperBody {
    /// C7/T1 joint centre (Dumas CJC, see [`cervical_joint_centre`]).
    pub cjc: Option<Vector3<f64>>,
    /// Centroid of the head markers (direction of the head/neck axis from the CJC).
    pub head: Option<Vector3<f64>>,
    /// Gleno-humeral centres.
    pub shoulder: [Option<Vector3<f64>>; 2],
    /// Elbow joint centres.
    pub elbow: [Option<Vector3<f64>>; 2],
    /// Wrist joint centres.
    pub wrist: [Option<Vector3<f64>>; 2],
    /// Distal end of the hand segment (PiG FIN marker ≈ 2nd metacarpal head).
    pub hand_end: [Option<Vector3<f64>>; 2],
    /// Raw C7, CLAV, T10 and STRN marker positions (Plug-in-Gait thorax axis,
    /// [`plug_in_gait_inertias`]).
    pub c7: Option<Vector3<f64>>,
    pub clav: Option<Vector3<f64>>,
    pub t10: Option<Vector3<f64>>,
    pub strn: Option<Vector3<f64>>,
}

/// Dumas 2007 (after Reed et al. 1999) C7/T1 joint centre from the C7 and jugular-notch
/// (PiG CLAV) markers: from C7 towards CLAV at 55 % (male) / 53 % (female) of their
/// distance, the direction turned upward by 8° / 14° about the lateral axis `z`.
pub fn cervical_joint_centre(
    c7: Vector3<f64>,
    clav: Vector3<f64>,
    z: Vector3<f64>,
    sex: Sex,
) -> Vector3<f64> {
    let (ratio, deg) = match sex {
        Sex::Male => (0.55, 8.0f64),
        Sex::Female => (0.53, 14.0f64),
    };
    let v = clav - c7;
    let axis = nalgebra::Unit::new_normalize(z);
    // Positive rotation about +z (right) turns anterior (+x) towards superior (+y).
    let r = nalgebra::Rotation3::from_axis_angle(&axis, deg.to_radians());
    c7 + r * v * ratio
}

/// Dumas segment axes as columns: Y from `dist` to `prox` (the segment axis), X the
/// `anterior` reference made orthogonal to Y, Z = X × Y. `None` when the joint centres are
/// within 1 mm or the segment lies along `anterior`.
pub fn segment_axes(
    prox: Vector3<f64>,
    dist: Vector3<f64>,
    anterior: Vector3<f64>,
) -> Option<Matrix3<f64>> {
    let d = prox - dist;
    let l = d.norm();
    if !(l.is_finite() && l > 1e-3) {
        return None;
    }
    let y = d / l;
    let x = (anterior - y * y.dot(&anterior)).try_normalize(1e-6)?;
    Some(Matrix3::from_columns(&[x, y, x.cross(&y)]))
}

/// Dumas segment placed by its proximal (origin) and distal points, X anterior (the HAT x
/// made orthogonal to the segment axis), Y distal→proximal, Z = X × Y.
fn placed(
    seg: Segment,
    opts: &BsipOptions,
    origin: Vector3<f64>,
    other: Vector3<f64>,
    proximal_is_origin: bool,
    mirror: bool,
) -> Option<BodyInertia> {
    let (prox, dist) = if proximal_is_origin {
        (origin, other)
    } else {
        (other, origin)
    };
    let l = (prox - dist).norm();
    let r = segment_axes(prox, dist, Vector3::x())?;
    let local = component(seg, opts, l, Vector3::zeros(), mirror);
    Some(BodyInertia {
        mass: local.mass,
        com: origin + r * local.com,
        inertia: r * local.inertia * r.transpose(),
    })
}

/// Mass properties of the HAT in its own frame (origin = lumbar joint): Dumas thorax,
/// head/neck, arms, forearms and hands. With `ub = None` (lower-body marker set) a neutral
/// posture: CJC at `L_thorax` above the lumbar joint, arms hanging from gleno-humeral
/// centres at CJC + (0, −0.06, ±0.175)·k (module docs). With landmarks, each segment is
/// placed by them (thorax LJC→CJC, head/neck from the CJC towards the head-marker centroid
/// at the table length × k, arm GH→elbow, forearm elbow→wrist, hand wrist→hand end);
/// missing parts keep the neutral posture.
pub fn hat_inertia(opts: &BsipOptions, ub: Option<&UpperBody>) -> BodyInertia {
    hat_inertia_without_arms(opts, ub, [false, false])
}

/// [`hat_inertia`] without the arm, forearm and hand of the sides marked in `drop`
/// (`[right, left]`): the HAT of a model whose arms are moved by their own markers
/// ([`crate::dynamics::arms`]). The other parts are placed exactly as in [`hat_inertia`].
pub fn hat_inertia_without_arms(
    opts: &BsipOptions,
    ub: Option<&UpperBody>,
    drop: [bool; 2],
) -> BodyInertia {
    let k = opts.stature / reference_stature(opts.sex);
    let len = |s: Segment| dumas(s, opts.sex).length * k;
    let lt = len(Segment::Thorax);
    let ub = ub.cloned().unwrap_or_default();
    let cjc = ub.cjc.unwrap_or(Vector3::new(0.0, lt, 0.0));
    let mut parts = Vec::new();
    parts.push(
        placed(Segment::Thorax, opts, cjc, Vector3::zeros(), true, false).unwrap_or_else(|| {
            component(Segment::Thorax, opts, lt, Vector3::new(0.0, lt, 0.0), false)
        }),
    );
    let lh = len(Segment::HeadNeck);
    let head = ub
        .head
        .and_then(|h| (h - cjc).try_normalize(1e-6))
        .map(|u| cjc + u * lh)
        .and_then(|vertex| placed(Segment::HeadNeck, opts, cjc, vertex, false, false));
    parts.push(head.unwrap_or_else(|| component(Segment::HeadNeck, opts, lh, cjc, false)));
    for (si, mirror) in [false, true].into_iter().enumerate() {
        if drop[si] {
            continue;
        }
        let side = if mirror { -1.0 } else { 1.0 };
        let (la, lf, lhd) = (len(Segment::Arm), len(Segment::Forearm), len(Segment::Hand));
        let gh = ub.shoulder[si].unwrap_or(cjc + Vector3::new(0.0, -0.06, 0.175 * side) * k);
        let elbow = ub.elbow[si].unwrap_or(gh - Vector3::new(0.0, la, 0.0));
        let wrist = ub.wrist[si].unwrap_or(elbow - Vector3::new(0.0, lf, 0.0));
        let hand = ub.hand_end[si].unwrap_or(wrist - Vector3::new(0.0, lhd, 0.0));
        parts.push(
            placed(Segment::Arm, opts, gh, elbow, true, mirror)
                .unwrap_or_else(|| component(Segment::Arm, opts, la, gh, mirror)),
        );
        parts.push(
            placed(Segment::Forearm, opts, elbow, wrist, true, mirror)
                .unwrap_or_else(|| component(Segment::Forearm, opts, lf, elbow, mirror)),
        );
        parts.push(
            placed(Segment::Hand, opts, wrist, hand, true, mirror)
                .unwrap_or_else(|| component(Segment::Hand, opts, lhd, wrist, mirror)),
        );
    }
    combine(&parts)
}

/// Which segment mass convention the subject model uses.
///
/// - `Dumas2007` (default; for dynamics): the tables of this module.
/// - `Winter2009`: Dumas' geometry with Winter 2009's (Dempster's) mass fractions, the
///   thesis' mass distribution ([`MassFractions::Winter2009`]); for dynamics.
/// - `PlugInGait`: Vicon Plug-in-Gait's centre-of-mass model, so that the whole-body CoM
///   is comparable with Vicon's `CentreOfMass` output — see [`plug_in_gait_inertias`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MassConvention {
    #[default]
    Dumas2007,
    Winter2009,
    PlugInGait,
}

impl MassConvention {
    /// The mass fractions the Dumas-geometry segments get under this convention.
    pub fn fractions(self) -> MassFractions {
        match self {
            MassConvention::Winter2009 => MassFractions::Winter2009,
            MassConvention::Dumas2007 | MassConvention::PlugInGait => MassFractions::Dumas2007,
        }
    }
}

/// Plug-in-Gait (Dempster, as tabulated in Winter 2009 Table 4.1 and used by Vicon PiG /
/// pyCGM `segments.csv`) segment mass fractions of body mass. They sum to 1.
pub mod pig {
    pub const PELVIS: f64 = 0.142;
    pub const THIGH: f64 = 0.100;
    pub const SHANK: f64 = 0.0465;
    pub const FOOT: f64 = 0.0145;
    pub const THORAX: f64 = 0.355;
    pub const HEAD: f64 = 0.081;
    pub const UPPER_ARM: f64 = 0.028;
    pub const FOREARM: f64 = 0.016;
    pub const HAND: f64 = 0.006;
    /// CoM from the proximal joint centre, fraction of the segment (Dempster).
    pub const THIGH_COM: f64 = 0.433;
    pub const SHANK_COM: f64 = 0.433;
    pub const FOOT_COM: f64 = 0.5;
    pub const THORAX_COM: f64 = 0.63;
    pub const PELVIS_COM: f64 = 0.895;
    pub const UPPER_ARM_COM: f64 = 0.436;
    pub const FOREARM_COM: f64 = 0.430;
    pub const HAND_COM: f64 = 0.506;
    /// L5 = mid-HJC + `L5_RATIO` · |HJC_r − HJC_l| along the pelvis superior axis.
    pub const L5_RATIO: f64 = 0.925;
}

/// Mass properties of every body of `m` (indexed like `m.bodies`) by the Plug-in-Gait
/// centre-of-mass conventions, for comparing the whole-body CoM with Vicon's
/// `CentreOfMass` (not meant for dynamics). `base` are the current (Dumas) inertias of
/// `m`, `ub` the HAT landmarks. `None` unless `ub` has C7, CLAV, T10 and STRN.
///
/// Conventions (Vicon Plug-in-Gait CoM model; Dempster fractions [`pig`]; L5 and the
/// thorax/pelvis segments as in pyCGM `pycgmKinetics.getKinetics`, thorax axis through
/// the PiG thorax origin CLAV as in the PiG product documentation), all at q = 0 in the
/// body frames (HAT frame = pelvis axes at the lumbar joint):
/// - pelvis: L5 = mid-HJC + 0.925·|HJC_r − HJC_l|·y (pelvis superior axis); CoM at
///   0.895 from L5 towards mid-HJC;
/// - thigh / shank: CoM at 0.433 from the hip / knee centre on the line to the knee /
///   ankle centre (no antero-posterior offset); foot: midway ankle centre → MTP;
/// - thorax(+abdomen): axis through CLAV with the direction mid(T10, STRN) → mid(C7,
///   CLAV); C7 and L5 projected onto it; CoM at 0.63 from projected C7 towards
///   projected L5;
/// - head(+neck): centroid of the head markers;
/// - upper arm / forearm / hand: 0.436 / 0.430 / 0.506 from the shoulder / elbow / wrist
///   centre towards the elbow / wrist / hand end ([`UpperBody`]; the neutral posture of
///   [`hat_inertia`] where missing).
///
/// Inertia tensors: the Dumas tensors scaled by the mass ratio, about the new CoM.
pub fn plug_in_gait_inertias(
    m: &Model,
    opts: &BsipOptions,
    base: &[BodyInertia],
    ub: &UpperBody,
) -> Option<Vec<BodyInertia>> {
    let (c7, clav, t10, strn) = (ub.c7?, ub.clav?, ub.t10?, ub.strn?);
    let id = |n: &str| m.body_id(n).ok();
    let bm = opts.body_mass;
    let with = |d: &BodyInertia, frac: f64, com: Vector3<f64>| {
        let mass = frac * bm;
        let r = if d.mass > 0.0 { mass / d.mass } else { 0.0 };
        BodyInertia {
            mass,
            com,
            inertia: d.inertia * r,
        }
    };
    let mut out = base.to_vec();
    for b in out.iter_mut() {
        *b = BodyInertia::zero();
    }
    let pelvis = id("pelvis")?;
    let hips = [m.bodies[id("femur_r")?].pos, m.bodies[id("femur_l")?].pos];
    let mid = 0.5 * (hips[0] + hips[1]);
    let l5 = mid + Vector3::y() * pig::L5_RATIO * (hips[0] - hips[1]).norm();
    out[pelvis] = with(
        &base[pelvis],
        pig::PELVIS,
        l5 + (mid - l5) * pig::PELVIS_COM,
    );
    for s in ["r", "l"] {
        let femur = id(&format!("femur_{s}"))?;
        let tibia = id(&format!("tibia_{s}"))?;
        let calcn = id(&format!("calcn_{s}"))?;
        let talus = id(&format!("talus_{s}"))?;
        let toes = id(&format!("toes_{s}"))?;
        out[femur] = with(
            &base[femur],
            pig::THIGH,
            m.bodies[tibia].pos * pig::THIGH_COM,
        );
        out[tibia] = with(
            &base[tibia],
            pig::SHANK,
            m.bodies[talus].pos * pig::SHANK_COM,
        );
        let ankle = -(m.bodies[calcn].quat.inverse() * m.bodies[calcn].pos);
        out[calcn] = with(
            &base[calcn],
            pig::FOOT,
            ankle + (m.bodies[toes].pos - ankle) * pig::FOOT_COM,
        );
    }
    let hat = id(HAT)?;
    let hb = &m.bodies[hat];
    // L5 in the HAT frame (pelvis axes at q = 0).
    let l5h = hb.quat.inverse() * (l5 - hb.pos);
    let u = (0.5 * (c7 + clav) - 0.5 * (t10 + strn)).try_normalize(1e-6)?;
    let proj = |p: Vector3<f64>| clav + u * (p - clav).dot(&u);
    let (c7p, l5p) = (proj(c7), proj(l5h));
    let mut parts: Vec<(f64, Vector3<f64>)> = vec![
        (pig::THORAX, c7p + (l5p - c7p) * pig::THORAX_COM),
        (
            pig::HEAD,
            ub.head
                .unwrap_or(ub.cjc.unwrap_or(c7) + Vector3::y() * 0.12),
        ),
    ];
    let k = opts.stature / reference_stature(opts.sex);
    let len = |s: Segment| dumas(s, opts.sex).length * k;
    let cjc = ub.cjc.unwrap_or(c7);
    for si in 0..2 {
        let side = if si == 1 { -1.0 } else { 1.0 };
        let gh = ub.shoulder[si].unwrap_or(cjc + Vector3::new(0.0, -0.06, 0.175 * side) * k);
        let elbow = ub.elbow[si].unwrap_or(gh - Vector3::new(0.0, len(Segment::Arm), 0.0));
        let wrist = ub.wrist[si].unwrap_or(elbow - Vector3::new(0.0, len(Segment::Forearm), 0.0));
        let hand = ub.hand_end[si].unwrap_or(wrist - Vector3::new(0.0, len(Segment::Hand), 0.0));
        parts.push((pig::UPPER_ARM, gh + (elbow - gh) * pig::UPPER_ARM_COM));
        parts.push((pig::FOREARM, elbow + (wrist - elbow) * pig::FOREARM_COM));
        parts.push((pig::HAND, wrist + (hand - wrist) * pig::HAND_COM));
    }
    let frac: f64 = parts.iter().map(|p| p.0).sum();
    let com = parts.iter().fold(Vector3::zeros(), |a, p| a + p.1 * p.0) / frac;
    out[hat] = with(&base[hat], frac, com);
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mass_fractions_sum_to_body_mass() {
        let m = Model::myoleg();
        for sex in [Sex::Male, Sex::Female] {
            let o = BsipOptions {
                sex,
                body_mass: 63.6,
                stature: 1.58,
                ..BsipOptions::default()
            };
            let b = segment_inertias(&m, &o, &SegmentLengths::of_model(&m).unwrap()).unwrap();
            let tot: f64 = b.iter().map(|x| x.mass).sum();
            assert!((tot - 63.6).abs() < 1e-9, "{tot}");
            let thigh = b[m.body_id("femur_r").unwrap()];
            let f = dumas(Segment::Thigh, sex).mass / mass_sum(sex);
            assert!((thigh.mass - f * 63.6).abs() < 1e-9);
            // Left CoM mirrors the right in z.
            let tl = b[m.body_id("femur_l").unwrap()];
            assert!(
                (tl.com.z + thigh.com.z).abs() < 1e-12 && (tl.com.y - thigh.com.y).abs() < 1e-12
            );
            // Inertia tensors are symmetric positive definite.
            for x in &b {
                if x.mass > 0.0 {
                    assert!((x.inertia - x.inertia.transpose()).norm() < 1e-12);
                    let e = x.inertia.symmetric_eigenvalues();
                    assert!(e.iter().all(|v| *v > 0.0), "{:?}", e);
                }
            }
        }
        assert!((dumas(Segment::Leg, Sex::Male).mass - 0.048).abs() < 1e-12);
    }

    #[test]
    fn winter_fractions_move_mass_not_geometry() {
        let m = Model::myoleg();
        let len = SegmentLengths::of_model(&m).unwrap();
        let dumas_opts = BsipOptions {
            body_mass: 62.0,
            ..BsipOptions::default()
        };
        let winter_opts = BsipOptions {
            fractions: MassFractions::Winter2009,
            ..dumas_opts.clone()
        };
        let d = segment_inertias(&m, &dumas_opts, &len).unwrap();
        let w = segment_inertias(&m, &winter_opts, &len).unwrap();
        let tot: f64 = w.iter().map(|x| x.mass).sum();
        assert!((tot - 62.0).abs() < 1e-9, "{tot}");
        // Winter 2009 Table 4.1: thigh 0.100, leg 0.0465, foot 0.0145, pelvis 0.142; the
        // HAT (head-neck 0.081, thorax-abdomen 0.355, two arms of 0.050) 0.536.
        for (body, frac) in [
            ("femur_r", 0.100),
            ("tibia_l", 0.0465),
            ("calcn_r", 0.0145),
            ("pelvis", 0.142),
            (HAT, 0.536),
        ] {
            let id = m.body_id(body).unwrap();
            assert!(
                (w[id].mass - frac * 62.0).abs() < 1e-9,
                "{body} {}",
                w[id].mass
            );
            // A single Dumas segment keeps its CoM and its radii of gyration.
            if body != HAT {
                assert!((w[id].com - d[id].com).norm() < 1e-12, "{body}");
                let k = w[id].mass / d[id].mass;
                assert!((w[id].inertia - d[id].inertia * k).norm() < 1e-12, "{body}");
            }
        }
    }

    #[test]
    fn plug_in_gait_masses() {
        let m = Model::myoleg();
        let o = BsipOptions {
            body_mass: 63.6,
            ..Default::default()
        };
        let mut ub = UpperBody {
            c7: Some(Vector3::new(-0.05, 0.40, 0.0)),
            clav: Some(Vector3::new(0.10, 0.32, 0.0)),
            t10: Some(Vector3::new(-0.08, 0.20, 0.0)),
            ..Default::default()
        };
        assert!(plug_in_gait_inertias(&m, &o, &m.inertia, &ub).is_none());
        ub.strn = Some(Vector3::new(0.14, 0.15, 0.0));
        let b = plug_in_gait_inertias(&m, &o, &m.inertia, &ub).unwrap();
        let tot: f64 = b.iter().map(|x| x.mass).sum();
        assert!((tot - 63.6).abs() < 1e-9, "{tot}");
        let pel = b[m.body_id("pelvis").unwrap()];
        assert!((pel.mass - 0.142 * 63.6).abs() < 1e-9);
        // The thorax axis passes through CLAV: the HAT CoM is anterior of the spine.
        let hat = b[m.body_id(HAT).unwrap()];
        assert!(hat.com.x > 0.05, "{:?}", hat.com);
    }

    #[test]
    fn thigh_com_is_along_the_femur() {
        let m = Model::myoleg();
        let b = &m.inertia[m.body_id("femur_r").unwrap()];
        let l = SegmentLengths::of_model(&m).unwrap().thigh[0];
        assert!((b.com.y + 0.429 * l).abs() < 1e-12);
        assert!(l > 0.38 && l < 0.43, "{l}");
    }
}
