//! The thesis' findings on a systematic study (§4.2.3, tables 4.7/4.8), each tested as a
//! difference with a bootstrap 95 % interval, and tables 4.7/4.8 beside the thesis'.
//!
//! A finding is a set of cells; each cell is one difference `d` whose sign the thesis
//! states:
//! - *which error axis matters more* (per segment, configuration and component):
//!   `d = r(|θ_a|, e_R) − r(|θ_b|, e_R)` over the cell's grid points, `a` the axis the
//!   thesis finds dominant;
//! - *lateral worse than anterior* (shank and foot; Fy, Mx, My): `d` = mean r anterior −
//!   mean r lateral over the grid points both configurations have (paired by
//!   (θ_seg, θ_lat));
//! - *the pelvis the same in both configurations*: the paired mean-r difference per
//!   component, which must lie within ±[`SAME_MARGIN`].
//!
//! The interval comes from resampling the grid points with replacement
//! ([`RESAMPLES`] resamples from a fixed seed: the same report every time). A cell
//! *holds* when its interval lies on the thesis' side of 0 (inside the margin for
//! "the same"), is *contradicted* when it lies on the other side (outside the margin),
//! and is *undecided* otherwise.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use i2s_biomech::numeric::stats::{bootstrap_stat_ci, pearson};

use crate::job::{ExportRow, JobState};
use crate::metrics::{self, COMPONENTS};
use crate::report;

/// Bootstrap resamples per cell.
pub const RESAMPLES: usize = 2000;
/// Equivalence margin of "the same in both configurations" (mean r).
pub const SAME_MARGIN: f64 = 0.02;

/// Thesis tables 4.7 (anterior) and 4.8 (lateral): per segment (pelvis, thigh, shank,
/// foot) `[r(|θ_seg|, e_R), r(|θ_lat|, e_R)]` per component.
const THESIS_4_7_4_8: [(&str, [[[f64; 6]; 2]; 4]); 2] = [
    (
        "anterior",
        [
            [
                [0.01, 0.06, 0.01, 0.07, 0.06, 0.08],
                [0.75, 0.97, 0.97, 0.87, 0.77, 0.97],
            ],
            [
                [0.07, 0.06, 0.02, -0.03, 0.08, 0.15],
                [0.77, 0.93, 0.95, 0.75, 0.91, 0.66],
            ],
            [
                [0.02, 0.00, 0.03, 0.03, 0.09, 0.06],
                [0.97, 0.91, 0.88, 0.91, 0.93, 0.89],
            ],
            [
                [0.75, 0.70, 0.73, 0.45, 0.67, 0.46],
                [0.35, 0.42, 0.43, 0.52, 0.44, 0.44],
            ],
        ],
    ),
    (
        "lateral",
        [
            [
                [0.01, 0.06, 0.01, 0.08, 0.07, 0.09],
                [0.75, 0.96, 0.97, 0.89, 0.78, 0.96],
            ],
            [
                [0.04, 0.20, 0.03, 0.44, 0.08, 0.45],
                [0.83, 0.92, 0.76, 0.56, 0.95, 0.67],
            ],
            [
                [-0.01, -0.01, 0.00, 0.01, 0.02, 0.03],
                [0.72, 0.81, 0.76, 0.87, 0.82, 0.93],
            ],
            [
                [-0.02, 0.09, 0.01, 0.32, 0.01, 0.15],
                [0.68, 0.53, 0.73, 0.38, 0.65, 0.57],
            ],
        ],
    ),
];

const SEGMENTS: [&str; 4] = ["pelvis", "thigh", "shank", "foot"];
const SEG_AXIS: &str = "theta_seg_deg";
const LAT_AXIS: &str = "theta_lat_deg";

/// One sample of a cell: |θ_seg|, |θ_lat|, the grid key, and r and e_R per component.
struct Sample {
    seg: f64,
    lat: f64,
    key: (i64, i64),
    r: [f64; 6],
    e: [f64; 6],
}

/// A tested cell: its label, `d`, its interval, and the verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub label: String,
    pub d: f64,
    pub ci: (f64, f64),
    pub verdict: Verdict,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Holds,
    Contradicted,
    Undecided,
}

impl Verdict {
    fn word(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::Contradicted => "contradicted",
            Verdict::Undecided => "undecided",
        }
    }

    /// The verdict on `d > 0` from its interval.
    fn positive(ci: (f64, f64)) -> Self {
        if ci.0 > 0.0 {
            Verdict::Holds
        } else if ci.1 < 0.0 {
            Verdict::Contradicted
        } else {
            Verdict::Undecided
        }
    }

    /// The verdict on `|d| ≤ margin` from its interval.
    fn within(ci: (f64, f64), margin: f64) -> Self {
        if ci.0 >= -margin && ci.1 <= margin {
            Verdict::Holds
        } else if ci.0 > margin || ci.1 < -margin {
            Verdict::Contradicted
        } else {
            Verdict::Undecided
        }
    }
}

fn samples_by_group(rows: &[ExportRow]) -> BTreeMap<(String, String), Vec<Sample>> {
    let mut out: BTreeMap<(String, String), Vec<Sample>> = BTreeMap::new();
    for r in rows {
        if r.baseline || r.status != JobState::Done {
            continue;
        }
        let text = |k: &str| r.params.get(k).and_then(|v| v.as_str()).map(str::to_string);
        let num = |k: &str| r.params.get(k).and_then(|v| v.as_f64());
        let (Some(seg_name), Some(config), Some(seg), Some(lat)) = (
            text("segment"),
            text("config"),
            num(SEG_AXIS),
            num(LAT_AXIS),
        ) else {
            continue;
        };
        let get = |k: String| r.metrics.get(&k).copied().flatten().unwrap_or(f64::NAN);
        let rr: [f64; 6] = std::array::from_fn(|c| get(metrics::name("r", c, "")));
        let ee: [f64; 6] = std::array::from_fn(|c| get(metrics::name("eR", c, "")));
        if rr.iter().chain(&ee).any(|v| !v.is_finite()) {
            continue; // a diverged track: health only
        }
        out.entry((seg_name, config)).or_default().push(Sample {
            seg: seg.abs(),
            lat: lat.abs(),
            key: ((seg * 1000.0).round() as i64, (lat * 1000.0).round() as i64),
            r: rr,
            e: ee,
        });
    }
    out
}

/// `r(|θ_dominant|, e_R) − r(|θ_other|, e_R)` of component `c` over `idx`.
fn dominance(s: &[Sample], idx: &[usize], c: usize, lat_dominant: bool) -> f64 {
    let e: Vec<f64> = idx.iter().map(|&i| s[i].e[c]).collect();
    let ts: Vec<f64> = idx.iter().map(|&i| s[i].seg).collect();
    let tl: Vec<f64> = idx.iter().map(|&i| s[i].lat).collect();
    let (rs, rl) = (pearson(&ts, &e), pearson(&tl, &e));
    if lat_dominant {
        rl - rs
    } else {
        rs - rl
    }
}

/// A cell testing which axis dominates.
fn dominance_cell(label: String, s: &[Sample], c: usize, lat: bool, seed: u64) -> Cell {
    let all: Vec<usize> = (0..s.len()).collect();
    let d = dominance(s, &all, c, lat);
    let ci = bootstrap_stat_ci(s.len(), RESAMPLES, seed, |idx| dominance(s, idx, c, lat));
    Cell {
        label,
        d,
        ci,
        verdict: Verdict::positive(ci),
    }
}

/// Pairs of (a, b) samples at the same grid point.
fn paired<'a>(a: &'a [Sample], b: &'a [Sample]) -> Vec<(&'a Sample, &'a Sample)> {
    a.iter()
        .filter_map(|x| b.iter().find(|y| y.key == x.key).map(|y| (x, y)))
        .collect()
}

/// Mean over `idx` of `r_a − r_b` of component `c`.
fn paired_mean(p: &[(&Sample, &Sample)], idx: &[usize], c: usize) -> f64 {
    idx.iter().map(|&i| p[i].0.r[c] - p[i].1.r[c]).sum::<f64>() / idx.len() as f64
}

fn paired_cell(
    label: String,
    p: &[(&Sample, &Sample)],
    c: usize,
    seed: u64,
    same: bool,
) -> Option<Cell> {
    if p.len() < 3 {
        return None;
    }
    let all: Vec<usize> = (0..p.len()).collect();
    let d = paired_mean(p, &all, c);
    let ci = bootstrap_stat_ci(p.len(), RESAMPLES, seed, |idx| paired_mean(p, idx, c));
    let verdict = if same {
        Verdict::within(ci, SAME_MARGIN)
    } else {
        Verdict::positive(ci)
    };
    Some(Cell {
        label,
        d,
        ci,
        verdict,
    })
}

/// The findings' cells, in the order of the report: (finding title, its cells).
pub fn cells(rows: &[ExportRow]) -> Vec<(String, Vec<Cell>)> {
    cells_of(&samples_by_group(rows))
}

/// [`cells`] of the samples grouped by (segment, configuration).
fn cells_of(groups: &BTreeMap<(String, String), Vec<Sample>>) -> Vec<(String, Vec<Cell>)> {
    let get = |seg: &str, config: &str| groups.get(&(seg.to_string(), config.to_string()));
    let comp = |n: &str| COMPONENTS.iter().position(|&c| c == n).unwrap_or(0);
    let mut seed = 1u64;
    let mut next_seed = || {
        seed += 1;
        seed
    };
    let mut out = Vec::new();
    let mut dominance_finding =
        |title: &str, segs: &[&str], configs: &[&str], comps: &[&str], lat: bool| {
            let mut cs = Vec::new();
            for config in configs {
                for seg in segs {
                    let Some(s) = get(seg, config) else { continue };
                    if s.len() < 4 {
                        continue;
                    }
                    for n in comps {
                        let label = format!("{seg} {config} {n}");
                        cs.push(dominance_cell(label, s, comp(n), lat, next_seed()));
                    }
                }
            }
            out.push((title.to_string(), cs));
        };
    dominance_finding(
        "θ_lat matters more than θ_seg at pelvis, thigh, shank (Fx, Fz, My): r(|θ_lat|, e_R) − r(|θ_seg|, e_R)",
        &["pelvis", "thigh", "shank"],
        &["anterior", "lateral"],
        &["fx", "fz", "my"],
        true,
    );
    dominance_finding(
        "anterior foot: θ_seg matters more (Fx, Fy, Fz, My): r(|θ_seg|, e_R) − r(|θ_lat|, e_R)",
        &["foot"],
        &["anterior"],
        &["fx", "fy", "fz", "my"],
        false,
    );
    dominance_finding(
        "lateral foot: θ_lat matters more (Fx, Fy, Fz, My): r(|θ_lat|, e_R) − r(|θ_seg|, e_R)",
        &["foot"],
        &["lateral"],
        &["fx", "fy", "fz", "my"],
        true,
    );
    let mut worse = Vec::new();
    for seg in ["shank", "foot"] {
        if let (Some(a), Some(l)) = (get(seg, "anterior"), get(seg, "lateral")) {
            let p = paired(a, l);
            for n in ["fy", "mx", "my"] {
                let label = format!("{seg} {n}");
                worse.extend(paired_cell(label, &p, comp(n), next_seed(), false));
            }
        }
    }
    out.push((
        "lateral shank and foot worse than anterior (Fy, Mx, My): mean r anterior − lateral, paired by grid point"
            .to_string(),
        worse,
    ));
    let mut same = Vec::new();
    if let (Some(a), Some(l)) = (get("pelvis", "anterior"), get("pelvis", "lateral")) {
        let p = paired(a, l);
        for (c, n) in COMPONENTS.iter().enumerate() {
            same.extend(paired_cell(format!("pelvis {n}"), &p, c, next_seed(), true));
        }
    }
    out.push((
        format!(
            "the pelvis the same in both configurations: mean r anterior − lateral, paired, within ±{SAME_MARGIN}"
        ),
        same,
    ));
    out
}

/// The findings section of a systematic study's report; empty without systematic rows.
pub fn report(rows: &[ExportRow]) -> String {
    let groups = samples_by_group(rows);
    if groups.is_empty() {
        return String::new();
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\ntables 4.7/4.8: r(|θ_seg|, e_R) and r(|θ_lat|, e_R), ours then the thesis'"
    );
    s.push_str(&report::components_head(34, 8));
    let line = |s: &mut String, label: &str, v: [f64; 6]| {
        s.push_str(&report::components_line(label, &v, 34, 8, 3));
    };
    for (config, table) in THESIS_4_7_4_8 {
        for (i, seg) in SEGMENTS.iter().enumerate() {
            let Some(samples) = groups.get(&(seg.to_string(), config.to_string())) else {
                continue;
            };
            let e = |c: usize| samples.iter().map(|x| x.e[c]).collect::<Vec<_>>();
            let ts: Vec<f64> = samples.iter().map(|x| x.seg).collect();
            let tl: Vec<f64> = samples.iter().map(|x| x.lat).collect();
            line(
                &mut s,
                &format!("{seg} {config} r(|θ_seg|,e_R)"),
                std::array::from_fn(|c| pearson(&ts, &e(c))),
            );
            line(&mut s, "  thesis", table[i][0]);
            line(
                &mut s,
                &format!("{seg} {config} r(|θ_lat|,e_R)"),
                std::array::from_fn(|c| pearson(&tl, &e(c))),
            );
            line(&mut s, "  thesis", table[i][1]);
        }
    }
    let all = cells_of(&groups);
    let _ = writeln!(
        s,
        "\nthe thesis' findings (§4.2.3), each cell a difference d with its bootstrap 95 % interval \
         ({RESAMPLES} resamples of the grid points): holds = the interval on the thesis' side of 0, \
         contradicted = on the other side, undecided = it contains 0"
    );
    let mut counts = BTreeMap::new();
    for (title, cs) in &all {
        let _ = writeln!(s, "{title}");
        for c in cs {
            *counts.entry(c.verdict.word()).or_insert(0) += 1;
            let _ = writeln!(
                s,
                "  {:<24} d {:+.3}  [{:+.3}, {:+.3}]  {}",
                c.label,
                c.d,
                c.ci.0,
                c.ci.1,
                c.verdict.word()
            );
        }
    }
    let total: usize = counts.values().sum();
    let _ = writeln!(
        s,
        "cells: {total}; holds {}, contradicted {}, undecided {}",
        counts.get("holds").unwrap_or(&0),
        counts.get("contradicted").unwrap_or(&0),
        counts.get("undecided").unwrap_or(&0)
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A systematic grid of 7 × 7 points per (segment, configuration) with e_R of every
    /// component = `k_seg |θ_seg| + k_lat |θ_lat|` plus a small deterministic wobble, and
    /// r = 1 − e_R.
    fn grid(coef: impl Fn(&str, &str) -> (f64, f64)) -> Vec<ExportRow> {
        let mut rows = Vec::new();
        let mut i = 0;
        for seg in SEGMENTS {
            for config in ["anterior", "lateral"] {
                let (ks, kl) = coef(seg, config);
                for a in -3..=3 {
                    for b in -3..=3 {
                        let (ts, tl) = (4.0 * a as f64, 4.0 * b as f64);
                        let wobble = 0.001 * (((a * 7 + b * 13) % 5) as f64);
                        let e = ks * ts.abs() + kl * tl.abs() + wobble;
                        let mut m = Vec::new();
                        for c in 0..6 {
                            m.push((metrics::name("eR", c, ""), e));
                            m.push((metrics::name("r", c, ""), 1.0 - e));
                        }
                        rows.push(ExportRow::done(
                            i,
                            json!({"segment": seg, "config": config,
                                   "theta_seg_deg": ts, "theta_lat_deg": tl}),
                            m,
                        ));
                        i += 1;
                    }
                }
            }
        }
        rows
    }

    fn verdicts(rows: &[ExportRow]) -> BTreeMap<String, Verdict> {
        cells(rows)
            .into_iter()
            .flat_map(|(_, cs)| cs.into_iter().map(|c| (c.label, c.verdict)))
            .collect()
    }

    #[test]
    fn the_thesis_pattern_holds_everywhere() {
        // θ_lat drives e_R except at the anterior foot; lateral shank and foot worse.
        let rows = grid(|seg, config| match (seg, config) {
            ("foot", "anterior") => (0.004, 0.001),
            ("shank", "lateral") => (0.0005, 0.005),
            ("foot", "lateral") => (0.0005, 0.008),
            _ => (0.0005, 0.004),
        });
        let v = verdicts(&rows);
        assert_eq!(v.len(), 18 + 4 + 4 + 6 + 6, "{v:?}");
        for (label, verdict) in &v {
            assert_eq!(*verdict, Verdict::Holds, "{label}");
        }
        let text = report(&rows);
        assert!(
            text.contains("holds 38, contradicted 0, undecided 0"),
            "{text}"
        );
        assert!(text.contains("foot anterior r(|θ_seg|,e_R)"), "{text}");
    }

    #[test]
    fn reversed_and_tied_cells_are_told_apart() {
        let rows = grid(|seg, config| match (seg, config) {
            // θ_seg drives the pelvis: its θ_lat cells are contradicted.
            ("pelvis", _) => (0.004, 0.0005),
            // Both axes alike at the thigh: undecided.
            ("thigh", _) => (0.002, 0.002),
            ("foot", "anterior") => (0.004, 0.001),
            _ => (0.0005, 0.004),
        });
        let v = verdicts(&rows);
        assert_eq!(v["pelvis anterior fz"], Verdict::Contradicted);
        assert_eq!(v["pelvis lateral my"], Verdict::Contradicted);
        assert_eq!(v["thigh anterior fx"], Verdict::Undecided);
        assert_eq!(v["shank lateral fz"], Verdict::Holds);
        // Same coefficients in both shank configurations: lateral not worse.
        assert_eq!(v["shank fy"], Verdict::Undecided);
        // The pelvis is the same in both configurations.
        assert_eq!(v["pelvis fz"], Verdict::Holds);
    }

    #[test]
    fn no_systematic_rows_no_section() {
        let rows = vec![ExportRow::done(0, json!({"friction_model": "cone"}), [])];
        assert!(report(&rows).is_empty());
        assert!(cells(&rows).iter().all(|(_, c)| c.is_empty()));
    }
}
