//! What the examples share: loading a trial, with the subject of the thesis' walks.
//! (A directory without `main.rs`, so Cargo does not take it for an example.)

use i2s_biomech::assemble::{AssembleSettings, TrialData};
use i2s_biomech::trial::{MarkerSet, Trial};

/// The thesis' walks (AnyBody's `GaitNormal_*.c3d`) carry no subject the pipeline can
/// read: their 62 kg and 1.73 m, and their plates low-passed at 12 Hz as the thesis
/// did. Sets the filter in `s` and returns (mass kg, height m) for [`TrialData::build`];
/// `(None, None)` for any other file.
pub fn thesis_subject(path: &str, s: &mut AssembleSettings) -> (Option<f64>, Option<f64>) {
    if path.contains("GaitNormal") {
        s.trial.plate.lowpass_hz = 12.0;
        (Some(62.0), Some(1.73))
    } else {
        (None, None)
    }
}

/// The trial at `path` with the default settings and the marker set `auto` picks.
#[allow(dead_code)] // the trunk examples build with their own settings and sets
pub fn load(path: &str) -> (AssembleSettings, TrialData) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut s = AssembleSettings::default();
    let (m, h) = thesis_subject(path, &mut s);
    let trial = Trial::from_c3d_bytes(&bytes, path, &s.trial).unwrap();
    let set = MarkerSet::auto(&trial).unwrap();
    let data = TrialData::build(&bytes, path, &set, &s, m, h).unwrap();
    (s, data)
}
