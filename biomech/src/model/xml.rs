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

/// Deepest element nesting an MJCF file may have (MyoLeg nests about a dozen levels).
pub const MAX_NESTING: usize = 256;

/// Refuses a document whose elements nest deeper than [`MAX_NESTING`], before it reaches
/// `roxmltree`, whose tokenizer recurses once per level: a file of a few hundred KiB
/// nesting 20,000 elements overflows the stack and aborts the process. The scan
/// overestimates at worst (an unclosed element counts as open), skips comments, CDATA,
/// processing instructions and declarations, and honours quoted attribute values; what
/// it cannot make sense of is left to the parser's error.
pub fn check_nesting(text: &str) -> Result<(), String> {
    let b = text.as_bytes();
    let find = |from: usize, pat: &[u8]| -> Option<usize> {
        b.get(from..)?
            .windows(pat.len())
            .position(|w| w == pat)
            .map(|k| from + k + pat.len())
    };
    let mut depth = 0usize;
    let mut i = 0;
    while let Some(k) = b.get(i..).and_then(|r| r.iter().position(|&c| c == b'<')) {
        let at = i + k;
        let rest = &b[at..];
        let skip_to = |pat: &[u8]| find(at, pat).unwrap_or(b.len());
        i = if rest.starts_with(b"<!--") {
            skip_to(b"-->")
        } else if rest.starts_with(b"<![CDATA[") {
            skip_to(b"]]>")
        } else if rest.starts_with(b"<?") {
            skip_to(b"?>")
        } else if rest.starts_with(b"<!") {
            skip_to(b">")
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            skip_to(b">")
        } else {
            // a start tag: to its `>` outside quotes; `/>` closes it
            let mut j = at + 1;
            let mut quote = None;
            while j < b.len() {
                match (quote, b[j]) {
                    (None, q @ (b'"' | b'\'')) => quote = Some(q),
                    (Some(q), c) if c == q => quote = None,
                    (None, b'>') => break,
                    _ => {}
                }
                j += 1;
            }
            if j >= b.len() {
                return Ok(()); // unterminated tag: the parser says where
            }
            if b[j - 1] != b'/' {
                depth += 1;
                if depth > MAX_NESTING {
                    let name: String = text[at + 1..]
                        .chars()
                        .take_while(|c| !c.is_whitespace() && *c != '>' && *c != '/')
                        .take(40)
                        .collect();
                    return Err(format!(
                        "elements nest deeper than {MAX_NESTING} levels (<{name}> at byte {at}); \
                         not an MJCF model this reader accepts"
                    ));
                }
            }
            j + 1
        };
    }
    Ok(())
}

fn parse_doc(text: &str) -> Result<roxmltree::Document<'_>, ModelError> {
    check_nesting(text).map_err(ModelError::Parse)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Found by the fuzzer (`study/examples/fuzz.rs`, target mjcf): 20,000 nested
    /// elements overflowed the stack inside roxmltree (an abort, not a panic). Now an error naming the depth, the element and where it is.
    #[test]
    fn deep_nesting_is_an_error_not_a_stack_overflow() {
        let deep = format!(
            "<mujoco>{}{}</mujoco>",
            "<spatial>".repeat(20_000),
            "</spatial>".repeat(20_000)
        );
        type Parse = fn(&str) -> Result<(), ModelError>;
        let parsers: [Parse; 4] = [
            |t: &str| parse_bodies(t).map(|_| ()),
            |t: &str| parse_tendons(t).map(|_| ()),
            |t: &str| parse_muscles(t).map(|_| ()),
            |t: &str| parse_couplings(t).map(|_| ()),
        ];
        for parse in parsers {
            let e = parse(&deep).unwrap_err().to_string();
            assert!(
                e.contains("nest deeper than 256") && e.contains("<spatial>"),
                "{e}"
            );
        }
        // run on a thread with the 2 MiB stack of a worker's blocking pool
        let e = std::thread::Builder::new()
            .stack_size(2 << 20)
            .spawn(move || parse_couplings(&deep).unwrap_err().to_string())
            .unwrap()
            .join()
            .unwrap();
        assert!(e.contains("byte "), "{e}");
    }

    #[test]
    fn nesting_check_counts_elements_only() {
        let ok = format!(
            "<?xml version=\"1.0\"?><!-- {} --><m a=\"<x>\" b='>'>{}<![CDATA[{}]]><e/></m>",
            "<a>".repeat(1000),
            "<b/>".repeat(1000),
            "<c>".repeat(1000)
        );
        assert_eq!(check_nesting(&ok), Ok(()));
        let at_limit = format!(
            "{}{}",
            "<a>".repeat(MAX_NESTING),
            "</a>".repeat(MAX_NESTING)
        );
        assert_eq!(check_nesting(&at_limit), Ok(()));
        let over = format!("<a>{at_limit}</a>");
        assert!(check_nesting(&over).is_err());
        // the bundled model passes
        assert!(check_nesting(super::super::CHAIN_XML).is_ok());
    }
}
