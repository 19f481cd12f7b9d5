//! Settings of the IK stage: the per-frame solver, marker weights, registration frames,
//! marker offsets, filtering and the HAT.

use serde::{Deserialize, Serialize};

use crate::model::ModelError;

/// Per-frame solver settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverSettings {
    /// Maximum LM iterations per frame.
    pub max_iterations: usize,
    /// Stop when the largest step component is below this (rad or m).
    pub step_tol: f64,
    /// Stop when the relative cost decrease is below this.
    pub cost_tol: f64,
    /// Initial damping λ.
    pub lambda0: f64,
}

impl Default for SolverSettings {
    fn default() -> Self {
        SolverSettings {
            max_iterations: 100,
            step_tol: 1e-9,
            cost_tol: 1e-12,
            lambda0: 1e-3,
        }
    }
}

/// Default half-width of the upright trunk model's smoothing, s: the tricube kernel's
/// response is below 1.5 % at stride frequencies 0.8–1.25 Hz and below 0.1 % at step
/// frequency ([`crate::model::trunk`]).
pub const TRUNK_SMOOTHING_S: f64 = 2.0;

/// Default band of the balanced trunk: the demanded CoP is kept from the stance points'
/// centroid three quarters of the way to the outermost point (chosen on four walks of
/// two labs; README).
pub const TRUNK_BALANCE_BAND: f64 = 0.75;

/// IK settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IkSettings {
    /// Weight of foot markers (thesis: 3).
    pub foot_weight: f64,
    /// Weight of all other markers.
    pub marker_weight: f64,
    /// Per-frame solver.
    pub solver: SolverSettings,
    /// Marker registration (calibration frames).
    pub registration: RegistrationOptions,
    /// Alternations of the marker-offset optimisation (eq. 2.27); 0 = off.
    pub offset_iterations: usize,
    /// Largest allowed move of a marker from its calibrated position, m (Π(P)).
    pub max_offset_change: f64,
    /// Low-pass cutoff for the filtered coordinates, Hz.
    pub filter_cutoff_hz: f64,
    /// How the HAT moves relative to the pelvis: `auto` (default) = the trunk markers when
    /// the marker set has any, else the `upright` trunk model ([`crate::model::trunk`]).
    pub trunk: crate::model::trunk::TrunkModel,
    /// Half-width of the `upright` trunk model's smoothing of the pelvis orientation, s.
    pub trunk_smoothing_s: f64,
    /// Pitch of the `upright` trunk: `balanced_over_hips` (default) or `pelvis_mean`.
    pub trunk_pitch: crate::model::trunk::TrunkPitch,
    /// Counter-rotation of the `upright` trunk against the pelvis' oscillation about its
    /// smoothed orientation, per pelvis angle (tilt, list, rotation): 1 = upright (the
    /// trunk cancels it), > 1 = anti-phase, 0 = rigid with the pelvis at those frequencies.
    pub trunk_counter_rotation: [f64; 3],
    /// `balanced` trunk: the demanded CoP is kept within this central fraction of the
    /// stance foot's medio-lateral extent ([`crate::dynamics::balance`]).
    pub trunk_balance_band: f64,
    /// `balanced` trunk: also balance the anterior CoP with the lumbar extension. Off:
    /// measured worse on all four walks (bundled My r .86 → .56; thesis' walks
    /// .86/.79/.85 → .63/.31/.48; `SAGITTAL=1 BAND=0.75 trunk_variants`).
    pub trunk_balance_sagittal: bool,
    /// Place the HAT's head, thorax and arm segments (Dumas 2007) by the upper-body markers
    /// at the calibration frames when the trial has them (C7 and CLAV at least); else, or
    /// when false, the neutral default HAT.
    pub hat_from_markers: bool,
    /// Segment mass convention. `dumas2007` (default, for dynamics) or `plug_in_gait`:
    /// Vicon Plug-in-Gait's Dempster masses and CoM positions for all segments, the thorax
    /// on PiG's thorax axis through CLAV ([`crate::model::bsip::plug_in_gait_inertias`]),
    /// so that the whole-body CoM is comparable with Vicon's `CentreOfMass`. Applied only
    /// with `hat_from_markers` and C7, CLAV, T10, STRN registered on the torso; else Dumas
    /// (see [`crate::model::scaling::ScaleReport::mass_convention`]).
    pub mass_convention: crate::model::bsip::MassConvention,
}

impl Default for IkSettings {
    fn default() -> Self {
        IkSettings {
            foot_weight: 3.0,
            marker_weight: 1.0,
            solver: SolverSettings::default(),
            registration: RegistrationOptions::default(),
            offset_iterations: 0,
            max_offset_change: 0.03,
            filter_cutoff_hz: 5.0,
            trunk: crate::model::trunk::TrunkModel::Auto,
            trunk_smoothing_s: TRUNK_SMOOTHING_S,
            trunk_pitch: crate::model::trunk::TrunkPitch::BalancedOverHips,
            trunk_counter_rotation: [1.0; 3],
            trunk_balance_band: TRUNK_BALANCE_BAND,
            trunk_balance_sagittal: false,
            hat_from_markers: true,
            mass_convention: crate::model::bsip::MassConvention::Dumas2007,
        }
    }
}

impl IkSettings {
    /// Check ranges; names the bad field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |f: &str| Err(ModelError::Input(format!("ik.{f} out of range")));
        if !(self.foot_weight > 0.0 && self.foot_weight.is_finite()) {
            return bad("foot_weight");
        }
        if !(self.marker_weight > 0.0 && self.marker_weight.is_finite()) {
            return bad("marker_weight");
        }
        if self.solver.max_iterations == 0 {
            return bad("solver.max_iterations");
        }
        if self.solver.lambda0.is_nan() || self.solver.lambda0 <= 0.0 {
            return bad("solver.lambda0");
        }
        if self.max_offset_change.is_nan() || self.max_offset_change < 0.0 {
            return bad("max_offset_change");
        }
        if self.filter_cutoff_hz.is_nan() || self.filter_cutoff_hz <= 0.0 {
            return bad("filter_cutoff_hz");
        }
        if !(self.trunk_smoothing_s.is_finite() && self.trunk_smoothing_s > 0.0) {
            return bad("trunk_smoothing_s");
        }
        if !self
            .trunk_counter_rotation
            .iter()
            .all(|g| g.is_finite() && (0.0..=3.0).contains(g))
        {
            return bad("trunk_counter_rotation");
        }
        if !(0.0..=1.0).contains(&self.trunk_balance_band) {
            return bad("trunk_balance_band");
        }
        Ok(())
    }
}

/// Calibration frames.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RegistrationOptions {
    /// First calibration frame (0-based).
    pub first_frame: usize,
    /// Number of calibration frames; `None` = to the end of the trial.
    pub n_frames: Option<usize>,
    /// The heel and toe markers have been projected onto the ground in flat stance
    /// (foot-marker plane correction, thesis §3.2.4): their landmark points are then
    /// the model's heel and toe points projected onto the sole
    /// ([`crate::model::sole_point`]).
    pub foot_points_on_sole: bool,
}

impl RegistrationOptions {
    /// Frame indices for a trial of `n` frames (at least one if `n > 0`).
    pub fn frames(&self, n: usize) -> Vec<usize> {
        let a = self.first_frame.min(n.saturating_sub(1));
        let b = match self.n_frames {
            Some(k) => (a + k.max(1)).min(n),
            None => n,
        };
        (a..b).collect()
    }
}
