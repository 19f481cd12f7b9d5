//! Test fixtures: the bundled walk, assembled once per test process with the default
//! stage settings (no study layer), for the tests of this crate and the ones above it.

use std::sync::OnceLock;

use crate::assemble::{AssembleSettings, TrialData};
use crate::trial::MarkerSet;

/// The marker set of the bundled walk.
pub const BUNDLED_MARKER_SET: &str = "plug_in_gait_full_body";

/// Path of the bundled walk (`data/gait/overground_pig_fullbody.c3d`).
pub fn bundled_trial_path() -> String {
    format!(
        "{}/../data/gait/overground_pig_fullbody.c3d",
        env!("CARGO_MANIFEST_DIR")
    )
}

/// The bundled walk's bytes.
pub fn bundled_trial_bytes() -> Vec<u8> {
    std::fs::read(bundled_trial_path()).expect("bundled trial")
}

/// The bundled walk's marker set.
pub fn bundled_marker_set() -> MarkerSet {
    MarkerSet::builtin(BUNDLED_MARKER_SET).expect("built-in marker set")
}

/// The bundled walk assembled with `settings`.
pub fn assemble(settings: &AssembleSettings) -> TrialData {
    TrialData::build(
        &bundled_trial_bytes(),
        &bundled_trial_path(),
        &bundled_marker_set(),
        settings,
        None,
        None,
    )
    .expect("bundled trial assembles")
}

/// The bundled walk assembled with the default settings, built once.
pub fn bundled() -> &'static TrialData {
    static C: OnceLock<TrialData> = OnceLock::new();
    C.get_or_init(|| assemble(&AssembleSettings::default()))
}
