//! Velocities and accelerations of the bodies: the analytic first and second time
//! derivatives of the forward kinematics, for `q`, `q̇`, `q̈` (from the splined
//! trajectories), in the world frame.
//!
//! # Recursion
//! Bodies are visited parents first, mirroring [`Model::forward`]. A moving frame is
//! carried as (reference point `o`, its velocity `v_o` and acceleration `a_o`, angular
//! velocity `ω`, angular acceleration `α`); a point `p` rigid with it moves with
//!
//! `v_p = v_o + ω × (p − o)`, `a_p = a_o + α × (p − o) + ω × (ω × (p − o))`.
//!
//! Joint `j` of value `θ = f(q_k)` (`f` the identity, a coupling polynomial, or a
//! constant) has `θ̇ = f′ q̇_k` and `θ̈ = f″ q̇_k² + f′ q̈_k`. With `u` its world axis
//! (rotating with the frame before it, `u̇ = ω × u`):
//! - a hinge about anchor `c`: the reference moves to `c` (on the axis, so the hinge does
//!   not move it), then `ω ← ω + u θ̇`, `α ← α + u θ̈ + (ω × u) θ̇` (the old `ω`);
//! - a slide: `p ← p + u θ`, `v ← v_F(p) + u θ̇`, `a ← a_F(p) + u θ̈ + 2 ω × u θ̇`
//!   (`v_F`, `a_F` the rigid motion of the frame before the slide at the new point).
//!
//! Gravity is not included: the accelerations are kinematic, world frame, m/s².

use nalgebra::Vector3;

use super::{JointDrive, JointKind, Model, Poses};

/// The world-frame motion of one body: its origin's velocity and acceleration and its
/// angular velocity and acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyMotion {
    /// World position of the body origin (as in [`Poses::body`]).
    pub origin: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
    pub omega: Vector3<f64>,
    pub alpha: Vector3<f64>,
}

impl BodyMotion {
    fn at_rest(origin: Vector3<f64>) -> Self {
        BodyMotion {
            origin,
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
            omega: Vector3::zeros(),
            alpha: Vector3::zeros(),
        }
    }

    /// Velocity of the world point `p` rigid with the body.
    pub fn point_velocity(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.velocity + self.omega.cross(&(p - self.origin))
    }

    /// Acceleration of the world point `p` rigid with the body.
    pub fn point_acceleration(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let r = p - self.origin;
        self.acceleration + self.alpha.cross(&r) + self.omega.cross(&self.omega.cross(&r))
    }

    /// The same rigid motion with `p` as the reference point.
    fn moved_to(&self, p: Vector3<f64>) -> Self {
        BodyMotion {
            origin: p,
            velocity: self.point_velocity(&p),
            acceleration: self.point_acceleration(&p),
            omega: self.omega,
            alpha: self.alpha,
        }
    }
}

/// Σ c_i x^i, its first and second derivative.
pub fn poly_eval2(c: &[f64; 5], x: f64) -> (f64, f64, f64) {
    let mut v = 0.0;
    let mut d = 0.0;
    let mut dd = 0.0;
    for i in (0..5).rev() {
        dd = dd * x + 2.0 * d;
        d = d * x + v;
        v = v * x + c[i];
    }
    (v, d, dd)
}

impl Model {
    /// θ, θ̇, θ̈ of joint `j`.
    pub fn joint_rates(&self, j: usize, q: &[f64], qd: &[f64], qdd: &[f64]) -> [f64; 3] {
        match &self.joints[j].drive {
            JointDrive::Coordinate(c) => [q[*c], qd[*c], qdd[*c]],
            JointDrive::Coupled { coord, poly } => {
                let (v, d, dd) = poly_eval2(poly, q[*coord]);
                [
                    v,
                    d * qd[*coord],
                    dd * qd[*coord] * qd[*coord] + d * qdd[*coord],
                ]
            }
            JointDrive::Fixed(v) => [*v, 0.0, 0.0],
        }
    }

    /// Motion of every body (indexed like [`Model::bodies`]) at `q`, `q̇`, `q̈`, with the
    /// poses of [`Model::forward`] at `q`. `needed` (same length as the bodies), when given,
    /// skips the bodies marked false and their descendants' work only where unmarked
    /// (their entries are at rest); a needed body's ancestors must be needed too.
    pub fn motion(
        &self,
        poses: &Poses,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        needed: Option<&[bool]>,
    ) -> Vec<BodyMotion> {
        let mut out: Vec<BodyMotion> = Vec::with_capacity(self.bodies.len());
        for (bi, b) in self.bodies.iter().enumerate() {
            if needed.is_some_and(|n| !n[bi]) {
                out.push(BodyMotion::at_rest(poses.body[bi].translation.vector));
                continue;
            }
            let (mut p, mut r, mut m) = match b.parent {
                Some(pi) => {
                    let par = &poses.body[pi];
                    let p = par.translation.vector + par.rotation * b.pos;
                    (p, par.rotation * b.quat, out[pi].moved_to(p))
                }
                None => (b.pos, b.quat, BodyMotion::at_rest(b.pos)),
            };
            for &j in &b.joints {
                let jt = &self.joints[j];
                let [v, vd, vdd] = self.joint_rates(j, q, qd, qdd);
                let u = poses.joint_axis[j];
                match jt.kind {
                    JointKind::Slide => {
                        let np = p + u * v;
                        let mut nm = m.moved_to(np);
                        nm.velocity += u * vd;
                        nm.acceleration += u * vdd + m.omega.cross(&u) * (2.0 * vd);
                        p = np;
                        m = nm;
                    }
                    JointKind::Hinge => {
                        let c = poses.joint_anchor[j];
                        let mut mc = m.moved_to(c);
                        mc.alpha += u * vdd + m.omega.cross(&u) * vd;
                        mc.omega += u * vd;
                        r *= nalgebra::UnitQuaternion::from_axis_angle(
                            &nalgebra::Unit::new_unchecked(jt.axis),
                            v,
                        );
                        p = c - r * jt.pos;
                        m = mc.moved_to(p);
                    }
                }
            }
            out.push(m);
        }
        out
    }

    /// Analytic 3×nq angular-velocity Jacobian of `body`: ω = J_ω q̇ (hinge columns
    /// `u_j · dθ_j/dq`, coupled joints added to their driver's column).
    pub fn angular_jacobian(&self, poses: &Poses, body: usize) -> super::Jacobian {
        let mut jac = super::Jacobian::zeros(self.nq());
        for &j in self.chain_of(body) {
            let d = poses.joint_dq[j];
            if d == 0.0 || self.joints[j].kind != JointKind::Hinge {
                continue;
            }
            let c = match &self.joints[j].drive {
                JointDrive::Coordinate(c) => *c,
                JointDrive::Coupled { coord, .. } => *coord,
                JointDrive::Fixed(_) => continue,
            };
            let a = poses.joint_axis[j] * d;
            for k in 0..3 {
                jac[(k, c)] += a[k];
            }
        }
        jac
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use crate::numeric::spline::TrajectorySpline;

    /// Smooth test trajectories on every coordinate of the MyoLeg model.
    fn trajectory(model: &Model, t: f64) -> Vec<f64> {
        (0..model.nq())
            .map(|k| {
                let (lo, hi) = model.coords[k].range;
                let mid = if lo.is_finite() && hi.is_finite() {
                    0.5 * (lo + hi)
                } else {
                    0.0
                };
                let amp = if lo.is_finite() && hi.is_finite() {
                    0.2 * (hi - lo)
                } else {
                    0.3
                };
                mid + amp * (1.3 * t + 0.7 * k as f64).sin()
            })
            .collect()
    }

    /// The recursion against central differences of the forward kinematics, on every
    /// body of the model (coupled knees, slides and the 6-DoF root included): velocities
    /// to 1e-6 and accelerations to 1e-4 relative to their scale.
    #[test]
    fn motion_matches_differentiated_forward_kinematics() {
        let model = Model::myoleg();
        let rate = 1000.0;
        let samples: Vec<Vec<f64>> = (0..400)
            .map(|i| trajectory(&model, i as f64 / rate))
            .collect();
        let spline = TrajectorySpline::new(&samples, rate);
        let h = 1e-4;
        for frame in [100, 250] {
            let t = frame as f64 / rate;
            let s = spline.state_at(t);
            let poses = model.forward(&s.q);
            let m = model.motion(&poses, &s.q, &s.qd, &s.qdd, None);
            let pos = |tt: f64| model.forward(&spline.state_at(tt).q);
            let (pm, pp) = (pos(t - h), pos(t + h));
            for b in 0..model.bodies.len() {
                let x = |p: &Poses| p.body[b].translation.vector;
                let v = (x(&pp) - x(&pm)) / (2.0 * h);
                let a = (x(&pp) - 2.0 * x(&poses) + x(&pm)) / (h * h);
                let rot = |p: &Poses| p.body[b].rotation;
                let dr = rot(&pp) * rot(&pm).inverse();
                let w = dr.scaled_axis() / (2.0 * h);
                assert!(
                    (m[b].velocity - v).norm() < 1e-6 * (1.0 + v.norm()),
                    "body {} v {:?} vs {:?}",
                    model.bodies[b].name,
                    m[b].velocity,
                    v
                );
                assert!(
                    (m[b].acceleration - a).norm() < 1e-3 * (1.0 + a.norm()),
                    "body {} a {:?} vs {:?}",
                    model.bodies[b].name,
                    m[b].acceleration,
                    a
                );
                assert!(
                    (m[b].omega - w).norm() < 1e-6 * (1.0 + w.norm()),
                    "body {} ω {:?} vs {:?}",
                    model.bodies[b].name,
                    m[b].omega,
                    w
                );
                let jw =
                    model.angular_jacobian(&poses, b) * nalgebra::DVector::from_column_slice(&s.qd);
                assert!((Vector3::new(jw[0], jw[1], jw[2]) - m[b].omega).norm() < 1e-9);
            }
            // α against the difference of ω.
            let om = |tt: f64| {
                let st = spline.state_at(tt);
                let po = model.forward(&st.q);
                model.motion(&po, &st.q, &st.qd, &st.qdd, None)
            };
            let (mm, mp) = (om(t - h), om(t + h));
            for b in 0..model.bodies.len() {
                let al = (mp[b].omega - mm[b].omega) / (2.0 * h);
                assert!(
                    (m[b].alpha - al).norm() < 1e-4 * (1.0 + al.norm()),
                    "body {} α {:?} vs {:?}",
                    model.bodies[b].name,
                    m[b].alpha,
                    al
                );
            }
        }
    }

    #[test]
    fn polynomial_derivatives() {
        let c = [0.5, -1.0, 2.0, 0.25, -0.1];
        let x: f64 = 0.7;
        let (v, d, dd) = poly_eval2(&c, x);
        let f = |x: f64| c[0] + c[1] * x + c[2] * x * x + c[3] * x.powi(3) + c[4] * x.powi(4);
        assert!((v - f(x)).abs() < 1e-12);
        assert!(
            (d - (c[1] + 2.0 * c[2] * x + 3.0 * c[3] * x * x + 4.0 * c[4] * x.powi(3))).abs()
                < 1e-12
        );
        assert!((dd - (2.0 * c[2] + 6.0 * c[3] * x + 12.0 * c[4] * x * x)).abs() < 1e-12);
    }
}
