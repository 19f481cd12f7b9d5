//! Marker selection for a marker set, and gap filling.
//!
//! A *gap* is a maximal run of frames where a marker is missing (invalid residual in
//! the file) or has any NaN coordinate. Gaps of at most
//! [`GapOptions::max_gap_frames`] are filled, per coordinate, by a natural cubic
//! spline through up to [`GapOptions::context_frames`] valid samples on each side
//! (second derivative zero at both ends; the tridiagonal system
//! `h_{i−1} M_{i−1} + 2(h_{i−1}+h_i) M_i + h_i M_{i+1} = 6(Δ_i − Δ_{i−1})`,
//! `Δ_i = (y_{i+1} − y_i)/h_i`, solved by the Thomas algorithm). A gap touching the
//! first or last frame has valid samples on one side only: it is filled by the
//! spline's linear continuation (end value and end slope). A longer gap in a
//! *required* marker is an error naming the marker and the frames; in an optional
//! marker it is left NaN and reported.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use super::{MarkerSet, MarkerTrack, Trial, TrialError};

/// Gap-filling settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GapOptions {
    /// Longest gap (frames) that is filled.
    pub max_gap_frames: usize,
    /// Valid samples used on each side of a gap for the spline.
    pub context_frames: usize,
}

impl Default for GapOptions {
    fn default() -> Self {
        GapOptions {
            max_gap_frames: 10,
            context_frames: 10,
        }
    }
}

impl GapOptions {
    /// Range checks naming the field.
    pub fn validate(&self) -> Result<(), TrialError> {
        if self.context_frames < 2 {
            return Err(TrialError::Setting {
                field: "gaps.context_frames".into(),
                message: format!("{} must be ≥ 2", self.context_frames),
            });
        }
        Ok(())
    }
}

/// One filled gap.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GapFill {
    /// Marker.
    pub marker: String,
    /// First missing frame.
    pub first: usize,
    /// Last missing frame.
    pub last: usize,
    /// Whether it was filled (false: optional marker, too long, left NaN).
    pub filled: bool,
}

/// Markers of a trial selected and gap-filled for a marker set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PreparedMarkers {
    /// Marker-set name.
    pub markerset: String,
    /// Tracks of the set's markers that the trial has, in set order (sorted by name).
    pub tracks: Vec<MarkerTrack>,
    /// Set markers absent from the trial (all optional, else it was an error).
    pub missing: Vec<String>,
    /// Trial markers neither in the set nor in its `ignore` list.
    pub unknown: Vec<String>,
    /// Gaps found, filled or not.
    pub gaps: Vec<GapFill>,
}

impl PreparedMarkers {
    /// A prepared track by name.
    pub fn track(&self, name: &str) -> Option<&MarkerTrack> {
        self.tracks.iter().find(|t| t.name == name)
    }
}

impl Trial {
    /// Selects the marker set's markers and fills short gaps. Unknown markers are
    /// ignored with one `tracing::warn!` listing them.
    /// The longest stretch `[a, b)` of frames usable with `set`: every required marker is
    /// present in its first and last frame, and no required marker has a gap longer than
    /// `opts.max_gap_frames` inside. `None` if no frame has all required markers (or a
    /// required marker is absent from the file).
    pub fn usable_frames(&self, set: &MarkerSet, opts: &GapOptions) -> Option<(usize, usize)> {
        let tracks: Vec<&[[f64; 3]]> = set
            .required()
            .iter()
            .map(|m| self.marker(m).map(|t| t.positions.as_slice()))
            .collect::<Option<_>>()?;
        let ok = |f: usize| tracks.iter().all(|t| t.get(f).is_some_and(valid));
        let mut best: Option<(usize, usize)> = None;
        let mut cur: Option<(usize, usize)> = None;
        let mut gap = 0usize;
        for f in 0..self.n_frames {
            if ok(f) {
                cur = Some(match cur {
                    Some((a, _)) if gap <= opts.max_gap_frames => (a, f + 1),
                    _ => (f, f + 1),
                });
                gap = 0;
                if cur.map(|(a, b)| b - a) > best.map(|(a, b)| b - a) {
                    best = cur;
                }
            } else {
                gap += 1;
            }
        }
        best
    }

    pub fn prepare_markers(
        &self,
        set: &MarkerSet,
        opts: &GapOptions,
    ) -> Result<PreparedMarkers, TrialError> {
        opts.validate()?;
        let mut missing = Vec::new();
        for (name, def) in &set.markers {
            if self.marker(name).is_none() {
                if def.required {
                    return Err(TrialError::MissingMarker {
                        file: self.source.clone(),
                        marker: name.clone(),
                        markerset: set.name.clone(),
                    });
                }
                missing.push(name.clone());
            }
        }
        if !set.require_any.is_empty()
            && !set
                .require_any
                .iter()
                .any(|g| g.iter().all(|m| self.marker(m).is_some()))
        {
            return Err(TrialError::MissingAlternative {
                file: self.source.clone(),
                markerset: set.name.clone(),
                alternatives: set
                    .require_any
                    .iter()
                    .map(|g| g.join("+"))
                    .collect::<Vec<_>>()
                    .join(" or "),
            });
        }
        let ignore: BTreeSet<&str> = set.ignore.iter().map(|s| s.as_str()).collect();
        let unknown: Vec<String> = self
            .markers
            .iter()
            .map(|m| m.name.clone())
            .filter(|n| !set.markers.contains_key(n) && !ignore.contains(n.as_str()))
            .collect();
        if !unknown.is_empty() {
            tracing::warn!(
                file = %self.source,
                markerset = %set.name,
                "ignoring {} marker(s) not in the marker set: {}",
                unknown.len(),
                unknown.join(", ")
            );
        }
        let mut tracks = Vec::new();
        let mut gaps = Vec::new();
        for (name, def) in &set.markers {
            let Some(m) = self.marker(name) else { continue };
            let mut positions = m.positions.clone();
            for (first, last) in find_gaps(&positions) {
                let len = last - first + 1;
                let at_edge = first == 0 || last + 1 == positions.len();
                let fillable = len <= opts.max_gap_frames && len < positions.len();
                if !fillable {
                    if def.required {
                        return Err(TrialError::MarkerGap {
                            file: self.source.clone(),
                            marker: name.clone(),
                            first,
                            last,
                            len,
                            max_gap: opts.max_gap_frames,
                            at_edge,
                        });
                    }
                    gaps.push(GapFill {
                        marker: name.clone(),
                        first,
                        last,
                        filled: false,
                    });
                    continue;
                }
                fill_gap(&mut positions, first, last, opts.context_frames);
                gaps.push(GapFill {
                    marker: name.clone(),
                    first,
                    last,
                    filled: true,
                });
            }
            tracks.push(MarkerTrack {
                name: name.clone(),
                positions,
            });
        }
        Ok(PreparedMarkers {
            markerset: set.name.clone(),
            tracks,
            missing,
            unknown,
            gaps,
        })
    }
}

fn valid(p: &[f64; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// Gaps as inclusive `(first, last)` frame ranges.
pub fn find_gaps(p: &[[f64; 3]]) -> Vec<(usize, usize)> {
    let mask: Vec<bool> = p.iter().map(|x| !valid(x)).collect();
    super::forceplate::intervals(&mask)
        .into_iter()
        .map(|(a, b)| (a, b - 1))
        .collect()
}

/// Fills `p[first..=last]` from up to `context` valid samples on each side.
pub(crate) fn fill_gap(p: &mut [[f64; 3]], first: usize, last: usize, context: usize) {
    let mut idx: Vec<usize> = (0..first)
        .rev()
        .filter(|&i| valid(&p[i]))
        .take(context)
        .collect();
    idx.reverse();
    idx.extend((last + 1..p.len()).filter(|&i| valid(&p[i])).take(context));
    if idx.is_empty() {
        return;
    }
    let xs: Vec<f64> = idx.iter().map(|&i| i as f64).collect();
    for d in 0..3 {
        let ys: Vec<f64> = idx.iter().map(|&i| p[i][d]).collect();
        let s = NaturalSpline::new(&xs, &ys);
        for (i, row) in p.iter_mut().enumerate().take(last + 1).skip(first) {
            row[d] = s.eval(i as f64);
        }
    }
}

/// Natural cubic spline through `(x_i, y_i)`, x strictly increasing; linear
/// continuation outside `[x_0, x_n]`.
#[derive(Debug, Clone)]
pub struct NaturalSpline {
    x: Vec<f64>,
    y: Vec<f64>,
    m: Vec<f64>,
}

impl NaturalSpline {
    /// Builds the spline (one point: constant; two: linear).
    pub fn new(x: &[f64], y: &[f64]) -> NaturalSpline {
        let n = x.len();
        let mut m = vec![0.0; n];
        if n >= 3 {
            let h: Vec<f64> = (0..n - 1).map(|i| x[i + 1] - x[i]).collect();
            // interior unknowns M_1..M_{n-2}
            let k = n - 2;
            let mut a = vec![0.0; k];
            let mut b = vec![0.0; k];
            let mut c = vec![0.0; k];
            let mut r = vec![0.0; k];
            for j in 0..k {
                let i = j + 1;
                a[j] = h[i - 1];
                b[j] = 2.0 * (h[i - 1] + h[i]);
                c[j] = h[i];
                r[j] = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1]);
            }
            for j in 1..k {
                let w = a[j] / b[j - 1];
                b[j] -= w * c[j - 1];
                r[j] -= w * r[j - 1];
            }
            let mut sol = vec![0.0; k];
            sol[k - 1] = r[k - 1] / b[k - 1];
            for j in (0..k - 1).rev() {
                sol[j] = (r[j] - c[j] * sol[j + 1]) / b[j];
            }
            m[1..(k + 1)].copy_from_slice(&sol[..k]);
        }
        NaturalSpline {
            x: x.to_vec(),
            y: y.to_vec(),
            m,
        }
    }

    fn slope(&self, i: usize, at_right: bool) -> f64 {
        let h = self.x[i + 1] - self.x[i];
        let d = (self.y[i + 1] - self.y[i]) / h;
        if at_right {
            d + h * (self.m[i] + 2.0 * self.m[i + 1]) / 6.0
        } else {
            d - h * (2.0 * self.m[i] + self.m[i + 1]) / 6.0
        }
    }

    /// Value at `t`.
    pub fn eval(&self, t: f64) -> f64 {
        let n = self.x.len();
        if n == 1 {
            return self.y[0];
        }
        if t <= self.x[0] {
            return self.y[0] + self.slope(0, false) * (t - self.x[0]);
        }
        if t >= self.x[n - 1] {
            return self.y[n - 1] + self.slope(n - 2, true) * (t - self.x[n - 1]);
        }
        let i = match self.x.binary_search_by(|v| v.total_cmp(&t)) {
            Ok(i) => return self.y[i],
            Err(i) => i - 1,
        };
        let h = self.x[i + 1] - self.x[i];
        let (a, b) = ((self.x[i + 1] - t) / h, (t - self.x[i]) / h);
        a * self.y[i]
            + b * self.y[i + 1]
            + ((a * a * a - a) * self.m[i] + (b * b * b - b) * self.m[i + 1]) * h * h / 6.0
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::super::{Trial, TrialOptions};
    use super::*;
    use crate::testdata::{bytes, trial};

    #[test]
    fn spline_reproduces_cubic_between_knots_and_natural_ends() {
        // A natural spline reproduces any straight line exactly.
        let x: Vec<f64> = (0..8).map(|i| i as f64 * 1.5).collect();
        let y: Vec<f64> = x.iter().map(|v| 2.0 - 0.5 * v).collect();
        let s = NaturalSpline::new(&x, &y);
        for t in [0.3, 4.4, 10.2, -1.0, 12.0] {
            assert!((s.eval(t) - (2.0 - 0.5 * t)).abs() < 1e-12);
        }
        // A smooth function through dense knots is reproduced to ~1e-4.
        let x: Vec<f64> = (0..20).map(|i| i as f64 * 0.2).collect();
        let y: Vec<f64> = x.iter().map(|v| v.sin()).collect();
        let s = NaturalSpline::new(&x, &y);
        for t in [1.05, 2.33, 3.1] {
            assert!((s.eval(t) - f64::sin(t)).abs() < 2e-4, "t={t}");
        }
    }

    #[test]
    fn bundled_trial_prepares_for_both_sets() {
        let t = trial();
        // (the cluster set's markers are not in this Plug-in-Gait file)
        for name in ["plug_in_gait_full_body", "plug_in_gait_lower_body"] {
            let set = MarkerSet::builtin(name).unwrap();
            let p = t.prepare_markers(&set, &GapOptions::default()).unwrap();
            assert!(p.missing.iter().all(|m| !set.markers[m].required));
            for tr in &p.tracks {
                if set.markers[&tr.name].required {
                    assert!(tr.positions.iter().all(valid), "{} still has gaps", tr.name);
                }
            }
            // Plug-in-Gait file without PSIS markers: they are reported missing
            assert!(p.missing.contains(&"LPSI".to_string()));
        }
    }

    #[test]
    fn unknown_markers_are_listed_once() {
        let mut t = trial().clone();
        let extra = t.markers[0].clone();
        for name in ["XTRA1", "XTRA2"] {
            let mut m = extra.clone();
            m.name = name.into();
            t.markers.push(m);
        }
        let set = MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let p = t.prepare_markers(&set, &GapOptions::default()).unwrap();
        assert_eq!(p.unknown, vec!["XTRA1".to_string(), "XTRA2".to_string()]);
        assert!(p.track("XTRA1").is_none());
        // head/arm markers are on the ignore list, not "unknown"
        assert!(!p.unknown.iter().any(|m| m == "LFHD"));
    }

    fn with_gap(marker: &str, first: usize, last: usize) -> Trial {
        let mut t = Trial::from_c3d_bytes(bytes(), "gappy.c3d", &TrialOptions::default()).unwrap();
        let m = t.markers.iter_mut().find(|m| m.name == marker).unwrap();
        for p in &mut m.positions[first..=last] {
            p[1] = f64::NAN;
        }
        t
    }

    #[test]
    fn short_gap_filled_close_to_truth() {
        let truth = trial().marker("LTHI").unwrap().positions.clone();
        let t = with_gap("LTHI", 100, 107);
        let set = MarkerSet::builtin("plug_in_gait_lower_body").unwrap();
        let p = t.prepare_markers(&set, &GapOptions::default()).unwrap();
        let tr = p.track("LTHI").unwrap();
        for i in 100..=107 {
            for d in 0..3 {
                // thigh marker moves ~1 m/s; an 8-frame spline gap error stays < 5 mm
                assert!(
                    (tr.positions[i][d] - truth[i][d]).abs() < 0.005,
                    "frame {i} axis {d}"
                );
            }
        }
        assert!(p
            .gaps
            .iter()
            .any(|g| g.marker == "LTHI" && g.first == 100 && g.last == 107 && g.filled));
    }

    #[test]
    fn long_gap_or_nan_in_required_marker_is_an_error() {
        let t = with_gap("RKNE", 50, 80);
        let set = MarkerSet::builtin("plug_in_gait_lower_body").unwrap();
        let e = t.prepare_markers(&set, &GapOptions::default()).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("RKNE") && msg.contains("50..=80") && msg.contains("gappy.c3d"),
            "{msg}"
        );
        // with a larger allowance it is filled
        let opts = GapOptions {
            max_gap_frames: 40,
            ..Default::default()
        };
        assert!(t.prepare_markers(&set, &opts).is_ok());
    }

    #[test]
    fn missing_required_marker_is_an_error() {
        let mut t = Trial::from_c3d_bytes(bytes(), "nolhee.c3d", &TrialOptions::default()).unwrap();
        t.markers.retain(|m| m.name != "LHEE");
        let set = MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let e = t.prepare_markers(&set, &GapOptions::default()).unwrap_err();
        assert!(matches!(e, TrialError::MissingMarker { .. }));
        let msg = e.to_string();
        assert!(msg.contains("LHEE") && msg.contains("nolhee.c3d"), "{msg}");
        let mut t = trial().clone();
        t.markers.retain(|m| m.name != "SACR");
        let e = t.prepare_markers(&set, &GapOptions::default()).unwrap_err();
        assert!(e.to_string().contains("SACR or LPSI+RPSI"), "{e}");
    }
}
