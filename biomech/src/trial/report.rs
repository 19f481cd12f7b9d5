//! `check-trial` report: a pure summary of a loaded trial for a marker set, and a
//! CSV rendering of the per-plate force/CoP/free-moment series.
//!
//! The comparison with Vicon's `LGroundReactionForce`/`RGroundReactionForce` POINT
//! outputs uses Pearson's r per component over all frames (both series zero / NaN
//! where Vicon has no plate contact) and reports the least-squares gain
//! `k = Σ ours·vicon / Σ vicon²`, which reveals the unit of Vicon's output (≈ body mass
//! in kg when Vicon stores N/kg, ≈ 1 when N, ≈ −1 or −mass when it reports the
//! force on the plate).

use std::fmt::Write as _;

use serde::Serialize;

use super::events::ContactComparison;
use super::feet::FootOptions;
use super::forceplate::{intervals, PlateSeries};
use super::gaps::GapOptions;
use super::ground::{estimate_ground, GroundCorrection, GroundOptions};
use super::{MarkerSet, Side, Subject, Trial, TrialError};
use crate::numeric::stats::pearson_opt;

/// Per-plate summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlateReport {
    /// 1-based plate number.
    pub number: usize,
    /// C3D type.
    pub plate_type: i64,
    /// Frames above the load threshold.
    pub loaded_frames: usize,
    /// Loaded intervals `[start, end)`.
    pub loaded_intervals: Vec<(usize, usize)>,
    /// Peak vertical reaction (N).
    pub peak_fz_n: f64,
    /// Peak vertical reaction in body weights.
    pub peak_fz_bw: Option<f64>,
    /// Fraction of loaded frames with the CoP inside the outline (+ margin).
    pub cop_inside_fraction: Option<f64>,
    /// Sign applied to the measured force.
    pub reaction_sign: f64,
    /// ORIGIN negated for plausibility.
    pub origin_sign_flipped: bool,
    /// Feet the plate was assigned to.
    pub feet: Vec<Side>,
}

/// Per-foot comparison with Vicon's GRF output.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FootReport {
    /// Foot.
    pub side: Side,
    /// Vicon output compared with.
    pub vicon_output: Option<String>,
    /// Its unit string in the file.
    pub vicon_unit: Option<String>,
    /// Pearson r of Fx, Fy, Fz.
    pub r: [Option<f64>; 3],
    /// Least-squares gain ours/Vicon on Fz.
    pub gain_fz: Option<f64>,
    /// Peak vertical GRF of the foot in body weights.
    pub peak_fz_bw: Option<f64>,
    /// Frames with exactly this foot on exactly one plate.
    pub clean_frames: usize,
}

/// Marker availability for the set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerReport {
    /// Marker-set name.
    pub markerset: String,
    /// Set markers present in the trial.
    pub found: Vec<String>,
    /// Set markers absent (optional).
    pub missing: Vec<String>,
    /// Trial markers not in the set (ignored).
    pub unknown: Vec<String>,
    /// Gaps filled.
    pub gaps_filled: usize,
    /// Gaps left (optional markers).
    pub gaps_unfilled: usize,
}

/// Everything `check-trial` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialReport {
    /// Source file.
    pub source: String,
    /// Subject.
    pub subject: Subject,
    /// The file's up axis and floor, as brought to the internal z-up frame.
    pub lab: super::LabFrame,
    /// Frames `[a, b)` of the file kept by `trim_to_markers`, if the trial was cut.
    pub trimmed: Option<(usize, usize)>,
    /// Marker frames.
    pub n_frames: usize,
    /// Marker rate (Hz).
    pub marker_rate_hz: f64,
    /// First frame number.
    pub first_frame: usize,
    /// Analog rate (Hz).
    pub analog_rate_hz: f64,
    /// Analog channels.
    pub n_analog_channels: usize,
    /// Markers.
    pub markers: MarkerReport,
    /// Plates.
    pub plates: Vec<PlateReport>,
    /// Contacts vs events.
    pub contacts: ContactComparison,
    /// Per-foot GRF vs Vicon.
    pub feet: Vec<FootReport>,
    /// Ground-plane fit on the foot markers, thesis method (not applied to the data).
    pub ground: Option<GroundCorrection>,
    /// The same fit with per-marker centring ([`GroundOptions::centre_per_marker`]).
    pub ground_per_marker: Option<GroundCorrection>,
    /// Foot-marker plane correction after the thesis ground correction.
    pub foot_planes: Vec<FootPlaneReport>,
}

/// Foot-marker plane correction summary of one foot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FootPlaneReport {
    /// Foot.
    pub side: Side,
    /// Contact markers.
    pub markers: Vec<String>,
    /// Their mean height above the corrected ground in flat-foot frames (m).
    pub heights_m: Vec<f64>,
    /// Flat-foot frames used.
    pub n_reference_frames: usize,
}

impl TrialReport {
    /// Human-readable multi-line summary (what `check-trial` prints).
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let f = |v: Option<f64>, p: usize| v.map_or("n/a".to_string(), |x| format!("{x:.p$}"));
        let _ = writeln!(s, "trial {}", self.source);
        let _ = writeln!(
            s,
            "  subject {}: mass {} kg ({:?}), height {} m ({:?})",
            self.subject.name.as_deref().unwrap_or("?"),
            f(self.subject.mass_kg, 1),
            self.subject.mass_source,
            f(self.subject.height_m, 3),
            self.subject.height_source
        );
        let _ = writeln!(
            s,
            "  lab: up axis {} ({:?}); floor: plates' plane tilted {:.2}°, at {:.1} POINT units → internal z = 0",
            self.lab.up, self.lab.source, self.lab.floor_tilt_deg, self.lab.floor
        );
        if let Some((a, b)) = self.trimmed {
            let _ = writeln!(
                s,
                "  cut to file frames {a}..{b} (0-based): the longest stretch with every required marker"
            );
        }
        let _ = writeln!(
            s,
            "  {} frames @ {} Hz from frame {}; {} analog channels @ {} Hz",
            self.n_frames,
            self.marker_rate_hz,
            self.first_frame,
            self.n_analog_channels,
            self.analog_rate_hz
        );
        let m = &self.markers;
        let _ = writeln!(
            s,
            "  marker set {}: {} found, missing [{}], unknown [{}], gaps filled {}, unfilled {}",
            m.markerset,
            m.found.len(),
            m.missing.join(" "),
            m.unknown.join(" "),
            m.gaps_filled,
            m.gaps_unfilled
        );
        for p in &self.plates {
            let _ = writeln!(
                s,
                "  plate {} (type {}): peak Fz {:.1} N = {} BW, loaded {:?}, CoP inside {}, feet {:?}",
                p.number,
                p.plate_type,
                p.peak_fz_n,
                f(p.peak_fz_bw, 3),
                p.loaded_intervals,
                p.cop_inside_fraction.map_or("n/a".into(), |x| format!("{:.1}%", 100.0 * x)),
                p.feet
            );
        }
        for ft in &self.feet {
            let _ = writeln!(
                s,
                "  {:?} foot vs {}: r Fx {} Fy {} Fz {}, gain {} (unit {}), peak {} BW, clean frames {}",
                ft.side,
                ft.vicon_output.as_deref().unwrap_or("-"),
                f(ft.r[0], 4),
                f(ft.r[1], 4),
                f(ft.r[2], 4),
                f(ft.gain_fz, 2),
                ft.vicon_unit.as_deref().unwrap_or("-"),
                f(ft.peak_fz_bw, 3),
                ft.clean_frames
            );
        }
        for iv in &self.contacts.intervals {
            let _ = writeln!(
                s,
                "  contact {:?} frames [{}, {}) plates {:?}",
                iv.side, iv.start, iv.end, iv.plates
            );
        }
        for e in &self.contacts.events {
            let _ = writeln!(
                s,
                "  event {} {} at frame {}: detected {}, diff {}",
                e.event.context,
                e.event.label,
                e.event.frame,
                e.detected_frame.map_or("-".into(), |d| d.to_string()),
                e.difference_frames.map_or("-".into(), |d| format!("{d:+}"))
            );
        }
        let _ = writeln!(
            s,
            "  events matched {}/{}, max |diff| {} frames",
            self.contacts.matched,
            self.contacts.total,
            self.contacts
                .max_abs_difference_frames
                .map_or("-".into(), |d| d.to_string())
        );
        for (name, g) in [
            ("thesis", &self.ground),
            ("per-marker", &self.ground_per_marker),
        ] {
            if let Some(g) = g {
                let _ = writeln!(
                    s,
                    "  ground fit ({name}): tilt {:.3}°, {} candidates, rms {:.1} mm, offset {:.1} mm",
                    g.tilt_deg,
                    g.n_candidates,
                    1e3 * g.rms_residual_m,
                    1e3 * g.translation[2]
                );
            }
        }
        for fp in &self.foot_planes {
            let h: Vec<String> = fp
                .markers
                .iter()
                .zip(&fp.heights_m)
                .map(|(m, h)| format!("{m} {:+.1} mm", 1e3 * h))
                .collect();
            let _ = writeln!(
                s,
                "  foot plane {:?}: {} ({} flat frames)",
                fp.side,
                h.join(", "),
                fp.n_reference_frames
            );
        }
        s
    }
}

/// Settings of the report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReportOptions {
    /// Gap filling.
    pub gaps: GapOptions,
    /// Foot assignment and event matching.
    pub feet: FootOptions,
    /// Ground-plane fit.
    pub ground: GroundOptions,
}

/// Builds the report (pure; errors for missing required markers etc.).
pub fn report(
    trial: &Trial,
    set: &MarkerSet,
    opts: &ReportOptions,
) -> Result<TrialReport, TrialError> {
    let prepared = trial.prepare_markers(set, &opts.gaps)?;
    let feet = trial.foot_forces(set, &prepared, &opts.feet)?;
    let contacts = trial.contact_comparison(&feet, &opts.feet);
    let bw = trial.subject.weight_n();
    let margin = trial.options.plate.cop_outline_margin_m;
    let plates = trial
        .plates
        .iter()
        .zip(&feet.plates)
        .enumerate()
        .map(|(pi, (p, s))| {
            let peak = s.force.iter().map(|f| f[2]).fold(f64::MIN, f64::max);
            let loaded: Vec<usize> = (0..s.loaded.len()).filter(|&i| s.loaded[i]).collect();
            let inside = loaded
                .iter()
                .filter(|&&i| p.contains(s.cop[i], margin))
                .count();
            let mut sides: Vec<Side> = Vec::new();
            for sd in feet.assignment[pi].iter().flatten() {
                if !sides.contains(sd) {
                    sides.push(*sd);
                }
            }
            PlateReport {
                number: p.number,
                plate_type: p.plate_type,
                loaded_frames: loaded.len(),
                loaded_intervals: intervals(&s.loaded),
                peak_fz_n: peak,
                peak_fz_bw: bw.map(|w| peak / w),
                cop_inside_fraction: (!loaded.is_empty())
                    .then(|| inside as f64 / loaded.len() as f64),
                reaction_sign: s.sign,
                origin_sign_flipped: p.origin_sign_flipped,
                feet: sides,
            }
        })
        .collect();
    let foot_reports = Side::BOTH
        .iter()
        .map(|&side| {
            let name = match side {
                Side::Left => "LGroundReactionForce",
                Side::Right => "RGroundReactionForce",
            };
            let ours = feet.side(side);
            let vicon = trial.model_output(name);
            let mut r = [None; 3];
            let mut gain = None;
            if let Some(v) = vicon {
                for (d, rd) in r.iter_mut().enumerate() {
                    let a: Vec<f64> = ours.iter().map(|f| f.force[d]).collect();
                    let b: Vec<f64> = v.values.iter().map(|x| x[d]).collect();
                    *rd = pearson_opt(&a, &b);
                }
                let (mut sab, mut sbb) = (0.0, 0.0);
                for (f, x) in ours.iter().zip(&v.values) {
                    if x[2].is_finite() {
                        sab += f.force[2] * x[2];
                        sbb += x[2] * x[2];
                    }
                }
                gain = (sbb > 0.0).then(|| sab / sbb);
            }
            let peak = ours.iter().map(|f| f.force[2]).fold(f64::MIN, f64::max);
            FootReport {
                side,
                vicon_output: vicon.map(|v| v.name.clone()),
                vicon_unit: vicon.map(|v| v.unit.clone()),
                r,
                gain_fz: gain,
                peak_fz_bw: bw.map(|w| peak / w),
                clean_frames: ours.iter().filter(|f| f.clean).count(),
            }
        })
        .collect();
    let foot_tracks: Vec<&[[f64; 3]]> = set
        .all_foot_markers()
        .iter()
        .filter_map(|m| prepared.track(m).map(|t| t.positions.as_slice()))
        .collect();
    let ground = estimate_ground(&foot_tracks, trial.marker_rate_hz, &opts.ground);
    let ground_per_marker = estimate_ground(
        &foot_tracks,
        trial.marker_rate_hz,
        &GroundOptions {
            centre_per_marker: true,
            ..opts.ground.clone()
        },
    );
    let mut foot_planes = Vec::new();
    if let Some(g) = &ground {
        let mut corrected = prepared.clone();
        corrected.apply_ground(g);
        if let Ok(fp) = corrected.correct_foot_marker_planes(
            set,
            trial.marker_rate_hz,
            opts.ground.max_speed_m_s,
        ) {
            for (side, markers, c) in fp {
                foot_planes.push(FootPlaneReport {
                    side,
                    markers,
                    heights_m: c.heights,
                    n_reference_frames: c.n_reference_frames,
                });
            }
        }
    }
    Ok(TrialReport {
        source: trial.source.clone(),
        subject: trial.subject.clone(),
        lab: trial.lab.clone(),
        trimmed: trial.trimmed,
        n_frames: trial.n_frames,
        marker_rate_hz: trial.marker_rate_hz,
        first_frame: trial.first_frame,
        analog_rate_hz: trial.analog.rate_hz,
        n_analog_channels: trial.analog.channels.len(),
        markers: MarkerReport {
            markerset: set.name.clone(),
            found: prepared.tracks.iter().map(|t| t.name.clone()).collect(),
            missing: prepared.missing.clone(),
            unknown: prepared.unknown.clone(),
            gaps_filled: prepared.gaps.iter().filter(|g| g.filled).count(),
            gaps_unfilled: prepared.gaps.iter().filter(|g| !g.filled).count(),
        },
        plates,
        contacts,
        feet: foot_reports,
        ground,
        ground_per_marker,
        foot_planes,
    })
}

/// CSV of per-plate force (N), CoP (m) and free moment (N·m) at marker rate, with a
/// header row: `frame,time_s,fp1_fx_n,fp1_fy_n,fp1_fz_n,fp1_cop_x_m,fp1_cop_y_m,
/// fp1_cop_z_m,fp1_free_moment_nm,fp1_loaded,fp2_…`. NaN prints as an empty field.
pub fn plate_csv(series: &[PlateSeries], marker_rate_hz: f64, first_frame: usize) -> String {
    let cols = [
        "fx_n",
        "fy_n",
        "fz_n",
        "cop_x_m",
        "cop_y_m",
        "cop_z_m",
        "free_moment_nm",
        "loaded",
    ];
    let mut head = vec!["frame".to_string(), "time_s".to_string()];
    for p in series {
        head.extend(cols.iter().map(|col| format!("fp{}_{col}", p.number)));
    }
    let n_frames = series.iter().map(|p| p.force.len()).max().unwrap_or(0);
    let rows = (0..n_frames).map(|f| {
        let frame = first_frame + f;
        let mut row = vec![
            frame.to_string(),
            format!("{:.6}", (frame as f64 - 1.0) / marker_rate_hz),
        ];
        for p in series {
            let (fo, c) = (p.force[f], p.cop[f]);
            row.extend(
                [fo[0], fo[1], fo[2], c[0], c[1], c[2], p.free_moment[f]]
                    .map(|v| crate::table::num(v, 6)),
            );
            row.push(if p.loaded[f] { "1" } else { "0" }.into());
        }
        row
    });
    crate::table::write_csv(&head, rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testdata::trial;

    #[test]
    fn report_on_bundled_trial() {
        let t = trial();
        let set = MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let r = report(t, &set, &ReportOptions::default()).unwrap();
        let json = serde_json::to_string_pretty(&r).unwrap();
        assert!(json.contains("\"peak_fz_bw\""));
        let stepped: Vec<&PlateReport> = r.plates.iter().filter(|p| p.loaded_frames > 10).collect();
        assert_eq!(stepped.len(), 3);
        for p in &stepped {
            let bw = p.peak_fz_bw.unwrap();
            assert!((1.0..1.1).contains(&bw), "plate {} {bw}", p.number);
            assert_eq!(p.cop_inside_fraction, Some(1.0), "plate {}", p.number);
            assert_eq!(p.feet.len(), 1, "plate {} feet {:?}", p.number, p.feet);
        }
        for f in &r.feet {
            assert!(f.r[2].unwrap() >= 0.99, "{:?} r_fz {:?}", f.side, f.r[2]);
        }
        assert!(r.contacts.max_abs_difference_frames.unwrap() <= 2);
        let g = r.ground.as_ref().expect("ground fit");
        assert!(g.tilt_deg < 2.0, "lab floor tilt {}", g.tilt_deg);
        let gm = r.ground_per_marker.as_ref().expect("per-marker ground fit");
        assert!(
            gm.tilt_deg < 2.0,
            "lab floor tilt (per marker) {}",
            gm.tilt_deg
        );
        assert_eq!(r.foot_planes.len(), 2);
        for fp in &r.foot_planes {
            assert!(fp.n_reference_frames >= 5, "{:?}", fp);
            // heel/toe marker centres sit within a few cm of the fitted ground
            for h in &fp.heights_m {
                assert!(h.abs() < 0.05, "{fp:?}");
            }
        }
        let text = r.to_text();
        assert!(text.contains("plate 1 (type 2)") && text.contains("events matched"));
        if std::env::var("I2S_PRINT_REPORT").is_ok() {
            println!("{text}");
        }
    }

    #[test]
    fn csv_has_header_and_one_row_per_frame() {
        let t = trial();
        let series = t.plate_series();
        let csv = plate_csv(&series, t.marker_rate_hz, t.first_frame);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), t.n_frames + 1);
        let header: Vec<&str> = lines[0].split(',').collect();
        assert_eq!(header.len(), 2 + 8 * series.len());
        assert_eq!(header[4], "fp1_fz_n");
        let row: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(row.len(), header.len());
        assert_eq!(row[0], "249");
        assert_eq!(row[1], "2.480000");
    }
}
