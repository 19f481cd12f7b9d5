//! The SVG plots the kinds draw with (plotters, SVG backend — no fonts or system
//! libraries): the job artifact read as a table ([`Table`]), a job's predicted and
//! measured ground reactions of both feet over time, one panel per component
//! ([`grf_curves`], thesis figure 4.2 style), and a heat map of one metric over two grid
//! parameters ([`heat_map`], thesis figures 4.5–4.6 style). Which plots a study gets is
//! its kind's choice (`kinds::Kind::plots`). Pure apart from writing the files.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::job::{ExportRow, JobState};
use crate::{Error, Result};

use crate::metrics::{component_label, COMPONENTS};

/// A CSV table with named columns (the job artifacts): empty or unparsable cells are NaN.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Table {
    /// Parses `text` (first line the header). Errors name the line.
    pub fn parse(text: &str) -> std::result::Result<Table, String> {
        let (columns, rows) = i2s_biomech::table::read_numeric_csv(text)?;
        Ok(Table { columns, rows })
    }

    /// The column `name`, if present.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let k = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.iter().map(|r| r[k]).collect())
    }
}

fn draw_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> Error + '_ {
    move |e| Error::io(path, std::io::Error::other(e.to_string()))
}

/// Runs of finite points (a NaN ends a line, so gaps stay gaps).
fn segments(t: &[f64], y: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for (&x, &v) in t.iter().zip(y) {
        if x.is_finite() && v.is_finite() {
            out.last_mut().expect("non-empty").push((x, v));
        } else if !out.last().expect("non-empty").is_empty() {
            out.push(Vec::new());
        }
    }
    out.retain(|s| !s.is_empty());
    out
}

fn finite_range<'a>(values: impl Iterator<Item = &'a f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    (lo <= hi).then(|| {
        let pad = ((hi - lo) * 0.05).max(1e-6);
        (lo - pad, hi + pad)
    })
}

/// One job's predicted vs measured reactions (the validation artifact) as an SVG of six
/// panels; returns the number of line runs drawn (a NaN gap splits a series), 0 — and
/// nothing written — when the table has no time column or none of the series.
pub fn grf_curves(table: &Table, title: &str, path: &Path) -> Result<usize> {
    let Some(t) = table.column("time_s") else {
        return Ok(0);
    };
    let has_series = COMPONENTS.iter().any(|c| {
        ["pred", "meas"].iter().any(|k| {
            ["right", "left"]
                .iter()
                .any(|s| table.column(&format!("{k}_{c}_{s}")).is_some())
        })
    });
    if !has_series || table.rows.is_empty() {
        return Ok(0);
    }
    let mut runs = 0;
    let root = SVGBackend::new(path, (1200, 720)).into_drawing_area();
    let e = draw_err(path);
    root.fill(&WHITE).map_err(&e)?;
    let root = root.titled(title, ("sans-serif", 18)).map_err(&e)?;
    let panels = root.split_evenly((2, 3));
    for (i, (c, area)) in COMPONENTS.iter().zip(panels.iter()).enumerate() {
        let label = component_label(i);
        let series: Vec<(String, RGBColor, bool, Vec<f64>)> = [
            ("right", RGBColor(31, 119, 180)),
            ("left", RGBColor(214, 39, 40)),
        ]
        .into_iter()
        .flat_map(|(side, colour)| {
            [("pred", true), ("meas", false)]
                .into_iter()
                .filter_map(move |(kind, solid)| {
                    table
                        .column(&format!("{kind}_{c}_{side}"))
                        .map(|y| (format!("{side} {kind}"), colour, solid, y))
                })
        })
        .collect();
        // One legend, on the first panel.
        runs += panel(area, &label, &t, &series, *c == "fx").map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(runs)
}

type DrawResult<T> = std::result::Result<T, DrawingAreaErrorKind<std::io::Error>>;

fn panel(
    area: &DrawingArea<SVGBackend, Shift>,
    label: &str,
    t: &[f64],
    series: &[(String, RGBColor, bool, Vec<f64>)],
    legend: bool,
) -> DrawResult<usize> {
    let mut runs = 0;
    let x = finite_range(t.iter()).unwrap_or((0.0, 1.0));
    let y = finite_range(series.iter().flat_map(|s| s.3.iter())).unwrap_or((-1.0, 1.0));
    let mut chart = ChartBuilder::on(area)
        .caption(label, ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(48)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .x_labels(6)
        .y_labels(6)
        .light_line_style(WHITE)
        .draw()?;
    for (name, colour, solid, ys) in series {
        // Measured: darker, thicker, dashed (it covers only the clean frames).
        let style = if *solid {
            colour.stroke_width(1)
        } else {
            RGBColor(
                (colour.0 as f64 * 0.7) as u8,
                (colour.1 as f64 * 0.7) as u8,
                (colour.2 as f64 * 0.7) as u8,
            )
            .stroke_width(2)
        };
        let mut first = true;
        for seg in segments(t, ys) {
            runs += 1;
            let drawn = if *solid {
                chart.draw_series(LineSeries::new(seg, style))?
            } else {
                chart.draw_series(DashedLineSeries::new(seg, 4, 3, style))?
            };
            if first {
                drawn
                    .label(name.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
                first = false;
            }
        }
    }
    if legend {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 11))
            .draw()?;
    }
    Ok(runs)
}

/// A heat map of `metric` over the grid of `x_param` × `y_param`, one cell per done job
/// (missing cells blank), drawn by grid index so that uneven steps keep their cells
/// apart. `rows` must share every other parameter (the foot-posture kind groups them).
/// Returns false when no job has all three values.
pub fn heat_map(
    rows: &[&ExportRow],
    x_param: &str,
    y_param: &str,
    metric: &str,
    title: &str,
    path: &Path,
) -> Result<bool> {
    let mut cells: BTreeMap<(i64, i64), f64> = BTreeMap::new();
    let key = |v: f64| (v * 1e6).round() as i64;
    for r in rows
        .iter()
        .filter(|r| r.status == JobState::Done && !r.baseline)
    {
        let (Some(x), Some(y), Some(Some(m))) = (
            r.params.get(x_param).and_then(|v| v.as_f64()),
            r.params.get(y_param).and_then(|v| v.as_f64()),
            r.metrics.get(metric),
        ) else {
            continue;
        };
        if m.is_finite() {
            cells.insert((key(x), key(y)), *m);
        }
    }
    if cells.is_empty() {
        return Ok(false);
    }
    let xs: Vec<i64> = dedup(cells.keys().map(|k| k.0));
    let ys: Vec<i64> = dedup(cells.keys().map(|k| k.1));
    let (lo, hi) = cells
        .values()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    // A flat map still gets a readable colour bar.
    let (bar_lo, bar_hi) = if hi - lo > 1e-9 * lo.abs().max(1.0) {
        (lo, hi)
    } else {
        (lo - 0.5, hi + 0.5)
    };
    let e = draw_err(path);
    let root = SVGBackend::new(path, (780, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (plot, bar) = root.split_horizontally(660);
    let value = |v: &[i64], i: f64| {
        let k = i.round();
        if k >= 0.0 && (k as usize) < v.len() && (i - k).abs() < 1e-6 {
            format!("{}", v[k as usize] as f64 / 1e6)
        } else {
            String::new()
        }
    };
    let (nx, ny) = (xs.len() as f64, ys.len() as f64);
    let mut chart = ChartBuilder::on(&plot)
        .caption(
            format!("{title} (range {lo:.3} … {hi:.3})"),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(-0.5..nx - 0.5, -0.5..ny - 0.5)
        .map_err(&e)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x_param)
        .y_desc(y_param)
        .x_labels(xs.len().min(13))
        .y_labels(ys.len().min(13))
        .x_label_formatter(&|i| value(&xs, *i))
        .y_label_formatter(&|i| value(&ys, *i))
        .draw()
        .map_err(&e)?;
    let index = |v: &[i64], k: i64| v.binary_search(&k).unwrap_or(0) as f64;
    chart
        .draw_series(cells.iter().map(|(&(x, y), &v)| {
            let (i, j) = (index(&xs, x), index(&ys, y));
            Rectangle::new(
                [(i - 0.5, j - 0.5), (i + 0.5, j + 0.5)],
                colour(v, lo, hi).filled(),
            )
        }))
        .map_err(&e)?;
    // Colour bar.
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(46)
        .margin_right(20)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..1.0, bar_lo..bar_hi)
        .map_err(&e)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_style(("sans-serif", 12))
        .draw()
        .map_err(&e)?;
    let steps = 64;
    cb.draw_series((0..steps).map(|k| {
        let a = bar_lo + (bar_hi - bar_lo) * k as f64 / steps as f64;
        let b = bar_lo + (bar_hi - bar_lo) * (k + 1) as f64 / steps as f64;
        Rectangle::new([(0.0, a), (1.0, b)], colour(a, lo, hi).filled())
    }))
    .map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(true)
}

fn dedup(it: impl Iterator<Item = i64>) -> Vec<i64> {
    let mut v: Vec<i64> = it.collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// A perceptually ordered dark-blue → yellow ramp (viridis end points and midpoint).
fn colour(v: f64, lo: f64, hi: f64) -> RGBColor {
    let u = if hi > lo {
        ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    let stops = [
        (68.0, 1.0, 84.0),
        (33.0, 145.0, 140.0),
        (253.0, 231.0, 37.0),
    ];
    let (a, b, w) = if u < 0.5 {
        (stops[0], stops[1], u * 2.0)
    } else {
        (stops[1], stops[2], (u - 0.5) * 2.0)
    };
    let mix = |p: f64, q: f64| (p + (q - p) * w).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Creates `dir` for a plot.
/// The running mean of `metric` over the done samples in index order against the number
/// of samples N, with its 95 % bootstrap CI band (how many samples a Monte Carlo study
/// needs). Returns false when fewer than 3 samples carry the metric.
pub fn running_mean(rows: &[ExportRow], metric: &str, title: &str, path: &Path) -> Result<bool> {
    let mut v: Vec<(u64, f64)> = rows
        .iter()
        .filter(|r| r.status == JobState::Done && !r.baseline)
        .filter_map(|r| {
            let m = r.metrics.get(metric).copied().flatten()?;
            m.is_finite().then_some((r.index, m))
        })
        .collect();
    if v.len() < 3 {
        return Ok(false);
    }
    v.sort_by_key(|x| x.0);
    let values: Vec<f64> = v.iter().map(|x| x.1).collect();
    // At most ~100 evaluation points; the CI from 500 resamples per point.
    let step = (values.len() / 100).max(1);
    let mut pts = Vec::new();
    for n in (3..=values.len())
        .step_by(step)
        .chain(std::iter::once(values.len()))
    {
        let head = &values[..n];
        let mean = head.iter().sum::<f64>() / n as f64;
        let (lo, hi) = i2s_biomech::numeric::stats::bootstrap_ci(head, 500, 7);
        pts.push((n as f64, mean, lo, hi));
    }
    pts.dedup_by(|a, b| a.0 == b.0);
    let (ymin, ymax) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.2), b.max(p.3))
        });
    let pad = 0.05 * (ymax - ymin).max(1e-6);
    let e = draw_err(path);
    let root = SVGBackend::new(path, (800, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(
            0.0..pts.last().unwrap().0 * 1.02,
            (ymin - pad)..(ymax + pad),
        )
        .map_err(&e)?;
    chart
        .configure_mesh()
        .x_desc("samples N")
        .y_desc(format!("mean {metric}"))
        .draw()
        .map_err(&e)?;
    let band: Vec<(f64, f64)> = pts
        .iter()
        .map(|p| (p.0, p.3))
        .chain(pts.iter().rev().map(|p| (p.0, p.2)))
        .collect();
    chart
        .draw_series(std::iter::once(Polygon::new(
            band,
            RGBColor(31, 119, 180).mix(0.2).filled(),
        )))
        .map_err(&e)?;
    chart
        .draw_series(LineSeries::new(
            pts.iter().map(|p| (p.0, p.1)),
            RGBColor(31, 119, 180).stroke_width(2),
        ))
        .map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(true)
}

/// Quantile `p` of sorted values (linear interpolation).
fn quantile(sorted: &[f64], p: f64) -> f64 {
    let h = p * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Boxplots of r and e_R per component over the done samples (thesis figures 4.3–4.6):
/// two panels, boxes from the lower to the upper quartile with the median, whiskers to
/// the most extreme values within 1.5 IQR, the values beyond as points. Returns false
/// when no sample has the metrics.
pub fn boxplots(rows: &[&ExportRow], title: &str, path: &Path) -> Result<bool> {
    let values = |prefix: &str, c: &str| -> Vec<f64> {
        let mut v: Vec<f64> = rows
            .iter()
            .filter(|r| r.status == JobState::Done && !r.baseline)
            .filter_map(|r| r.metrics.get(&format!("{prefix}_{c}")).copied().flatten())
            .filter(|x| x.is_finite())
            .collect();
        v.sort_by(f64::total_cmp);
        v
    };
    if COMPONENTS.iter().all(|c| values("r", c).is_empty()) {
        return Ok(false);
    }
    let e = draw_err(path);
    let root = SVGBackend::new(path, (1000, 460)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root = root.titled(title, ("sans-serif", 18)).map_err(&e)?;
    let panels = root.split_evenly((1, 2));
    for (prefix, area) in ["r", "eR"].iter().zip(panels.iter()) {
        let sets: Vec<Vec<f64>> = COMPONENTS.iter().map(|c| values(prefix, c)).collect();
        let (lo, hi) = sets
            .iter()
            .flatten()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        if !lo.is_finite() {
            continue;
        }
        let pad = 0.05 * (hi - lo).max(1e-6);
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.5f64..5.5f64, (lo - pad)..(hi + pad))
            .map_err(&e)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(6)
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && (0.0..6.0).contains(&i) {
                    component_label(i as usize)
                } else {
                    String::new()
                }
            })
            .y_desc(if *prefix == "r" { "r" } else { "e_R" })
            .draw()
            .map_err(&e)?;
        let colour = RGBColor(31, 119, 180);
        for (i, v) in sets.iter().enumerate() {
            if v.is_empty() {
                continue;
            }
            let x = i as f64;
            let (q1, med, q3) = (quantile(v, 0.25), quantile(v, 0.5), quantile(v, 0.75));
            let iqr = q3 - q1;
            let low = v
                .iter()
                .copied()
                .find(|&y| y >= q1 - 1.5 * iqr)
                .unwrap_or(q1);
            let high = v
                .iter()
                .rev()
                .copied()
                .find(|&y| y <= q3 + 1.5 * iqr)
                .unwrap_or(q3);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x - 0.3, q1), (x + 0.3, q3)],
                    colour.mix(0.25).filled(),
                )))
                .map_err(&e)?;
            let lines = [
                vec![
                    (x - 0.3, q1),
                    (x + 0.3, q1),
                    (x + 0.3, q3),
                    (x - 0.3, q3),
                    (x - 0.3, q1),
                ],
                vec![(x - 0.3, med), (x + 0.3, med)],
                vec![(x, q3), (x, high)],
                vec![(x, q1), (x, low)],
                vec![(x - 0.15, high), (x + 0.15, high)],
                vec![(x - 0.15, low), (x + 0.15, low)],
            ];
            chart
                .draw_series(
                    lines
                        .into_iter()
                        .map(|l| PathElement::new(l, colour.stroke_width(2))),
                )
                .map_err(&e)?;
            chart
                .draw_series(
                    v.iter()
                        .filter(|&&y| y < low || y > high)
                        .map(|&y| Circle::new((x, y), 2, colour)),
                )
                .map_err(&e)?;
        }
    }
    root.present().map_err(&e)?;
    Ok(true)
}

pub fn ensure_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::io(dir.to_path_buf(), source))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn row(index: u64, params: serde_json::Value, metrics: &[(&str, f64)]) -> ExportRow {
        ExportRow::done(
            index,
            params,
            metrics.iter().map(|(k, v)| (k.to_string(), *v)),
        )
    }

    #[test]
    fn table_parses_named_columns_and_gaps() {
        let t = Table::parse("time_s,a,b\n0.0,1.5,\n0.01,NaN,2\n").unwrap();
        assert_eq!(t.column("a").unwrap()[0], 1.5);
        assert!(t.column("b").unwrap()[0].is_nan());
        assert!(t.column("a").unwrap()[1].is_nan());
        assert!(t.column("c").is_none());
        let e = Table::parse("a,b\n1,2,3\n").unwrap_err();
        assert!(e.contains("line 2"), "{e}");
        // A NaN splits a line into two runs.
        let s = segments(&[0.0, 1.0, 2.0, 3.0, 4.0], &[1.0, 2.0, f64::NAN, 3.0, 4.0]);
        assert_eq!(
            s,
            vec![vec![(0.0, 1.0), (1.0, 2.0)], vec![(3.0, 3.0), (4.0, 4.0)]]
        );
    }

    /// Six panels, both feet predicted and measured, the measured gap left open.
    #[test]
    fn validation_curves_draw_every_component() {
        let dir = tempfile::tempdir().unwrap();
        let mut head = vec!["time_s".to_string()];
        for kind in ["pred", "meas"] {
            for c in COMPONENTS {
                for side in ["right", "left"] {
                    head.push(format!("{kind}_{c}_{side}"));
                }
            }
        }
        let mut text = head.join(",") + "\n";
        for k in 0..50 {
            let t = k as f64 * 0.01;
            let v: Vec<String> = (1..head.len())
                .map(|j| {
                    if head[j].starts_with("meas") && (20..25).contains(&k) {
                        String::new()
                    } else {
                        format!("{}", (t * 6.0 + j as f64).sin())
                    }
                })
                .collect();
            text += &format!("{t},{}\n", v.join(","));
        }
        // Every series drawn: 12 predicted runs, 12 measured split by their gap into 24.
        let table = Table::parse(&text).unwrap();
        let runs = grf_curves(&table, "t", &dir.path().join("direct.svg")).unwrap();
        assert_eq!(runs, 36);
        // A table without the curves draws nothing.
        let empty = Table::parse("time_s,x\n0,1\n").unwrap();
        assert_eq!(
            grf_curves(&empty, "t", &dir.path().join("none.svg")).unwrap(),
            0
        );
        let mut r = row(3, json!({"friction_model": "cone"}), &[("r_fz", 0.97)]);
        r.artifact = Some(text.into_bytes());
        // An unreadable artifact is skipped, not an error.
        let mut bad = row(4, json!({"friction_model": "pyramid"}), &[]);
        bad.artifact = Some(b"time_s,a\n1,2,3\n".to_vec());
        let files = crate::kinds::plots("validation", &[r, bad], dir.path()).unwrap();
        assert_eq!(files.len(), 1);
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80]);
        for c in 0..6 {
            let label = component_label(c);
            assert!(svg.contains(&label), "{label}");
        }
        assert!(svg.contains("friction_model=cone") && svg.contains("0.970"));
        // Nothing to draw for other kinds.
        assert!(crate::kinds::plots("systematic", &[], dir.path())
            .unwrap()
            .is_empty());
    }

    #[test]
    fn foot_posture_heat_map_has_one_cell_per_job() {
        let dir = tempfile::tempdir().unwrap();
        let mut rows = Vec::new();
        // An uneven grid: cells are drawn by index, so none overlaps another.
        for (i, a) in [-15.0, -5.0, 0.0].iter().enumerate() {
            for (j, s) in [-2.5, 0.0, 2.5, 5.0].iter().enumerate() {
                rows.push(row(
                    (i * 4 + j) as u64,
                    json!({"apf_deg": a, "sev_deg": s}),
                    &[
                        ("r_fz", 1.0 - 0.001 * (a * a + s * s)),
                        ("cop_dev_ap_mm", a * 2.0),
                    ],
                ));
            }
        }
        // The study's baseline job (no offsets) draws no map of its own.
        let mut with_baseline = rows.clone();
        let mut base = row(99, json!({}), &[("r_fz", 1.0)]);
        base.baseline = true;
        with_baseline.push(base);
        let files = crate::kinds::plots("foot_posture", &with_baseline, dir.path()).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            ["foot_posture_r_fz.svg", "foot_posture_cop_dev_ap_mm.svg"]
        );
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        assert!(svg.contains("apf_deg") && svg.contains("sev_deg"));
        // 12 cells of one size, + the 64-step colour bar (+ backgrounds).
        let cells: Vec<(String, String)> = svg
            .lines()
            .filter(|l| l.starts_with("<rect") && !l.contains("#FFFFFF"))
            .map(|l| (attr(l, "width"), attr(l, "height")))
            .collect();
        assert_eq!(cells.len(), 12 + 64, "{} rects", cells.len());
        // Equal to the pixel rounding: the uneven steps (-15, -5, 0) got equal cells.
        for k in 0..2 {
            let v: Vec<i64> = cells[..12]
                .iter()
                .map(|c| if k == 0 { &c.0 } else { &c.1 }.parse().unwrap())
                .collect();
            let (lo, hi) = (v.iter().min().unwrap(), v.iter().max().unwrap());
            assert!(hi - lo <= 1, "{cells:?}");
        }
        // The best cell (0, 0) alone gets the top colour, the worst the bottom one.
        assert_eq!(colour(1.0, 0.5, 1.0), RGBColor(253, 231, 37));
        assert_eq!(colour(0.5, 0.5, 1.0), RGBColor(68, 1, 84));
        assert_eq!(svg.matches("fill=\"#FDE725\"").count(), 1);
        // Another swept setting: one map per value, not two settings in one cell.
        let mut two = rows.clone();
        for r in two.iter_mut().skip(6) {
            r.params["foot_posture_side"] = json!("left");
        }
        let files = crate::kinds::plots("foot_posture", &two, dir.path()).unwrap();
        assert_eq!(files.len(), 4, "{files:?}");
    }

    fn attr(line: &str, name: &str) -> String {
        let key = format!(" {name}=\"");
        line.split(&key)
            .nth(1)
            .and_then(|rest| rest.split('"').next())
            .unwrap_or_default()
            .to_string()
    }

    #[test]
    fn running_mean_draws_the_mean_and_its_band() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rm.svg");
        // Two samples are too few; 60 draw a band and a line.
        let few: Vec<ExportRow> = (1..3)
            .map(|i| row(i, json!({}), &[("r_fz", 0.5)]))
            .collect();
        assert!(!running_mean(&few, "r_fz", "t", &path).unwrap());
        let rows: Vec<ExportRow> = (1..61)
            .map(|i| row(i, json!({}), &[("r_fz", 0.9 + 0.001 * (i % 7) as f64)]))
            .collect();
        assert!(running_mean(&rows, "r_fz", "running mean", &path).unwrap());
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(
            svg.contains("<polygon") && svg.contains("<polyline"),
            "band and line"
        );
        assert!(svg.contains("samples N"));
    }

    #[test]
    fn boxplots_draw_a_box_per_component_and_panel() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("box.svg");
        let rows: Vec<ExportRow> = (1..41)
            .map(|i| {
                let m: Vec<(String, f64)> = COMPONENTS
                    .iter()
                    .flat_map(|c| {
                        [
                            (format!("r_{c}"), 0.9 + 0.002 * (i % 9) as f64),
                            (format!("eR_{c}"), 0.05 + 0.001 * (i % 5) as f64),
                        ]
                    })
                    .collect();
                ExportRow::done(i, json!({}), m)
            })
            .collect();
        let refs: Vec<&ExportRow> = rows.iter().collect();
        assert!(boxplots(&refs, "boxes", &path).unwrap());
        let svg = std::fs::read_to_string(&path).unwrap();
        // 12 boxes (6 components × r, e_R), each drawn as a filled rectangle.
        let rects = svg.matches("<rect").count();
        assert!(
            rects > 12,
            "{rects} rectangles (background + 12 boxes expected)"
        );
        assert!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.5) == 2.5);
        assert!(!boxplots(&[], "none", &path).unwrap());
    }
}
