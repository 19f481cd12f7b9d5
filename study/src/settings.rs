//! Pipeline settings: the `[pipeline]` table of a study spec.
//!
//! Every field has a default; unknown fields are refused; `validate()` names the bad
//! field and its value. The coordinator stores these inside the normalized spec, so a
//! changed setting is a different study.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use i2s_biomech::assemble::AssembleSettings;
use i2s_biomech::dynamics::{ContactSettings, DynamicsSettings, RecruitSettings};
use i2s_biomech::trial::{GapOptions, MarkerSet, TrialOptions};

use crate::{Error, Result};

pub use i2s_biomech::dynamics::{FrictionModel, RecruitmentSolver};

/// Where the body mass of the dynamics comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BodyMass {
    /// The subject's mass: the study's `subject.mass_kg`, else the file's
    /// `PROCESSING:Bodymass`.
    #[default]
    Subject,
    /// The mass the force plates weigh by impulse and momentum over the longest stretch
    /// of frames where every foot on the ground is on a plate
    /// ([`i2s_biomech::measured::plate_mass`]); an error if the trial has no such stretch.
    ForcePlates,
}

/// A foot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FootSide {
    Right,
    Left,
}

/// `marker_set = "auto"`.
pub const AUTO: &str = "auto";

/// What a `marker_set` value names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkerSetChoice<'a> {
    /// Chosen by the trial's markers.
    Auto,
    /// A shipped set.
    Builtin(&'a str),
    /// A marker-set file, as written in the study (before submission).
    File(&'a str),
    /// A marker-set file shipped with the study: its SHA-256.
    Stored(&'a str),
}

impl<'a> MarkerSetChoice<'a> {
    /// Parses a `marker_set` value; the error says what is accepted.
    pub fn of(v: &'a str) -> std::result::Result<Self, String> {
        let builtin = i2s_biomech::trial::markerset::BUILTIN;
        if v == AUTO {
            Ok(MarkerSetChoice::Auto)
        } else if builtin.contains(&v) {
            Ok(MarkerSetChoice::Builtin(v))
        } else if let Some(sha) = v.strip_prefix("file:") {
            if sha.len() == 64 && sha.bytes().all(|b| b.is_ascii_hexdigit()) {
                Ok(MarkerSetChoice::Stored(sha))
            } else {
                Err("`file:` must be followed by a SHA-256 (64 hex digits)".into())
            }
        } else if v.ends_with(".toml") {
            Ok(MarkerSetChoice::File(v))
        } else {
            Err(format!(
                "not a marker set: use \"auto\", a built-in name ({}) or the path of a \
                 marker-set file ending in .toml",
                builtin.join(", ")
            ))
        }
    }
}

/// Settings of the numeric pipeline (one per study).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineSettings {
    /// Marker set of the reference kinematics: `auto` (default: the first built-in set
    /// whose required markers the trial has, full body before lower body), a shipped name
    /// (`plug_in_gait_full_body`, `plug_in_gait_lower_body`, `cluster_lower_body`), or
    /// the path of a marker-set file (`.toml`, relative to the study file), which is
    /// shipped with the study like its trials (stored as `file:<sha256>`).
    pub marker_set: String,
    /// Longest marker gap, in frames, filled by splines; longer gaps in a required
    /// marker are an error.
    pub max_gap_frames: usize,
    /// Cut-off of the 2nd-order zero-phase Butterworth low-pass, Hz.
    pub filter_cutoff_hz: f64,
    /// Vertical force above which a force plate counts as loaded, N.
    pub plate_threshold_n: f64,
    /// Zero-phase 2nd-order Butterworth low-pass of the force-plate channels at the
    /// analog rate, Hz; 0 (default) = the raw plate signal. (AnyBody's gait examples,
    /// the thesis' validation data, filter the plates at 12 Hz.)
    pub plate_lowpass_hz: f64,
    /// Weight of foot markers relative to the others in inverse kinematics.
    pub foot_marker_weight: f64,
    /// Optimise marker offsets over the whole trial (thesis eq. 2.27).
    pub optimise_marker_offsets: bool,
    /// Coulomb friction coefficient of the contact points.
    pub friction_mu: f64,
    /// Friction model: `cone` (exact), `pyramid` (linearised) or `actuators` (the
    /// thesis' / AnyBody's five actuators per point).
    pub friction_model: FrictionModel,
    /// Exponent p of the recruitment objective Σ (f/N)^p: 2 or 3.
    pub recruitment_exponent: u32,
    /// Contact points under each foot.
    pub contact_points_per_foot: usize,
    /// Strength of one contact point as a fraction of body weight.
    pub contact_strength_bw: f64,
    /// Lower and upper end of the contact height window, m (thesis eq. 3.1–3.4; default
    /// `[−0.10, 0.055]`, the thesis prints `[−0.10, 0.03]`: why in
    /// `i2s_biomech::dynamics::contact`).
    pub contact_height_window_m: [f64; 2],
    /// Velocity limit of the contact condition, m/s (default 0.65; thesis 0.5, AnyBody 0.8).
    pub contact_velocity_limit: f64,
    /// `[z_ratio, v_ratio]` of eq. 3.1–3.4: full strength below `z_ratio · z_hi` and
    /// `v_ratio · v_limit`, cosine transitions above. Default AnyBody's `[0.8, 0.15]`
    /// (`Tools/GRFPrediction`; the thesis does not print them).
    pub contact_transition_ratios: [f64; 2],
    /// Cap each contact point's force at its strength (`f ≤ N`; default). `false` is
    /// AnyBody's `UpperBoundOnOff = Off`, which its GRF prediction runs with: the strength
    /// weights the point's cost `(f/N)^p` but does not cap its force.
    pub contact_upper_bound: bool,
    /// Foot whose kinematics a `foot_posture` study perturbs.
    pub foot_posture_side: FootSide,
    /// Ground-plane correction before IK (thesis §3.2.4): level the marker volume by the
    /// per-marker-centred SVD plane of the foot-marker contact candidates (rotation
    /// about the candidates' centroid, so heights above the plates stay).
    pub ground_correction: bool,
    /// Foot-marker plane correction before IK (thesis §3.2.4): the foot markers are
    /// moved, by constant foot-fixed offsets from the flat-foot frames, onto the ground,
    /// and the model's heel and toe registration points onto the sole, so the model's
    /// sole lies on the ground in flat stance.
    pub foot_marker_plane_correction: bool,
    /// Measure the shoe sole: after IK, the median height of each foot's contact grid
    /// above the ground over its flat-foot frames (foot markers slow) becomes the foot's
    /// sole offset ([`i2s_biomech::model::Model::sole_offset_m`]; kept within ±
    /// `max_sole_offset_m`), so the contact points touch the ground in flat stance.
    pub sole_from_stance: bool,
    /// Largest sole offset accepted from the stance measurement, m.
    pub max_sole_offset_m: f64,
    /// Segment mass model: `dumas2007` (default), `winter2009` (Dumas' segment geometry
    /// with Winter 2009's — Dempster's — mass fractions, the thesis' distribution: lighter
    /// thighs, heavier trunk) or `plug_in_gait` (Dempster masses at Plug-in-Gait's CoM
    /// positions, to compare the whole-body CoM with Vicon's `CentreOfMass`; inertias stay
    /// Dumas', so it is not meant for dynamics).
    pub mass_convention: i2s_biomech::model::bsip::MassConvention,
    /// Arm swing in the dynamics: arms whose five markers (shoulder, elbow, both wrist
    /// markers, hand) the trial has are taken out of the HAT and moved by their markers
    /// as prescribed segments ([`i2s_biomech::dynamics::arms`]); otherwise the arms stay rigid in
    /// the HAT. Needs the HAT placed by markers and a Dumas-geometry mass convention
    /// (`dumas2007` or `winter2009`).
    pub arm_swing: bool,
    /// Solver of the recruitment program: `native` (default; falls back to Clarabel per
    /// frame) or `clarabel`.
    pub recruitment_solver: RecruitmentSolver,
    /// The file axis that points up: `auto` (from the force plates, else
    /// `POINT:Y_SCREEN`, else `+z`) or one of `+x -x +y -y +z -z` ([`i2s_biomech::trial::lab`]).
    pub vertical_axis: i2s_biomech::trial::VerticalAxis,
    /// Body mass of the dynamics: `subject` (default) or `force_plates` (what the plates
    /// weigh; for validating the GRF method on a trial whose recorded mass disagrees
    /// with its own plates).
    pub body_mass: BodyMass,
    /// Analyse only the longest stretch of frames in which every required marker of the
    /// marker set is present (gaps up to `max_gap_frames` inside are filled), instead of
    /// refusing a trial whose markers drop out near its ends.
    pub trim_to_markers: bool,
    /// Validation frames: a contact point of the foot (below the contact window's top)
    /// closer than this to its plate's edge, or outside it, makes the frame not clean —
    /// the shoe reaches past the contact grid, m.
    pub sole_plate_margin_m: f64,
    /// How the HAT moves: `auto` (default: the trunk markers when the marker set has
    /// any, else `balanced`), `measured`, `upright` (keeps the pelvis' smoothed
    /// orientation: upright, facing the heading of travel), `balanced` (upright plus the
    /// lateral bending that keeps the demanded centre of pressure over the stance foot,
    /// [`i2s_biomech::dynamics::balance`]) or `rigid_with_pelvis`
    /// ([`i2s_biomech::model::trunk`]).
    pub trunk: i2s_biomech::model::trunk::TrunkModel,
    /// Half-width of the `upright` trunk's smoothing of the pelvis orientation, s.
    pub trunk_smoothing_s: f64,
    /// Pitch of the `upright` trunk: `balanced_over_hips` (default: the HAT's centre of
    /// mass over the hip joint centres on average) or `pelvis_mean` (zero lumbar
    /// extension on average).
    pub trunk_pitch: i2s_biomech::model::trunk::TrunkPitch,
    /// Counter-rotation of the `upright` trunk against the pelvis' oscillation, per
    /// pelvis angle `[tilt, list, rotation]`: 1 (default) = upright, > 1 = anti-phase
    /// (the trunk rolls or turns against the pelvis), 0 = with the pelvis; each in [0, 3].
    pub trunk_counter_rotation: [f64; 3],
    /// `balanced` trunk: keep the demanded centre of pressure within this central
    /// fraction of the stance foot's medio-lateral extent, in [0, 1].
    pub trunk_balance_band: f64,
    /// IMU sample rate, Hz (absent: the marker rate times the smallest whole number that
    /// reaches 200 Hz; the signals are sampled from the splined kinematics, the track
    /// brought back to the marker frames).
    pub imu_rate_hz: Option<f64>,
    /// Sensor errors as a multiple of the Xsens MTi-1 datasheet's (1 = datasheet, 0 =
    /// none; `i2s_biomech::imu` module doc).
    pub imu_noise_scale: f64,
    /// A sensor on the HAT when the trial measures the trunk (else the trunk model).
    pub imu_trunk_sensor: bool,
    /// Low-pass of the raw IK that drives the virtual sensors, Hz (default 8); 0 = the
    /// filtered reference itself, else above `filter_cutoff_hz` and below half each
    /// trial's marker rate (checked at submission;
    /// `i2s_biomech::tracking::pipeline::ImuSetup::source_cutoff_hz`).
    pub imu_source_cutoff_hz: f64,
    /// The tracker (`[pipeline.tracker]`; `i2s_biomech::tracking` module doc).
    pub tracker: i2s_biomech::tracking::TrackerSettings,
    /// The leg whose sensor a systematic study perturbs (the pelvis has none).
    pub i2s_leg: FootSide,
}

impl Default for PipelineSettings {
    fn default() -> Self {
        PipelineSettings {
            marker_set: AUTO.into(),
            max_gap_frames: 10,
            filter_cutoff_hz: 5.0,
            plate_threshold_n: 20.0,
            plate_lowpass_hz: 0.0,
            foot_marker_weight: 3.0,
            optimise_marker_offsets: false,
            friction_mu: 0.5,
            friction_model: FrictionModel::Cone,
            recruitment_exponent: 3,
            contact_points_per_foot: 25,
            contact_strength_bw: 0.3,
            contact_height_window_m: i2s_biomech::dynamics::contact::HEIGHT_WINDOW_M,
            contact_velocity_limit: i2s_biomech::dynamics::contact::VELOCITY_LIMIT,
            contact_transition_ratios: i2s_biomech::dynamics::contact::TRANSITION_RATIOS,
            contact_upper_bound: true,
            foot_posture_side: FootSide::Right,
            ground_correction: false,
            foot_marker_plane_correction: false,
            sole_from_stance: false,
            max_sole_offset_m: 0.04,
            mass_convention: i2s_biomech::model::bsip::MassConvention::Dumas2007,
            arm_swing: true,
            recruitment_solver: RecruitmentSolver::Native,
            vertical_axis: i2s_biomech::trial::VerticalAxis::Auto,
            body_mass: BodyMass::Subject,
            sole_plate_margin_m: 0.01,
            trim_to_markers: false,
            trunk: i2s_biomech::model::trunk::TrunkModel::Auto,
            trunk_smoothing_s: i2s_biomech::ik::TRUNK_SMOOTHING_S,
            trunk_pitch: i2s_biomech::model::trunk::TrunkPitch::BalancedOverHips,
            trunk_counter_rotation: [1.0; 3],
            trunk_balance_band: i2s_biomech::dynamics::balance::BAND,
            imu_rate_hz: None,
            imu_noise_scale: 1.0,
            imu_trunk_sensor: true,
            imu_source_cutoff_hz: i2s_biomech::tracking::pipeline::SOURCE_CUTOFF_HZ,
            tracker: i2s_biomech::tracking::TrackerSettings::default(),
            i2s_leg: FootSide::Right,
        }
    }
}

impl PipelineSettings {
    /// Checks ranges and consistency; the error names `pipeline.<field>` and its value.
    pub fn validate(&self) -> Result<()> {
        let f = |name: &str| format!("pipeline.{name}");
        if self.marker_set.trim().is_empty() {
            return Err(Error::setting(
                &f("marker_set"),
                "\"\"",
                "must name a marker set",
            ));
        }
        if let Err(why) = MarkerSetChoice::of(&self.marker_set) {
            return Err(Error::setting(
                &f("marker_set"),
                format!("{:?}", self.marker_set),
                why,
            ));
        }
        positive(&f("filter_cutoff_hz"), self.filter_cutoff_hz)?;
        positive(&f("plate_threshold_n"), self.plate_threshold_n)?;
        positive(&f("foot_marker_weight"), self.foot_marker_weight)?;
        positive(&f("friction_mu"), self.friction_mu)?;
        positive(&f("contact_strength_bw"), self.contact_strength_bw)?;
        positive(&f("contact_velocity_limit"), self.contact_velocity_limit)?;
        positive(&f("max_sole_offset_m"), self.max_sole_offset_m)?;
        positive(&f("trunk_smoothing_s"), self.trunk_smoothing_s)?;
        if !(0.0..=1.0).contains(&self.trunk_balance_band) {
            return Err(Error::setting(
                &f("trunk_balance_band"),
                self.trunk_balance_band,
                "must be a number in [0, 1]",
            ));
        }
        if let Some(g) = self
            .trunk_counter_rotation
            .iter()
            .find(|g| !(g.is_finite() && (0.0..=3.0).contains(*g)))
        {
            return Err(Error::setting(
                &f("trunk_counter_rotation"),
                g,
                "each gain must be a number in [0, 3]",
            ));
        }
        if !(self.plate_lowpass_hz.is_finite() && self.plate_lowpass_hz >= 0.0) {
            return Err(Error::setting(
                &f("plate_lowpass_hz"),
                self.plate_lowpass_hz,
                "must be a finite number ≥ 0 (0 = no filter)",
            ));
        }
        if !(self.sole_plate_margin_m.is_finite() && self.sole_plate_margin_m >= 0.0) {
            return Err(Error::setting(
                &f("sole_plate_margin_m"),
                self.sole_plate_margin_m,
                "must be a finite number ≥ 0",
            ));
        }
        if !matches!(self.recruitment_exponent, 2 | 3) {
            return Err(Error::setting(
                &f("recruitment_exponent"),
                self.recruitment_exponent,
                "must be 2 or 3",
            ));
        }
        if self.contact_points_per_foot == 0 {
            return Err(Error::setting(
                &f("contact_points_per_foot"),
                0,
                "must be at least 1",
            ));
        }
        let [zr, vr] = self.contact_transition_ratios;
        if !((0.0..1.0).contains(&zr) && (0.0..1.0).contains(&vr)) {
            return Err(Error::setting(
                &f("contact_transition_ratios"),
                format!("[{zr}, {vr}]"),
                "must be two numbers in [0, 1)",
            ));
        }
        let c = self.imu_source_cutoff_hz;
        if !(c == 0.0 || (c.is_finite() && c > self.filter_cutoff_hz)) {
            return Err(Error::setting(
                &f("imu_source_cutoff_hz"),
                c,
                format!(
                    "must be 0 (the sensors see the filtered reference) or above filter_cutoff_hz ({})",
                    self.filter_cutoff_hz
                ),
            ));
        }
        if let Some(r) = self.imu_rate_hz {
            positive(&f("imu_rate_hz"), r)?;
        }
        if !(self.imu_noise_scale.is_finite() && self.imu_noise_scale >= 0.0) {
            return Err(Error::setting(
                &f("imu_noise_scale"),
                self.imu_noise_scale,
                "must be a finite number ≥ 0 (1 = the MTi-1 datasheet, 0 = no sensor errors)",
            ));
        }
        self.tracker.validate().map_err(|e| match e {
            i2s_biomech::Error::Setting {
                field,
                value,
                message,
            } => Error::setting(&f(&field), value, message),
            other => other.into(),
        })?;
        let [lo, hi] = self.contact_height_window_m;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(Error::setting(
                &f("contact_height_window_m"),
                format!("[{lo}, {hi}]"),
                "must be two finite numbers, lower < upper",
            ));
        }
        Ok(())
    }
}

impl PipelineSettings {
    /// How `marker_set` names the set.
    pub fn marker_set_choice(&self) -> Result<MarkerSetChoice<'_>> {
        MarkerSetChoice::of(&self.marker_set).map_err(|why| {
            Error::setting("pipeline.marker_set", format!("{:?}", self.marker_set), why)
        })
    }

    /// The marker set `marker_set` names. `auto` asks `auto` (which reads the trial and
    /// chooses, [`MarkerSet::auto`]); a marker-set file — stored (`file:<sha256>`) or as
    /// written in the study — is read through `file`, which maps the hash or path to the
    /// file's (name, text). Whether the trial has the set's markers is the caller's check
    /// ([`MarkerSet::missing_in`]).
    pub fn marker_set_with(
        &self,
        auto: &dyn Fn() -> Result<MarkerSet>,
        file: &dyn Fn(&str) -> Result<(String, String)>,
    ) -> Result<MarkerSet> {
        let from_file = |key: &str| -> Result<MarkerSet> {
            let (name, text) = file(key)?;
            Ok(MarkerSet::from_file_text(&text, &name)?)
        };
        match self.marker_set_choice()? {
            MarkerSetChoice::Auto => auto(),
            MarkerSetChoice::Builtin(n) => Ok(MarkerSet::builtin(n)?),
            MarkerSetChoice::Stored(key) | MarkerSetChoice::File(key) => from_file(key),
        }
    }

    /// Trial reading options (subject overrides are passed separately).
    pub fn trial_options(&self) -> TrialOptions {
        let mut o = TrialOptions::default();
        o.plate.loaded_threshold_n = self.plate_threshold_n;
        o.vertical_axis = self.vertical_axis;
        o.plate.lowpass_hz = self.plate_lowpass_hz;
        o
    }

    /// Gap filling of the marker set's markers.
    pub fn gap_options(&self) -> GapOptions {
        GapOptions {
            max_gap_frames: self.max_gap_frames,
            ..GapOptions::default()
        }
    }

    /// The IK stage's settings.
    pub fn ik_settings(&self) -> i2s_biomech::ik::IkSettings {
        i2s_biomech::ik::IkSettings {
            foot_weight: self.foot_marker_weight,
            offset_iterations: if self.optimise_marker_offsets { 3 } else { 0 },
            filter_cutoff_hz: self.filter_cutoff_hz,
            mass_convention: self.mass_convention,
            trunk: self.trunk,
            trunk_smoothing_s: self.trunk_smoothing_s,
            trunk_pitch: self.trunk_pitch,
            trunk_counter_rotation: self.trunk_counter_rotation,
            trunk_balance_band: self.trunk_balance_band,
            ..i2s_biomech::ik::IkSettings::default()
        }
    }

    /// The IMU simulation and tracking settings for sensors in configuration `config`.
    pub fn imu_setup(
        &self,
        config: i2s_biomech::imu::Configuration,
    ) -> i2s_biomech::tracking::pipeline::ImuSetup {
        let mut s = i2s_biomech::tracking::pipeline::ImuSetup::new(config, &self.ik_settings());
        s.rate_hz = self.imu_rate_hz;
        s.noise = i2s_biomech::imu::SensorNoise::xsens_mti1().scaled(self.imu_noise_scale);
        s.tracker = self.tracker.clone();
        s.trunk_sensor = self.imu_trunk_sensor;
        s.source_cutoff_hz = self.imu_source_cutoff_hz;
        s.contact = self.contact_settings();
        s
    }

    /// The trial assembly's settings (reading, markers, IK, arms, body mass).
    pub fn assemble_settings(&self) -> AssembleSettings {
        AssembleSettings {
            trial: self.trial_options(),
            gaps: self.gap_options(),
            trim_to_markers: self.trim_to_markers,
            ground_correction: self.ground_correction,
            foot_marker_plane_correction: self.foot_marker_plane_correction,
            sole_from_stance: self.sole_from_stance,
            max_sole_offset_m: self.max_sole_offset_m,
            ik: self.ik_settings(),
            arm_swing: self.arm_swing,
            body_mass_from_plates: self.body_mass == BodyMass::ForcePlates,
            sole_plate_margin_m: self.sole_plate_margin_m,
            contact: self.contact_settings(),
        }
    }

    /// The contact stage's settings.
    pub fn contact_settings(&self) -> ContactSettings {
        ContactSettings {
            points_per_foot: self.contact_points_per_foot,
            strength_bw: self.contact_strength_bw,
            height_window_m: self.contact_height_window_m,
            velocity_limit: self.contact_velocity_limit,
            transition_ratios: self.contact_transition_ratios,
        }
    }

    /// The recruitment stage's settings.
    pub fn recruit_settings(&self) -> RecruitSettings {
        RecruitSettings {
            friction_model: self.friction_model,
            friction_mu: self.friction_mu,
            exponent: self.recruitment_exponent,
            solver: self.recruitment_solver,
            contact_upper_bound: self.contact_upper_bound,
        }
    }

    /// The dynamics stage's settings.
    pub fn dynamics_settings(&self) -> DynamicsSettings {
        DynamicsSettings {
            contact: self.contact_settings(),
            recruit: self.recruit_settings(),
        }
    }
}

/// Settings of one job: the study's `[pipeline]` table with the job's parameters that
/// name settings applied on top. Errors name the parameter; a value this build does not
/// know (an enum value of a newer build) is [`Error::Unsupported`].
pub fn job_settings(
    pipeline: &serde_json::Map<String, Value>,
    params: &Value,
) -> Result<PipelineSettings> {
    let mut obj = pipeline.clone();
    let known = serde_json::to_value(PipelineSettings::default()).expect("settings serialize");
    if let (Some(p), Some(k)) = (params.as_object(), known.as_object()) {
        for (name, v) in p {
            if k.contains_key(name) {
                // Grid values arrive as f64; integer settings want integers.
                let v = match (v, &k[name]) {
                    (Value::Number(n), Value::Number(d)) if d.is_u64() => n
                        .as_f64()
                        .filter(|x| x.fract() == 0.0 && *x >= 0.0)
                        .map(|x| Value::from(x as u64))
                        .unwrap_or_else(|| v.clone()),
                    _ => v.clone(),
                };
                obj.insert(name.clone(), v);
            }
        }
    }
    let s: PipelineSettings = serde_json::from_value(Value::Object(obj))
        .map_err(|e| Error::Unsupported(format!("pipeline settings of this job: {e}")))?;
    s.validate()?;
    Ok(s)
}

/// The default `[pipeline]` settings as JSON: what [`schema_fingerprint`] hashes, and
/// what the coordinator stores with a study to name the defaults a later build changed.
pub fn defaults_json() -> String {
    serde_json::to_string(&PipelineSettings::default()).expect("settings serialize")
}

/// The settings' field names, sorted and comma-separated, then `defaults=` and the
/// first 16 hex digits of the SHA-256 of the defaults as JSON: what a worker announces
/// at registration so that a worker built with other settings, or with other default
/// values (a spec leaves most of them out), is refused up front instead of computing
/// other numbers for the same spec.
pub fn schema_fingerprint() -> String {
    fingerprint_of(&defaults_json())
}

/// [`schema_fingerprint`] of the defaults `defaults` (JSON of a settings object).
pub fn fingerprint_of(defaults: &str) -> String {
    use sha2::{Digest, Sha256};
    let mut names: Vec<String> = serde_json::from_str::<Value>(defaults)
        .ok()
        .and_then(|v| v.as_object().map(|o| o.keys().cloned().collect()))
        .unwrap_or_default();
    names.sort();
    let hash = Sha256::digest(defaults.as_bytes());
    let hex: String = hash.iter().take(8).map(|b| format!("{b:02x}")).collect();
    names.push(format!("defaults={hex}"));
    names.join(",")
}

/// The settings whose defaults differ between two [`defaults_json`]s, as
/// `name: stored → ours` (nested tables dotted, e.g. `tracker.knee_position_sd_m`;
/// a setting only one side has shows `absent`).
pub fn defaults_diff(stored: &str, ours: &str) -> Vec<String> {
    fn flat(prefix: &str, v: &Value, out: &mut BTreeMap<String, String>) {
        match v.as_object() {
            Some(o) => {
                for (k, x) in o {
                    let name = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    flat(&name, x, out);
                }
            }
            None => {
                out.insert(prefix.to_string(), v.to_string());
            }
        }
    }
    let parse = |s: &str| {
        let mut m = BTreeMap::new();
        if let Ok(v) = serde_json::from_str::<Value>(s) {
            flat("", &v, &mut m);
        }
        m
    };
    let (a, b) = (parse(stored), parse(ours));
    let names: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    names
        .into_iter()
        .filter(|n| a.get(*n) != b.get(*n))
        .map(|n| {
            let get = |m: &BTreeMap<String, String>| {
                m.get(n).cloned().unwrap_or_else(|| "absent".to_string())
            };
            format!("{n}: {} → {}", get(&a), get(&b))
        })
        .collect()
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::setting(field, v, "must be a finite number > 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        PipelineSettings::default().validate().unwrap();
        let s = PipelineSettings {
            recruitment_exponent: 4,
            ..Default::default()
        };
        let e = s.validate().unwrap_err().to_string();
        assert!(
            e.contains("pipeline.recruitment_exponent") && e.contains('4'),
            "{e}"
        );
        let s = PipelineSettings {
            filter_cutoff_hz: -1.0,
            ..Default::default()
        };
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("filter_cutoff_hz"));
        // The knee slack from a study file: 0 switches it off, a negative one is named.
        let s: PipelineSettings = toml::from_str("[tracker]\nknee_position_sd_m = 0.0").unwrap();
        s.validate().unwrap();
        let s: PipelineSettings = toml::from_str("[tracker]\nknee_position_sd_m = -0.01").unwrap();
        let e = s.validate().unwrap_err().to_string();
        assert!(
            e.contains("tracker.knee_position_sd_m") && e.contains("-0.01"),
            "{e}"
        );
        // The sensors' source: 0 (the filtered reference) or above the downstream filter.
        for (v, ok) in [
            (0.0, true),
            (8.0, true),
            (5.0, false),
            (3.0, false),
            (-1.0, false),
        ] {
            let s = PipelineSettings {
                imu_source_cutoff_hz: v,
                ..Default::default()
            };
            match s.validate() {
                Ok(()) => assert!(ok, "{v} accepted"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(
                        !ok && e.contains("pipeline.imu_source_cutoff_hz"),
                        "{v}: {e}"
                    );
                }
            }
        }
    }

    /// The stage settings' own defaults are the study's: a stage used directly (tests,
    /// benchmarks) runs as a default study does.
    #[test]
    fn default_settings_map_onto_the_stage_defaults() {
        let s = PipelineSettings::default();
        assert_eq!(s.dynamics_settings(), DynamicsSettings::default());
        assert_eq!(
            format!("{:?}", s.assemble_settings()),
            format!("{:?}", AssembleSettings::default())
        );
    }

    #[test]
    fn unknown_field_is_refused() {
        let e = toml::from_str::<PipelineSettings>("frobnicate = 1").unwrap_err();
        assert!(e.to_string().contains("frobnicate"), "{e}");
    }
}
