//! From a soft-joint track to the model's own joints: a least-squares fit of the model's
//! coordinates to the tracked poses of the sensor-carrying segments, per sample.
//!
//! The soft (and unconstrained) tracker lets every knee and ankle deviate from its hinges
//! (the extra DoFs of [`super::with_extra_dofs`]), so that a misplaced sensor bends its own
//! joint a little instead of the whole chain. Those deviations are not the model's, and
//! simply dropping them hands the whole inconsistency to the proximal chain: a thigh
//! sensor's axial error, taken up in the knee's extra rotation during tracking, came back
//! as a rotation of the whole leg, feet included. The thesis' pipeline instead drives the
//! rigid-jointed model with the tracked segment orientations in a least-squares sense (the
//! AMS kinematic analysis after the Quattracker). This does the same: for every sample it
//! finds the coordinates `q` of the model without extra DoFs that minimise
//!
//! `Σ_b ‖log(R_b* R_b(q)ᵀ)‖² + ‖(p_b* − p_b(q)) / L‖²`
//!
//! over the segments `b` that carry a sensor (and both feet), where `R_b*`, `p_b*` are the
//! tracked world orientation and origin of `b` and `L` = 0.1 m weighs a position error of
//! 1 cm like an orientation error of 0.1 rad (5.7°). Gauss–Newton from the tracked
//! coordinates without their extra DoFs, with the angular and point Jacobians of the
//! model ([`SegmentFit`]); at most [`ITERATIONS`] steps, stopping when a step is below
//! 1e-9. Coordinates
//! that are locked (not tracked) stay at their values.

use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};

use crate::model::Model;

/// Gauss–Newton steps per sample.
pub const ITERATIONS: usize = 4;

/// Length that converts a position residual into an angle's weight, m.
pub const POSITION_SCALE_M: f64 = 0.1;

/// Fits `rigid`'s coordinates to the poses of `bodies` in every sample of `q_ext`
/// (coordinates of `extended`, whose first `rigid.nq()` coordinates and all bodies are
/// `rigid`'s). `free[k]` says whether coordinate `k` of `rigid` may move.
pub fn project(
    rigid: &Model,
    extended: &Model,
    bodies: &[usize],
    free: &[bool],
    q_ext: &[Vec<f64>],
) -> Vec<Vec<f64>> {
    let nq = rigid.nq();
    let cols: Vec<usize> = (0..nq).filter(|&k| free[k]).collect();
    let fit = SegmentFit {
        cols: &cols,
        iterations: ITERATIONS,
        step_tol: 1e-9,
        damping: 1e-9,
    };
    q_ext
        .iter()
        .map(|qe| {
            let target = extended.forward(qe);
            let targets: Vec<SegmentTarget> = bodies
                .iter()
                .map(|&b| SegmentTarget {
                    body: b,
                    rotation: target.body[b].rotation,
                    origin: Some(target.body[b].translation.vector),
                })
                .collect();
            let mut q = qe[..nq].to_vec();
            fit.run(rigid, &mut q, &targets);
            q
        })
        .collect()
}

/// A segment's target pose in a [`SegmentFit`]: its world orientation and, when given,
/// its world origin (weighed by [`POSITION_SCALE_M`]).
pub(crate) struct SegmentTarget {
    pub body: usize,
    pub rotation: UnitQuaternion<f64>,
    pub origin: Option<Vector3<f64>>,
}

/// Gauss–Newton on the coordinates `cols` of a model so that its segments take their
/// target poses: residuals `log(R* R(q)ᵀ)` (and `(p* − p(q)) / L`), the model's angular
/// and point Jacobians, `(JᵀJ + damping·I) δ = Jᵀr`, steps clamped to the coordinates'
/// ranges; at most `iterations` steps, stopping when ‖δ‖ < `step_tol`. Used by
/// [`project`] and by the tracker's start from TRIAD (orientations only).
pub(crate) struct SegmentFit<'a> {
    pub cols: &'a [usize],
    pub iterations: usize,
    pub step_tol: f64,
    pub damping: f64,
}

impl SegmentFit<'_> {
    /// Runs the fit from `q`, in place; returns the squared orientation residual at the
    /// last state evaluated.
    pub fn run(&self, model: &Model, q: &mut [f64], targets: &[SegmentTarget]) -> f64 {
        let (lo, hi) = model.bounds();
        let rows: usize = targets
            .iter()
            .map(|t| if t.origin.is_some() { 6 } else { 3 })
            .sum();
        let n = self.cols.len();
        let mut cost = 0.0;
        for _ in 0..self.iterations {
            let poses = model.forward(q);
            let mut j = DMatrix::zeros(rows, n);
            let mut r = DVector::zeros(rows);
            cost = 0.0;
            let mut at = 0;
            for t in targets {
                let e = (t.rotation * poses.body[t.body].rotation.inverse()).scaled_axis();
                cost += e.norm_squared();
                let jw = model.angular_jacobian(&poses, t.body);
                for a in 0..3 {
                    r[at + a] = e[a];
                    for (c, &k) in self.cols.iter().enumerate() {
                        j[(at + a, c)] = jw[(a, k)];
                    }
                }
                at += 3;
                if let Some(p) = t.origin {
                    let dp = (p - poses.body[t.body].translation.vector) / POSITION_SCALE_M;
                    let jp = model.point_jacobian(&poses, t.body, &Vector3::zeros());
                    for a in 0..3 {
                        r[at + a] = dp[a];
                        for (c, &k) in self.cols.iter().enumerate() {
                            j[(at + a, c)] = jp[(a, k)] / POSITION_SCALE_M;
                        }
                    }
                    at += 3;
                }
            }
            let jt = j.transpose();
            let mut a = &jt * &j;
            for d in 0..n {
                a[(d, d)] += self.damping;
            }
            let Some(chol) = a.cholesky() else { break };
            let step = chol.solve(&(&jt * &r));
            for (c, &k) in self.cols.iter().enumerate() {
                q[k] = (q[k] + step[c]).clamp(lo[k], hi[k]);
            }
            if step.norm() < self.step_tol {
                break;
            }
        }
        cost
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testdata::bundled;
    use crate::tracking::with_extra_dofs;

    fn bodies(m: &Model) -> Vec<usize> {
        [
            "pelvis", "femur_r", "tibia_r", "calcn_r", "femur_l", "tibia_l", "calcn_l",
        ]
        .iter()
        .map(|n| m.body_id(n).unwrap())
        .collect()
    }

    /// A projected track of the bundled walk is finite in every sample (the rotation
    /// residual of a segment that already sits on its target is exactly zero).
    #[test]
    fn a_projected_track_is_finite() {
        use crate::imu::Configuration;
        use crate::tracking::pipeline::{simulate_and_track, ImuSetup};
        let mut s = ImuSetup::new(Configuration::Anterior, &crate::ik::IkSettings::default());
        s.tracker.project = true;
        let t = simulate_and_track(bundled(), &s, &[], 1).unwrap();
        let bad = t.q.iter().position(|q| q.iter().any(|v| !v.is_finite()));
        assert!(bad.is_none(), "first non-finite sample {bad:?}");
    }

    /// Without extra deviations the fit returns the tracked coordinates themselves; with
    /// a knee's extra axial rotation of 0.2 rad it spreads the inconsistency over the
    /// chain instead of leaving it all on the shank and foot: the worst segment and the
    /// sum of squared orientation errors both end lower than dropping the extra DoF.
    #[test]
    fn the_fit_is_exact_without_deviations_and_spreads_one() {
        let rigid = &bundled().reference.model;
        let (ext, added) = with_extra_dofs(rigid, false).unwrap();
        let nq = rigid.nq();
        // A tracked sample is within the ranges (the tracker clamps to them).
        let (lo, hi) = rigid.bounds();
        let q0: Vec<f64> = bundled().reference.ik.q_filtered[120]
            .iter()
            .enumerate()
            .map(|(k, v)| v.clamp(lo[k], hi[k]))
            .collect();
        let mut qe = q0.clone();
        qe.resize(ext.nq(), 0.0);
        let b = bodies(rigid);
        let free = vec![true; nq];
        let out = project(rigid, &ext, &b, &free, std::slice::from_ref(&qe));
        let dmax = out[0]
            .iter()
            .zip(&q0)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(dmax < 1e-9, "{dmax}");

        // knee_rotation_r (the second extra DoF) by 0.2 rad.
        let k = added[1];
        assert_eq!(ext.coords[k].name, "knee_rotation_r");
        qe[k] = 0.2;
        let target = ext.forward(&qe);
        let angle = |q: &[f64], b: usize| {
            let p = rigid.forward(q);
            (target.body[b].rotation * p.body[b].rotation.inverse()).angle()
        };
        let fitted = project(rigid, &ext, &b, &free, std::slice::from_ref(&qe));
        let worst = |q: &[f64]| b.iter().map(|&x| angle(q, x)).fold(0.0, f64::max);
        let squares = |q: &[f64]| b.iter().map(|&x| angle(q, x).powi(2)).sum::<f64>();
        let (worst_fit, worst_drop) = (worst(&fitted[0]), worst(&q0));
        assert!(worst_drop > 0.19, "{worst_drop}");
        assert!(
            worst_fit < 0.95 * worst_drop,
            "fit {worst_fit} drop {worst_drop}"
        );
        let (sq_fit, sq_drop) = (squares(&fitted[0]), squares(&q0));
        assert!(sq_fit < 0.7 * sq_drop, "fit {sq_fit} drop {sq_drop}");
        // The left leg is untouched.
        let hl = rigid.coord_id("hip_rotation_l").unwrap();
        assert!(
            (fitted[0][hl] - q0[hl]).abs() < 0.02,
            "{}",
            fitted[0][hl] - q0[hl]
        );
    }
}
