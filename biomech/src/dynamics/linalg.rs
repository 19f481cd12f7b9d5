//! Small dense linear algebra of the native interior-point solver: vector kernels,
//! 3×3 products and Cholesky factors, the Jordan algebra of the second-order cone and
//! its step length, and an in-place dense Cholesky factorisation and solve.

/// `x > 0` (false for NaN).
#[inline]
pub(super) fn positive(x: f64) -> bool {
    x > 0.0
}

#[inline]
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[inline]
pub(super) fn inf_norm(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m, v| m.max(v.abs()))
}

#[inline]
pub(super) fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

#[inline]
pub(super) fn mat3_vec(m: &[f64], v: &[f64]) -> [f64; 3] {
    [
        m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
        m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
        m[6] * v[0] + m[7] * v[1] + m[8] * v[2],
    ]
}

#[inline]
pub(super) fn mat3_mul(a: &[f64], b: &[f64]) -> [f64; 9] {
    let mut c = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            c[3 * i + j] = (0..3).map(|k| a[3 * i + k] * b[3 * k + j]).sum();
        }
    }
    c
}

/// Cholesky factor `L` (row-major, lower) of a symmetric positive definite 3×3 matrix.
#[inline]
pub(super) fn chol3(m: &[f64; 9]) -> Option<[f64; 9]> {
    let l00 = m[0].sqrt();
    if !positive(l00) {
        return None;
    }
    let l10 = m[3] / l00;
    let l20 = m[6] / l00;
    let d1 = m[4] - l10 * l10;
    if !positive(d1) {
        return None;
    }
    let l11 = d1.sqrt();
    let l21 = (m[7] - l20 * l10) / l11;
    let d2 = m[8] - l20 * l20 - l21 * l21;
    if !positive(d2) {
        return None;
    }
    Some([l00, 0.0, 0.0, l10, l11, 0.0, l20, l21, d2.sqrt()])
}

/// `L⁻¹ v`.
#[inline]
pub(super) fn chol3_forward(l: &[f64], v: &[f64]) -> [f64; 3] {
    let w0 = v[0] / l[0];
    let w1 = (v[1] - l[3] * w0) / l[4];
    let w2 = (v[2] - l[6] * w0 - l[7] * w1) / l[8];
    [w0, w1, w2]
}

/// `(L Lᵀ)⁻¹ v`.
#[inline]
pub(super) fn chol3_solve(l: &[f64], v: &[f64]) -> [f64; 3] {
    let w = chol3_forward(l, v);
    let x2 = w[2] / l[8];
    let x1 = (w[1] - l[7] * x2) / l[4];
    let x0 = (w[0] - l[3] * x1 - l[6] * x2) / l[0];
    [x0, x1, x2]
}

/// Jordan product of the second-order cone: `(uᵀv, u₀v₁ + v₀u₁)`.
#[inline]
pub(super) fn jordan(u: &[f64], v: &[f64]) -> [f64; 3] {
    [
        u[0] * v[0] + u[1] * v[1] + u[2] * v[2],
        u[0] * v[1] + v[0] * u[1],
        u[0] * v[2] + v[0] * u[2],
    ]
}

/// `λ ⋄ v`: the `u` with `λ ∘ u = v` (λ in the interior of the cone).
#[inline]
pub(super) fn jordan_div(l: &[f64], v: &[f64]) -> [f64; 3] {
    let det = l[0] * l[0] - l[1] * l[1] - l[2] * l[2];
    let u0 = (l[0] * v[0] - l[1] * v[1] - l[2] * v[2]) / det;
    [u0, (v[1] - l[1] * u0) / l[0], (v[2] - l[2] * u0) / l[0]]
}

/// Largest `α ≥ 0` with `u + α d` in the second-order cone (∞ if unbounded): the
/// smallest positive root of `(u₀ + αd₀)² − ‖u₁ + αd₁‖²`.
#[inline]
pub(super) fn soc_step(u: &[f64], d: &[f64]) -> f64 {
    let a = d[0] * d[0] - d[1] * d[1] - d[2] * d[2];
    let b = u[0] * d[0] - u[1] * d[1] - u[2] * d[2];
    let c = u[0] * u[0] - u[1] * u[1] - u[2] * u[2];
    if c <= 0.0 {
        return 0.0;
    }
    let scale = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let mut best = f64::INFINITY;
    if a.abs() <= 1e-14 * scale {
        if b < 0.0 {
            best = -c / (2.0 * b);
        }
    } else {
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let q = -(b + b.signum() * disc.sqrt());
            for r in [q / a, if q != 0.0 { c / q } else { f64::INFINITY }] {
                if r > 0.0 {
                    best = best.min(r);
                }
            }
        }
    }
    // The linear condition u₀ + αd₀ ≥ 0 (guards rounding at the apex).
    if d[0] < 0.0 {
        best = best.min(-u[0] / d[0]);
    }
    best
}

/// In-place Cholesky of the lower triangle of an n×n row-major matrix.
#[inline]
pub(super) fn cholesky_in_place(a: &mut [f64], n: usize) -> Option<()> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !positive(d) {
            return None;
        }
        let ljj = d.sqrt();
        a[j * n + j] = ljj;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / ljj;
        }
    }
    Some(())
}

/// Solve `L Lᵀ x = b` in place with the factor of [`cholesky_in_place`].
#[inline]
pub(super) fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}
