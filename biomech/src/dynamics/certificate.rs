//! A cheap proof that a frame's program has no solution without residual actuators.
//!
//! Muscles and the lumbar actuators are internal: they put no generalized force on the
//! root body's coordinates (the pelvis' six), so the program's root rows read
//! `Σ_c N_c J_cᵀ v_c = d_r`, contact forces alone (`v_c` the point's unit variables, in
//! its friction set `F_c`, [`super::recruit`]). If some `y ∈ R⁶` has
//!
//! `g(y) = yᵀ d_r − Σ_c σ_c(N_c J_c y) > 0`, with `σ_c(w) = max_{v ∈ F_c} wᵀ v`,
//!
//! no contact forces can produce `d_r` (Farkas): the frame is infeasible, and the solver
//! need not find that out (the native solver stalls on such a frame and Clarabel then
//! certifies it: 9 ms of a residual frame against 0.9 ms for a frame without residuals,
//! measured on the bundled walk). [`super::recruit::Recruiter`] searches for `y` briefly
//! ([`QUICK_ITERATIONS`]) before the native solver and at length ([`ITERATIONS`]) when
//! that solver has failed, in place of Clarabel; a frame not certified goes the old way. `σ_c` is exact
//! and cheap with the cap `v_n ≤ 1`: cone `max(0, w_z + μ‖w_t‖)`, pyramid `max(0, w_z +
//! μ(|w_x| + |w_y|))`, five actuators `Σ_k max(0, wᵀd_k)`. Without the cap the sets are
//! unbounded and nothing is certified.
//!
//! `y` comes from Frank–Wolfe on `min ½‖S(d_r − u)‖²` over the achievable root
//! wrenches `u` (the Minkowski sum of the points' images, whose linear oracle is the
//! maximiser of `σ_c`), `S` = 1/BW on slides and 1/(BW·height) on hinges: at the
//! minimum `y = S²(d_r − u*)` is the best certificate. A frame is certified only when
//! `g(y) / ‖S⁻¹y‖`, a lower bound of the scaled distance of `d_r` from everything the
//! contacts can produce, exceeds [`MARGIN`]: far beyond any solver tolerance, so the
//! solver would have reported the frame infeasible as well (the outcome, a retry with the
//! residual actuators, is then the same, bit for bit; tested on whole trials).

use nalgebra::{DVector, Vector3};

use super::program::{actuator_direction, ContactInput, FrameProblem, FrictionModel};

/// Least certified distance of the demanded root wrench from the achievable ones, in
/// body weights (forces) and body weight × height (moments).
pub const MARGIN: f64 = 1e-3;

/// Frank–Wolfe iterations of the search before the solver (cheap: a feasible frame
/// costs microseconds), and after the native solver failed (instead of Clarabel).
pub const QUICK_ITERATIONS: usize = 30;
pub const ITERATIONS: usize = 1000;

/// The unit variables of one point that maximise `wᵀv` over its friction set (capped),
/// as a lab-frame direction times the point's strength factor (`N_c` is applied by the
/// caller): `v` for cone and pyramid (x, y, n), `Σ a_k d_k` for the actuators.
fn maximiser(w: &Vector3<f64>, friction: FrictionModel, mu: f64) -> Vector3<f64> {
    match friction {
        FrictionModel::Cone => {
            let t = (w.x * w.x + w.y * w.y).sqrt();
            if w.z + mu * t <= 0.0 {
                Vector3::zeros()
            } else if t > 0.0 {
                Vector3::new(mu * w.x / t, mu * w.y / t, 1.0)
            } else {
                Vector3::z()
            }
        }
        FrictionModel::Pyramid => {
            if w.z + mu * (w.x.abs() + w.y.abs()) <= 0.0 {
                Vector3::zeros()
            } else {
                Vector3::new(mu * sign(w.x), mu * sign(w.y), 1.0)
            }
        }
        FrictionModel::Actuators => (0..5)
            .map(|k| actuator_direction(k, mu))
            .filter(|d| w.dot(d) > 0.0)
            .sum(),
    }
}

fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Whether `y` (one entry per row of the program `pr`, no residuals) is a Farkas
/// certificate of its infeasibility: with every actuator in its bounded set,
///
/// `g(y) = yᵀd − Σ_c σ_c(N_c J_cᵀ y) − Σ_m F0_m max(0, R_m·y) > MARGIN ‖S⁻¹y‖`
///
/// (`σ_c` as for the root rows, muscles `0 ≤ a_m ≤ 1`). The lumbar actuators are free,
/// so `y` is taken as 0 on their rows. `scales` are the rows' `S_k`. Exact and cheap
/// (microseconds): it checks a candidate `y` from elsewhere (a solver's dual ray) on the
/// program itself. Nothing is certified without the contact cap.
pub fn farkas_holds(pr: &FrameProblem, y: &[f64], scales: &[f64]) -> bool {
    if !pr.contact_upper_bound || pr.residual.is_some() || y.len() != pr.d.len() {
        return false;
    }
    let mut y = y.to_vec();
    for &l in &pr.lumbar {
        y[l] = 0.0;
    }
    let mut g: f64 = y.iter().zip(pr.d.iter()).map(|(a, b)| a * b).sum();
    for c in pr.contacts {
        let mut w = Vector3::zeros();
        for &k in &c.cols {
            w += c.jacobian.column(k) * (c.strength * y[k]);
        }
        g -= w.dot(&maximiser(&w, pr.friction, pr.mu));
    }
    for (m, cols) in pr.muscle_cols.iter().enumerate() {
        let a: f64 = cols.iter().map(|&k| pr.moment_arms[(m, k)] * y[k]).sum();
        g -= pr.f0[m] * a.max(0.0);
    }
    let ny = y
        .iter()
        .zip(scales)
        .map(|(a, s)| (a / s).powi(2))
        .sum::<f64>()
        .sqrt();
    ny > 0.0 && g > MARGIN * ny
}

/// Whether the root rows `d_r = d[root]` provably cannot be produced by the contacts
/// (module docs), searched for with at most `iterations` Frank–Wolfe steps. `root` holds
/// the root coordinates `k` with their scales `S_k`.
pub fn root_infeasible(
    d: &DVector<f64>,
    contacts: &[ContactInput],
    root: &[(usize, f64)],
    friction: FrictionModel,
    mu: f64,
    capped: bool,
    iterations: usize,
) -> bool {
    if !capped {
        return false;
    }
    let nr = root.len();
    let dr: Vec<f64> = root.iter().map(|&(k, _)| d[k]).collect();
    // N_c J_c[:, k] per point and root coordinate, point-major.
    let cols: Vec<Vector3<f64>> = contacts
        .iter()
        .flat_map(|c| {
            root.iter()
                .map(move |&(k, _)| c.jacobian.column(k) * c.strength)
        })
        .collect();
    let (mut u, mut v, mut y) = (vec![0.0; nr], vec![0.0; nr], vec![0.0; nr]);
    for _ in 0..iterations {
        // y = S²(d_r − u); stop when d_r is within the margin of u (not certifiable).
        let mut phi = 0.0;
        for k in 0..nr {
            let (r, s) = (dr[k] - u[k], root[k].1);
            phi += 0.5 * (s * r).powi(2);
            y[k] = s * s * r;
        }
        if phi <= 0.5 * MARGIN * MARGIN {
            return false;
        }
        // The oracle: v = the image of the points' maximisers at y; g(y) = yᵀ(d_r − v).
        v.iter_mut().for_each(|x| *x = 0.0);
        for point in cols.chunks(nr) {
            let w: Vector3<f64> = point.iter().zip(&y).map(|(c, yk)| c * *yk).sum();
            let m = maximiser(&w, friction, mu);
            for (vk, c) in v.iter_mut().zip(point) {
                *vk += c.dot(&m);
            }
        }
        let g: f64 = (0..nr).map(|k| y[k] * (dr[k] - v[k])).sum();
        let ny = (0..nr)
            .map(|k| (y[k] / root[k].1).powi(2))
            .sum::<f64>()
            .sqrt();
        if g > MARGIN * ny {
            return true;
        }
        // Exact line search of ½‖S(d_r − u − γ(v − u))‖² on γ ∈ [0, 1].
        let (mut num, mut den) = (0.0, 0.0);
        for k in 0..nr {
            let (e, s) = (v[k] - u[k], root[k].1);
            num += y[k] * e;
            den += (s * e).powi(2);
        }
        if den <= 0.0 || num <= 0.0 {
            return false;
        }
        let gamma = (num / den).min(1.0);
        for k in 0..nr {
            u[k] += gamma * (v[k] - u[k]);
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on the floor of a body whose root is a free body at the origin with slides
    /// x, y, z and hinges about x, y, z (the generalized force of a point force `f` at `p`
    /// is `(f, p × f)`).
    fn contacts(points: &[[f64; 3]], strength: f64) -> Vec<ContactInput> {
        points
            .iter()
            .map(|p| {
                let p = Vector3::new(p[0], p[1], p[2]);
                let mut j = crate::model::Jacobian::zeros(6);
                for a in 0..3 {
                    let e = Vector3::ith(a, 1.0);
                    j[(a, a)] = 1.0;
                    // (p × e) components: the moment of a unit force along e.
                    let m = p.cross(&e);
                    for b in 0..3 {
                        j[(a, 3 + b)] = m[b];
                    }
                }
                ContactInput {
                    strength,
                    jacobian: j,
                    cols: (0..6).collect(),
                }
            })
            .collect()
    }

    const ROOT: [(usize, f64); 6] = [(0, 1.0), (1, 1.0), (2, 1.0), (3, 1.0), (4, 1.0), (5, 1.0)];
    const MODELS: [FrictionModel; 3] = [
        FrictionModel::Cone,
        FrictionModel::Pyramid,
        FrictionModel::Actuators,
    ];

    /// Four points of a 0.2 × 0.1 sole at the origin, strength 0.3 each.
    fn sole() -> Vec<ContactInput> {
        contacts(
            &[
                [0.0, -0.05, 0.0],
                [0.0, 0.05, 0.0],
                [0.2, -0.05, 0.0],
                [0.2, 0.05, 0.0],
            ],
            0.3,
        )
    }

    /// A wrench (force, moment about the origin) as the root rows.
    fn wrench(f: [f64; 3], cop: [f64; 2]) -> DVector<f64> {
        let f = Vector3::new(f[0], f[1], f[2]);
        let m = Vector3::new(cop[0], cop[1], 0.0).cross(&f);
        DVector::from_vec(vec![f.x, f.y, f.z, m.x, m.y, m.z])
    }

    #[test]
    fn too_much_weight_off_the_sole_or_too_much_shear_is_certified() {
        let pts = sole();
        for fm in MODELS {
            let cert =
                |d: &DVector<f64>| root_infeasible(d, &pts, &ROOT, fm, 0.5, true, ITERATIONS);
            // Within reach: 0.8 of the 1.2 the points carry, CoP inside, shear 0.2 < μ Fz.
            assert!(!cert(&wrench([0.1, 0.1, 0.8], [0.1, 0.0])), "{fm:?}");
            // More than the points' strength (4 × 0.3; five actuators of 0.3: 4 × 1.5).
            let most = if fm == FrictionModel::Actuators {
                6.0
            } else {
                1.2
            };
            assert!(
                !cert(&wrench([0.0, 0.0, 0.95 * most], [0.1, 0.0])),
                "{fm:?}"
            );
            assert!(cert(&wrench([0.0, 0.0, 1.05 * most], [0.1, 0.0])), "{fm:?}");
            // CoP 3 cm beside the sole.
            assert!(cert(&wrench([0.0, 0.0, 0.8], [0.1, 0.08])), "{fm:?}");
            // Shear beyond μ Fz.
            assert!(cert(&wrench([0.6, 0.0, 0.8], [0.1, 0.0])), "{fm:?}");
            // No contact at all, a load to carry.
            assert!(root_infeasible(
                &wrench([0.0, 0.0, 0.5], [0.0, 0.0]),
                &[],
                &ROOT,
                fm,
                0.5,
                true,
                ITERATIONS
            ));
            // Without the cap nothing is certified.
            assert!(!root_infeasible(
                &wrench([0.0, 0.0, 1.5], [0.1, 0.0]),
                &pts,
                &ROOT,
                fm,
                0.5,
                false,
                ITERATIONS
            ));
        }
    }

    /// Any wrench the contacts can produce (random feasible forces at random points) is
    /// never certified.
    #[test]
    fn achievable_wrenches_are_never_certified() {
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for trial in 0..300 {
            let n = 1 + trial % 6;
            let pts: Vec<[f64; 3]> = (0..n)
                .map(|_| [rnd() * 0.25, rnd() * 0.1 - 0.05, rnd() * 0.04 - 0.02])
                .collect();
            let cs = contacts(&pts, 0.3);
            for fm in MODELS {
                let mu = 0.5;
                let mut d = DVector::zeros(6);
                for c in &cs {
                    // A feasible unit variable: on the set's boundary half of the time.
                    let n = if rnd() < 0.5 { 1.0 } else { rnd() };
                    let ang = rnd() * std::f64::consts::TAU;
                    let t = mu * n * if rnd() < 0.5 { 1.0 } else { rnd() };
                    let v = match fm {
                        FrictionModel::Cone => Vector3::new(t * ang.cos(), t * ang.sin(), n),
                        FrictionModel::Pyramid => {
                            Vector3::new(t * sign(ang.cos()), t * sign(ang.sin()), n)
                        }
                        FrictionModel::Actuators => {
                            (0..5).map(|k| actuator_direction(k, mu) * rnd()).sum()
                        }
                    };
                    let f = v * c.strength;
                    for k in 0..6 {
                        d[k] += c.jacobian[(0, k)] * f.x
                            + c.jacobian[(1, k)] * f.y
                            + c.jacobian[(2, k)] * f.z;
                    }
                }
                assert!(
                    !root_infeasible(&d, &cs, &ROOT, fm, mu, true, ITERATIONS),
                    "trial {trial} {fm:?}: {d:?}"
                );
            }
        }
    }
}
