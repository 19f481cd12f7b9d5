//! Inverse dynamics with GRF prediction and muscle recruitment (thesis §2.4–2.5,
//! §3.1.2, §3.2.3; Fluit 2014, Skals 2016). Pure functions, no I/O.
//!
//! # Pipeline per frame
//! 1. **Kinematics** ([`crate::numeric::spline`]): every generalized coordinate of the sampled (already
//!    filtered) `q(t)` is interpolated by a not-a-knot cubic spline; `q̇`, `q̈` are its
//!    analytic derivatives (no finite differences of samples).
//! 2. **Equations of motion** ([`inverse`]): `M(q) q̈ + h(q, q̇) = τ` (eq. 2.40) assembled
//!    from the per-body Newton–Euler equations at the CoM (eq. 2.34) with the analytic
//!    body Jacobians (eq. 2.37–2.39) and analytic `J̇q̇` terms; `h` includes gravity.
//! 3. **Contact model** ([`contact`]): 25 points under each foot with strength
//!    `N = s_bw·BW·w_z(z)·w_v(‖v‖)` (eq. 3.1–3.4).
//! 4. **Recruitment** ([`recruit`]): one Clarabel conic program (eq. 2.44, `C f = d`) over
//!    muscle forces, 3 lumbar torques and the contact forces, with all `nq` rows of the
//!    equations of motion — the six pelvis rows are what makes the ground reaction a
//!    prediction. Objective `Σ (f/N)^p`, p = 3 (power cones) or 2; friction as the exact
//!    cone or the thesis' pyramid. A frame that is not solvable without them (e.g. a flight
//!    phase, or the model in the air) is solved again with six pelvis residual actuators at
//!    a large cost ([`recruit::RESIDUAL_WEIGHT`]); their force and moment are reported in
//!    every [`FrameResult`], never hidden.
//! 5. **Joint reactions** ([`reactions`], optional): a Newton–Euler pass (eq. 2.34) with
//!    muscle, contact and lumbar loads applied to the segments.
//!
//! Entry points: [`solve_trial`] (a sampled trajectory → [`DynamicsResult`]) and
//! [`FrameSolver::solve_state`] (one state; keeps the Clarabel solvers for reuse).
//! [`validate::compare`] gives the thesis' r / e_R table against measured plates.
//!
//! Measured figures (validation r / e_R, frames/s) are not kept here: they drift with
//! every change. The README and a study's report carry them, with the command that
//! measured them (`bench_dynamics` for speed).
//!
//! # Lumbar actuators
//! Three ideal torque actuators on the lumbar coordinates with strength
//! `N_L = 1 BW·m` ([`LUMBAR_STRENGTH_BW_M`]). No MyoLeg muscle crosses the lumbar joint and
//! no contact point is on the HAT, so the three lumbar rows of the equations of motion
//! determine the lumbar torques uniquely (`τ_L = d_L`); `N_L` only normalises their term in
//! the objective and is not a bound (peak lumbar moments in gait are ≈ 0.1 BW·m, so a
//! bound of 1 BW·m would never be active anyway).
//!
//! # Output conventions
//! Per foot, in the **ankle-projected frame**: origin `O` = ankle joint centre (talus
//! origin) projected onto the ground plane z = 0; `x` = direction of progression (the
//! horizontal pelvis displacement over the trial; the pelvis heading if it moved less
//! than 0.2 m), `z` up, `y = z × x` (to the subject's left). Forces are the reaction on
//! the foot divided by body weight `BW = m g`; moments are about `O` divided by
//! `BW · height`; the CoP is where the horizontal moment vanishes on the ground plane,
//! `CoP = O + (−M_y/F_z, M_x/F_z)` (NaN when `F_z < 1 %` BW). Lab frame: z up, ground at
//! z = 0 (the trial's ground-plane correction is applied upstream).

pub mod arms;
pub mod balance;
pub mod certificate;
pub mod contact;
pub mod inverse;
pub mod linalg;
pub mod native;
pub mod program;
pub mod reactions;
pub mod recruit;
pub mod validate;

#[cfg(test)]
mod tests;

use nalgebra::{DVector, Vector3};
use serde::Serialize;

use crate::model::{Model, Poses};
use crate::muscle::MuscleSet;
use crate::numeric::spline::{State, TrajectorySpline};
pub use contact::ContactSettings;
use contact::{ContactSet, Foot};
use inverse::GRAVITY;
pub use program::{FrictionModel, RecruitSettings, RecruitmentSolver};
use recruit::{ContactInput, FrameProblem, RecruitSolution, Recruiter, ResidualInput};

/// Lumbar torque actuator strength in BW·m (module docs).
pub const LUMBAR_STRENGTH_BW_M: f64 = 1.0;

/// Subject scale used for strengths and normalisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SubjectScale {
    /// Body mass (kg); the model's segment masses should sum to it.
    pub mass_kg: f64,
    /// Body height (m).
    pub height_m: f64,
}

impl SubjectScale {
    /// Body weight `m g` (N).
    pub fn body_weight(&self) -> f64 {
        self.mass_kg * GRAVITY
    }

    /// The model's total mass with the given height.
    pub fn of_model(model: &Model, height_m: f64) -> Self {
        SubjectScale {
            mass_kg: model.total_mass(),
            height_m,
        }
    }
}

/// Solver outcome of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum SolveStatus {
    Solved,
    AlmostSolved,
    PrimalInfeasible,
    DualInfeasible,
    MaxIterations,
    NumericalError,
    Other,
}

impl From<clarabel::solver::SolverStatus> for SolveStatus {
    fn from(s: clarabel::solver::SolverStatus) -> Self {
        use clarabel::solver::SolverStatus as S;
        match s {
            S::Solved => SolveStatus::Solved,
            S::AlmostSolved => SolveStatus::AlmostSolved,
            S::PrimalInfeasible | S::AlmostPrimalInfeasible => SolveStatus::PrimalInfeasible,
            S::DualInfeasible | S::AlmostDualInfeasible => SolveStatus::DualInfeasible,
            S::MaxIterations | S::MaxTime => SolveStatus::MaxIterations,
            S::NumericalError | S::InsufficientProgress => SolveStatus::NumericalError,
            _ => SolveStatus::Other,
        }
    }
}

impl SolveStatus {
    /// A usable solution.
    pub fn ok(self) -> bool {
        matches!(self, SolveStatus::Solved | SolveStatus::AlmostSolved)
    }
}

/// Solver bookkeeping of a frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SolverInfo {
    /// Status of the final attempt.
    pub status: SolveStatus,
    /// Status of the first attempt (without residual actuators).
    pub first_status: SolveStatus,
    /// Interior-point iterations, summed over attempts.
    pub iterations: u32,
    /// Wall time of the solver calls (s).
    pub time_s: f64,
    /// 1 = solved without residuals, 2 = retried with residual actuators.
    pub attempts: u32,
}

/// Ground reaction of one foot in one frame (module docs for the frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FootResult {
    /// GRF (x, y, z) in the ankle-projected frame, / BW.
    pub force: [f64; 3],
    /// GRM about the ankle-projected origin (x, y, z), / (BW · height).
    pub moment: [f64; 3],
    /// CoP (x, y) relative to the origin in the ankle-projected frame (m); NaN if unloaded.
    pub cop: [f64; 2],
    /// CoP in the lab frame (m); NaN if unloaded.
    pub cop_world: [f64; 3],
    /// Ankle-projected origin in the lab frame (m).
    pub origin_world: [f64; 3],
    /// GRF in the lab frame (N).
    pub force_world_n: [f64; 3],
    /// Contact points with non-zero strength.
    pub active_points: usize,
}

/// Results of one frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameResult {
    /// Sample index.
    pub frame: usize,
    /// Time (s) from the first sample.
    pub time_s: f64,
    /// Right, left.
    pub feet: [FootResult; 2],
    /// Muscle activations f / F0, muscle order.
    pub activation: Vec<f64>,
    /// Lumbar torques (extension, bending, rotation), N·m.
    pub lumbar_torque_nm: [f64; 3],
    /// Pelvis residual force (N, lab frame); zero unless `attempts == 2`.
    pub residual_force_n: [f64; 3],
    /// Pelvis residual moment (N·m, lab frame).
    pub residual_moment_nm: [f64; 3],
    /// `‖C f − (M q̈ + h)‖_∞ / max(‖M q̈ + h‖_∞, BW·1 m)`.
    pub eom_residual_rel: f64,
    /// Objective value `Σ (f/N)^p (+ W Σ ρ²)`.
    pub objective: f64,
    pub solver: SolverInfo,
    /// Force of every active contact point.
    pub contacts: Vec<ContactForce>,
    /// Joint reactions (Newton–Euler pass, [`reactions`]) when requested
    /// ([`FrameSolver::compute_reactions`]), indexed like the model's bodies.
    pub reactions: Option<Vec<reactions::JointReaction>>,
}

impl FrameResult {
    /// Solved without pelvis residual actuators: the contact forces alone balance the
    /// equations of motion.
    pub fn residual_free(&self) -> bool {
        self.solver.status.ok()
            && self
                .residual_force_n
                .iter()
                .chain(&self.residual_moment_nm)
                .all(|v| *v == 0.0)
    }
}

/// Force at one active contact point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ContactForce {
    /// Index into [`ContactSet::points`].
    pub point: usize,
    /// World position (m).
    pub position: [f64; 3],
    /// Strength N (N).
    pub strength: f64,
    /// Force on the foot (N, lab frame).
    pub force: [f64; 3],
}

/// Results of a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DynamicsResult {
    pub frames: Vec<FrameResult>,
    /// Unit progression direction (lab frame, horizontal).
    pub progression: [f64; 3],
    /// Body weight (N) and height (m) used for normalisation.
    pub body_weight_n: f64,
    pub height_m: f64,
    /// Muscle names in activation order.
    pub muscle_names: Vec<String>,
    /// Frames that needed residual actuators.
    pub frames_with_residuals: usize,
    /// Frames whose final status is not solved.
    pub frames_failed: usize,
    /// Total solver wall time (s).
    pub solver_time_s: f64,
    /// Frames whose program reused the previous frame's structure.
    pub structure_reused: usize,
    /// Programs (first attempts and residual retries) solved by the native solver, and
    /// those it handed to Clarabel (setting `recruitment_solver`).
    pub native_solved: usize,
    pub native_fallbacks: usize,
    /// Frames whose first program (without residuals) was proved infeasible from its root
    /// rows and not solved ([`certificate`]).
    pub certified_infeasible: usize,
}

/// Settings of the dynamics stage: the contact model and the recruitment.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DynamicsSettings {
    pub contact: ContactSettings,
    pub recruit: RecruitSettings,
}

impl DynamicsSettings {
    /// The default contact model with this friction model and recruitment exponent.
    pub fn recruitment(friction_model: FrictionModel, exponent: u32) -> Self {
        DynamicsSettings {
            recruit: RecruitSettings {
                friction_model,
                exponent,
                ..RecruitSettings::default()
            },
            ..DynamicsSettings::default()
        }
    }
}

/// Everything constant over a trial, plus the reusable solver.
#[derive(Debug)]
pub struct FrameSolver<'a> {
    pub model: &'a Model,
    pub muscles: &'a MuscleSet,
    pub contacts: ContactSet,
    pub settings: DynamicsSettings,
    pub subject: SubjectScale,
    f0: Vec<f64>,
    muscle_cols: Vec<Vec<usize>>,
    contact_cols: Vec<Vec<usize>>,
    lumbar: [usize; 3],
    pelvis: usize,
    recruiter: Recruiter,
    /// Also run the Newton–Euler joint-reaction pass per frame (off by default).
    pub compute_reactions: bool,
    /// Arm segments moved by their markers ([`arms`]): their loads on the HAT, per frame
    /// index as passed to [`FrameSolver::solve_state`]. `model` must then be the model
    /// without those arms in its HAT ([`arms::model_without_arms`]).
    pub arm_loads: Option<arms::ArmLoads>,
}

impl<'a> FrameSolver<'a> {
    /// Set up for a model, its muscles, a subject and settings.
    pub fn new(
        model: &'a Model,
        muscles: &'a MuscleSet,
        subject: SubjectScale,
        settings: &DynamicsSettings,
    ) -> crate::model::Result<Self> {
        let contacts = ContactSet::myoleg(model, settings.contact.points_per_foot)?;
        let lumbar = [
            model.coord_id("lumbar_extension")?,
            model.coord_id("lumbar_bending")?,
            model.coord_id("lumbar_rotation")?,
        ];
        let pelvis_coords = inverse::chain_columns(model, model.body_id("pelvis")?);
        let muscle_cols = muscles
            .muscles()
            .iter()
            .map(|m| {
                let mut cols: Vec<usize> = Vec::new();
                for e in &muscles.tendons()[m.tendon].elements {
                    let body = match e {
                        crate::muscle::PathElement::Site(i) => Some(model.sites[*i].body),
                        crate::muscle::PathElement::Geom { geom, .. } => {
                            Some(model.wrap_geoms[*geom].body)
                        }
                        crate::muscle::PathElement::Pulley { .. } => None,
                    };
                    if let Some(b) = body {
                        cols.extend(inverse::chain_columns(model, b));
                    }
                }
                cols.retain(|c| !pelvis_coords.contains(c));
                cols.sort_unstable();
                cols.dedup();
                cols
            })
            .collect();
        let contact_cols = contacts
            .points
            .iter()
            .map(|c| inverse::chain_columns(model, c.body))
            .collect();
        // The certificates' scales: 1/BW on slides, 1/(BW·height) on hinges.
        let scale = |k: usize| match model.coords[k].kind {
            crate::model::JointKind::Slide => 1.0 / subject.body_weight(),
            crate::model::JointKind::Hinge => 1.0 / (subject.body_weight() * subject.height_m),
        };
        let root = pelvis_coords.iter().map(|&k| (k, scale(k))).collect();
        let scales = (0..model.nq()).map(scale).collect();
        Ok(FrameSolver {
            model,
            muscles,
            muscle_cols,
            contact_cols,
            contacts,
            settings: *settings,
            subject,
            f0: muscles.f0(),
            lumbar,
            pelvis: model.body_id("pelvis")?,
            recruiter: {
                let mut r =
                    Recruiter::with_native(settings.recruit.solver == RecruitmentSolver::Native);
                r.root = root;
                r.scales = scales;
                r
            },
            compute_reactions: false,
            arm_loads: None,
        })
    }

    /// Frames that reused the solver structure so far.
    pub fn structure_reused(&self) -> usize {
        self.recruiter.reused
    }

    /// Programs solved by the native solver so far, and those handed to Clarabel.
    pub fn native_counts(&self) -> (usize, usize) {
        (
            self.recruiter.native_solved,
            self.recruiter.native_fallbacks,
        )
    }

    /// Frames whose first program was proved infeasible without a solver ([`certificate`]).
    pub fn certified_infeasible(&self) -> usize {
        self.recruiter.certified_infeasible
    }

    /// Solve one state. `progression` is the unit x axis of the output frame.
    pub fn solve_state(
        &mut self,
        frame: usize,
        time_s: f64,
        state: &State,
        progression: &Vector3<f64>,
    ) -> FrameResult {
        let model = self.model;
        let bw = self.subject.body_weight();
        let poses = model.forward(&state.q);
        let eom = inverse::equations_of_motion(model, &poses, &state.q, &state.qd);
        let mut d = &eom.mass * DVector::from_column_slice(&state.qdd) + &eom.bias;
        if let Some(arms) = &self.arm_loads {
            d += arms.generalized_force(model, &poses, frame);
        }
        let (_, arms) = self
            .muscles
            .lengths_and_moment_arms(model, &poses, &state.q);
        let states = contact::point_states(
            model,
            &self.contacts,
            &poses,
            &eom.motion,
            bw,
            &self.settings.contact,
        );
        let mut active = Vec::new();
        let mut inputs = Vec::new();
        for (i, s) in states.iter().enumerate() {
            if s.strength > 1e-9 * bw {
                let c = &self.contacts.points[i];
                active.push(i);
                inputs.push(ContactInput {
                    strength: s.strength,
                    jacobian: model.point_jacobian(&poses, c.body, &c.local),
                    cols: self.contact_cols[i].clone(),
                });
            }
        }
        let mut pr = FrameProblem {
            d: &d,
            moment_arms: &arms,
            muscle_cols: &self.muscle_cols,
            f0: &self.f0,
            lumbar: self.lumbar,
            lumbar_strength: LUMBAR_STRENGTH_BW_M * bw,
            contacts: &inputs,
            residual: None,
            friction: self.settings.recruit.friction_model,
            mu: self.settings.recruit.friction_mu,
            exponent: self.settings.recruit.exponent,
            contact_upper_bound: self.settings.recruit.contact_upper_bound,
        };
        let first = self.recruiter.solve(&pr);
        let first_status = SolveStatus::from(first.status);
        let mut iterations = first.iterations;
        let mut time = first.time_s;
        let res = ResidualInput {
            j_origin: model.point_jacobian(&poses, self.pelvis, &Vector3::zeros()),
            j_rot: inverse::rotational_jacobian(model, &poses, self.pelvis),
            force_scale: bw,
            moment_scale: bw * self.subject.height_m,
        };
        let (sol, attempts) = if first.ok() {
            (first, 1)
        } else {
            pr.residual = Some(&res);
            let second = self.recruiter.solve(&pr);
            iterations += second.iterations;
            time += second.time_s;
            (second, 2)
        };
        // Equation-of-motion residual from the physical forces (independent of the
        // program's sparse storage): τ = Rᵀf + Σ J_cᵀ f_c + S_Lᵀ τ_L + J_oᵀ F_r + J_ωᵀ M_r.
        let mut tau = arms.transpose() * DVector::from_column_slice(&sol.muscle_force);
        for (inp, f) in inputs.iter().zip(&sol.contact_force) {
            tau += inp.jacobian.transpose() * f;
        }
        for (k, &c) in self.lumbar.iter().enumerate() {
            tau[c] += sol.lumbar_torque[k];
        }
        tau += res.j_origin.transpose() * sol.residual_force
            + res.j_rot.transpose() * sol.residual_moment;
        let eom_abs = (&tau - &d).amax();
        let feet = Foot::BOTH
            .map(|foot| self.foot_result(foot, &poses, &active, &states, &sol, progression));
        let scale = d.amax().max(bw);
        let contacts: Vec<ContactForce> = active
            .iter()
            .zip(&sol.contact_force)
            .map(|(&i, f)| ContactForce {
                point: i,
                position: states[i].position.into(),
                strength: states[i].strength,
                force: (*f).into(),
            })
            .collect();
        let reactions = self.compute_reactions.then(|| {
            let loads: Vec<reactions::PointLoad> = contacts
                .iter()
                .map(|c| reactions::PointLoad {
                    body: self.contacts.points[c.point].body,
                    position: Vector3::from(c.position),
                    force: Vector3::from(c.force),
                })
                .collect();
            // The prescribed arms push on the HAT with −F at their CoM and −M.
            let wrenches: Vec<(reactions::PointLoad, Vector3<f64>)> = match &self.arm_loads {
                Some(a) => a
                    .frames
                    .get(frame)
                    .into_iter()
                    .flatten()
                    .map(|l| {
                        (
                            reactions::PointLoad {
                                body: a.hat,
                                position: l.com,
                                force: -l.force,
                            },
                            -l.moment,
                        )
                    })
                    .collect(),
                None => Vec::new(),
            };
            reactions::joint_reactions(
                model,
                self.muscles,
                &reactions::ReactionInput {
                    poses: &poses,
                    motion: &eom.motion,
                    qdd: &state.qdd,
                    muscle_force: &sol.muscle_force,
                    contacts: &loads,
                    wrenches: &wrenches,
                    lumbar_torque: sol.lumbar_torque,
                    lumbar: self.lumbar,
                },
            )
        });
        FrameResult {
            frame,
            time_s,
            feet,
            activation: sol
                .muscle_force
                .iter()
                .zip(&self.f0)
                .map(|(f, f0)| f / f0)
                .collect(),
            lumbar_torque_nm: sol.lumbar_torque,
            residual_force_n: sol.residual_force.into(),
            residual_moment_nm: sol.residual_moment.into(),
            eom_residual_rel: eom_abs / scale,
            objective: sol.objective,
            solver: SolverInfo {
                status: SolveStatus::from(sol.status),
                first_status,
                iterations,
                time_s: time,
                attempts,
            },
            contacts,
            reactions,
        }
    }

    fn foot_result(
        &self,
        foot: Foot,
        poses: &Poses,
        active: &[usize],
        states: &[contact::PointState],
        sol: &RecruitSolution,
        ex: &Vector3<f64>,
    ) -> FootResult {
        let talus = self.contacts.talus[foot.index()];
        let ankle = poses.body[talus].translation.vector;
        let origin = Vector3::new(ankle.x, ankle.y, 0.0);
        let mut f = Vector3::zeros();
        let mut m = Vector3::zeros();
        let mut n = 0;
        for (k, &i) in active.iter().enumerate() {
            if self.contacts.points[i].foot != foot {
                continue;
            }
            n += 1;
            let fc = sol
                .contact_force
                .get(k)
                .copied()
                .unwrap_or_else(Vector3::zeros);
            f += fc;
            m += (states[i].position - origin).cross(&fc);
        }
        foot_frame_output(
            &f,
            &m,
            &origin,
            ex,
            self.subject.body_weight(),
            self.subject.height_m,
            n,
        )
    }
}

/// Express a world force `f` (N) and moment `m` about `origin` (N·m) in the
/// ankle-projected frame with progression `ex` (module docs).
pub fn foot_frame_output(
    f: &Vector3<f64>,
    m: &Vector3<f64>,
    origin: &Vector3<f64>,
    ex: &Vector3<f64>,
    bw: f64,
    height: f64,
    active_points: usize,
) -> FootResult {
    let ez = Vector3::z();
    let ey = ez.cross(ex);
    let fl = [f.dot(ex), f.dot(&ey), f.z];
    let ml = [m.dot(ex), m.dot(&ey), m.z];
    let (cop, cop_world) = if fl[2] > 0.01 * bw {
        let cx = -ml[1] / fl[2];
        let cy = ml[0] / fl[2];
        let w = origin + ex * cx + ey * cy;
        ([cx, cy], [w.x, w.y, w.z])
    } else {
        ([f64::NAN; 2], [f64::NAN; 3])
    };
    FootResult {
        force: fl.map(|v| v / bw),
        moment: ml.map(|v| v / (bw * height)),
        cop,
        cop_world,
        origin_world: [origin.x, origin.y, origin.z],
        force_world_n: [f.x, f.y, f.z],
        active_points,
    }
}

/// A symmetric standing pose of `model` with both soles flat on the ground z = 0: all
/// coordinates 0 except pelvis height, ankle, subtalar and hip adduction, found by
/// Gauss–Newton on the heights of the 25-point sole grids (used by tests and the
/// benchmark as the "static stance" fixture).
pub fn standing_pose(model: &Model) -> crate::model::Result<Vec<f64>> {
    let set = ContactSet::myoleg(model, 25)?;
    let mut q = vec![0.0; model.nq()];
    let names = [
        "pelvis_tz",
        "ankle_angle_r",
        "subtalar_angle_r",
        "ankle_angle_l",
        "subtalar_angle_l",
        "hip_adduction_r",
        "hip_adduction_l",
    ];
    let ids = names
        .iter()
        .map(|n| model.coord_id(n))
        .collect::<crate::model::Result<Vec<usize>>>()?;
    q[ids[0]] = 0.95;
    let heights = |q: &[f64]| -> Vec<f64> {
        let p = model.forward(q);
        (0..set.points.len())
            .map(|i| set.world(model, &p, i).z)
            .collect()
    };
    for _ in 0..20 {
        let r = heights(&q);
        let mut j = nalgebra::DMatrix::zeros(r.len(), ids.len());
        for (c, &k) in ids.iter().enumerate() {
            let mut qp = q.clone();
            qp[k] += 1e-7;
            let rp = heights(&qp);
            for i in 0..r.len() {
                j[(i, c)] = (rp[i] - r[i]) / 1e-7;
            }
        }
        let rv = DVector::from_vec(r);
        let jtj = j.transpose() * &j + nalgebra::DMatrix::identity(ids.len(), ids.len()) * 1e-9;
        let Some(ch) = jtj.cholesky() else { break };
        let dx = ch.solve(&(j.transpose() * rv));
        for (c, &k) in ids.iter().enumerate() {
            q[k] -= dx[c];
        }
    }
    Ok(q)
}

/// Progression direction: horizontal pelvis displacement over the samples, or the pelvis
/// heading in the middle sample if it moved less than 0.2 m.
pub fn progression_direction(model: &Model, q_samples: &[Vec<f64>]) -> Vector3<f64> {
    let (tx, ty) = (
        model.coord_id("pelvis_tx").unwrap_or(0),
        model.coord_id("pelvis_ty").unwrap_or(1),
    );
    let first = &q_samples[0];
    let last = &q_samples[q_samples.len() - 1];
    let d = Vector3::new(last[tx] - first[tx], last[ty] - first[ty], 0.0);
    if d.norm() >= 0.2 {
        return d.normalize();
    }
    let mid = &q_samples[q_samples.len() / 2];
    let poses = model.forward(mid);
    let h = poses.body[0].rotation * Vector3::x();
    let h = Vector3::new(h.x, h.y, 0.0);
    if h.norm() > 1e-6 {
        h.normalize()
    } else {
        Vector3::x()
    }
}

/// Inverse dynamics with GRF prediction for a sampled trajectory `q_samples[frame][coord]`
/// (filtered, at `rate_hz`). Every frame is solved; numeric outcomes (residual
/// actuators needed, solver failure) are data in the result.
pub fn solve_trial(
    model: &Model,
    muscles: &MuscleSet,
    q_samples: &[Vec<f64>],
    rate_hz: f64,
    subject: SubjectScale,
    settings: &DynamicsSettings,
) -> crate::model::Result<DynamicsResult> {
    solve_trial_with_arms(model, muscles, q_samples, rate_hz, subject, settings, None)
}

/// [`solve_trial`] with arm segments moved by their markers: `model` is the model
/// without them in the HAT ([`arms::model_without_arms`]), `arms` their loads per frame
/// (same frames as `q_samples`).
pub fn solve_trial_with_arms(
    model: &Model,
    muscles: &MuscleSet,
    q_samples: &[Vec<f64>],
    rate_hz: f64,
    subject: SubjectScale,
    settings: &DynamicsSettings,
    arms: Option<&arms::ArmLoads>,
) -> crate::model::Result<DynamicsResult> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(crate::model::ModelError::Input(format!(
            "dynamics needs a sampling rate > 0, got {rate_hz}"
        )));
    }
    if q_samples.is_empty() || q_samples.iter().any(|q| q.len() != model.nq()) {
        return Err(crate::model::ModelError::Input(format!(
            "dynamics needs ≥ 1 sample of {} coordinates",
            model.nq()
        )));
    }
    let spline = TrajectorySpline::new(q_samples, rate_hz);
    let ex = progression_direction(model, q_samples);
    let mut fs = FrameSolver::new(model, muscles, subject, settings)?;
    if let Some(a) = arms {
        if a.frames.len() != q_samples.len() {
            return Err(crate::model::ModelError::Input(format!(
                "arm loads for {} frames, kinematics for {}",
                a.frames.len(),
                q_samples.len()
            )));
        }
        fs.arm_loads = Some(a.clone());
    }
    let frames: Vec<FrameResult> = (0..q_samples.len())
        .map(|i| {
            let s = spline.state(i);
            fs.solve_state(i, i as f64 / rate_hz, &s, &ex)
        })
        .collect();
    let (native_solved, native_fallbacks) = fs.native_counts();
    Ok(DynamicsResult {
        frames_with_residuals: frames.iter().filter(|f| f.solver.attempts > 1).count(),
        frames_failed: frames.iter().filter(|f| !f.solver.status.ok()).count(),
        solver_time_s: frames.iter().map(|f| f.solver.time_s).sum(),
        structure_reused: fs.structure_reused(),
        native_solved,
        native_fallbacks,
        certified_infeasible: fs.certified_infeasible(),
        frames,
        progression: [ex.x, ex.y, ex.z],
        body_weight_n: subject.body_weight(),
        height_m: subject.height_m,
        muscle_names: muscles.muscles().iter().map(|m| m.name.clone()).collect(),
    })
}
