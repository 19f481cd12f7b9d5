//! Zero-phase low-pass filtering: 2nd-order Butterworth + forward–backward (`filtfilt`).
//!
//! # Design (bilinear transform with prewarping)
//!
//! The analog prototype is `H(s) = ωc² / (s² + √2 ωc s + ωc²)`. With the prewarped
//! cutoff `K = tan(π fc / fs)` (so that the digital −3 dB point lands exactly on `fc`)
//! the bilinear transform `s = (1 − z⁻¹)/(1 + z⁻¹)` (scaled by `1/K`) gives
//!
//! ```text
//!   D  = 1 + √2 K + K²
//!   b  = [K², 2K², K²] / D
//!   a  = [1, 2(K² − 1)/D, (1 − √2 K + K²)/D]
//! ```
//!
//! which matches `scipy.signal.butter(2, fc, fs=fs)`. The magnitude response is
//! `|H(e^{jω})|² = 1 / (1 + (tan(ω/2)/K)⁴)` with `ω = 2π f / fs`.
//!
//! # Zero phase
//!
//! [`filtfilt`] runs the filter forward, then backward over the reversed output, so
//! the phase cancels and the magnitude is squared: the effective response is
//! `|H|²` (−6 dB at `fc`). Edges are handled as in `scipy.signal.filtfilt` with the
//! default `padtype="odd"`: the signal is extended at both ends by an odd reflection
//! about its end samples (`2 x₀ − x[k]`), `padlen = 3·max(len(a), len(b)) = 9`, and
//! each pass starts from the filter's steady-state initial conditions for a step of
//! height equal to the first sample of that pass (`lfilter_zi · x₀`). For order 2 the
//! steady state of the transposed direct form II is, with DC gain `g = Σb / Σa`:
//! `z₁ = b₂ − a₂ g`, `z₀ = b₁ − a₁ g + z₁`.
//!
//! NaN samples propagate; fill gaps first (see `trial::gaps`).

/// Errors of the filter module.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// Cutoff must satisfy 0 < fc < fs/2.
    #[error("filter cutoff {cutoff_hz} Hz invalid for sampling rate {sample_rate_hz} Hz (need 0 < fc < fs/2)")]
    BadCutoff { cutoff_hz: f64, sample_rate_hz: f64 },
    /// `filtfilt` needs more samples than the padding length.
    #[error("signal of {len} samples is too short for filtfilt (needs more than {padlen})")]
    TooShort { len: usize, padlen: usize },
}

/// Second-order IIR section `a₀ y[n] = Σ b_k x[n−k] − Σ_{k≥1} a_k y[n−k]`, `a₀ = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    /// Numerator coefficients b₀, b₁, b₂.
    pub b: [f64; 3],
    /// Denominator coefficients a₀ (= 1), a₁, a₂.
    pub a: [f64; 3],
}

impl Biquad {
    /// 2nd-order Butterworth low-pass with cutoff `cutoff_hz` at rate `sample_rate_hz`
    /// (bilinear transform with prewarping; see module docs).
    pub fn butterworth_lowpass(cutoff_hz: f64, sample_rate_hz: f64) -> Result<Self, FilterError> {
        if !(cutoff_hz > 0.0 && sample_rate_hz > 0.0 && cutoff_hz < 0.5 * sample_rate_hz) {
            return Err(FilterError::BadCutoff {
                cutoff_hz,
                sample_rate_hz,
            });
        }
        let k = (std::f64::consts::PI * cutoff_hz / sample_rate_hz).tan();
        let s2 = std::f64::consts::SQRT_2;
        let d = 1.0 + s2 * k + k * k;
        let k2 = k * k / d;
        Ok(Biquad {
            b: [k2, 2.0 * k2, k2],
            a: [1.0, 2.0 * (k * k - 1.0) / d, (1.0 - s2 * k + k * k) / d],
        })
    }

    /// |H(e^{jω})|² of one pass at frequency `f_hz` for sampling rate `fs_hz`.
    pub fn magnitude_squared(&self, f_hz: f64, fs_hz: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI * f_hz / fs_hz;
        let (c1, s1) = (w.cos(), -w.sin());
        let (c2, s2) = ((2.0 * w).cos(), -(2.0 * w).sin());
        let num_re = self.b[0] + self.b[1] * c1 + self.b[2] * c2;
        let num_im = self.b[1] * s1 + self.b[2] * s2;
        let den_re = self.a[0] + self.a[1] * c1 + self.a[2] * c2;
        let den_im = self.a[1] * s1 + self.a[2] * s2;
        (num_re * num_re + num_im * num_im) / (den_re * den_re + den_im * den_im)
    }

    /// Steady-state state vector of the transposed direct form II for a unit step
    /// (scipy's `lfilter_zi`).
    fn zi(&self) -> [f64; 2] {
        let g = (self.b[0] + self.b[1] + self.b[2]) / (self.a[0] + self.a[1] + self.a[2]);
        let z1 = self.b[2] - self.a[2] * g;
        let z0 = self.b[1] - self.a[1] * g + z1;
        [z0, z1]
    }

    /// One causal pass in place, starting from state `z`.
    fn lfilter_in_place(&self, x: &mut [f64], mut z: [f64; 2]) {
        let [b0, b1, b2] = self.b;
        let (a1, a2) = (self.a[1], self.a[2]);
        for v in x.iter_mut() {
            let xi = *v;
            let y = b0 * xi + z[0];
            z[0] = b1 * xi - a1 * y + z[1];
            z[1] = b2 * xi - a2 * y;
            *v = y;
        }
    }
}

/// Padding length used by [`filtfilt`] (scipy default: `3·max(len(a), len(b))`).
pub const FILTFILT_PADLEN: usize = 9;

/// Zero-phase forward–backward filtering of one signal (scipy `filtfilt`, odd padding).
pub fn filtfilt(f: &Biquad, x: &[f64]) -> Result<Vec<f64>, FilterError> {
    let n = x.len();
    let p = FILTFILT_PADLEN;
    if n <= p {
        return Err(FilterError::TooShort { len: n, padlen: p });
    }
    let mut ext = Vec::with_capacity(n + 2 * p);
    for k in (1..=p).rev() {
        ext.push(2.0 * x[0] - x[k]);
    }
    ext.extend_from_slice(x);
    for k in 1..=p {
        ext.push(2.0 * x[n - 1] - x[n - 1 - k]);
    }
    let zi = f.zi();
    let x0 = ext[0];
    f.lfilter_in_place(&mut ext, [zi[0] * x0, zi[1] * x0]);
    ext.reverse();
    let y0 = ext[0];
    f.lfilter_in_place(&mut ext, [zi[0] * y0, zi[1] * y0]);
    ext.reverse();
    Ok(ext[p..p + n].to_vec())
}

/// Zero-phase low-pass of one signal: `filtfilt` with a 2nd-order Butterworth.
pub fn lowpass(x: &[f64], cutoff_hz: f64, sample_rate_hz: f64) -> Result<Vec<f64>, FilterError> {
    let f = Biquad::butterworth_lowpass(cutoff_hz, sample_rate_hz)?;
    filtfilt(&f, x)
}

/// Zero-phase low-pass applied to each column of a row-major table
/// (`rows[frame][column]`), e.g. marker coordinates or joint angles over time.
pub fn lowpass_columns<const C: usize>(
    rows: &[[f64; C]],
    cutoff_hz: f64,
    sample_rate_hz: f64,
) -> Result<Vec<[f64; C]>, FilterError> {
    let f = Biquad::butterworth_lowpass(cutoff_hz, sample_rate_hz)?;
    let mut out = vec![[0.0; C]; rows.len()];
    for c in 0..C {
        let col: Vec<f64> = rows.iter().map(|r| r[c]).collect();
        let y = filtfilt(&f, &col)?;
        for (o, v) in out.iter_mut().zip(y) {
            o[c] = v;
        }
    }
    Ok(out)
}

/// Zero-phase low-pass applied to each of several equally long series in place.
pub fn lowpass_series(
    series: &mut [Vec<f64>],
    cutoff_hz: f64,
    sample_rate_hz: f64,
) -> Result<(), FilterError> {
    let f = Biquad::butterworth_lowpass(cutoff_hz, sample_rate_hz)?;
    for s in series.iter_mut() {
        *s = filtfilt(&f, s)?;
    }
    Ok(())
}

/// Local linear regression smoother (LOESS of degree 1 with the tricube kernel): at each
/// sample the value of the weighted least-squares line through the samples within
/// `half_width` samples, weighted `(1 − (d/h)³)³` with `h = half_width + 1`. Unlike a
/// recursive filter it needs no padding: near the ends the line extrapolates the local
/// trend, and a linear signal passes unchanged. A `half_width` far beyond the series
/// length gives (nearly equal weights) the global least-squares line.
pub fn local_linear(x: &[f64], half_width: usize) -> Vec<f64> {
    let n = x.len();
    let h = (half_width + 1) as f64;
    (0..n)
        .map(|i| {
            let a = i.saturating_sub(half_width);
            let b = (i + half_width + 1).min(n);
            let (mut sw, mut st, mut stt, mut sx, mut stx) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for (j, &v) in x.iter().enumerate().take(b).skip(a) {
                let d = j as f64 - i as f64;
                let u = (d.abs() / h).min(1.0);
                let w = (1.0 - u * u * u).powi(3);
                sw += w;
                st += w * d;
                stt += w * d * d;
                sx += w * v;
                stx += w * d * v;
            }
            // Value at d = 0 of the weighted line: (sx·stt − st·stx) / (sw·stt − st²).
            let det = sw * stt - st * st;
            if det.abs() <= 1e-12 * sw * stt.max(1.0) {
                sx / sw
            } else {
                (sx * stt - st * stx) / det
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn sine(f: f64, fs: f64, n: usize, phase: f64) -> Vec<f64> {
        (0..n)
            .map(|i| (2.0 * PI * f * i as f64 / fs + phase).sin())
            .collect()
    }

    /// Amplitude of the fit `A sin + B cos` at frequency f over the interior samples.
    fn amplitude_phase(x: &[f64], f: f64, fs: f64, lo: usize, hi: usize) -> (f64, f64) {
        let (mut ss, mut sc, mut cc, mut xs, mut xc) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (i, &v) in x.iter().enumerate().take(hi).skip(lo) {
            let w = 2.0 * PI * f * i as f64 / fs;
            let (s, c) = (w.sin(), w.cos());
            ss += s * s;
            sc += s * c;
            cc += c * c;
            xs += v * s;
            xc += v * c;
        }
        let det = ss * cc - sc * sc;
        let a = (xs * cc - xc * sc) / det;
        let b = (xc * ss - xs * sc) / det;
        ((a * a + b * b).sqrt(), b.atan2(a))
    }

    #[test]
    fn local_linear_keeps_lines_and_damps_a_stride() {
        // A line passes unchanged, to the ends.
        let line: Vec<f64> = (0..300).map(|i| 0.3 + 0.01 * i as f64).collect();
        for (a, b) in local_linear(&line, 80).iter().zip(&line) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        // A 0.9 Hz oscillation (a stride, at 100 Hz) on a line, half-width 2 s: the
        // interior keeps under 3 % of the oscillation (the kernel's response there is
        // 0.014: Σ w cos(2πfd) / Σ w).
        let fs = 100.0;
        let line: Vec<f64> = (0..800).map(|i| 0.3 + 0.001 * i as f64).collect();
        let x: Vec<f64> = line
            .iter()
            .zip(sine(0.9, fs, 800, 0.4))
            .map(|(l, s)| l + s)
            .collect();
        let y = local_linear(&x, 200);
        let worst = y[200..600]
            .iter()
            .zip(&line[200..600])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.03, "residual oscillation {worst}");
        // Half-width far beyond the series: the weights are all ≈ 1, the global
        // least-squares line, here through (0,0), (1,1), (2,0), (3,1): y = 0.2 + 0.2 t.
        let g = local_linear(&[0.0, 1.0, 0.0, 1.0], 10_000);
        for (t, v) in g.iter().enumerate() {
            assert!((v - (0.2 + 0.2 * t as f64)).abs() < 1e-9, "{t}: {v}");
        }
    }

    #[test]
    fn coefficients_match_scipy_butter() {
        // python3 -c "from scipy.signal import butter; print(butter(2, 5.0, fs=100.0))"
        // -> b = [0.02008337, 0.04016673, 0.02008337], a = [1, -1.56101808, 0.64135154]
        let f = Biquad::butterworth_lowpass(5.0, 100.0).unwrap();
        let b = [0.02008337, 0.04016673, 0.02008337];
        let a = [1.0, -1.56101808, 0.64135154];
        for k in 0..3 {
            assert!((f.b[k] - b[k]).abs() < 1e-8, "b{k} = {}", f.b[k]);
            assert!((f.a[k] - a[k]).abs() < 1e-8, "a{k} = {}", f.a[k]);
        }
        // -3 dB exactly at the cutoff thanks to prewarping.
        assert!((f.magnitude_squared(5.0, 100.0) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn dc_passes_exactly() {
        let x = vec![3.25; 200];
        let y = lowpass(&x, 5.0, 100.0).unwrap();
        for v in y {
            assert!((v - 3.25).abs() < 1e-12, "{v}");
        }
    }

    #[test]
    fn high_frequency_attenuated_to_analytic_gain() {
        let (fs, fc, f) = (100.0, 5.0, 20.0);
        let filt = Biquad::butterworth_lowpass(fc, fs).unwrap();
        let x = sine(f, fs, 2000, 0.3);
        let y = filtfilt(&filt, &x).unwrap();
        let (amp, _) = amplitude_phase(&y, f, fs, 200, 1800);
        let expect = filt.magnitude_squared(f, fs); // |H|² from the two passes
        assert!(
            expect < 0.01,
            "expected strong attenuation, |H|² = {expect}"
        );
        assert!(
            (amp / expect - 1.0).abs() < 0.01,
            "amp {amp} vs analytic {expect}"
        );
    }

    #[test]
    fn low_frequency_passes_without_lag() {
        let (fs, fc, f) = (100.0, 5.0, 0.5);
        let x = sine(f, fs, 1000, 0.7);
        let y = lowpass(&x, fc, fs).unwrap();
        let (amp, ph) = amplitude_phase(&y, f, fs, 100, 900);
        let (amp0, ph0) = amplitude_phase(&x, f, fs, 100, 900);
        assert!((amp / amp0 - 1.0).abs() < 0.005, "gain {}", amp / amp0);
        // zero phase: phase shift below 1e-3 rad (a causal pass would lag ~0.09 rad)
        assert!((ph - ph0).abs() < 1e-3, "phase shift {}", ph - ph0);
        // and at a frequency near the cutoff, still zero phase
        let x = sine(3.0, fs, 1000, 0.1);
        let y = lowpass(&x, fc, fs).unwrap();
        let (_, ph) = amplitude_phase(&y, 3.0, fs, 100, 900);
        let (_, ph0) = amplitude_phase(&x, 3.0, fs, 100, 900);
        assert!((ph - ph0).abs() < 1e-3, "phase shift at 3 Hz {}", ph - ph0);
    }

    #[test]
    fn matches_scipy_filtfilt_including_edges() {
        // Produced with:
        // python3 -c "import numpy as np; from scipy.signal import butter, filtfilt; \
        //   b,a=butter(2,5.0,fs=100.0); t=np.arange(60)/100.0; \
        //   x=np.sin(2*np.pi*1.5*t)+0.5*np.sin(2*np.pi*12*t)+0.3*t; \
        //   y=filtfilt(b,a,x); print(y[[0,1,7,20,33,59]])"
        let expect = [
            (0, 0.00268937700969),
            (1, 0.106012565061),
            (7, 0.617394888464),
            (20, 1.01100989739),
            (33, 0.12764156308),
            (59, -0.246027058253),
        ];
        let x: Vec<f64> = (0..60)
            .map(|i| {
                let t = i as f64 / 100.0;
                (2.0 * PI * 1.5 * t).sin() + 0.5 * (2.0 * PI * 12.0 * t).sin() + 0.3 * t
            })
            .collect();
        let y = lowpass(&x, 5.0, 100.0).unwrap();
        for (i, v) in expect {
            assert!((y[i] - v).abs() < 1e-9, "y[{i}] = {} vs scipy {v}", y[i]);
        }
    }

    #[test]
    fn columns_and_errors() {
        let rows: Vec<[f64; 2]> = (0..200).map(|i| [1.0, i as f64]).collect();
        let y = lowpass_columns(&rows, 6.0, 100.0).unwrap();
        // constant column exact; a ramp passes in the interior (odd extension keeps it
        // linear; the step-steady-state start leaves a small transient at the edges)
        for (i, r) in y.iter().enumerate() {
            assert!((r[0] - 1.0).abs() < 1e-12);
            if (40..160).contains(&i) {
                assert!((r[1] - i as f64).abs() < 1e-3, "ramp {i}: {}", r[1]);
            }
        }
        assert!(matches!(
            lowpass(&[1.0; 9], 5.0, 100.0),
            Err(FilterError::TooShort { len: 9, padlen: 9 })
        ));
        assert!(matches!(
            lowpass(&[1.0; 20], 60.0, 100.0),
            Err(FilterError::BadCutoff { .. })
        ));
    }
}
