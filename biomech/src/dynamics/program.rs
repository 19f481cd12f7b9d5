//! The per-frame recruitment program's data (thesis eq. 2.43–2.45; the program itself is
//! documented in [`super::recruit`]): the contact and residual inputs, the frame's
//! problem, its solution, and the recruitment stage's settings.

use clarabel::solver::SolverStatus;
use nalgebra::{DMatrix, DVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::model::Jacobian;

/// Friction model of the contact points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrictionModel {
    /// Exact second-order cone ‖f_t‖ ≤ μ f_n.
    Cone,
    /// The linearised pyramid `|f_x|, |f_y| ≤ μ f_n` on the point's own friction
    /// components (each with its cost `|f/N|^p`, like the normal force).
    Pyramid,
    /// The thesis' five muscle-like actuators per point, as AnyBody implements them: one
    /// along the normal and four along `n̂ ± μ t̂_x`, `n̂ ± μ t̂_y`, each of strength N
    /// with cost `(f/N)^p` and `0 ≤ f ≤ N`; friction then always comes with its share of
    /// normal force (`|f_x| + |f_y| ≤ μ f_n`) and is cheap only where the point is loaded.
    Actuators,
}

/// Direction of actuator `k` of the five-actuator model ([`FrictionModel::Actuators`]) in
/// (t_x, t_y, n) world components (x, y, z): the normal, then `n̂ ± μ t̂_x`, `n̂ ± μ t̂_y`.
pub(super) fn actuator_direction(k: usize, mu: f64) -> Vector3<f64> {
    match k {
        0 => Vector3::new(0.0, 0.0, 1.0),
        1 => Vector3::new(mu, 0.0, 1.0),
        2 => Vector3::new(-mu, 0.0, 1.0),
        3 => Vector3::new(0.0, mu, 1.0),
        _ => Vector3::new(0.0, -mu, 1.0),
    }
}

/// Solver of the per-frame recruitment program.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RecruitmentSolver {
    /// The specialised interior-point method of [`super::native`] (same program, same
    /// optimum), Clarabel for any frame it does not solve to tolerance (infeasible first
    /// attempts included).
    #[default]
    Native,
    /// Clarabel for every frame.
    Clarabel,
}

/// Settings of the recruitment stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecruitSettings {
    /// Friction model of the contact points.
    pub friction_model: FrictionModel,
    /// Coulomb friction coefficient μ.
    pub friction_mu: f64,
    /// Exponent p of the objective Σ (f/N)^p: 2 or 3.
    pub exponent: u32,
    /// Native solver with Clarabel fallback, or Clarabel alone.
    pub solver: RecruitmentSolver,
    /// Cap every contact force at its point's strength (`f ≤ N`). `false` is AnyBody's
    /// `InverseDynamics.Criterion.UpperBoundOnOff = Off`, which its GRF prediction runs
    /// with: the strength weights the point's cost `(f/N)^p` but does not cap its force,
    /// so a point that is barely inside the contact window can still carry the load, at a
    /// price (module docs of [`super::contact`]).
    pub contact_upper_bound: bool,
}

impl Default for RecruitSettings {
    fn default() -> Self {
        RecruitSettings {
            friction_model: FrictionModel::Cone,
            friction_mu: 0.5,
            exponent: 3,
            solver: RecruitmentSolver::Native,
            contact_upper_bound: true,
        }
    }
}

/// Weight `W` of the squared normalised residuals (a "large cost": 10⁴ per (BW)²).
pub const RESIDUAL_WEIGHT: f64 = 1e4;

/// One active contact point of a frame.
#[derive(Debug, Clone)]
pub struct ContactInput {
    /// Strength `N_c` (N), > 0.
    pub strength: f64,
    /// 3×nq point Jacobian.
    pub jacobian: Jacobian,
    /// Structural non-zero columns of the Jacobian (the point's body chain, sorted).
    pub cols: Vec<usize>,
}

impl ContactInput {
    /// `dᵀ J_c[:, k]`: the generalized force on coordinate `k` per unit force along `d`.
    pub(super) fn along(&self, d: &Vector3<f64>, k: usize) -> f64 {
        d.x * self.jacobian[(0, k)] + d.y * self.jacobian[(1, k)] + d.z * self.jacobian[(2, k)]
    }
}

/// Pelvis residual actuator data.
#[derive(Debug, Clone)]
pub struct ResidualInput {
    /// Jacobian of the pelvis origin (3×nq).
    pub j_origin: Jacobian,
    /// Rotational Jacobian of the pelvis (3×nq).
    pub j_rot: Jacobian,
    /// Force scale (N): body weight.
    pub force_scale: f64,
    /// Moment scale (N·m): body weight × height.
    pub moment_scale: f64,
}

/// Problem data of one frame.
#[derive(Debug, Clone)]
pub struct FrameProblem<'a> {
    /// `d = M q̈ + h` (nq).
    pub d: &'a DVector<f64>,
    /// Moment arms, nm × nq.
    pub moment_arms: &'a DMatrix<f64>,
    /// Structural non-zero columns of each muscle's row of `R` (sorted; the coordinates
    /// of the bodies its path touches, pelvis excluded — module docs).
    pub muscle_cols: &'a [Vec<usize>],
    /// Muscle strengths F0 (N).
    pub f0: &'a [f64],
    /// Lumbar coordinate indices.
    pub lumbar: [usize; 3],
    /// Lumbar actuator strength N_L (N·m).
    pub lumbar_strength: f64,
    /// Active contact points.
    pub contacts: &'a [ContactInput],
    /// Residual actuators, if used.
    pub residual: Option<&'a ResidualInput>,
    pub friction: FrictionModel,
    pub mu: f64,
    /// 2 or 3.
    pub exponent: u32,
    /// Contact forces capped at their strength ([`RecruitSettings::contact_upper_bound`]).
    pub contact_upper_bound: bool,
}

/// Solver outcome of one program.
#[derive(Debug, Clone, PartialEq)]
pub struct RecruitSolution {
    pub status: SolverStatus,
    pub iterations: u32,
    /// Wall time of setup + solve (s).
    pub time_s: f64,
    /// Muscle forces (N).
    pub muscle_force: Vec<f64>,
    /// Lumbar torques (N·m).
    pub lumbar_torque: [f64; 3],
    /// Contact forces (N, lab frame), one per active contact.
    pub contact_force: Vec<Vector3<f64>>,
    /// Residual force (N) and moment (N·m); zero without residuals.
    pub residual_force: Vector3<f64>,
    pub residual_moment: Vector3<f64>,
    /// Objective value (without the constant of the epigraph form).
    pub objective: f64,
    /// `‖C f − d‖_∞` (N or N·m per coordinate).
    pub eom_residual: f64,
}

impl RecruitSolution {
    /// The outcome of a program proved infeasible without solving it
    /// ([`super::certificate`]), after `time_s` seconds.
    pub fn certified_infeasible(time_s: f64) -> Self {
        RecruitSolution {
            status: SolverStatus::PrimalInfeasible,
            iterations: 0,
            time_s,
            muscle_force: Vec::new(),
            lumbar_torque: [0.0; 3],
            contact_force: Vec::new(),
            residual_force: Vector3::zeros(),
            residual_moment: Vector3::zeros(),
            objective: f64::INFINITY,
            eom_residual: f64::INFINITY,
        }
    }

    /// Solved to full or reduced accuracy.
    pub fn ok(&self) -> bool {
        matches!(
            self.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        )
    }
}
