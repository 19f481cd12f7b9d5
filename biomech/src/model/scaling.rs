//! Kinematic scaling to the subject (thesis §2.1.5) from marker-derived joint centres.
//!
//! # Joint centres (per frame, lab frame)
//! - **Hip**: Harrington et al. 2007 (J Biomech 40:595) regression in the pelvis frame
//!   (origin mid-ASIS; z = LASI→RASI; x anterior ⟂ z in the plane of the ASIS and the
//!   sacrum/mid-PSIS; y = z × x), with PW = inter-ASIS and PD = mid-ASIS↔mid-PSIS (or
//!   SACR) distances, all in mm:
//!   `x = −0.24 PD − 9.9`, `y = −0.30 PW − 10.9`, `z = ±(0.33 PW + 7.3)` (+ right).
//! - **Knee**: Plug-in-Gait chord: KJC lies in the plane (HJC, THI, KNE), at distance
//!   `d = (knee width + marker diameter)/2` from KNE, with (KNE − KJC) ⟂ (HJC − KJC).
//! - **Ankle**: the same chord with (KJC, TIB, ANK) and the ankle width.
//!
//! Chord solution (Thales): with L = |C − B|, u = (C − B)/L and w the in-plane unit normal
//! of u pointing medially, `J = B + √(L²−d²)·(cos α u + sin α w)`, `sin α = d/L`.
//!
//! # Segment scaling
//! One isotropic factor per segment, the mean over the calibration frames of a subject
//! length divided by the same length on the unscaled model:
//! pelvis = inter-ASIS distance (markers vs MyoLeg sites RASI/LASI); thigh = |HJC − KJC|
//! vs the femur→tibia offset; shank = |KJC − AJC| vs the tibia→talus offset; foot =
//! |HEE − TOE| vs MyoLeg site RCAL/LCAL → the model toe point (MTP joint + dorsal offset,
//! [`TOE_DORSAL_OFFSET`]); torso = stature / Dumas reference stature. A factor scales
//! everything expressed in that segment's frame: child-body offsets, joint anchors, sites,
//! wrap-geom centres, radii and half-lengths, and the coupled knee translations (by the
//! parent's — femur — factor). Mass properties are then recomputed ([`super::bsip`]).

use super::bsip::{self, BsipOptions, SegmentLengths, Sex};
use super::{JointDrive, JointKind, Model, ModelError, Result, HAT};
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Dorsal offset of the PiG toe marker (2nd metatarsal head) above the MTP joint, m.
pub const TOE_DORSAL_OFFSET: f64 = 0.02;

/// Marker trajectories (lab frame, m, NaN = missing), one `Vec` per marker.
#[derive(Debug, Clone, Default)]
pub struct MarkerTable {
    pub names: Vec<String>,
    pub n_frames: usize,
    pub data: Vec<Vec<Vector3<f64>>>,
}

impl MarkerTable {
    /// From (name, positions) pairs; all must have the same length.
    pub fn from_tracks<'a>(
        tracks: impl IntoIterator<Item = (&'a str, &'a [[f64; 3]])>,
    ) -> Result<Self> {
        let mut t = MarkerTable::default();
        for (i, (n, p)) in tracks.into_iter().enumerate() {
            if i == 0 {
                t.n_frames = p.len();
            } else if p.len() != t.n_frames {
                return Err(ModelError::Input(format!(
                    "marker {n}: {} frames, expected {}",
                    p.len(),
                    t.n_frames
                )));
            }
            t.names.push(n.to_string());
            t.data
                .push(p.iter().map(|x| Vector3::new(x[0], x[1], x[2])).collect());
        }
        Ok(t)
    }

    /// Index of a marker.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Trajectory of a marker.
    pub fn get(&self, name: &str) -> Option<&[Vector3<f64>]> {
        self.index(name).map(|i| self.data[i].as_slice())
    }

    fn req(&self, name: &str) -> Result<&[Vector3<f64>]> {
        self.get(name).ok_or_else(|| {
            ModelError::Input(format!("marker {name} required for scaling is missing"))
        })
    }
}

/// Landmark marker names (Plug-in-Gait by default). Side arrays are `[right, left]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Landmarks {
    /// Right / left ASIS.
    pub asis: [String; 2],
    /// Right / left PSIS (used when both exist, else `sacrum`).
    pub psis: Option<[String; 2]>,
    /// Sacrum marker.
    pub sacrum: Option<String>,
    /// Thigh wand/marker.
    pub thigh: [String; 2],
    /// Lateral femoral epicondyle.
    pub knee: [String; 2],
    /// Shank wand/marker.
    pub tibia: [String; 2],
    /// Lateral malleolus.
    pub ankle: [String; 2],
    /// Heel.
    pub heel: [String; 2],
    /// Toe (2nd metatarsal head).
    pub toe: [String; 2],
    /// C7 spinous process (for the torso's calibration posture), optional.
    pub c7: Option<String>,
    /// Clavicle/jugular notch, optional.
    pub clav: Option<String>,
    /// 10th thoracic spinous process (Plug-in-Gait thorax axis), optional.
    pub t10: Option<String>,
    /// Xiphoid process of the sternum (Plug-in-Gait thorax axis), optional.
    pub strn: Option<String>,
    /// Head markers (their centroid orients the head/neck segment of the HAT).
    pub head: Vec<String>,
    /// Acromion markers \[right, left\] (gleno-humeral centre below them).
    pub shoulder: Option<[String; 2]>,
    /// Lateral epicondyle of the humerus \[right, left\].
    pub elbow: Option<[String; 2]>,
    /// Wrist bar markers, radial and ulnar side, per side \[right, left\].
    pub wrist: Option<[[String; 2]; 2]>,
    /// Hand marker (dorsum, ≈ 2nd metacarpal head) \[right, left\].
    pub finger: Option<[String; 2]>,
}

fn pair(r: &str, l: &str) -> [String; 2] {
    [r.to_string(), l.to_string()]
}

impl Default for Landmarks {
    fn default() -> Self {
        Landmarks {
            asis: pair("RASI", "LASI"),
            psis: Some(pair("RPSI", "LPSI")),
            sacrum: Some("SACR".into()),
            thigh: pair("RTHI", "LTHI"),
            knee: pair("RKNE", "LKNE"),
            tibia: pair("RTIB", "LTIB"),
            ankle: pair("RANK", "LANK"),
            heel: pair("RHEE", "LHEE"),
            toe: pair("RTOE", "LTOE"),
            c7: Some("C7".into()),
            clav: Some("CLAV".into()),
            t10: Some("T10".into()),
            strn: Some("STRN".into()),
            head: ["LFHD", "RFHD", "LBHD", "RBHD"].map(String::from).to_vec(),
            shoulder: Some(pair("RSHO", "LSHO")),
            elbow: Some(pair("RELB", "LELB")),
            wrist: Some([pair("RWRA", "RWRB"), pair("LWRA", "LWRB")]),
            finger: Some(pair("RFIN", "LFIN")),
        }
    }
}

/// Subject measurements.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Anthropometry {
    /// Body mass, kg.
    pub body_mass: f64,
    /// Stature, m.
    pub stature: f64,
    /// BSIP table (default male).
    pub sex: Sex,
    /// Knee widths \[right, left\], m (PiG `KneeWidth`); `default_knee_width` when absent.
    pub knee_width: [Option<f64>; 2],
    /// Ankle widths \[right, left\], m (PiG `AnkleWidth`).
    pub ankle_width: [Option<f64>; 2],
    /// Typical adult knee width used when not measured, m (default 0.10).
    pub default_knee_width: f64,
    /// Typical adult ankle width used when not measured, m (default 0.07).
    pub default_ankle_width: f64,
    /// Marker diameter, m (default 0.014, the PiG default).
    pub marker_diameter: f64,
    /// Segment mass fractions (default Dumas 2007; [`super::bsip::MassFractions`]).
    pub mass_fractions: super::bsip::MassFractions,
}

impl Default for Anthropometry {
    fn default() -> Self {
        Anthropometry {
            body_mass: 75.0,
            stature: 1.77,
            sex: Sex::Male,
            knee_width: [None, None],
            ankle_width: [None, None],
            default_knee_width: 0.10,
            default_ankle_width: 0.07,
            marker_diameter: 0.014,
            mass_fractions: super::bsip::MassFractions::Dumas2007,
        }
    }
}

impl Anthropometry {
    /// Knee offset d (m) of side s (0 right, 1 left).
    pub fn knee_offset(&self, s: usize) -> f64 {
        0.5 * (self.knee_width[s].unwrap_or(self.default_knee_width) + self.marker_diameter)
    }
    /// Ankle offset d (m).
    pub fn ankle_offset(&self, s: usize) -> f64 {
        0.5 * (self.ankle_width[s].unwrap_or(self.default_ankle_width) + self.marker_diameter)
    }
    /// The segment-parameter options of this subject (sex, mass, stature).
    pub fn bsip(&self) -> BsipOptions {
        BsipOptions {
            sex: self.sex,
            body_mass: self.body_mass,
            stature: self.stature,
            fractions: self.mass_fractions,
        }
    }
    /// Check values; names the bad field.
    pub fn validate(&self) -> Result<()> {
        self.bsip().validate()?;
        for (n, v) in [
            ("default_knee_width", self.default_knee_width),
            ("default_ankle_width", self.default_ankle_width),
            ("marker_diameter", self.marker_diameter),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 0.3) {
                return Err(ModelError::Input(format!(
                    "anthropometry.{n} = {v} not in (0, 0.3) m"
                )));
            }
        }
        Ok(())
    }
}

/// Per-frame joint centres (NaN where inputs are missing), `[right, left]`.
#[derive(Debug, Clone)]
pub struct JointCentres {
    pub hip: [Vec<Vector3<f64>>; 2],
    pub knee: [Vec<Vector3<f64>>; 2],
    pub ankle: [Vec<Vector3<f64>>; 2],
    /// Pelvis anatomical frame (columns x anterior, y up, z right), None where missing.
    pub pelvis: Vec<Option<Rotation3<f64>>>,
}

fn nan3() -> Vector3<f64> {
    Vector3::repeat(f64::NAN)
}

fn finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Plug-in-Gait chord function (see module docs). `medial` is a reference direction
/// towards the body's midline; returns NaN if inputs are degenerate.
pub fn chord(
    a: Vector3<f64>,
    b: Vector3<f64>,
    c: Vector3<f64>,
    d: f64,
    medial: Vector3<f64>,
) -> Vector3<f64> {
    let bc = c - b;
    let l = bc.norm();
    if l.is_nan() || l <= d || !finite(&a) || !finite(&b) || !finite(&c) {
        return nan3();
    }
    let u = bc / l;
    let ba = a - b;
    let mut w = ba - u * ba.dot(&u);
    if w.norm() < 1e-9 {
        return nan3();
    }
    w.normalize_mut();
    if w.dot(&medial) < 0.0 {
        w = -w;
    }
    let sa = d / l;
    let ca = (1.0 - sa * sa).sqrt();
    b + (u * ca + w * sa) * (l * ca)
}

/// Pelvis frame (x anterior, y up, z right) from ASIS and posterior markers.
pub fn pelvis_frame(
    rasi: Vector3<f64>,
    lasi: Vector3<f64>,
    post: Vector3<f64>,
) -> Option<Rotation3<f64>> {
    let z = (rasi - lasi).try_normalize(1e-9)?;
    let mid = 0.5 * (rasi + lasi);
    let a = mid - post;
    let x = (a - z * a.dot(&z)).try_normalize(1e-9)?;
    let y = z.cross(&x);
    Some(Rotation3::from_matrix_unchecked(
        nalgebra::Matrix3::from_columns(&[x, y, z]),
    ))
}

/// Harrington 2007 hip joint centres (lab frame) of one frame, `[right, left]`.
pub fn harrington_hjc(
    rasi: Vector3<f64>,
    lasi: Vector3<f64>,
    post: Vector3<f64>,
) -> Option<[Vector3<f64>; 2]> {
    let r = pelvis_frame(rasi, lasi, post)?;
    let mid = 0.5 * (rasi + lasi);
    let pw = (rasi - lasi).norm() * 1000.0;
    let pd = (mid - post).norm() * 1000.0;
    let x = -0.24 * pd - 9.9;
    let y = -0.30 * pw - 10.9;
    let z = 0.33 * pw + 7.3;
    let f = |zz: f64| mid + r * (Vector3::new(x, y, zz) / 1000.0);
    Some([f(z), f(-z)])
}

fn posterior(t: &MarkerTable, lm: &Landmarks) -> Result<Vec<Vector3<f64>>> {
    if let Some([r, l]) = &lm.psis {
        if let (Some(a), Some(b)) = (t.get(r), t.get(l)) {
            return Ok(a.iter().zip(b).map(|(a, b)| 0.5 * (a + b)).collect());
        }
    }
    match &lm.sacrum {
        Some(s) => Ok(t.req(s)?.to_vec()),
        None => Err(ModelError::Input(
            "neither PSIS pair nor sacrum marker available".into(),
        )),
    }
}

/// Joint centres of every frame.
pub fn joint_centres(t: &MarkerTable, lm: &Landmarks, a: &Anthropometry) -> Result<JointCentres> {
    a.validate()?;
    let n = t.n_frames;
    let rasi = t.req(&lm.asis[0])?;
    let lasi = t.req(&lm.asis[1])?;
    let post = posterior(t, lm)?;
    let mut jc = JointCentres {
        hip: [vec![nan3(); n], vec![nan3(); n]],
        knee: [vec![nan3(); n], vec![nan3(); n]],
        ankle: [vec![nan3(); n], vec![nan3(); n]],
        pelvis: vec![None; n],
    };
    for f in 0..n {
        if let Some(h) = harrington_hjc(rasi[f], lasi[f], post[f]) {
            jc.hip[0][f] = h[0];
            jc.hip[1][f] = h[1];
            jc.pelvis[f] = pelvis_frame(rasi[f], lasi[f], post[f]);
        }
    }
    for s in 0..2 {
        let thi = t.req(&lm.thigh[s])?;
        let kne = t.req(&lm.knee[s])?;
        let tib = t.req(&lm.tibia[s])?;
        let ank = t.req(&lm.ankle[s])?;
        for f in 0..n {
            let Some(pr) = jc.pelvis[f] else { continue };
            // Medial = towards the other side: −z (right) for the right leg, +z for the left.
            let medial = pr * Vector3::z() * if s == 0 { -1.0 } else { 1.0 };
            let k = chord(thi[f], jc.hip[s][f], kne[f], a.knee_offset(s), medial);
            jc.knee[s][f] = k;
            jc.ankle[s][f] = chord(tib[f], k, ank[f], a.ankle_offset(s), medial);
        }
    }
    Ok(jc)
}

/// Isotropic scale factor per segment.
#[derive(Debug, Clone, Serialize)]
pub struct SegmentScales {
    pub pelvis: f64,
    /// \[right, left\]
    pub thigh: [f64; 2],
    pub shank: [f64; 2],
    pub foot: [f64; 2],
    pub torso: f64,
}

impl SegmentScales {
    /// All factors 1.
    pub fn identity() -> Self {
        SegmentScales {
            pelvis: 1.0,
            thigh: [1.0; 2],
            shank: [1.0; 2],
            foot: [1.0; 2],
            torso: 1.0,
        }
    }

    /// Factor applying to body `name`.
    pub fn of_body(&self, name: &str) -> f64 {
        let side = if name.ends_with("_l") { 1 } else { 0 };
        if name == "pelvis" {
            self.pelvis
        } else if name == HAT {
            self.torso
        } else if name.starts_with("femur") || name.starts_with("patella") {
            self.thigh[side]
        } else if name.starts_with("tibia") {
            self.shank[side]
        } else if name.starts_with("talus") || name.starts_with("calcn") || name.starts_with("toes")
        {
            self.foot[side]
        } else {
            1.0
        }
    }
}

/// Model toe point (PiG TOE) in the calcn frame of side `s`.
pub fn model_toe_point(m: &Model, s: usize) -> Result<Vector3<f64>> {
    let side = ["r", "l"][s];
    let toes = &m.bodies[m.body_id(&format!("toes_{side}"))?];
    Ok(toes.pos + Vector3::new(0.0, TOE_DORSAL_OFFSET, 0.0))
}

/// Model heel point (PiG HEE): MyoLeg site RCAL/LCAL in the calcn frame.
pub fn model_heel_point(m: &Model, s: usize) -> Result<Vector3<f64>> {
    Ok(m.site(["RCAL", "LCAL"][s])?.pos)
}

fn mean_ratio(num: impl Iterator<Item = f64>, den: f64) -> Result<f64> {
    let v: Vec<f64> = num.filter(|x| x.is_finite()).collect();
    if v.is_empty() || den <= 0.0 {
        return Err(ModelError::Input(
            "no valid frames to measure a segment length".into(),
        ));
    }
    Ok(v.iter().sum::<f64>() / v.len() as f64 / den)
}

/// Scale factors from the calibration `frames`.
pub fn segment_scales(
    m: &Model,
    t: &MarkerTable,
    lm: &Landmarks,
    jc: &JointCentres,
    a: &Anthropometry,
    frames: &[usize],
) -> Result<SegmentScales> {
    let rasi = t.req(&lm.asis[0])?;
    let lasi = t.req(&lm.asis[1])?;
    let model_pw = (m.site("RASI")?.pos - m.site("LASI")?.pos).norm();
    let pelvis = mean_ratio(frames.iter().map(|&f| (rasi[f] - lasi[f]).norm()), model_pw)?;
    let mut s = SegmentScales::identity();
    s.pelvis = pelvis;
    for k in 0..2 {
        let side = ["r", "l"][k];
        let thigh_m = m.bodies[m.body_id(&format!("tibia_{side}"))?].pos.norm();
        let shank_m = m.bodies[m.body_id(&format!("talus_{side}"))?].pos.norm();
        let foot_m = (model_toe_point(m, k)? - model_heel_point(m, k)?).norm();
        s.thigh[k] = mean_ratio(
            frames
                .iter()
                .map(|&f| (jc.hip[k][f] - jc.knee[k][f]).norm()),
            thigh_m,
        )?;
        s.shank[k] = mean_ratio(
            frames
                .iter()
                .map(|&f| (jc.knee[k][f] - jc.ankle[k][f]).norm()),
            shank_m,
        )?;
        let hee = t.req(&lm.heel[k])?;
        let toe = t.req(&lm.toe[k])?;
        s.foot[k] = mean_ratio(frames.iter().map(|&f| (hee[f] - toe[f]).norm()), foot_m)?;
    }
    s.torso = a.stature / bsip::reference_stature(a.sex);
    for v in [
        s.pelvis, s.torso, s.thigh[0], s.thigh[1], s.shank[0], s.shank[1], s.foot[0], s.foot[1],
    ] {
        if !(0.5..=2.0).contains(&v) {
            return Err(ModelError::Input(format!(
                "implausible segment scale factor {v:.3} (markers or landmark names wrong?)"
            )));
        }
    }
    Ok(s)
}

impl Model {
    /// Geometry scaled per segment (see module docs). Mass properties are kept; call
    /// [`Model::with_bsip`] afterwards.
    pub fn scaled(&self, s: &SegmentScales) -> Model {
        let mut m = self.clone();
        let f: Vec<f64> = m.bodies.iter().map(|b| s.of_body(&b.name)).collect();
        for b in m.bodies.iter_mut() {
            if let Some(p) = b.parent {
                b.pos *= f[p];
            }
        }
        for j in m.joints.iter_mut() {
            j.pos *= f[j.body];
            if j.kind == JointKind::Slide {
                if let JointDrive::Coupled { poly, .. } = &mut j.drive {
                    let pf = self.bodies[j.body].parent.map(|p| f[p]).unwrap_or(1.0);
                    for c in poly.iter_mut() {
                        *c *= pf;
                    }
                }
            }
        }
        for st in m.sites.iter_mut() {
            st.pos *= f[st.body];
        }
        for g in m.wrap_geoms.iter_mut() {
            g.pose.translation.vector *= f[g.body];
            g.radius *= f[g.body];
            g.half_length *= f[g.body];
        }
        m
    }

    /// Replace all mass properties by Dumas 2007 for this (scaled) geometry.
    pub fn with_bsip(mut self, opts: &BsipOptions) -> Result<Model> {
        let len = SegmentLengths::of_model(&self)?;
        self.inertia = bsip::segment_inertias(&self, opts, &len)?;
        Ok(self)
    }
}

/// What scaling did.
#[derive(Debug, Clone, Serialize)]
pub struct ScaleReport {
    pub scales: SegmentScales,
    /// Mean segment lengths of the subject, m.
    pub lengths: SegmentLengths,
    pub total_mass: f64,
    pub calibration_frames: usize,
    /// Whether the HAT mass distribution was placed by upper-body markers.
    pub hat_from_markers: bool,
    /// HAT centre of mass in its frame (origin lumbar joint), m.
    pub hat_com: [f64; 3],
    /// Segment mass convention actually applied ([`super::bsip::MassConvention`]).
    pub mass_convention: super::bsip::MassConvention,
}

/// Scale `m` to the subject: joint centres, factors, geometry and BSIP.
pub fn scale_to_subject(
    m: &Model,
    t: &MarkerTable,
    lm: &Landmarks,
    a: &Anthropometry,
    frames: &[usize],
) -> Result<(Model, JointCentres, ScaleReport)> {
    let jc = joint_centres(t, lm, a)?;
    let s = segment_scales(m, t, lm, &jc, a, frames)?;
    let sm = m.scaled(&s).with_bsip(&a.bsip())?;
    let lengths = SegmentLengths::of_model(&sm)?;
    let rep = ScaleReport {
        scales: s,
        lengths,
        total_mass: sm.total_mass(),
        calibration_frames: frames.len(),
        hat_from_markers: false,
        mass_convention: super::bsip::MassConvention::Dumas2007,
        hat_com: {
            let h = sm.inertia[sm.body_id(HAT)?];
            [h.com.x, h.com.y, h.com.z]
        },
    };
    Ok((sm, jc, rep))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chord_is_perpendicular_at_distance() {
        let b = Vector3::new(0.0, 0.0, 1.0); // hip
        let c = Vector3::new(0.05, 0.0, 0.55); // lateral epicondyle
        let a = Vector3::new(0.06, 0.02, 0.75); // thigh wand
        let d = 0.05;
        let j = chord(a, b, c, d, Vector3::new(-1.0, 0.0, 0.0));
        assert!(((c - j).norm() - d).abs() < 1e-12);
        assert!((c - j).dot(&(b - j)).abs() < 1e-12);
        assert!(j.x < c.x, "knee centre must be medial of the epicondyle");
        // In the plane of a, b, c.
        let n = (a - b).cross(&(c - b));
        assert!((j - b).dot(&n).abs() < 1e-12);
    }

    #[test]
    fn harrington_numbers() {
        // Pelvis aligned with the lab: x anterior, y... lab z up, right = lab -y.
        let rasi = Vector3::new(0.0, -0.125, 1.0);
        let lasi = Vector3::new(0.0, 0.125, 1.0);
        let sacr = Vector3::new(-0.16, 0.0, 1.0);
        let h = harrington_hjc(rasi, lasi, sacr).unwrap();
        // PW 250, PD 160: x = -48.3, y = -85.9, z = 89.8 (mm).
        assert!(
            (h[0] - Vector3::new(-0.0483, -0.0898, 1.0 - 0.0859)).norm() < 1e-9,
            "{}",
            h[0]
        );
        assert!((h[1] - Vector3::new(-0.0483, 0.0898, 1.0 - 0.0859)).norm() < 1e-9);
    }

    #[test]
    fn scaling_scales_geometry() {
        let m = Model::myoleg();
        let mut s = SegmentScales::identity();
        s.thigh[0] = 1.1;
        s.pelvis = 0.9;
        let sm = m.scaled(&s);
        let t = sm.body_id("tibia_r").unwrap();
        assert!((sm.bodies[t].pos - m.bodies[t].pos * 1.1).norm() < 1e-12);
        let fr = sm.body_id("femur_r").unwrap();
        assert!((sm.bodies[fr].pos - m.bodies[fr].pos * 0.9).norm() < 1e-12);
        let site = sm.site("RTH1").unwrap().pos;
        assert!((site - m.site("RTH1").unwrap().pos * 1.1).norm() < 1e-12);
        let g0 = m.wrap_geom("KnExt_at_fem_r_wrap").unwrap();
        let g1 = sm.wrap_geom("KnExt_at_fem_r_wrap").unwrap();
        assert!((g1.radius - 1.1 * g0.radius).abs() < 1e-12);
        // Left leg unchanged.
        let tl = sm.body_id("tibia_l").unwrap();
        assert_eq!(sm.bodies[tl].pos, m.bodies[tl].pos);
    }
}
