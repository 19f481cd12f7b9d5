//! Joint reaction forces by a Newton–Euler pass after the recruitment (thesis eq. 2.34).
//!
//! With the muscle tensions, contact forces, lumbar torques and residual actuators of a
//! solved frame applied as external loads on the segments, each body `b` satisfies
//! eq. 2.34 at its CoM. Going from the leaves to the root, the load the parent exerts on
//! `b` at `b`'s origin `o_b` is
//!
//! `R_b = m_b (a_b − g) − F_ext,b + Σ_{c child} R_c`,
//! `M_b = Θ_b α_b + ω_b × Θ_b ω_b + (c_b − o_b) × m_b (a_b − g) − M_ext,b(o_b)
//!        + Σ_c [M_c + (o_c − o_b) × R_c]`,
//!
//! with `a_b = J̇_v q̇ + J_v q̈` and `α_b = J̇_ω q̇ + J_ω q̈` (analytic bias terms of
//! [`super::inverse`]). External loads: each straight muscle-path segment from point `p`
//! (body P) to `q` (body Q) with tension `F/D` (pulley divisor D) pulls P at `p` by
//! `F/D·u` and Q at `q` by `−F/D·u` (`u` from p to q; tangent points belong to the wrap
//! geom's body, so a wrapped arc loads its geom body with the net of its two tangent
//! forces); contact forces at their points; the lumbar actuators as the moment
//! `M_L = (Aᵀ)⁻¹ τ_L` on the HAT and `−M_L` on the pelvis (`A` = the three world lumbar
//! axes, so that the moment does the generalized work `τ_L`). `R_b`, `M_b` include any
//! actuator torque across that joint (lumbar). The root's entry is what the world would
//! have to supply at the pelvis origin: the residual actuators' force and moment.
//!
//! Consistency (tested): the root's "reaction" equals the residual actuators (zero when
//! none are used), and at a joint whose rotational DoFs are all free (hip) the reaction
//! moment vanishes because the muscles carry all of it.

use nalgebra::{DVector, Matrix3, Vector3};
use serde::Serialize;

use super::inverse::{rotational_jacobian, BodyMotion, GRAVITY};
use crate::model::{Model, Poses};
use crate::muscle::MuscleSet;

/// Load exerted by the parent on a body at the body's origin (lab frame).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointReaction {
    /// Body (child) name.
    pub body: String,
    /// Force (N).
    pub force: [f64; 3],
    /// Moment about the body origin (N·m).
    pub moment: [f64; 3],
}

/// External point load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointLoad {
    pub body: usize,
    /// World position (m).
    pub position: Vector3<f64>,
    /// Force (N).
    pub force: Vector3<f64>,
}

/// Inputs of the pass for one frame.
#[derive(Debug, Clone)]
pub struct ReactionInput<'a> {
    pub poses: &'a Poses,
    pub motion: &'a [BodyMotion],
    pub qdd: &'a [f64],
    /// Muscle tensions (N).
    pub muscle_force: &'a [f64],
    /// Contact forces.
    pub contacts: &'a [PointLoad],
    /// Further known loads on bodies: a force at a point plus a free moment (N·m), e.g.
    /// what prescribed arm segments exert on the HAT ([`super::arms`]).
    pub wrenches: &'a [(PointLoad, Vector3<f64>)],
    /// Lumbar generalized forces (N·m) and the lumbar coordinate indices.
    pub lumbar_torque: [f64; 3],
    pub lumbar: [usize; 3],
}

/// Reactions of every body (indexed like `model.bodies`; the root's entry equals the
/// residual actuators, zero when none were needed).
pub fn joint_reactions(
    model: &Model,
    muscles: &MuscleSet,
    inp: &ReactionInput,
) -> Vec<JointReaction> {
    let nb = model.bodies.len();
    let poses = inp.poses;
    let origin = |b: usize| poses.body[b].translation.vector;
    let mut f_ext = vec![Vector3::zeros(); nb];
    let mut m_ext = vec![Vector3::zeros(); nb]; // about each body's origin
    let mut add = |b: usize, p: &Vector3<f64>, f: &Vector3<f64>| {
        f_ext[b] += f;
        m_ext[b] += (p - origin(b)).cross(f);
    };
    for (m, path) in muscles.paths(model, poses).iter().enumerate() {
        let t = inp.muscle_force[m];
        if t == 0.0 {
            continue;
        }
        for (a, b, divisor) in path.straight_segments() {
            let d = b.world.coords - a.world.coords;
            let len = d.norm();
            if len <= 1e-12 {
                continue;
            }
            let f = d * (t / divisor / len);
            add(a.body, &a.world.coords, &f);
            add(b.body, &b.world.coords, &(-f));
        }
    }
    for c in inp.contacts {
        add(c.body, &c.position, &c.force);
    }
    for (c, _) in inp.wrenches {
        add(c.body, &c.position, &c.force);
    }
    for (c, moment) in inp.wrenches {
        m_ext[c.body] += moment;
    }
    let pelvis = 0;
    // Lumbar actuator moment.
    let hat = model.joints[model.coords[inp.lumbar[0]].joint].body;
    let axes = Matrix3::from_columns(&inp.lumbar.map(|c| poses.joint_axis[model.coords[c].joint]));
    let tau = Vector3::from(inp.lumbar_torque);
    if let Some(ml) = axes.transpose().try_inverse().map(|a| a * tau) {
        m_ext[hat] += ml;
        let parent = model.bodies[hat].parent.unwrap_or(pelvis);
        m_ext[parent] -= ml;
    }
    let g = Vector3::new(0.0, 0.0, -GRAVITY);
    let qdd = DVector::from_column_slice(inp.qdd);
    let mut r = vec![Vector3::zeros(); nb];
    let mut mo = vec![Vector3::zeros(); nb];
    for b in (0..nb).rev() {
        let inr = &model.inertia[b];
        let o = origin(b);
        let mut force = -f_ext[b];
        let mut moment = -m_ext[b];
        if inr.mass > 0.0 {
            let pose = &poses.body[b];
            let c = o + pose.rotation * inr.com;
            let (_, a_bias) = inp.motion[b].point(&o, &c);
            let jv = model.point_jacobian(poses, b, &inr.com);
            let jw = rotational_jacobian(model, poses, b);
            let a = a_bias + jv * &qdd;
            let alpha = inp.motion[b].alpha_bias + jw * &qdd;
            let rm = pose.rotation.to_rotation_matrix();
            let iw = rm.matrix() * inr.inertia * rm.matrix().transpose();
            let w = inp.motion[b].omega;
            let lin = (a - g) * inr.mass;
            force += lin;
            moment += iw * alpha + w.cross(&(iw * w)) + (c - o).cross(&lin);
        }
        // Children have larger indices (bodies are in tree order).
        for ch in (b + 1)..nb {
            if model.bodies[ch].parent == Some(b) {
                force += r[ch];
                moment += mo[ch] + (origin(ch) - o).cross(&r[ch]);
            }
        }
        r[b] = force;
        mo[b] = moment;
    }
    (0..nb)
        .map(|b| JointReaction {
            body: model.bodies[b].name.clone(),
            force: r[b].into(),
            moment: mo[b].into(),
        })
        .collect()
}
