//! The musculoskeletal model: MyoLeg lower body (MuJoCo MJCF, converted from Rajagopal
//! 2016) plus one HAT segment, as an immutable kinematic tree over generalized coordinates.
//!
//! # Structure (thesis §2.1.1–2.1.3)
//! A segment chain model (§2.1.2): the pelvis is the root with a 6-DoF pose, every other
//! body hangs off its parent at a fixed offset (`pos`, `quat`, MuJoCo `w x y z`) followed by
//! its joints. Joints are MuJoCo hinges/slides applied **in document order, each about its
//! axis expressed in the body frame after the previous joints of that body** (MuJoCo's
//! `mj_kinematics`), with the anchor `pos` held fixed:
//!
//! `H_body = H_parent · [R(quat), pos] · Π_j T_j(θ_j)` (eq. 2.1 with θ_j a function of q)
//!
//! Each joint is driven by exactly one of:
//! - an independent generalized coordinate `q_k` (θ_j = q_k);
//! - a coupling `θ_j = Σ_i c_i q_k^i` (MuJoCo joint equality `polycoef`, qpos0 = 0), used for
//!   the knee translations/rotations and the patella, all functions of the knee angle — so
//!   FK and Jacobians use only the independent coordinates (eq. 2.1, "coupled motion");
//! - a constant (the MTP joints are fixed at 0).
//!
//! # Generalized coordinates (`Model::coords`, this order)
//! `pelvis_tx, pelvis_ty, pelvis_tz` (lab-frame translation of the pelvis origin, m),
//! `pelvis_rotation, pelvis_tilt, pelvis_list` (intrinsic Y–Z–X in the pelvis frame
//! after the file's base rotation, which maps pelvis +y (up) to lab +z: rotation = heading
//! about lab vertical, tilt about the pelvis medio-lateral axis (+ = posterior tilt),
//! list about the pelvis anterior axis), `lumbar_extension, lumbar_bending,
//! lumbar_rotation` (HAT on pelvis, axes pelvis z, x, y), then per side r, l:
//! `hip_flexion, hip_adduction, hip_rotation, knee_angle, ankle_angle, subtalar_angle`
//! with MyoLeg's names, axes and ranges. Signs (both sides): hip flexion +, knee flexion +,
//! ankle dorsiflexion + (MyoLeg axes), i.e. the same as Plug-in-Gait's sagittal angles.
//!
//! Lab frame: z up (C3D convention of the bundled data). Body frames (MyoLeg/OpenSim):
//! x anterior, y superior, z to the subject's right (for both sides; left sites have −z).
//!
//! # HAT
//! Body `torso` (the HAT; alias `hat` accepted by [`Model::body_id`]), child of `pelvis`, on a 3-DoF lumbar joint at the Rajagopal 2016 back-joint
//! location `(-0.1007, 0.0815, 0)` m in the pelvis frame (≈ L5/S1), scaled with the pelvis.
//! With a marker set without trunk markers the IK locks the lumbar coordinates, and the
//! trunk model sets them ([`trunk`]; setting `trunk`, default upright).
//!
//! # Mass properties
//! Dumas, Chèze & Verriest 2007 (`data/bsip/dumas2007.md`), see [`bsip`].
//!
//! Submodules: [`xml`] (parsing), [`bsip`] (segment inertial parameters), [`scaling`]
//! (joint centres from markers and segment scaling), [`crate::ik::registration`] (marker local
//! positions).

pub mod bsip;
pub mod motion;
pub mod scaling;
pub mod trunk;
pub mod xml;

pub use xml::{MuscleDef, PathElement, RawCoupling, Tendon};

use nalgebra::{Dyn, Isometry3, Matrix3, OMatrix, Translation3, UnitQuaternion, Vector3, U3};
use std::collections::HashMap;

/// Errors from model loading, scaling and registration.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The XML could not be parsed or uses an unsupported feature.
    #[error("model xml: {0}")]
    Parse(String),
    /// A name referenced somewhere does not exist.
    #[error("unknown {kind} {name:?}")]
    Unknown { kind: &'static str, name: String },
    /// Input data (markers, anthropometrics) is insufficient or invalid.
    #[error("invalid input: {0}")]
    Input(String),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, ModelError>;

/// 3×nq Jacobian.
pub type Jacobian = OMatrix<f64, U3, Dyn>;

/// Hinge (angle, rad) or slide (length, m).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum JointKind {
    Hinge,
    Slide,
}

/// What sets a joint's value.
#[derive(Debug, Clone, PartialEq)]
pub enum JointDrive {
    /// θ = q\[k\].
    Coordinate(usize),
    /// θ = Σ_i poly\[i\] · q\[coord\]^i (MuJoCo joint equality).
    Coupled { coord: usize, poly: [f64; 5] },
    /// θ = constant.
    Fixed(f64),
}

/// One joint degree of freedom.
#[derive(Debug, Clone)]
pub struct Joint {
    pub name: String,
    /// Body the joint moves (relative to its parent).
    pub body: usize,
    pub kind: JointKind,
    /// Unit axis in the body frame (after the previous joints of the same body).
    pub axis: Vector3<f64>,
    /// Anchor in the body frame.
    pub pos: Vector3<f64>,
    /// Range from the file (`limited`), rad or m.
    pub range: Option<(f64, f64)>,
    pub drive: JointDrive,
}

/// A generalized coordinate.
#[derive(Debug, Clone)]
pub struct Coordinate {
    pub name: String,
    /// The joint it drives directly.
    pub joint: usize,
    pub kind: JointKind,
    /// Box constraint used by IK (rad or m); ±∞ when unlimited.
    pub range: (f64, f64),
}

/// A rigid body (segment).
#[derive(Debug, Clone)]
pub struct Body {
    pub name: String,
    pub parent: Option<usize>,
    /// Offset of the body frame in the parent frame at zero joint values.
    pub pos: Vector3<f64>,
    pub quat: UnitQuaternion<f64>,
    /// Indices into [`Model::joints`], in application order.
    pub joints: Vec<usize>,
}

/// Mass, centre of mass (body frame) and inertia tensor about the CoM (body axes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyInertia {
    pub mass: f64,
    pub com: Vector3<f64>,
    pub inertia: Matrix3<f64>,
}

impl BodyInertia {
    /// A massless body.
    pub fn zero() -> Self {
        BodyInertia {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia: Matrix3::zeros(),
        }
    }
}

/// A named point fixed on a body.
#[derive(Debug, Clone)]
pub struct Site {
    pub name: String,
    pub body: usize,
    pub pos: Vector3<f64>,
}

/// Wrapping surface type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum WrapKind {
    Sphere,
    /// Cylinder along its local z axis.
    Cylinder,
}

/// A wrapping geom (MuJoCo `size`: radius, and half-length for cylinders).
#[derive(Debug, Clone)]
pub struct WrapGeom {
    pub name: String,
    pub body: usize,
    pub kind: WrapKind,
    /// Pose of the geom in the body frame.
    pub pose: Isometry3<f64>,
    pub radius: f64,
    /// Cylinder half-length (0 for spheres).
    pub half_length: f64,
}

/// World poses for one configuration, plus what Jacobians need.
#[derive(Debug, Clone)]
pub struct Poses {
    /// World pose of every body, indexed like [`Model::bodies`].
    pub body: Vec<Isometry3<f64>>,
    /// World joint axis of every joint at this configuration.
    pub joint_axis: Vec<Vector3<f64>>,
    /// World joint anchor of every joint.
    pub joint_anchor: Vec<Vector3<f64>>,
    /// dθ_j/dq of the coordinate driving joint j (1 for direct, poly' for coupled, 0 fixed).
    pub joint_dq: Vec<f64>,
}

/// The immutable model.
#[derive(Debug, Clone)]
pub struct Model {
    pub bodies: Vec<Body>,
    pub joints: Vec<Joint>,
    pub coords: Vec<Coordinate>,
    pub sites: Vec<Site>,
    pub wrap_geoms: Vec<WrapGeom>,
    pub tendons: Vec<Tendon>,
    pub muscles: Vec<MuscleDef>,
    /// Couplings as read from the file (unscaled).
    pub couplings: Vec<RawCoupling>,
    /// Mass properties per body (indexed like `bodies`).
    pub inertia: Vec<BodyInertia>,
    /// Extra thickness below the MyoLeg sole per foot (`[right, left]`, m, along the
    /// calcn −y axis): the shoe sole, measured from the reference kinematics in flat
    /// stance ([`crate::assemble::load_reference`]); the contact points sit that much lower.
    pub sole_offset_m: [f64; 2],
    /// Joints affecting each body: all joints of the body and its ancestors.
    chain: Vec<Vec<usize>>,
    body_index: HashMap<String, usize>,
    coord_index: HashMap<String, usize>,
    site_index: HashMap<String, usize>,
}

/// Name of the added head–arms–trunk body.
pub const HAT: &str = "torso";
/// Lumbar joint location in the (unscaled) pelvis frame, Rajagopal 2016 back joint, m.
pub const LUMBAR_IN_PELVIS: [f64; 3] = [-0.1007, 0.0815, 0.0];
/// Lumbar coordinate ranges (rad), as Rajagopal 2016.
pub const LUMBAR_RANGE: (f64, f64) = (-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
/// Joints held at a constant 0 (MTP).
pub const FIXED_JOINTS: [&str; 2] = ["mtp_angle_r", "mtp_angle_l"];

const CHAIN_XML: &str = include_str!("../../../data/models/myoleg/myolegs_chain.xml");
const TENDON_XML: &str = include_str!("../../../data/models/myoleg/myolegs_tendon.xml");
const MUSCLE_XML: &str = include_str!("../../../data/models/myoleg/myolegs_muscle.xml");
const ASSETS_XML: &str = include_str!("../../../data/models/myoleg/myolegs_assets.xml");
const TOP_XML: &str = include_str!("../../../data/models/myoleg/myolegs.xml");

/// Σ c_i x^i and its derivative.
pub fn poly_eval(c: &[f64; 5], x: f64) -> (f64, f64) {
    let mut v = 0.0;
    let mut d = 0.0;
    for i in (0..5).rev() {
        d = d * x + v;
        v = v * x + c[i];
    }
    (v, d)
}

impl Model {
    /// The bundled MyoLeg model (embedded XML), unscaled, with Dumas 2007 male mass
    /// properties for a 75 kg reference subject ([`bsip::BsipOptions::default`]).
    pub fn myoleg() -> Self {
        Self::from_xml_strs(CHAIN_XML, TENDON_XML, MUSCLE_XML, &[ASSETS_XML, TOP_XML])
            .expect("bundled MyoLeg XML parses")
    }

    /// Build from XML text: the body chain, tendons, muscles and any files holding
    /// `<equality>` joint couplings (MyoLeg keeps them in `myolegs_assets.xml`).
    pub fn from_xml_strs(
        chain: &str,
        tendon: &str,
        muscle: &str,
        equality_files: &[&str],
    ) -> Result<Self> {
        let raw = xml::parse_bodies(chain)?;
        let tendons = xml::parse_tendons(tendon)?;
        let muscles = xml::parse_muscles(muscle)?;
        let mut couplings = Vec::new();
        for t in equality_files {
            couplings.extend(xml::parse_couplings(t)?);
        }
        let mut m = Self::build(raw, tendons, muscles, couplings)?;
        m.inertia = bsip::segment_inertias(
            &m,
            &bsip::BsipOptions::default(),
            &bsip::SegmentLengths::of_model(&m)?,
        )?;
        Ok(m)
    }

    fn build(
        raw: Vec<xml::RawBody>,
        tendons: Vec<Tendon>,
        muscles: Vec<MuscleDef>,
        couplings: Vec<RawCoupling>,
    ) -> Result<Self> {
        if raw[0].parent.is_some() || raw[0].name != "pelvis" {
            return Err(ModelError::Parse(
                "first body must be the root 'pelvis'".into(),
            ));
        }
        if raw.iter().skip(1).any(|b| b.parent.is_none()) {
            return Err(ModelError::Parse(
                "only one root body (pelvis) supported".into(),
            ));
        }
        let mut bodies = Vec::new();
        let mut joints: Vec<Joint> = Vec::new();
        let mut coords: Vec<Coordinate> = Vec::new();
        let mut sites = Vec::new();
        let mut wrap_geoms = Vec::new();

        // Coordinate slots: pelvis 6, lumbar 3, then file order.
        let add_coord = |coords: &mut Vec<Coordinate>, name: &str, joint: usize, kind, range| {
            coords.push(Coordinate {
                name: name.to_string(),
                joint,
                kind,
                range,
            });
            coords.len() - 1
        };
        let inf = (f64::NEG_INFINITY, f64::INFINITY);
        // Pelvis: three slides along lab x, y, z expressed in the base-rotated pelvis frame,
        // then yaw/tilt/list hinges.
        let base = raw[0].quat;
        let lab = |v: Vector3<f64>| base.inverse() * v;
        let pelvis_dofs: [(&str, JointKind, Vector3<f64>); 6] = [
            ("pelvis_tx", JointKind::Slide, lab(Vector3::x())),
            ("pelvis_ty", JointKind::Slide, lab(Vector3::y())),
            ("pelvis_tz", JointKind::Slide, lab(Vector3::z())),
            ("pelvis_rotation", JointKind::Hinge, Vector3::y()),
            ("pelvis_tilt", JointKind::Hinge, Vector3::z()),
            ("pelvis_list", JointKind::Hinge, Vector3::x()),
        ];
        let mut pelvis_joints = Vec::new();
        for (name, kind, axis) in pelvis_dofs {
            let j = joints.len();
            let c = add_coord(&mut coords, name, j, kind, inf);
            joints.push(Joint {
                name: name.to_string(),
                body: 0,
                kind,
                axis: axis.normalize(),
                pos: Vector3::zeros(),
                range: None,
                drive: JointDrive::Coordinate(c),
            });
            pelvis_joints.push(j);
        }
        // Reserve lumbar coordinates (joints created with the HAT body below).
        let lumbar_names = ["lumbar_extension", "lumbar_bending", "lumbar_rotation"];
        let lumbar_axes = [Vector3::z(), Vector3::x(), Vector3::y()];
        let lumbar_coord0 = coords.len();
        for n in lumbar_names {
            add_coord(&mut coords, n, usize::MAX, JointKind::Hinge, LUMBAR_RANGE);
        }

        let dependent: HashMap<&str, &RawCoupling> = couplings
            .iter()
            .map(|c| (c.dependent.as_str(), c))
            .collect();
        let mut pending: Vec<(usize, String, [f64; 5])> = Vec::new();
        let mut joint_by_name: HashMap<String, usize> = HashMap::new();

        for (bi, rb) in raw.iter().enumerate() {
            let mut bj = Vec::new();
            if bi == 0 {
                bj = pelvis_joints.clone();
            }
            for rj in &rb.joints {
                let j = joints.len();
                let kind = if rj.slide {
                    JointKind::Slide
                } else {
                    JointKind::Hinge
                };
                let drive = if let Some(c) = dependent.get(rj.name.as_str()) {
                    pending.push((j, c.independent.clone(), c.polycoef));
                    JointDrive::Fixed(0.0)
                } else if FIXED_JOINTS.contains(&rj.name.as_str()) {
                    JointDrive::Fixed(0.0)
                } else {
                    let c = add_coord(&mut coords, &rj.name, j, kind, rj.range.unwrap_or(inf));
                    JointDrive::Coordinate(c)
                };
                joint_by_name.insert(rj.name.clone(), j);
                joints.push(Joint {
                    name: rj.name.clone(),
                    body: bi,
                    kind,
                    axis: rj.axis,
                    pos: rj.pos,
                    range: rj.range,
                    drive,
                });
                bj.push(j);
            }
            for (sn, sp) in &rb.sites {
                sites.push(Site {
                    name: sn.clone(),
                    body: bi,
                    pos: *sp,
                });
            }
            for g in &rb.geoms {
                wrap_geoms.push(WrapGeom {
                    name: g.name.clone(),
                    body: bi,
                    kind: if g.sphere {
                        WrapKind::Sphere
                    } else {
                        WrapKind::Cylinder
                    },
                    pose: Isometry3::from_parts(Translation3::from(g.pos), g.quat),
                    radius: g.size[0],
                    half_length: if g.sphere { 0.0 } else { g.size[1] },
                });
            }
            bodies.push(Body {
                name: rb.name.clone(),
                parent: rb.parent,
                pos: rb.pos,
                quat: rb.quat,
                joints: bj,
            });
        }
        for (j, indep, poly) in pending {
            let ij = *joint_by_name
                .get(&indep)
                .ok_or_else(|| ModelError::Unknown {
                    kind: "coupling joint",
                    name: indep.clone(),
                })?;
            let JointDrive::Coordinate(c) = joints[ij].drive else {
                return Err(ModelError::Parse(format!(
                    "coupling of {} to {indep}, which is not an independent coordinate",
                    joints[j].name
                )));
            };
            joints[j].drive = JointDrive::Coupled { coord: c, poly };
        }
        // HAT body with the lumbar joints.
        let hat = bodies.len();
        let mut hj = Vec::new();
        for (k, (n, a)) in lumbar_names.iter().zip(lumbar_axes).enumerate() {
            let j = joints.len();
            coords[lumbar_coord0 + k].joint = j;
            joints.push(Joint {
                name: n.to_string(),
                body: hat,
                kind: JointKind::Hinge,
                axis: a,
                pos: Vector3::zeros(),
                range: Some(LUMBAR_RANGE),
                drive: JointDrive::Coordinate(lumbar_coord0 + k),
            });
            hj.push(j);
        }
        bodies.push(Body {
            name: HAT.to_string(),
            parent: Some(0),
            pos: Vector3::from(LUMBAR_IN_PELVIS),
            quat: UnitQuaternion::identity(),
            joints: hj,
        });
        let nb = bodies.len();
        let mut m = Model {
            bodies,
            joints,
            coords,
            sites,
            wrap_geoms,
            tendons,
            muscles,
            couplings,
            inertia: vec![BodyInertia::zero(); nb],
            sole_offset_m: [0.0; 2],
            chain: Vec::new(),
            body_index: HashMap::new(),
            coord_index: HashMap::new(),
            site_index: HashMap::new(),
        };
        m.reindex();
        Ok(m)
    }

    /// Rebuild name indices and joint chains (after structural edits).
    pub(crate) fn reindex(&mut self) {
        self.body_index = self
            .bodies
            .iter()
            .enumerate()
            .map(|(i, b)| (b.name.clone(), i))
            .collect();
        self.coord_index = self
            .coords
            .iter()
            .enumerate()
            .map(|(i, c)| (c.name.clone(), i))
            .collect();
        self.site_index = self
            .sites
            .iter()
            .enumerate()
            .map(|(i, s)| (s.name.clone(), i))
            .collect();
        let mut chain: Vec<Vec<usize>> = Vec::with_capacity(self.bodies.len());
        for b in &self.bodies {
            let mut c = match b.parent {
                Some(p) => chain[p].clone(),
                None => Vec::new(),
            };
            c.extend(b.joints.iter().copied());
            chain.push(c);
        }
        self.chain = chain;
    }

    /// Number of generalized coordinates.
    pub fn nq(&self) -> usize {
        self.coords.len()
    }

    /// Coordinate names in order.
    pub fn coord_names(&self) -> Vec<&str> {
        self.coords.iter().map(|c| c.name.as_str()).collect()
    }

    /// Index of a body by name.
    pub fn body_id(&self, name: &str) -> Result<usize> {
        let name = if name == "hat" { HAT } else { name };
        self.body_index
            .get(name)
            .copied()
            .ok_or_else(|| ModelError::Unknown {
                kind: "body",
                name: name.to_string(),
            })
    }

    /// Index of a coordinate by name.
    pub fn coord_id(&self, name: &str) -> Result<usize> {
        self.coord_index
            .get(name)
            .copied()
            .ok_or_else(|| ModelError::Unknown {
                kind: "coordinate",
                name: name.to_string(),
            })
    }

    /// A site by name.
    pub fn site(&self, name: &str) -> Result<&Site> {
        self.site_index
            .get(name)
            .map(|&i| &self.sites[i])
            .ok_or_else(|| ModelError::Unknown {
                kind: "site",
                name: name.to_string(),
            })
    }

    /// A wrap geom by name.
    pub fn wrap_geom(&self, name: &str) -> Result<&WrapGeom> {
        self.wrap_geoms
            .iter()
            .find(|g| g.name == name)
            .ok_or_else(|| ModelError::Unknown {
                kind: "wrap geom",
                name: name.to_string(),
            })
    }

    /// Joints (indices into `joints`) that move `body` relative to the world.
    pub fn chain_of(&self, body: usize) -> &[usize] {
        &self.chain[body]
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.inertia.iter().map(|i| i.mass).sum()
    }

    /// Box constraints of all coordinates.
    pub fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (
            self.coords.iter().map(|c| c.range.0).collect(),
            self.coords.iter().map(|c| c.range.1).collect(),
        )
    }

    /// Value and dθ/dq of joint `j` at `q`.
    pub fn joint_value(&self, j: usize, q: &[f64]) -> (f64, f64) {
        match &self.joints[j].drive {
            JointDrive::Coordinate(c) => (q[*c], 1.0),
            JointDrive::Coupled { coord, poly } => poly_eval(poly, q[*coord]),
            JointDrive::Fixed(v) => (*v, 0.0),
        }
    }

    /// Forward kinematics: world pose of every body at `q` (length `nq`).
    pub fn forward(&self, q: &[f64]) -> Poses {
        assert_eq!(q.len(), self.nq(), "q has wrong length");
        let nb = self.bodies.len();
        let nj = self.joints.len();
        let mut poses = Poses {
            body: Vec::with_capacity(nb),
            joint_axis: vec![Vector3::zeros(); nj],
            joint_anchor: vec![Vector3::zeros(); nj],
            joint_dq: vec![0.0; nj],
        };
        for b in &self.bodies {
            let (mut p, mut r) = match b.parent {
                Some(pi) => {
                    let par = &poses.body[pi];
                    (
                        par.translation.vector + par.rotation * b.pos,
                        par.rotation * b.quat,
                    )
                }
                None => (b.pos, b.quat),
            };
            for &j in &b.joints {
                let jt = &self.joints[j];
                let (v, d) = self.joint_value(j, q);
                let axis_w = r * jt.axis;
                let anchor_w = p + r * jt.pos;
                poses.joint_axis[j] = axis_w;
                poses.joint_anchor[j] = anchor_w;
                poses.joint_dq[j] = d;
                match jt.kind {
                    JointKind::Slide => p += axis_w * v,
                    JointKind::Hinge => {
                        r *= UnitQuaternion::from_axis_angle(
                            &nalgebra::Unit::new_unchecked(jt.axis),
                            v,
                        );
                        p = anchor_w - r * jt.pos;
                    }
                }
            }
            poses
                .body
                .push(Isometry3::from_parts(Translation3::from(p), r));
        }
        poses
    }

    /// World position of a body-local point.
    pub fn point_world(&self, poses: &Poses, body: usize, local: &Vector3<f64>) -> Vector3<f64> {
        let h = &poses.body[body];
        h.translation.vector + h.rotation * local
    }

    /// Analytic 3×nq Jacobian ∂p/∂q of a body-fixed point (`local` in the body frame):
    /// hinge columns `ω_j × (p − a_j) · dθ_j/dq`, slide columns `u_j · dθ_j/dq`, summed over
    /// the joints of the body and its ancestors (coupled joints add to their driver's column).
    pub fn point_jacobian(&self, poses: &Poses, body: usize, local: &Vector3<f64>) -> Jacobian {
        let mut jac = Jacobian::zeros(self.nq());
        self.add_point_jacobian(poses, body, local, 1.0, &mut jac, 0);
        jac
    }

    /// Add `scale · ∂p/∂q` into rows `row..row+3` of `out` (nrows ≥ row+3, ncols = nq).
    pub fn add_point_jacobian<R: nalgebra::Dim, S>(
        &self,
        poses: &Poses,
        body: usize,
        local: &Vector3<f64>,
        scale: f64,
        out: &mut nalgebra::Matrix<f64, R, Dyn, S>,
        row: usize,
    ) where
        S: nalgebra::StorageMut<f64, R, Dyn>,
    {
        let p = self.point_world(poses, body, local);
        for &j in &self.chain[body] {
            let d = poses.joint_dq[j];
            if d == 0.0 {
                continue;
            }
            let c = match &self.joints[j].drive {
                JointDrive::Coordinate(c) => *c,
                JointDrive::Coupled { coord, .. } => *coord,
                JointDrive::Fixed(_) => continue,
            };
            let a = poses.joint_axis[j];
            let col = match self.joints[j].kind {
                JointKind::Hinge => a.cross(&(p - poses.joint_anchor[j])),
                JointKind::Slide => a,
            } * (d * scale);
            for k in 0..3 {
                out[(row + k, c)] += col[k];
            }
        }
    }

    /// Whole-body centre of mass in the world frame: Σ m_i (R_i c_i + p_i) / Σ m_i.
    pub fn com(&self, poses: &Poses) -> Vector3<f64> {
        let mut s = Vector3::zeros();
        let mut m = 0.0;
        for (i, bi) in self.inertia.iter().enumerate() {
            if bi.mass > 0.0 {
                s += self.point_world(poses, i, &bi.com) * bi.mass;
                m += bi.mass;
            }
        }
        if m > 0.0 {
            s / m
        } else {
            Vector3::zeros()
        }
    }
}

/// Sole height in the calcn frame (m): the plane the contact grid lies in.
pub const SOLE_Y: f64 = -0.02;

/// `p` (calcn frame of foot `s`, 0 right, 1 left) projected onto the sole plane
/// `y = SOLE_Y − sole_offset_m[s]`.
pub fn sole_point(model: &Model, s: usize, p: Vector3<f64>) -> Result<Vector3<f64>> {
    let off = *model
        .sole_offset_m
        .get(s)
        .ok_or_else(|| ModelError::Input(format!("foot index {s}")))?;
    Ok(Vector3::new(p.x, SOLE_Y - off, p.z))
}

#[cfg(test)]
mod tests;
