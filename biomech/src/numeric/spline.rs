//! Interpolating cubic splines of uniformly sampled coordinates with analytic first and
//! second derivatives (thesis §3.1.3: "analytic differentiation of splined trajectories").
//!
//! For samples `y_0 … y_{n−1}` at `t_i = t_0 + i·h`, the spline is C² and piecewise cubic,
//! written with the knot second derivatives `m_i`:
//!
//! `s(t) = m_i (t_{i+1}−t)³/6h + m_{i+1} (t−t_i)³/6h + (y_i/h − m_i h/6)(t_{i+1}−t)
//!        + (y_{i+1}/h − m_{i+1} h/6)(t−t_i)`,
//!
//! with the interior conditions `m_{i−1} + 4 m_i + m_{i+1} = 6 (y_{i−1} − 2y_i + y_{i+1})/h²`
//! and **not-a-knot** end conditions (third derivative continuous at `t_1` and `t_{n−2}`,
//! i.e. `m_0 = 2m_1 − m_2`, `m_{n−1} = 2m_{n−2} − m_{n−3}` on a uniform grid), so the ends are
//! not forced to zero acceleration (a natural spline would be wrong for inverse dynamics at
//! the trial ends). With the not-a-knot substitution the first and last interior rows become
//! `6 m_1 = r_1` and `6 m_{n−2} = r_{n−2}`, and the rest is tridiagonal (Thomas algorithm).
//! Fewer than 4 samples: a parabola (3) or a line (2) or a constant (1).

/// One uniformly sampled, C² cubic spline.
#[derive(Debug, Clone, PartialEq)]
pub struct CubicSpline {
    t0: f64,
    h: f64,
    y: Vec<f64>,
    /// Second derivatives at the knots.
    m: Vec<f64>,
}

impl CubicSpline {
    /// Interpolate `y` sampled at `t0 + i·h` (`h > 0`).
    pub fn new(t0: f64, h: f64, y: &[f64]) -> Self {
        assert!(h > 0.0 && h.is_finite(), "spline step must be > 0");
        assert!(!y.is_empty(), "spline needs at least one sample");
        let n = y.len();
        let mut m = vec![0.0; n];
        if n == 3 {
            let c = (y[0] - 2.0 * y[1] + y[2]) / (h * h);
            m.iter_mut().for_each(|v| *v = c);
        } else if n >= 4 {
            let r = |i: usize| 6.0 * (y[i - 1] - 2.0 * y[i] + y[i + 1]) / (h * h);
            // Unknowns m_1 … m_{n−2}; rows 1 and n−2 are decoupled (6 m = r).
            let k = n - 2;
            let mut diag = vec![4.0; k];
            let mut rhs: Vec<f64> = (1..n - 1).map(r).collect();
            let mut sub = vec![1.0; k]; // coefficient of m_{i−1}
            let mut sup = vec![1.0; k]; // coefficient of m_{i+1}
            diag[0] = 6.0;
            sup[0] = 0.0;
            diag[k - 1] = 6.0;
            sub[k - 1] = 0.0;
            // Thomas algorithm.
            for i in 1..k {
                let w = sub[i] / diag[i - 1];
                diag[i] -= w * sup[i - 1];
                rhs[i] -= w * rhs[i - 1];
            }
            let mut x = vec![0.0; k];
            x[k - 1] = rhs[k - 1] / diag[k - 1];
            for i in (0..k - 1).rev() {
                x[i] = (rhs[i] - sup[i] * x[i + 1]) / diag[i];
            }
            m[1..n - 1].copy_from_slice(&x);
            m[0] = 2.0 * m[1] - m[2];
            m[n - 1] = 2.0 * m[n - 2] - m[n - 3];
        }
        CubicSpline {
            t0,
            h,
            y: y.to_vec(),
            m,
        }
    }

    /// Time of the first and last sample.
    pub fn span(&self) -> (f64, f64) {
        (self.t0, self.t0 + self.h * (self.y.len() - 1) as f64)
    }

    /// Value, first and second derivative at `t` (extrapolated with the end cubic outside
    /// the span).
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        let n = self.y.len();
        if n == 1 {
            return (self.y[0], 0.0, 0.0);
        }
        if n == 2 {
            let d = (self.y[1] - self.y[0]) / self.h;
            return (self.y[0] + d * (t - self.t0), d, 0.0);
        }
        let h = self.h;
        let u = (t - self.t0) / h;
        let i = (u.floor().max(0.0) as usize).min(n - 2);
        let a = self.t0 + h * i as f64;
        let (y0, y1, m0, m1) = (self.y[i], self.y[i + 1], self.m[i], self.m[i + 1]);
        let l = a + h - t; // t_{i+1} − t
        let r = t - a; // t − t_i
        let v = m0 * l.powi(3) / (6.0 * h)
            + m1 * r.powi(3) / (6.0 * h)
            + (y0 / h - m0 * h / 6.0) * l
            + (y1 / h - m1 * h / 6.0) * r;
        let d = -m0 * l * l / (2.0 * h) + m1 * r * r / (2.0 * h) - (y0 / h - m0 * h / 6.0)
            + (y1 / h - m1 * h / 6.0);
        let dd = (m0 * l + m1 * r) / h;
        (v, d, dd)
    }
}

/// Splines of all generalized coordinates of a trial.
#[derive(Debug, Clone)]
pub struct TrajectorySpline {
    /// One spline per coordinate.
    pub coords: Vec<CubicSpline>,
    /// Sampling rate (Hz).
    pub rate_hz: f64,
    /// Number of samples.
    pub n_frames: usize,
}

/// q, q̇, q̈ at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub qdd: Vec<f64>,
}

impl TrajectorySpline {
    /// From `samples[frame][coord]` at `rate_hz`, time of frame 0 = 0.
    pub fn new(samples: &[Vec<f64>], rate_hz: f64) -> Self {
        assert!(!samples.is_empty(), "no samples");
        let nq = samples[0].len();
        let h = 1.0 / rate_hz;
        let coords = (0..nq)
            .map(|k| {
                let y: Vec<f64> = samples.iter().map(|s| s[k]).collect();
                CubicSpline::new(0.0, h, &y)
            })
            .collect();
        TrajectorySpline {
            coords,
            rate_hz,
            n_frames: samples.len(),
        }
    }

    /// State at time `t` (s).
    pub fn state_at(&self, t: f64) -> State {
        let nq = self.coords.len();
        let mut s = State {
            q: vec![0.0; nq],
            qd: vec![0.0; nq],
            qdd: vec![0.0; nq],
        };
        for (k, c) in self.coords.iter().enumerate() {
            let (v, d, dd) = c.eval(t);
            s.q[k] = v;
            s.qd[k] = d;
            s.qdd[k] = dd;
        }
        s
    }

    /// State at sample `frame`.
    pub fn state(&self, frame: usize) -> State {
        self.state_at(frame as f64 / self.rate_hz)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_cubics_exactly_with_analytic_derivatives() {
        // Not-a-knot reproduces any cubic exactly: tolerance 1e-9.
        let f = |t: f64| 0.3 - 1.2 * t + 0.7 * t * t - 2.1 * t.powi(3);
        let df = |t: f64| -1.2 + 1.4 * t - 6.3 * t * t;
        let ddf = |t: f64| 1.4 - 12.6 * t;
        let h = 0.01;
        let y: Vec<f64> = (0..50).map(|i| f(i as f64 * h)).collect();
        let s = CubicSpline::new(0.0, h, &y);
        for k in 0..200 {
            let t = k as f64 * 0.49 / 200.0;
            let (v, d, dd) = s.eval(t);
            assert!((v - f(t)).abs() < 1e-9, "{t} {v}");
            assert!((d - df(t)).abs() < 1e-7, "{t} {d} {}", df(t));
            assert!((dd - ddf(t)).abs() < 1e-5, "{t} {dd} {}", ddf(t));
        }
    }

    #[test]
    fn sine_derivatives_converge() {
        // 100 Hz samples of a 1 Hz sine: q̈ error < 0.5 % of its amplitude in the interior.
        let w = std::f64::consts::TAU;
        let h = 0.01;
        let y: Vec<f64> = (0..201).map(|i| (w * i as f64 * h).sin()).collect();
        let s = CubicSpline::new(0.0, h, &y);
        for k in 20..180 {
            let t = k as f64 * h + 0.003;
            let (_, d, dd) = s.eval(t);
            assert!((d - w * (w * t).cos()).abs() < 1e-3 * w, "{t}");
            assert!((dd + w * w * (w * t).sin()).abs() < 5e-3 * w * w, "{t}");
        }
    }
}
