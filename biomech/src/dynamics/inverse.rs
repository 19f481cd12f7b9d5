//! Equations of motion in generalized coordinates (thesis §2.4.1, eq. 2.34–2.40).
//!
//! Per body `i` with mass `m_i`, CoM `c_i` and world inertia `Θ_i = R_i Θ_i^b R_iᵀ`, the
//! Newton–Euler equations at the CoM (eq. 2.34) are mapped to generalized coordinates
//! with the body Jacobians `J_i = [J_{v,i}; J_{ω,i}]` (eq. 2.37–2.39):
//!
//! `M(q) = Σ_i J_{v,i}ᵀ m_i J_{v,i} + J_{ω,i}ᵀ Θ_i J_{ω,i}`
//!
//! `h(q, q̇) = Σ_i J_{v,i}ᵀ m_i (J̇_{v,i} q̇ − g) + J_{ω,i}ᵀ (Θ_i J̇_{ω,i} q̇ + ω_i × Θ_i ω_i)`,
//!
//! so that `M q̈ + h = τ` (eq. 2.40 with gravity moved to the left, `g = (0, 0, −9.81)` m/s²
//! in the z-up lab frame) where `τ` holds muscle, actuator and contact generalized forces.
//! `J_{v,i}` is the model's analytic point Jacobian at the CoM; `J_{ω,i}` has the world
//! axis `a_j·dθ_j/dq` of every hinge in the chain in its driver's column.
//!
//! # Velocity-product terms `J̇ q̇` (analytic)
//! A forward recursion over the joints in application order (the same order as
//! [`Model::forward`]) carries, for the moving frame, the angular velocity `ω`, the
//! *bias* angular acceleration `α` (the acceleration at `q̈ = 0`), the origin velocity `v`
//! and bias acceleration `a`. Through the fixed offset of a body (lever `r`):
//! `v ← v + ω×r`, `a ← a + α×r + ω×(ω×r)`. A hinge about world axis `u` with anchor `A`
//! (a material point of both frames), joint rate `θ̇ = θ'(q) q̇_k` and bias acceleration
//! `θ̈_b = θ''(q) q̇_k²` (non-zero only for the knee couplings):
//! `ω ← ω + u θ̇`, `α ← α + ω×u θ̇ + u θ̈_b`, then the new origin `p'` gets
//! `v' = v_A + ω'×(p'−A)`, `a' = a_A + α'×(p'−A) + ω'×(ω'×(p'−A))`.
//! A slide along `u` by `θ`: `v' = v + ω×uθ + u θ̇`,
//! `a' = a + α×uθ + ω×(ω×uθ) + 2 ω×u θ̇ + u θ̈_b`.
//! The CoM bias acceleration then is `a + α×ρ + ω×(ω×ρ)` with `ρ = c − p` and
//! `J̇_{ω} q̇ = α`. Checked against the Lagrangian `d/dt ∂T/∂q̇ − ∂T/∂q + ∂V/∂q` by
//! finite differences and against free fall in the tests.

use nalgebra::{DMatrix, DVector, Matrix3, Unit, UnitQuaternion, Vector3};

use crate::model::{Jacobian, JointDrive, JointKind, Model, Poses};

/// Gravitational acceleration magnitude (m/s²), the same as `trial::GRAVITY`.
pub const GRAVITY: f64 = 9.81;

/// Velocity state of one body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyMotion {
    /// Angular velocity (world).
    pub omega: Vector3<f64>,
    /// Angular acceleration at q̈ = 0 (`J̇_ω q̇`, world).
    pub alpha_bias: Vector3<f64>,
    /// Velocity of the body-frame origin (world).
    pub v: Vector3<f64>,
    /// Acceleration of the origin at q̈ = 0 (world).
    pub a_bias: Vector3<f64>,
}

impl BodyMotion {
    const REST: BodyMotion = BodyMotion {
        omega: Vector3::new(0.0, 0.0, 0.0),
        alpha_bias: Vector3::new(0.0, 0.0, 0.0),
        v: Vector3::new(0.0, 0.0, 0.0),
        a_bias: Vector3::new(0.0, 0.0, 0.0),
    };

    /// Velocity and bias acceleration of the material point at world position `p`, given
    /// the world position `origin` of this frame.
    pub fn point(&self, origin: &Vector3<f64>, p: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let r = p - origin;
        (
            self.v + self.omega.cross(&r),
            self.a_bias + self.alpha_bias.cross(&r) + self.omega.cross(&self.omega.cross(&r)),
        )
    }
}

/// θ'(q) and θ''(q) of joint `j` (direct: 1, 0; coupled: polynomial derivatives).
fn joint_derivs(model: &Model, j: usize, q: &[f64]) -> (usize, f64, f64) {
    match &model.joints[j].drive {
        JointDrive::Coordinate(c) => (*c, 1.0, 0.0),
        JointDrive::Coupled { coord, poly } => {
            let x = q[*coord];
            let mut d1 = 0.0;
            let mut d2 = 0.0;
            for (i, c) in poly.iter().enumerate() {
                if i >= 1 {
                    d1 += i as f64 * c * x.powi(i as i32 - 1);
                }
                if i >= 2 {
                    d2 += (i * (i - 1)) as f64 * c * x.powi(i as i32 - 2);
                }
            }
            (*coord, d1, d2)
        }
        JointDrive::Fixed(_) => (usize::MAX, 0.0, 0.0),
    }
}

/// Forward velocity recursion (module docs) at `q`, `q̇` with `poses = model.forward(q)`.
pub fn body_motion(model: &Model, poses: &Poses, q: &[f64], qd: &[f64]) -> Vec<BodyMotion> {
    let mut out: Vec<BodyMotion> = Vec::with_capacity(model.bodies.len());
    for (bi, b) in model.bodies.iter().enumerate() {
        let (mut m, mut p, mut rot) = match b.parent {
            Some(pi) => {
                let par = &poses.body[pi];
                let p = par.translation.vector + par.rotation * b.pos;
                let (v, a) = out[pi].point(&par.translation.vector, &p);
                (
                    BodyMotion {
                        v,
                        a_bias: a,
                        ..out[pi]
                    },
                    p,
                    par.rotation * b.quat,
                )
            }
            None => (BodyMotion::REST, b.pos, b.quat),
        };
        for &j in &b.joints {
            let jt = &model.joints[j];
            let (c, d1, d2) = joint_derivs(model, j, q);
            let (th, thd, thdd) = if c == usize::MAX {
                (model.joint_value(j, q).0, 0.0, 0.0)
            } else {
                (model.joint_value(j, q).0, d1 * qd[c], d2 * qd[c] * qd[c])
            };
            let u = poses.joint_axis[j];
            match jt.kind {
                JointKind::Slide => {
                    let d = u * th;
                    let wu = m.omega.cross(&u);
                    m.v += m.omega.cross(&d) + u * thd;
                    m.a_bias += m.alpha_bias.cross(&d)
                        + m.omega.cross(&m.omega.cross(&d))
                        + wu * (2.0 * thd)
                        + u * thdd;
                    p += d;
                }
                JointKind::Hinge => {
                    let anchor = poses.joint_anchor[j];
                    let (va, aa) = m.point(&p, &anchor);
                    m.alpha_bias += m.omega.cross(&u) * thd + u * thdd;
                    m.omega += u * thd;
                    // New origin, as in `Model::forward`.
                    rot *= UnitQuaternion::from_axis_angle(&Unit::new_unchecked(jt.axis), th);
                    let pn = anchor - rot * jt.pos;
                    let r = pn - anchor;
                    m.v = va + m.omega.cross(&r);
                    m.a_bias = aa + m.alpha_bias.cross(&r) + m.omega.cross(&m.omega.cross(&r));
                    p = pn;
                }
            }
        }
        debug_assert!((p - poses.body[bi].translation.vector).norm() < 1e-9);
        out.push(m);
    }
    out
}

/// 3×nq rotational Jacobian `∂ω/∂q̇` of `body`.
pub fn rotational_jacobian(model: &Model, poses: &Poses, body: usize) -> Jacobian {
    let mut jac = Jacobian::zeros(model.nq());
    add_rotational_jacobian(model, poses, body, &mut jac);
    jac
}

fn add_rotational_jacobian(model: &Model, poses: &Poses, body: usize, jac: &mut Jacobian) {
    for &j in model.chain_of(body) {
        if model.joints[j].kind != JointKind::Hinge {
            continue;
        }
        let c = match &model.joints[j].drive {
            JointDrive::Coordinate(c) => *c,
            JointDrive::Coupled { coord, .. } => *coord,
            JointDrive::Fixed(_) => continue,
        };
        let d = poses.joint_dq[j];
        let a = poses.joint_axis[j] * d;
        for k in 0..3 {
            jac[(k, c)] += a[k];
        }
    }
}

/// `M(q)`, `h(q, q̇)` and the body motions at one state.
#[derive(Debug, Clone)]
pub struct EquationsOfMotion {
    /// Mass matrix, nq × nq, symmetric positive definite.
    pub mass: DMatrix<f64>,
    /// Velocity-product and gravity terms `h`, so that `M q̈ + h = τ`.
    pub bias: DVector<f64>,
    /// Per-body velocities and bias accelerations (indexed like `model.bodies`).
    pub motion: Vec<BodyMotion>,
}

/// Assemble `M(q)` and `h(q, q̇)` (module docs) with `poses = model.forward(q)`.
pub fn equations_of_motion(
    model: &Model,
    poses: &Poses,
    q: &[f64],
    qd: &[f64],
) -> EquationsOfMotion {
    let nq = model.nq();
    let motion = body_motion(model, poses, q, qd);
    let mut mass = DMatrix::zeros(nq, nq);
    let mut bias = DVector::zeros(nq);
    let g = Vector3::new(0.0, 0.0, -GRAVITY);
    let mut jv = Jacobian::zeros(nq);
    let mut jw = Jacobian::zeros(nq);
    for (bi, inr) in model.inertia.iter().enumerate() {
        if inr.mass <= 0.0 {
            continue;
        }
        let pose = &poses.body[bi];
        let c = pose.translation.vector + pose.rotation * inr.com;
        jv.fill(0.0);
        jw.fill(0.0);
        model.add_point_jacobian(poses, bi, &inr.com, 1.0, &mut jv, 0);
        add_rotational_jacobian(model, poses, bi, &mut jw);
        let rm = pose.rotation.to_rotation_matrix();
        let iw: Matrix3<f64> = rm.matrix() * inr.inertia * rm.matrix().transpose();
        let mo = &motion[bi];
        let (_, ac) = mo.point(&pose.translation.vector, &c);
        let f = (ac - g) * inr.mass;
        let tq = iw * mo.alpha_bias + mo.omega.cross(&(iw * mo.omega));
        // Only the columns of the chain are non-zero: accumulate on those.
        let cols = chain_columns(model, bi);
        let iwjw = iw * &jw;
        for &a in &cols {
            bias[a] += jv.column(a).dot(&f) + jw.column(a).dot(&tq);
            for &b in &cols {
                mass[(a, b)] +=
                    inr.mass * jv.column(a).dot(&jv.column(b)) + jw.column(a).dot(&iwjw.column(b));
            }
        }
    }
    EquationsOfMotion { mass, bias, motion }
}

/// Where the line of action of a wrench (force `f`, moment `m` about the point `o`)
/// crosses the horizontal plane at height `z`, lab frame: the point of that plane about
/// which the moment has no horizontal part, `m + (o − p) × f` with `p_z = z` (the centre
/// of pressure of a ground reaction). Needs `f_z ≠ 0`.
pub fn cop_at_height(f: &Vector3<f64>, m: &Vector3<f64>, o: &Vector3<f64>, z: f64) -> Vector3<f64> {
    let dz = o.z - z;
    Vector3::new(
        o.x - (m.y + dz * f.x) / f.z,
        o.y - (dz * f.y - m.x) / f.z,
        z,
    )
}

/// Net external wrench a set of bodies needs for their motion (Newton–Euler): the force
/// `F = Σ_i m_i (a_i − g)` and the moment about `point`
/// `M = Σ_i (c_i − point) × m_i (a_i − g) + Θ_i α_i + ω_i × Θ_i ω_i`, over the massive
/// bodies among `bodies`, with `a_i` the CoM acceleration and `α_i` the angular
/// acceleration at `q̈` (`motion` from [`Model::motion`] at `q`, `q̇`, `q̈`, with
/// `poses = model.forward(q)`; only the entries of `bodies` are read).
///
/// Over all bodies this is the wrench the ground must supply: a joint of the root body with
/// world axis `u` and anchor `A` has the row `(dθ/dq) u·F` (slide) or
/// `(dθ/dq) u·(M + (point − A) × F)` (hinge) of `M q̈ + h` ([`root_forces`]), without the
/// mass matrix.
pub fn newton_euler_wrench(
    model: &Model,
    poses: &Poses,
    motion: &[crate::model::motion::BodyMotion],
    bodies: impl IntoIterator<Item = usize>,
    point: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let g = Vector3::new(0.0, 0.0, -GRAVITY);
    let (mut force, mut moment) = (Vector3::zeros(), Vector3::zeros());
    for bi in bodies {
        let inr = &model.inertia[bi];
        if inr.mass <= 0.0 {
            continue;
        }
        let pose = &poses.body[bi];
        let c = pose.translation.vector + pose.rotation * inr.com;
        let rm = pose.rotation.to_rotation_matrix();
        let iw: Matrix3<f64> = rm.matrix() * inr.inertia * rm.matrix().transpose();
        let mo = &motion[bi];
        let f = (mo.point_acceleration(&c) - g) * inr.mass;
        force += f;
        moment += (c - point).cross(&f) + iw * mo.alpha + mo.omega.cross(&(iw * mo.omega));
    }
    (force, moment)
}

/// The rows of `M q̈ + h` ([`equations_of_motion`]) of the coordinates the root body's
/// joints drive, `(coordinate, generalized force)` in joint order (a coordinate driving
/// several root joints is listed once), from the [`newton_euler_wrench`] of the bodies
/// those joints move: `O(bodies)` instead of the `O(bodies · nq²)` mass matrix.
pub fn root_forces(
    model: &Model,
    poses: &Poses,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
) -> Vec<(usize, f64)> {
    let motion = model.motion(poses, q, qd, qdd, None);
    let mut out: Vec<(usize, f64)> = Vec::new();
    let Some(root) = model.bodies.iter().position(|b| b.parent.is_none()) else {
        return out;
    };
    let point = poses.body[root].translation.vector;
    for &j in &model.bodies[root].joints {
        let c = match &model.joints[j].drive {
            JointDrive::Coordinate(c) => *c,
            JointDrive::Coupled { coord, .. } => *coord,
            JointDrive::Fixed(_) => continue,
        };
        // The bodies this joint moves: those with it in their chain.
        let moved = (0..model.bodies.len()).filter(|&b| model.chain_of(b).contains(&j));
        let (f, m) = newton_euler_wrench(model, poses, &motion, moved, &point);
        let u = poses.joint_axis[j];
        let row = poses.joint_dq[j]
            * match model.joints[j].kind {
                JointKind::Slide => u.dot(&f),
                JointKind::Hinge => u.dot(&(m + (point - poses.joint_anchor[j]).cross(&f))),
            };
        match out.iter_mut().find(|(k, _)| *k == c) {
            Some((_, v)) => *v += row,
            None => out.push((c, row)),
        }
    }
    out
}

/// Distinct coordinate columns that move `body` (sorted).
pub fn chain_columns(model: &Model, body: usize) -> Vec<usize> {
    let mut cols: Vec<usize> = model
        .chain_of(body)
        .iter()
        .filter_map(|&j| match &model.joints[j].drive {
            JointDrive::Coordinate(c) => Some(*c),
            JointDrive::Coupled { coord, .. } => Some(*coord),
            JointDrive::Fixed(_) => None,
        })
        .collect();
    cols.sort_unstable();
    cols.dedup();
    cols
}

/// Kinetic energy `½ q̇ᵀ M q̇` and potential energy `Σ m g z_c` (used by the tests' Lagrangian
/// check).
pub fn energies(model: &Model, q: &[f64], qd: &[f64]) -> (f64, f64) {
    let poses = model.forward(q);
    let e = equations_of_motion(model, &poses, q, qd);
    let v = DVector::from_column_slice(qd);
    let t = 0.5 * v.dot(&(&e.mass * &v));
    let mut u = 0.0;
    for (bi, inr) in model.inertia.iter().enumerate() {
        if inr.mass > 0.0 {
            u += inr.mass * GRAVITY * model.point_world(&poses, bi, &inr.com).z;
        }
    }
    (t, u)
}
