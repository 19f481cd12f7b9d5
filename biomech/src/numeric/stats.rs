//! The statistics of the validation and the studies (thesis eq. 4.1–4.4 and §4.2):
//! Pearson's r, the relative RMSE e_R, centred RMSE, the five-number summary of a
//! sample and a bootstrap confidence interval of its mean.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Pearson correlation `r = Σ(a−ā)(b−b̄) / √(Σ(a−ā)² Σ(b−b̄)²)` over the pairs where both
/// are finite; NaN with fewer than 3 such pairs or a constant series.
pub fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let pairs: Vec<(f64, f64)> = a
        .iter()
        .zip(b)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (*x, *y))
        .collect();
    let n = pairs.len() as f64;
    if pairs.len() < 3 {
        return f64::NAN;
    }
    let ma = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let mb = pairs.iter().map(|p| p.1).sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in pairs {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return f64::NAN;
    }
    sab / (saa * sbb).sqrt()
}

/// [`pearson`] as an option: `None` where r is undefined.
pub fn pearson_opt(a: &[f64], b: &[f64]) -> Option<f64> {
    Some(pearson(a, b)).filter(|r| r.is_finite())
}

/// The relative RMSE of the thesis, `e_R = RMSE(pred, meas) / (max meas − min meas)`;
/// NaN for empty series.
pub fn e_r(pred: &[f64], meas: &[f64]) -> f64 {
    let n = pred.len().min(meas.len());
    if n == 0 {
        return f64::NAN;
    }
    let rmse = (pred
        .iter()
        .zip(meas)
        .map(|(p, m)| (p - m) * (p - m))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let (lo, hi) = meas
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    rmse / (hi - lo)
}

/// RMSE after removing the mean difference, and the mean difference a − b (finite
/// differences only).
pub fn centered_rmse(a: &[f64], b: &[f64]) -> (f64, f64) {
    let d: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(x, y)| x - y)
        .filter(|v| v.is_finite())
        .collect();
    if d.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = d.iter().sum::<f64>() / d.len() as f64;
    (
        (d.iter().map(|v| (v - m).powi(2)).sum::<f64>() / d.len() as f64).sqrt(),
        m,
    )
}

/// Mean, median, min, max and sample standard deviation (NaN for an empty sample).
pub fn summary(v: &[f64]) -> [f64; 5] {
    let n = v.len();
    if n == 0 {
        return [f64::NAN; 5];
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let mean = s.iter().sum::<f64>() / n as f64;
    let median = if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    };
    let sd = if n > 1 {
        (s.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    [mean, median, s[0], s[n - 1], sd]
}

/// Bootstrap 95 % CI of the mean (percentile method, `resamples` resamples drawn from
/// `seed`: the same interval every time).
pub fn bootstrap_ci(v: &[f64], resamples: usize, seed: u64) -> (f64, f64) {
    if v.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    bootstrap_stat_ci(v.len(), resamples, seed, |idx| {
        idx.iter().map(|&i| v[i]).sum::<f64>() / v.len() as f64
    })
}

/// Percentile bootstrap 95 % interval of any statistic of `n` samples: `stat` gets the
/// indices of one resample (drawn with replacement, `n` of them) and returns its value;
/// non-finite values are dropped. Deterministic for a given `seed`. `bootstrap_ci` is
/// this with the mean.
pub fn bootstrap_stat_ci(
    n: usize,
    resamples: usize,
    seed: u64,
    mut stat: impl FnMut(&[usize]) -> f64,
) -> (f64, f64) {
    if n < 2 || resamples == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut idx = vec![0; n];
    let mut values: Vec<f64> = (0..resamples)
        .filter_map(|_| {
            for i in idx.iter_mut() {
                *i = rng.gen_range(0..n);
            }
            let s = stat(&idx);
            s.is_finite().then_some(s)
        })
        .collect();
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    values.sort_by(f64::total_cmp);
    let m = values.len();
    let at = |q: f64| values[((q * (m - 1) as f64).round() as usize).min(m - 1)];
    (at(0.025), at(0.975))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pearson_basics() {
        assert!((pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]) - 1.0).abs() < 1e-12);
        assert!((pearson(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert!(pearson(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_nan());
        assert!(pearson_opt(&[1.0, 2.0], &[1.0, 2.0]).is_none());
        // NaN pairs drop out.
        let r = pearson(&[1.0, f64::NAN, 2.0, 3.0], &[2.0, 0.0, 4.0, 6.0]);
        assert!((r - 1.0).abs() < 1e-12);
    }

    #[test]
    fn e_r_is_rmse_over_the_measured_range() {
        // RMSE 1 over a range of 4.
        let e = e_r(&[1.0, 3.0, 5.0], &[0.0, 2.0, 4.0]);
        assert!((e - 0.25).abs() < 1e-12, "{e}");
        assert!(e_r(&[], &[]).is_nan());
    }

    #[test]
    fn summary_and_bootstrap_of_a_known_sample() {
        let s = summary(&[3.0, 1.0, 2.0, 4.0]);
        assert_eq!(&s[..4], &[2.5, 2.5, 1.0, 4.0]);
        assert!((s[4] - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        let v: Vec<f64> = (0..100).map(f64::from).collect();
        let (lo, hi) = bootstrap_ci(&v, 2000, 7);
        assert!(lo < 49.5 && 49.5 < hi && hi - lo < 20.0, "{lo} {hi}");
        assert_eq!(bootstrap_ci(&v, 2000, 7), (lo, hi));
    }
}
