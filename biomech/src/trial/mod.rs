//! A motion-capture trial read from a C3D file: markers, Vicon model outputs, analog
//! channels, force plates, subject data and gait events.
//!
//! # Conventions
//! - Lab frame as stored in the file (for Vicon: x progression-ish, z up). All marker
//!   positions are converted to **metres** using `POINT:UNITS` (`mm`, `cm`, `m`).
//! - A sample whose residual word is negative (C3D "invalid"), or — by default — whose
//!   three coordinates are exactly zero, becomes NaN in all three coordinates. Gap filling is a separate, explicit step ([`gaps`]).
//! - Frame index `i` (0-based) corresponds to file frame number
//!   `first_frame + i` (`TRIAL:ACTUAL_START_FIELD` / header) and time
//!   `t = (first_frame + i − 1) / rate` — the convention Vicon uses for `EVENT:TIMES`.
//! - Analog values are `(raw − OFFSET) · SCALE · GEN_SCALE` (C3D spec; [`c3d`] reads them),
//!   kept at the analog rate.
//! - POINT entries listed in a `POINT:TYPE_GROUPS` list (`ANGLES`, `FORCES`, `MOMENTS`,
//!   `POWERS`) are *model outputs* with the unit of the matching `*_UNITS` parameter,
//!   unscaled (angles stay in degrees, forces as the file stores them). So are the names
//!   in [`TrialOptions::virtual_points`] (e.g. `CentreOfMass`) and Plug-in-Gait segment
//!   axes (a label stem `XXX` with all four of `XXXO`, `XXXA`, `XXXL`, `XXXP` present),
//!   both in the POINT length unit. Everything else is a marker.
//! - Subject mass from `PROCESSING:Bodymass` (kg); height from `PROCESSING:Height`,
//!   interpreted as millimetres when the value exceeds 3 (no person is 3 m tall, none
//!   is 3 mm), else metres. [`TrialOptions`] overrides both.

pub mod c3d;
pub mod events;
pub mod feet;
pub mod forceplate;
pub mod gaps;
pub mod ground;
pub mod lab;
pub mod markerset;
pub mod report;

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use events::{ContactComparison, ContactInterval, EventMatch, GaitEvent, Side};
pub use feet::{FootForces, FootFrame, FootOptions};
pub use forceplate::{AnalogAveraging, ForcePlate, ForcePlateOptions, PlateSeries, ReactionSign};
pub use gaps::{GapFill, GapOptions, PreparedMarkers};
pub use ground::{FootPlaneCorrection, GroundCorrection, GroundOptions};
pub use lab::{LabFrame, VerticalAxis};
pub use markerset::MarkerSet;
pub use report::{plate_csv, report, ReportOptions, TrialReport};

/// Errors reading or checking a trial. Every message names the file and the item.
#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    /// The C3D structure is broken (truncated, bad parameter section, …).
    #[error("{file}: malformed C3D: {message}")]
    Malformed { file: String, message: String },
    /// Force plates were required but the file has none.
    #[error("{file}: no force plates (FORCE_PLATFORM:USED is 0 or missing) but force plates are required")]
    NoForcePlates { file: String },
    /// A force plate is of a type we do not process.
    #[error("{file}: force plate {plate} has unsupported TYPE {plate_type} (supported: 2, 3, 4)")]
    UnsupportedPlate {
        file: String,
        plate: usize,
        plate_type: i64,
    },
    /// A force plate's parameters are inconsistent.
    #[error("{file}: force plate {plate}: {message}")]
    BadPlate {
        file: String,
        plate: usize,
        message: String,
    },
    /// A marker required by the marker set is absent from the file.
    #[error("{file}: required marker {marker} (marker set {markerset}) not found in the trial")]
    MissingMarker {
        file: String,
        marker: String,
        markerset: String,
    },
    /// A required marker has a gap (missing or NaN samples) too long to fill.
    #[error("{file}: required marker {marker} is missing/NaN in frames {first}..={last} ({len} frames; max fillable gap {max_gap} frames{edge})", edge = if *.at_edge { ", at the trial edge" } else { "" })]
    MarkerGap {
        file: String,
        marker: String,
        first: usize,
        last: usize,
        len: usize,
        max_gap: usize,
        at_edge: bool,
    },
    /// None of the alternatives of a `require_any` group is present.
    #[error("{file}: marker set {markerset} needs one of {alternatives}, none present")]
    MissingAlternative {
        file: String,
        markerset: String,
        alternatives: String,
    },
    /// Marker-set file problem; names the field.
    #[error("marker set {name}: field `{field}`: {message}")]
    MarkerSet {
        name: String,
        field: String,
        message: String,
    },
    /// A setting is invalid; names the field.
    #[error("setting `{field}`: {message}")]
    Setting { field: String, message: String },
    /// Other bad content, naming file and item.
    #[error("{file}: {message}")]
    Data { file: String, message: String },
}

impl From<TrialError> for crate::error::Error {
    fn from(e: TrialError) -> Self {
        match e {
            TrialError::Io { file, source } => crate::error::Error::Io {
                path: file.into(),
                source,
            },
            TrialError::Setting { field, message } => crate::error::Error::Setting {
                field,
                value: String::new(),
                message,
            },
            other => crate::error::Error::Input(other.to_string()),
        }
    }
}

/// Options for reading a trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrialOptions {
    /// Body mass override in kg (else `PROCESSING:Bodymass`).
    pub mass_kg: Option<f64>,
    /// Body height override in m (else `PROCESSING:Height`).
    pub height_m: Option<f64>,
    /// Fail when the file has no force plates.
    pub require_force_plates: bool,
    /// Force-plate processing settings.
    pub plate: ForcePlateOptions,
    /// POINT labels that are model outputs rather than markers (besides typed groups
    /// and Plug-in-Gait segment axes).
    pub virtual_points: Vec<String>,
    /// Treat a point whose three coordinates are exactly zero as missing (some
    /// exporters write gaps as zeros with a non-negative residual).
    pub zero_is_missing: bool,
    /// The file axis that points up: `auto` (default: from the force plates' normals,
    /// else `POINT:Y_SCREEN`, else `+z`) or one of `+x -x +y -y +z -z`. The trial is
    /// rotated so that it points along the internal `+z` ([`lab`]).
    pub vertical_axis: VerticalAxis,
}

impl Default for TrialOptions {
    fn default() -> Self {
        TrialOptions {
            mass_kg: None,
            height_m: None,
            require_force_plates: true,
            plate: ForcePlateOptions::default(),
            virtual_points: vec!["CentreOfMass".into(), "CentreOfMassFloor".into()],
            zero_is_missing: true,
            vertical_axis: VerticalAxis::Auto,
        }
    }
}

impl TrialOptions {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), TrialError> {
        let bad = |field: &str, message: String| TrialError::Setting {
            field: field.into(),
            message,
        };
        if let Some(m) = self.mass_kg {
            if !(m.is_finite() && m > 0.0 && m < 500.0) {
                return Err(bad("mass_kg", format!("{m} kg is not in (0, 500)")));
            }
        }
        if let Some(h) = self.height_m {
            if !(h.is_finite() && h > 0.3 && h < 3.0) {
                return Err(bad("height_m", format!("{h} m is not in (0.3, 3)")));
            }
        }
        self.plate.validate()
    }
}

/// One marker trajectory, metres, lab frame, NaN where missing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerTrack {
    /// Label as in the file.
    pub name: String,
    /// Position per frame (m).
    pub positions: Vec<[f64; 3]>,
}

/// Kind of a POINT model output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputKind {
    /// Joint/segment angles.
    Angle,
    /// Forces.
    Force,
    /// Moments.
    Moment,
    /// Powers.
    Power,
    /// A point (e.g. centre of mass) in the POINT length unit.
    Point,
    /// Plug-in-Gait segment axis point (O/A/L/P), POINT length unit.
    SegmentAxis,
    /// Another typed group.
    Other,
}

/// A Vicon model output stored as a POINT, unscaled.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelOutput {
    /// Label.
    pub name: String,
    /// What it is.
    pub kind: OutputKind,
    /// Unit string from the file (`deg`, `N`, `Nmm`, `W`, `mm`, …).
    pub unit: String,
    /// Values per frame, NaN where invalid.
    pub values: Vec<[f64; 3]>,
}

/// One analog channel at the analog rate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnalogChannel {
    /// Label.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// Scaled values.
    pub values: Vec<f64>,
}

/// Analog data.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnalogData {
    /// Sampling rate (Hz).
    pub rate_hz: f64,
    /// Analog samples per marker frame.
    pub samples_per_frame: usize,
    /// Channels in file order.
    pub channels: Vec<AnalogChannel>,
}

/// Where a subject value came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ValueSource {
    /// From the file's PROCESSING group.
    File,
    /// From [`TrialOptions`].
    Override,
    /// Not available.
    Missing,
}

/// Subject data.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Subject {
    /// Name from `SUBJECTS:NAMES` if present.
    pub name: Option<String>,
    /// Body mass (kg).
    pub mass_kg: Option<f64>,
    /// Body height (m).
    pub height_m: Option<f64>,
    /// Source of the mass.
    pub mass_source: ValueSource,
    /// Source of the height.
    pub height_source: ValueSource,
}

impl Subject {
    /// Body weight in N (mass · 9.81), if the mass is known.
    pub fn weight_n(&self) -> Option<f64> {
        self.mass_kg.map(|m| m * GRAVITY)
    }
}

/// Standard gravity used to express forces in body weights (m/s²).
pub const GRAVITY: f64 = 9.81;

/// A loaded trial.
#[derive(Debug, Clone)]
pub struct Trial {
    /// Source name (file name) used in messages.
    pub source: String,
    /// Marker sampling rate (Hz).
    pub marker_rate_hz: f64,
    /// Number of marker frames.
    pub n_frames: usize,
    /// File frame number of the first frame (1-based).
    pub first_frame: usize,
    /// Time of the first frame (s), `(first_frame − 1) / rate`.
    pub first_frame_time_s: f64,
    /// Markers (m, lab frame, NaN gaps).
    pub markers: Vec<MarkerTrack>,
    /// Model outputs (angles, forces, moments, powers, CoM, segment axes).
    pub model_outputs: Vec<ModelOutput>,
    /// Analog channels.
    pub analog: AnalogData,
    /// Force plates (geometry and channels).
    pub plates: Vec<ForcePlate>,
    /// Subject data.
    pub subject: Subject,
    /// Gait events from the EVENT group, sorted by time.
    pub events: Vec<GaitEvent>,
    /// The file's up axis and the rotation applied to bring the trial to z up.
    pub lab: LabFrame,
    /// Frames `[a, b)` of the file this trial was cut to ([`Trial::trim`]), if it was.
    pub trimmed: Option<(usize, usize)>,
    /// The options the trial was read with.
    pub options: TrialOptions,
}

impl Trial {
    /// Reads a trial from a file (the only function here that does I/O).
    pub fn from_c3d_file(path: impl AsRef<Path>, opts: &TrialOptions) -> Result<Trial, TrialError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| TrialError::Io {
            file: name.clone(),
            source,
        })?;
        Trial::from_c3d_bytes(&bytes, &name, opts)
    }

    /// Parses a trial from the bytes of a C3D file.
    pub fn from_c3d_bytes(
        bytes: &[u8],
        source_name: &str,
        opts: &TrialOptions,
    ) -> Result<Trial, TrialError> {
        opts.validate()?;
        let file = source_name.to_string();
        let malformed = |message: String| TrialError::Malformed {
            file: file.clone(),
            message,
        };
        let params = c3d::ParamTable::parse(bytes).map_err(|e| malformed(e.0))?;
        let (layout, mut notes) =
            c3d::DataLayout::new_with_notes(bytes, &params).map_err(&malformed)?;
        let plate_types: Vec<i64> = params
            .get("FORCE_PLATFORM", "TYPE")
            .map(|p| p.ints())
            .unwrap_or_default();
        let n_used_plates = params
            .get("FORCE_PLATFORM", "USED")
            .and_then(|p| p.ints().first().copied())
            .unwrap_or(0)
            .max(0) as usize;
        for (i, &t) in plate_types.iter().enumerate().take(n_used_plates) {
            if !(2..=4).contains(&t) {
                return Err(TrialError::UnsupportedPlate {
                    file,
                    plate: i + 1,
                    plate_type: t,
                });
            }
        }
        // Analog section: `(raw − OFFSET) · SCALE · GEN_SCALE` per channel (c3d.rs).
        let section = layout.read_analog(bytes, &params, &mut notes);
        for note in params.notes.iter().chain(&notes) {
            tracing::debug!("{file}: tolerated: {note}");
        }

        let marker_rate_hz = params.float("POINT", "RATE").unwrap_or(layout.header_rate);
        if marker_rate_hz.is_nan() || marker_rate_hz <= 0.0 {
            return Err(malformed(format!("POINT:RATE is {marker_rate_hz}")));
        }
        let n_frames = layout.frames;
        let first_frame = params
            .get("TRIAL", "ACTUAL_START_FIELD")
            .map(|p| {
                let v = p.ints();
                // two i16 words: low, high (for > 65535 frames)
                let lo = v.first().copied().unwrap_or(1) as u16 as i64;
                let hi = v.get(1).copied().unwrap_or(0) as u16 as i64;
                (lo + 65536 * hi) as usize
            })
            .unwrap_or(layout.first_frame)
            .max(1);
        let first_frame_time_s = (first_frame as f64 - 1.0) / marker_rate_hz;

        // --- POINT entries ---
        let points = layout.read_points(bytes, opts.zero_is_missing);
        let labels = {
            let mut l = params.strings_continued("POINT", "LABELS");
            for k in l.len()..points.len() {
                l.push(format!("point{}", k + 1));
            }
            l
        };
        let length_unit = params
            .get("POINT", "UNITS")
            .and_then(|p| p.string())
            .filter(|u| !u.is_empty())
            .unwrap_or_else(|| "mm".into());
        let length_unit = Self::c3d_length_unit_alias(&length_unit).unwrap_or(length_unit);
        let to_m = length_scale(&length_unit).ok_or_else(|| TrialError::Data {
            file: file.clone(),
            message: format!("POINT:UNITS `{length_unit}` is not a length unit (mm, cm, m)"),
        })?;
        let typed = typed_outputs(&params);
        // What a POINT entry is: a typed model output, a virtual point, a segment axis,
        // or (none of them) a marker — decided once, for the lab frame and the split.
        let is_marker = |l: &String| {
            !typed.contains_key(l)
                && !opts.virtual_points.contains(l)
                && !is_segment_axis(l, &labels)
        };
        let lab = {
            let samples = labels
                .iter()
                .zip(&points)
                .filter(|(l, _)| is_marker(l))
                .flat_map(|(_, t)| t.iter().flatten().copied());
            lab::detect(
                &params,
                forceplate::get_plate_num(&params),
                samples,
                opts.vertical_axis,
                to_m,
                &file,
            )?
        };
        let mut markers = Vec::new();
        let mut model_outputs = Vec::new();
        for (label, track) in labels.iter().zip(&points) {
            let stored = || track.iter().map(|p| p.unwrap_or([f64::NAN; 3]));
            // positions in the internal frame (POINT unit)
            let raw = || -> Vec<[f64; 3]> { stored().map(|p| lab.point(p)).collect() };
            if let Some((kind, unit)) = typed.get(label) {
                // Ground reaction outputs are lab vectors (rotated); the other typed
                // outputs (angles, joint forces and moments in segment frames, powers)
                // are not lab quantities and stay as stored.
                let values = if *kind == OutputKind::Force && label.contains("GroundReaction") {
                    stored().map(|p| lab.vector(p)).collect()
                } else {
                    stored().collect()
                };
                model_outputs.push(ModelOutput {
                    name: label.clone(),
                    kind: *kind,
                    unit: unit.clone(),
                    values,
                });
            } else if opts.virtual_points.iter().any(|v| v == label) {
                model_outputs.push(ModelOutput {
                    name: label.clone(),
                    kind: OutputKind::Point,
                    unit: length_unit.clone(),
                    values: raw(),
                });
            } else if is_segment_axis(label, &labels) {
                model_outputs.push(ModelOutput {
                    name: label.clone(),
                    kind: OutputKind::SegmentAxis,
                    unit: length_unit.clone(),
                    values: raw(),
                });
            } else {
                let positions = raw()
                    .into_iter()
                    .map(|p| [p[0] * to_m, p[1] * to_m, p[2] * to_m])
                    .collect();
                markers.push(MarkerTrack {
                    name: label.clone(),
                    positions,
                });
            }
        }

        // --- analog ---
        let spf = section.samples_per_frame;
        let analog_rate = section.rate_hz;
        let a_labels = section.labels;
        let a_units = section.units;
        let channels = section
            .channels
            .into_iter()
            .enumerate()
            .map(|(c, values)| AnalogChannel {
                name: a_labels
                    .get(c)
                    .filter(|l| !l.is_empty())
                    .cloned()
                    .unwrap_or_else(|| format!("ch{}", c + 1)),
                unit: a_units.get(c).cloned().unwrap_or_default(),
                values,
            })
            .collect::<Vec<_>>();
        let analog = AnalogData {
            rate_hz: analog_rate,
            samples_per_frame: spf,
            channels,
        };

        // --- force plates ---
        if opts.plate.lowpass_hz > 0.0 && opts.plate.lowpass_hz >= 0.5 * analog.rate_hz {
            return Err(TrialError::Setting {
                field: "plate_lowpass_hz".into(),
                message: format!(
                    "{file}: {} Hz is not below the analog Nyquist frequency {} Hz",
                    opts.plate.lowpass_hz,
                    0.5 * analog.rate_hz
                ),
            });
        }
        let plates = forceplate::parse_plates(&params, &analog, &file, to_m, &lab)?;
        if opts.require_force_plates && plates.is_empty() {
            return Err(TrialError::NoForcePlates { file });
        }

        // --- subject ---
        let file_mass = params.float("PROCESSING", "Bodymass").filter(|m| *m > 0.0);
        let file_height = params
            .float("PROCESSING", "Height")
            .filter(|h| *h > 0.0)
            .map(|h| if h > 3.0 { h / 1000.0 } else { h });
        let (mass_kg, mass_source) = pick(opts.mass_kg, file_mass);
        let (height_m, height_source) = pick(opts.height_m, file_height);
        let subject = Subject {
            name: params
                .get("SUBJECTS", "NAMES")
                .and_then(|p| p.string())
                .filter(|s| !s.is_empty()),
            mass_kg,
            height_m,
            mass_source,
            height_source,
        };

        let events = events::parse_events(&params, marker_rate_hz, first_frame);

        Ok(Trial {
            source: file,
            marker_rate_hz,
            n_frames,
            first_frame,
            first_frame_time_s,
            markers,
            model_outputs,
            analog,
            plates,
            subject,
            events,
            lab,
            trimmed: None,
            options: opts.clone(),
        })
    }

    /// Spelled-out length units some writers store in `POINT:UNITS` (`meters`, or
    /// `mete` when cut to a 4-character parameter; `millimeters`, …), mapped to `m` /
    /// `mm` / `cm`; `None` keeps the unit as stored (then checked by `length_scale`).
    fn c3d_length_unit_alias(unit: &str) -> Option<String> {
        let u = unit.trim().to_ascii_lowercase();
        let is = |full: &str| u.len() >= 3 && full.starts_with(&u);
        ["meters", "metres"]
            .iter()
            .any(|f| is(f))
            .then(|| "m".to_string())
            .or_else(|| {
                ["millimeters", "millimetres"]
                    .iter()
                    .any(|f| is(f))
                    .then(|| "mm".to_string())
            })
            .or_else(|| {
                ["centimeters", "centimetres"]
                    .iter()
                    .any(|f| is(f))
                    .then(|| "cm".to_string())
            })
    }

    /// Keeps frames `[a, b)` only (markers, model outputs, analog samples, events, plate
    /// zero ranges, the first-frame number and time move with it); records the cut in
    /// [`Trial::trimmed`].
    pub fn trim(&mut self, a: usize, b: usize) {
        let b = b.min(self.n_frames);
        let a = a.min(b);
        if (a, b) == (0, self.n_frames) {
            return;
        }
        for m in &mut self.markers {
            m.positions = m.positions.get(a..b).map(<[_]>::to_vec).unwrap_or_default();
        }
        for o in &mut self.model_outputs {
            o.values = o.values.get(a..b).map(<[_]>::to_vec).unwrap_or_default();
        }
        let spf = self.analog.samples_per_frame;
        for c in &mut self.analog.channels {
            let (s0, s1) = ((a * spf).min(c.values.len()), (b * spf).min(c.values.len()));
            c.values = c.values[s0..s1].to_vec();
        }
        for e in &mut self.events {
            e.frame -= a as i64;
        }
        for p in &mut self.plates {
            p.zero = p.zero.and_then(|(z0, z1)| {
                // 1-based frame numbers relative to the first frame
                let (z0, z1) = (z0.max(a + 1) - a, z1.min(b).saturating_sub(a));
                (z1 >= z0 && z0 >= 1).then_some((z0, z1))
            });
        }
        let (old_a, _) = self.trimmed.unwrap_or((0, self.n_frames));
        self.trimmed = Some((old_a + a, old_a + b));
        self.first_frame += a;
        self.first_frame_time_s += a as f64 / self.marker_rate_hz;
        self.n_frames = b - a;
    }

    /// A marker by name.
    pub fn marker(&self, name: &str) -> Option<&MarkerTrack> {
        self.markers.iter().find(|m| m.name == name)
    }

    /// A model output (e.g. `"RKneeAngles"`) by name.
    pub fn model_output(&self, name: &str) -> Option<&ModelOutput> {
        self.model_outputs.iter().find(|m| m.name == name)
    }

    /// An analog channel by name.
    pub fn analog_channel(&self, name: &str) -> Option<&AnalogChannel> {
        self.analog.channels.iter().find(|c| c.name == name)
    }

    /// Frame index (0-based, may be out of range) of a time in the file's clock.
    pub fn frame_of_time(&self, t_s: f64) -> i64 {
        (t_s * self.marker_rate_hz).round() as i64 + 1 - self.first_frame as i64
    }

    /// Per-plate forces, CoP and free moment at marker rate (see [`forceplate`]).
    pub fn plate_series(&self) -> Vec<PlateSeries> {
        self.plates
            .iter()
            .map(|p| forceplate::process_plate(p, &self.analog, self.n_frames, &self.options.plate))
            .collect()
    }
}

fn pick(over: Option<f64>, file: Option<f64>) -> (Option<f64>, ValueSource) {
    match (over, file) {
        (Some(v), _) => (Some(v), ValueSource::Override),
        (None, Some(v)) => (Some(v), ValueSource::File),
        (None, None) => (None, ValueSource::Missing),
    }
}

/// Metres per unit for a length-unit string.
pub(crate) fn length_scale(unit: &str) -> Option<f64> {
    match unit.trim().to_lowercase().as_str() {
        "mm" => Some(1e-3),
        "cm" => Some(1e-2),
        "m" => Some(1.0),
        _ => None,
    }
}

fn typed_outputs(
    params: &c3d::ParamTable,
) -> std::collections::HashMap<String, (OutputKind, String)> {
    let mut pairs: Vec<(String, String)> = Vec::new();
    let tg = params.strings_continued("POINT", "TYPE_GROUPS");
    if tg.len() >= 2 {
        for ch in tg.chunks(2) {
            if ch.len() == 2 && !ch[0].is_empty() {
                pairs.push((ch[0].clone(), ch[1].clone()));
            }
        }
    } else {
        for (g, u) in [
            ("ANGLES", "ANGLE"),
            ("FORCES", "FORCE"),
            ("MOMENTS", "MOMENT"),
            ("POWERS", "POWER"),
        ] {
            pairs.push((g.into(), u.into()));
        }
    }
    let mut out = std::collections::HashMap::new();
    for (group, unit_stem) in pairs {
        let kind = match group.to_uppercase().as_str() {
            "ANGLES" => OutputKind::Angle,
            "FORCES" => OutputKind::Force,
            "MOMENTS" => OutputKind::Moment,
            "POWERS" => OutputKind::Power,
            _ => OutputKind::Other,
        };
        let unit = params
            .get("POINT", &format!("{unit_stem}_UNITS"))
            .and_then(|p| p.string())
            .unwrap_or_default();
        for name in params.strings_continued("POINT", &group) {
            if !name.is_empty() {
                out.insert(name, (kind, unit.clone()));
            }
        }
    }
    out
}

fn is_segment_axis(label: &str, labels: &[String]) -> bool {
    if label.len() < 4 || !label.is_ascii() {
        return false;
    }
    let (stem, last) = label.split_at(label.len() - 1);
    if !matches!(last, "O" | "A" | "L" | "P") {
        return false;
    }
    ["O", "A", "L", "P"]
        .iter()
        .all(|s| labels.iter().any(|l| l == &format!("{stem}{s}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testdata::*;

    #[test]
    fn loads_bundled_trial() {
        let t = trial();
        assert_eq!(t.n_frames, 337);
        assert!((t.marker_rate_hz - 100.0).abs() < 1e-9);
        assert_eq!(t.first_frame, 249);
        assert!((t.first_frame_time_s - 2.48).abs() < 1e-9);
        assert_eq!(t.plates.len(), 4);
        assert!((t.analog.rate_hz - 1000.0).abs() < 1e-9);
        assert_eq!(t.analog.samples_per_frame, 10);
        assert_eq!(t.analog.channels[0].values.len(), 3370);
        assert_eq!(t.analog.channels[2].name, "Force.Fz1");
        assert!((t.subject.mass_kg.unwrap() - 63.6).abs() < 1e-4);
        assert!((t.subject.height_m.unwrap() - 1.58).abs() < 1e-6);
        assert_eq!(t.subject.mass_source, ValueSource::File);
        for name in [
            "LASI", "RASI", "SACR", "LHEE", "RTOE", "C7", "T10", "CLAV", "STRN",
        ] {
            assert!(t.marker(name).is_some(), "marker {name}");
        }
        // model outputs are not markers
        assert!(t.marker("CentreOfMass").is_none());
        assert!(t.marker("LFEO").is_none());
        assert!(t.marker("RKneeAngles").is_none());
        let knee = t.model_output("RKneeAngles").unwrap();
        assert_eq!(knee.unit, "deg");
        assert_eq!(knee.kind, OutputKind::Angle);
        // knee flexion over a gait cycle spans roughly 0..60 degrees
        let flex: Vec<f64> = knee
            .values
            .iter()
            .map(|v| v[0])
            .filter(|v| v.is_finite())
            .collect();
        let (mn, mx) = flex
            .iter()
            .fold((f64::MAX, f64::MIN), |a, &v| (a.0.min(v), a.1.max(v)));
        assert!(
            mn > -15.0 && mn < 15.0 && mx > 45.0 && mx < 80.0,
            "knee {mn}..{mx}"
        );
        assert_eq!(
            t.model_output("CentreOfMass").unwrap().kind,
            OutputKind::Point
        );
        assert_eq!(
            t.model_output("LFEO").unwrap().kind,
            OutputKind::SegmentAxis
        );
        // markers are in metres: pelvis height ~0.9 m for a 1.58 m subject
        let z: Vec<f64> = t
            .marker("LASI")
            .unwrap()
            .positions
            .iter()
            .map(|p| p[2])
            .filter(|v| v.is_finite())
            .collect();
        let mean = z.iter().sum::<f64>() / z.len() as f64;
        assert!(mean > 0.7 && mean < 1.1, "LASI height {mean}");
        assert_eq!(t.events.len(), 13);
    }

    #[test]
    fn walking_speed_from_pelvis_markers() {
        let t = trial();
        let s = t.marker("SACR").unwrap();
        let valid: Vec<(usize, [f64; 3])> = s
            .positions
            .iter()
            .copied()
            .enumerate()
            .filter(|(_, p)| p[0].is_finite())
            .collect();
        let (i0, p0) = valid[0];
        let (i1, p1) = *valid.last().unwrap();
        let d = ((p1[0] - p0[0]).powi(2) + (p1[1] - p0[1]).powi(2)).sqrt();
        let v = d / ((i1 - i0) as f64 / t.marker_rate_hz);
        assert!((v - 1.08).abs() < 0.1, "walking speed {v} m/s");
    }

    #[test]
    fn overrides_and_validation() {
        let opts = TrialOptions {
            mass_kg: Some(70.0),
            height_m: Some(1.7),
            ..Default::default()
        };
        let t = Trial::from_c3d_bytes(bytes(), "x.c3d", &opts).unwrap();
        assert_eq!(t.subject.mass_kg, Some(70.0));
        assert_eq!(t.subject.mass_source, ValueSource::Override);
        assert_eq!(t.subject.height_m, Some(1.7));
        let bad = TrialOptions {
            height_m: Some(170.0),
            ..Default::default()
        };
        let e = Trial::from_c3d_bytes(bytes(), "x.c3d", &bad).unwrap_err();
        assert!(e.to_string().contains("height_m"), "{e}");
    }

    #[test]
    fn truncated_file_is_a_clear_error() {
        let b = bytes();
        let half = &b[..b.len() / 2];
        let e = Trial::from_c3d_bytes(half, "half.c3d", &TrialOptions::default()).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, TrialError::Malformed { .. }), "{msg}");
        assert!(
            msg.contains("half.c3d") && msg.contains("truncated"),
            "{msg}"
        );
        // a file cut inside the header/parameter section
        let e = Trial::from_c3d_bytes(&b[..300], "tiny.c3d", &TrialOptions::default()).unwrap_err();
        assert!(e.to_string().contains("tiny.c3d"), "{e}");
        let e =
            Trial::from_c3d_bytes(&b[..1000], "params.c3d", &TrialOptions::default()).unwrap_err();
        assert!(matches!(e, TrialError::Malformed { .. }), "{e}");
    }

    #[test]
    fn negative_residual_and_zero_points_become_nan() {
        let mut b = bytes().to_vec();
        let params = c3d::ParamTable::parse(&b).unwrap();
        let layout = c3d::DataLayout::new(&b, &params).unwrap();
        let labels = params.strings_continued("POINT", "LABELS");
        let k = labels.iter().position(|l| l == "LHEE").unwrap();
        let at = |f: usize, word: usize| {
            layout.data_offset + f * layout.bytes_per_frame() + (4 * k + word) * 4
        };
        // frame 100: residual word −1 (invalid); frame 101: coordinates all zero
        let o = at(100, 3);
        b[o..o + 4].copy_from_slice(&(-1.0f32).to_le_bytes());
        for w in 0..3 {
            let o = at(101, w);
            b[o..o + 4].copy_from_slice(&0.0f32.to_le_bytes());
        }
        let t = Trial::from_c3d_bytes(&b, "res.c3d", &TrialOptions::default()).unwrap();
        let m = &t.marker("LHEE").unwrap().positions;
        assert!(m[100].iter().all(|v| v.is_nan()));
        assert!(m[101].iter().all(|v| v.is_nan()));
        assert!(m[99].iter().all(|v| v.is_finite()) && m[102].iter().all(|v| v.is_finite()));
        let keep = TrialOptions {
            zero_is_missing: false,
            ..Default::default()
        };
        let t = Trial::from_c3d_bytes(&b, "res.c3d", &keep).unwrap();
        assert_eq!(t.marker("LHEE").unwrap().positions[101], [0.0; 3]);
        // the same values as c3dio elsewhere (metres vs mm)
        let reference = c3dio::C3d::from_bytes(bytes()).unwrap();
        let p = reference.points[(50, k)].point;
        let q = trial().marker("LHEE").unwrap().positions[50];
        for d in 0..3 {
            assert!((q[d] - p[d] as f64 * 1e-3).abs() < 1e-9);
        }
    }

    #[test]
    fn missing_force_plates_is_an_error_when_required() {
        let mut b = bytes().to_vec();
        let off = param_data_offset(&b, "FORCE_PLATFORM", "USED");
        b[off] = 0;
        b[off + 1] = 0;
        let e = Trial::from_c3d_bytes(&b, "noplates.c3d", &TrialOptions::default()).unwrap_err();
        assert!(matches!(e, TrialError::NoForcePlates { .. }), "{e}");
        assert!(e.to_string().contains("noplates.c3d"), "{e}");
        let opts = TrialOptions {
            require_force_plates: false,
            ..Default::default()
        };
        let t = Trial::from_c3d_bytes(&b, "noplates.c3d", &opts).unwrap();
        assert!(t.plates.is_empty());
    }

    #[test]
    fn unsupported_plate_type_names_plate_and_type() {
        let mut b = bytes().to_vec();
        let off = param_data_offset(&b, "FORCE_PLATFORM", "TYPE");
        // plate 3 -> type 7
        b[off + 4] = 7;
        b[off + 5] = 0;
        let e = Trial::from_c3d_bytes(&b, "type7.c3d", &TrialOptions::default()).unwrap_err();
        match &e {
            TrialError::UnsupportedPlate {
                plate, plate_type, ..
            } => {
                assert_eq!((*plate, *plate_type), (3, 7));
            }
            other => panic!("unexpected {other}"),
        }
        assert!(e.to_string().contains("force plate 3") && e.to_string().contains("TYPE 7"));
    }

    /// The bundled (z-up) trial rewritten as a y-up file, `p' = (x, z, −y)` for every
    /// point and plate corner, reads back as the same trial: the lab frame is found from
    /// the plates, markers and plate series agree to float precision.
    #[test]
    fn a_y_up_copy_reads_like_the_z_up_original() {
        let mut b = bytes().to_vec();
        let params = c3d::ParamTable::parse(&b).unwrap();
        let layout = c3d::DataLayout::new(&b, &params).unwrap();
        assert!(layout.scale < 0.0, "the bundled file stores float points");
        let f32_at = |b: &[u8], o: usize| f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
        let swap = |b: &mut Vec<u8>, o: usize| {
            let (x, y, z) = (f32_at(b, o), f32_at(b, o + 4), f32_at(b, o + 8));
            for (k, v) in [x, z, -y].iter().enumerate() {
                b[o + 4 * k..o + 4 * k + 4].copy_from_slice(&v.to_le_bytes());
            }
        };
        for f in 0..layout.frames {
            for p in 0..layout.n_points {
                let o = layout.data_offset + f * layout.bytes_per_frame() + 16 * p;
                // a point of exactly zeros is "missing": keep it so
                if (0..3).any(|k| f32_at(&b, o + 4 * k) != 0.0) {
                    swap(&mut b, o);
                }
            }
        }
        let corners = crate::testdata::param_data_offset(&b, "FORCE_PLATFORM", "CORNERS");
        let n_plates = params.get("FORCE_PLATFORM", "USED").unwrap().ints()[0] as usize;
        for c in 0..4 * n_plates {
            swap(&mut b, corners + 12 * c);
        }
        let y_up = Trial::from_c3d_bytes(&b, "y_up.c3d", &TrialOptions::default()).unwrap();
        let z_up = trial();
        assert_eq!(y_up.lab.up, "+y");
        assert_eq!(z_up.lab.up, "+z");
        assert!(z_up.lab.is_identity());
        let worst = |a: &[[f64; 3]], b: &[[f64; 3]]| {
            a.iter()
                .zip(b)
                .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
                .filter(|d| !d.is_nan())
                .fold(0.0f64, f64::max)
        };
        for (m, n) in y_up.markers.iter().zip(&z_up.markers) {
            assert_eq!(m.name, n.name);
            assert!(worst(&m.positions, &n.positions) < 1e-6, "{}", m.name);
        }
        for (p, q) in y_up.plate_series().iter().zip(z_up.plate_series().iter()) {
            assert!(worst(&p.force, &q.force) < 1e-3, "plate {} force", p.number);
            assert_eq!(p.loaded, q.loaded);
            assert!(worst(&p.cop, &q.cop) < 1e-6, "plate {} CoP", p.number);
        }
        // Told otherwise, the same file is read as z-up: the plates then stand on edge.
        let wrong = TrialOptions {
            vertical_axis: VerticalAxis::PosZ,
            ..TrialOptions::default()
        };
        let t = Trial::from_c3d_bytes(&b, "y_up.c3d", &wrong).unwrap();
        assert_eq!(t.lab.up, "+z");
        let peak = t.plate_series()[0]
            .force
            .iter()
            .map(|f| f[2])
            .fold(0.0f64, f64::max);
        assert!(
            peak < 100.0,
            "peak vertical {peak} N with the wrong up axis"
        );
    }

    /// A required marker lost in the last 30 frames: the usable stretch ends before them,
    /// and trimming moves everything frame-indexed with it.
    #[test]
    fn trim_to_the_frames_with_every_required_marker() {
        let mut t = trial().clone();
        let set = MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let gaps = GapOptions::default();
        let n = t.n_frames;
        assert_eq!(t.usable_frames(&set, &gaps), Some((0, n)));
        let lank = t.markers.iter_mut().find(|m| m.name == "LANK").unwrap();
        for p in &mut lank.positions[n - 30..] {
            *p = [f64::NAN; 3];
        }
        // a short gap inside (fillable) does not split the stretch
        for p in &mut lank.positions[100..105] {
            *p = [f64::NAN; 3];
        }
        assert!(
            t.prepare_markers(&set, &gaps).is_err(),
            "the edge gap is refused"
        );
        assert_eq!(t.usable_frames(&set, &gaps), Some((0, n - 30)));
        let (first, t0, ev0) = (t.first_frame, t.first_frame_time_s, t.events[1].frame);
        let spf = t.analog.samples_per_frame;
        t.trim(10, n - 30);
        assert_eq!(t.n_frames, n - 40);
        assert_eq!(t.trimmed, Some((10, n - 30)));
        assert_eq!(t.first_frame, first + 10);
        assert!((t.first_frame_time_s - (t0 + 10.0 / t.marker_rate_hz)).abs() < 1e-12);
        assert_eq!(t.events[1].frame, ev0 - 10);
        assert!(t.markers.iter().all(|m| m.positions.len() == n - 40));
        assert!(t
            .analog
            .channels
            .iter()
            .all(|c| c.values.len() == (n - 40) * spf));
        t.prepare_markers(&set, &gaps).unwrap();
        // the same instant, before and after: frame 50 of the cut trial is frame 60
        let a = &trial().marker("RHEE").unwrap().positions[60];
        assert_eq!(&t.marker("RHEE").unwrap().positions[50], a);
    }
}
