//! Virtual IMUs (thesis §3.1.3, §4.1.1 substudy 3): one sensor per tracked segment,
//! placed on the segment surface, with sensor-to-segment (I2S) errors, and their
//! gyroscope, accelerometer and magnetometer signals from the splined reference
//! kinematics.
//!
//! # Placement
//! Every mount has a **bone axis** (a point `c` and a unit direction `u` in the body
//! frame), a **surface normal** `n ⟂ u` and a radius `ρ`. The nominal sensor sits at
//! `p₀ = c + ρ n`, with its axes (columns of the sensor-to-body rotation `R₀`):
//! `x_s = u` (the segment axis), `z_s = n` (the surface normal, outwards),
//! `y_s = z_s × x_s`.
//!
//! | segment | `c` | `u` | `n` anterior | `n` lateral | `ρ` |
//! |---|---|---|---|---|---|
//! | pelvis | sacrum (below L5/S1) | pelvis +y (superior) | −x (posterior) | −x | 2 cm |
//! | thigh | mid hip–knee | knee → hip | femur +x ⟂ u | ±z (outwards) ⟂ u | 7 cm |
//! | shank | mid knee–ankle | ankle → knee | tibia +x ⟂ u | ±z ⟂ u | 5 cm |
//! | foot | mid calcn–MTP | calcn → MTP | calcn +y (dorsum) ⟂ u | ±z ⟂ u | 3 cm |
//! | HAT | sternum / T8 | torso +y | +x (sternum) | −x (T8) | 0 |
//!
//! The pelvis sensor is posterior in both configurations; the HAT sensor is at the
//! sternum in the anterior configuration and at T8 in the lateral one. Left mounts
//! mirror the right ones (`z` outwards is −z on the left).
//!
//! # I2S error
//! An error `(θ_seg, θ_lat)` is the rotation `R_u(θ_seg)` about the bone axis line
//! through `c`, which carries the sensor around the limb and turns it with the surface,
//! **followed by** `θ_lat` about the sensor's own surface normal `z_s`, which turns it on
//! the skin without moving it:
//!
//! `p = c + R_u(θ_seg) (p₀ − c)`, `R = R_u(θ_seg) · R₀ · R_z(θ_lat)`
//!
//! (`R` maps sensor coordinates to body coordinates). For a lateral right-thigh sensor
//! (`x_s` = superior, `z_s` = +z lateral, `y_s` = posterior), `θ_lat = 90°` maps the sensor
//! axes to `x_s` = posterior, `y_s` = inferior, `z_s` = lateral (tested).
//!
//! # Signals (eq. 2.28–2.30)
//! With `R_SW = R_BW R` the sensor's world orientation, `ω_B` the body's world angular
//! velocity and `a_p` the world acceleration of the sensor point (both from
//! [`crate::model::motion`], i.e. analytic derivatives of the cubic splines of the
//! coordinates), `g = (0, 0, −9.81) m/s²` and `m` the unit magnetic field:
//!
//! `y_ω = R_SWᵀ ω_B + b_ω + e_ω`, `y_a = R_SWᵀ (a_p − g) + b_a + e_a`,
//! `y_m = R_SWᵀ m + e_m`.
//!
//! The field `m = (cos I, 0, −sin I)` points north along lab +x with inclination
//! `I = 64°` (central Europe), in units of its own magnitude, as Xsens normalises it.
//!
//! # Sensor errors
//! White noise of density `N` sampled at `f_s` has the standard deviation `N √(f_s/2)`
//! per sample. The bias of each axis is a constant drawn once, `N(0, σ_b²)`, plus a
//! random walk of `σ_b / √(100 s)` per √s (it reaches `σ_b` after 100 s). Defaults
//! ([`SensorNoise::xsens_mti1`]) from the Xsens MTi 1-series datasheet as quoted in
//! Bieda et al., Transactions on Aerospace Research 2023 (table "Characteristics of IMU
//! Xsens MTI-1 sensors"): gyroscope noise density 0.007 °/s/√Hz and bias instability
//! 10 °/h; accelerometer noise density 120 µg/√Hz and bias instability 0.03 mg. The
//! magnetometer noise (0.5 % of the field per sample) is our assumption, not a datasheet
//! figure. Every draw comes from a ChaCha8 stream seeded by the job's seed and the
//! sensor's index, so adding a sensor leaves the others' noise unchanged.

use nalgebra::{Unit, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::model::Model;
use crate::numeric::spline::TrajectorySpline;
use crate::{Error, Result};

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.81;
/// Inclination of the simulated magnetic field, degrees.
pub const MAG_INCLINATION_DEG: f64 = 64.0;

/// Gravity in the world frame (z up).
pub fn gravity() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -GRAVITY)
}

/// The unit magnetic field in the world frame.
pub fn magnetic_field() -> Vector3<f64> {
    let i = MAG_INCLINATION_DEG.to_radians();
    Vector3::new(i.cos(), 0.0, -i.sin())
}

/// Where the leg sensors sit on the limb.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Configuration {
    Anterior,
    Lateral,
}

impl Configuration {
    pub fn name(self) -> &'static str {
        match self {
            Configuration::Anterior => "anterior",
            Configuration::Lateral => "lateral",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "anterior" => Some(Configuration::Anterior),
            "lateral" => Some(Configuration::Lateral),
            _ => None,
        }
    }
}

/// The segment a sensor is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Segment {
    Pelvis,
    Thigh,
    Shank,
    Foot,
    Trunk,
}

impl Segment {
    pub fn name(self) -> &'static str {
        match self {
            Segment::Pelvis => "pelvis",
            Segment::Thigh => "thigh",
            Segment::Shank => "shank",
            Segment::Foot => "foot",
            Segment::Trunk => "trunk",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        [
            Segment::Pelvis,
            Segment::Thigh,
            Segment::Shank,
            Segment::Foot,
            Segment::Trunk,
        ]
        .into_iter()
        .find(|g| g.name() == s)
    }

    /// Bone-to-surface radius, m (thesis §4.1.1).
    pub fn radius_m(self) -> f64 {
        match self {
            Segment::Pelvis => 0.02,
            Segment::Thigh => 0.07,
            Segment::Shank => 0.05,
            Segment::Foot => 0.03,
            Segment::Trunk => 0.0,
        }
    }
}

/// A sensor-to-segment error, rad.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct I2sError {
    /// About the bone's long axis (moves the sensor around the limb).
    pub theta_seg: f64,
    /// About the sensor's surface normal (turns it on the skin).
    pub theta_lat: f64,
}

impl I2sError {
    pub fn from_degrees(seg: f64, lat: f64) -> Self {
        I2sError {
            theta_seg: seg.to_radians(),
            theta_lat: lat.to_radians(),
        }
    }
}

/// Where a sensor may go on one segment: its bone axis, surface normal and radius.
#[derive(Debug, Clone, PartialEq)]
pub struct Mount {
    /// `pelvis`, `thigh_r`, `shank_l`, `trunk`, …
    pub name: String,
    pub segment: Segment,
    /// 0 right, 1 left; `None` for pelvis and trunk.
    pub side: Option<usize>,
    pub body: usize,
    /// A point of the bone axis, body frame.
    pub axis_point: Vector3<f64>,
    /// The bone's long axis, body frame.
    pub axis: Unit<Vector3<f64>>,
    /// The outward surface normal at the nominal place, ⟂ `axis`.
    pub normal: Unit<Vector3<f64>>,
    pub radius: f64,
}

/// A sensor's pose on its body.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    pub name: String,
    pub body: usize,
    /// Sensor origin in the body frame, m.
    pub pos: Vector3<f64>,
    /// Sensor → body rotation.
    pub rot: UnitQuaternion<f64>,
}

impl Mount {
    /// The nominal sensor → body rotation `R₀` (module doc).
    pub fn nominal_rotation(&self) -> UnitQuaternion<f64> {
        let x = self.axis.into_inner();
        let z = self.normal.into_inner();
        let y = z.cross(&x);
        let m = nalgebra::Matrix3::from_columns(&[x, y, z]);
        UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m))
    }

    /// The placement with I2S error `e` (module doc).
    pub fn placement(&self, e: I2sError) -> Placement {
        let rs = UnitQuaternion::from_axis_angle(&self.axis, e.theta_seg);
        let p0 = self.axis_point + self.normal.into_inner() * self.radius;
        let rl = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), e.theta_lat);
        Placement {
            name: self.name.clone(),
            body: self.body,
            pos: self.axis_point + rs * (p0 - self.axis_point),
            rot: rs * self.nominal_rotation() * rl,
        }
    }
}

/// The unit component of `v` orthogonal to `u`.
fn orthogonal(v: Vector3<f64>, u: &Vector3<f64>, what: &str) -> Result<Unit<Vector3<f64>>> {
    let w = v - u * u.dot(&v);
    Unit::try_new(w, 1e-6).ok_or_else(|| {
        Error::Input(format!(
            "IMU mount {what}: normal parallel to the bone axis"
        ))
    })
}

/// Sacrum point below the lumbar joint, as a fraction of it in the pelvis frame
/// (MyoLeg's L5/S1 at (−0.1007, 0.0815, 0) m): 4.5 cm posterior and 4.5 cm inferior of
/// L5/S1 at MyoLeg's size, scaled with the pelvis.
const SACRUM_FROM_LUMBAR: [f64; 2] = [-0.045, -0.045];
/// Sternum and T8 in the torso frame (origin at L5/S1), m at MyoLeg's pelvis size.
const STERNUM: [f64; 2] = [0.10, 0.30];
const T8: [f64; 2] = [-0.09, 0.28];

/// The mounts of the lower-body set (pelvis, thighs, shanks, feet; plus the HAT when
/// `trunk`) in configuration `config`, on `model` (scaled to the subject).
pub fn mounts(model: &Model, config: Configuration, trunk: bool) -> Result<Vec<Mount>> {
    let id = |n: &str| model.body_id(n).map_err(|e| Error::Input(e.to_string()));
    let pelvis = id("pelvis")?;
    let hat = id(crate::model::HAT)?;
    let lumbar = model.bodies[hat].pos;
    // Pelvis scale: the scaled lumbar joint height over MyoLeg's.
    let k = (lumbar.y / crate::model::LUMBAR_IN_PELVIS[1]).abs();
    let mut out = vec![Mount {
        name: "pelvis".into(),
        segment: Segment::Pelvis,
        side: None,
        body: pelvis,
        axis_point: lumbar + Vector3::new(SACRUM_FROM_LUMBAR[0], SACRUM_FROM_LUMBAR[1], 0.0) * k,
        axis: Vector3::y_axis(),
        normal: -Vector3::x_axis(),
        radius: Segment::Pelvis.radius_m(),
    }];
    for (side, s) in ["r", "l"].into_iter().enumerate() {
        let out_z = if side == 0 { 1.0 } else { -1.0 };
        let lateral = Vector3::new(0.0, 0.0, out_z);
        let chain = [
            (Segment::Thigh, format!("femur_{s}"), format!("tibia_{s}")),
            (Segment::Shank, format!("tibia_{s}"), format!("talus_{s}")),
            (Segment::Foot, format!("calcn_{s}"), format!("toes_{s}")),
        ];
        for (seg, body, child) in chain {
            let b = id(&body)?;
            let c = id(&child)?;
            // The child's origin in this body's frame at zero joint values.
            let end = model.bodies[c].pos;
            let (proximal, distal) = match seg {
                Segment::Foot => (end, Vector3::zeros()),
                _ => (Vector3::zeros(), end),
            };
            let axis = Unit::try_new(proximal - distal, 1e-6)
                .ok_or_else(|| Error::Input(format!("IMU mount {body}: zero-length bone axis")))?;
            let front = match seg {
                Segment::Foot => Vector3::y(),
                _ => Vector3::x(),
            };
            let n = match config {
                Configuration::Anterior => front,
                Configuration::Lateral => lateral,
            };
            let name = format!("{}_{s}", seg.name());
            out.push(Mount {
                normal: orthogonal(n, &axis, &name)?,
                name,
                segment: seg,
                side: Some(side),
                body: b,
                axis_point: 0.5 * (proximal + distal),
                axis,
                radius: seg.radius_m(),
            });
        }
    }
    if trunk {
        let (p, n) = match config {
            Configuration::Anterior => (STERNUM, Vector3::x_axis()),
            Configuration::Lateral => (T8, -Vector3::x_axis()),
        };
        out.push(Mount {
            name: "trunk".into(),
            segment: Segment::Trunk,
            side: None,
            body: hat,
            axis_point: Vector3::new(p[0], p[1], 0.0) * k,
            axis: Vector3::y_axis(),
            normal: n,
            radius: Segment::Trunk.radius_m(),
        });
    }
    Ok(out)
}

/// Sensor error model of one sensor kind.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AxisNoise {
    /// White-noise density, unit/√Hz.
    pub density: f64,
    /// Bias instability: the constant bias' standard deviation, unit.
    pub bias_sd: f64,
    /// Bias random walk, unit/√s.
    pub bias_walk: f64,
}

impl AxisNoise {
    pub const NONE: AxisNoise = AxisNoise {
        density: 0.0,
        bias_sd: 0.0,
        bias_walk: 0.0,
    };

    /// Standard deviation per sample at `rate_hz`.
    pub fn sample_sd(&self, rate_hz: f64) -> f64 {
        self.density * (0.5 * rate_hz).sqrt()
    }

    /// The datasheet model: density and bias instability; the walk reaches the
    /// instability after 100 s.
    pub fn datasheet(density: f64, bias_sd: f64) -> Self {
        AxisNoise {
            density,
            bias_sd,
            bias_walk: bias_sd / 10.0,
        }
    }
}

/// Sensor errors of an IMU (module doc).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorNoise {
    /// rad/s.
    pub gyro: AxisNoise,
    /// m/s².
    pub acc: AxisNoise,
    /// White noise of the unit field per sample (no bias).
    pub mag_sd: f64,
}

impl SensorNoise {
    /// No errors at all.
    pub const NONE: SensorNoise = SensorNoise {
        gyro: AxisNoise::NONE,
        acc: AxisNoise::NONE,
        mag_sd: 0.0,
    };

    /// Xsens MTi 1-series (module doc).
    pub fn xsens_mti1() -> Self {
        let g0 = 9.80665;
        SensorNoise {
            gyro: AxisNoise::datasheet(0.007f64.to_radians(), (10.0f64 / 3600.0).to_radians()),
            acc: AxisNoise::datasheet(120e-6 * g0, 0.03e-3 * g0),
            mag_sd: 0.005,
        }
    }

    /// Every part scaled by `k` (0 = none).
    pub fn scaled(&self, k: f64) -> Self {
        let s = |a: AxisNoise| AxisNoise {
            density: a.density * k,
            bias_sd: a.bias_sd * k,
            bias_walk: a.bias_walk * k,
        };
        SensorNoise {
            gyro: s(self.gyro),
            acc: s(self.acc),
            mag_sd: self.mag_sd * k,
        }
    }
}

/// The signals of a set of sensors, one row per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuSignals {
    pub rate_hz: f64,
    /// Sensor names, in the order of the series.
    pub names: Vec<String>,
    /// Per sensor, per sample: rad/s.
    pub gyro: Vec<Vec<[f64; 3]>>,
    /// Per sensor, per sample: m/s² (specific force, gravity included).
    pub acc: Vec<Vec<[f64; 3]>>,
    /// Per sensor, per sample: the field in units of its magnitude.
    pub mag: Vec<Vec<[f64; 3]>>,
}

impl ImuSignals {
    pub fn n_samples(&self) -> usize {
        self.gyro.first().map_or(0, Vec::len)
    }
}

/// Sample times of a trial of `n_frames` at `marker_rate_hz` resampled at `rate_hz`:
/// `k / rate_hz` over the trial's span.
pub fn sample_times(n_frames: usize, marker_rate_hz: f64, rate_hz: f64) -> Vec<f64> {
    if n_frames == 0 {
        return Vec::new();
    }
    let span = (n_frames - 1) as f64 / marker_rate_hz;
    let n = (span * rate_hz + 1e-9).floor() as usize + 1;
    (0..n).map(|k| k as f64 / rate_hz).collect()
}

/// Noise-free signals of the sensors `placements` at time `t` of `spline`.
pub fn ideal_sample(
    model: &Model,
    spline: &TrajectorySpline,
    placements: &[Placement],
    t: f64,
) -> Vec<[[f64; 3]; 3]> {
    let s = spline.state_at(t);
    let poses = model.forward(&s.q);
    let motion = model.motion(&poses, &s.q, &s.qd, &s.qdd, None);
    let g = gravity();
    let m = magnetic_field();
    placements
        .iter()
        .map(|pl| {
            let h = &poses.body[pl.body];
            let rsw = h.rotation * pl.rot;
            let p = h.translation.vector + h.rotation * pl.pos;
            let w = rsw.inverse() * motion[pl.body].omega;
            let a = rsw.inverse() * (motion[pl.body].point_acceleration(&p) - g);
            let b = rsw.inverse() * m;
            [[w.x, w.y, w.z], [a.x, a.y, a.z], [b.x, b.y, b.z]]
        })
        .collect()
}

/// Signals of `placements` on the coordinates `q` (per frame at `marker_rate_hz`,
/// splined), sampled at `rate_hz`, with the errors `noise` drawn from `seed`.
pub fn simulate(
    model: &Model,
    q: &[Vec<f64>],
    marker_rate_hz: f64,
    placements: &[Placement],
    rate_hz: f64,
    noise: &SensorNoise,
    seed: u64,
) -> Result<ImuSignals> {
    if q.len() < 4 {
        return Err(Error::Input(format!(
            "IMU simulation needs ≥ 4 frames of kinematics, got {}",
            q.len()
        )));
    }
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(Error::setting(
            "imu_rate_hz",
            rate_hz,
            "must be a positive rate",
        ));
    }
    if let Some((f, k)) = q
        .iter()
        .enumerate()
        .find_map(|(f, r)| r.iter().position(|v| !v.is_finite()).map(|k| (f, k)))
    {
        return Err(Error::Input(format!(
            "IMU simulation: coordinate {} is not finite at frame {f}",
            model.coords.get(k).map_or("?", |c| c.name.as_str())
        )));
    }
    let spline = TrajectorySpline::new(q, marker_rate_hz);
    let times = sample_times(q.len(), marker_rate_hz, rate_hz);
    let ns = placements.len();
    let mut out = ImuSignals {
        rate_hz,
        names: placements.iter().map(|p| p.name.clone()).collect(),
        gyro: vec![Vec::with_capacity(times.len()); ns],
        acc: vec![Vec::with_capacity(times.len()); ns],
        mag: vec![Vec::with_capacity(times.len()); ns],
    };
    for &t in &times {
        for (i, s) in ideal_sample(model, &spline, placements, t)
            .into_iter()
            .enumerate()
        {
            out.gyro[i].push(s[0]);
            out.acc[i].push(s[1]);
            out.mag[i].push(s[2]);
        }
    }
    let dt = 1.0 / rate_hz;
    for i in 0..ns {
        let mut rng = ChaCha8Rng::seed_from_u64(sensor_seed(seed, i));
        add_axis_noise(&mut out.gyro[i], &noise.gyro, rate_hz, dt, &mut rng);
        add_axis_noise(&mut out.acc[i], &noise.acc, rate_hz, dt, &mut rng);
        let sd = noise.mag_sd;
        for v in &mut out.mag[i] {
            for x in v.iter_mut() {
                *x += sd * normal(&mut rng);
            }
        }
    }
    Ok(out)
}

/// The noise stream of sensor `i` of a job with seed `seed`.
pub fn sensor_seed(seed: u64, i: usize) -> u64 {
    use crate::numeric::{mix64, GOLDEN_GAMMA};
    mix64(seed ^ (i as u64 + 1).wrapping_mul(GOLDEN_GAMMA))
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

fn add_axis_noise(
    series: &mut [[f64; 3]],
    n: &AxisNoise,
    rate_hz: f64,
    dt: f64,
    rng: &mut ChaCha8Rng,
) {
    let sd = n.sample_sd(rate_hz);
    let mut bias = [0.0; 3];
    for b in &mut bias {
        *b = n.bias_sd * normal(rng);
    }
    let walk = n.bias_walk * dt.sqrt();
    for v in series.iter_mut() {
        for k in 0..3 {
            v[k] += bias[k] + sd * normal(rng);
            bias[k] += walk * normal(rng);
        }
    }
}

#[cfg(test)]
mod tests;
