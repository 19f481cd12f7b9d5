//! Figures for people (status lines, the dashboard).

/// A duration for people: seconds, minutes or hours.
pub(crate) fn fmt_secs(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}
