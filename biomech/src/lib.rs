//! i2s-sweep numerics, one room per stage, pure (no I/O beyond reading a file's bytes
//! where a caller asks for it; no async runtime, RPC or database types):
//!
//! - [`numeric`]: the zero-phase Butterworth filter, cubic splines, the statistics
//!   (Pearson r, e_R, bootstrap);
//! - [`trial`]: C3D reading, lab frame, force plates, marker sets and gaps, foot forces;
//! - [`model`]: MyoLeg + HAT, segment parameters, scaling, kinematics;
//! - [`muscle`]: muscle paths, wrapping, moment arms;
//! - [`ik`]: marker-based inverse kinematics (solver, registration, reference assembly,
//!   comparison with the file's Vicon outputs);
//! - [`dynamics`]: inverse dynamics with GRF prediction and muscle recruitment;
//! - [`measured`]: the measured reactions in the model's frames and the plates' weighing;
//! - [`classic_id`]: classic inverse dynamics with the measured reactions.
//!
//! Each stage owns its settings type ([`ik::IkSettings`], [`dynamics::ContactSettings`],
//! [`dynamics::RecruitSettings`], [`trial::TrialOptions`], …); the study-wide settings
//! that map onto them live in the study crate.

pub mod assemble;
pub mod classic_id;
pub mod dynamics;
pub mod error;
pub mod ik;
pub mod measured;
pub mod model;
pub mod muscle;
pub mod numeric;
pub mod table;
pub mod trial;

pub use error::{Error, Result};

/// Test fixtures: the bundled walk, assembled once per test process with the default
/// stage settings (no study layer), for the tests of this crate and the ones above it.
#[doc(hidden)]
pub mod testdata {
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
}
