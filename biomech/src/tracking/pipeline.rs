//! Simulate, then track: a trial's reference kinematics drive virtual IMUs at a
//! (possibly perturbed) placement, the tracker turns their signals back into the model's
//! coordinates with the *nominal* placement, and the result goes through the same trunk
//! model and 5 Hz zero-phase filter as the marker-based reference, ready for the
//! dynamics ([`crate::assemble::TrialData::solve`]).

use std::time::Instant;

use crate::assemble::TrialData;
use crate::imu::{self, Configuration, I2sError, ImuSignals, Placement, SensorNoise};
use crate::model::trunk::TrunkSource;
use crate::numeric::spline::TrajectorySpline;
use crate::tracking::{self, TrackHealth, TrackerSettings};
use crate::{Error, Result};

/// The IMU side of a job: placement configuration, sample rate, sensor errors, tracker.
#[derive(Debug, Clone)]
pub struct ImuSetup {
    pub config: Configuration,
    /// Sample rate, Hz; `None` = [`default_imu_rate`] of the trial's marker rate.
    pub rate_hz: Option<f64>,
    pub noise: SensorNoise,
    pub tracker: TrackerSettings,
    /// Put a sensor on the HAT when the trial measures the trunk (else the trunk model).
    pub trunk_sensor: bool,
    /// The reference's IK settings: how the trunk follows when no sensor is on it, and the
    /// downstream low-pass (`filter_cutoff_hz`), as for the marker-based kinematics.
    pub ik: crate::ik::IkSettings,
    /// Put the tracker's ground where the reference's feet stand
    /// ([`reference_ground_height`]) instead of `tracker.ground_height_m`: the floor
    /// calibration of a real IMU setup, here taken from the reference so that the
    /// comparison with it measures the tracking and not the marker model's sole height.
    pub ground_from_reference: bool,
    /// Low-pass of the reference IK before it drives the virtual sensors, Hz
    /// ([`SOURCE_CUTOFF_HZ`]); 0 = the filtered reference itself. A cut-off above
    /// `filter_cutoff_hz` lets the downstream filter of the track reproduce the
    /// reference's own filtering instead of low-passing twice (module doc of
    /// [`crate::tracking`]: what each choice measured). Refused at or above half the
    /// marker rate ([`source_cutoff`]).
    pub source_cutoff_hz: f64,
    /// The dynamics' contact model (the balanced trunk's stance frames).
    pub contact: crate::dynamics::contact::ContactSettings,
}

/// Default of [`ImuSetup::source_cutoff_hz`], Hz: the sensors see the motion up to 8 Hz,
/// the track is low-passed at 5 Hz like the reference, so the tracked kinematics are
/// filtered once, not twice.
pub const SOURCE_CUTOFF_HZ: f64 = 8.0;

/// The lowest IMU rate by default, Hz ([`default_imu_rate`]).
pub const MIN_IMU_RATE_HZ: f64 = 200.0;

/// The IMU rate when none is stated: the marker rate times the smallest whole number that
/// reaches [`MIN_IMU_RATE_HZ`] (every marker frame is a sample). At 100 Hz the tracker's
/// constant-acceleration step of 10 ms follows the sensors' 5–8 Hz content too coarsely:
/// on the thesis' walk 1 the worst joint RMSE was 1.46° against 0.96° at 200 Hz (module
/// doc of [`crate::tracking`]).
pub fn default_imu_rate(marker_rate_hz: f64) -> f64 {
    if !marker_rate_hz.is_finite() || marker_rate_hz <= 0.0 || marker_rate_hz >= MIN_IMU_RATE_HZ {
        return marker_rate_hz;
    }
    marker_rate_hz * (MIN_IMU_RATE_HZ / marker_rate_hz - 1e-9).ceil()
}

impl ImuSetup {
    /// The IMU sample rate on a trial of this marker rate: `rate_hz`, or
    /// [`default_imu_rate`].
    pub fn rate_at(&self, marker_rate_hz: f64) -> f64 {
        self.rate_hz
            .unwrap_or_else(|| default_imu_rate(marker_rate_hz))
    }

    /// Defaults on the trunk and filter settings of an IK.
    pub fn new(config: Configuration, ik: &crate::ik::IkSettings) -> Self {
        ImuSetup {
            config,
            rate_hz: None,
            noise: SensorNoise::xsens_mti1(),
            tracker: TrackerSettings::default(),
            trunk_sensor: true,
            ik: ik.clone(),
            source_cutoff_hz: SOURCE_CUTOFF_HZ,
            ground_from_reference: true,
            contact: Default::default(),
        }
    }
}

/// A tracked trial at the marker frames.
#[derive(Debug, Clone)]
pub struct Tracked {
    /// Sensor names (placement order).
    pub sensors: Vec<String>,
    /// The placements the signals were simulated with.
    pub true_placements: Vec<Placement>,
    /// Tracked coordinates per marker frame (trunk model applied), unfiltered.
    pub q: Vec<Vec<f64>>,
    /// The same after the downstream low-pass: the dynamics' input.
    pub q_filtered: Vec<Vec<f64>>,
    pub health: TrackHealth,
    /// How the HAT moved: its sensor, or the trunk model.
    pub trunk: TrunkSource,
    /// IMU samples tracked, and the seconds the simulation and the tracking took.
    pub samples: usize,
    pub simulate_s: f64,
    pub track_s: f64,
}

/// The sensor mounts a trial gets: the lower-body seven, plus the HAT when the trial's
/// trunk is measured and `setup.trunk_sensor`.
pub fn trial_mounts(data: &TrialData, setup: &ImuSetup) -> Result<Vec<imu::Mount>> {
    let trunk = setup.trunk_sensor && data.reference.ik.trunk.is_measured();
    imu::mounts(&data.reference.model, setup.config, trunk)
}

/// Simulates the trial's IMUs with `errors` (mount name → error; the others exact),
/// tracks them with the nominal placement, applies the trunk model when no sensor is on
/// the HAT, and filters. `seed` draws every sensor error.
pub fn simulate_and_track(
    data: &TrialData,
    setup: &ImuSetup,
    errors: &[(String, I2sError)],
    seed: u64,
) -> Result<Tracked> {
    let model = &data.reference.model;
    let rate = data.trial.marker_rate_hz;
    let mounts = trial_mounts(data, setup)?;
    for (name, _) in errors {
        if !mounts.iter().any(|m| &m.name == name) {
            return Err(Error::Input(format!(
                "I2S error on sensor `{name}`, which this trial's set does not have (it has {})",
                mounts
                    .iter()
                    .map(|m| m.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    }
    let nominal: Vec<Placement> = mounts
        .iter()
        .map(|m| m.placement(I2sError::default()))
        .collect();
    let actual: Vec<Placement> = mounts
        .iter()
        .map(|m| {
            let e = errors
                .iter()
                .find(|(n, _)| n == &m.name)
                .map(|(_, e)| *e)
                .unwrap_or_default();
            m.placement(e)
        })
        .collect();
    let imu_rate = setup.rate_at(rate);
    let mut setup = setup.clone();
    if setup.ground_from_reference {
        if let Some(h) = reference_ground_height(data)? {
            setup.tracker.ground_height_m = h;
        }
    }
    let setup = &setup;
    let t0 = Instant::now();
    let source = sensor_source(data, setup)?;
    let signals = imu::simulate(model, &source, rate, &actual, imu_rate, &setup.noise, seed)?;
    let simulate_s = t0.elapsed().as_secs_f64();
    let trunk_sensor = mounts.iter().any(|m| m.segment == imu::Segment::Trunk);
    let (q, health, track_s, samples) =
        track_to_frames(data, &nominal, &signals, trunk_sensor, setup)?;
    let n_frames = data.reference.ik.q_filtered.len();
    debug_assert_eq!(q.len(), n_frames);
    let mut q = q;
    let ik = &setup.ik;
    let trunk = if trunk_sensor {
        TrunkSource::Measured
    } else {
        ik.trunk
            .resolve(false)
            .map_err(|e| Error::Input(e.to_string()))?
    };
    if !health.diverged && matches!(trunk, TrunkSource::Upright | TrunkSource::Balanced) {
        crate::model::trunk::apply_upright(
            model,
            &mut q,
            rate,
            ik.trunk_smoothing_s,
            ik.trunk_pitch,
            ik.trunk_counter_rotation,
        )
        .map_err(|e| Error::Input(format!("tracked trunk: {e}")))?;
    }
    let mut q_filtered = crate::ik::filter_coords(&q, ik.filter_cutoff_hz, rate)
        .map_err(|e| Error::Input(e.to_string()))?;
    if trunk == TrunkSource::Balanced && !health.diverged {
        crate::dynamics::balance::balance_trunk(
            &data.dynamics_model,
            &mut q_filtered,
            Some(&mut q),
            rate,
            ik.trunk_balance_band,
            ik.trunk_balance_sagittal,
            &setup.contact,
        )
        .map_err(|e| Error::Input(format!("tracked trunk: balanced: {e}")))?;
    }
    Ok(Tracked {
        sensors: mounts.iter().map(|m| m.name.clone()).collect(),
        true_placements: actual,
        q,
        q_filtered,
        health,
        trunk,
        samples,
        simulate_s,
        track_s,
    })
}

/// The median height of the feet's contact centroid (heel, 1st and 5th metatarsal
/// heads, [`tracking::foot_points`]) over the reference frames where it moves slower
/// than 0.1 m/s, both feet pooled; `None` without such frames.
pub fn reference_ground_height(data: &TrialData) -> Result<Option<f64>> {
    let model = &data.reference.model;
    let q = &data.reference.ik.q_filtered;
    let rate = data.trial.marker_rate_hz;
    if q.len() < 4 {
        return Ok(None);
    }
    let spline = TrajectorySpline::new(q, rate);
    let mut feet = Vec::with_capacity(2);
    for (s, body) in ["calcn_r", "calcn_l"].into_iter().enumerate() {
        let b = model
            .body_id(body)
            .map_err(|e| Error::Input(e.to_string()))?;
        feet.push((b, tracking::foot_centre(model, s)?));
    }
    let mut h = Vec::new();
    for f in 0..q.len() {
        let st = spline.state(f);
        let poses = model.forward(&st.q);
        let m = model.motion(&poses, &st.q, &st.qd, &st.qdd, None);
        for &(b, c) in &feet {
            let p = model.point_world(&poses, b, &c);
            if m[b].point_velocity(&p).norm() < 0.1 {
                h.push(p.z);
            }
        }
    }
    if h.is_empty() {
        return Ok(None);
    }
    h.sort_by(f64::total_cmp);
    Ok(Some(h[h.len() / 2]))
}

/// The kinematics that drive the virtual sensors: the reference IK low-passed at
/// `setup.source_cutoff_hz` (below Nyquist), or the filtered reference when the cut-off
/// is not above the downstream one.
pub fn sensor_source(data: &TrialData, setup: &ImuSetup) -> Result<Vec<Vec<f64>>> {
    let rate = data.trial.marker_rate_hz;
    let ik = &data.reference.ik;
    let cutoff = source_cutoff(setup, rate)?;
    if cutoff == 0.0 {
        return Ok(ik.q_filtered.clone());
    }
    crate::ik::filter_coords(&ik.q, cutoff, rate).map_err(|e| Error::Input(e.to_string()))
}

/// The low-pass of the raw IK that drives the sensors at this marker rate, Hz: the
/// setting when it lies above the downstream filter, else 0 (the filtered reference
/// itself). A setting above the downstream filter that is not below half the marker rate
/// is refused, naming the setting and the rate: no such low-pass exists.
pub fn source_cutoff(setup: &ImuSetup, marker_rate_hz: f64) -> Result<f64> {
    let c = setup.source_cutoff_hz;
    if c <= setup.ik.filter_cutoff_hz {
        return Ok(0.0);
    }
    if c >= 0.5 * marker_rate_hz {
        return Err(Error::setting(
            "imu_source_cutoff_hz",
            c,
            format!(
                "must lie below half the trial's marker rate ({marker_rate_hz} Hz); set it \
                 lower, or 0 to drive the sensors with the filtered reference"
            ),
        ));
    }
    Ok(c)
}

/// Tracks and brings the result to the marker frames (a cubic spline when the IMU rate
/// differs).
fn track_to_frames(
    data: &TrialData,
    nominal: &[Placement],
    signals: &ImuSignals,
    trunk_sensor: bool,
    setup: &ImuSetup,
) -> Result<(Vec<Vec<f64>>, TrackHealth, f64, usize)> {
    let model = &data.reference.model;
    let nq = model.nq();
    let mut locked = vec![false; nq];
    if !trunk_sensor {
        for c in ["lumbar_extension", "lumbar_bending", "lumbar_rotation"] {
            if let Ok(k) = model.coord_id(c) {
                locked[k] = true;
            }
        }
    }
    let fixed = vec![0.0; nq];
    let t0 = Instant::now();
    let track = tracking::track(model, nominal, signals, &locked, &fixed, &setup.tracker)?;
    let track_s = t0.elapsed().as_secs_f64();
    let rate = data.trial.marker_rate_hz;
    let n_frames = data.reference.ik.q_filtered.len();
    let samples = track.q.len();
    let q = if (signals.rate_hz - rate).abs() < 1e-9 && samples == n_frames {
        track.q
    } else {
        let spline = TrajectorySpline::new(&track.q, signals.rate_hz);
        let span = (samples - 1) as f64 / signals.rate_hz;
        (0..n_frames)
            .map(|f| spline.state_at((f as f64 / rate).min(span)).q)
            .collect()
    };
    let mut q = q;
    align_horizontal(data, &mut q);
    Ok((q, track.health, track_s, samples))
}

/// Puts the track's horizontal origin where the reference's is: the pelvis' mean
/// horizontal position over the trial is unobservable from inertial sensors, and the
/// floor is flat, so a constant horizontal shift changes nothing in the tracked motion —
/// but the arms that their markers move ([`TrialData::arms`]) hang in the lab, and a
/// body a metre away from them would carry their loads as absurd moments.
pub fn align_horizontal(data: &TrialData, q: &mut [Vec<f64>]) {
    let model = &data.reference.model;
    let reference = &data.reference.ik.q_filtered;
    if q.is_empty() || q.len() != reference.len() {
        return;
    }
    for c in ["pelvis_tx", "pelvis_ty"] {
        if let Ok(k) = model.coord_id(c) {
            let d = reference
                .iter()
                .zip(q.iter())
                .map(|(r, t)| r[k] - t[k])
                .sum::<f64>()
                / q.len() as f64;
            for row in q.iter_mut() {
                row[k] += d;
            }
        }
    }
}
