//! Muscle paths, lengths and moment arms of the MyoLeg muscles (MuJoCo spatial
//! tendons with sphere/cylinder wrapping), for the recruitment problem of thesis §2.4.
//!
//! # Data
//! [`MuscleSet::myoleg`] reads `myolegs_tendon.xml` (the `<spatial>` tendons: a
//! sequence of `<site>`, `<geom geom=… sidesite=…>` and `<pulley divisor=…>`) and
//! `myolegs_muscle.xml` (the `<general>`/`<muscle>` actuators, one per tendon) and
//! resolves the names against a [`Model`]'s sites and wrap geoms (which the model reads
//! from `myolegs_chain.xml`). Positions are read from the model at every evaluation,
//! so a scaled copy of the model with the same site and geom lists works unchanged.
//! The maximum isometric force is `F0 = gainprm[2]` for `<general>` and `force` for
//! `<muscle>`; MuJoCo's automatic force (`F0 < 0`, scaled by `acc0`) is refused.
//!
//! # Path (MuJoCo `mj_tendon`)
//! Between consecutive path sites `s_k`, `s_{k+1}` (world positions `x`) the path is the
//! straight segment, unless a wrap geom sits between them; a pulley ends a branch and
//! divides the following branches' lengths by its divisor `D`:
//!
//! `l = Σ_branches (1/D_b) Σ_segments ℓ_seg`.
//!
//! A wrap geom between `x0` and `x1` is handled in its own frame (`p_i = R_gᵀ(x_i − o_g)`):
//! - **sphere** (radius `r`): the plane through the centre and both points; the path is
//!   the great-circle geodesic `|p0 t0| + r·φ + |t1 p1|` with tangent points `t0`, `t1`
//!   and arc angle `φ`;
//! - **cylinder** (radius `r`, axis local z, infinite): the same 2-D wrap in the cross
//!   section gives in-plane lengths `L0`, `A = r·φ`, `L1`; heights are interpolated in
//!   proportion to in-plane length (`z(t0) = z0 + Δz·L0/S`, `z(t1) = z0 + Δz·(L0+A)/S`,
//!   `S = L0 + A + L1`), i.e. the path is straight on the developed cylinder and its
//!   length is `√(S² + Δz²)` — a helical geodesic.
//!
//! Wrapping is active under MuJoCo's rules (`mju_wrap`, `wrap_circle`): no wrap if either
//! end point is inside the (projected) circle; no wrap if the segment `p0 p1` stays
//! outside the circle *and* there is no side site or the side site is on the same side
//! as the segment's closest point to the centre (so a side site on the far side forces
//! the wrap round its side); of the two tangent-point pairs (clockwise, anticlockwise),
//! the one whose mid-direction is closer to the side site (without a side site: whose
//! tangent points are closer together) is taken, and none if its two tangent segments
//! cross. If the side site is *inside* the geom, the path instead touches the circle at
//! the single point where the angles with the radius are equal (`wrap_inside`). See
//! [`wrap`].
//!
//! # Moment arms
//! `r_ik = −∂l_i/∂q_k` (m per rad for hinges; the knee couplings are already folded into
//! the knee-angle column by the model's Jacobian), so that a tension `F_i ≥ 0` gives the
//! generalized force `τ = Rᵀ F` of the generalized-coordinate equations of motion
//! (DESIGN §6, inverse dynamics). With `u` the unit vector of a straight
//! segment from `a` to `b`,
//!
//! `∂l/∂q = Σ_branches (1/D_b) Σ_straight segments uᵀ (J(b) − J(a))`,
//!
//! where `J(·)` is the model's 3×nq point Jacobian of the material point of the body the
//! point is attached to: for a site, its body; for a tangent point, the **wrap geom's
//! body**, taken at the tangent point's current position. Surface arcs contribute
//! nothing. Why this is exact (not an approximation): in the geom frame the wrapped
//! length `W(p0, p1)` is the length of a geodesic — stationary with respect to where the
//! tangent points sit on the surface (sphere, 2-D circle), or a straight line on the
//! developed surface (cylinder) — so by the envelope theorem the tangent points' own
//! motion along the surface does not change `W` to first order and `∂W/∂p0 = −u0`,
//! `∂W/∂p1 = u1` (`u0` the unit vector from `p0` to `t0`, `u1` from `t1` to `p1`; for the
//! cylinder `(S·e_xy, Δz)/√(S²+Δz²)` is exactly the 3-D direction of the tangent segment).
//! Moving to the world frame, `δp_i = R_gᵀ(δx_i − v_g(x_i))` with `v_g(x)` the velocity of
//! the geom body's material point at `x`; and `u_iᵀ v_g(x_i) = u_iᵀ v_g(t_i)` because
//! `x_i − t_i ∥ u_i` and `v_g(x_i) − v_g(t_i) = ω × (x_i − t_i)`. So
//! `δW = u1ᵀ(δx1 − v_g(t1)) − u0ᵀ(δx0 − v_g(t0))`, which is the sum above. The same holds
//! for the inside wrap (a stationary point on the circle). Segments whose two points are
//! on the same body have constant length and are skipped. The side site only selects
//! the branch (activation and direction), so it adds no derivative term; where that
//! selection switches (e.g. a side site forcing a wrap as the segment crosses the
//! centre's perpendicular) `l(q)` is not differentiable, as in MuJoCo.
//!
//! # Validation (tests)
//! - `moment_arms_match_finite_differences`: analytic `R` = central differences of `l`
//!   (step 1e-6 rad) to 1e-6 m/rad for all 80 muscles × all coordinates over 40 random
//!   poses within the joint ranges (observed worst error ≈ 1e-9; ≈ 7e-10 over 2000 poses);
//! - `matches_mujoco_reference`: lengths and moment arms equal MuJoCo 4.0.1's
//!   `ten_length`/`ten_J` to 1e-12 at three poses (fixture `mujoco_reference.rs`);
//! - pure geometry in [`wrap`]: analytic sphere geodesic, helical cylinder path, no-wrap
//!   and side-site cases; published signs and sizes of the main moment arms.
//!
//! # Conventions
//! MyoLeg (see [`crate::model`]): hip flexion +, knee flexion + (range 0…120°, so
//! extensors have `r < 0` at the knee), ankle dorsiflexion + (plantarflexors `r < 0`).
//! Lengths in metres, forces in newtons.

pub mod wrap;

pub use wrap::{Wrap, WrapShape};

use crate::model::{Model, Poses, WrapKind};
use crate::{Error, Result};
use nalgebra::{DMatrix, Point3, RowDVector};

const TENDON_FILE: &str = "myolegs_tendon.xml";
const MUSCLE_FILE: &str = "myolegs_muscle.xml";
const TENDON_XML: &str = include_str!("../../../data/models/myoleg/myolegs_tendon.xml");
const MUSCLE_XML: &str = include_str!("../../../data/models/myoleg/myolegs_muscle.xml");

/// XML text with the name to use in error messages.
#[derive(Debug, Clone, Copy)]
pub struct XmlSource<'a> {
    /// File name (or any label) for error messages.
    pub name: &'a str,
    /// The XML text.
    pub text: &'a str,
}

/// One resolved element of a spatial tendon path.
#[derive(Debug, Clone, PartialEq)]
pub enum PathElement {
    /// A site, as an index into [`Model::sites`].
    Site(usize),
    /// A wrap geom (index into [`Model::wrap_geoms`]) with an optional side site.
    Geom { geom: usize, side: Option<usize> },
    /// A pulley: ends the current branch; later branches' lengths are divided by `divisor`.
    Pulley { divisor: f64 },
}

/// A spatial tendon: a validated path (starts and ends with a site, every geom between
/// two sites, every pulley followed by a site).
#[derive(Debug, Clone, PartialEq)]
pub struct TendonPath {
    /// Tendon name from the file.
    pub name: String,
    /// Path elements in file order.
    pub elements: Vec<PathElement>,
}

/// MuJoCo muscle parameters (`gainprm` of `<general>`, or the attributes of `<muscle>`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MuscleParams {
    /// Operating range of the normalised fibre length (`range`, in units of L0).
    pub range: [f64; 2],
    /// Maximum isometric force F0 (N).
    pub force: f64,
    /// MuJoCo's `scale` (only used by MuJoCo when `force < 0`).
    pub scale: f64,
    /// Lower/upper normalised length at which active force vanishes.
    pub lmin: f64,
    pub lmax: f64,
    /// Maximum shortening velocity (L0/s).
    pub vmax: f64,
    /// Passive force at `lmax`, relative to F0.
    pub fpmax: f64,
    /// Eccentric force plateau, relative to F0.
    pub fvmax: f64,
}

impl MuscleParams {
    /// MuJoCo's `<muscle>` defaults.
    const MUJOCO_DEFAULT: MuscleParams = MuscleParams {
        range: [0.75, 1.05],
        force: -1.0,
        scale: 200.0,
        lmin: 0.5,
        lmax: 1.6,
        vmax: 1.5,
        fpmax: 1.3,
        fvmax: 1.2,
    };
}

/// A muscle actuator on one tendon.
#[derive(Debug, Clone, PartialEq)]
pub struct Muscle {
    /// Actuator name (e.g. `vasmed_r`).
    pub name: String,
    /// Index into [`MuscleSet::tendons`].
    pub tendon: usize,
    /// Maximum isometric force F0 (N).
    pub f0: f64,
    /// All muscle parameters.
    pub params: MuscleParams,
    /// Actuator length range `lengthrange` (m), if given.
    pub lengthrange: Option<[f64; 2]>,
}

impl Muscle {
    /// MuJoCo's optimal fibre length `L0 = (lr₁ − lr₀)/(range₁ − range₀)` (m).
    pub fn optimal_length(&self) -> Option<f64> {
        let lr = self.lengthrange?;
        let dr = self.params.range[1] - self.params.range[0];
        (dr > 0.0).then(|| (lr[1] - lr[0]) / dr)
    }

    /// MuJoCo's normalised fibre length `range₀ + (l − lr₀)/L0` at tendon length `l`.
    pub fn normalized_length(&self, length: f64) -> Option<f64> {
        let l0 = self.optimal_length()?;
        Some(self.params.range[0] + (length - self.lengthrange?[0]) / l0)
    }
}

/// What a path point is attached to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PointKind {
    /// A site (index into [`Model::sites`]).
    Site(usize),
    /// The tangent point where the path reaches wrap geom `geom`; the next point is
    /// the matching [`PointKind::WrapEnd`] and the two are joined along the surface.
    WrapStart { geom: usize },
    /// The tangent point where the path leaves wrap geom `geom`.
    WrapEnd { geom: usize },
}

/// A point of a muscle path in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    /// World position (m).
    pub world: Point3<f64>,
    /// Body the point moves with (the geom's body for tangent points).
    pub body: usize,
    pub kind: PointKind,
}

/// One branch of a path (between pulleys): consecutive points are joined by straight
/// segments, except `WrapStart → WrapEnd`, which runs on the geom surface.
#[derive(Debug, Clone, PartialEq)]
pub struct Branch {
    /// Length divisor of this branch (1 unless after a pulley).
    pub divisor: f64,
    pub points: Vec<PathPoint>,
    /// Length of this branch before division (m).
    pub length: f64,
}

/// A tendon path at one configuration. For force directions: a tension `F` pulls the
/// two ends of every straight segment towards each other with `F / divisor`; the
/// surface arcs only load the wrap body through their tangent segments.
#[derive(Debug, Clone, PartialEq)]
pub struct MusclePath {
    /// Total length `Σ length_b / divisor_b` (m).
    pub length: f64,
    pub branches: Vec<Branch>,
}

impl MusclePath {
    /// Straight segments `(a, b, divisor)`, skipping surface arcs.
    pub fn straight_segments(&self) -> impl Iterator<Item = (&PathPoint, &PathPoint, f64)> + '_ {
        self.branches.iter().flat_map(|b| {
            b.points
                .windows(2)
                .filter(|w| !matches!(w[0].kind, PointKind::WrapStart { .. }))
                .map(move |w| (&w[0], &w[1], b.divisor))
        })
    }
}

/// The muscles of a model and their tendon paths (immutable).
#[derive(Debug, Clone, PartialEq)]
pub struct MuscleSet {
    tendons: Vec<TendonPath>,
    muscles: Vec<Muscle>,
    /// Number of sites and wrap geoms of the model the names were resolved against.
    resolved_against: (usize, usize),
}

fn input(file: &str, element: &str, msg: impl std::fmt::Display) -> Error {
    Error::Input(format!("{file}: {element}: {msg}"))
}

fn nums(file: &str, element: &str, attr: &str, s: &str) -> Result<Vec<f64>> {
    s.split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| input(file, element, format!("{attr}: bad number {t:?}")))
        })
        .collect()
}

fn num_attr(file: &str, element: &str, node: roxmltree::Node, attr: &str) -> Result<Option<f64>> {
    match node.attribute(attr) {
        None => Ok(None),
        Some(s) => {
            let v = nums(file, element, attr, s)?;
            if v.len() != 1 {
                return Err(input(
                    file,
                    element,
                    format!("{attr}={s:?} needs one number"),
                ));
            }
            Ok(Some(v[0]))
        }
    }
}

fn describe(node: roxmltree::Node) -> String {
    match node.attribute("name") {
        Some(n) => format!("<{} name=\"{n}\">", node.tag_name().name()),
        None => format!(
            "<{}> at byte {}",
            node.tag_name().name(),
            node.range().start
        ),
    }
}

impl MuscleSet {
    /// The bundled MyoLeg tendons and muscles, resolved against `model`.
    pub fn myoleg(model: &Model) -> Result<Self> {
        Self::from_xml(
            model,
            XmlSource {
                name: TENDON_FILE,
                text: TENDON_XML,
            },
            XmlSource {
                name: MUSCLE_FILE,
                text: MUSCLE_XML,
            },
        )
    }

    /// Parse tendon and muscle XML text and resolve names against `model`.
    pub fn from_xml(model: &Model, tendon: XmlSource, muscle: XmlSource) -> Result<Self> {
        let tendons = parse_tendons(model, tendon)?;
        let muscles = parse_muscles(&tendons, muscle)?;
        Ok(MuscleSet {
            tendons,
            muscles,
            resolved_against: (model.sites.len(), model.wrap_geoms.len()),
        })
    }

    /// The tendon paths, in file order ([`Muscle::tendon`] indexes this).
    pub fn tendons(&self) -> &[TendonPath] {
        &self.tendons
    }

    /// The muscles, in file order (the row order of every result).
    pub fn muscles(&self) -> &[Muscle] {
        &self.muscles
    }

    /// Number of muscles.
    pub fn len(&self) -> usize {
        self.muscles.len()
    }

    /// Whether there are no muscles.
    pub fn is_empty(&self) -> bool {
        self.muscles.is_empty()
    }

    /// Index of a muscle by name.
    pub fn muscle_id(&self, name: &str) -> Option<usize> {
        self.muscles.iter().position(|m| m.name == name)
    }

    /// Maximum isometric forces F0 (N), in muscle order.
    pub fn f0(&self) -> Vec<f64> {
        self.muscles.iter().map(|m| m.f0).collect()
    }

    fn check_model(&self, model: &Model) {
        assert_eq!(
            self.resolved_against,
            (model.sites.len(), model.wrap_geoms.len()),
            "MuscleSet used with a model whose sites/geoms differ from the one it was resolved against"
        );
    }

    /// World path of every muscle at `poses` (muscle order).
    pub fn paths(&self, model: &Model, poses: &Poses) -> Vec<MusclePath> {
        self.check_model(model);
        let tendon_paths: Vec<MusclePath> = self
            .tendons
            .iter()
            .map(|t| tendon_path(model, poses, t))
            .collect();
        self.muscles
            .iter()
            .map(|m| tendon_paths[m.tendon].clone())
            .collect()
    }

    /// Lengths (m) of all muscle paths at `poses`.
    pub fn lengths(&self, model: &Model, poses: &Poses) -> Vec<f64> {
        self.check_model(model);
        let tl: Vec<f64> = self
            .tendons
            .iter()
            .map(|t| tendon_path(model, poses, t).length)
            .collect();
        self.muscles.iter().map(|m| tl[m.tendon]).collect()
    }

    /// Lengths (m) and the moment-arm matrix `R` (nmuscle × nq, `R_ik = −∂l_i/∂q_k`) at
    /// the configuration `q` from which `poses = model.forward(q)` was computed (`q` is
    /// only checked for its length; everything is evaluated from `poses`).
    pub fn lengths_and_moment_arms(
        &self,
        model: &Model,
        poses: &Poses,
        q: &[f64],
    ) -> (Vec<f64>, DMatrix<f64>) {
        assert_eq!(q.len(), model.nq(), "q has wrong length");
        let (lengths, r, _) = self.evaluate(model, poses);
        (lengths, r)
    }

    /// Lengths, moment arms (as [`Self::lengths_and_moment_arms`]) and world paths.
    pub fn evaluate(
        &self,
        model: &Model,
        poses: &Poses,
    ) -> (Vec<f64>, DMatrix<f64>, Vec<MusclePath>) {
        self.check_model(model);
        let nq = model.nq();
        let mut jac = crate::model::Jacobian::zeros(nq);
        let per_tendon: Vec<(MusclePath, RowDVector<f64>)> = self
            .tendons
            .iter()
            .map(|t| {
                let path = tendon_path(model, poses, t);
                let dl = length_gradient(model, poses, &path, &mut jac);
                (path, dl)
            })
            .collect();
        let mut r = DMatrix::zeros(self.muscles.len(), nq);
        let mut lengths = Vec::with_capacity(self.muscles.len());
        let mut paths = Vec::with_capacity(self.muscles.len());
        for (i, m) in self.muscles.iter().enumerate() {
            let (path, dl) = &per_tendon[m.tendon];
            r.row_mut(i).copy_from(&(-dl));
            lengths.push(path.length);
            paths.push(path.clone());
        }
        (lengths, r, paths)
    }
}

/// `∂l/∂q` as a row: Σ over straight segments between different bodies of
/// `uᵀ (J(b) − J(a)) / divisor` (module docs).
fn length_gradient(
    model: &Model,
    poses: &Poses,
    path: &MusclePath,
    jac: &mut crate::model::Jacobian,
) -> RowDVector<f64> {
    let mut dl = RowDVector::zeros(model.nq());
    for (a, b, divisor) in path.straight_segments() {
        if a.body == b.body {
            continue;
        }
        let d = b.world - a.world;
        let n = d.norm();
        if n < 1e-15 {
            continue;
        }
        let u = d / n;
        jac.fill(0.0);
        for (p, scale) in [(b, 1.0), (a, -1.0)] {
            let local = poses.body[p.body].inverse_transform_point(&p.world).coords;
            model.add_point_jacobian(poses, p.body, &local, scale, jac, 0);
        }
        dl += (u.transpose() * &*jac) / divisor;
    }
    dl
}

fn site_point(model: &Model, poses: &Poses, site: usize) -> PathPoint {
    let s = &model.sites[site];
    PathPoint {
        world: poses.body[s.body] * Point3::from(s.pos),
        body: s.body,
        kind: PointKind::Site(site),
    }
}

/// Evaluate one tendon's path (MuJoCo `mj_tendon` walk).
fn tendon_path(model: &Model, poses: &Poses, tendon: &TendonPath) -> MusclePath {
    let el = &tendon.elements;
    let mut branches = Vec::new();
    let mut current = Branch {
        divisor: 1.0,
        points: Vec::new(),
        length: 0.0,
    };
    let mut j = 0;
    while j < el.len() {
        match &el[j] {
            PathElement::Pulley { divisor } => {
                if !current.points.is_empty() {
                    branches.push(std::mem::replace(
                        &mut current,
                        Branch {
                            divisor: *divisor,
                            points: Vec::new(),
                            length: 0.0,
                        },
                    ));
                } else {
                    current.divisor = *divisor;
                }
                j += 1;
            }
            PathElement::Site(s) => {
                let p = site_point(model, poses, *s);
                if let Some(prev) = current.points.last() {
                    current.length += (p.world - prev.world).norm();
                }
                current.points.push(p);
                j += 1;
            }
            PathElement::Geom { geom, side } => {
                // Validated: preceded and followed by a site.
                let x0 = current
                    .points
                    .last()
                    .expect("geom preceded by a site")
                    .world;
                let PathElement::Site(s1) = el[j + 1] else {
                    unreachable!("validated: geom followed by a site")
                };
                let p1 = site_point(model, poses, s1);
                let g = &model.wrap_geoms[*geom];
                let pose = poses.body[g.body] * g.pose;
                let shape = match g.kind {
                    WrapKind::Sphere => WrapShape::Sphere { radius: g.radius },
                    WrapKind::Cylinder => WrapShape::Cylinder { radius: g.radius },
                };
                let side_world = side.map(|s| site_point(model, poses, s).world);
                match wrap::wrap(&x0, &p1.world, &pose, shape, side_world.as_ref()) {
                    Some(w) => {
                        current.length += w.total_length(&x0, &p1.world);
                        current.points.push(PathPoint {
                            world: w.t0,
                            body: g.body,
                            kind: PointKind::WrapStart { geom: *geom },
                        });
                        current.points.push(PathPoint {
                            world: w.t1,
                            body: g.body,
                            kind: PointKind::WrapEnd { geom: *geom },
                        });
                    }
                    None => current.length += (p1.world - x0).norm(),
                }
                current.points.push(p1);
                j += 2;
            }
        }
    }
    if !current.points.is_empty() {
        branches.push(current);
    }
    let length = branches.iter().map(|b| b.length / b.divisor).sum();
    MusclePath { length, branches }
}

fn parse_doc<'a>(src: &XmlSource<'a>) -> Result<roxmltree::Document<'a>> {
    // roxmltree recurses per nesting level: refuse a too-deep file first
    crate::model::xml::check_nesting(src.text)
        .map_err(|e| Error::Input(format!("{}: {e}", src.name)))?;
    roxmltree::Document::parse(src.text).map_err(|e| Error::Input(format!("{}: {e}", src.name)))
}

fn parse_tendons(model: &Model, src: XmlSource) -> Result<Vec<TendonPath>> {
    let doc = parse_doc(&src)?;
    let file = src.name;
    let site = |elem: &str, name: &str| {
        model
            .sites
            .iter()
            .position(|s| s.name == name)
            .ok_or_else(|| input(file, elem, format!("unknown site {name:?}")))
    };
    let mut out: Vec<TendonPath> = Vec::new();
    for sp in doc.descendants().filter(|n| n.has_tag_name("spatial")) {
        let tname = sp
            .attribute("name")
            .ok_or_else(|| input(file, &describe(sp), "spatial tendon without name"))?;
        let here = format!("<spatial name=\"{tname}\">");
        if out.iter().any(|t| t.name == tname) {
            return Err(input(file, &here, "duplicate tendon name"));
        }
        let mut elements = Vec::new();
        for (k, e) in sp.children().filter(|n| n.is_element()).enumerate() {
            let elem = format!("{here} element {} <{}>", k + 1, e.tag_name().name());
            let attr = |a: &str| {
                e.attribute(a)
                    .ok_or_else(|| input(file, &elem, format!("missing {a}=")))
            };
            match e.tag_name().name() {
                "site" => elements.push(PathElement::Site(site(&elem, attr("site")?)?)),
                "geom" => {
                    let gname = attr("geom")?;
                    let geom = model
                        .wrap_geoms
                        .iter()
                        .position(|g| g.name == gname)
                        .ok_or_else(|| {
                            input(file, &elem, format!("unknown wrap geom {gname:?}"))
                        })?;
                    let side = match e.attribute("sidesite") {
                        Some(s) => Some(site(&elem, s)?),
                        None => None,
                    };
                    elements.push(PathElement::Geom { geom, side });
                }
                "pulley" => {
                    let divisor = num_attr(file, &elem, e, "divisor")?.unwrap_or(0.0);
                    if divisor <= 0.0 {
                        return Err(input(file, &elem, "pulley needs divisor > 0"));
                    }
                    elements.push(PathElement::Pulley { divisor });
                }
                other => {
                    return Err(input(
                        file,
                        &elem,
                        format!("unsupported path element <{other}>"),
                    ))
                }
            }
        }
        validate_path(file, &here, &elements)?;
        out.push(TendonPath {
            name: tname.to_string(),
            elements,
        });
    }
    if out.is_empty() {
        return Err(Error::Input(format!("{file}: no <spatial> tendons")));
    }
    Ok(out)
}

/// MuJoCo's path rules: each branch starts and ends with a site and has ≥ 2 sites;
/// a geom sits between two sites.
fn validate_path(file: &str, here: &str, el: &[PathElement]) -> Result<()> {
    let is_site = |i: usize| matches!(el.get(i), Some(PathElement::Site(_)));
    let mut branch_sites = 0;
    for (i, e) in el.iter().enumerate() {
        match e {
            PathElement::Site(_) => branch_sites += 1,
            PathElement::Geom { .. } => {
                if i == 0 || !is_site(i - 1) || !is_site(i + 1) {
                    return Err(input(
                        file,
                        here,
                        format!("element {}: a wrap geom must sit between two sites", i + 1),
                    ));
                }
            }
            PathElement::Pulley { .. } => {
                if branch_sites < 2 {
                    return Err(input(
                        file,
                        here,
                        format!("element {}: branch before the pulley needs 2 sites", i + 1),
                    ));
                }
                if !is_site(i + 1) {
                    return Err(input(
                        file,
                        here,
                        format!("element {}: a pulley must be followed by a site", i + 1),
                    ));
                }
                branch_sites = 0;
            }
        }
    }
    if branch_sites < 2 || !is_site(el.len().wrapping_sub(1)) || !is_site(0) {
        return Err(input(
            file,
            here,
            "path must start and end with a site and have at least 2 sites",
        ));
    }
    Ok(())
}

fn parse_muscles(tendons: &[TendonPath], src: XmlSource) -> Result<Vec<Muscle>> {
    let doc = parse_doc(&src)?;
    let file = src.name;
    let mut out: Vec<Muscle> = Vec::new();
    for a in doc.descendants().filter(|n| n.has_tag_name("actuator")) {
        for e in a.children().filter(|n| n.is_element()) {
            let here = describe(e);
            let kind = e.tag_name().name();
            if kind != "general" && kind != "muscle" {
                return Err(input(
                    file,
                    &here,
                    "only <general> and <muscle> actuators are supported",
                ));
            }
            let name = e
                .attribute("name")
                .ok_or_else(|| input(file, &here, "actuator without name"))?;
            if out.iter().any(|m| m.name == name) {
                return Err(input(file, &here, "duplicate actuator name"));
            }
            let tname = e.attribute("tendon").ok_or_else(|| {
                input(file, &here, "actuator is not on a tendon (tendon= missing)")
            })?;
            let tendon = tendons
                .iter()
                .position(|t| t.name == tname)
                .ok_or_else(|| input(file, &here, format!("unknown tendon {tname:?}")))?;
            let params = if kind == "general" {
                let s = e.attribute("gainprm").ok_or_else(|| {
                    input(
                        file,
                        &here,
                        "gainprm missing (class defaults are not resolved)",
                    )
                })?;
                let g = nums(file, &here, "gainprm", s)?;
                if g.len() < 9 {
                    return Err(input(
                        file,
                        &here,
                        format!("gainprm has {} values, muscle needs 9", g.len()),
                    ));
                }
                MuscleParams {
                    range: [g[0], g[1]],
                    force: g[2],
                    scale: g[3],
                    lmin: g[4],
                    lmax: g[5],
                    vmax: g[6],
                    fpmax: g[7],
                    fvmax: g[8],
                }
            } else {
                let d = MuscleParams::MUJOCO_DEFAULT;
                let get = |attr: &str, default: f64| -> Result<f64> {
                    Ok(num_attr(file, &here, e, attr)?.unwrap_or(default))
                };
                let range = match e.attribute("range") {
                    Some(s) => {
                        let v = nums(file, &here, "range", s)?;
                        if v.len() != 2 {
                            return Err(input(file, &here, "range needs 2 numbers"));
                        }
                        [v[0], v[1]]
                    }
                    None => d.range,
                };
                MuscleParams {
                    range,
                    force: get("force", d.force)?,
                    scale: get("scale", d.scale)?,
                    lmin: get("lmin", d.lmin)?,
                    lmax: get("lmax", d.lmax)?,
                    vmax: get("vmax", d.vmax)?,
                    fpmax: get("fpmax", d.fpmax)?,
                    fvmax: get("fvmax", d.fvmax)?,
                }
            };
            if params.force.is_nan() || params.force <= 0.0 {
                return Err(input(
                    file,
                    &here,
                    format!(
                        "max isometric force {} ≤ 0 (MuJoCo's automatic force scaling is not supported)",
                        params.force
                    ),
                ));
            }
            let lengthrange = match e.attribute("lengthrange") {
                Some(s) => {
                    let v = nums(file, &here, "lengthrange", s)?;
                    if v.len() != 2 || v[0] > v[1] {
                        return Err(input(file, &here, format!("bad lengthrange {s:?}")));
                    }
                    Some([v[0], v[1]])
                }
                None => None,
            };
            out.push(Muscle {
                name: name.to_string(),
                tendon,
                f0: params.force,
                params,
                lengthrange,
            });
        }
    }
    if out.is_empty() {
        return Err(Error::Input(format!("{file}: no muscle actuators")));
    }
    Ok(out)
}

#[cfg(test)]
mod mujoco_reference;
#[cfg(test)]
mod tests;
