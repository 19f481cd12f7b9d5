//! A specialised primal–dual interior-point solver for exactly the per-frame recruitment
//! program of [`super::recruit`] (the fast path; Clarabel stays the fallback).
//!
//! # Program
//! Variables `x = [a (nm), u (3), (n_c, x_c, y_c) per contact, ρ (6, optional)]` — the
//! layout of [`super::recruit`] without the epigraph variables. With `f(x)` the separable
//! objective `Σ_k |x_k|^p` over muscles, lumbar and every contact component (p = 2 or 3)
//! plus `W Σ ρ_j²`:
//!
//! ```text
//! min f(x)   s.t.   A x = b                (the nq equations of motion, rows scaled)
//!                   G x + s = h,  s ∈ K    (bounds and friction)
//! ```
//! `K` is a product of `m_l` non-negative rays (`a ≥ 0`, `1 − a ≥ 0`, `1 − n ≥ 0` — the
//! contacts' cap only with `contact_upper_bound`, and for
//! the pyramid `μn ∓ x ≥ 0`, `μn ∓ y ≥ 0`) and, for the exact friction model, one
//! second-order cone `(μ n, x, y) ∈ Q³` per contact. No epigraph variables and no power
//! cones: the objective is kept as the smooth convex function it is (`|x|³` is C², with
//! gradient `3x|x|` and Hessian `6|x|`).
//!
//! # Method (Mehrotra predictor–corrector, Nesterov–Todd scaling)
//! KKT conditions with multipliers `y` (equalities) and `z ∈ K` (cones):
//! `r_d = ∇f(x) + Aᵀy + Gᵀz = 0`, `r_p = Ax − b = 0`, `r_s = Gx + s − h = 0`, `s ∘ z = 0`.
//! Each iteration linearises them around the current point (infeasible start: `r_p`,
//! `r_s` need not vanish) with `H = ∇²f(x)` and the symmetric NT scaling `W` (`W z = W⁻¹ s
//! = λ`; per ray `w = √(s/z)`; per second-order cone `W = η (2 v vᵀ − J)`,
//! `W⁻¹ = η⁻¹ (2 Jv vᵀJ − J)` with `J = diag(1, −1, −1)`, `η = (sᵀJs / zᵀJz)^{1/4}`,
//! `v = (w̄ + e) / √(2(w̄₀ + 1))`, `w̄ = (s̄ + J z̄) / (2γ)`, `s̄, z̄` the points normalised to
//! `ūᵀJū = 1`, `γ = √((1 + z̄ᵀs̄)/2)`, `e = (1, 0, 0)` — Vandenberghe's CVXOPT notes):
//!
//! ```text
//! H Δx + AᵀΔy + GᵀΔz = −r_d,   A Δx = −r_p,   G Δx + Δs = −r_s,   λ ∘ (W Δz + W⁻¹ Δs) = d_s.
//! ```
//! Eliminating `Δs` and `Δz` leaves `H_k Δx + AᵀΔy = b̃_x` with
//! `H_k = H + Gᵀ W⁻² G` and `b̃_x = −r_d + Gᵀ W⁻¹ (W⁻¹(−r_s) − λ ⋄ d_s)` (`⋄` the inverse
//! of the Jordan product `∘`). `G` only couples the three components of one contact, so
//! `H_k` is block diagonal: 1×1 for muscles, lumbar and residuals, 3×3 per contact. Then
//!
//! ```text
//! S Δy = A H_k⁻¹ b̃_x + r_p,   S = A H_k⁻¹ Aᵀ  (nq × nq, dense Cholesky),
//! Δx = H_k⁻¹ (b̃_x − AᵀΔy),   Δs = −r_s − GΔx,   Δz = W⁻¹ (W⁻¹(GΔx + r_s) + λ ⋄ d_s),
//! ```
//! i.e. `O(nnz(A)·nq)` to form `S` plus an `nq³/3` factorisation per iteration, one
//! factorisation for both solves. Predictor: `d_s = −λ∘λ`, step `α_a` to the boundary;
//! centring `σ = (⟨s + α_aΔs_a, z + α_aΔz_a⟩ / ⟨s, z⟩)³`; corrector:
//! `d_s = −λ∘λ − (W⁻¹Δs_a)∘(WΔz_a) + σ μ e` with `μ = ⟨s, z⟩ / (m_l + n_soc)`. Step
//! `min(1, 0.99 α_max)` on `(x, s, y, z)`. Starting point as in CVXOPT's `coneqp`: the
//! solution of the same system with `H = I`, `W = I`, i.e. `x₀ = argmin ½‖x‖² + ½‖Gx − h‖²`
//! s.t. `Ax = b`, `s₀ = h − Gx₀`, `z₀ = −s₀`, each shifted into the interior of `K` by
//! `(1 + α)e` when needed.
//!
//! # Free variables with a vanishing Hessian
//! For p = 3, `∇²|x|³ = 6|x|` vanishes at 0. Muscles and contact components have barrier
//! curvature from their cones (`H_k` is positive definite there whatever `H`), but the
//! lumbar torques have none. The Newton matrix therefore uses `H_kk = 6|x_k| + δ` with
//! `δ = ` [`NativeSettings::hessian_floor`] (10⁻⁶, normalised units) for every actuator
//! component. Only the Newton *matrix* is modified — the residuals and the stopping test use
//! the exact gradient — so the optimum is the program's own; the floor only changes the
//! convergence rate of a component whose optimum is 0 (there the gradient `3x²` is below
//! `3δ²` ≈ 3·10⁻¹², far under the tolerances, once `|x| ≲ δ`). In the real program the
//! lumbar rows of `A` are touched by the lumbar torques only, so `A Δx = −r_p` fixes them
//! in one step anyway. Residual actuators are quadratic (`H = 2W`), p = 2 has `H = 2`.
//!
//! # Scaling
//! The unknowns are already normalised by their strengths (O(1)); each row of `A` and `b`
//! is divided by its largest `|A_ij|` (an all-zero row with `b_i ≠ 0` is infeasible and
//! is reported at once). `S` gets a relative diagonal shift of 10⁻¹³ against exact rank
//! deficiency (consistent dependent rows); the residuals are always recomputed exactly.
//!
//! # Stopping criteria (all at the current iterate, before a step)
//! - primal: `‖r_p‖_∞ ≤ ε_f (1 + ‖b‖_∞)` (scaled rows) and `‖r_s‖_∞ ≤ ε_f`, so bounds and
//!   cones hold to `ε_f` (the slack `s` is strictly inside `K`);
//! - dual: `‖r_d‖_∞ ≤ ε_d (1 + ‖∇f‖_∞)`;
//! - gap: `⟨s, z⟩ ≤ max(ε_abs, ε_rel f(x))` — with `r_d = 0` and `r_p = r_s = 0` this bounds
//!   `f(x) − f*` (weak duality of the Lagrangian), so the objective is accurate to `ε_rel`.
//!
//! Defaults ([`NativeSettings::default`]): `ε_f = 10⁻¹⁰`, `ε_d = 10⁻⁸`, `ε_rel = 10⁻⁹`,
//! `ε_abs = 10⁻¹³`, 50 iterations.
//!
//! # Failure → fallback
//! [`NativeSolver::solve`] returns an error — and [`super::recruit::Recruiter`] solves the
//! frame with Clarabel instead — on: an unsupported exponent, a zero equality row with a
//! non-zero right-hand side (e.g. flight: no contact can act on the pelvis rows), a
//! failed Cholesky factorisation, a non-finite iterate, five consecutive steps shorter
//! than 10⁻³ (stall, typical of an infeasible frame), or the iteration cap. The native
//! solver never claims infeasibility itself: infeasible frames get Clarabel's certificate
//! and status, which the caller uses to retry with residual actuators.

use super::linalg::*;
use super::program::{FrameProblem, FrictionModel, RESIDUAL_WEIGHT};

/// Tolerances and limits of the native solver (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NativeSettings {
    pub max_iter: u32,
    /// Primal and dual feasibility tolerance `ε_f`.
    pub tol_feas: f64,
    /// Dual feasibility tolerance `ε_d` (relative to `1 + ‖∇f‖_∞`).
    pub tol_dual: f64,
    /// Relative gap tolerance `ε_rel`.
    pub tol_gap_rel: f64,
    /// Absolute gap tolerance `ε_abs`.
    pub tol_gap_abs: f64,
    /// Floor `δ` added to the objective Hessian of every actuator component.
    pub hessian_floor: f64,
}

impl Default for NativeSettings {
    fn default() -> Self {
        NativeSettings {
            max_iter: 50,
            tol_feas: 1e-10,
            tol_dual: 1e-8,
            tol_gap_rel: 1e-9,
            tol_gap_abs: 1e-13,
            hessian_floor: 1e-6,
        }
    }
}

/// Why the native solver gave up (the frame then goes to Clarabel).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NativeFailure {
    /// Exponent other than 2 or 3, or the five-actuator friction model.
    Unsupported,
    /// An equality row without any variable but a non-zero right-hand side.
    ZeroRow,
    /// The Schur complement was not positive definite.
    Factorisation,
    /// Non-finite numbers in the iterate.
    NotFinite,
    /// Repeated tiny steps.
    Stalled,
    /// Iteration cap reached.
    MaxIterations,
}

/// Outcome of a converged native solve; the solution is [`NativeSolver::x`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NativeOutcome {
    pub iterations: u32,
    /// `‖C x − d‖_∞` in the unscaled rows (N or N·m).
    pub eom_residual: f64,
}

/// A group of columns of `A` sharing one row list (1 column, or the 3 of a contact).
#[derive(Debug, Clone, Copy)]
struct Group {
    var: usize,
    size: usize,
    rows0: usize,
    rows1: usize,
    /// Offset of the values (row-major: `size` values per row).
    vals0: usize,
    /// Offset of the `size²` entries of `H_k⁻¹`.
    inv0: usize,
}

/// Per-iteration direction (one for the predictor, one for the corrector).
#[derive(Debug, Default, Clone)]
struct Dir {
    x: Vec<f64>,
    y: Vec<f64>,
    sl: Vec<f64>,
    zl: Vec<f64>,
    sq: Vec<f64>,
    zq: Vec<f64>,
}

impl Dir {
    fn resize(&mut self, n: usize, nq: usize, ml: usize, nsoc: usize) {
        for (v, k) in [
            (&mut self.x, n),
            (&mut self.y, nq),
            (&mut self.sl, ml),
            (&mut self.zl, ml),
            (&mut self.sq, 3 * nsoc),
            (&mut self.zq, 3 * nsoc),
        ] {
            v.clear();
            v.resize(k, 0.0);
        }
    }
}

/// Workspace of the native solver; reuse one per thread to avoid allocations.
#[derive(Debug, Default, Clone)]
pub struct NativeSolver {
    pub settings: NativeSettings,
    // Shape.
    n: usize,
    nq: usize,
    nm: usize,
    nc: usize,
    n_act: usize,
    residual0: Option<usize>,
    contact0: usize,
    pyramid: bool,
    mu: f64,
    p: u32,
    /// Muscles with an upper bound (the first `nm_ub`; the others, contact actuators
    /// handed over as muscles without their cap, have only `a ≥ 0`).
    nm_ub: usize,
    /// Contacts capped at their strength (`1 − n ≥ 0`).
    contact_ub: bool,
    /// LP rows per contact (`contact_ub` + 4 for the pyramid).
    lp_per_contact: usize,
    // Equalities (rows scaled).
    groups: Vec<Group>,
    rows: Vec<usize>,
    vals: Vec<f64>,
    b: Vec<f64>,
    row_scale: Vec<f64>,
    // Iterate.
    x: Vec<f64>,
    y: Vec<f64>,
    sl: Vec<f64>,
    zl: Vec<f64>,
    sq: Vec<f64>,
    zq: Vec<f64>,
    // Scaling.
    wl: Vec<f64>,
    laml: Vec<f64>,
    /// Per cone: W (9) and W⁻¹ (9).
    wq: Vec<f64>,
    wqi: Vec<f64>,
    lamq: Vec<f64>,
    // Newton data.
    grad: Vec<f64>,
    hess: Vec<f64>,
    inv: Vec<f64>,
    schur: Vec<f64>,
    schur_copy: Vec<f64>,
    // Residuals and right-hand sides.
    rd: Vec<f64>,
    rp: Vec<f64>,
    rsl: Vec<f64>,
    rsq: Vec<f64>,
    dsl: Vec<f64>,
    dsq: Vec<f64>,
    bx: Vec<f64>,
    tmp_n: Vec<f64>,
    tmp_q: Vec<f64>,
    tmp_rows: Vec<[f64; 3]>,
    aff: Dir,
    cor: Dir,
}

impl NativeSolver {
    pub fn new() -> Self {
        Self::default()
    }

    /// The last solution in the layout of [`super::recruit`] (no epigraph variables).
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// Solve one frame program (module docs).
    pub fn solve(&mut self, pr: &FrameProblem) -> Result<NativeOutcome, NativeFailure> {
        self.solve_with(pr, pr.f0.len())
    }

    /// Solve one frame program whose muscles from `muscles_bounded` on have no upper
    /// bound (the five-actuator contacts as muscles with `contact_upper_bound` off).
    pub fn solve_with(
        &mut self,
        pr: &FrameProblem,
        muscles_bounded: usize,
    ) -> Result<NativeOutcome, NativeFailure> {
        if pr.exponent != 2 && pr.exponent != 3 || pr.friction == FrictionModel::Actuators {
            return Err(NativeFailure::Unsupported);
        }
        self.nm_ub = muscles_bounded.min(pr.f0.len());
        self.setup(pr)?;
        self.run()
    }

    /// Indices of muscle `m`'s rays: `a ≥ 0`, and `1 − a ≥ 0` if it has an upper bound.
    fn muscle_rays(&self, m: usize) -> (usize, Option<usize>) {
        if m < self.nm_ub {
            (2 * m, Some(2 * m + 1))
        } else {
            (self.nm_ub + m, None)
        }
    }

    /// First ray of the contacts.
    fn contact_rays0(&self) -> usize {
        self.nm_ub + self.nm
    }

    /// Contact `c`'s rays: its cap `1 − n ≥ 0` (with `contact_ub`), and the first of its
    /// four pyramid rays.
    fn contact_rays(&self, c: usize) -> (Option<usize>, usize) {
        let b0 = self.contact_rays0() + self.lp_per_contact * c;
        if self.contact_ub {
            (Some(b0), b0 + 1)
        } else {
            (None, b0)
        }
    }

    fn setup(&mut self, pr: &FrameProblem) -> Result<(), NativeFailure> {
        let nq = pr.d.len();
        let nm = pr.f0.len();
        let nc = pr.contacts.len();
        self.nq = nq;
        self.nm = nm;
        self.nc = nc;
        self.contact0 = nm + 3;
        self.n_act = nm + 3 + 3 * nc;
        self.residual0 = pr.residual.map(|_| self.n_act);
        self.n = self.n_act + if pr.residual.is_some() { 6 } else { 0 };
        self.pyramid = pr.friction == FrictionModel::Pyramid;
        self.mu = pr.mu;
        self.p = pr.exponent;
        self.contact_ub = pr.contact_upper_bound;
        self.lp_per_contact = usize::from(self.contact_ub) + if self.pyramid { 4 } else { 0 };
        self.groups.clear();
        self.rows.clear();
        self.vals.clear();
        let mut inv0 = 0;
        let mut push = |s: &mut Self,
                        var: usize,
                        size: usize,
                        rows: &mut dyn Iterator<Item = (usize, [f64; 3])>| {
            let rows0 = s.rows.len();
            let vals0 = s.vals.len();
            for (r, v) in rows {
                s.rows.push(r);
                s.vals.extend_from_slice(&v[..size]);
            }
            s.groups.push(Group {
                var,
                size,
                rows0,
                rows1: s.rows.len(),
                vals0,
                inv0,
            });
            inv0 += size * size;
        };
        for m in 0..nm {
            let f0 = pr.f0[m];
            let arms = pr.moment_arms;
            push(
                self,
                m,
                1,
                &mut pr.muscle_cols[m]
                    .iter()
                    .map(|&k| (k, [f0 * arms[(m, k)], 0.0, 0.0])),
            );
        }
        for (i, &c) in pr.lumbar.iter().enumerate() {
            push(
                self,
                nm + i,
                1,
                &mut std::iter::once((c, [pr.lumbar_strength, 0.0, 0.0])),
            );
        }
        for (ci, c) in pr.contacts.iter().enumerate() {
            let j = &c.jacobian;
            let s = c.strength;
            let var = self.contact0 + 3 * ci;
            push(
                self,
                var,
                3,
                &mut c
                    .cols
                    .iter()
                    .map(|&k| (k, [s * j[(2, k)], s * j[(0, k)], s * j[(1, k)]])),
            );
        }
        if let (Some(r), Some(r0)) = (pr.residual, self.residual0) {
            for a in 0..3 {
                push(
                    self,
                    r0 + a,
                    1,
                    &mut (0..nq).map(|k| (k, [r.force_scale * r.j_origin[(a, k)], 0.0, 0.0])),
                );
            }
            for a in 0..3 {
                push(
                    self,
                    r0 + 3 + a,
                    1,
                    &mut (0..nq).map(|k| (k, [r.moment_scale * r.j_rot[(a, k)], 0.0, 0.0])),
                );
            }
        }
        // Row scaling.
        self.row_scale.clear();
        self.row_scale.resize(nq, 0.0);
        for g in &self.groups {
            for (i, &r) in self.rows[g.rows0..g.rows1].iter().enumerate() {
                for v in &self.vals[g.vals0 + i * g.size..g.vals0 + (i + 1) * g.size] {
                    self.row_scale[r] = self.row_scale[r].max(v.abs());
                }
            }
        }
        self.b.clear();
        self.b.extend(pr.d.iter());
        for r in 0..nq {
            if self.row_scale[r] > 0.0 {
                self.row_scale[r] = 1.0 / self.row_scale[r];
            } else if self.b[r] != 0.0 {
                return Err(NativeFailure::ZeroRow);
            } else {
                self.row_scale[r] = 1.0;
            }
            self.b[r] *= self.row_scale[r];
        }
        for g in &self.groups {
            for (i, &r) in self.rows[g.rows0..g.rows1].iter().enumerate() {
                for v in &mut self.vals[g.vals0 + i * g.size..g.vals0 + (i + 1) * g.size] {
                    *v *= self.row_scale[r];
                }
            }
        }
        let n = self.n;
        let ml = self.contact_rays0() + self.lp_per_contact * nc;
        let nsoc = if self.pyramid { 0 } else { nc };
        for (v, k) in [
            (&mut self.x, n),
            (&mut self.y, nq),
            (&mut self.sl, ml),
            (&mut self.zl, ml),
            (&mut self.sq, 3 * nsoc),
            (&mut self.zq, 3 * nsoc),
            (&mut self.wl, ml),
            (&mut self.laml, ml),
            (&mut self.wq, 9 * nsoc),
            (&mut self.wqi, 9 * nsoc),
            (&mut self.lamq, 3 * nsoc),
            (&mut self.grad, n),
            (&mut self.hess, n),
            (&mut self.inv, inv0),
            (&mut self.schur, nq * nq),
            (&mut self.rd, n),
            (&mut self.rp, nq),
            (&mut self.rsl, ml),
            (&mut self.rsq, 3 * nsoc),
            (&mut self.dsl, ml),
            (&mut self.dsq, 3 * nsoc),
            (&mut self.bx, n),
            (&mut self.tmp_n, n),
            (&mut self.tmp_q, nq),
        ] {
            v.clear();
            v.resize(k, 0.0);
        }
        self.aff.resize(n, nq, ml, nsoc);
        self.cor.resize(n, nq, ml, nsoc);
        Ok(())
    }

    fn nsoc(&self) -> usize {
        if self.pyramid {
            0
        } else {
            self.nc
        }
    }

    // ----- linear maps -----

    /// `out = A v` (scaled rows).
    fn a_mul(&self, v: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        for g in &self.groups {
            for (i, &r) in self.rows[g.rows0..g.rows1].iter().enumerate() {
                let vals = &self.vals[g.vals0 + i * g.size..];
                let mut acc = 0.0;
                for k in 0..g.size {
                    acc += vals[k] * v[g.var + k];
                }
                out[r] += acc;
            }
        }
    }

    /// `out = Aᵀ y`.
    fn at_mul(&self, y: &[f64], out: &mut [f64]) {
        for g in &self.groups {
            let mut acc = [0.0; 3];
            for (i, &r) in self.rows[g.rows0..g.rows1].iter().enumerate() {
                let vals = &self.vals[g.vals0 + i * g.size..];
                for k in 0..g.size {
                    acc[k] += vals[k] * y[r];
                }
            }
            out[g.var..g.var + g.size].copy_from_slice(&acc[..g.size]);
        }
    }

    /// `h − G x` (the slack implied by `x`), or `−G v` for `affine = false`.
    fn slack(&self, v: &[f64], affine: bool, sl: &mut [f64], sq: &mut [f64]) {
        let c1 = if affine { 1.0 } else { 0.0 };
        for (m, &vm) in v[..self.nm].iter().enumerate() {
            let (lo, hi) = self.muscle_rays(m);
            sl[lo] = vm;
            if let Some(hi) = hi {
                sl[hi] = c1 - vm;
            }
        }
        let mu = self.mu;
        for c in 0..self.nc {
            let j = self.contact0 + 3 * c;
            let (n, x, y) = (v[j], v[j + 1], v[j + 2]);
            let (cap, f) = self.contact_rays(c);
            if let Some(cap) = cap {
                sl[cap] = c1 - n;
            }
            if self.pyramid {
                sl[f] = mu * n - x;
                sl[f + 1] = mu * n + x;
                sl[f + 2] = mu * n - y;
                sl[f + 3] = mu * n + y;
            } else {
                sq[3 * c] = mu * n;
                sq[3 * c + 1] = x;
                sq[3 * c + 2] = y;
            }
        }
    }

    /// `out = Gᵀ (vl, vq)`.
    fn gt_mul(&self, vl: &[f64], vq: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        for (m, o) in out[..self.nm].iter_mut().enumerate() {
            let (lo, hi) = self.muscle_rays(m);
            *o = -vl[lo] + hi.map_or(0.0, |hi| vl[hi]);
        }
        let mu = self.mu;
        for c in 0..self.nc {
            let j = self.contact0 + 3 * c;
            let (cap, f) = self.contact_rays(c);
            out[j] = cap.map_or(0.0, |cap| vl[cap]);
            if self.pyramid {
                out[j] -= mu * (vl[f] + vl[f + 1] + vl[f + 2] + vl[f + 3]);
                out[j + 1] = vl[f] - vl[f + 1];
                out[j + 2] = vl[f + 2] - vl[f + 3];
            } else {
                out[j] -= mu * vq[3 * c];
                out[j + 1] = -vq[3 * c + 1];
                out[j + 2] = -vq[3 * c + 2];
            }
        }
    }

    // ----- objective -----

    /// `Σ |x_k|^p` over the actuator components (without the residual term).
    fn actuator_objective(&self, x: &[f64]) -> f64 {
        x[..self.n_act]
            .iter()
            .map(|v| if self.p == 3 { v.abs().powi(3) } else { v * v })
            .sum()
    }

    fn derivatives(&mut self) {
        let floor = self.settings.hessian_floor;
        for k in 0..self.n_act {
            let v = self.x[k];
            if self.p == 3 {
                self.grad[k] = 3.0 * v * v.abs();
                self.hess[k] = 6.0 * v.abs() + floor;
            } else {
                self.grad[k] = 2.0 * v;
                self.hess[k] = 2.0;
            }
        }
        if let Some(r0) = self.residual0 {
            for k in r0..r0 + 6 {
                self.grad[k] = 2.0 * RESIDUAL_WEIGHT * self.x[k];
                self.hess[k] = 2.0 * RESIDUAL_WEIGHT;
            }
        }
    }

    // ----- scaling -----

    fn nt_scaling(&mut self) -> Result<(), NativeFailure> {
        for i in 0..self.sl.len() {
            let (s, z) = (self.sl[i], self.zl[i]);
            self.wl[i] = (s / z).sqrt();
            self.laml[i] = (s * z).sqrt();
        }
        for c in 0..self.nsoc() {
            let s = &self.sq[3 * c..3 * c + 3];
            let z = &self.zq[3 * c..3 * c + 3];
            let sjs = s[0] * s[0] - s[1] * s[1] - s[2] * s[2];
            let zjz = z[0] * z[0] - z[1] * z[1] - z[2] * z[2];
            if !(sjs > 0.0 && zjz > 0.0 && s[0] > 0.0 && z[0] > 0.0) {
                return Err(NativeFailure::NotFinite);
            }
            let (ns, nz) = (sjs.sqrt(), zjz.sqrt());
            let sb = [s[0] / ns, s[1] / ns, s[2] / ns];
            let zb = [z[0] / nz, z[1] / nz, z[2] / nz];
            let gamma = (0.5 * (1.0 + sb[0] * zb[0] + sb[1] * zb[1] + sb[2] * zb[2])).sqrt();
            let wb = [
                (sb[0] + zb[0]) / (2.0 * gamma),
                (sb[1] - zb[1]) / (2.0 * gamma),
                (sb[2] - zb[2]) / (2.0 * gamma),
            ];
            let eta = (ns / nz).sqrt();
            // W = η (2 v vᵀ − J) with v = (w̄ + e) / √(2 (w̄₀ + 1)).
            let nv = (2.0 * (wb[0] + 1.0)).sqrt();
            let wb = [(wb[0] + 1.0) / nv, wb[1] / nv, wb[2] / nv];
            let jd = [1.0, -1.0, -1.0];
            let w = &mut self.wq[9 * c..9 * c + 9];
            for i in 0..3 {
                for j in 0..3 {
                    let jij = if i == j { jd[i] } else { 0.0 };
                    w[3 * i + j] = eta * (2.0 * wb[i] * wb[j] - jij);
                }
            }
            let wi = &mut self.wqi[9 * c..9 * c + 9];
            for i in 0..3 {
                for j in 0..3 {
                    let jij = if i == j { jd[i] } else { 0.0 };
                    wi[3 * i + j] = (2.0 * jd[i] * wb[i] * jd[j] * wb[j] - jij) / eta;
                }
            }
            let lam = mat3_vec(&self.wq[9 * c..9 * c + 9], z);
            self.lamq[3 * c..3 * c + 3].copy_from_slice(&lam);
        }
        Ok(())
    }

    /// Identity scaling (starting point).
    fn unit_scaling(&mut self) {
        self.wl.iter_mut().for_each(|v| *v = 1.0);
        self.laml.iter_mut().for_each(|v| *v = 1.0);
        for c in 0..self.nsoc() {
            for i in 0..9 {
                let v = if i % 4 == 0 { 1.0 } else { 0.0 };
                self.wq[9 * c + i] = v;
                self.wqi[9 * c + i] = v;
            }
            self.lamq[3 * c..3 * c + 3].copy_from_slice(&[1.0, 0.0, 0.0]);
        }
    }

    // ----- the reduced Newton system -----

    /// Form `H_k⁻¹` per group and factor `S = A H_k⁻¹ Aᵀ` (Cholesky in place).
    fn factor(&mut self, hess_identity: bool) -> Result<(), NativeFailure> {
        let mu = self.mu;
        let nq = self.nq;
        self.schur.iter_mut().for_each(|v| *v = 0.0);
        for gi in 0..self.groups.len() {
            let g = self.groups[gi];
            let h = |k: usize| if hess_identity { 1.0 } else { self.hess[k] };
            if g.size == 1 {
                let k = g.var;
                let mut hk = h(k);
                if k < self.nm {
                    let (lo, hi) = self.muscle_rays(k);
                    hk += 1.0 / (self.wl[lo] * self.wl[lo])
                        + hi.map_or(0.0, |hi| 1.0 / (self.wl[hi] * self.wl[hi]));
                }
                self.inv[g.inv0] = 1.0 / hk;
            } else {
                let c = (g.var - self.contact0) / 3;
                let j = g.var;
                let mut m = [0.0; 9];
                m[0] = h(j);
                m[4] = h(j + 1);
                m[8] = h(j + 2);
                let (cap, f) = self.contact_rays(c);
                let d = |i: usize| 1.0 / (self.wl[i] * self.wl[i]);
                if let Some(cap) = cap {
                    m[0] += d(cap);
                }
                if self.pyramid {
                    // rows (−μ, ±1, 0) and (−μ, 0, ±1)
                    let (dx, dxm, dy, dym) = (d(f), d(f + 1), d(f + 2), d(f + 3));
                    m[0] += mu * mu * (dx + dxm + dy + dym);
                    m[1] += -mu * (dx - dxm);
                    m[2] += -mu * (dy - dym);
                    m[4] += dx + dxm;
                    m[8] += dy + dym;
                    m[3] = m[1];
                    m[6] = m[2];
                } else {
                    let wi = &self.wqi[9 * c..9 * c + 9];
                    let w2 = mat3_mul(wi, wi);
                    let dm = [mu, 1.0, 1.0];
                    for r in 0..3 {
                        for s in 0..3 {
                            m[3 * r + s] += dm[r] * w2[3 * r + s] * dm[s];
                        }
                    }
                }
                let l = match chol3(&m) {
                    Some(l) => l,
                    None => {
                        // Rounding at extreme scalings: shift the diagonal slightly.
                        let tr = 1e-13 * (m[0] + m[4] + m[8]);
                        m[0] += tr;
                        m[4] += tr;
                        m[8] += tr;
                        chol3(&m).ok_or(NativeFailure::Factorisation)?
                    }
                };
                self.inv[g.inv0..g.inv0 + 9].copy_from_slice(&l);
            }
            // Accumulate A_g H_k⁻¹ A_gᵀ (lower triangle; rows sorted ascending).
            let rows = &self.rows[g.rows0..g.rows1];
            if g.size == 1 {
                let hinv = self.inv[g.inv0];
                for (i, &ri) in rows.iter().enumerate() {
                    let vi = hinv * self.vals[g.vals0 + i];
                    for (jj, &rj) in rows[..=i].iter().enumerate() {
                        self.schur[ri * nq + rj] += vi * self.vals[g.vals0 + jj];
                    }
                }
            } else {
                // H_k = L Lᵀ: S += (L⁻¹ a_i)·(L⁻¹ a_j) over the rows i, j of the group.
                let l: [f64; 9] = self.inv[g.inv0..g.inv0 + 9].try_into().unwrap();
                self.tmp_rows.clear();
                for i in 0..rows.len() {
                    let w = chol3_forward(&l, &self.vals[g.vals0 + 3 * i..g.vals0 + 3 * i + 3]);
                    self.tmp_rows.push(w);
                }
                for (i, &ri) in rows.iter().enumerate() {
                    let w = self.tmp_rows[i];
                    for (jj, &rj) in rows[..=i].iter().enumerate() {
                        let u = self.tmp_rows[jj];
                        self.schur[ri * nq + rj] += w[0] * u[0] + w[1] * u[1] + w[2] * u[2];
                    }
                }
            }
        }
        let maxd = (0..nq).map(|i| self.schur[i * nq + i]).fold(0.0, f64::max);
        for i in 0..nq {
            if self.schur[i * nq + i] == 0.0 {
                self.schur[i * nq + i] = 1.0;
            }
            self.schur[i * nq + i] += 1e-13 * maxd;
        }
        self.schur_copy.clear();
        self.schur_copy.extend_from_slice(&self.schur);
        if cholesky_in_place(&mut self.schur, nq).is_some() {
            return Ok(());
        }
        // Once more with a larger shift (nearly dependent rows at extreme scalings).
        self.schur.copy_from_slice(&self.schur_copy);
        for i in 0..nq {
            self.schur[i * nq + i] += 1e-10 * maxd;
        }
        cholesky_in_place(&mut self.schur, nq).ok_or(NativeFailure::Factorisation)
    }

    fn hinv_mul(&self, v: &[f64], out: &mut [f64]) {
        for g in &self.groups {
            if g.size == 1 {
                out[g.var] = self.inv[g.inv0] * v[g.var];
            } else {
                let l: &[f64] = &self.inv[g.inv0..g.inv0 + 9];
                let w = chol3_solve(l, &v[g.var..g.var + 3]);
                out[g.var..g.var + 3].copy_from_slice(&w);
            }
        }
    }

    /// Solve the linearised system for right-hand sides `bx = −r_d`, `by = −r_p`,
    /// `bz = −r_s` (stored negated in `rd`, `rp`, `rsl/rsq` as the residuals themselves)
    /// and `d_s` (`dsl`, `dsq`) into `dir`.
    fn solve_newton(&mut self, dir_is_aff: bool) {
        let nsoc = self.nsoc();
        let mut dir = std::mem::take(if dir_is_aff {
            &mut self.aff
        } else {
            &mut self.cor
        });
        // t = W⁻¹(W⁻¹ bz − λ ⋄ d_s), bz = −r_s; stored in dir.zl / dir.zq temporarily.
        for i in 0..self.sl.len() {
            let w = self.wl[i];
            dir.zl[i] = (-self.rsl[i] / w - self.dsl[i] / self.laml[i]) / w;
        }
        for c in 0..nsoc {
            let wi = &self.wqi[9 * c..9 * c + 9];
            let bz = [-self.rsq[3 * c], -self.rsq[3 * c + 1], -self.rsq[3 * c + 2]];
            let u = mat3_vec(wi, &bz);
            let q = jordan_div(&self.lamq[3 * c..3 * c + 3], &self.dsq[3 * c..3 * c + 3]);
            let t = mat3_vec(wi, &[u[0] - q[0], u[1] - q[1], u[2] - q[2]]);
            dir.zq[3 * c..3 * c + 3].copy_from_slice(&t);
        }
        // b̃x = −r_d + Gᵀ t
        let mut bx = std::mem::take(&mut self.bx);
        self.gt_mul(&dir.zl, &dir.zq, &mut bx);
        for (b, r) in bx.iter_mut().zip(&self.rd) {
            *b -= r;
        }
        // Δy = S⁻¹ (A H⁻¹ b̃x + r_p)
        let mut t_n = std::mem::take(&mut self.tmp_n);
        self.hinv_mul(&bx, &mut t_n);
        self.a_mul(&t_n, &mut dir.y);
        for (v, r) in dir.y.iter_mut().zip(&self.rp) {
            *v += r;
        }
        cholesky_solve(&self.schur, self.nq, &mut dir.y);
        // Δx = H⁻¹ (b̃x − AᵀΔy)
        self.at_mul(&dir.y, &mut t_n);
        for (b, v) in bx.iter_mut().zip(&t_n) {
            *b -= v;
        }
        self.hinv_mul(&bx, &mut dir.x);
        // Δs = −r_s − GΔx = −r_s + slack_lin(Δx);  Δz = W⁻¹(W⁻¹(GΔx + r_s) + λ⋄d_s)
        self.slack(&dir.x, false, &mut dir.sl, &mut dir.sq);
        for i in 0..self.sl.len() {
            dir.sl[i] -= self.rsl[i];
            let w = self.wl[i];
            dir.zl[i] = (-dir.sl[i] / w + self.dsl[i] / self.laml[i]) / w;
        }
        for c in 0..nsoc {
            for k in 0..3 {
                dir.sq[3 * c + k] -= self.rsq[3 * c + k];
            }
            let wi = &self.wqi[9 * c..9 * c + 9];
            let mds = [-dir.sq[3 * c], -dir.sq[3 * c + 1], -dir.sq[3 * c + 2]];
            let u = mat3_vec(wi, &mds);
            let q = jordan_div(&self.lamq[3 * c..3 * c + 3], &self.dsq[3 * c..3 * c + 3]);
            let t = mat3_vec(wi, &[u[0] + q[0], u[1] + q[1], u[2] + q[2]]);
            dir.zq[3 * c..3 * c + 3].copy_from_slice(&t);
        }
        self.bx = bx;
        self.tmp_n = t_n;
        if dir_is_aff {
            self.aff = dir;
        } else {
            self.cor = dir;
        }
    }

    /// Largest step in (0, ∞] keeping `s + αΔs`, `z + αΔz` in the cones.
    fn max_step(&self, d: &Dir) -> f64 {
        let mut a = f64::INFINITY;
        for i in 0..self.sl.len() {
            if d.sl[i] < 0.0 {
                a = a.min(-self.sl[i] / d.sl[i]);
            }
            if d.zl[i] < 0.0 {
                a = a.min(-self.zl[i] / d.zl[i]);
            }
        }
        for c in 0..self.nsoc() {
            let r = 3 * c..3 * c + 3;
            a = a.min(soc_step(&self.sq[r.clone()], &d.sq[r.clone()]));
            a = a.min(soc_step(&self.zq[r.clone()], &d.zq[r]));
        }
        a
    }

    fn gap(&self) -> f64 {
        dot(&self.sl, &self.zl) + dot(&self.sq, &self.zq)
    }

    fn residuals(&mut self) {
        // r_d = ∇f + Aᵀy + Gᵀz
        let mut t = std::mem::take(&mut self.tmp_n);
        self.at_mul(&self.y, &mut t);
        let mut rd = std::mem::take(&mut self.rd);
        self.gt_mul(&self.zl, &self.zq, &mut rd);
        for k in 0..self.n {
            rd[k] += self.grad[k] + t[k];
        }
        self.rd = rd;
        self.tmp_n = t;
        // r_p = Ax − b
        let mut rp = std::mem::take(&mut self.rp);
        self.a_mul(&self.x, &mut rp);
        for (r, b) in rp.iter_mut().zip(&self.b) {
            *r -= b;
        }
        self.rp = rp;
        // r_s = s − (h − Gx)
        let (mut rsl, mut rsq) = (std::mem::take(&mut self.rsl), std::mem::take(&mut self.rsq));
        self.slack(&self.x, true, &mut rsl, &mut rsq);
        for (r, s) in rsl.iter_mut().zip(&self.sl) {
            *r = s - *r;
        }
        for (r, s) in rsq.iter_mut().zip(&self.sq) {
            *r = s - *r;
        }
        self.rsl = rsl;
        self.rsq = rsq;
    }

    fn start(&mut self) -> Result<(), NativeFailure> {
        // Solve [I Aᵀ Gᵀ; A 0 0; G 0 −I] (x, y, z) = (0, b, h): residual form at the
        // origin with s = z = 0: r_d = 0, r_p = −b, r_s = −h, d_s = 0.
        self.x.iter_mut().for_each(|v| *v = 0.0);
        self.y.iter_mut().for_each(|v| *v = 0.0);
        self.unit_scaling();
        self.factor(true)?;
        self.rd.iter_mut().for_each(|v| *v = 0.0);
        for (r, b) in self.rp.iter_mut().zip(&self.b) {
            *r = -b;
        }
        let (mut hl, mut hq) = (std::mem::take(&mut self.rsl), std::mem::take(&mut self.rsq));
        let mut zero = std::mem::take(&mut self.tmp_n);
        zero.iter_mut().for_each(|v| *v = 0.0);
        self.slack(&zero, true, &mut hl, &mut hq);
        self.tmp_n = zero;
        hl.iter_mut().for_each(|v| *v = -*v);
        hq.iter_mut().for_each(|v| *v = -*v);
        self.rsl = hl;
        self.rsq = hq;
        self.dsl.iter_mut().for_each(|v| *v = 0.0);
        self.dsq.iter_mut().for_each(|v| *v = 0.0);
        self.solve_newton(true);
        let d = std::mem::take(&mut self.aff);
        self.x.copy_from_slice(&d.x);
        self.y.copy_from_slice(&d.y);
        // s = h − Gx, z = −s (= Gx − h), each shifted into the interior.
        self.sl.copy_from_slice(&d.sl);
        self.sq.copy_from_slice(&d.sq);
        self.zl.copy_from_slice(&d.zl);
        self.zq.copy_from_slice(&d.zq);
        self.aff = d;
        let nsoc = self.nsoc();
        for v in [(&mut self.sl, &mut self.sq), (&mut self.zl, &mut self.zq)] {
            let (l, q) = v;
            let mut alpha = l.iter().fold(f64::NEG_INFINITY, |a, &s| a.max(-s));
            for c in 0..nsoc {
                let u = &q[3 * c..3 * c + 3];
                alpha = alpha.max((u[1] * u[1] + u[2] * u[2]).sqrt() - u[0]);
            }
            if alpha >= -1e-8 {
                let shift = 1.0 + alpha.max(0.0);
                l.iter_mut().for_each(|s| *s += shift);
                for c in 0..nsoc {
                    q[3 * c] += shift;
                }
            }
        }
        Ok(())
    }

    fn run(&mut self) -> Result<NativeOutcome, NativeFailure> {
        self.start()?;
        let st = self.settings;
        let ml = self.sl.len();
        let nsoc = self.nsoc();
        let degree = (ml + nsoc) as f64;
        let bnorm = 1.0 + inf_norm(&self.b);
        let mut short = 0;
        for iter in 0..=st.max_iter {
            self.derivatives();
            self.residuals();
            // Complementarity plus the Lagrangian terms of the remaining infeasibility:
            // f(x) − f* ≤ ⟨s, z⟩ + |yᵀr_p| + |zᵀr_s| when r_d = 0.
            let gap = self.gap()
                + dot(&self.y, &self.rp).abs()
                + (dot(&self.zl, &self.rsl) + dot(&self.zq, &self.rsq)).abs();
            let pres =
                (inf_norm(&self.rp) / bnorm).max(inf_norm(&self.rsl).max(inf_norm(&self.rsq)));
            let na = self.n_act;
            let dres = inf_norm(&self.rd) / (1.0 + inf_norm(&self.grad[..na]));
            let f_act = self.actuator_objective(&self.x);
            if !(gap.is_finite() && pres.is_finite() && dres.is_finite()) {
                return Err(NativeFailure::NotFinite);
            }
            if pres <= st.tol_feas
                && dres <= st.tol_dual
                && gap <= st.tol_gap_abs.max(st.tol_gap_rel * f_act)
            {
                let mut r = std::mem::take(&mut self.tmp_q);
                self.a_mul(&self.x, &mut r);
                let mut eom: f64 = 0.0;
                for ((ri, bi), si) in r.iter().zip(&self.b).zip(&self.row_scale) {
                    eom = eom.max(((ri - bi) / si).abs());
                }
                self.tmp_q = r;
                return Ok(NativeOutcome {
                    iterations: iter,
                    eom_residual: eom,
                });
            }
            if iter == st.max_iter {
                break;
            }
            self.nt_scaling()?;
            self.factor(false)?;
            // Predictor.
            for i in 0..ml {
                self.dsl[i] = -self.laml[i] * self.laml[i];
            }
            for c in 0..nsoc {
                let l = &self.lamq[3 * c..3 * c + 3];
                let ll = jordan(l, l);
                for (d, v) in self.dsq[3 * c..3 * c + 3].iter_mut().zip(ll) {
                    *d = -v;
                }
            }
            self.solve_newton(true);
            let a_aff = self.max_step(&self.aff).min(1.0);
            let comp = self.gap();
            let mu = comp / degree;
            let gap_aff = {
                let d = &self.aff;
                let mut g = 0.0;
                for i in 0..ml {
                    g += (self.sl[i] + a_aff * d.sl[i]) * (self.zl[i] + a_aff * d.zl[i]);
                }
                for i in 0..3 * nsoc {
                    g += (self.sq[i] + a_aff * d.sq[i]) * (self.zq[i] + a_aff * d.zq[i]);
                }
                g
            };
            let sigma = (gap_aff / comp).clamp(0.0, 1.0).powi(3);
            // Corrector: d_s = −λ∘λ − (W⁻¹Δs_a)∘(WΔz_a) + σμe.
            for i in 0..ml {
                self.dsl[i] += -self.aff.sl[i] * self.aff.zl[i] + sigma * mu;
            }
            for c in 0..nsoc {
                let r = 3 * c..3 * c + 3;
                let u = mat3_vec(&self.wqi[9 * c..9 * c + 9], &self.aff.sq[r.clone()]);
                let v = mat3_vec(&self.wq[9 * c..9 * c + 9], &self.aff.zq[r]);
                let uv = jordan(&u, &v);
                self.dsq[3 * c] += -uv[0] + sigma * mu;
                self.dsq[3 * c + 1] -= uv[1];
                self.dsq[3 * c + 2] -= uv[2];
            }
            self.solve_newton(false);
            let alpha = (0.99 * self.max_step(&self.cor)).min(1.0);
            if alpha < 1e-3 {
                short += 1;
                if short >= 5 {
                    return Err(NativeFailure::Stalled);
                }
            } else {
                short = 0;
            }
            let d = &self.cor;
            axpy(alpha, &d.x, &mut self.x);
            axpy(alpha, &d.y, &mut self.y);
            axpy(alpha, &d.sl, &mut self.sl);
            axpy(alpha, &d.zl, &mut self.zl);
            axpy(alpha, &d.sq, &mut self.sq);
            axpy(alpha, &d.zq, &mut self.zq);
        }
        Err(NativeFailure::MaxIterations)
    }
}

#[cfg(test)]
mod tests {
    use super::super::recruit::{
        ContactInput, FrameProblem, RecruitSolution, Recruiter, ResidualInput,
    };
    use super::*;
    use crate::model::Jacobian;
    use clarabel::solver::SolverStatus;
    use nalgebra::{DMatrix, DVector};

    /// Deterministic pseudo-random numbers in [0, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.next()
        }
        fn subset(&mut self, n: usize, k: usize, always: &[usize]) -> Vec<usize> {
            let mut v: Vec<usize> = always.to_vec();
            while v.len() < k {
                let c = (self.next() * n as f64) as usize % n;
                if !v.contains(&c) {
                    v.push(c);
                }
            }
            v.sort_unstable();
            v
        }
    }

    /// A random program with a known feasible point (strictly inside all cones).
    struct Instance {
        d: DVector<f64>,
        arms: DMatrix<f64>,
        muscle_cols: Vec<Vec<usize>>,
        f0: Vec<f64>,
        contacts: Vec<ContactInput>,
        residual: ResidualInput,
    }

    const NQ: usize = 14;

    fn instance(seed: u64, nm: usize, nc: usize, scale_d: f64) -> Instance {
        let mut r = Lcg(seed);
        let lumbar = [NQ - 3, NQ - 2, NQ - 1];
        let mut arms = DMatrix::zeros(nm, NQ);
        let mut muscle_cols = Vec::new();
        let f0: Vec<f64> = (0..nm).map(|_| r.range(200.0, 2000.0)).collect();
        for m in 0..nm {
            // Muscles act on rows 6..NQ (some touch the lumbar rows too).
            let cols: Vec<usize> = r
                .subset(NQ - 6, 4, &[])
                .into_iter()
                .map(|c| c + 6)
                .collect();
            for &c in &cols {
                arms[(m, c)] = r.range(-0.06, 0.06);
            }
            muscle_cols.push(cols);
        }
        let mu = 0.8;
        let mut x = Vec::new();
        for _ in 0..nm {
            x.push(r.range(0.02, 0.6));
        }
        for _ in 0..3 {
            x.push(r.range(-0.2, 0.2));
        }
        let mut contacts = Vec::new();
        for c in 0..nc {
            let strength = if c % 5 == 4 {
                1e-6
            } else {
                r.range(50.0, 400.0)
            };
            let cols = r.subset(NQ - 3, 9, &[0, 1, 2, 3, 4, 5]);
            let mut j = Jacobian::zeros(NQ);
            for &k in &cols {
                for a in 0..3 {
                    j[(a, k)] = r.range(-1.0, 1.0);
                }
            }
            contacts.push(ContactInput {
                strength,
                jacobian: j,
                cols,
            });
            let n = r.range(0.05, 0.8);
            let ang = r.range(0.0, std::f64::consts::TAU);
            let t = r.range(0.0, 0.7) * mu * n;
            x.extend_from_slice(&[n, t * ang.cos() * 0.7, t * ang.sin() * 0.7]);
        }
        let mut jo = Jacobian::zeros(NQ);
        let mut jr = Jacobian::zeros(NQ);
        for k in 0..NQ {
            for a in 0..3 {
                jo[(a, k)] = r.range(-1.0, 1.0);
                jr[(a, k)] = r.range(-1.0, 1.0);
            }
        }
        let residual = ResidualInput {
            j_origin: jo,
            j_rot: jr,
            force_scale: 700.0,
            moment_scale: 1200.0,
        };
        // d = C x at the feasible point.
        let mut d = DVector::zeros(NQ);
        for m in 0..nm {
            for &k in &muscle_cols[m] {
                d[k] += f0[m] * arms[(m, k)] * x[m];
            }
        }
        for (i, &l) in lumbar.iter().enumerate() {
            d[l] += 700.0 * x[nm + i];
        }
        for (ci, c) in contacts.iter().enumerate() {
            let v = nm + 3 + 3 * ci;
            for &k in &c.cols {
                d[k] += c.strength
                    * (c.jacobian[(2, k)] * x[v]
                        + c.jacobian[(0, k)] * x[v + 1]
                        + c.jacobian[(1, k)] * x[v + 2]);
            }
        }
        d *= scale_d;
        Instance {
            d,
            arms,
            muscle_cols,
            f0,
            contacts,
            residual,
        }
    }

    fn problem<'a>(
        i: &'a Instance,
        friction: FrictionModel,
        exponent: u32,
        residual: bool,
    ) -> FrameProblem<'a> {
        FrameProblem {
            d: &i.d,
            moment_arms: &i.arms,
            muscle_cols: &i.muscle_cols,
            f0: &i.f0,
            lumbar: [NQ - 3, NQ - 2, NQ - 1],
            lumbar_strength: 700.0,
            contacts: &i.contacts,
            residual: residual.then_some(&i.residual),
            friction,
            mu: 0.8,
            exponent,
            contact_upper_bound: true,
        }
    }

    fn reference() -> Recruiter {
        let mut r = Recruiter::new();
        r.reference = true;
        r
    }

    /// Largest violation of the bounds and friction constraints (normalised units).
    fn violation(pr: &FrameProblem, s: &RecruitSolution) -> f64 {
        let mut v: f64 = 0.0;
        for (f, f0) in s.muscle_force.iter().zip(pr.f0) {
            let a = f / f0;
            v = v.max(-a).max(a - 1.0);
        }
        let cap = if pr.contact_upper_bound {
            1.0
        } else {
            f64::INFINITY
        };
        for (f, c) in s.contact_force.iter().zip(pr.contacts) {
            let (x, y, n) = (f.x / c.strength, f.y / c.strength, f.z / c.strength);
            match pr.friction {
                FrictionModel::Cone => v = v.max(n - cap).max(x.hypot(y) - pr.mu * n),
                FrictionModel::Pyramid => {
                    v = v
                        .max(n - cap)
                        .max(x.abs() - pr.mu * n)
                        .max(y.abs() - pr.mu * n)
                }
                // five actuators in [0, N]: the normal sums them
                FrictionModel::Actuators => {
                    v = v.max(n - 5.0 * cap).max(x.abs() + y.abs() - pr.mu * n)
                }
            }
        }
        v
    }

    /// Native vs reference on one program; returns the native iterations.
    fn compare(pr: &FrameProblem, what: &str) -> u32 {
        let mut nat = Recruiter::with_native(true);
        let a = nat.solve(pr);
        assert_eq!(
            nat.native_solved, 1,
            "{what}: native failed ({:?})",
            nat.last_native_failure
        );
        assert_eq!(a.status, SolverStatus::Solved);
        let b = reference().solve(pr);
        assert!(b.ok(), "{what}: reference {:?}", b.status);
        let rel = (a.objective - b.objective).abs() / b.objective.abs().max(1e-12);
        assert!(
            rel < 1e-6,
            "{what}: objective {} vs {} (rel {rel:.1e})",
            a.objective,
            b.objective
        );
        for (m, f0) in pr.f0.iter().enumerate() {
            let e = (a.muscle_force[m] - b.muscle_force[m]).abs() / f0;
            assert!(e < 1e-4, "{what}: muscle {m} differs by {e:.1e} F0");
        }
        let total = |s: &RecruitSolution| s.contact_force.iter().sum::<nalgebra::Vector3<f64>>();
        let strength: f64 = pr.contacts.iter().map(|c| c.strength).sum::<f64>().max(1.0);
        let e = (total(&a) - total(&b)).amax() / strength;
        assert!(
            e < 1e-4,
            "{what}: total contact force differs by {e:.1e} ΣN"
        );
        for (k, (fa, fb)) in a.contact_force.iter().zip(&b.contact_force).enumerate() {
            let e = (fa - fb).amax() / pr.contacts[k].strength.max(1.0);
            assert!(e < 1e-3, "{what}: contact {k} differs by {e:.1e} N_c");
        }
        let scale = pr.d.amax().max(1.0);
        assert!(
            a.eom_residual / scale < 1e-6,
            "{what}: EoM residual {:.1e}",
            a.eom_residual / scale
        );
        let v = violation(pr, &a);
        assert!(v < 1e-9, "{what}: constraint violation {v:.1e}");
        a.iterations
    }

    #[test]
    fn random_feasible_programs_match_clarabel() {
        let mut iters = Vec::new();
        for seed in 0..6u64 {
            let inst = instance(1000 + seed, 30, 10, 1.0);
            for friction in [FrictionModel::Pyramid, FrictionModel::Cone] {
                for p in [2, 3] {
                    for residual in [false, true] {
                        let pr = problem(&inst, friction, p, residual);
                        let what = format!("seed {seed} {friction:?} p={p} residual={residual}");
                        iters.push(compare(&pr, &what));
                    }
                }
            }
        }
        let mean = iters.iter().sum::<u32>() as f64 / iters.len() as f64;
        eprintln!(
            "native iterations: mean {mean:.1}, max {:?}",
            iters.iter().max()
        );
    }

    #[test]
    fn uncapped_contacts_match_clarabel_and_carry_past_their_strength() {
        // `contact_upper_bound` off (AnyBody's UpperBoundOnOff = Off): the same optimum
        // as Clarabel for every friction model (the five actuators through their
        // muscle form, uncapped), and contact forces beyond the strength where the
        // right-hand side demands it.
        let mut beyond = 0;
        for seed in 0..4u64 {
            for scale in [1.0, 4.0] {
                let inst = instance(2000 + seed, 20, 6, scale);
                for friction in [
                    FrictionModel::Pyramid,
                    FrictionModel::Cone,
                    FrictionModel::Actuators,
                ] {
                    for p in [2, 3] {
                        let mut pr = problem(&inst, friction, p, true);
                        pr.contact_upper_bound = false;
                        let what = format!("seed {seed} ×{scale} {friction:?} p={p} uncapped");
                        compare(&pr, &what);
                        let s = Recruiter::with_native(true).solve(&pr);
                        beyond += s
                            .contact_force
                            .iter()
                            .zip(pr.contacts)
                            .filter(|(f, c)| {
                                f.z > 1.01
                                    * c.strength
                                    * if friction == FrictionModel::Actuators {
                                        5.0
                                    } else {
                                        1.0
                                    }
                            })
                            .count();
                    }
                }
            }
        }
        assert!(beyond > 0, "no contact ever exceeded its strength");
    }

    #[test]
    fn chol3_and_jordan_helpers() {
        let m = [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        let l = chol3(&m).unwrap();
        let v = [0.3, -1.2, 2.5];
        let x = chol3_solve(&l, &v);
        let back = mat3_vec(&m, &x);
        for k in 0..3 {
            assert!((back[k] - v[k]).abs() < 1e-14);
        }
        let l = [2.0, 0.5, -0.3];
        let v = [0.7, -1.1, 0.4];
        let u = jordan_div(&l, &v);
        let back = jordan(&l, &u);
        for k in 0..3 {
            assert!((back[k] - v[k]).abs() < 1e-14);
        }
        // Step to the boundary lands on it.
        let s = [1.0, 0.2, 0.1];
        let d = [-0.5, 0.9, 0.3];
        let a = soc_step(&s, &d);
        let p = [s[0] + a * d[0], s[1] + a * d[1], s[2] + a * d[2]];
        assert!((p[0] - p[1].hypot(p[2])).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn infeasible_programs_fall_back_to_clarabel() {
        // Ten times the feasible right-hand side: beyond the muscles' and contacts'
        // bounds; the native solver gives up and Clarabel's certificate is returned.
        let inst = instance(77, 30, 10, 10.0);
        let pr = problem(&inst, FrictionModel::Cone, 3, false);
        let mut nat = Recruiter::with_native(true);
        let s = nat.solve(&pr);
        assert_eq!(nat.native_fallbacks, 1);
        assert_eq!(s.status, SolverStatus::PrimalInfeasible);
        // No contacts: the pelvis rows have no actuator at all.
        let mut inst = instance(78, 30, 0, 1.0);
        inst.d[0] = 100.0;
        let pr = problem(&inst, FrictionModel::Cone, 3, false);
        let mut ns = NativeSolver::new();
        assert_eq!(ns.solve(&pr), Err(NativeFailure::ZeroRow));
        // With residual actuators the same frame is solvable, natively.
        let pr = problem(&inst, FrictionModel::Cone, 3, true);
        compare(&pr, "no contacts, residuals");
    }

    // ----- the bundled real trial -----

    /// The bundled trial's context seen as dynamics inputs.
    struct Real {
        model: &'static crate::model::Model,
        muscles: &'static crate::muscle::MuscleSet,
        q: &'static [Vec<f64>],
        rate: f64,
        subject: super::super::SubjectScale,
    }

    fn real() -> Real {
        let ctx = crate::testdata::bundled();
        Real {
            q: &ctx.reference.ik.q_filtered,
            rate: ctx.trial.marker_rate_hz,
            subject: ctx.subject,
            model: &ctx.reference.model,
            muscles: &ctx.muscles,
        }
    }

    /// Every frame of the real trial, native (with fallback) vs the tight Clarabel
    /// reference, through the whole per-frame pipeline ([`super::super::FrameSolver`]).
    fn real_trial_matches(friction: FrictionModel, p: u32) {
        use super::super::{progression_direction, FrameSolver};
        use crate::numeric::spline::TrajectorySpline;
        let r = real();
        let s = crate::dynamics::DynamicsSettings::recruitment(friction, p);
        let spline = TrajectorySpline::new(r.q, r.rate);
        let ex = progression_direction(r.model, r.q);
        let mut fa = FrameSolver::new(r.model, r.muscles, r.subject, &s).unwrap();
        fa.recruiter = Recruiter::with_native(true);
        let mut fb = FrameSolver::new(r.model, r.muscles, r.subject, &s).unwrap();
        fb.recruiter = reference();
        let (mut worst_obj, mut worst_f, mut worst_m, mut worst_eom, mut worst_v) =
            (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut iters = (0u32, 0u32);
        let mut fallback_frames = Vec::new();
        for i in 0..r.q.len() {
            let st = spline.state(i);
            let a = fa.solve_state(i, 0.0, &st, &ex);
            let b = fb.solve_state(i, 0.0, &st, &ex);
            if fa.recruiter.last_native_failure.is_some() {
                // Clarabel (production settings) solved this frame's final program.
                fallback_frames.push(i);
                continue;
            }
            let what = format!("{friction:?} p={p} frame {i}");
            assert_eq!(a.solver.attempts, b.solver.attempts, "{what}");
            assert!(a.solver.status.ok() && b.solver.status.ok(), "{what}");
            iters.0 += a.solver.iterations;
            iters.1 += b.solver.iterations;
            worst_obj = worst_obj.max((a.objective - b.objective).abs() / b.objective.abs());
            for (fa, fb) in a.feet.iter().zip(&b.feet) {
                for k in 0..3 {
                    worst_f = worst_f.max((fa.force[k] - fb.force[k]).abs());
                }
            }
            for (x, y) in a.activation.iter().zip(&b.activation) {
                worst_m = worst_m.max((x - y).abs());
                worst_v = worst_v.max(-x).max(x - 1.0);
            }
            for c in &a.contacts {
                let [x, y, z] = c.force.map(|v| v / c.strength);
                // the normal force's bound: one actuator of strength N, or five
                let z_max = if friction == FrictionModel::Actuators {
                    5.0
                } else {
                    1.0
                };
                worst_v = worst_v.max(z - z_max);
                worst_v = worst_v.max(match friction {
                    FrictionModel::Cone => x.hypot(y) - s.recruit.friction_mu * z,
                    FrictionModel::Pyramid => x.abs().max(y.abs()) - s.recruit.friction_mu * z,
                    FrictionModel::Actuators => x.abs() + y.abs() - s.recruit.friction_mu * z,
                });
            }
            worst_eom = worst_eom.max(a.eom_residual_rel);
        }
        let n = r.q.len() as f64;
        eprintln!(
            "real {friction:?} p={p}: native solved {} fell back {} (of {} programs); \
             iterations native {:.1} vs Clarabel {:.1} per frame; worst: objective {worst_obj:.1e} rel, \
             foot force {worst_f:.1e} BW, activation {worst_m:.1e}, EoM {worst_eom:.1e} rel, \
             violation {worst_v:.1e}",
            fa.recruiter.native_solved,
            fa.recruiter.native_fallbacks,
            fa.recruiter.native_solved + fa.recruiter.native_fallbacks,
            iters.0 as f64 / n,
            iters.1 as f64 / n,
        );
        eprintln!("  frames whose final program fell back to Clarabel: {fallback_frames:?}");
        assert!(worst_obj < 1e-6, "objective {worst_obj:.1e}");
        assert!(worst_f < 1e-4, "foot force {worst_f:.1e} BW");
        // Activations: p = 3 is flat near a = 0 (the objective's change is O(a³)), so an
        // objective accurate to δ leaves activation differences up to O(δ^(1/3)): measured
        // 1.5e-4 (pyramid p = 3) and 6.9e-4 (actuators p = 3, objective 2.5e-8 relative,
        // after the IK's marker order became the set file's).
        assert!(worst_m < 1e-3, "activation {worst_m:.1e}");
        assert!(worst_eom < 1e-6, "EoM residual {worst_eom:.1e}");
        assert!(worst_v < 1e-9, "constraint violation {worst_v:.1e}");
        // Fallbacks: the infeasible first attempts (Clarabel's certificate is needed) plus
        // at most 3 % of the programs (known: the last residual-actuator frames of the
        // trial, where the native dual residual stalls just above tolerance).
        let frames_with_retry = fb.recruiter.reused + fb.recruiter.built - r.q.len();
        let programs = fa.recruiter.native_solved + fa.recruiter.native_fallbacks;
        assert!(
            fa.recruiter.native_fallbacks <= frames_with_retry + programs * 3 / 100,
            "{} fallbacks, {frames_with_retry} infeasible first attempts",
            fa.recruiter.native_fallbacks
        );
    }

    #[test]
    fn real_trial_native_matches_clarabel_cone_p3() {
        real_trial_matches(FrictionModel::Cone, 3);
    }

    #[test]
    fn real_trial_native_matches_clarabel_all_other_variants() {
        real_trial_matches(FrictionModel::Cone, 2);
        real_trial_matches(FrictionModel::Pyramid, 3);
        real_trial_matches(FrictionModel::Pyramid, 2);
    }

    /// The five-actuator contact model goes to the native solver as extra muscles
    /// ([`super::super::recruit`]); same agreement with the tight Clarabel reference.
    #[test]
    fn real_trial_native_matches_clarabel_actuators() {
        real_trial_matches(FrictionModel::Actuators, 3);
        real_trial_matches(FrictionModel::Actuators, 2);
    }
}
