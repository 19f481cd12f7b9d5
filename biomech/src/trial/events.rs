//! Gait events from the C3D `EVENT` group, and their comparison with contact
//! intervals detected from force-plate loading.
//!
//! `EVENT:TIMES(2, n)` holds (minutes, seconds) per event; time `t = 60·min + s` is on
//! the file clock where frame number `F` (1-based) is at `(F − 1)/rate`, so the frame
//! index is `round(t · rate) + 1 − first_frame`. `EVENT:CONTEXTS` gives the side
//! (`Left`/`Right`), `EVENT:LABELS` the kind (`Foot Strike`/`Foot Off`).
//!
//! A contact interval is a maximal run of frames where a foot's vertical GRF exceeds
//! the plate threshold, as a half-open range `[start, end)`: `start` is the first loaded
//! frame (↔ Foot Strike) and `end` the first unloaded frame (↔ Foot Off).

use serde::Serialize;

use super::c3d::ParamTable;

/// Body side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// Left.
    Left,
    /// Right.
    Right,
}

impl Side {
    /// Both sides, left first.
    pub const BOTH: [Side; 2] = [Side::Left, Side::Right];

    /// Parses a C3D event context ("Left", "Right", case-insensitive).
    pub fn from_context(s: &str) -> Option<Side> {
        match s.trim().to_lowercase().as_str() {
            "left" | "l" => Some(Side::Left),
            "right" | "r" => Some(Side::Right),
            _ => None,
        }
    }
}

/// One event from the file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GaitEvent {
    /// Label, e.g. "Foot Strike".
    pub label: String,
    /// Context, e.g. "Left".
    pub context: String,
    /// Side parsed from the context.
    pub side: Option<Side>,
    /// Time on the file clock (s).
    pub time_s: f64,
    /// Frame index (0-based; may lie outside the trial).
    pub frame: i64,
}

impl GaitEvent {
    /// Whether this is a foot strike (label "Foot Strike" / "Foot Contact").
    pub fn is_strike(&self) -> bool {
        let l = self.label.to_lowercase();
        l.contains("strike") || l.contains("contact")
    }
    /// Whether this is a foot off.
    pub fn is_off(&self) -> bool {
        self.label.to_lowercase().contains("off")
    }
}

/// Whether the file's gait events put foot `side` on the ground at `frame`: the last
/// strike/off event of that side at or before `frame` is a strike, or (before its first
/// event) that first event is a foot off. `None` when the side has no such events.
/// `events` sorted by time (as [`parse_events`] returns them).
pub fn in_stance(events: &[GaitEvent], side: Side, frame: usize) -> Option<bool> {
    let mine = || {
        events
            .iter()
            .filter(move |e| e.side == Some(side) && (e.is_strike() || e.is_off()))
    };
    let f = frame as i64;
    match mine().rfind(|e| e.frame <= f) {
        Some(e) => Some(e.is_strike()),
        None => mine().next().map(GaitEvent::is_off),
    }
}

/// Reads the EVENT group (empty when absent), sorted by time.
pub(crate) fn parse_events(params: &ParamTable, rate: f64, first_frame: usize) -> Vec<GaitEvent> {
    let Some(times) = params.get("EVENT", "TIMES") else {
        return Vec::new();
    };
    let t = times.floats();
    let labels = params.strings_continued("EVENT", "LABELS");
    let contexts = params.strings_continued("EVENT", "CONTEXTS");
    let used = params
        .get("EVENT", "USED")
        .and_then(|p| p.ints().first().copied())
        .map(|u| u.max(0) as usize)
        .unwrap_or(t.len() / 2);
    let two_rows = times.dims.first().copied() == Some(2);
    let mut out = Vec::new();
    for i in 0..used {
        let time_s = if two_rows {
            match (t.get(2 * i), t.get(2 * i + 1)) {
                (Some(m), Some(s)) => 60.0 * m + s,
                _ => continue,
            }
        } else {
            match t.get(i) {
                Some(s) => *s,
                None => continue,
            }
        };
        // An event without a finite time has no place on the trial's time line.
        if !time_s.is_finite() {
            continue;
        }
        // In f64, bounded to ±2^40 frames (far outside any trial) before the cast: a
        // time of 1e30 s saturated to i64::MAX, and `+ 1` overflowed (as would the
        // frame arithmetic of the event matching and `Trial::trim`).
        const FAR: f64 = (1u64 << 40) as f64;
        let frame = ((time_s * rate).round() + 1.0 - first_frame as f64).clamp(-FAR, FAR);
        let context = contexts.get(i).cloned().unwrap_or_default();
        out.push(GaitEvent {
            label: labels.get(i).cloned().unwrap_or_default(),
            side: Side::from_context(&context),
            context,
            time_s,
            frame: frame as i64,
        });
    }
    out.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    out
}

/// A contact interval of one foot `[start, end)` in frames.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContactInterval {
    /// Foot.
    pub side: Side,
    /// First loaded frame.
    pub start: usize,
    /// First unloaded frame after the contact (= n_frames if loaded to the end).
    pub end: usize,
    /// Plates (1-based) that carried this foot during the interval.
    pub plates: Vec<usize>,
    /// The contact was already under way in the first frame (no observed strike).
    pub cut_at_start: bool,
    /// The contact lasts to the last frame (no observed foot off).
    pub cut_at_end: bool,
}

/// One event matched (or not) to a contact boundary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventMatch {
    /// The event.
    pub event: GaitEvent,
    /// Matching plate-detected frame (strike ↔ start, off ↔ end), if any within the
    /// search window.
    pub detected_frame: Option<usize>,
    /// `detected − event` in frames.
    pub difference_frames: Option<i64>,
}

/// Contact intervals next to the file's events.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContactComparison {
    /// Plate-detected contact intervals of both feet.
    pub intervals: Vec<ContactInterval>,
    /// Every foot event of the file with its match.
    pub events: Vec<EventMatch>,
    /// Largest |difference| over matched events (frames).
    pub max_abs_difference_frames: Option<i64>,
    /// Events matched / events total.
    pub matched: usize,
    /// Foot events in the file.
    pub total: usize,
}

/// Matches each strike/off event of the file to the nearest interval boundary of the
/// same foot within `window_frames` (events away from the plates stay unmatched).
pub fn compare_events(
    intervals: &[ContactInterval],
    events: &[GaitEvent],
    window_frames: usize,
) -> ContactComparison {
    let mut out = Vec::new();
    for e in events {
        let Some(side) = e.side else { continue };
        if !(e.is_strike() || e.is_off()) {
            continue;
        }
        let candidates = intervals
            .iter()
            .filter(|iv| iv.side == side)
            .filter_map(|iv| {
                if e.is_strike() {
                    (!iv.cut_at_start).then_some(iv.start)
                } else {
                    (!iv.cut_at_end).then_some(iv.end)
                }
            });
        let best = candidates
            .map(|f| (f, f as i64 - e.frame))
            .filter(|(_, d)| d.unsigned_abs() as usize <= window_frames)
            .min_by_key(|(_, d)| d.abs());
        out.push(EventMatch {
            event: e.clone(),
            detected_frame: best.map(|b| b.0),
            difference_frames: best.map(|b| b.1),
        });
    }
    let matched = out.iter().filter(|m| m.detected_frame.is_some()).count();
    ContactComparison {
        intervals: intervals.to_vec(),
        max_abs_difference_frames: out
            .iter()
            .filter_map(|m| m.difference_frames.map(|d| d.abs()))
            .max(),
        matched,
        total: out.len(),
        events: out,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testdata::trial;

    #[test]
    fn events_from_bundled_file() {
        let t = trial();
        let e = &t.events;
        assert_eq!(e.len(), 13);
        assert!(e.windows(2).all(|w| w[0].time_s <= w[1].time_s));
        // earliest event: Right Foot Off at 2.50 s -> frame number 251 -> index 2
        assert_eq!(e[0].label, "Foot Off");
        assert_eq!(e[0].side, Some(Side::Right));
        assert!((e[0].time_s - 2.5).abs() < 1e-6);
        assert_eq!(e[0].frame, 2);
        let strikes = e.iter().filter(|x| x.is_strike()).count();
        assert_eq!(strikes, 6);
        assert!(e
            .iter()
            .all(|x| x.frame >= 0 && (x.frame as usize) < t.n_frames));
    }

    /// Found by the fuzzer (`study/examples/fuzz.rs`, target c3d; a panic with
    /// overflow checks): an `EVENT:TIMES` of 3e38 s saturated the frame to i64::MAX and
    /// `+ 1` overflowed. Now the frame is bounded and an event without a finite time is
    /// dropped.
    #[test]
    fn absurd_event_times_neither_overflow_nor_place_events() {
        use crate::trial::c3d::tiny::{f32s, i16s, one_point_one_channel};
        let b = one_point_one_channel(&[
            ("EVENT", "USED", 2, &[], i16s(&[4])),
            // (minutes, seconds) per event
            (
                "EVENT",
                "TIMES",
                4,
                &[2, 4],
                f32s(&[0.0, 0.01, 0.0, 3e38, 0.0, f32::NAN, -3e38, 0.0]),
            ),
            ("EVENT", "LABELS", -1, &[11, 4], b"Foot Strike".repeat(4)),
            ("EVENT", "CONTEXTS", -1, &[4, 4], b"Left".repeat(4)),
        ]);
        let params = ParamTable::parse(&b).unwrap();
        let e = parse_events(&params, 100.0, 1);
        let frames: Vec<i64> = e.iter().map(|x| x.frame).collect();
        assert_eq!(frames, vec![-(1 << 40), 1, 1 << 40]);
        // the event matching's arithmetic on them does not overflow either
        let iv = vec![ContactInterval {
            side: Side::Left,
            start: 0,
            end: 2,
            plates: vec![1],
            cut_at_start: false,
            cut_at_end: false,
        }];
        let c = compare_events(&iv, &e, 5);
        assert_eq!((c.total, c.matched), (3, 1));
    }

    #[test]
    fn matching_within_window() {
        let iv = vec![ContactInterval {
            side: Side::Left,
            start: 10,
            end: 70,
            plates: vec![1],
            cut_at_start: false,
            cut_at_end: false,
        }];
        let ev = |label: &str, frame: i64| GaitEvent {
            label: label.into(),
            context: "Left".into(),
            side: Some(Side::Left),
            time_s: 0.0,
            frame,
        };
        let c = compare_events(
            &iv,
            &[
                ev("Foot Strike", 11),
                ev("Foot Off", 69),
                ev("Foot Strike", 120),
            ],
            5,
        );
        assert_eq!(c.matched, 2);
        assert_eq!(c.total, 3);
        assert_eq!(c.events[0].difference_frames, Some(-1));
        assert_eq!(c.events[1].difference_frames, Some(1));
        assert_eq!(c.events[2].detected_frame, None);
        assert_eq!(c.max_abs_difference_frames, Some(1));
        // a contact already under way at frame 0 has no observed strike
        let cut = vec![ContactInterval {
            side: Side::Left,
            start: 0,
            end: 30,
            plates: vec![1],
            cut_at_start: true,
            cut_at_end: false,
        }];
        let c = compare_events(&cut, &[ev("Foot Strike", 1), ev("Foot Off", 31)], 5);
        assert_eq!(c.events[0].detected_frame, None);
        assert_eq!(c.events[1].difference_frames, Some(-1));
    }

    #[test]
    fn stance_from_events_of_the_bundled_file() {
        let e = &trial().events;
        // Left Foot Off at 55, Left Foot Strike at 94, Left Foot Off at 161.
        assert_eq!(in_stance(e, Side::Left, 54), Some(true));
        assert_eq!(in_stance(e, Side::Left, 55), Some(false));
        assert_eq!(in_stance(e, Side::Left, 93), Some(false));
        assert_eq!(in_stance(e, Side::Left, 94), Some(true));
        assert_eq!(in_stance(e, Side::Left, 160), Some(true));
        assert_eq!(in_stance(e, Side::Left, 161), Some(false));
        // Before the first event (Right Foot Off at 2) the right foot is down.
        assert_eq!(in_stance(e, Side::Right, 0), Some(true));
        assert_eq!(in_stance(e, Side::Right, 3), Some(false));
        assert_eq!(in_stance(&[], Side::Right, 3), None);
    }
}
