//! MuJoCo MJCF parsing (the subset MyoLeg uses) with `roxmltree`.
//!
//! Reads, from the chain file: `<body name pos quat>` trees, `<joint>` (hinge/slide, axis,
//! pos, range, limited), `<site name pos>`, `<inertial pos quat mass diaginertia>` and the
//! wrapping geoms (`class="myoleg_wrap"`, default type cylinder, `size="radius half_length"`);
//! from the tendon file: `<spatial>` path elements (sites and wrap geoms with side sites);
//! from the muscle file: `<general name tendon gainprm>` actuators; and `<equality><joint
//! joint1 joint2 polycoef>` couplings from whichever file holds them.
//!
//! Conventions: `compiler angle="radian"` is required (MyoLeg declares it); quaternions
//! are MuJoCo order `w x y z`; joint axes are normalised as MuJoCo does.

use super::ModelError;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// A joint as written in the file (one degree of freedom).
#[derive(Debug, Clone)]
pub struct RawJoint {
    pub name: String,
    pub slide: bool,
    pub axis: Vector3<f64>,
    pub pos: Vector3<f64>,
    pub range: Option<(f64, f64)>,
}

/// A wrapping geom as written in the file.
#[derive(Debug, Clone)]
pub struct RawGeom {
    pub name: String,
    pub sphere: bool,
    pub pos: Vector3<f64>,
    pub quat: UnitQuaternion<f64>,
    pub size: Vec<f64>,
}

/// Mass properties as written in the file.
#[derive(Debug, Clone)]
pub struct RawInertial {
    pub pos: Vector3<f64>,
    pub quat: UnitQuaternion<f64>,
    pub mass: f64,
    pub diaginertia: Vector3<f64>,
}

/// A body as written in the file; `parent` indexes the same list (None = world).
#[derive(Debug, Clone)]
pub struct RawBody {
    pub name: String,
    pub parent: Option<usize>,
    pub pos: Vector3<f64>,
    pub quat: UnitQuaternion<f64>,
    pub joints: Vec<RawJoint>,
    pub sites: Vec<(String, Vector3<f64>)>,
    pub geoms: Vec<RawGeom>,
    pub inertial: Option<RawInertial>,
}

/// One element of a spatial tendon path.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub enum PathElement {
    /// A via/attachment site.
    Site(String),
    /// A wrapping geom, with its optional side site.
    Geom {
        geom: String,
        sidesite: Option<String>,
    },
}

/// A spatial tendon (muscle path).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Tendon {
    pub name: String,
    pub path: Vec<PathElement>,
}

/// A muscle actuator: `gainprm[2]` is the maximum isometric force F0 (N).
#[derive(Debug, Clone, serde::Serialize)]
pub struct MuscleDef {
    pub name: String,
    pub tendon: String,
    pub f_max: f64,
    pub gainprm: Vec<f64>,
}

/// `joint1 = Σ_k polycoef[k] · joint2^k` (MuJoCo joint equality; qpos0 = 0 in MyoLeg).
#[derive(Debug, Clone, serde::Serialize)]
pub struct RawCoupling {
    pub name: String,
    pub dependent: String,
    pub independent: String,
    pub polycoef: [f64; 5],
}

fn nums(s: &str, what: &str) -> Result<Vec<f64>, ModelError> {
    s.split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| ModelError::Parse(format!("bad number {t:?} in {what}")))
        })
        .collect()
}

fn vec3(
    node: roxmltree::Node,
    attr: &str,
    default: Vector3<f64>,
) -> Result<Vector3<f64>, ModelError> {
    match node.attribute(attr) {
        None => Ok(default),
        Some(s) => {
            let v = nums(s, attr)?;
            if v.len() != 3 {
                return Err(ModelError::Parse(format!("{attr}={s:?} needs 3 numbers")));
            }
            Ok(Vector3::new(v[0], v[1], v[2]))
        }
    }
}

fn quat(node: roxmltree::Node) -> Result<UnitQuaternion<f64>, ModelError> {
    if node.attribute("euler").is_some() || node.attribute("axisangle").is_some() {
        // Only sites of no interest (touch boxes) use these in MyoLeg; bodies and wrap geoms
        // must use quat, so refuse rather than guess an euler sequence.
        if node.tag_name().name() == "body" || node.attribute("class") == Some("myoleg_wrap") {
            return Err(ModelError::Parse(format!(
                "{}: only quat orientations are supported",
                node.attribute("name").unwrap_or("?")
            )));
        }
    }
    match node.attribute("quat") {
        None => Ok(UnitQuaternion::identity()),
        Some(s) => {
            let v = nums(s, "quat")?;
            if v.len() != 4 {
                return Err(ModelError::Parse(format!("quat={s:?} needs 4 numbers")));
            }
            // MuJoCo order w x y z.
            Ok(UnitQuaternion::from_quaternion(Quaternion::new(
                v[0], v[1], v[2], v[3],
            )))
        }
    }
}

fn check_radian(doc: &roxmltree::Document) -> Result<(), ModelError> {
    for c in doc.descendants().filter(|n| n.has_tag_name("compiler")) {
        if let Some(a) = c.attribute("angle") {
            if a != "radian" {
                return Err(ModelError::Parse(format!(
                    "compiler angle={a:?}; only radian is supported"
                )));
            }
        }
    }
    Ok(())
}

fn parse_doc(text: &str) -> Result<roxmltree::Document<'_>, ModelError> {
    let doc = roxmltree::Document::parse(text).map_err(|e| ModelError::Parse(e.to_string()))?;
    check_radian(&doc)?;
    Ok(doc)
}

/// Parse the body tree of a chain file (all top-level `<body>` elements and descendants).
pub fn parse_bodies(text: &str) -> Result<Vec<RawBody>, ModelError> {
    let doc = parse_doc(text)?;
    let mut out = Vec::new();
    let root = doc.root_element();
    for b in root.children().filter(|n| n.has_tag_name("body")) {
        walk(b, None, &mut out)?;
    }
    if out.is_empty() {
        return Err(ModelError::Parse("no <body> in chain file".into()));
    }
    Ok(out)
}

fn walk(
    node: roxmltree::Node,
    parent: Option<usize>,
    out: &mut Vec<RawBody>,
) -> Result<(), ModelError> {
    let name = node
        .attribute("name")
        .ok_or_else(|| ModelError::Parse("body without name".into()))?
        .to_string();
    let mut body = RawBody {
        name,
        parent,
        pos: vec3(node, "pos", Vector3::zeros())?,
        quat: quat(node)?,
        joints: Vec::new(),
        sites: Vec::new(),
        geoms: Vec::new(),
        inertial: None,
    };
    for c in node.children().filter(|n| n.is_element()) {
        match c.tag_name().name() {
            "joint" => {
                let jname = c.attribute("name").ok_or_else(|| {
                    ModelError::Parse(format!("joint without name in {}", body.name))
                })?;
                let ty = c.attribute("type").unwrap_or("hinge");
                let slide = match ty {
                    "hinge" => false,
                    "slide" => true,
                    other => {
                        return Err(ModelError::Parse(format!(
                            "joint {jname}: type {other} not supported"
                        )))
                    }
                };
                let axis = vec3(c, "axis", Vector3::z())?;
                let n = axis.norm();
                if n < 1e-12 {
                    return Err(ModelError::Parse(format!("joint {jname}: zero axis")));
                }
                let range = match c.attribute("range") {
                    None => None,
                    Some(s) => {
                        let v = nums(s, "range")?;
                        if v.len() != 2 || v[0] > v[1] {
                            return Err(ModelError::Parse(format!(
                                "joint {jname}: bad range {s:?}"
                            )));
                        }
                        Some((v[0], v[1]))
                    }
                };
                // MyoLeg's default class sets limited="true"; an explicit "false" drops the range.
                let range = if c.attribute("limited") == Some("false") {
                    None
                } else {
                    range
                };
                body.joints.push(RawJoint {
                    name: jname.to_string(),
                    slide,
                    axis: axis / n,
                    pos: vec3(c, "pos", Vector3::zeros())?,
                    range,
                });
            }
            "freejoint" => {
                return Err(ModelError::Parse(format!(
                    "body {}: freejoint inside the chain is not supported",
                    body.name
                )))
            }
            "site" => {
                if let Some(sn) = c.attribute("name") {
                    body.sites
                        .push((sn.to_string(), vec3(c, "pos", Vector3::zeros())?));
                }
            }
            "geom" if c.attribute("class") == Some("myoleg_wrap") => {
                let gname = c.attribute("name").unwrap_or("").to_string();
                let sphere = match c.attribute("type").unwrap_or("cylinder") {
                    "sphere" => true,
                    "cylinder" => false,
                    other => {
                        return Err(ModelError::Parse(format!(
                            "wrap geom {gname}: type {other} not supported"
                        )))
                    }
                };
                let size = nums(c.attribute("size").unwrap_or(""), "size")?;
                if size.is_empty() || (!sphere && size.len() < 2) {
                    return Err(ModelError::Parse(format!("wrap geom {gname}: bad size")));
                }
                body.geoms.push(RawGeom {
                    name: gname,
                    sphere,
                    pos: vec3(c, "pos", Vector3::zeros())?,
                    quat: quat(c)?,
                    size,
                });
            }
            "inertial" => {
                let mass: f64 = c
                    .attribute("mass")
                    .ok_or_else(|| {
                        ModelError::Parse(format!("inertial of {} without mass", body.name))
                    })?
                    .parse()
                    .map_err(|_| ModelError::Parse(format!("inertial mass of {}", body.name)))?;
                body.inertial = Some(RawInertial {
                    pos: vec3(c, "pos", Vector3::zeros())?,
                    quat: quat(c)?,
                    mass,
                    diaginertia: vec3(c, "diaginertia", Vector3::zeros())?,
                });
            }
            _ => {}
        }
    }
    let me = out.len();
    out.push(body);
    for c in node.children().filter(|n| n.has_tag_name("body")) {
        walk(c, Some(me), out)?;
    }
    Ok(())
}

/// Parse `<equality><joint>` couplings from any file (empty if none).
pub fn parse_couplings(text: &str) -> Result<Vec<RawCoupling>, ModelError> {
    let doc = parse_doc(text)?;
    let mut out = Vec::new();
    for eq in doc.descendants().filter(|n| n.has_tag_name("equality")) {
        for j in eq.children().filter(|n| n.has_tag_name("joint")) {
            let name = j.attribute("name").unwrap_or("").to_string();
            let dep = j
                .attribute("joint1")
                .ok_or_else(|| ModelError::Parse(format!("equality {name}: no joint1")))?;
            let Some(ind) = j.attribute("joint2") else {
                // joint1 alone fixes it at polycoef[0]; MyoLeg has none active.
                return Err(ModelError::Parse(format!(
                    "equality {name}: single-joint equalities not supported"
                )));
            };
            let pc = nums(j.attribute("polycoef").unwrap_or("0 1 0 0 0"), "polycoef")?;
            let mut polycoef = [0.0; 5];
            for (k, v) in pc.iter().take(5).enumerate() {
                polycoef[k] = *v;
            }
            out.push(RawCoupling {
                name,
                dependent: dep.to_string(),
                independent: ind.to_string(),
                polycoef,
            });
        }
    }
    Ok(out)
}

/// Parse `<spatial>` tendons.
pub fn parse_tendons(text: &str) -> Result<Vec<Tendon>, ModelError> {
    let doc = parse_doc(text)?;
    let mut out = Vec::new();
    for sp in doc.descendants().filter(|n| n.has_tag_name("spatial")) {
        let name = sp.attribute("name").unwrap_or("").to_string();
        let mut path = Vec::new();
        for e in sp.children().filter(|n| n.is_element()) {
            match e.tag_name().name() {
                "site" => path.push(PathElement::Site(
                    e.attribute("site")
                        .ok_or_else(|| {
                            ModelError::Parse(format!("tendon {name}: site without site="))
                        })?
                        .to_string(),
                )),
                "geom" => path.push(PathElement::Geom {
                    geom: e
                        .attribute("geom")
                        .ok_or_else(|| {
                            ModelError::Parse(format!("tendon {name}: geom without geom="))
                        })?
                        .to_string(),
                    sidesite: e.attribute("sidesite").map(str::to_string),
                }),
                _ => {}
            }
        }
        out.push(Tendon { name, path });
    }
    Ok(out)
}

/// Parse muscle actuators (`<general tendon=... gainprm=...>`).
pub fn parse_muscles(text: &str) -> Result<Vec<MuscleDef>, ModelError> {
    let doc = parse_doc(text)?;
    let mut out = Vec::new();
    for g in doc.descendants().filter(|n| n.has_tag_name("general")) {
        let (Some(name), Some(tendon)) = (g.attribute("name"), g.attribute("tendon")) else {
            continue;
        };
        let gainprm = nums(g.attribute("gainprm").unwrap_or(""), "gainprm")?;
        if gainprm.len() < 3 {
            return Err(ModelError::Parse(format!(
                "muscle {name}: gainprm needs ≥3 values"
            )));
        }
        out.push(MuscleDef {
            name: name.to_string(),
            tendon: tendon.to_string(),
            f_max: gainprm[2],
            gainprm,
        });
    }
    Ok(out)
}
