//! SVG plots of a study's results (plotters, SVG backend — no fonts or system libraries):
//!
//! - `validation`: per job, the predicted and measured ground reactions of both feet over
//!   time, one panel per component (Fx Fy Fz / body weight, Mx My Mz / body weight ·
//!   height), from the job's curves artifact (thesis figure 4.2 style);
//! - `foot_posture`: per metric (`r_fz`, `eR_fz`, `r_my`, `cop_dev_ap_mm`,
//!   `cop_dev_ml_mm`), a heat map over the plantarflexion × eversion offsets (thesis
//!   figures 4.5–4.6 style).
//!
//! Pure apart from writing the files; a study kind without plots writes none.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::queue::ExportRow;
use crate::{Error, Result};

const COMPONENTS: [(&str, &str); 6] = [
    ("fx", "Fx / BW"),
    ("fy", "Fy / BW"),
    ("fz", "Fz / BW"),
    ("mx", "Mx / (BW·H)"),
    ("my", "My / (BW·H)"),
    ("mz", "Mz / (BW·H)"),
];

/// Foot-posture metrics drawn as heat maps.
pub const FOOT_POSTURE_METRICS: [&str; 5] =
    ["r_fz", "eR_fz", "r_my", "cop_dev_ap_mm", "cop_dev_ml_mm"];

/// A CSV table with named columns (the job artifacts): empty or unparsable cells are NaN.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Table {
    /// Parses `text` (first line the header). Errors name the line.
    pub fn parse(text: &str) -> std::result::Result<Table, String> {
        let mut lines = text.lines();
        let columns: Vec<String> = lines
            .next()
            .ok_or("empty table")?
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let mut rows = Vec::new();
        for (i, l) in lines.enumerate() {
            if l.trim().is_empty() {
                continue;
            }
            let r: Vec<f64> = l
                .split(',')
                .map(|c| c.trim().parse().unwrap_or(f64::NAN))
                .collect();
            if r.len() != columns.len() {
                return Err(format!(
                    "line {}: {} cells for {} columns",
                    i + 2,
                    r.len(),
                    columns.len()
                ));
            }
            rows.push(r);
        }
        Ok(Table { columns, rows })
    }

    /// The column `name`, if present.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let k = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.iter().map(|r| r[k]).collect())
    }
}

fn draw_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> Error + '_ {
    move |e| Error::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e.to_string()),
    }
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
/// panels. Returns false (nothing written) when the table lacks the time column.
pub fn grf_curves(table: &Table, title: &str, path: &Path) -> Result<bool> {
    let Some(t) = table.column("time_s") else {
        return Ok(false);
    };
    let root = SVGBackend::new(path, (1200, 720)).into_drawing_area();
    let e = draw_err(path);
    root.fill(&WHITE).map_err(&e)?;
    let root = root.titled(title, ("sans-serif", 18)).map_err(&e)?;
    let panels = root.split_evenly((2, 3));
    for ((c, label), area) in COMPONENTS.iter().zip(panels.iter()) {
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
        panel(area, label, &t, &series, *c == "fx").map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(true)
}

type DrawResult<T> = std::result::Result<T, DrawingAreaErrorKind<std::io::Error>>;

fn panel(
    area: &DrawingArea<SVGBackend, Shift>,
    label: &str,
    t: &[f64],
    series: &[(String, RGBColor, bool, Vec<f64>)],
    legend: bool,
) -> DrawResult<()> {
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
            RGBColor(colour.0 / 2, colour.1 / 2, colour.2 / 2).stroke_width(2)
        };
        let mut first = true;
        for seg in segments(t, ys) {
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
    Ok(())
}

/// A heat map of `metric` over the grid of `x_param` × `y_param` (one cell per done
/// job; missing cells blank). Returns false when no job has all three values.
pub fn heat_map(
    rows: &[ExportRow],
    x_param: &str,
    y_param: &str,
    metric: &str,
    path: &Path,
) -> Result<bool> {
    let mut cells: BTreeMap<(i64, i64), f64> = BTreeMap::new();
    let key = |v: f64| (v * 1e6).round() as i64;
    for r in rows.iter().filter(|r| r.status == "done" && !r.baseline) {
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
    let e = draw_err(path);
    let root = SVGBackend::new(path, (780, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (plot, bar) = root.split_horizontally(660);
    let half = |v: &[i64], k: usize| {
        let d = if v.len() > 1 {
            (v[1] - v[0]) as f64 / 2e6
        } else {
            0.5
        };
        (v[0] as f64 / 1e6 - d, v[v.len() - 1] as f64 / 1e6 + d, k)
    };
    let (x0, x1, _) = half(&xs, 0);
    let (y0, y1, _) = half(&ys, 1);
    let mut chart = ChartBuilder::on(&plot)
        .caption(
            format!("{metric} over {x_param} × {y_param} (range {lo:.3} … {hi:.3})"),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(&e)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x_param)
        .y_desc(y_param)
        .draw()
        .map_err(&e)?;
    let dx = if xs.len() > 1 {
        (xs[1] - xs[0]) as f64 / 2e6
    } else {
        0.5
    };
    let dy = if ys.len() > 1 {
        (ys[1] - ys[0]) as f64 / 2e6
    } else {
        0.5
    };
    chart
        .draw_series(cells.iter().map(|(&(x, y), &v)| {
            let (x, y) = (x as f64 / 1e6, y as f64 / 1e6);
            Rectangle::new(
                [(x - dx, y - dy), (x + dx, y + dy)],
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
        .build_cartesian_2d(0.0..1.0, lo..hi.max(lo + 1e-12))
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
        let a = lo + (hi - lo) * k as f64 / steps as f64;
        let b = lo + (hi - lo) * (k + 1) as f64 / steps as f64;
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

/// Plots of a study's results into `dir` (created); returns the files written.
/// `rows` need their artifacts for the validation curves.
pub fn study_plots(kind: &str, rows: &[ExportRow], dir: &Path) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let mk = |dir: &Path| {
        std::fs::create_dir_all(dir).map_err(|source| Error::Io {
            path: dir.display().to_string(),
            source,
        })
    };
    match kind {
        "validation" => {
            for r in rows.iter().filter(|r| r.status == "done") {
                let Some(bytes) = &r.artifact else { continue };
                let Ok(text) = std::str::from_utf8(bytes) else {
                    continue;
                };
                let table = Table::parse(text)
                    .map_err(|why| Error::Spec(format!("artifact of job {}: {why}", r.index)))?;
                mk(dir)?;
                let path = dir.join(format!("grf_job_{:06}.svg", r.index));
                let title = format!(
                    "job {} {} — predicted (solid) vs measured (dashed); r Fz {}",
                    r.index,
                    crate::report::label_with(&r.params, true),
                    r.metrics
                        .get("r_fz")
                        .copied()
                        .flatten()
                        .map_or("–".into(), |v| format!("{v:.3}"))
                );
                if grf_curves(&table, &title, &path)? {
                    written.push(path);
                }
            }
        }
        "foot_posture" => {
            for m in FOOT_POSTURE_METRICS {
                mk(dir)?;
                let path = dir.join(format!("foot_posture_{m}.svg"));
                if heat_map(rows, "apf_deg", "sev_deg", m, &path)? {
                    written.push(path);
                }
            }
        }
        _ => {}
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn row(index: u64, params: serde_json::Value, metrics: &[(&str, f64)]) -> ExportRow {
        ExportRow {
            index,
            params,
            baseline: false,
            status: "done".into(),
            attempts: 1,
            failures: 0,
            worker: None,
            leased_at: None,
            finished_at: None,
            run_seconds: None,
            error: None,
            metrics: metrics
                .iter()
                .map(|(k, v)| (k.to_string(), Some(*v)))
                .collect(),
            artifact: None,
        }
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
            for (c, _) in COMPONENTS {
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
        let mut r = row(3, json!({"friction_model": "cone"}), &[("r_fz", 0.97)]);
        r.artifact = Some(text.into_bytes());
        let files = study_plots("validation", &[r], dir.path()).unwrap();
        assert_eq!(files.len(), 1);
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80]);
        for (_, label) in COMPONENTS {
            assert!(svg.contains(label), "{label}");
        }
        assert!(svg.contains("friction_model=cone") && svg.contains("0.970"));
        // 12 series; the measured ones split by the gap: 6 + 6 × 2 = 18 runs, plus the
        // legend samples.
        let lines = svg.matches("<polyline").count();
        assert!(lines >= 18, "{lines} polylines");
        // Nothing to draw for other kinds.
        assert!(study_plots("systematic", &[], dir.path())
            .unwrap()
            .is_empty());
    }

    #[test]
    fn foot_posture_heat_map_has_one_cell_per_job() {
        let dir = tempfile::tempdir().unwrap();
        let mut rows = Vec::new();
        for (i, a) in [-5.0, 0.0, 5.0].iter().enumerate() {
            for (j, s) in [-2.5, 0.0, 2.5, 5.0].iter().enumerate() {
                rows.push(row(
                    (i * 4 + j) as u64,
                    json!({"apf_deg": a, "sev_deg": s}),
                    &[
                        ("r_fz", 1.0 - 0.01 * (a * a + s * s)),
                        ("cop_dev_ap_mm", a * 2.0),
                    ],
                ));
            }
        }
        let files = study_plots("foot_posture", &rows, dir.path()).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            ["foot_posture_r_fz.svg", "foot_posture_cop_dev_ap_mm.svg"]
        );
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        // 12 cells + the 64-step colour bar + the background.
        let rects = svg.matches("<rect").count();
        assert!((12 + 64..=12 + 64 + 4).contains(&rects), "{rects} rects");
        assert!(svg.contains("apf_deg") && svg.contains("sev_deg"));
        // The best cell (0, 0) gets the top colour, the worst the bottom one.
        assert_eq!(colour(1.0, 0.5, 1.0), RGBColor(253, 231, 37));
        assert_eq!(colour(0.5, 0.5, 1.0), RGBColor(68, 1, 84));
    }
}
