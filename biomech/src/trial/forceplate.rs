//! Force plates: geometry from `FORCE_PLATFORM`, and per-frame force, centre of
//! pressure (CoP) and free moment computed from the analog channels.
//!
//! # Plate frame
//! `CORNERS(3,4,n)` are in the lab frame (rotated into the internal z-up frame on
//! reading, [`super::lab`]), numbered by plate quadrant: corner 1 in
//! (+x,+y), 2 in (−x,+y), 3 in (−x,−y), 4 in (+x,−y) of the plate frame. Hence
//! `x̂ ∝ (c1 + c4) − (c2 + c3)`, `ŷ ∝ (c1 + c2) − (c3 + c4)`, `ẑ = x̂ × ŷ`
//! (re-orthogonalised), and the surface centre is the mean of the corners. For the usual
//! AMTI/Bertec mounting `ẑ` points *down* into the floor.
//!
//! # ORIGIN
//! `ORIGIN` is read as the vector from the surface centre to the transducer origin, in
//! plate coordinates (`o`). The physical transducer lies *below* the surface; if
//! `R·o` points up in the lab (the opposite sign convention found in some files) we
//! negate `o` and record `origin_sign_flipped = true`. For this bundled Vicon file
//! `o_z ≈ +43 mm` with `ẑ` down, i.e. the sensor is 43 mm under the surface — plausible
//! for an AMTI OR6.
//!
//! # Channels
//! Type 2: six channels `Fx Fy Fz Mx My Mz` in plate coordinates about the transducer
//! origin. Type 4: six raw channels `v`, `[F; M] = C·v` with `C = CAL_MATRIX(:,:,p)`
//! (element (r,c) at `r + 6c`, first index fastest). Type 3 (Kistler, 8 channels
//! `fx12 fx34 fy14 fy23 fz1 fz2 fz3 fz4`, `ORIGIN = (a, b, az0)`):
//! `Fx = fx12 + fx34`, `Fy = fy14 + fy23`, `Fz = Σ fz`,
//! `Mx = b (fz1 + fz2 − fz3 − fz4)`, `My = a (−fz1 + fz2 + fz3 − fz4)`,
//! `Mz = b (−fx12 + fx34) + a (fy14 − fy23)`, then treated like type 2 with
//! `o = (0, 0, az0)` (Kistler manual; not exercised by the bundled data).
//! Moment channels in `Nmm` are converted to N·m; lengths use the POINT unit.
//! Analog samples are averaged to marker rate over one frame period *centred* on the
//! frame instant ([`AnalogAveraging::Centred`], default) — averaging the block stored
//! with the frame instead would lag by 4.5 ms at 1000/100 Hz; Vicon's own GRF outputs
//! use the sample at the frame instant (a test compares both against them). If
//! `FORCE_PLATFORM:ZERO`
//! gives a valid frame range `[z0, z1]` (1-based, z0 ≥ 1, z1 ≥ z0) and
//! [`ForcePlateOptions::apply_zero`] is set, the mean over that range is subtracted.
//! Then the automatic offset removal of [`ForcePlateOptions::auto_zero_max_n`]: the
//! quietest window whose mean vertical force is below that bound (an unloaded plate
//! with amplifier offset, reading a steady few tens of newtons) is
//! subtracted as the baseline. Zeroing acts on the plate-frame `(F, M)`, which is
//! linear in the channels, so it is the same as zeroing the channels.
//!
//! # CoP and free moment
//! With the transducer-relative surface height `z_s = −o_z` and plate-frame `F`, `M`
//! (moments about the transducer origin), a force acting at `r = (x, y, z_s)` with a
//! free moment `T ẑ` gives `M = r × F + T ẑ`, so
//! `x = (z_s Fx − My)/Fz`, `y = (Mx + z_s Fy)/Fz`, `T = Mz − x Fy + y Fx`.
//! In the lab: `CoP = c + R·o + R·(x, y, z_s)` (on the surface plane).
//!
//! # Sign
//! Plates report the force the subject applies *to the plate*; the ground reaction
//! force on the subject is its negative. [`ReactionSign::Auto`] (default) picks, per
//! plate, the sign that makes the largest vertical force point up (a subject can only
//! push down on the floor); `Negate`/`AsIs` force it. The free moment gets the same
//! sign and is reported about the lab vertical.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::c3d::ParamTable;
use super::{AnalogData, TrialError};

/// How to turn plate-measured force into the reaction on the subject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReactionSign {
    /// Per plate, the sign that makes the peak vertical force point up.
    Auto,
    /// Reaction = −(measured force).
    Negate,
    /// Reaction = measured force.
    AsIs,
}

/// How analog samples are reduced to one value per marker frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AnalogAveraging {
    /// Mean over one frame period centred on the frame instant (the first analog
    /// sample stored with a frame is taken as simultaneous with it): samples
    /// `−n/2 ..= n/2` around it, the two end samples at half weight when `n` is even.
    Centred,
    /// Plain mean of the `n` samples stored with the frame (lags by `(n−1)/2` samples).
    FrameBlock,
}

/// Force-plate processing settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ForcePlateOptions {
    /// A plate is "loaded" in a frame when the vertical reaction exceeds this (N).
    pub loaded_threshold_n: f64,
    /// Sign convention of the reaction force.
    pub reaction_sign: ReactionSign,
    /// Subtract the mean over the `FORCE_PLATFORM:ZERO` frame range when it is valid.
    pub apply_zero: bool,
    /// Tolerance when checking that the CoP lies inside the plate outline (m).
    pub cop_outline_margin_m: f64,
    /// Automatic offset removal: the quietest window of `auto_zero_window_frames`
    /// frames (smallest standard deviation of the vertical force) is taken as the
    /// unloaded baseline if its mean vertical force is below this value (N), and its
    /// mean force and moment are subtracted. A person standing on the plate weighs far
    /// more, so a static trial is never zeroed; 0 disables.
    pub auto_zero_max_n: f64,
    /// Window length for [`ForcePlateOptions::auto_zero_max_n`] (frames).
    pub auto_zero_window_frames: usize,
    /// Reduction of analog samples to marker rate.
    pub analog_averaging: AnalogAveraging,
    /// Zero-phase 2nd-order Butterworth low-pass of the plate channels at the analog
    /// rate before anything else, Hz; 0 = none (the raw plate signal).
    pub lowpass_hz: f64,
}

impl Default for ForcePlateOptions {
    fn default() -> Self {
        ForcePlateOptions {
            loaded_threshold_n: 20.0,
            reaction_sign: ReactionSign::Auto,
            apply_zero: true,
            cop_outline_margin_m: 0.005,
            auto_zero_max_n: 50.0,
            auto_zero_window_frames: 10,
            analog_averaging: AnalogAveraging::Centred,
            lowpass_hz: 0.0,
        }
    }
}

impl ForcePlateOptions {
    /// Range checks naming the field.
    pub fn validate(&self) -> Result<(), TrialError> {
        if !(self.loaded_threshold_n.is_finite() && self.loaded_threshold_n > 0.0) {
            return Err(TrialError::Setting {
                field: "plate.loaded_threshold_n".into(),
                message: format!("{} must be a positive force in N", self.loaded_threshold_n),
            });
        }
        if !(self.cop_outline_margin_m.is_finite() && self.cop_outline_margin_m >= 0.0) {
            return Err(TrialError::Setting {
                field: "plate.cop_outline_margin_m".into(),
                message: format!("{} must be ≥ 0", self.cop_outline_margin_m),
            });
        }
        if !(self.auto_zero_max_n.is_finite() && self.auto_zero_max_n >= 0.0) {
            return Err(TrialError::Setting {
                field: "plate.auto_zero_max_n".into(),
                message: format!("{} must be ≥ 0", self.auto_zero_max_n),
            });
        }
        if !(self.lowpass_hz.is_finite() && self.lowpass_hz >= 0.0) {
            return Err(TrialError::Setting {
                field: "plate.lowpass_hz".into(),
                message: format!("{} must be ≥ 0 (0 = no filter)", self.lowpass_hz),
            });
        }
        if self.auto_zero_window_frames == 0 {
            return Err(TrialError::Setting {
                field: "plate.auto_zero_window_frames".into(),
                message: "must be ≥ 1".into(),
            });
        }
        Ok(())
    }
}

/// A force plate's configuration in the lab frame (metres).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ForcePlate {
    /// 1-based plate number as in the file.
    pub number: usize,
    /// C3D plate type (2, 3 or 4).
    pub plate_type: i64,
    /// Corners in the lab frame (m), file order.
    pub corners: [[f64; 3]; 4],
    /// Surface centre in the lab (m).
    pub centre: [f64; 3],
    /// Plate axes as columns in lab coordinates.
    #[serde(skip)]
    pub rotation: Matrix3<f64>,
    /// Surface-centre → transducer vector in plate coordinates (m), after the
    /// plausibility check.
    pub origin: [f64; 3],
    /// Whether ORIGIN was negated to put the transducer below the surface.
    pub origin_sign_flipped: bool,
    /// 0-based analog channel indices (6 or 8).
    pub channels: Vec<usize>,
    /// Per channel: factor to N (forces) or N·m (moments).
    pub channel_scale: Vec<f64>,
    /// Type-4 calibration matrix.
    pub cal_matrix: Option<[[f64; 6]; 6]>,
    /// Zero range (1-based frame numbers relative to the file's first frame).
    pub zero: Option<(usize, usize)>,
    /// Type-3 (Kistler) sensor offsets `(a, b)` from ORIGIN (m).
    pub kistler_ab: Option<(f64, f64)>,
}

/// Per-frame plate outputs at marker rate, lab frame, reaction on the subject.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlateSeries {
    /// 1-based plate number.
    pub number: usize,
    /// Reaction force on the subject (N).
    pub force: Vec<[f64; 3]>,
    /// Centre of pressure (m), NaN when not loaded.
    pub cop: Vec<[f64; 3]>,
    /// Free moment about the lab vertical (N·m), NaN when not loaded.
    pub free_moment: Vec<f64>,
    /// Vertical force above the threshold.
    pub loaded: Vec<bool>,
    /// Sign applied to the measured force (−1 or +1).
    pub sign: f64,
}

pub(crate) fn get_plate_num(params: &ParamTable) -> usize {
    params
        .get("FORCE_PLATFORM", "USED")
        .and_then(|p| p.ints().first().copied())
        .unwrap_or(0)
        .max(0) as usize
}

/// Parses `FORCE_PLATFORM` into plate configurations. `to_m` is metres per POINT unit.
pub(crate) fn parse_plates(
    params: &ParamTable,
    analog: &AnalogData,
    file: &str,
    to_m: f64,
    lab: &super::LabFrame,
) -> Result<Vec<ForcePlate>, TrialError> {
    let n = get_plate_num(params);
    if n == 0 {
        return Ok(Vec::new());
    }
    let bad = |plate: usize, message: String| TrialError::BadPlate {
        file: file.to_string(),
        plate,
        message,
    };
    let types = params
        .get("FORCE_PLATFORM", "TYPE")
        .map(|p| p.ints())
        .unwrap_or_default();
    let corners = params
        .get("FORCE_PLATFORM", "CORNERS")
        .map(|p| p.floats())
        .unwrap_or_default();
    let origins = params
        .get("FORCE_PLATFORM", "ORIGIN")
        .map(|p| p.floats())
        .unwrap_or_default();
    let (channel_rows, channels) = params
        .get("FORCE_PLATFORM", "CHANNEL")
        .map(|p| (p.dims.first().copied().unwrap_or(6), p.ints()))
        .unwrap_or((6, Vec::new()));
    let cal = params
        .get("FORCE_PLATFORM", "CAL_MATRIX")
        .map(|p| p.floats())
        .unwrap_or_default();
    let zero = params
        .get("FORCE_PLATFORM", "ZERO")
        .map(|p| p.ints())
        .and_then(|z| {
            if z.len() >= 2 && z[0] >= 1 && z[1] >= z[0] {
                Some((z[0] as usize, z[1] as usize))
            } else {
                None
            }
        });
    // not `n`: a float FORCE_PLATFORM:USED can claim 1e18 plates (the loop below stops
    // at the first plate TYPE lacks)
    let mut plates = Vec::with_capacity(n.min(types.len()));
    let mut type4_seen = 0usize;
    for i in 0..n {
        let number = i + 1;
        let plate_type = *types
            .get(i)
            .ok_or_else(|| bad(number, "FORCE_PLATFORM:TYPE has too few entries".into()))?;
        if !(2..=4).contains(&plate_type) {
            return Err(TrialError::UnsupportedPlate {
                file: file.into(),
                plate: number,
                plate_type,
            });
        }
        if corners.len() < 12 * (i + 1) {
            return Err(bad(
                number,
                "FORCE_PLATFORM:CORNERS has too few entries".into(),
            ));
        }
        if origins.len() < 3 * (i + 1) {
            return Err(bad(
                number,
                "FORCE_PLATFORM:ORIGIN has too few entries".into(),
            ));
        }
        let mut c = [[0.0; 3]; 4];
        for (k, ck) in c.iter_mut().enumerate() {
            let b = 12 * i + 3 * k;
            let p = lab.point([corners[b], corners[b + 1], corners[b + 2]]);
            *ck = [p[0] * to_m, p[1] * to_m, p[2] * to_m];
        }
        let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
        let (c1, c2, c3, c4) = (v(c[0]), v(c[1]), v(c[2]), v(c[3]));
        let centre = (c1 + c2 + c3 + c4) / 4.0;
        let xr = (c1 + c4) - (c2 + c3);
        let yr = (c1 + c2) - (c3 + c4);
        if xr.norm() < 1e-6 || yr.norm() < 1e-6 {
            return Err(bad(number, "CORNERS are degenerate".into()));
        }
        let x = xr.normalize();
        let y = (yr - x * x.dot(&yr)).normalize();
        let z = x.cross(&y);
        let rotation = Matrix3::from_columns(&[x, y, z]);
        let n_ch = if plate_type == 3 { 8 } else { 6 };
        if channel_rows < n_ch || channels.len() < channel_rows * (i + 1) {
            return Err(bad(
                number,
                format!("FORCE_PLATFORM:CHANNEL lacks {n_ch} channels"),
            ));
        }
        let chans: Vec<usize> = (0..n_ch)
            .map(|k| channels[channel_rows * i + k])
            .map(|c| {
                if c >= 1 && (c as usize) <= analog.channels.len() {
                    Ok(c as usize - 1)
                } else {
                    Err(bad(
                        number,
                        format!(
                            "CHANNEL {c} is not an analog channel (1..={})",
                            analog.channels.len()
                        ),
                    ))
                }
            })
            .collect::<Result<_, _>>()?;
        // Unit factors: force channels to N (assumed N), moment channels to N·m.
        let channel_scale: Vec<f64> = (0..n_ch)
            .map(|k| {
                let moment = plate_type != 3 && k >= 3;
                if !moment {
                    return 1.0;
                }
                let u = analog.channels[chans[k]]
                    .unit
                    .to_lowercase()
                    .replace(['.', ' ', '*', '·'], "");
                if u.ends_with("mm") {
                    1e-3
                } else if u.ends_with("cm") {
                    1e-2
                } else if u.ends_with('m') {
                    1.0
                } else {
                    to_m // unit missing: assume N × POINT length unit
                }
            })
            .collect();
        let mut o = Vector3::new(origins[3 * i], origins[3 * i + 1], origins[3 * i + 2]) * to_m;
        let mut kistler_ab = None;
        if plate_type == 3 {
            kistler_ab = Some((o.x.abs(), o.y.abs()));
            o = Vector3::new(0.0, 0.0, o.z);
        }
        let mut flipped = false;
        if (rotation * o).z > 0.0 {
            o = -o;
            flipped = true;
        }
        let cal_matrix = if plate_type == 4 {
            let base = 36 * type4_seen;
            type4_seen += 1;
            if cal.len() < base + 36 {
                return Err(bad(
                    number,
                    "type 4 needs FORCE_PLATFORM:CAL_MATRIX (6×6)".into(),
                ));
            }
            let mut m = [[0.0; 6]; 6];
            for (r, row) in m.iter_mut().enumerate() {
                for (col, e) in row.iter_mut().enumerate() {
                    *e = cal[base + r + 6 * col];
                }
            }
            Some(m)
        } else {
            None
        };
        plates.push(ForcePlate {
            number,
            plate_type,
            corners: c,
            centre: [centre.x, centre.y, centre.z],
            rotation,
            origin: [o.x, o.y, o.z],
            origin_sign_flipped: flipped,
            channels: chans,
            channel_scale,
            cal_matrix,
            zero,
            kistler_ab,
        });
    }
    Ok(plates)
}

/// Plate-frame force and moment about the transducer from one averaged analog frame.
fn plate_fm(plate: &ForcePlate, s: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
    match plate.plate_type {
        3 => {
            let a = plate.kistler_ab.unwrap_or((0.0, 0.0));
            let (fx12, fx34, fy14, fy23) = (s[0], s[1], s[2], s[3]);
            let (fz1, fz2, fz3, fz4) = (s[4], s[5], s[6], s[7]);
            let f = Vector3::new(fx12 + fx34, fy14 + fy23, fz1 + fz2 + fz3 + fz4);
            let m = Vector3::new(
                a.1 * (fz1 + fz2 - fz3 - fz4),
                a.0 * (-fz1 + fz2 + fz3 - fz4),
                a.1 * (-fx12 + fx34) + a.0 * (fy14 - fy23),
            );
            (f, m)
        }
        4 => {
            let c = plate.cal_matrix.expect("type 4 has a matrix");
            let mut out = [0.0; 6];
            for (r, o) in out.iter_mut().enumerate() {
                *o = (0..6).map(|k| c[r][k] * s[k]).sum();
            }
            // scale after calibration: forces in N, moments by the moment-channel unit
            (
                Vector3::new(out[0], out[1], out[2]),
                Vector3::new(out[3], out[4], out[5]) * plate.channel_scale[3],
            )
        }
        _ => (
            Vector3::new(s[0], s[1], s[2]),
            Vector3::new(s[3], s[4], s[5]),
        ),
    }
}

impl ForcePlate {
    /// Whether a lab point (projected onto the plate plane) lies inside the outline
    /// grown by `margin` (m).
    pub fn contains(&self, p: [f64; 3], margin: f64) -> bool {
        let c = Vector3::from(self.centre);
        let local = self.rotation.transpose() * (Vector3::from(p) - c);
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for k in &self.corners {
            let k = self.rotation.transpose() * (Vector3::from(*k) - c);
            xmin = xmin.min(k.x);
            xmax = xmax.max(k.x);
            ymin = ymin.min(k.y);
            ymax = ymax.max(k.y);
        }
        local.x >= xmin - margin
            && local.x <= xmax + margin
            && local.y >= ymin - margin
            && local.y <= ymax + margin
    }
}

/// (sample offset from the frame's first analog sample, weight) pairs.
fn averaging_weights(spf: usize, mode: AnalogAveraging) -> Vec<(i64, f64)> {
    match mode {
        AnalogAveraging::FrameBlock => (0..spf as i64).map(|j| (j, 1.0)).collect(),
        AnalogAveraging::Centred => {
            if spf % 2 == 1 {
                let h = (spf / 2) as i64;
                (-h..=h).map(|j| (j, 1.0)).collect()
            } else {
                let h = (spf / 2) as i64;
                (-h..=h)
                    .map(|j| (j, if j.abs() == h { 0.5 } else { 1.0 }))
                    .collect()
            }
        }
    }
}

/// Computes a plate's series at marker rate (see module docs for the equations).
pub fn process_plate(
    plate: &ForcePlate,
    analog: &AnalogData,
    n_frames: usize,
    opts: &ForcePlateOptions,
) -> PlateSeries {
    let spf = analog.samples_per_frame.max(1);
    let nch = plate.channels.len();
    // the plate's channels, low-passed at the analog rate if asked (linear, so the same
    // as filtering the plate-frame force and moment; the cutoff is checked against the
    // Nyquist frequency when the trial is read; a recording too short to filter — a few
    // samples — stays raw)
    let filtered: Vec<std::borrow::Cow<[f64]>> = (0..nch)
        .map(|k| {
            let v = &analog.channels[plate.channels[k]].values;
            if opts.lowpass_hz > 0.0 && opts.lowpass_hz < 0.5 * analog.rate_hz {
                crate::numeric::filter::lowpass(v, opts.lowpass_hz, analog.rate_hz).map_or(
                    std::borrow::Cow::Borrowed(v.as_slice()),
                    std::borrow::Cow::Owned,
                )
            } else {
                std::borrow::Cow::Borrowed(v.as_slice())
            }
        })
        .collect();
    // averaged, unit-scaled channel values per frame
    let weights = averaging_weights(spf, opts.analog_averaging);
    let frames: Vec<Vec<f64>> = (0..n_frames)
        .map(|f| {
            (0..nch)
                .map(|k| {
                    let v = &filtered[k];
                    let (mut sum, mut wsum) = (0.0, 0.0);
                    for &(off, w) in &weights {
                        let i = (f * spf) as i64 + off;
                        if i >= 0 && (i as usize) < v.len() {
                            sum += w * v[i as usize];
                            wsum += w;
                        }
                    }
                    if wsum == 0.0 {
                        return f64::NAN;
                    }
                    let scale = if plate.plate_type == 4 {
                        1.0
                    } else {
                        plate.channel_scale[k]
                    };
                    sum / wsum * scale
                })
                .collect()
        })
        .collect();
    let r = plate.rotation;
    let o = Vector3::from(plate.origin);
    let sensor = Vector3::from(plate.centre) + r * o;
    let z_s = -o.z;
    let mut fm: Vec<(Vector3<f64>, Vector3<f64>)> =
        frames.iter().map(|s| plate_fm(plate, s)).collect();
    let subtract = |fm: &mut Vec<(Vector3<f64>, Vector3<f64>)>, a: usize, b: usize| {
        let k = (b - a) as f64;
        let f0 = fm[a..b].iter().map(|x| x.0).sum::<Vector3<f64>>() / k;
        let m0 = fm[a..b].iter().map(|x| x.1).sum::<Vector3<f64>>() / k;
        if f0.iter().chain(m0.iter()).all(|v| v.is_finite()) {
            for x in fm.iter_mut() {
                x.0 -= f0;
                x.1 -= m0;
            }
        }
    };
    if opts.apply_zero {
        if let Some((z0, z1)) = plate.zero {
            let (a, b) = (z0 - 1, z1.min(n_frames));
            if b > a {
                subtract(&mut fm, a, b);
            }
        }
    }
    let w = opts.auto_zero_window_frames;
    if opts.auto_zero_max_n > 0.0 && w >= 1 && n_frames >= w {
        let vert: Vec<f64> = fm.iter().map(|(f, _)| (r * f).z).collect();
        let mut best: Option<(f64, usize)> = None;
        for a in 0..=n_frames - w {
            let win = &vert[a..a + w];
            let mean = win.iter().sum::<f64>() / w as f64;
            let var = win.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / w as f64;
            if var.is_finite() && best.is_none_or(|(bv, _)| var < bv) {
                best = Some((var, a));
            }
        }
        if let Some((_, a)) = best {
            let mean = vert[a..a + w].iter().sum::<f64>() / w as f64;
            if mean.abs() < opts.auto_zero_max_n {
                subtract(&mut fm, a, a + w);
            }
        }
    }
    let sign = match opts.reaction_sign {
        ReactionSign::Negate => -1.0,
        ReactionSign::AsIs => 1.0,
        ReactionSign::Auto => {
            let peak = fm
                .iter()
                .map(|(f, _)| (r * f).z)
                .filter(|v| v.is_finite())
                .fold(0.0f64, |a, v| if v.abs() > a.abs() { v } else { a });
            if peak < 0.0 {
                -1.0
            } else {
                1.0
            }
        }
    };
    let mut force = Vec::with_capacity(n_frames);
    let mut cop = Vec::with_capacity(n_frames);
    let mut free_moment = Vec::with_capacity(n_frames);
    let mut loaded = Vec::with_capacity(n_frames);
    for (f, m) in &fm {
        let f_lab = r * f * sign;
        force.push([f_lab.x, f_lab.y, f_lab.z]);
        let is_loaded = f_lab.z > opts.loaded_threshold_n;
        loaded.push(is_loaded);
        if is_loaded && f.z.abs() > 0.0 {
            let x = (z_s * f.x - m.y) / f.z;
            let y = (m.x + z_s * f.y) / f.z;
            let t = m.z - x * f.y + y * f.x;
            let p = sensor + r * Vector3::new(x, y, z_s);
            cop.push([p.x, p.y, p.z]);
            free_moment.push(sign * t * r.column(2).z);
        } else {
            cop.push([f64::NAN; 3]);
            free_moment.push(f64::NAN);
        }
    }
    PlateSeries {
        number: plate.number,
        force,
        cop,
        free_moment,
        loaded,
        sign,
    }
}

/// Maximal runs of `true` as half-open frame ranges `[start, end)`.
pub fn intervals(mask: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &m) in mask.iter().enumerate() {
        match (m, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, mask.len()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testdata::trial;

    /// Analog data of one frame, one sample per channel.
    fn one_frame_analog(vals: &[f64]) -> AnalogData {
        AnalogData {
            rate_hz: 100.0,
            samples_per_frame: 1,
            channels: vals
                .iter()
                .map(|&v| super::super::AnalogChannel {
                    name: String::new(),
                    unit: String::new(),
                    values: vec![v],
                })
                .collect(),
        }
    }

    #[test]
    fn plate_geometry_is_plausible() {
        let t = trial();
        for p in &t.plates {
            // z axis vertical (up or down), surface at z = 0, sensor below
            assert!(
                p.rotation.column(2).z.abs() > 0.999,
                "plate {} tilted",
                p.number
            );
            assert!(p.centre[2].abs() < 1e-6);
            let s = Vector3::from(p.centre) + p.rotation * Vector3::from(p.origin);
            assert!(
                s.z < -0.01 && s.z > -0.1,
                "plate {} sensor at z = {}",
                p.number,
                s.z
            );
            assert!(
                !p.origin_sign_flipped,
                "this Vicon file uses centre→sensor ORIGIN"
            );
        }
        // AMTI 508 × 464 mm
        let p = &t.plates[0];
        let w = (Vector3::from(p.corners[0]) - Vector3::from(p.corners[1])).norm();
        assert!((w - 0.4635).abs() < 1e-3, "width {w}");
    }

    #[test]
    fn peak_vertical_force_and_cop_inside() {
        let t = trial();
        let bw = t.subject.weight_n().unwrap();
        let series = t.plate_series();
        let mut stepped = 0;
        for (p, s) in t.plates.iter().zip(&series) {
            let peak = s.force.iter().map(|f| f[2]).fold(f64::MIN, f64::max);
            let n_loaded = s.loaded.iter().filter(|&&l| l).count();
            if n_loaded > 10 {
                stepped += 1;
                assert!(
                    peak / bw > 1.0 && peak / bw < 1.1,
                    "plate {} peak {} BW",
                    p.number,
                    peak / bw
                );
                for (k, c) in s.cop.iter().enumerate() {
                    if s.loaded[k] {
                        assert!(
                            p.contains(*c, 0.005),
                            "plate {} frame {k} CoP {c:?} outside",
                            p.number
                        );
                        assert!(c[2].abs() < 1e-6);
                    }
                }
            } else {
                assert!(
                    peak.abs() / bw < 0.05,
                    "unloaded plate {} peak {peak} N",
                    p.number
                );
            }
        }
        assert_eq!(stepped, 3);
    }

    /// Found by the fuzzer (`study/examples/fuzz.rs`, target c3d): a float
    /// `FORCE_PLATFORM:USED` of ~1e9 made the plate parser reserve room for that many
    /// plates (a 397 GB allocation, the process aborted) after the lab frame had looped
    /// over them. Now both stop where the file's plate entries do.
    #[test]
    fn absurd_plate_count_is_bounded_by_the_plate_entries() {
        use super::super::{Trial, TrialOptions};
        use crate::trial::c3d::tiny::{f32s, i16s, one_point_one_channel};
        let corners = [
            1.0, 1.0, 0.0, -1.0, 1.0, 0.0, -1.0, -1.0, 0.0, 1.0, -1.0, 0.0f32,
        ];
        for used in [1e9f32, 1e18, f32::MAX] {
            let b = one_point_one_channel(&[
                ("FORCE_PLATFORM", "USED", 4, &[], f32s(&[used])),
                ("FORCE_PLATFORM", "TYPE", 2, &[1], i16s(&[2])),
                ("FORCE_PLATFORM", "CORNERS", 4, &[3, 4, 1], f32s(&corners)),
                (
                    "FORCE_PLATFORM",
                    "ORIGIN",
                    4,
                    &[3, 1],
                    f32s(&[0.0, 0.0, -40.0]),
                ),
                (
                    "FORCE_PLATFORM",
                    "CHANNEL",
                    2,
                    &[6, 1],
                    i16s(&[1, 1, 1, 1, 1, 1]),
                ),
            ]);
            let e = Trial::from_c3d_bytes(&b, "plates.c3d", &TrialOptions::default())
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("plates.c3d") && e.contains("force plate 2") && e.contains("TYPE"),
                "{used}: {e}"
            );
        }
    }

    #[test]
    fn synthetic_type2_and_type4_cop_and_free_moment() {
        // A plate with z down, sensor 40 mm below the surface centre at the lab origin.
        let rot = Matrix3::from_columns(&[
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
        ]);
        // Subject pushes on the plate at lab point (0.1, -0.05, 0) with lab force
        // (10, 20, -700) N on the plate and free moment 3 N·m about lab +z (on plate).
        let p_lab = Vector3::new(0.1, -0.05, 0.0);
        let f_lab = Vector3::new(10.0, 20.0, -700.0);
        let t_lab = Vector3::new(0.0, 0.0, 3.0);
        let sensor = Vector3::new(0.0, 0.0, -0.04);
        let m_lab = (p_lab - sensor).cross(&f_lab) + t_lab;
        let f_p = rot.transpose() * f_lab;
        let m_p = rot.transpose() * m_lab;
        let fm = nalgebra::Vector6::new(f_p.x, f_p.y, f_p.z, m_p.x, m_p.y, m_p.z);
        // Type 4: a calibration matrix with gains and cross-talk; raw = C⁻¹ [F; M].
        let mut c = nalgebra::Matrix6::<f64>::identity() * 2.0;
        c[(0, 1)] = 0.1;
        c[(4, 2)] = -0.02;
        c[(5, 3)] = 0.3;
        let raw = c.try_inverse().unwrap() * fm;
        for plate_type in [2, 4] {
            let vals: Vec<f64> = if plate_type == 2 {
                fm.iter().copied().collect()
            } else {
                raw.iter().copied().collect()
            };
            let plate = ForcePlate {
                number: 1,
                plate_type,
                corners: [
                    [0.2, 0.25, 0.0],
                    [0.2, -0.25, 0.0],
                    [-0.2, -0.25, 0.0],
                    [-0.2, 0.25, 0.0],
                ],
                centre: [0.0; 3],
                rotation: rot,
                origin: [0.0, 0.0, 0.04],
                origin_sign_flipped: false,
                channels: (0..6).collect(),
                channel_scale: vec![1.0; 6],
                cal_matrix: (plate_type == 4).then(|| {
                    let mut m = [[0.0; 6]; 6];
                    for (r, row) in m.iter_mut().enumerate() {
                        for (k, e) in row.iter_mut().enumerate() {
                            *e = c[(r, k)];
                        }
                    }
                    m
                }),
                zero: None,
                kistler_ab: None,
            };
            let analog = one_frame_analog(&vals);
            let s = process_plate(&plate, &analog, 1, &ForcePlateOptions::default());
            assert_eq!(s.sign, -1.0);
            for d in 0..3 {
                assert!((s.force[0][d] + f_lab[d]).abs() < 1e-9, "type {plate_type}");
                assert!(
                    (s.cop[0][d] - p_lab[d]).abs() < 1e-9,
                    "type {plate_type} cop {:?}",
                    s.cop[0]
                );
            }
            // reaction free moment on the subject is −3 N·m about +z
            assert!(
                (s.free_moment[0] + 3.0).abs() < 1e-9,
                "type {plate_type}: {}",
                s.free_moment[0]
            );
            assert!(s.loaded[0]);
        }
    }

    #[test]
    fn synthetic_type3_kistler() {
        // Kistler plate, z down, sensors at (±a, ±b), sensor plane 50 mm below the
        // surface: ORIGIN = (a, b, az0) with az0 = −0.05 (surface above, Kistler sign).
        let (a, b, az0) = (0.12, 0.2, -0.05);
        let rot = Matrix3::from_columns(&[
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
        ]);
        // plate-frame force on the plate at surface point (x, y, az0), free moment t
        let (f, x, y, t) = (Vector3::new(15.0, -25.0, 650.0), 0.07, -0.04, 2.0);
        let mx = y * f.z - az0 * f.y;
        let my = az0 * f.x - x * f.z;
        let mz = x * f.y - y * f.x + t;
        let fz = |s: f64, u: f64| f.z / 4.0 + s * mx / (4.0 * b) + u * my / (4.0 * a);
        let vals = [
            f.x / 2.0 - mz / (4.0 * b),
            f.x / 2.0 + mz / (4.0 * b),
            f.y / 2.0 + mz / (4.0 * a),
            f.y / 2.0 - mz / (4.0 * a),
            fz(1.0, -1.0),
            fz(1.0, 1.0),
            fz(-1.0, 1.0),
            fz(-1.0, -1.0),
        ];
        let mut o = Vector3::new(0.0, 0.0, az0);
        let flipped = (rot * o).z > 0.0;
        if flipped {
            o = -o;
        }
        assert!(
            flipped,
            "Kistler az0 < 0 must be read as surface above the sensors"
        );
        let plate = ForcePlate {
            number: 1,
            plate_type: 3,
            corners: [
                [0.2, -0.3, 0.0],
                [-0.2, -0.3, 0.0],
                [-0.2, 0.3, 0.0],
                [0.2, 0.3, 0.0],
            ],
            centre: [0.0; 3],
            rotation: rot,
            origin: [o.x, o.y, o.z],
            origin_sign_flipped: flipped,
            channels: (0..8).collect(),
            channel_scale: vec![1.0; 8],
            cal_matrix: None,
            zero: None,
            kistler_ab: Some((a, b)),
        };
        let analog = one_frame_analog(&vals);
        let s = process_plate(&plate, &analog, 1, &ForcePlateOptions::default());
        // surface point in the lab: centre + R (x, y, 0)
        let p = rot * Vector3::new(x, y, 0.0);
        for d in 0..3 {
            assert!(
                (s.cop[0][d] - p[d]).abs() < 1e-9,
                "cop {:?} vs {p:?}",
                s.cop[0]
            );
            assert!((s.force[0][d] + (rot * f)[d]).abs() < 1e-9);
        }
        // reaction free moment = −t ẑ_plate and ẑ_plate = −ẑ_lab, so +t about lab +z
        assert_eq!(s.sign, -1.0);
        assert!((s.free_moment[0] - t).abs() < 1e-9, "{}", s.free_moment[0]);
    }

    #[test]
    fn origin_with_the_other_sign_is_flipped_and_gives_the_same_result() {
        use super::super::{Trial, TrialOptions};
        use crate::testdata::{bytes, param_data_offset};
        let mut b = bytes().to_vec();
        let off = param_data_offset(&b, "FORCE_PLATFORM", "ORIGIN");
        for k in 0..3 {
            // negate the ORIGIN vector of plate 1 (three f32)
            let i = off + 4 * k;
            let v = -f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
            b[i..i + 4].copy_from_slice(&v.to_le_bytes());
        }
        let t = Trial::from_c3d_bytes(&b, "flipped.c3d", &TrialOptions::default()).unwrap();
        assert!(t.plates[0].origin_sign_flipped);
        assert!(!t.plates[1].origin_sign_flipped);
        let (a, o) = (trial().plate_series(), t.plate_series());
        for f in 0..t.n_frames {
            for d in 0..3 {
                let (x, y) = (a[0].cop[f][d], o[0].cop[f][d]);
                assert!(x.is_nan() && y.is_nan() || (x - y).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn intervals_of_mask() {
        assert_eq!(
            intervals(&[false, true, true, false, true]),
            vec![(1, 3), (4, 5)]
        );
        assert!(intervals(&[false, false]).is_empty());
    }
}
