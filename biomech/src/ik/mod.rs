//! Marker-based inverse kinematics (thesis §2.3.1, §3.2.4): the reference kinematics.
//!
//! # Per-frame problem (eq. 2.23)
//! `q̂(t) = argmin_q Σ_m w_m ‖r_m^exp(t) − r_m(q)‖²` subject to `q_lo ≤ q ≤ q_hi`
//! (the MyoLeg joint ranges; eq. 2.3 as hard box constraints), with `r_m(q) = H_b(q)·p_m`
//! the model position of marker m fixed at `p_m` on body b, and `w_m = foot_weight` (3 by
//! default) for foot markers, 1 otherwise. Missing (NaN) markers drop out of that frame.
//!
//! Solver: projected Levenberg–Marquardt. With the residual `e = r^exp − r(q)`, the
//! analytic Jacobian `J = ∂r/∂q` ([`crate::model::Model::point_jacobian`]) and `W = diag(w)`, each step
//! solves `(JᵀWJ + λ diag(JᵀWJ) + λ ε I) δ = JᵀW e` over the free coordinates — those not
//! locked and not sitting on a bound with the gradient pushing outward — then projects
//! `q + δ` onto the box; a step is kept if the cost drops (λ ÷ 3), else λ × 4.
//! Warm start from the previous frame; the first frame starts from a Kabsch fit of the
//! pelvis markers. Convergence: ‖δ‖∞ < `step_tol` or relative cost decrease <
//! `cost_tol`.
//!
//! # Marker offsets (eq. 2.27, optional)
//! Alternation over the whole trial: IK of all frames with the offsets P fixed, then for
//! each marker the closed-form minimiser of Σ_t ‖r^exp(t) − H_b(q̂(t))·p‖², i.e.
//! `p = mean_t H_b(q̂(t))⁻¹ r^exp(t)`, constrained (Π(P)) to stay within
//! `max_offset_change` of its calibrated position; repeated `offset_iterations` times.
//!
//! # Output
//! q(t) with names, segment poses, per-marker residual distances, per-frame RMS
//! `√(Σ_m ‖e_m‖² / n_m)` (unweighted, metres), and q filtered with the same 5 Hz
//! 2nd-order zero-phase Butterworth used downstream ([`crate::numeric::filter::lowpass`]).
//! Angles are radians inside, degrees in CSV; translations metres.

pub mod compare;
pub mod reference;
pub mod registration;
pub mod settings;
pub mod solver;
#[cfg(test)]
mod tests;

pub use compare::*;
pub use reference::*;
pub use settings::*;
pub use solver::*;
