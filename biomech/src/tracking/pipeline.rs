//! Simulate, then track: a trial's reference kinematics drive virtual IMUs at a
//! (possibly perturbed) placement, the tracker turns their signals back into the model's
//! coordinates with the *nominal* placement, and the result goes through the same trunk
//! model and 5 Hz zero-phase filter as the marker-based reference, ready for the
//! dynamics ([`crate::assemble::TrialData::solve`]).

use std::time::Instant;

use crate::assemble::TrialData;
use crate::imu::{self, Configuration, I2sError, ImuSignals, Placement, SensorNoise};
use crate::model::trunk::{TrunkModel, TrunkPitch, TrunkSource};
use crate::numeric::spline::TrajectorySpline;
use crate::tracking::{self, TrackHealth, TrackerSettings};
use crate::{Error, Result};

/// The IMU side of a job: placement configuration, sample rate, sensor errors, tracker.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuSetup {
    pub config: Configuration,
    /// Sample rate, Hz; `None` = the trial's marker rate.
    pub rate_hz: Option<f64>,
    pub noise: SensorNoise,
    pub tracker: TrackerSettings,
    /// Put a sensor on the HAT when the trial measures the trunk (else the trunk model).
    pub trunk_sensor: bool,
    /// How the trunk follows when no sensor is on it (the IK's trunk settings).
    pub trunk: TrunkModel,
    pub trunk_smoothing_s: f64,
    pub trunk_pitch: TrunkPitch,
    pub trunk_counter_rotation: [f64; 3],
    pub trunk_balance_band: f64,
    pub trunk_balance_sagittal: bool,
    /// The downstream low-pass, Hz.
    pub filter_cutoff_hz: f64,
}

impl ImuSetup {
    /// Defaults on the trunk and filter settings of an IK.
    pub fn new(config: Configuration, ik: &crate::ik::IkSettings) -> Self {
        ImuSetup {
            config,
            rate_hz: None,
            noise: SensorNoise::xsens_mti1(),
            tracker: TrackerSettings::default(),
            trunk_sensor: true,
            trunk: ik.trunk,
            trunk_smoothing_s: ik.trunk_smoothing_s,
            trunk_pitch: ik.trunk_pitch,
            trunk_counter_rotation: ik.trunk_counter_rotation,
            trunk_balance_band: ik.trunk_balance_band,
            trunk_balance_sagittal: ik.trunk_balance_sagittal,
            filter_cutoff_hz: ik.filter_cutoff_hz,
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
    let imu_rate = setup.rate_hz.unwrap_or(rate);
    let t0 = Instant::now();
    let signals = imu::simulate(
        model,
        &data.reference.ik.q_filtered,
        rate,
        &actual,
        imu_rate,
        &setup.noise,
        seed,
    )?;
    let simulate_s = t0.elapsed().as_secs_f64();
    let trunk_sensor = mounts.iter().any(|m| m.segment == imu::Segment::Trunk);
    let (q, health, track_s, samples) =
        track_to_frames(data, &nominal, &signals, trunk_sensor, setup)?;
    let n_frames = data.reference.ik.q_filtered.len();
    debug_assert_eq!(q.len(), n_frames);
    let (mut q, trunk) = (
        q,
        if trunk_sensor {
            TrunkSource::Measured
        } else {
            TrunkSource::Upright
        },
    );
    let mut trunk = trunk;
    if !trunk_sensor && !health.diverged {
        let resolved = setup
            .trunk
            .resolve(false)
            .map_err(|e| Error::Input(e.to_string()))?;
        if matches!(resolved, TrunkSource::Upright | TrunkSource::Balanced) {
            crate::model::trunk::apply_upright(
                model,
                &mut q,
                rate,
                setup.trunk_smoothing_s,
                setup.trunk_pitch,
                setup.trunk_counter_rotation,
            )
            .map_err(|e| Error::Input(format!("tracked trunk: {e}")))?;
        }
        trunk = resolved;
    }
    let mut q_filtered = crate::ik::filter_coords(&q, setup.filter_cutoff_hz, rate)
        .map_err(|e| Error::Input(e.to_string()))?;
    if trunk == TrunkSource::Balanced && !health.diverged {
        crate::dynamics::balance::balance_trunk(
            &data.dynamics_model,
            &mut q_filtered,
            Some(&mut q),
            rate,
            setup.trunk_balance_band,
            setup.trunk_balance_sagittal,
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
    Ok((q, track.health, track_s, samples))
}
