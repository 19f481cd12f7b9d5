//! Per-foot ground reaction from the force plates.
//!
//! For every loaded plate and frame, the foot on it is decided from the foot markers
//! (the marker set's `foot = true` markers of each side): a foot is *on* a plate when
//! at least one of its foot markers lies inside the plate outline (grown by
//! [`FootOptions::outline_margin_m`]) and below [`FootOptions::max_marker_height_m`].
//! If exactly one foot is on the plate it gets the plate's load. If both are and only
//! one of them has a *low* foot marker over the plate (near that marker's local stance
//! height and slow, see below), that one gets it: the other is a swing foot passing
//! over the plate, as it does over every plate of a walkway laid in one lane. Otherwise the foot whose nearest
//! foot marker is horizontally closest to the CoP gets it and the frame is not "clean";
//! if neither foot is on the plate, the load is not attributed to the subject.
//!
//! A frame is *clean* for a foot when exactly one plate carries it, no other foot is on
//! that plate, and the other foot is not possibly loading the floor outside the plates:
//! the other foot has no plate and one of its foot markers is within
//! [`FootOptions::unmeasured_contact_band_m`] of that marker's lowest height over
//! `± contact_window_s` (its local stance height; local, so a sloped walkway or marker
//! volume does not matter) while moving horizontally slower than
//! [`FootOptions::unmeasured_contact_speed_mps`] (a swing foot passes its toe marker
//! within 1–2 cm of its stance height at minimum toe clearance, but at walking speed
//! or faster, so height alone would drop mid-single-support). Without this test, frames
//! where the other foot has already touched down on the floor count as single support
//! and the measured load of the plate foot looks too small.
//!
//! A foot's GRF is the sum over the plates assigned to it; its CoP is the
//! `Fz`-weighted mean of the plate CoPs, and its free moment about the vertical is
//! `Σ [T_i + ((p_i − p) × F_i)_z]` (moments transferred to the combined CoP `p`).

use serde::{Deserialize, Serialize};

use super::events::{compare_events, ContactComparison, ContactInterval};
use super::forceplate::{intervals, PlateSeries};
use super::gaps::PreparedMarkers;
use super::{MarkerSet, Side, Trial, TrialError};

/// Settings for foot ↔ plate assignment and contact detection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FootOptions {
    /// A foot marker counts as on a plate within this margin of the outline (m).
    pub outline_margin_m: f64,
    /// … and below this height above the plate surface (m).
    pub max_marker_height_m: f64,
    /// Largest event ↔ contact-boundary distance considered a match (frames).
    pub event_window_frames: usize,
    /// The other foot may be on the floor (unmeasured) when one of its foot markers is
    /// within this height of its local minimum (m); such frames are not clean.
    /// `0` disables the test.
    pub unmeasured_contact_band_m: f64,
    /// Half-width of the window for that local minimum (s); about one gait cycle so it
    /// contains a stance phase.
    pub contact_window_s: f64,
    /// … and only while that marker's horizontal speed is below this (m/s): a low but
    /// fast marker is a swing foot passing, not a foot on the floor. `0` drops the speed
    /// condition (height alone decides).
    pub unmeasured_contact_speed_mps: f64,
}

impl Default for FootOptions {
    fn default() -> Self {
        FootOptions {
            outline_margin_m: 0.05,
            max_marker_height_m: 0.25,
            event_window_frames: 10,
            unmeasured_contact_band_m: 0.02,
            contact_window_s: 1.0,
            unmeasured_contact_speed_mps: 1.0,
        }
    }
}

/// One foot's reaction in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FootFrame {
    /// GRF on the foot (N), zero when unloaded.
    pub force: [f64; 3],
    /// CoP (m), NaN when unloaded.
    pub cop: [f64; 3],
    /// Free moment about the vertical (N·m), NaN when unloaded.
    pub free_moment: f64,
    /// Number of plates loaded by this foot.
    pub n_plates: usize,
    /// Exactly one plate carries this foot and no other foot is on that plate.
    pub clean: bool,
}

/// Per-foot reaction over the trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FootForces {
    /// Left foot per frame.
    pub left: Vec<FootFrame>,
    /// Right foot per frame.
    pub right: Vec<FootFrame>,
    /// Per plate (index as in `plates`), per frame: the foot it was assigned to.
    pub assignment: Vec<Vec<Option<Side>>>,
    /// The plate series they were built from.
    pub plates: Vec<PlateSeries>,
}

impl FootForces {
    /// Frames of one foot.
    pub fn side(&self, side: Side) -> &[FootFrame] {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }

    /// Frames where each foot is clean (`[left, right]`).
    pub fn clean_frames(&self, side: Side) -> Vec<usize> {
        self.side(side)
            .iter()
            .enumerate()
            .filter(|(_, f)| f.clean)
            .map(|(i, _)| i)
            .collect()
    }

    /// Contact intervals of both feet from the assigned plate loads.
    pub fn contact_intervals(&self) -> Vec<ContactInterval> {
        let mut out = Vec::new();
        for side in Side::BOTH {
            let frames = self.side(side);
            let mask: Vec<bool> = frames.iter().map(|f| f.n_plates > 0).collect();
            for (s, e) in intervals(&mask) {
                let mut plates: Vec<usize> = Vec::new();
                for (pi, asg) in self.assignment.iter().enumerate() {
                    if asg[s..e].contains(&Some(side)) {
                        plates.push(self.plates[pi].number);
                    }
                }
                out.push(ContactInterval {
                    side,
                    start: s,
                    end: e,
                    plates,
                    cut_at_start: s == 0,
                    cut_at_end: e == frames.len(),
                });
            }
        }
        out
    }
}

/// Per frame: the track is within `band` of its minimum height over `± window` frames and
/// (with `max_speed > 0`) moves horizontally slower than `max_speed` (central
/// differences at `rate_hz`); all false when `band <= 0`.
fn low_track(
    t: &[[f64; 3]],
    band: f64,
    window: usize,
    max_speed: f64,
    rate_hz: f64,
    n: usize,
) -> Vec<bool> {
    let mut out = vec![false; n];
    if band <= 0.0 {
        return out;
    }
    for (f, o) in out.iter_mut().enumerate() {
        let z = t.get(f).map_or(f64::NAN, |p| p[2]);
        if !z.is_finite() {
            continue;
        }
        if max_speed > 0.0 {
            let (a, b) = (f.saturating_sub(1), (f + 1).min(t.len() - 1));
            if b > a {
                let dt = (b - a) as f64 / rate_hz;
                let v = horiz_dist(t[a], t[b]) / dt;
                // Unknown speed (a gap) keeps the height test alone: conservative.
                if v.is_finite() && v > max_speed {
                    continue;
                }
            }
        }
        let lo = f.saturating_sub(window);
        let hi = (f + window + 1).min(t.len());
        let zmin = t[lo..hi]
            .iter()
            .map(|p| p[2])
            .filter(|v| v.is_finite())
            .fold(f64::INFINITY, f64::min);
        if z - zmin <= band {
            *o = true;
        }
    }
    out
}

fn horiz_dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

impl Trial {
    /// Per-foot GRF/CoP/free moment (see module docs). `markers` are this trial's
    /// markers prepared for `set` (gap-filled).
    pub fn foot_forces(
        &self,
        set: &MarkerSet,
        markers: &PreparedMarkers,
        opts: &FootOptions,
    ) -> Result<FootForces, TrialError> {
        let plates = self.plate_series();
        let n = self.n_frames;
        let foot_tracks = |side: Side| -> Result<Vec<&[[f64; 3]]>, TrialError> {
            let names = set.foot_markers(side);
            let v: Vec<&[[f64; 3]]> = names
                .iter()
                .filter_map(|m| markers.track(m).map(|t| t.positions.as_slice()))
                .collect();
            if v.is_empty() {
                return Err(TrialError::Data {
                    file: self.source.clone(),
                    message: format!(
                        "marker set {} has no {side:?} foot markers in the trial",
                        set.name
                    ),
                });
            }
            Ok(v)
        };
        let feet = [foot_tracks(Side::Left)?, foot_tracks(Side::Right)?];
        // [left, right] per foot marker and frame: near its local stance height and slow
        // (the foot may be loading the ground there).
        let low: Vec<Vec<Vec<bool>>> = feet
            .iter()
            .map(|tracks| {
                tracks
                    .iter()
                    .map(|t| {
                        low_track(
                            t,
                            opts.unmeasured_contact_band_m,
                            (opts.contact_window_s * self.marker_rate_hz).round() as usize,
                            opts.unmeasured_contact_speed_mps,
                            self.marker_rate_hz,
                            n,
                        )
                    })
                    .collect()
            })
            .collect();
        let low_any = |foot: usize, f: usize| low[foot].iter().any(|l| l[f]);
        let mut assignment = vec![vec![None; n]; plates.len()];
        let mut clean_plate = vec![vec![false; n]; plates.len()];
        for (pi, (plate, s)) in self.plates.iter().zip(&plates).enumerate() {
            for f in 0..n {
                if !s.loaded[f] {
                    continue;
                }
                let on: Vec<bool> = feet
                    .iter()
                    .map(|tracks| {
                        tracks.iter().any(|t| {
                            let p = t[f];
                            p[0].is_finite()
                                && plate.contains(p, opts.outline_margin_m)
                                && p[2] - plate.centre[2] < opts.max_marker_height_m
                        })
                    })
                    .collect();
                // A foot marker low over this plate: that foot may stand on it.
                let low_here: Vec<bool> = (0..2)
                    .map(|foot| {
                        feet[foot].iter().zip(&low[foot]).any(|(t, l)| {
                            l[f] && t[f][0].is_finite()
                                && plate.contains(t[f], opts.outline_margin_m)
                        })
                    })
                    .collect();
                let side = match (on[0], on[1]) {
                    (true, false) => Some(Side::Left),
                    (false, true) => Some(Side::Right),
                    // no foot near the plate: the load is not the subject's
                    (false, false) => None,
                    // both near: a swing foot passing over the plate is not on it.
                    (true, true) if low_here[0] != low_here[1] => {
                        Some(if low_here[0] { Side::Left } else { Side::Right })
                    }
                    (true, true) => {
                        let d: Vec<f64> = feet
                            .iter()
                            .map(|tracks| {
                                tracks
                                    .iter()
                                    .map(|t| horiz_dist(t[f], s.cop[f]))
                                    .filter(|d| d.is_finite())
                                    .fold(f64::INFINITY, f64::min)
                            })
                            .collect();
                        if d[0].is_finite() || d[1].is_finite() {
                            Some(if d[0] <= d[1] {
                                Side::Left
                            } else {
                                Side::Right
                            })
                        } else {
                            None
                        }
                    }
                };
                assignment[pi][f] = side;
                clean_plate[pi][f] = on[0] != on[1] || low_here[0] != low_here[1];
            }
        }
        let n_assigned = |side: Side, f: usize| {
            (0..plates.len())
                .filter(|&pi| assignment[pi][f] == Some(side))
                .count()
        };
        let build = |side: Side| -> Vec<FootFrame> {
            let other = match side {
                Side::Left => Side::Right,
                Side::Right => Side::Left,
            };
            let other_foot = match other {
                Side::Left => 0,
                Side::Right => 1,
            };
            (0..n)
                .map(|f| {
                    let idx: Vec<usize> = (0..plates.len())
                        .filter(|&pi| assignment[pi][f] == Some(side))
                        .collect();
                    let other_unmeasured = low_any(other_foot, f) && n_assigned(other, f) == 0;
                    if idx.is_empty() {
                        return FootFrame {
                            force: [0.0; 3],
                            cop: [f64::NAN; 3],
                            free_moment: f64::NAN,
                            n_plates: 0,
                            clean: false,
                        };
                    }
                    let mut force = [0.0; 3];
                    let mut cop = [0.0; 3];
                    let mut fz = 0.0;
                    for &pi in &idx {
                        let fp = plates[pi].force[f];
                        for d in 0..3 {
                            force[d] += fp[d];
                            cop[d] += plates[pi].cop[f][d] * fp[2];
                        }
                        fz += fp[2];
                    }
                    for c in &mut cop {
                        *c /= fz;
                    }
                    let mut tz = 0.0;
                    for &pi in &idx {
                        let (p, fp) = (plates[pi].cop[f], plates[pi].force[f]);
                        let (rx, ry) = (p[0] - cop[0], p[1] - cop[1]);
                        tz += plates[pi].free_moment[f] + rx * fp[1] - ry * fp[0];
                    }
                    FootFrame {
                        force,
                        cop,
                        free_moment: tz,
                        n_plates: idx.len(),
                        clean: idx.len() == 1 && clean_plate[idx[0]][f] && !other_unmeasured,
                    }
                })
                .collect()
        };
        Ok(FootForces {
            left: build(Side::Left),
            right: build(Side::Right),
            assignment,
            plates,
        })
    }

    /// Plate-detected contact intervals per foot next to the file's Foot Strike /
    /// Foot Off events.
    pub fn contact_comparison(&self, feet: &FootForces, opts: &FootOptions) -> ContactComparison {
        compare_events(
            &feet.contact_intervals(),
            &self.events,
            opts.event_window_frames,
        )
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::super::gaps::GapOptions;
    use super::*;
    use crate::testdata::trial;

    fn setup() -> (FootForces, ContactComparison) {
        let t = trial();
        let set = MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let m = t.prepare_markers(&set, &GapOptions::default()).unwrap();
        let feet = t.foot_forces(&set, &m, &FootOptions::default()).unwrap();
        let c = t.contact_comparison(&feet, &FootOptions::default());
        (feet, c)
    }

    #[test]
    fn a_low_but_fast_marker_is_a_swing_foot_not_a_foot_on_the_floor() {
        // 100 Hz: stance at z = 0.04 (frames 0..40, still), swing passing at 1 cm above
        // the stance height at 4 m/s (frames 40..80), stance again from 80.
        let track: Vec<[f64; 3]> = (0..120)
            .map(|f| match f {
                0..40 => [0.0, 0.0, 0.04],
                40..80 => [0.04 * (f - 40) as f64, 0.0, 0.05],
                _ => [1.6, 0.0, 0.04],
            })
            .collect();
        let with_speed = low_track(&track, 0.02, 100, 1.0, 100.0, 120);
        let height_only = low_track(&track, 0.02, 100, 0.0, 100.0, 120);
        assert!(with_speed[10] && with_speed[100]);
        assert!(height_only[60], "1 cm above stance is low by height alone");
        assert!(!with_speed[60], "but it moves at 4 m/s");
        // A gap (NaN neighbour) keeps the height test alone.
        let mut gappy = track.clone();
        gappy[59] = [f64::NAN; 3];
        let g = low_track(&gappy, 0.02, 100, 1.0, 100.0, 120);
        assert!(g[60]);
    }

    #[test]
    fn each_stepped_plate_goes_to_one_foot_and_matches_vicon() {
        let t = trial();
        let (feet, _) = setup();
        let mass = t.subject.mass_kg.unwrap();
        for (side, name) in [
            (Side::Left, "LGroundReactionForce"),
            (Side::Right, "RGroundReactionForce"),
        ] {
            let vicon = t.model_output(name).unwrap();
            let ours: Vec<f64> = feet.side(side).iter().map(|f| f.force[2] / mass).collect();
            let theirs: Vec<f64> = vicon.values.iter().map(|v| v[2]).collect();
            let r = crate::numeric::stats::pearson_opt(&ours, &theirs).unwrap();
            assert!(r >= 0.99, "{side:?} Fz r = {r}");
            assert!(feet.clean_frames(side).len() > 30, "{side:?} clean frames");
        }
        // Single support of the right foot on plate 1 while the left swings over it
        // (Left Foot Off at frame 55, Left Foot Strike at 94): every frame is clean.
        let right = feet.side(Side::Right);
        for f in 60..90 {
            assert!(
                right[f].clean,
                "frame {f}: the swinging left foot spoilt it"
            );
        }
        for asg in &feet.assignment {
            let sides: std::collections::BTreeSet<_> =
                asg.iter().flatten().map(|s| *s as u8).collect();
            assert!(sides.len() <= 1, "a plate was given to both feet");
        }
    }

    #[test]
    fn plate_forces_reproduce_vicon_within_contact_without_auto_zero() {
        // Vicon did not zero the plates, so compare with auto-zero off: per plate,
        // during its contact, all three components within 0.02 N/kg RMS.
        use super::super::TrialOptions;
        use crate::testdata::bytes;
        let mut o = TrialOptions::default();
        o.plate.auto_zero_max_n = 0.0;
        let t = Trial::from_c3d_bytes(bytes(), "x.c3d", &o).unwrap();
        let mass = t.subject.mass_kg.unwrap();
        let set = MarkerSet::builtin("plug_in_gait_lower_body").unwrap();
        let m = t.prepare_markers(&set, &GapOptions::default()).unwrap();
        let feet = t.foot_forces(&set, &m, &FootOptions::default()).unwrap();
        for iv in feet.contact_intervals() {
            let name = match iv.side {
                Side::Left => "LGroundReactionForce",
                Side::Right => "RGroundReactionForce",
            };
            let v = &t.model_output(name).unwrap().values;
            for d in 0..3 {
                let rms = ((iv.start..iv.end)
                    .map(|f| (feet.side(iv.side)[f].force[d] / mass - v[f][d]).powi(2))
                    .sum::<f64>()
                    / (iv.end - iv.start) as f64)
                    .sqrt();
                assert!(
                    rms < 0.02,
                    "{:?} plates {:?} axis {d}: rms {rms} N/kg",
                    iv.side,
                    iv.plates
                );
            }
        }
    }

    #[test]
    fn cop_lies_under_the_foot() {
        let t = trial();
        let set = MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let m = t.prepare_markers(&set, &GapOptions::default()).unwrap();
        let feet = t.foot_forces(&set, &m, &FootOptions::default()).unwrap();
        for (side, heel, toe) in [(Side::Left, "LHEE", "LTOE"), (Side::Right, "RHEE", "RTOE")] {
            let (h, to) = (
                &m.track(heel).unwrap().positions,
                &m.track(toe).unwrap().positions,
            );
            for (f, ff) in feet.side(side).iter().enumerate() {
                if !ff.clean || ff.force[2] < 100.0 {
                    continue;
                }
                // horizontal distance of the CoP from the heel–toe segment < 8 cm
                let (a, b, p) = (h[f], to[f], ff.cop);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let u = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy))
                    .clamp(-0.3, 1.3);
                let d = ((a[0] + u * dx - p[0]).powi(2) + (a[1] + u * dy - p[1]).powi(2)).sqrt();
                assert!(d < 0.08, "{side:?} frame {f}: CoP {d} m from the foot");
            }
        }
    }

    #[test]
    fn contacts_agree_with_events() {
        let (_, c) = setup();
        assert!(c.matched >= 3, "matched {} of {}", c.matched, c.total);
        assert!(c.max_abs_difference_frames.unwrap() <= 2, "{:?}", c.events);
    }
}
