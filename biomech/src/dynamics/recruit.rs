//! Muscle recruitment with GRF prediction as one conic program per frame (thesis eq.
//! 2.43–2.45 with the contact actuators of §3.1.2), solved by Clarabel.
//!
//! # Unknowns (all normalised by their strength, so every variable is O(1))
//! - `a_m = f_m / F0_m`, `0 ≤ a_m ≤ 1` (muscle tensions, `nm`);
//! - `u_l = τ_l / N_L` (3 ideal lumbar torque actuators, free sign);
//! - per active contact point `c` with strength `N_c > 0`: `(n_c, x_c, y_c)` with force
//!   `f_c = N_c (x_c, y_c, n_c)` in the lab frame (ground plane z = 0), `n_c ≤ 1` (the cap
//!   is left out with `contact_upper_bound` off, AnyBody's `UpperBoundOnOff = Off`), and
//!   friction either the exact cone `‖(x_c, y_c)‖ ≤ μ n_c` (second-order cone) or the
//!   thesis' linearisation `|x_c| ≤ μ n_c`, `|y_c| ≤ μ n_c` (4 half-spaces, §3.1.2; it
//!   slightly over-allows friction, figure 3.2b);
//! - or, with the five-actuator model (`friction_model = "actuators"`, the thesis'
//!   §3.1.2 "five muscle-like actuators" as AnyBody implements them): per point
//!   `a_0 … a_4 ∈ [0, 1]` (`≥ 0` only without the cap) with force `N_c Σ_k a_k d_k`, `d_0 = ẑ`, `d_{1,2} = ẑ ± μ x̂`,
//!   `d_{3,4} = ẑ ± μ ŷ` — friction within `|f_x| + |f_y| ≤ μ f_n`, the normal force up
//!   to `5 N_c`, each actuator in the objective like a muscle (and solved by the native
//!   solver as extra muscles);
//! - optionally residual actuators on the pelvis: a force `BW·ρ_F` at the pelvis origin
//!   and a moment `BW·L·ρ_M` (L = body height), both lab frame.
//!
//! # Equalities (eq. 2.44, `C f = d` with `d = M q̈ + h`, all nq rows, pelvis included)
//! `Σ_m F0_m R_mᵀ a_m + N_L S_Lᵀ u + Σ_c N_c J_cᵀ (x_c, y_c, n_c) + [J_oᵀ BW ρ_F + J_ωᵀ BW L ρ_M] = M q̈ + h`,
//! with `R` the moment-arm matrix (`R = −∂l/∂q`), `S_L` the lumbar coordinate selector and
//! `J_c` the contact point Jacobian.
//!
//! # Objective (eq. 2.45 extended to the actuators)
//! `G = Σ_m a_m^p + Σ_l |u_l|^p + Σ_c (n_c^p + |x_c|^p + |y_c|^p) + W Σ (ρ_F² + ρ_M²)`,
//! `p = 3`: epigraph variables `t_k ≥ |z_k|³` as power cones `(t_k, 1, z_k) ∈ K_pow(1/3)`
//! (Clarabel: `x^α y^{1−α} ≥ |z|`), objective `Σ t_k`; `p = 2`: a diagonal quadratic.
//! The residual term is always quadratic with `W` = [`RESIDUAL_WEIGHT`].
//! Clarabel form: `min ½xᵀPx + qᵀx` s.t. `b − Ax ∈ K` with
//! `K = {0}^{nq} × R₊^k × (SOC₃)^{n_c} × (K_pow)^{n_t}` (cones in this order).
//!
//! # Structure reuse
//! The sparsity pattern depends only on the *shape* (which contact points are active,
//! residuals on/off, friction model, exponent): muscle and contact columns store their
//! structural entries (explicit zeros kept). [`Recruiter`] keeps the last few solvers and,
//! for a matching shape and pattern, overwrites `P`, `q`, `A`, `b` in place (`update_*`, presolve off,
//! structural zeros kept) instead of building a new one — no new allocation or symbolic
//! analysis of the KKT system.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, Vector3};

use super::native::{NativeFailure, NativeSolver};
use super::program::actuator_direction;
pub use super::program::{
    ContactInput, FrameProblem, FrictionModel, RecruitSettings, RecruitSolution, RecruitmentSolver,
    ResidualInput, RESIDUAL_WEIGHT,
};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Shape {
    nq: usize,
    nm: usize,
    nc: usize,
    residual: bool,
    friction: FrictionModel,
    exponent: u32,
    contact_upper_bound: bool,
}

/// Variable layout of a shape.
struct Layout {
    nm: usize,
    lumbar0: usize,
    contact0: usize,
    residual0: usize,
    t0: usize,
    /// Number of objective "actuator" components (muscles, lumbar, contact).
    n_act: usize,
    n: usize,
}

impl Shape {
    /// The shape of a frame program.
    fn of(pr: &FrameProblem) -> Self {
        Shape {
            nq: pr.d.len(),
            nm: pr.f0.len(),
            nc: pr.contacts.len(),
            residual: pr.residual.is_some(),
            friction: pr.friction,
            exponent: pr.exponent,
            contact_upper_bound: pr.contact_upper_bound,
        }
    }

    fn layout(&self) -> Layout {
        let lumbar0 = self.nm;
        let contact0 = lumbar0 + 3;
        let per = per_contact(self.friction);
        let residual0 = contact0 + per * self.nc;
        let t0 = residual0 + if self.residual { 6 } else { 0 };
        let n_act = self.nm + 3 + per * self.nc;
        let n = t0 + if self.exponent == 3 { n_act } else { 0 };
        Layout {
            nm: self.nm,
            lumbar0,
            contact0,
            residual0,
            t0,
            n_act,
            n,
        }
    }
}

/// Variables per contact point: `(n, x, y)`, or the five actuators `a_0 … a_4`.
fn per_contact(friction: FrictionModel) -> usize {
    match friction {
        FrictionModel::Actuators => 5,
        FrictionModel::Cone | FrictionModel::Pyramid => 3,
    }
}

struct Built {
    p: CscMatrix<f64>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

/// Build the Clarabel data of a frame (module docs).
fn build(pr: &FrameProblem, shape: &Shape) -> Built {
    let l = shape.layout();
    let nq = shape.nq;
    let mu = pr.mu;
    // Column lists: per variable, (row, value), rows ascending.
    let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); l.n];
    // Block 1: equalities, rows 0..nq.
    // Muscles: only the structural columns are stored (explicit zeros kept), so the
    // pattern is the same in every frame. The six pelvis columns of R are exactly zero in
    // exact arithmetic (a muscle's length is invariant to a rigid motion of the whole
    // body; O(1e-17) after rounding) and are not part of the pattern.
    for (m, col) in cols.iter_mut().enumerate().take(l.nm) {
        let f0 = pr.f0[m];
        for &k in &pr.muscle_cols[m] {
            col.push((k, f0 * pr.moment_arms[(m, k)]));
        }
    }
    for (i, &c) in pr.lumbar.iter().enumerate() {
        cols[l.lumbar0 + i].push((c, pr.lumbar_strength));
    }
    let per = per_contact(shape.friction);
    for (ci, c) in pr.contacts.iter().enumerate() {
        let v = l.contact0 + per * ci;
        for &k in &c.cols {
            if shape.friction == FrictionModel::Actuators {
                for a in 0..5 {
                    let d = actuator_direction(a, mu);
                    let jd = c.along(&d, k);
                    cols[v + a].push((k, c.strength * jd));
                }
            } else {
                // variables (n, x, y) ↔ world (z, x, y)
                cols[v].push((k, c.strength * c.jacobian[(2, k)]));
                cols[v + 1].push((k, c.strength * c.jacobian[(0, k)]));
                cols[v + 2].push((k, c.strength * c.jacobian[(1, k)]));
            }
        }
    }
    if let Some(r) = pr.residual {
        for k in 0..nq {
            for a in 0..3 {
                cols[l.residual0 + a].push((k, r.force_scale * r.j_origin[(a, k)]));
                cols[l.residual0 + 3 + a].push((k, r.moment_scale * r.j_rot[(a, k)]));
            }
        }
    }
    let mut b: Vec<f64> = pr.d.iter().copied().collect();
    let mut cones = vec![SupportedConeT::ZeroConeT(nq)];
    let mut row = nq;
    // Block 2: non-negative rows.
    let nn0 = row;
    for col in cols.iter_mut().take(l.nm) {
        col.push((row, -1.0)); // a ≥ 0
        b.push(0.0);
        col.push((row + 1, 1.0)); // a ≤ 1
        b.push(1.0);
        row += 2;
    }
    for ci in 0..shape.nc {
        let v = l.contact0 + per * ci;
        if shape.friction == FrictionModel::Actuators {
            for a in 0..5 {
                cols[v + a].push((row, -1.0)); // a ≥ 0
                b.push(0.0);
                row += 1;
                if shape.contact_upper_bound {
                    cols[v + a].push((row, 1.0)); // a ≤ 1
                    b.push(1.0);
                    row += 1;
                }
            }
            continue;
        }
        if shape.contact_upper_bound {
            cols[v].push((row, 1.0)); // n ≤ 1
            b.push(1.0);
            row += 1;
        }
        if shape.friction == FrictionModel::Pyramid {
            // μn − x ≥ 0, μn + x ≥ 0, μn − y ≥ 0, μn + y ≥ 0
            for (k, (dv, sgn)) in [(1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)]
                .iter()
                .enumerate()
            {
                cols[v].push((row + k, -mu));
                cols[v + dv].push((row + k, *sgn));
                b.push(0.0);
            }
            row += 4;
        }
    }
    if row > nn0 {
        cones.push(SupportedConeT::NonnegativeConeT(row - nn0));
    }
    // Block 3: friction cones (μ n, x, y) ∈ SOC.
    if shape.friction == FrictionModel::Cone {
        for ci in 0..shape.nc {
            let v = l.contact0 + 3 * ci;
            cols[v].push((row, -mu));
            cols[v + 1].push((row + 1, -1.0));
            cols[v + 2].push((row + 2, -1.0));
            b.extend_from_slice(&[0.0, 0.0, 0.0]);
            cones.push(SupportedConeT::SecondOrderConeT(3));
            row += 3;
        }
    }
    // Block 4: power cones (t_k, 1, z_k) ∈ K_pow(1/3).
    let mut q = vec![0.0; l.n];
    let mut pdiag = vec![0.0; l.n];
    if shape.exponent == 3 {
        for k in 0..l.n_act {
            cols[l.t0 + k].push((row, -1.0));
            cols[k].push((row + 2, -1.0));
            b.extend_from_slice(&[0.0, 1.0, 0.0]);
            cones.push(SupportedConeT::PowerConeT(1.0 / 3.0));
            q[l.t0 + k] = 1.0;
            row += 3;
        }
    } else {
        for v in pdiag.iter_mut().take(l.n_act) {
            *v = 2.0;
        }
    }
    if shape.residual {
        for v in pdiag.iter_mut().skip(l.residual0).take(6) {
            *v = 2.0 * RESIDUAL_WEIGHT;
        }
    }
    let m_rows = row;
    // P: diagonal, upper triangle; keep every diagonal entry (zeros too) for reuse.
    let p = CscMatrix::new(l.n, l.n, (0..=l.n).collect(), (0..l.n).collect(), pdiag);
    let a = csc_from_columns(m_rows, &mut cols);
    Built { p, q, a, b, cones }
}

/// A sparse matrix of `rows` rows from its columns' `(row, value)` entries (sorted here).
pub(super) fn csc_from_columns(rows: usize, cols: &mut [Vec<(usize, f64)>]) -> CscMatrix<f64> {
    let nnz: usize = cols.iter().map(|c| c.len()).sum();
    let mut colptr = Vec::with_capacity(cols.len() + 1);
    let mut rowval = Vec::with_capacity(nnz);
    let mut nzval = Vec::with_capacity(nnz);
    colptr.push(0);
    for c in cols.iter_mut() {
        c.sort_unstable_by_key(|e| e.0);
        for &(r, v) in c.iter() {
            rowval.push(r);
            nzval.push(v);
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(rows, cols.len(), colptr, rowval, nzval)
}

fn settings() -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        presolve_enable: false,
        input_sparse_dropzeros: false,
        max_iter: 200,
        // Duality gap 1e-6 (objective accuracy well below any GRF difference of
        // interest); primal feasibility (the equations of motion) stays at 1e-8.
        // Iterative refinement off: it cost a third of the solve time and the EoM
        // residual stays < 1e-6 relative without it (checked per frame, reported).
        tol_gap_abs: 1e-6,
        tol_gap_rel: 1e-6,
        tol_feas: 1e-8,
        iterative_refinement_enable: false,
        ..DefaultSettings::default()
    }
}

/// Tests: Clarabel settings tight enough to serve as the reference of the native solver
/// (gap 10⁻¹¹, feasibility 10⁻¹¹, iterative refinement on).
#[cfg(test)]
pub(crate) fn reference_settings() -> DefaultSettings<f64> {
    DefaultSettings {
        tol_gap_abs: 1e-11,
        tol_gap_rel: 1e-11,
        tol_feas: 1e-11,
        tol_ktratio: 1e-9,
        iterative_refinement_enable: true,
        ..settings()
    }
}

/// Solvers kept for reuse (one per recent shape/pattern).
const CACHE: usize = 6;

/// Sparsity pattern of `A` (colptr, rowval).
type Pattern = (Vec<usize>, Vec<usize>);

/// Solves frame programs, reusing the solver between frames of the same shape.
#[derive(Default)]
pub struct Recruiter {
    /// Recently used solvers (most recent last), at most [`CACHE`].
    cached: Vec<(Shape, Pattern, DefaultSolver<f64>)>,
    /// Frames that reused the previous solver's structure.
    pub reused: usize,
    /// Frames that built a new solver.
    pub built: usize,
    /// Try the native interior-point solver ([`super::native`]) first; Clarabel solves
    /// the frame only when it does not converge (off for [`Recruiter::new`]; the
    /// pipeline turns it on by the setting `recruitment_solver`, default `native`).
    pub native: bool,
    /// Workspace of the native solver.
    native_solver: NativeSolver,
    /// The five-actuator model rewritten for the native solver (workspace).
    actuators: ActuatorsAsMuscles,
    /// Programs solved by the native solver.
    pub native_solved: usize,
    /// Programs the native solver handed to Clarabel.
    pub native_fallbacks: usize,
    /// Why the last native attempt failed (None after a native success).
    pub last_native_failure: Option<NativeFailure>,
    /// With the native path: the root body's coordinates and their scales, to prove a
    /// program without residual actuators infeasible from its root rows and skip its
    /// solution ([`super::certificate`]); empty = never.
    pub root: Vec<(usize, f64)>,
    /// The scales of every row (nq; the root's as in `root`, 1/BW on slides and
    /// 1/(BW·height) on hinges), for the whole program's certificate from its p = 2
    /// twin ([`Recruiter::certified_by_twin`]); empty = never.
    pub scales: Vec<f64>,
    /// Programs so proved infeasible (not solved, not handed to Clarabel).
    pub certified_infeasible: usize,
    /// Of those, proved from the program's p = 2 twin.
    pub certified_by_twin: usize,
    /// The last first program (without residuals) had no solution: the next one likely
    /// has none either (residual frames come in runs), so its certificates are tried
    /// before the native solver, which stalls on such a program.
    after_infeasible: bool,
    /// Tests: Clarabel with tight tolerances ([`reference_settings`]), the reference the
    /// native solver is compared with.
    #[cfg(test)]
    pub(crate) reference: bool,
}

impl std::fmt::Debug for Recruiter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recruiter")
            .field("reused", &self.reused)
            .field("built", &self.built)
            .field("native", &self.native)
            .field("native_solved", &self.native_solved)
            .field("native_fallbacks", &self.native_fallbacks)
            .finish()
    }
}

impl Recruiter {
    /// A recruiter with Clarabel only (the native fast path off).
    pub fn new() -> Self {
        Self::with_native(false)
    }

    /// A recruiter with the native fast path on or off.
    pub fn with_native(native: bool) -> Self {
        Recruiter {
            native,
            ..Self::default()
        }
    }

    /// Build a new solver for `built` and push it as the most recent cache entry.
    fn fresh(&mut self, built: &Built, shape: Shape, settings: &DefaultSettings<f64>) -> bool {
        match DefaultSolver::new(
            &built.p,
            &built.q,
            &built.a,
            &built.b,
            &built.cones,
            settings.clone(),
        ) {
            Ok(s) => {
                let pattern = (built.a.colptr.clone(), built.a.rowval.clone());
                if self.cached.len() >= CACHE {
                    self.cached.remove(0);
                }
                self.cached.push((shape, pattern, s));
                true
            }
            Err(_) => false,
        }
    }

    /// Whether the program `pr` (p = 3, no residuals) is proved infeasible by its twin
    /// with p = 2: the same constraints, so the same feasible set, but a diagonal
    /// quadratic objective and no power cones (about a quarter of Clarabel's time on the
    /// bundled walk's infeasible frames). The twin's infeasibility certificate (the
    /// equality rows' dual ray) is then checked exactly on `pr` as a Farkas certificate
    /// with [`super::certificate::MARGIN`] ([`super::certificate::farkas_holds`]), so
    /// Clarabel would have found `pr` infeasible as well. A fresh solver each time:
    /// the cache of `pr`'s own solvers stays as it would be without the twin.
    fn certified_by_twin(&mut self, pr: &FrameProblem) -> bool {
        if self.scales.is_empty() || pr.exponent != 3 || pr.residual.is_some() {
            return false;
        }
        let twin = FrameProblem {
            exponent: 2,
            ..pr.clone()
        };
        let shape = Shape::of(&twin);
        let built = build(&twin, &shape);
        let Ok(mut solver) = DefaultSolver::new(
            &built.p,
            &built.q,
            &built.a,
            &built.b,
            &built.cones,
            settings(),
        ) else {
            return false;
        };
        solver.solve();
        if solver.solution.status != SolverStatus::PrimalInfeasible {
            return false;
        }
        // Clarabel's ray z has bᵀz < 0 for b − Ax ∈ K; the Farkas direction is −z.
        let y: Vec<f64> = solver.solution.z[..shape.nq].iter().map(|z| -z).collect();
        let ok = super::certificate::farkas_holds(pr, &y, &self.scales);
        if ok {
            self.certified_infeasible += 1;
            self.certified_by_twin += 1;
        }
        ok
    }

    /// Solve one frame program: natively first if [`Recruiter::native`], else (or when
    /// that does not converge) with Clarabel.
    pub fn solve(&mut self, pr: &FrameProblem) -> RecruitSolution {
        let out = self.solve_program(pr);
        if pr.residual.is_none() {
            self.after_infeasible = !out.ok();
        }
        out
    }

    /// Whether the root rows prove `pr` infeasible within `iterations` Frank–Wolfe steps
    /// ([`super::certificate::root_infeasible`]; native path, no residuals).
    fn root_certified(&mut self, pr: &FrameProblem, iterations: usize) -> bool {
        let ok = self.native
            && pr.residual.is_none()
            && !self.root.is_empty()
            && super::certificate::root_infeasible(
                pr.d,
                pr.contacts,
                &self.root,
                pr.friction,
                pr.mu,
                pr.contact_upper_bound,
                iterations,
            );
        if ok {
            self.certified_infeasible += 1;
        }
        ok
    }

    /// The long searches: the root rows at length, then the p = 2 twin.
    fn proved_infeasible(&mut self, pr: &FrameProblem) -> bool {
        self.root_certified(pr, super::certificate::ITERATIONS) || self.certified_by_twin(pr)
    }

    fn solve_program(&mut self, pr: &FrameProblem) -> RecruitSolution {
        let t = Instant::now();
        // A short search first (microseconds: most residual frames are certified here);
        // the long ones (instead of Clarabel's certificate) after an infeasible frame
        // before the native solver, else only when the native solver has failed.
        if self.root_certified(pr, super::certificate::QUICK_ITERATIONS) {
            return RecruitSolution::certified_infeasible(t.elapsed().as_secs_f64());
        }
        let early = self.native && self.after_infeasible && pr.residual.is_none();
        if early && self.proved_infeasible(pr) {
            return RecruitSolution::certified_infeasible(t.elapsed().as_secs_f64());
        }
        if self.native {
            // The five-actuator contact model is muscle-like (0 ≤ a ≤ 1, cost a^p, a
            // fixed direction): the native solver sees its actuators as extra muscles
            // (without their upper bound when `contact_upper_bound` is off).
            let actuators = pr.friction == FrictionModel::Actuators;
            let solved = if actuators {
                self.actuators.fill(pr);
                let epr = self.actuators.problem(pr);
                let bounded = if pr.contact_upper_bound {
                    epr.f0.len()
                } else {
                    pr.f0.len()
                };
                let out = self.native_solver.solve_with(&epr, bounded);
                if out.is_ok() {
                    self.actuators
                        .store_recruit_layout(pr.f0.len(), self.native_solver.x());
                }
                out
            } else {
                self.native_solver.solve(pr)
            };
            match solved {
                Ok(out) => {
                    self.native_solved += 1;
                    self.last_native_failure = None;
                    let x = if actuators {
                        &self.actuators.x[..]
                    } else {
                        self.native_solver.x()
                    };
                    return solution_from_x(
                        pr,
                        x,
                        SolverStatus::Solved,
                        out.iterations,
                        out.eom_residual,
                        t,
                    );
                }
                Err(e) => {
                    self.last_native_failure = Some(e);
                    if !early && self.proved_infeasible(pr) {
                        return RecruitSolution::certified_infeasible(t.elapsed().as_secs_f64());
                    }
                    self.native_fallbacks += 1;
                }
            }
        }
        #[cfg(test)]
        if self.reference {
            return self.solve_clarabel(pr, t, reference_settings());
        }
        self.solve_clarabel(pr, t, settings())
    }

    /// Solve one frame program with Clarabel (the reference path) with given settings.
    fn solve_clarabel(
        &mut self,
        pr: &FrameProblem,
        t: Instant,
        settings: DefaultSettings<f64>,
    ) -> RecruitSolution {
        let shape = Shape::of(pr);
        let built = build(pr, &shape);
        let hit = self.cached.iter().position(|(s, pattern, _)| {
            *s == shape && pattern.0 == built.a.colptr && pattern.1 == built.a.rowval
        });
        let mut reused = false;
        if let Some(i) = hit {
            let entry = self.cached.remove(i);
            let mut solver = entry.2;
            if solver.update_P(&built.p.nzval).is_ok()
                && solver.update_q(&built.q).is_ok()
                && solver.update_A(&built.a.nzval).is_ok()
                && solver.update_b(&built.b).is_ok()
            {
                reused = true;
                self.cached.push((entry.0, entry.1, solver));
            }
        }
        if !reused {
            if !self.fresh(&built, shape, &settings) {
                return failed(pr, t);
            }
            self.built += 1;
        } else {
            self.reused += 1;
        }
        let mut solver = &mut self.cached.last_mut().expect("solver present").2;
        solver.solve();
        // A reused solver keeps the equilibration of the frame it was built for; if that
        // ends in a numerical failure (not an infeasibility certificate), solve once more
        // with a freshly built one.
        if reused
            && matches!(
                solver.solution.status,
                SolverStatus::NumericalError
                    | SolverStatus::InsufficientProgress
                    | SolverStatus::MaxIterations
            )
        {
            self.cached.pop();
            if !self.fresh(&built, shape, &settings) {
                return failed(pr, t);
            }
            self.built += 1;
            solver = &mut self.cached.last_mut().expect("solver present").2;
            solver.solve();
        }
        let sol = &solver.solution;
        // EoM residual from the unscaled equality block.
        let mut tau = vec![0.0; shape.nq];
        for (j, xj) in sol.x.iter().enumerate() {
            for idx in built.a.colptr[j]..built.a.colptr[j + 1] {
                let r = built.a.rowval[idx];
                if r < shape.nq {
                    tau[r] += built.a.nzval[idx] * xj;
                }
            }
        }
        let eom_residual = tau
            .iter()
            .zip(pr.d.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        solution_from_x(pr, &sol.x, sol.status, sol.iterations, eom_residual, t)
    }
}

/// A five-actuator frame program rewritten with its contact actuators as extra muscles
/// (strength N, "moment arms" `R = d · J` for the actuator direction `d`) and no
/// contacts: the same program, in the form the native solver takes. A workspace kept by
/// the [`Recruiter`]: [`ActuatorsAsMuscles::fill`] reuses its buffers from frame to frame.
#[derive(Default)]
struct ActuatorsAsMuscles {
    arms: DMatrix<f64>,
    cols: Vec<Vec<usize>>,
    f0: Vec<f64>,
    /// The last native solution in the layout of [`Shape::layout`].
    x: Vec<f64>,
}

impl ActuatorsAsMuscles {
    /// Loads the program of `pr` (muscles, then five actuators per contact).
    fn fill(&mut self, pr: &FrameProblem) {
        let (nm, nq) = (pr.f0.len(), pr.d.len());
        let rows = nm + 5 * pr.contacts.len();
        if self.arms.shape() != (rows, nq) {
            self.arms = DMatrix::zeros(rows, nq);
        }
        self.arms.rows_mut(0, nm).copy_from(pr.moment_arms);
        self.arms.rows_mut(nm, rows - nm).fill(0.0);
        self.cols.resize_with(rows, Vec::new);
        self.f0.clear();
        self.f0.extend_from_slice(pr.f0);
        for (dst, src) in self.cols.iter_mut().zip(pr.muscle_cols) {
            dst.clear();
            dst.extend_from_slice(src);
        }
        for (ci, c) in pr.contacts.iter().enumerate() {
            for a in 0..5 {
                let d = actuator_direction(a, pr.mu);
                let row = nm + 5 * ci + a;
                for &k in &c.cols {
                    self.arms[(row, k)] = c.along(&d, k);
                }
                self.cols[row].clear();
                self.cols[row].extend_from_slice(&c.cols);
                self.f0.push(c.strength);
            }
        }
    }

    fn problem<'a>(&'a self, pr: &FrameProblem<'a>) -> FrameProblem<'a> {
        FrameProblem {
            moment_arms: &self.arms,
            muscle_cols: &self.cols,
            f0: &self.f0,
            contacts: &[],
            friction: FrictionModel::Cone,
            ..pr.clone()
        }
    }

    /// Stores the native solution `[a (nm + 5 nc), u (3), ρ]` as `x` in the layout of
    /// [`Shape::layout`]: `[a (nm), u (3), actuators (5 nc), ρ]`.
    fn store_recruit_layout(&mut self, nm: usize, xe: &[f64]) {
        let na = self.f0.len() - nm;
        self.x.clear();
        self.x.extend_from_slice(&xe[..nm]);
        self.x.extend_from_slice(&xe[nm + na..nm + na + 3]);
        self.x.extend_from_slice(&xe[nm..nm + na]);
        self.x.extend_from_slice(&xe[nm + na + 3..]);
    }
}

/// Forces and objective of a solution `x` in the layout of [`Shape::layout`] (the epigraph
/// variables, if any, are not read).
fn solution_from_x(
    pr: &FrameProblem,
    x: &[f64],
    status: SolverStatus,
    iterations: u32,
    eom_residual: f64,
    t: Instant,
) -> RecruitSolution {
    let shape = Shape::of(pr);
    let l = shape.layout();
    let muscle_force: Vec<f64> = (0..l.nm).map(|m| x[m] * pr.f0[m]).collect();
    let lumbar_torque = [0, 1, 2].map(|i| x[l.lumbar0 + i] * pr.lumbar_strength);
    let contact_force: Vec<Vector3<f64>> = pr
        .contacts
        .iter()
        .enumerate()
        .map(|(ci, c)| {
            if shape.friction == FrictionModel::Actuators {
                let v = l.contact0 + 5 * ci;
                (0..5)
                    .map(|a| actuator_direction(a, pr.mu) * x[v + a])
                    .sum::<Vector3<f64>>()
                    * c.strength
            } else {
                let v = l.contact0 + 3 * ci;
                Vector3::new(x[v + 1], x[v + 2], x[v]) * c.strength
            }
        })
        .collect();
    let (residual_force, residual_moment) = match pr.residual {
        Some(r) => (
            Vector3::new(x[l.residual0], x[l.residual0 + 1], x[l.residual0 + 2]) * r.force_scale,
            Vector3::new(x[l.residual0 + 3], x[l.residual0 + 4], x[l.residual0 + 5])
                * r.moment_scale,
        ),
        None => (Vector3::zeros(), Vector3::zeros()),
    };
    // Objective in the stated form (power sums), independent of the epigraph.
    let p = pr.exponent as i32;
    let mut objective: f64 = (0..l.n_act).map(|k| x[k].abs().powi(p)).sum();
    if shape.residual {
        objective += RESIDUAL_WEIGHT
            * (l.residual0..l.residual0 + 6)
                .map(|k| x[k] * x[k])
                .sum::<f64>();
    }
    RecruitSolution {
        status,
        iterations,
        time_s: t.elapsed().as_secs_f64(),
        muscle_force,
        lumbar_torque,
        contact_force,
        residual_force,
        residual_moment,
        objective,
        eom_residual,
    }
}

fn failed(pr: &FrameProblem, t: Instant) -> RecruitSolution {
    RecruitSolution {
        status: SolverStatus::NumericalError,
        iterations: 0,
        time_s: t.elapsed().as_secs_f64(),
        muscle_force: vec![0.0; pr.f0.len()],
        lumbar_torque: [0.0; 3],
        contact_force: vec![Vector3::zeros(); pr.contacts.len()],
        residual_force: Vector3::zeros(),
        residual_moment: Vector3::zeros(),
        objective: f64::NAN,
        eom_residual: f64::INFINITY,
    }
}
