//! IMU tracking (thesis §2.3.2, §3.1.4): the model's generalized coordinates from the
//! signals of virtual (or real) IMUs, tracked with the *nominal* sensor placement.
//!
//! # Design: an EKF over the generalized coordinates (issue option b)
//! The state is `x = (q, q̇, q̈)` of the tracked coordinates (all of the model's but the
//! lumbar ones when nothing measures the trunk). The joints hold **by construction**:
//! 3-DoF hips, the knee hinge with its coupled translations and rotations, and the ankle
//! and subtalar hinges about their non-orthogonal axes are the model's own joints, so the
//! connection constraints (eq. 2.31) and the two-axis ankle (eq. 3.6–3.9: `e_2axes = 0`
//! identically) need no virtual measurements. Chosen over the Quattracker's per-IMU
//! states because nothing can come apart (but the soft knee length below), the state is
//! 3·18 to 3·29 numbers instead of 16 per IMU plus constraint rows, and the output
//! already is what the dynamics need.
//!
//! **Soft joints** (`joints`, default `soft` with 0.1 rad): the thesis' hinge
//! constraints (eq. 2.2) were virtual measurements with noise, so a misplaced sensor
//! bent its own joint a little instead of the whole chain. Here every knee gets two
//! extra hinges (ab/adduction and axial rotation, tibia x and y) and every ankle complex
//! one (the common normal of the ankle and subtalar axes), each measured as 0 with that
//! standard deviation. The output is the model's own joints fitted to the tracked
//! segments (`project`, default on; [`project`]), as the thesis' AMS fitted its model to
//! the Quattracker's segments; dropping the extra DoFs instead (`project = false`) hands
//! a sensor's whole inconsistency to the proximal chain. Measured on the bundled walk
//! with a 10° θ_lat on an anterior shank sensor (a frontal tilt the knee hinge cannot
//! take): rigid joints put 11° into knee flexion and spread the rest up to the
//! contralateral hip; soft joints keep knee flexion within 3° (tests in `tests.rs`).
//! `unconstrained` leaves the extra DoFs free (thesis §4.2.4).
//!
//! **Soft knee positions** (`knee_position_sd_m`, default 0.01 m): the thesis' segment
//! connection constraint (eq. 2.31) is a virtual measurement *with noise*, so in its
//! Quattracker a segment could part from its neighbour a little. Here each knee gets one
//! slide along the tibia's long axis (its rest frame's y, at the knee centre, acting
//! before the knee's own joints), measured as 0 with that standard deviation; the output
//! is projected onto the model's joints, so the slide never reaches the dynamics. Without
//! it a lateral shank sensor's θ_lat (about its surface normal, nearly the knee axis)
//! could not stay in the shank: in stance the tibia turns about the planted foot, so its
//! turn changes the knee's height over the stance, and with it the pelvis', whose correct
//! sensor sees that; the tibia then followed its sensor by a quarter and the rest went
//! into femur and foot. Measured with the `tracking_variants` example (`KNEE_SD=0,0.01`;
//! seed 11, 10° on the right shank sensor, mean change of knee flexion against the
//! error-free track; the thesis' walks with their subject; the sensors' source and rate
//! below):
//!
//! | walk | lateral θ_lat: knee, ankle (exact → 1 cm) | anterior θ_lat: knee | θ_seg: knee (lat / ant) |
//! |---|---|---|---|
//! | bundled | −4.66 → −8.14°, −7.64 → −6.90° | 0.15 → 0.78° | −0.79° / −0.60° |
//! | thesis walk 1 | −5.43 → −6.96°, −8.93 → −8.67° | 1.20 → 2.16° | 0.30° / 0.28° |
//! | thesis walk 2 | −5.56 → −7.05°, −8.28 → −8.16° | 1.47 → 2.32° | 0.62° / 0.59° |
//! | thesis walk 3 | −6.22 → −8.68°, −7.98 → −7.58° | 1.68 → 2.37° | 0.52° / 0.52° |
//!
//! The slack was chosen with the source and rate below. With the sensors on the filtered
//! reference at 100 Hz, 2 mm had been the largest slack that kept the anterior case
//! below 3° on all four walks (1 cm gave 3.0–3.3° there, the anterior sensor's frontal
//! tilt pitching the whole lower leg); with the 8 Hz source at 200 Hz, 2 mm gave only
//! −7.24° on the bundled walk, 5 mm −7.88°, 8 mm −8.07°, 12 mm −8.19°, with the anterior
//! case at most 2.4° on every walk. Slides across the knee (the femur's x) do nothing
//! (−4.4°); all three axes at 1 cm give −9.2° at twice the cost; slides at the ankle
//! instead do nothing (−4.6°, the foot is the planted end). Cost: one coordinate per
//! knee (3 states).
//!
//! **The sensors' source and rate** (`ImuSetup::source_cutoff_hz`, default 8 Hz; the IMU
//! rate by default the marker rate times the smallest whole number reaching 200 Hz,
//! [`pipeline::default_imu_rate`]). The marker-based reference is the raw IK low-passed
//! at 5 Hz, and the track is low-passed at 5 Hz as well. Driving the sensors by the
//! filtered reference would low-pass the track twice: error-free, the GRF/GRM of the
//! track then missed the marker-based prediction by δr up to .13 (bundled Mx), nearly
//! all of it the second filter. The sensors see the raw IK low-passed at 8 Hz instead
//! (the motion up to 8 Hz; above, marker noise), and the track is filtered once. At
//! 100 Hz the tracker's 10 ms constant-acceleration step follows that content too
//! coarsely (thesis walk 1: worst joint RMSE 1.46° against 0.96° at 200 Hz, Mx δr .053
//! against .034). Error-free, with `coordinator check-tracking` (seed 1, anterior; the
//! README has both configurations):
//!
//! | sensors' source, IMU rate | bundled: worst DoF, δr Fy, Mx | walk 1 | walk 2 | walk 3 |
//! |---|---|---|---|---|
//! | filtered reference, 100 Hz (before) | 0.57°, .068, .130 | 1.08°, .053, .105 | 0.81°, .045, .080 | 0.87°, .037, .075 |
//! | 8 Hz, 100 Hz | 0.84°, .026, .059 | 1.46°, .038, .053 | 0.80°, .017, .033 | 1.12°, .035, .037 |
//! | 8 Hz, 200 Hz (2 mm knees) | 0.68°, .018, .024 | 0.96°, .025, .034 | 0.70°, .015, .013 | 0.88°, .023, .016 |
//! | 12 Hz, 200 Hz (2 mm knees) | 0.75°, .015, .023 | 0.93°, .014, .018 | 0.85°, .011, .015 | 1.35°, .016, .014 |
//! | 8 Hz, 200 Hz, 1 cm knees (defaults) | 0.71°, .019, .027 | 0.89°, .026, .032 | 0.76°, .017, .012 | 0.85°, .022, .015 |
//!
//! (An earlier build measured 15 Hz on walk 3 with a worst RMSE of 6.9°; at 200 Hz 15 Hz
//! still gives 3–4° of hip rotation, 10 Hz 1.9° on walks 2 and 3.) The worst DoF is hip
//! rotation everywhere: a mean offset of about 1° of the thigh's heading.
//!
//! **Per second, not per sample**: the measurement standard deviations and
//! `contact_min_samples` are stated at [`TUNED_RATE_HZ`] = 100 Hz and scaled to the IMU
//! rate (variances × rate / 100 Hz), so information per second and the shortest rest in
//! seconds do not change with the rate (test `the_tracker_is_tuned_per_second_not_per_sample`).
//!
//! **Process model**: per coordinate a constant-acceleration model with white jerk,
//! `F = [[1, T, T²/2], [0, 1, T], [0, 0, 1]]` and
//! `Q = σ_j² [[T⁵/20, T⁴/8, T³/6], [T⁴/8, T³/3, T²/2], [T³/6, T²/2, T]]`
//! (σ_j = 100 rad/s³/√Hz for rotations, 20 m/s³/√Hz for the pelvis translations),
//! block-diagonal, applied to `P` by row and column operations (no dense `F P Fᵀ`).
//!
//! **Measurements** per sensor (eq. 2.28–2.30) through the forward kinematics and
//! [`crate::model::motion`]: gyroscope `R_SWᵀ ω`, accelerometer `R_SWᵀ (a_p − g)`, and
//! the magnetometer as heading only: the normalised field turned into the world by the
//! predicted orientation must point along the field's horizontal direction (eq. 2.30).
//! Jacobians, all analytic (`Evaluator::sensor_rows`), from the spatial velocities and
//! accelerations along the chain (`Twists`): `∂y_ω/∂q̇ = R_SWᵀ J_ω`, `∂y_a/∂q̈ = R_SWᵀ
//! J_p`, and `∂/∂q`, `∂y_a/∂q̇` through the Lie-bracket derivatives of the joint twists,
//! coupled joints through their polynomial's derivatives (one pass over the joints per
//! sample, where forward differences took a kinematics pass per coordinate).
//! Sensors are processed one block at a time (gyroscope, accelerometer and heading, 7
//! rows), each touching only the columns of the coordinates on its chain, all linearised
//! at the predicted state (`r ← r − H (x − x̄)`, so the blocks equal one joint update).
//! The innovation statistics per row kind come from the Cholesky-whitened innovations,
//! so the heading's is the one it would have as a block of its own after the other six.
//!
//! **Measurement noise** (`gyro_sd` 0.2 rad/s, `acc_sd` 0.3 m/s², `heading_sd` 0.1
//! rad) is far above the MTi-1's own on purpose. The tracker assumes the nominal
//! placement, and an I2S error of a few degrees turns gravity by g·sin θ ≈ 1 m/s², the
//! heading by θ ≈ 0.1 rad and an angular rate of 1–3 rad/s by 0.1–0.3 rad/s on that
//! sensor. A filter that states 0.005 rad/s, 0.05 m/s² and 0.02 rad (the first defaults)
//! is overconfident by 20–50× there: it bends the root to reconcile the sensors, and it
//! lets the stance foot slide sideways at v·sin θ rather than doubt a misplaced thigh
//! sensor's rates. Measured on the bundled walk (`coordinator run`):
//!
//! | tracker | MC ±6° (30): pelvis rot / list / tilt RMS | r Fz | diverged | systematic findings |
//! |---|---|---|---|---|
//! | first defaults | 9.4° / 4.9° / 3.7° (up to 37°) | .82 | 3 | – |
//! | acc 0.3, heading 0.1, 2 passes | 3.9° / 3.0° / 0.9° | .98 | 0 | 10 of 26 |
//! | … gyro 0.2, contact 0.02 m/s and 2 cm | 3.1° / 2.8° / 0.7° | .985 | 0 | 12 of 26 |
//! | … soft joints 0.1 rad, projected | | | | 21 of 26 |
//! | … rest below 1.5 rad/s, rolling foot held loosely, ranges 2° wide (the defaults; "Foot contact") | | .994 (all 100) | 0 | 22 of 26 |
//!
//! ("systematic findings": of the 26 cells of thesis tables 4.7/4.8 the I2S issue names,
//! those where the dominant angle, θ_seg or θ_lat, is the thesis'; a 201-job grid with 6°
//! steps, the last row the full 1,352-job study, where one of the 22 is a tie.)
//! Error-free, every hip, knee, ankle and subtalar DoF stays under 0.6° on the bundled
//! walk and the thesis' three (worst 0.59°; "Foot contact"), and the GRF follows the
//! marker-based prediction better than with the first defaults (bundled r Fz .993
//! against .992, My .982 against .973). A one-step Huber down-weighting of outlying rows
//! was measured too: it helps the overconfident filter (r Fz .82 → .92) but does nothing
//! at these deviations, so it is not kept.
//!
//! **Foot contact** (thesis §4.1.2): while the foot's own sensor says it rests
//! (`‖y_ω‖ < contact_gyro_max` = 1.5 rad/s and `|‖y_a‖ − g| < contact_acc_max` = 2 m/s²
//! for at least 4 samples in a row), a point of the foot gets zero-velocity and
//! ground-height (sd 2 cm, `z = ground_height_m`) virtual measurements. Which point:
//! `contact_points` = `centre` (default: the centroid of heel, 1st and 5th metatarsal
//! heads) or `heel_and_metatarsals` (the thesis' three points). The three points fought
//! the reference: in the bundled walk's marker-based kinematics the detected stance
//! feet are 1–2 cm off flat and move at 2–14 cm/s, and holding all three still and on
//! the floor cost up to 2.9° of hip rotation on the thesis' walk 3; the centroid keeps
//! every DoF under 1° there.
//!
//! *How firmly*: the zero-velocity rows' sd is `contact_velocity_sd + contact_lever_m·‖y_ω‖`
//! (0.02 m/s + 0.2 m × the foot sensor's rate). A resting foot still rolls: over the heel
//! after heel strike, over the metatarsal heads before toe-off, and the centroid, 8–9 cm
//! from either, then moves at ω·ℓ. Holding it still at every rate below the threshold
//! made the track turn the leg about its long axis to keep it there: with a flat 0.02 m/s
//! and a 1 rad/s threshold hip rotation was off by a constant 0.4–1.06° on the four
//! walks, the worst DoF everywhere, and it stayed with the sensor noise off. In the
//! rest samples the reference's feet move (`contact_slip` example: noise-free sensors on
//! the sensors' source): with the 1 rad/s threshold at 3–5 cm/s rms at the centroid and
//! 2–3 cm/s at the slowest of the three points, with 1.5 rad/s at 3–7 and 2.4–4.4 cm/s
//! over 12–70 % more samples, so no single point is still either.
//! With the rate-dependent sd the foot is held as firmly as before when it is flat (ω
//! ≈ 0: 0.02 m/s; a misplaced thigh sensor must not let a flat stance foot slide, see
//! below) and loosely while it rolls (1 rad/s: 0.22 m/s), which also allows the more
//! liberal rest threshold the thesis credits for its robustness (1.5 rad/s; 2 and 3
//! rad/s measured worse). Error-free, MTi-1 noise, seed 1, the four walks × two
//! configurations (`coordinator check-tracking`), worst joint RMSE and the largest δr of
//! Fy / Mx / Mz against the marker-based prediction:
//!
//! | rest threshold, lever, range margin | worst DoF | δr Fy / Mx / Mz |
//! |---|---|---|
//! | 1 rad/s, 0, 0 (before) | 1.06° | .026 / .032 / .029 |
//! | 1 rad/s, 0.1 m, 2° | 0.67° | .026 / .028 / .033 |
//! | 1.5 rad/s, 0.1 m, 2° | 0.96° | .018 / .028 / .027 |
//! | 1.5 rad/s, 0.2 m, 2° (the defaults) | 0.59° | .017 / .022 / .019 |
//! | 1.5 rad/s, 0.3 m, 2° | 0.56° | .017 / .021 / .019 |
//! | 2 rad/s, 0.2 m, 2° | 0.61° | .017 / .035 / .029 |
//! | 3 rad/s, 0.2 m, 2° | 1.86° | .020 / .051 / .038 |
//!
//! Over seeds 1–8 the defaults' worst DoF is 0.50–0.63° and δr Mz at most .030.
//!
//! With the first, tight gyroscope noise a loose hold (0.2 m/s, 5 cm) had measured
//! better against the marker-based prediction, but against a misplaced thigh sensor it
//! let the stance foot slide sideways by 0.1–0.2 m/s, which the dynamics' contact model
//! (full strength below 0.1 m/s) turns into a lost push-off (`i2s_probe` example, 12°
//! θ_seg on the right thigh). A moving foot is kept off the floor (`floor`): a point the
//! prediction puts under it gets the height row alone. Without it, 30 of 100 Monte Carlo
//! ±12° tracks of the thesis' walk 1 (few resting samples) sank a foot 5 cm under the
//! floor in a tenth of the samples and counted as diverged; with it none.
//!
//! **Range limits** (eq. 2.3): after every update the coordinates are clamped to the
//! model's ranges, the rotational ones widened by `range_margin_deg` (2°). The
//! marker-based IK holds the ranges exactly, but the motion the sensors see is low-passed
//! (as a real one is smooth), and where the IK sat on a bound the filter overshoots it:
//! the thesis' walks reach 20.3–21.2° of subtalar angle against the ±20° range. Clamped
//! at 20°, the foot's sensor was followed by turning the whole leg, and the left hip
//! rotation of walks 1 and 2 (lateral) was off by −1.0° and −1.06°; with the 2° margin
//! by −0.7° and −0.65° (before the contact change above; 1° of margin gave −0.77°).
//!
//! **Initialisation**: TRIAD (gravity from the accelerometer, north from the
//! magnetometer) gives each sensor's orientation at the first sample; a Gauss–Newton
//! fit of the tracked rotations to those orientations (four starting headings) gives
//! `q₀`; rates zero. The pelvis' horizontal position is unobservable and starts at the
//! origin (nothing downstream depends on it: the floor is flat and the moments are
//! taken in the ankle-projected frame); its height puts the lowest contact point on the
//! ground. In mid-stride the first sample's accelerometers include the motion, so the
//! start is off by degrees; a whole-body tilt and heading error then decays slowly
//! (noise-free on the bundled walk about 1° of pelvis heading remains after one pass);
//! `passes = 2` (the default) restarts from the smoothed first state and halves it.
//!
//! **Smoothing**: an optional Rauch–Tung–Striebel backward pass over the stored
//! predictions (offline data allows it; the thesis' forward EKF did not use it). On the
//! bundled walk it brings the worst joint RMSE from 2.0° to 0.7°.
//!
//! **Health**: innovation statistics (mean normalised innovation squared per row kind),
//! divergence (a non-finite state, the covariance' trace above a bound, a contact point
//! more than 5 cm below the floor in more than a tenth of the samples) and the samples
//! affected, returned as data; nothing panics on bad signals.

// Index loops over the state's blocks read better than iterator chains here.
#![allow(clippy::needless_range_loop)]

pub mod pipeline;
pub mod project;

use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};

use crate::imu::{gravity, magnetic_field, ImuSignals, Placement, GRAVITY};
use crate::model::motion::{poly_eval2, BodyMotion};
use crate::model::{JointDrive, JointKind, Model, Poses};
use crate::numeric::wrap_angle as wrap;
use crate::{Error, Result};

/// With `floor`, how far a moving foot's point may sink under the floor, m. Measured
/// on the thesis' walk 1 (Monte Carlo ±12°, 100 samples): with 0.01 m, 8 tracks still
/// put a foot 5 cm under the floor in a tenth of the samples (none with 0; 30 without
/// the floor rows), while error-free the worst joint RMSE there is 0.97° against 1.09°.
pub const FLOOR_MARGIN_M: f64 = 0.0;

/// The sample rate the tracker's per-sample figures are stated for, Hz: the measurement
/// standard deviations (`gyro_sd`, `acc_sd`, `heading_sd`, the contact and soft-joint
/// rows) and `contact_min_samples`. At another rate the variances are scaled by
/// rate / this and the sample count by the same ratio, so the information per second and
/// the shortest rest in seconds stay what they were tuned to. Without this, the same
/// bundled walk resampled to 300 Hz tracked with a worst joint RMSE of 8.4° (0.6° at its
/// own 100 Hz): three times the updates per second pinned the feet three times as hard.
pub const TUNED_RATE_HZ: f64 = 100.0;

/// The measurement rows' variances per sample at the IMU rate: the settings' standard
/// deviations squared and scaled by rate / [`TUNED_RATE_HZ`], once per track.
struct RowVariances {
    /// Gyroscope (3), accelerometer (3) and heading rows of a sensor block.
    sensor: [f64; 7],
    contact_height: f64,
    /// The soft joints' extra hinges and the knee slides.
    soft_hinge: f64,
    knee_slide: f64,
    /// rate / [`TUNED_RATE_HZ`], and the zero-velocity rows' sd terms
    /// ([`RowVariances::contact_velocity`]).
    per_sample: f64,
    contact_velocity_sd: f64,
    contact_lever_m: f64,
}

impl RowVariances {
    fn new(settings: &TrackerSettings, rate_hz: f64) -> Self {
        let per_sample = rate_hz / TUNED_RATE_HZ;
        let v = |sd: f64| sd.powi(2) * per_sample;
        let (g, a, h) = (
            v(settings.gyro_sd),
            v(settings.acc_sd),
            v(settings.heading_sd),
        );
        RowVariances {
            sensor: [g, g, g, a, a, a, h],
            contact_height: v(settings.contact_height_sd),
            soft_hinge: match settings.joints {
                JointModel::Soft { sd_rad } => v(sd_rad),
                _ => 0.0,
            },
            knee_slide: v(settings.knee_position_sd_m),
            per_sample,
            contact_velocity_sd: settings.contact_velocity_sd,
            contact_lever_m: settings.contact_lever_m,
        }
    }

    /// A zero-velocity row's variance while the foot's sensor turns at `rate` rad/s: sd
    /// `contact_velocity_sd + contact_lever_m·rate` (a rolling foot moves the held point
    /// at ω·ℓ; module doc).
    fn contact_velocity(&self, rate: f64) -> f64 {
        (self.contact_velocity_sd + self.contact_lever_m * rate).powi(2) * self.per_sample
    }
}

/// Tracker settings (module doc).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerSettings {
    /// Run the Rauch–Tung–Striebel backward pass.
    pub smoother: bool,
    /// Forward–backward passes with the smoother (2: restart from the first's smoothed
    /// initial state).
    pub passes: usize,
    /// White-jerk density of rotational coordinates, rad/s³/√Hz.
    pub jerk_rotation: f64,
    /// White-jerk density of the pelvis translations, m/s³/√Hz.
    pub jerk_translation: f64,
    /// Measurement standard deviations per sample at [`TUNED_RATE_HZ`] (scaled to the IMU
    /// rate): gyroscope rad/s, accelerometer m/s², heading rad.
    pub gyro_sd: f64,
    pub acc_sd: f64,
    pub heading_sd: f64,
    /// Contact detection on the foot sensor; `contact_min_samples` is counted at
    /// [`TUNED_RATE_HZ`] (scaled to the IMU rate).
    pub contact_gyro_max: f64,
    pub contact_acc_max: f64,
    pub contact_min_samples: usize,
    /// Contact virtual measurements: velocity sd (m/s), height sd (m), ground height (m).
    pub contact_velocity_sd: f64,
    pub contact_height_sd: f64,
    /// Lever of the held point about the foot's rolling axis, m: the zero-velocity rows'
    /// sd is `contact_velocity_sd + contact_lever_m·‖ω‖` with the foot sensor's rate ω
    /// (module doc). 0: the same sd at every rate below `contact_gyro_max`.
    pub contact_lever_m: f64,
    pub ground_height_m: f64,
    /// The knees and ankles: rigid hinges, soft (3 DoF with the extra ones held near 0),
    /// or unconstrained (3 free DoF, thesis §4.2.4).
    pub joints: JointModel,
    /// Which foot points get the contact measurements.
    pub contact_points: ContactPoints,
    /// Clamp coordinates to the model's ranges (eq. 2.3).
    pub range_limits: bool,
    /// How far a rotational coordinate may pass its range before it is clamped, degrees
    /// (module doc).
    pub range_margin_deg: f64,
    /// Keep a moving foot off the floor: a point the prediction puts under it gets a
    /// height measurement (as a resting foot's, without the velocity rows).
    pub floor: bool,
    /// Soft or unconstrained joints: fit the model's own joints to the tracked segment
    /// poses ([`project`]) instead of dropping the extra DoFs.
    pub project: bool,
    /// Soft knee *positions* (the thesis' connection constraint, eq. 2.31, as a virtual
    /// measurement with noise): with soft joints every knee also gets a slide along the
    /// tibia, measured as 0 with this standard deviation, m (module doc). 0: the tibia
    /// hangs exactly on the femur (no slide).
    pub knee_position_sd_m: f64,
}

/// How the knees and ankles constrain the track.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointModel {
    /// The model's hinges, exactly.
    Rigid,
    /// Every joint 3-DoF, the extra DoFs measured as 0 with this standard deviation, rad.
    Soft { sd_rad: f64 },
    /// Every joint 3-DoF and free.
    Unconstrained,
}

/// The points of a foot in contact that are held still and on the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactPoints {
    /// Heel, 1st and 5th metatarsal heads (the thesis' three points).
    HeelAndMetatarsals,
    /// Their centroid only: holds the foot's place, leaves its orientation to the
    /// sensors.
    Centre,
}

impl Default for TrackerSettings {
    fn default() -> Self {
        TrackerSettings {
            smoother: true,
            passes: 2,
            jerk_rotation: 100.0,
            jerk_translation: 20.0,
            gyro_sd: 0.2,
            acc_sd: 0.3,
            heading_sd: 0.1,
            contact_gyro_max: 1.5,
            contact_acc_max: 2.0,
            contact_min_samples: 4,
            contact_velocity_sd: 0.02,
            contact_height_sd: 0.02,
            contact_lever_m: 0.2,
            ground_height_m: 0.0,
            joints: JointModel::Soft { sd_rad: 0.1 },
            contact_points: ContactPoints::Centre,
            range_limits: true,
            range_margin_deg: 2.0,
            project: true,
            floor: true,
            knee_position_sd_m: 0.01,
        }
    }
}

impl TrackerSettings {
    /// Checks every field; the error names it.
    pub fn validate(&self) -> Result<()> {
        let pos = [
            ("tracker.jerk_rotation", self.jerk_rotation),
            ("tracker.jerk_translation", self.jerk_translation),
            ("tracker.gyro_sd", self.gyro_sd),
            ("tracker.acc_sd", self.acc_sd),
            ("tracker.heading_sd", self.heading_sd),
            ("tracker.contact_gyro_max", self.contact_gyro_max),
            ("tracker.contact_acc_max", self.contact_acc_max),
            ("tracker.contact_velocity_sd", self.contact_velocity_sd),
            ("tracker.contact_height_sd", self.contact_height_sd),
        ];
        for (f, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::setting(f, v, "must be a positive number"));
            }
        }
        let m = self.range_margin_deg;
        if !(m.is_finite() && (0.0..=30.0).contains(&m)) {
            return Err(Error::setting(
                "tracker.range_margin_deg",
                m,
                "must be 0 … 30 degrees",
            ));
        }
        let l = self.contact_lever_m;
        if !(l.is_finite() && l >= 0.0) {
            return Err(Error::setting(
                "tracker.contact_lever_m",
                l,
                "must be 0 or a positive number of metres",
            ));
        }
        if !self.ground_height_m.is_finite() {
            return Err(Error::setting(
                "tracker.ground_height_m",
                self.ground_height_m,
                "must be finite",
            ));
        }
        let sd = self.knee_position_sd_m;
        if !(sd.is_finite() && sd >= 0.0) {
            return Err(Error::setting(
                "tracker.knee_position_sd_m",
                sd,
                "must be 0 (knees exact) or a positive number of metres",
            ));
        }
        if let JointModel::Soft { sd_rad } = self.joints {
            if !(sd_rad.is_finite() && sd_rad > 0.0) {
                return Err(Error::setting(
                    "tracker.joints.soft.sd_rad",
                    sd_rad,
                    "must be a positive number of radians",
                ));
            }
        }
        if self.passes == 0 || self.passes > 8 {
            return Err(Error::setting(
                "tracker.passes",
                self.passes,
                "must be 1 … 8",
            ));
        }
        if self.contact_min_samples == 0 {
            return Err(Error::setting(
                "tracker.contact_min_samples",
                0,
                "must be at least 1",
            ));
        }
        Ok(())
    }
}

/// How a track went: innovation statistics and divergence, per sample where it matters.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackHealth {
    /// Mean normalised innovation squared per row (≈ 1 for a consistent filter, ≪ 1 when
    /// the stated measurement noise exceeds the real one): gyroscope and accelerometer
    /// rows, heading rows, contact rows.
    pub nis_inertial: f64,
    pub nis_heading: f64,
    pub nis_contact: f64,
    /// The track is unusable (the reason says why).
    pub diverged: bool,
    pub reason: Option<String>,
    /// Samples with a non-finite state or a covariance blow-up.
    pub diverged_samples: Vec<usize>,
    /// Samples where a contact point is more than 5 cm below the floor.
    pub below_floor_samples: Vec<usize>,
    /// Samples detected in contact, per foot (right, left).
    pub contact_samples: [usize; 2],
}

/// A tracked trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// All model coordinates per sample (locked ones at their fixed values).
    pub q: Vec<Vec<f64>>,
    pub health: TrackHealth,
    /// Contact flags per foot per sample.
    pub contact: [Vec<bool>; 2],
}

/// The three contact points of foot `s` (heel, 1st and 5th metatarsal heads) in the
/// calcn frame, on the sole plane, scaled with the foot.
pub fn foot_points(model: &Model, s: usize) -> Result<[Vector3<f64>; 3]> {
    let k =
        crate::dynamics::contact::foot_scale(model, s).map_err(|e| Error::Input(e.to_string()))?;
    let m = if s == 0 { 1.0 } else { -1.0 };
    let p = |x: f64, z: f64| {
        crate::model::sole_point(model, s, Vector3::new(x * k, 0.0, z * k * m))
            .map_err(|e| Error::Input(e.to_string()))
    };
    // MyoLeg's calcn frame: heel at x ≈ 0, MTP at x = 0.1788; medial −z on the right.
    Ok([p(0.01, 0.005)?, p(0.17, -0.025)?, p(0.155, 0.045)?])
}

/// The point `contact_points = centre` holds: the centroid of foot `s`'s
/// [`foot_points`], in the calcn frame.
pub fn foot_centre(model: &Model, s: usize) -> Result<Vector3<f64>> {
    let p = foot_points(model, s)?;
    Ok((p[0] + p[1] + p[2]) / 3.0)
}

/// The shortest rest, in samples at `rate_hz`: `contact_min_samples` at
/// [`TUNED_RATE_HZ`], scaled.
pub fn contact_min_samples_at(settings: &TrackerSettings, rate_hz: f64) -> usize {
    ((settings.contact_min_samples as f64 * rate_hz / TUNED_RATE_HZ).round() as usize).max(1)
}

/// Contact flags of one foot from its sensor sampled at `rate_hz` (module doc).
pub fn detect_contact(
    gyro: &[[f64; 3]],
    acc: &[[f64; 3]],
    rate_hz: f64,
    settings: &TrackerSettings,
) -> Vec<bool> {
    let min_samples = contact_min_samples_at(settings, rate_hz);
    let raw: Vec<bool> = gyro
        .iter()
        .zip(acc)
        .map(|(w, a)| {
            let wn = Vector3::from(*w).norm();
            let an = Vector3::from(*a).norm();
            wn < settings.contact_gyro_max && (an - GRAVITY).abs() < settings.contact_acc_max
        })
        .collect();
    let mut out = vec![false; raw.len()];
    let mut i = 0;
    while i < raw.len() {
        if raw[i] {
            let mut j = i;
            while j < raw.len() && raw[j] {
                j += 1;
            }
            if j - i >= min_samples {
                out[i..j].iter_mut().for_each(|v| *v = true);
            }
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// What the measurement model predicts at one state.
struct Prediction {
    /// Per sensor: gyro, acc, and the heading of the measured field turned into the world.
    gyro: Vec<Vector3<f64>>,
    acc: Vec<Vector3<f64>>,
    heading: Vec<f64>,
    /// Per foot, per point: world position and velocity.
    points: [Vec<(Vector3<f64>, Vector3<f64>)>; 2],
}

/// A twist (or its time derivative) in world coordinates, referred to the world origin:
/// angular part `w` and the velocity `v` of the (rigidly attached) point at the origin, so
/// that a point `p` moves with `v + w × p` ([`Twist::at`]). A hinge about the world axis
/// `u` through `c` is `ξ = (u, c × u)`, a slide along `u` is `ξ = (0, u)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Twist {
    w: Vector3<f64>,
    v: Vector3<f64>,
}

impl Twist {
    const ZERO: Twist = Twist {
        w: Vector3::new(0.0, 0.0, 0.0),
        v: Vector3::new(0.0, 0.0, 0.0),
    };

    /// The velocity of the point `p` under this twist.
    fn at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.v + self.w.cross(p)
    }

    /// The Lie bracket `[a, b] = (a_w × b_w, a_w × b_v − b_w × a_v)`: the rate at which
    /// `b` changes when the frame carrying it moves with `a`.
    fn bracket(&self, b: &Twist) -> Twist {
        Twist {
            w: self.w.cross(&b.w),
            v: self.w.cross(&b.v) - b.w.cross(&self.v),
        }
    }
}

impl std::ops::Add for Twist {
    type Output = Twist;
    fn add(self, b: Twist) -> Twist {
        Twist {
            w: self.w + b.w,
            v: self.v + b.v,
        }
    }
}

impl std::ops::Sub for Twist {
    type Output = Twist;
    fn sub(self, b: Twist) -> Twist {
        Twist {
            w: self.w - b.w,
            v: self.v - b.v,
        }
    }
}

impl std::ops::Mul<f64> for Twist {
    type Output = Twist;
    fn mul(self, s: f64) -> Twist {
        Twist {
            w: self.w * s,
            v: self.v * s,
        }
    }
}

/// The spatial motion along the chains at one state, what the analytic Jacobians are
/// made of ([`Evaluator::twists`]). With `ξ_j` the twist of joint `j`, `θ_j` its value,
/// the velocity of the frame after the joints `1 … j` of a chain is
/// `V_j = Σ_{l ≤ j} ξ_l θ̇_l` and its acceleration `A_j = Σ_{l ≤ j} (ξ_l θ̈_l +
/// [V_{l−1}, ξ_l] θ̇_l)` (a joint's twist moves with the frame before it: `ξ̇_l =
/// [V_{l−1}, ξ_l]`). Indexed like the model's joints and bodies; entries off the needed
/// bodies are zero.
struct Twists {
    /// Per joint: `ξ_j`, the velocity `V_{j−1}` of the frame before it and the
    /// acceleration `A_j` of the frame after it.
    xi: Vec<Twist>,
    before: Vec<Twist>,
    acc_after: Vec<Twist>,
    /// Per body: `V` and `A` after its last joint.
    body_v: Vec<Twist>,
    body_a: Vec<Twist>,
    /// Per joint: what drives it (`None` for a fixed joint or off the needed bodies).
    drive: Vec<Option<Drive>>,
}

/// What drives a joint `θ = f(q_c)`: the coordinate `c`, `f′`, `f″`, `f‴` at `q_c`, and
/// `q̇_c`, `q̈_c`; so `θ̇ = f′ q̇_c` and `θ̈ = f″ q̇_c² + f′ q̈_c`.
#[derive(Debug, Clone, Copy)]
struct Drive {
    coord: usize,
    f: [f64; 3],
    qd: f64,
    qdd: f64,
}

impl Drive {
    /// The drive of a joint at `q`, `q̇`, `q̈` (a coupling is a quartic polynomial of its
    /// coordinate); `None` for a fixed joint.
    fn of(drive: &JointDrive, q: &[f64], qd: &[f64], qdd: &[f64]) -> Option<Drive> {
        let (coord, f) = match drive {
            JointDrive::Coordinate(c) => (*c, [1.0, 0.0, 0.0]),
            JointDrive::Coupled { coord, poly } => {
                let x = q[*coord];
                let (_, d, dd) = poly_eval2(poly, x);
                (*coord, [d, dd, 6.0 * poly[3] + 24.0 * poly[4] * x])
            }
            JointDrive::Fixed(_) => return None,
        };
        Some(Drive {
            coord,
            f,
            qd: qd[coord],
            qdd: qdd[coord],
        })
    }
}

/// The measurement model on one model, sensor set and tracked coordinates.
struct Evaluator<'a> {
    model: &'a Model,
    placements: &'a [Placement],
    calcn: [usize; 2],
    points: [Vec<Vector3<f64>>; 2],
    needed: Vec<bool>,
    /// Per sensor: the state coordinates (positions in `idx`) its chain depends on.
    chain: Vec<Vec<usize>>,
    /// Per foot: the same for the calcn.
    foot_chain: [Vec<usize>; 2],
    /// Per model coordinate: its position in `idx` (`None` when locked).
    state_of: Vec<Option<usize>>,
}

impl<'a> Evaluator<'a> {
    fn new(
        model: &'a Model,
        placements: &'a [Placement],
        idx: Vec<usize>,
        which: ContactPoints,
    ) -> Result<Self> {
        let id = |n: &str| model.body_id(n).map_err(|e| Error::Input(e.to_string()));
        let calcn = [id("calcn_r")?, id("calcn_l")?];
        let pick = |s: usize| -> Result<Vec<Vector3<f64>>> {
            Ok(match which {
                ContactPoints::HeelAndMetatarsals => foot_points(model, s)?.to_vec(),
                ContactPoints::Centre => vec![foot_centre(model, s)?],
            })
        };
        let points = [pick(0)?, pick(1)?];
        let mut needed = vec![false; model.bodies.len()];
        let mark = |b: usize, needed: &mut Vec<bool>| {
            let mut c = Some(b);
            while let Some(x) = c {
                needed[x] = true;
                c = model.bodies[x].parent;
            }
        };
        for p in placements {
            mark(p.body, &mut needed);
        }
        for &c in &calcn {
            mark(c, &mut needed);
        }
        let chain_of = |b: usize| -> Vec<usize> {
            let coords: Vec<usize> = model
                .chain_of(b)
                .iter()
                .filter_map(|&j| match &model.joints[j].drive {
                    JointDrive::Coordinate(c) => Some(*c),
                    JointDrive::Coupled { coord, .. } => Some(*coord),
                    JointDrive::Fixed(_) => None,
                })
                .collect();
            idx.iter()
                .enumerate()
                .filter(|(_, c)| coords.contains(c))
                .map(|(i, _)| i)
                .collect()
        };
        let chain = placements.iter().map(|p| chain_of(p.body)).collect();
        let foot_chain = [chain_of(calcn[0]), chain_of(calcn[1])];
        let mut state_of = vec![None; model.nq()];
        for (i, &c) in idx.iter().enumerate() {
            state_of[c] = Some(i);
        }
        Ok(Evaluator {
            model,
            placements,
            calcn,
            points,
            needed,
            chain,
            foot_chain,
            state_of,
        })
    }

    fn kinematics(&self, q: &[f64], qd: &[f64], qdd: &[f64]) -> (Poses, Vec<BodyMotion>) {
        let poses = self.model.forward(q);
        let m = self.model.motion(&poses, q, qd, qdd, Some(&self.needed));
        (poses, m)
    }

    fn predict(&self, poses: &Poses, motion: &[BodyMotion], mag: &[Vector3<f64>]) -> Prediction {
        let g = gravity();
        let ns = self.placements.len();
        let mut out = Prediction {
            gyro: Vec::with_capacity(ns),
            acc: Vec::with_capacity(ns),
            heading: Vec::with_capacity(ns),
            points: [
                Vec::with_capacity(self.points[0].len()),
                Vec::with_capacity(self.points[1].len()),
            ],
        };
        for (i, pl) in self.placements.iter().enumerate() {
            let h = &poses.body[pl.body];
            let rsw = h.rotation * pl.rot;
            let inv = rsw.inverse();
            let p = h.translation.vector + h.rotation * pl.pos;
            out.gyro.push(inv * motion[pl.body].omega);
            out.acc
                .push(inv * (motion[pl.body].point_acceleration(&p) - g));
            let v = rsw * mag[i];
            out.heading.push(v.y.atan2(v.x));
        }
        for f in 0..2 {
            let b = self.calcn[f];
            let h = &poses.body[b];
            for (k, lp) in self.points[f].iter().enumerate() {
                let p = h.translation.vector + h.rotation * lp;
                let _ = k;
                out.points[f].push((p, motion[b].point_velocity(&p)));
            }
        }
        out
    }

    /// The joint twists and the spatial velocities and accelerations along the needed
    /// chains ([`Twists`]) at the poses of `q` with `q̇`, `q̈`.
    fn twists(&self, poses: &Poses, q: &[f64], qd: &[f64], qdd: &[f64]) -> Twists {
        let model = self.model;
        let (nj, nb) = (model.joints.len(), model.bodies.len());
        let mut t = Twists {
            xi: vec![Twist::ZERO; nj],
            before: vec![Twist::ZERO; nj],
            acc_after: vec![Twist::ZERO; nj],
            body_v: vec![Twist::ZERO; nb],
            body_a: vec![Twist::ZERO; nb],
            drive: vec![None; nj],
        };
        for (bi, b) in model.bodies.iter().enumerate() {
            if !self.needed[bi] {
                continue;
            }
            let (mut v, mut a) = match b.parent {
                Some(p) => (t.body_v[p], t.body_a[p]),
                None => (Twist::ZERO, Twist::ZERO),
            };
            for &j in &b.joints {
                let u = poses.joint_axis[j];
                let xi = match model.joints[j].kind {
                    JointKind::Hinge => Twist {
                        w: u,
                        v: poses.joint_anchor[j].cross(&u),
                    },
                    JointKind::Slide => Twist {
                        w: Vector3::zeros(),
                        v: u,
                    },
                };
                let drive = Drive::of(&model.joints[j].drive, q, qd, qdd);
                let (vd, vdd) = drive.map_or((0.0, 0.0), |d| {
                    (d.f[0] * d.qd, d.f[1] * d.qd * d.qd + d.f[0] * d.qdd)
                });
                t.drive[j] = drive;
                t.xi[j] = xi;
                t.before[j] = v;
                a = a + xi * vdd + v.bracket(&xi) * vd;
                v = v + xi * vd;
                t.acc_after[j] = a;
            }
            t.body_v[bi] = v;
            t.body_a[bi] = a;
        }
        t
    }

    /// The rows of sensor `s` (gyroscope 0–2, accelerometer 3–5, heading 6) over the
    /// columns of its chain: `q` of the chain's coordinates, then their `q̇`, then their
    /// `q̈` (the order of the chain's state columns), with `mag` the measured unit field.
    ///
    /// For a joint `k` on the chain (frames before and after it `k−1`, `k`; the body's
    /// `V`, `A`), rotating it carries every later twist along (`∂ξ_j/∂θ_k = [ξ_k, ξ_j]`,
    /// `j > k`), which sums to (Jacobi identity for the acceleration)
    /// - `∂V/∂θ_k = [ξ_k, V − V_k]`,
    /// - `∂A/∂θ_k = [ξ_k, A − A_k] − [[ξ_k, V_{k−1}], V − V_k]`,
    /// - `∂A/∂θ̇_k = [ξ_k, V − V_k − V_{k−1}]`, `∂V/∂θ̇_k = ∂A/∂θ̈_k = ξ_k`,
    ///
    /// and moves the sensor's point `p` by `ξ_k(p)` and turns its frame by `ξ_k,w`
    /// (`∂R_SW/∂θ_k = [ξ_k,w]× R_SW`). A joint `θ = f(q_c)` adds to `q_c`'s columns with
    /// `θ̇ = f′ q̇`, `θ̈ = f″ q̇² + f′ q̈`: `∂/∂q = f′ ∂/∂θ + f″ q̇ ∂/∂θ̇ + (f‴ q̇² +
    /// f″ q̈) ∂/∂θ̈`, `∂/∂q̇ = f′ ∂/∂θ̇ + 2 f″ q̇ ∂/∂θ̈`, `∂/∂q̈ = f′ ∂/∂θ̈`. A change
    /// `(δV, δA, δp)` of the body's motion and the point changes the point's velocity and
    /// acceleration (`v_p = V(p)`, `a_p = A(p) + ω × v_p`) by
    /// `δv_p = δV(p) + ω × δp`, `δa_p = δA(p) + α × δp + δω × v_p + ω × δv_p`, and a turn
    /// `δφ` of the frame changes `R_SWᵀ x` by `R_SWᵀ (x × δφ)` and the world field `b` by
    /// `δφ × b`; so `δy_ω = R_SWᵀ (ω × δφ + δω)`, `δy_a = R_SWᵀ ((a_p − g) × δφ + δa_p)`,
    /// `δheading = (b_x δb_y − b_y δb_x) / (b_x² + b_y²)`.
    fn sensor_rows(
        &self,
        s: usize,
        poses: &Poses,
        tw: &Twists,
        mag: &Vector3<f64>,
    ) -> DMatrix<f64> {
        let pl = &self.placements[s];
        let chain = &self.chain[s];
        let nc = chain.len();
        let h = &poses.body[pl.body];
        let rsw = h.rotation * pl.rot;
        let rt = rsw.inverse().to_rotation_matrix();
        let p = h.translation.vector + h.rotation * pl.pos;
        let (vb, ab) = (tw.body_v[pl.body], tw.body_a[pl.body]);
        let (omega, alpha) = (vb.w, ab.w);
        let vp = vb.at(&p);
        let specific = ab.at(&p) + omega.cross(&vp) - gravity();
        let field = rsw * mag;
        let field_h2 = field.x * field.x + field.y * field.y;
        // δa_p of a change (δV, δA, δp) (doc above).
        let acc_change = |dv: &Twist, da: &Twist, dp: &Vector3<f64>| {
            let dvp = dv.at(&p) + omega.cross(dp);
            da.at(&p) + alpha.cross(dp) + dv.w.cross(&vp) + omega.cross(&dvp)
        };
        let mut out = DMatrix::zeros(7, 3 * nc);
        for &k in self.model.chain_of(pl.body) {
            let Some(Drive {
                coord,
                f: [f1, f2, f3],
                qd: qdc,
                qdd: qddc,
            }) = tw.drive[k]
            else {
                continue;
            };
            let Some(col) = self.state_of[coord].and_then(|i| chain.binary_search(&i).ok()) else {
                continue;
            };
            let (xi, v_before) = (tw.xi[k], tw.before[k]);
            let rest = vb - (v_before + xi * (f1 * qdc));
            let dv_theta = xi.bracket(&rest);
            let da_theta =
                xi.bracket(&(ab - tw.acc_after[k])) - xi.bracket(&v_before).bracket(&rest);
            let da_rate = xi.bracket(&(rest - v_before));
            let xi_p = xi.at(&p);
            // ∂/∂q_c.
            let dv = dv_theta * f1 + xi * (f2 * qdc);
            let da = da_theta * f1 + da_rate * (f2 * qdc) + xi * (f3 * qdc * qdc + f2 * qddc);
            let dp = xi_p * f1;
            let turn = xi.w * f1;
            let gyro = rt * (omega.cross(&turn) + dv.w);
            let acc = rt * (specific.cross(&turn) + acc_change(&dv, &da, &dp));
            let db = turn.cross(&field);
            let heading = (field.x * db.y - field.y * db.x) / field_h2;
            // ∂/∂q̇_c and ∂/∂q̈_c.
            let dv_rate = xi * f1;
            let gyro_rate = rt * dv_rate.w;
            let acc_rate = rt
                * acc_change(
                    &dv_rate,
                    &(da_rate * f1 + xi * (2.0 * f2 * qdc)),
                    &Vector3::zeros(),
                );
            let acc_acc = rt * (xi_p * f1);
            for r in 0..3 {
                out[(r, col)] += gyro[r];
                out[(r, nc + col)] += gyro_rate[r];
                out[(3 + r, col)] += acc[r];
                out[(3 + r, nc + col)] += acc_rate[r];
                out[(3 + r, 2 * nc + col)] += acc_acc[r];
            }
            out[(6, col)] += heading;
        }
        out
    }
}

/// The filter's state.
struct Filter {
    n: usize,
    x: DVector<f64>,
    p: DMatrix<f64>,
}

impl Filter {
    /// `P ← F P Fᵀ + Q`, `x ← F x` for the constant-acceleration blocks.
    fn predict(&mut self, t: f64, sigma: &[f64]) {
        let n = self.n;
        let x = &mut self.x;
        for k in 0..n {
            x[k] += t * x[n + k] + 0.5 * t * t * x[2 * n + k];
            x[n + k] += t * x[2 * n + k];
        }
        let p = &mut self.p;
        let nn = 3 * n;
        // Rows: block 0 += T·block1 + T²/2·block2, then block 1 += T·block2.
        for k in 0..n {
            for c in 0..nn {
                let v = p[(k, c)] + t * p[(n + k, c)] + 0.5 * t * t * p[(2 * n + k, c)];
                p[(k, c)] = v;
            }
            for c in 0..nn {
                let v = p[(n + k, c)] + t * p[(2 * n + k, c)];
                p[(n + k, c)] = v;
            }
        }
        // Columns, the same.
        for k in 0..n {
            for r in 0..nn {
                let v = p[(r, k)] + t * p[(r, n + k)] + 0.5 * t * t * p[(r, 2 * n + k)];
                p[(r, k)] = v;
            }
            for r in 0..nn {
                let v = p[(r, n + k)] + t * p[(r, 2 * n + k)];
                p[(r, n + k)] = v;
            }
        }
        let (t2, t3, t4, t5) = (t * t, t * t * t, t.powi(4), t.powi(5));
        for k in 0..n {
            let s2 = sigma[k] * sigma[k];
            let q = [
                [t5 / 20.0, t4 / 8.0, t3 / 6.0],
                [t4 / 8.0, t3 / 3.0, t2 / 2.0],
                [t3 / 6.0, t2 / 2.0, t],
            ];
            for a in 0..3 {
                for b in 0..3 {
                    p[(a * n + k, b * n + k)] += s2 * q[a][b];
                }
            }
        }
    }

    /// A block update with rows `h` over the state columns `cols` (m × `cols.len()`; the
    /// rows are zero elsewhere), residual `r` and noise variances `var`. Returns the
    /// whitened innovations `e = L⁻¹ r` (`S = L Lᵀ`), or `None` when the innovation
    /// covariance is not positive definite. `e_i²` is the normalised innovation squared
    /// of row `i` given the rows before it: a sum over a group of rows is that group's
    /// NIS as if it had been updated alone after the rows before it.
    fn update(
        &mut self,
        h: &DMatrix<f64>,
        cols: &[usize],
        r: &[f64],
        var: &[f64],
        x_bar: &DVector<f64>,
    ) -> Option<DVector<f64>> {
        let m = h.nrows();
        let nn = self.x.len();
        // The rows were linearised at `x_bar`; earlier blocks of this sample moved the
        // state: r ← r − H (x − x̄), so the blocks together equal one joint update.
        let mut r = DVector::from_column_slice(r);
        for (ci, &c) in cols.iter().enumerate() {
            let d = self.x[c] - x_bar[c];
            if d != 0.0 {
                for i in 0..m {
                    r[i] -= h[(i, ci)] * d;
                }
            }
        }
        let r = &r;
        // P Hᵀ (3n × m) from the used columns of P.
        let mut pht = DMatrix::zeros(nn, m);
        for (ci, &c) in cols.iter().enumerate() {
            let pc = self.p.column(c);
            for i in 0..m {
                let hv = h[(i, ci)];
                if hv != 0.0 {
                    pht.column_mut(i).axpy(hv, &pc, 1.0);
                }
            }
        }
        let mut s = DMatrix::zeros(m, m);
        for (ci, &c) in cols.iter().enumerate() {
            for i in 0..m {
                let hv = h[(i, ci)];
                if hv != 0.0 {
                    for j in 0..m {
                        s[(i, j)] += hv * pht[(c, j)];
                    }
                }
            }
        }
        for i in 0..m {
            s[(i, i)] += var[i];
        }
        // With S = L Lᵀ and W = P Hᵀ L⁻ᵀ, e = L⁻¹ r: x += K r = W e, P −= K H P = W Wᵀ,
        // NIS = rᵀ S⁻¹ r = ‖e‖². W by forward substitution over its columns.
        let l = s.cholesky()?.unpack();
        let mut e = r.clone();
        if !l.solve_lower_triangular_mut(&mut e) {
            return None;
        }
        let mut w = pht;
        for j in 0..m {
            for i in 0..j {
                let (wi, mut wj) = w.columns_range_pair_mut(i, j);
                wj.axpy(-l[(j, i)], &wi, 1.0);
            }
            w.column_mut(j).unscale_mut(l[(j, j)]);
        }
        self.x.gemv(1.0, &w, &e, 1.0);
        self.p.gemm(-1.0, &w, &w.transpose(), 1.0);
        Some(e)
    }
}

/// Tracks `signals` of sensors at `placements` (the nominal ones) on `model`.
/// `locked[k]` holds coordinate `k` at `fixed[k]` (not tracked).
pub fn track(
    model: &Model,
    placements: &[Placement],
    signals: &ImuSignals,
    locked: &[bool],
    fixed: &[f64],
    settings: &TrackerSettings,
) -> Result<Track> {
    settings.validate()?;
    let nq = model.nq();
    if locked.len() != nq || fixed.len() != nq {
        return Err(Error::Input(format!(
            "tracking: locked/fixed need {nq} entries, got {}/{}",
            locked.len(),
            fixed.len()
        )));
    }
    if settings.joints != JointModel::Rigid {
        let slides =
            matches!(settings.joints, JointModel::Soft { .. }) && settings.knee_position_sd_m > 0.0;
        let (tm, added) = with_extra_dofs(model, slides)?;
        let mut locked = locked.to_vec();
        let mut fixed = fixed.to_vec();
        locked.resize(tm.nq(), false);
        fixed.resize(tm.nq(), 0.0);
        let problem = Problem {
            model: &tm,
            placements,
            signals,
            locked: &locked,
            fixed: &fixed,
            extra: &added,
        };
        let mut t = track_passes(&problem, settings)?;
        if settings.project && !t.health.diverged {
            // The sensor-carrying segments and both feet ([`project`]).
            let mut bodies: Vec<usize> = placements.iter().map(|p| p.body).collect();
            for name in ["calcn_r", "calcn_l"] {
                if let Ok(b) = model.body_id(name) {
                    bodies.push(b);
                }
            }
            bodies.sort_unstable();
            bodies.dedup();
            let free: Vec<bool> = locked[..nq].iter().map(|l| !l).collect();
            t.q = project::project(model, &tm, &bodies, &free, &t.q);
        } else {
            for q in &mut t.q {
                q.truncate(nq);
            }
        }
        return Ok(t);
    }
    let problem = Problem {
        model,
        placements,
        signals,
        locked,
        fixed,
        extra: &[],
    };
    track_passes(&problem, settings)
}

/// What a track is computed from: the tracking model, the nominal placements, the
/// signals, the coordinates held at fixed values, and the extra DoFs of soft or
/// unconstrained joints ([`with_extra_dofs`]).
#[derive(Clone, Copy)]
struct Problem<'a> {
    model: &'a Model,
    placements: &'a [Placement],
    signals: &'a ImuSignals,
    locked: &'a [bool],
    fixed: &'a [f64],
    extra: &'a [usize],
}

/// One pass, or (smoother on, `passes` = 2) a second one started from the first's
/// smoothed initial state: the global tilt is only weakly observable during gait (a tilt
/// and a horizontal acceleration read alike on every accelerometer), so a start from
/// TRIAD in mid-stride leaves a slowly decaying offset that a restart removes.
fn track_passes(problem: &Problem, settings: &TrackerSettings) -> Result<Track> {
    let (mut t, mut x0) = track_on(problem, settings, None)?;
    if settings.smoother {
        for _ in 1..settings.passes {
            if t.health.diverged {
                break;
            }
            (t, x0) = track_on(problem, settings, Some(&x0))?;
        }
    }
    Ok(t)
}

/// The extra rotational degrees of freedom of the soft and unconstrained joints: at each
/// knee two hinges about the tibia's x and y axes (ab/adduction and axial rotation
/// besides the flexion hinge), at each ankle complex one hinge about the common normal of
/// the ankle and subtalar axes, all at the joint centre and applied before the joint's own
/// hinges; with `slides`, also a slide along each tibia's y axis at the knee centre,
/// applied first (the soft knee length, `knee_position_sd_m`). Their coordinates follow
/// the model's (whose indices do not change); returned with the model.
pub fn with_extra_dofs(model: &Model, slides: bool) -> Result<(Model, Vec<usize>)> {
    use crate::model::{Coordinate, Joint};
    let id = |m: &Model, n: &str| m.body_id(n).map_err(|e| Error::Input(e.to_string()));
    let mut m = model.clone();
    let mut added = Vec::new();
    for s in ["r", "l"] {
        let tibia = id(&m, &format!("tibia_{s}"))?;
        let talus = id(&m, &format!("talus_{s}"))?;
        let calcn = id(&m, &format!("calcn_{s}"))?;
        let axis_of = |m: &Model, body: usize, kind_name: &str| -> Result<Vector3<f64>> {
            m.bodies[body]
                .joints
                .iter()
                .map(|&j| &m.joints[j])
                .find(|j| j.name.starts_with(kind_name))
                .map(|j| j.axis)
                .ok_or_else(|| {
                    Error::Input(format!(
                        "tracking: no {kind_name} joint on {}",
                        m.bodies[body].name
                    ))
                })
        };
        // Ankle axis in the talus frame; the subtalar axis in the calcn frame, which at zero
        // angles differs from the talus frame only by the calcn's fixed rotation.
        let ankle = axis_of(&m, talus, "ankle_angle")?;
        let sub = m.bodies[calcn].quat * axis_of(&m, calcn, "subtalar_angle")?;
        let normal = ankle
            .cross(&sub)
            .try_normalize(1e-6)
            .ok_or_else(|| Error::Input("tracking: ankle and subtalar axes are parallel".into()))?;
        let mut extra = vec![
            (
                tibia,
                format!("knee_adduction_{s}"),
                Vector3::x(),
                JointKind::Hinge,
            ),
            (
                tibia,
                format!("knee_rotation_{s}"),
                Vector3::y(),
                JointKind::Hinge,
            ),
            (talus, format!("ankle_third_{s}"), normal, JointKind::Hinge),
        ];
        if slides {
            extra.push((
                tibia,
                format!("knee_length_{s}"),
                Vector3::y(),
                JointKind::Slide,
            ));
        }
        for (body, name, axis, kind) in extra {
            let c = m.coords.len();
            let j = m.joints.len();
            let range = if kind == JointKind::Slide { 0.1 } else { 0.5 };
            m.joints.push(Joint {
                name: name.clone(),
                body,
                kind,
                axis,
                pos: Vector3::zeros(),
                range: Some((-range, range)),
                drive: JointDrive::Coordinate(c),
            });
            m.coords.push(Coordinate {
                name,
                joint: j,
                kind,
                range: (-range, range),
            });
            // The slides come last, so they act first: in the parent's frame at the joint.
            m.bodies[body].joints.insert(0, j);
            added.push(c);
        }
    }
    m.reindex();
    Ok((m, added))
}

/// One forward pass (and the smoother) of [`track`], from TRIAD or from `start`; returns
/// the track and its smoothed first state.
fn track_on(
    problem: &Problem,
    settings: &TrackerSettings,
    start: Option<&DVector<f64>>,
) -> Result<(Track, DVector<f64>)> {
    let Problem {
        model,
        placements,
        signals,
        locked,
        fixed,
        extra,
    } = *problem;
    let nq = model.nq();
    if signals.names.len() != placements.len()
        || signals.gyro.len() != placements.len()
        || signals.acc.len() != placements.len()
        || signals.mag.len() != placements.len()
    {
        return Err(Error::Input(format!(
            "tracking: {} sensors placed, signals of {}",
            placements.len(),
            signals.names.len()
        )));
    }
    let ns = signals.n_samples();
    if ns < 2 {
        return Err(Error::Input(format!(
            "tracking needs ≥ 2 samples, got {ns}"
        )));
    }
    for (i, name) in signals.names.iter().enumerate() {
        if signals.gyro[i].len() != ns || signals.acc[i].len() != ns || signals.mag[i].len() != ns {
            return Err(Error::Input(format!(
                "tracking: sensor {name} has series of different lengths"
            )));
        }
        for (kind, series) in [
            ("gyroscope", &signals.gyro[i]),
            ("accelerometer", &signals.acc[i]),
            ("magnetometer", &signals.mag[i]),
        ] {
            if let Some(k) = series.iter().position(|v| v.iter().any(|x| !x.is_finite())) {
                return Err(Error::Input(format!(
                    "tracking: sensor {name}: {kind} sample {k} is not finite"
                )));
            }
        }
    }
    // The feet's own sensors (right, left), if the set has them.
    let foot_sensor = ["foot_r", "foot_l"].map(|s| signals.names.iter().position(|n| n == s));
    let contact: [Vec<bool>; 2] = foot_sensor.map(|i| {
        i.map(|i| detect_contact(&signals.gyro[i], &signals.acc[i], signals.rate_hz, settings))
            .unwrap_or_else(|| vec![false; ns])
    });

    let idx: Vec<usize> = (0..nq).filter(|&k| !locked[k]).collect();
    let n = idx.len();
    let ev = Evaluator::new(model, placements, idx.clone(), settings.contact_points)?;
    let is_trans: Vec<bool> = idx
        .iter()
        .map(|&k| model.coords[k].kind == JointKind::Slide)
        .collect();
    let sigma: Vec<f64> = is_trans
        .iter()
        .map(|&t| {
            if t {
                settings.jerk_translation
            } else {
                settings.jerk_rotation
            }
        })
        .collect();
    // The ranges, widened by `range_margin_deg` on the rotational coordinates.
    let (mut lo, mut hi) = model.bounds();
    let margin = settings.range_margin_deg.to_radians();
    for (k, c) in model.coords.iter().enumerate() {
        if c.kind == JointKind::Hinge {
            lo[k] -= margin;
            hi[k] += margin;
        }
    }
    let dt = 1.0 / signals.rate_hz;

    // Normalised measured field per sensor per sample.
    let mag_unit = |i: usize, k: usize| {
        let v = Vector3::from(signals.mag[i][k]);
        let nv = v.norm();
        if nv > 0.0 {
            v / nv
        } else {
            v
        }
    };

    // Initial state.
    let q0 = initial_pose(model, placements, signals, &idx, fixed, &ev, settings)?;
    let mut f = Filter {
        n,
        x: DVector::zeros(3 * n),
        p: DMatrix::zeros(3 * n, 3 * n),
    };
    for (i, &k) in idx.iter().enumerate() {
        f.x[i] = q0[k];
        let (sq, sv, sa) = if is_trans[i] {
            (0.05, 2.0, 10.0)
        } else {
            (0.1, 3.0, 30.0)
        };
        f.p[(i, i)] = sq * sq;
        f.p[(n + i, n + i)] = sv * sv;
        f.p[(2 * n + i, 2 * n + i)] = sa * sa;
    }
    let horizontal: Vec<usize> = ["pelvis_tx", "pelvis_ty"]
        .iter()
        .filter_map(|c| model.coord_id(c).ok())
        .filter_map(|c| idx.iter().position(|&k| k == c))
        .collect();
    for &i in &horizontal {
        f.p[(i, i)] = 1.0;
    }
    if let Some(x0) = start {
        if x0.len() == f.x.len() {
            f.x.copy_from(x0);
            for (i, &t) in is_trans.iter().enumerate() {
                let (sq, sv, sa) = if t {
                    (0.01, 0.1, 1.0)
                } else {
                    (0.01, 0.1, 3.0)
                };
                f.p[(i, i)] = sq * sq;
                f.p[(n + i, n + i)] = sv * sv;
                f.p[(2 * n + i, 2 * n + i)] = sa * sa;
            }
            for &i in &horizontal {
                f.p[(i, i)] = 1.0;
            }
        }
    }

    // What every sample's update blocks reuse: the state columns of each sensor's and
    // each foot's chain, the sensor rows' noise, the heading the field points to, and the
    // soft joints' rows (each extra DoF measured as 0: the thesis' joint constraints as
    // virtual measurements, eq. 2.2 with their noise; none when unconstrained).
    let block_cols = |chain: &[usize], blocks: usize| -> Vec<usize> {
        let mut c: Vec<usize> = (0..blocks)
            .flat_map(|b| chain.iter().map(move |&i| b * n + i))
            .collect();
        c.sort_unstable();
        c
    };
    let sensor_cols: Vec<Vec<usize>> = ev.chain.iter().map(|c| block_cols(c, 3)).collect();
    let foot_cols = [
        block_cols(&ev.foot_chain[0], 2),
        block_cols(&ev.foot_chain[1], 2),
    ];
    let noise = RowVariances::new(settings, signals.rate_hz);
    let want_heading = magnetic_field().y.atan2(magnetic_field().x);
    let soft = match settings.joints {
        JointModel::Soft { .. } if !extra.is_empty() => {
            let mut cols: Vec<usize> = extra
                .iter()
                .filter_map(|c| idx.iter().position(|k| k == c))
                .collect();
            cols.sort_unstable();
            let h = DMatrix::identity(cols.len(), cols.len());
            let var: Vec<f64> = cols
                .iter()
                .map(|&i| {
                    if model.coords[idx[i]].kind == JointKind::Slide {
                        noise.knee_slide
                    } else {
                        noise.soft_hinge
                    }
                })
                .collect();
            Some((h, cols, var))
        }
        _ => None,
    };
    let smoother = settings.smoother;
    let mut store_pred: Vec<(DVector<f64>, DMatrix<f64>)> = Vec::new();
    let mut store_filt: Vec<(DVector<f64>, DMatrix<f64>)> = Vec::new();
    let mut health = TrackHealth {
        contact_samples: [
            contact[0].iter().filter(|&&c| c).count(),
            contact[1].iter().filter(|&&c| c).count(),
        ],
        ..TrackHealth::default()
    };
    let mut nis_sum = [0.0f64; 4];
    let mut nis_rows = [0usize; 4];
    let mut full = fixed.to_vec();
    let mut full_d = vec![0.0; nq];
    let mut full_dd = vec![0.0; nq];
    let trace_max = 1e8;

    for k in 0..ns {
        if k > 0 {
            f.predict(dt, &sigma);
        }
        if smoother {
            store_pred.push((f.x.clone(), f.p.clone()));
        }
        let mag: Vec<Vector3<f64>> = (0..placements.len()).map(|i| mag_unit(i, k)).collect();
        // State → full coordinate vectors.
        let load = |x: &DVector<f64>, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]| {
            for (i, &c) in idx.iter().enumerate() {
                q[c] = x[i];
                qd[c] = x[n + i];
                qdd[c] = x[2 * n + i];
            }
        };
        load(&f.x, &mut full, &mut full_d, &mut full_dd);
        let x_bar = f.x.clone();
        let (poses, motion) = ev.kinematics(&full, &full_d, &full_dd);
        let base = ev.predict(&poses, &motion, &mag);
        let twists = ev.twists(&poses, &full, &full_d, &full_dd);
        // Sensor by sensor.
        for s in 0..placements.len() {
            let cols = &sensor_cols[s];
            let h = ev.sensor_rows(s, &poses, &twists, &mag[s]);
            let yw = Vector3::from(signals.gyro[s][k]);
            let ya = Vector3::from(signals.acc[s][k]);
            let mut r = [0.0; 7];
            for i in 0..3 {
                r[i] = yw[i] - base.gyro[s][i];
                r[3 + i] = ya[i] - base.acc[s][i];
            }
            r[6] = wrap(want_heading - base.heading[s]);
            // One block; the innovation statistics of the gyroscope and accelerometer
            // rows and of the heading row (given those) from the whitened innovations.
            match f.update(&h, cols, &r, &noise.sensor, &x_bar) {
                Some(e) => {
                    nis_sum[0] += e.rows(0, 6).norm_squared();
                    nis_rows[0] += 6;
                    nis_sum[2] += e[6] * e[6];
                    nis_rows[2] += 1;
                }
                None => health.diverged_samples.push(k),
            }
            // Sensors of one sample share the linearisation point (the predicted state);
            // each block's residual is taken there too, so the blocks act as one update.
        }
        // Contact.
        // How far under the floor a moving foot's point may go before it is held.
        let floor_z = settings.ground_height_m - FLOOR_MARGIN_M;
        for foot in 0..2 {
            // A resting foot's points are held still and on the floor; a moving foot's
            // points that the prediction puts under the floor get a height row (`floor`).
            let resting = contact[foot][k];
            let is_held =
                |row: &usize| resting || (settings.floor && base.points[foot][*row].0.z < floor_z);
            let n_held = (0..ev.points[foot].len()).filter(is_held).count();
            if n_held == 0 {
                continue;
            }
            let per = if resting { 4 } else { 1 };
            // The rate the zero-velocity rows' sd grows with (a resting foot has its own
            // sensor: `contact` is all false without one).
            let rate = match foot_sensor[foot] {
                Some(i) if resting => Vector3::from(signals.gyro[i][k]).norm(),
                _ => 0.0,
            };
            let velocity_var = noise.contact_velocity(rate);
            let chain = &ev.foot_chain[foot];
            let b = ev.calcn[foot];
            let rows = per * n_held;
            // Columns: the chain's q, then its q̇ (the order of `foot_cols`).
            let nc = chain.len();
            let mut h = DMatrix::zeros(rows, 2 * nc);
            let mut r = Vec::with_capacity(rows);
            let mut var = Vec::with_capacity(rows);
            let cols = &foot_cols[foot];
            for (n, row) in (0..ev.points[foot].len()).filter(is_held).enumerate() {
                let lp = &ev.points[foot][row];
                let jp = model.point_jacobian(&poses, b, lp);
                let (p, v) = base.points[foot][row];
                let at = per * n;
                for (a, &i) in chain.iter().enumerate() {
                    let c = idx[i];
                    if resting {
                        for d in 0..3 {
                            h[(at + d, nc + a)] = jp[(d, c)];
                        }
                    }
                    h[(at + per - 1, a)] = jp[(2, c)];
                }
                if resting {
                    for d in 0..3 {
                        r.push(-v[d]);
                        var.push(velocity_var);
                    }
                }
                r.push(
                    if resting {
                        settings.ground_height_m
                    } else {
                        floor_z
                    } - p.z,
                );
                var.push(noise.contact_height);
            }
            match f.update(&h, cols, &r, &var, &x_bar) {
                Some(e) => {
                    nis_sum[3] += e.norm_squared();
                    nis_rows[3] += rows;
                }
                None => health.diverged_samples.push(k),
            }
        }
        if let Some((h, cols, var)) = &soft {
            let r: Vec<f64> = cols.iter().map(|&i| -x_bar[i]).collect();
            if f.update(h, cols, &r, var, &x_bar).is_none() {
                health.diverged_samples.push(k);
            }
        }
        if settings.range_limits {
            for (i, &c) in idx.iter().enumerate() {
                f.x[i] = f.x[i].clamp(lo[c], hi[c]);
            }
        }
        // Health.
        let finite = f.x.iter().all(|v| v.is_finite());
        let trace: f64 = (0..3 * n).map(|i| f.p[(i, i)]).sum();
        if !finite || !trace.is_finite() || trace > trace_max {
            health.diverged_samples.push(k);
            if !health.diverged {
                health.diverged = true;
                health.reason = Some(if finite {
                    format!("covariance blew up at sample {k} (trace {trace:.3e})")
                } else {
                    format!("non-finite state at sample {k}")
                });
            }
            if !finite {
                break;
            }
        }
        // Symmetrise.
        if k % 16 == 0 {
            let pt = f.p.transpose();
            f.p = (&f.p + pt) * 0.5;
        }
        // The smoother needs the filtered covariances; a forward track only the means.
        let p_keep = if smoother {
            f.p.clone()
        } else {
            DMatrix::zeros(0, 0)
        };
        store_filt.push((f.x.clone(), p_keep));
    }
    for (j, s) in nis_sum.iter().enumerate() {
        let v = if nis_rows[j] > 0 {
            s / nis_rows[j] as f64
        } else {
            0.0
        };
        match j {
            0 => health.nis_inertial = v,
            2 => health.nis_heading = v,
            3 => health.nis_contact = v,
            _ => {}
        }
    }
    let mut states: Vec<DVector<f64>> = store_filt.iter().map(|(x, _)| x.clone()).collect();
    if smoother && !health.diverged && states.len() == ns {
        rts(&mut states, store_pred, &store_filt, n, dt)?;
        if settings.range_limits {
            for x in &mut states {
                for (i, &c) in idx.iter().enumerate() {
                    x[i] = x[i].clamp(lo[c], hi[c]);
                }
            }
        }
    }
    let mut q_out = Vec::with_capacity(ns);
    for x in &states {
        let mut q = fixed.to_vec();
        for (i, &c) in idx.iter().enumerate() {
            q[c] = x[i];
        }
        q_out.push(q);
    }
    // A track that stopped early (non-finite state) is padded with its last good pose,
    // marked diverged.
    while q_out.len() < ns {
        let last = q_out.last().cloned().unwrap_or_else(|| fixed.to_vec());
        q_out.push(last);
    }
    for (k, q) in q_out.iter().enumerate() {
        let poses = model.forward(q);
        let low = (0..2).any(|foot| {
            ev.points[foot].iter().any(|lp| {
                model.point_world(&poses, ev.calcn[foot], lp).z < settings.ground_height_m - 0.05
            })
        });
        if low {
            health.below_floor_samples.push(k);
        }
    }
    if !health.diverged && health.below_floor_samples.len() * 10 > ns {
        health.diverged = true;
        health.reason = Some(format!(
            "a foot is more than 5 cm below the floor in {} of {ns} samples",
            health.below_floor_samples.len()
        ));
    }
    health.diverged_samples.sort_unstable();
    health.diverged_samples.dedup();
    let x0 = states.first().cloned().unwrap_or_else(|| f.x.clone());
    Ok((
        Track {
            q: q_out,
            health,
            contact,
        },
        x0,
    ))
}

/// Rauch–Tung–Striebel backward pass over the states (covariances not smoothed: only the
/// mean is needed downstream): `x_s[k] = x_f[k] + C (x_s[k+1] − x_p[k+1])` with the gain
/// `C = P_f Fᵀ P_p⁻¹` applied to the one vector, `P_f (Fᵀ (P_p⁻¹ d))`, never formed.
/// `pred` (the predictions, one per state) is used up.
fn rts(
    states: &mut [DVector<f64>],
    mut pred: Vec<(DVector<f64>, DMatrix<f64>)>,
    filt: &[(DVector<f64>, DMatrix<f64>)],
    n: usize,
    t: f64,
) -> Result<()> {
    let ns = states.len();
    for k in (0..ns - 1).rev() {
        // The last prediction left is the one of sample k + 1.
        let Some((xp, pp)) = pred.pop() else { break };
        let pf = &filt[k].1;
        let chol = pp.cholesky().ok_or_else(|| {
            Error::Input(format!(
                "smoother: predicted covariance at sample {} is not positive definite",
                k + 1
            ))
        })?;
        let mut z = chol.solve(&(&states[k + 1] - &xp));
        // Fᵀ z, block by block (the transpose of the prediction's row operations).
        for i in 0..n {
            z[2 * n + i] += t * z[n + i] + 0.5 * t * t * z[i];
            z[n + i] += t * z[i];
        }
        states[k].gemv(1.0, pf, &z, 1.0);
    }
    Ok(())
}

/// TRIAD: the sensor's world orientation from its accelerometer (up) and magnetometer.
pub fn triad(acc: [f64; 3], mag: [f64; 3]) -> Option<UnitQuaternion<f64>> {
    let up_s = Vector3::from(acc).try_normalize(1e-9)?;
    let m_s = Vector3::from(mag).try_normalize(1e-9)?;
    let up_w = Vector3::z();
    let m_w = magnetic_field();
    let frame = |a: Vector3<f64>, b: Vector3<f64>| -> Option<Matrix3<f64>> {
        let t2 = a.cross(&b).try_normalize(1e-9)?;
        let t3 = a.cross(&t2);
        Some(Matrix3::from_columns(&[a, t2, t3]))
    };
    let w = frame(up_w, m_w)?;
    let s = frame(up_s, m_s)?;
    let r = w * s.transpose();
    Some(UnitQuaternion::from_matrix(&r))
}

/// `q₀` from TRIAD orientations (module doc).
fn initial_pose(
    model: &Model,
    placements: &[Placement],
    signals: &ImuSignals,
    idx: &[usize],
    fixed: &[f64],
    ev: &Evaluator,
    settings: &TrackerSettings,
) -> Result<Vec<f64>> {
    let targets: Vec<UnitQuaternion<f64>> = placements
        .iter()
        .enumerate()
        .map(|(i, pl)| {
            triad(signals.acc[i][0], signals.mag[i][0])
                .map(|rsw| rsw * pl.rot.inverse())
                .ok_or_else(|| {
                    Error::Input(format!(
                        "tracking: sensor {}: no TRIAD orientation at the first sample (zero or parallel accelerometer and magnetometer)",
                        pl.name
                    ))
                })
        })
        .collect::<Result<_>>()?;
    let rot: Vec<usize> = idx
        .iter()
        .copied()
        .filter(|&c| model.coords[c].kind == JointKind::Hinge)
        .collect();
    let (lo, hi) = model.bounds();
    let fit = project::SegmentFit {
        cols: &rot,
        iterations: 30,
        step_tol: 1e-10,
        damping: 1e-6,
    };
    let seg_targets: Vec<project::SegmentTarget> = placements
        .iter()
        .zip(&targets)
        .map(|(pl, t)| project::SegmentTarget {
            body: pl.body,
            rotation: *t,
            origin: None,
        })
        .collect();
    let cost_and_fit = |q: &mut Vec<f64>| fit.run(model, q, &seg_targets);
    let heading = model.coord_id("pelvis_rotation").ok();
    let mut best: Option<(f64, Vec<f64>)> = None;
    for start in 0..4 {
        let mut q = fixed.to_vec();
        for &c in idx {
            q[c] = 0.0f64.clamp(lo[c], hi[c]);
        }
        if let Some(h) = heading {
            q[h] = start as f64 * std::f64::consts::FRAC_PI_2 - std::f64::consts::PI;
        }
        let cost = cost_and_fit(&mut q);
        if best.as_ref().is_none_or(|(c, _)| cost < *c) {
            best = Some((cost, q));
        }
    }
    let mut q = best.map(|(_, q)| q).unwrap_or_else(|| fixed.to_vec());
    // Height: the lowest contact point on the ground.
    if let Ok(tz) = model.coord_id("pelvis_tz") {
        let poses = model.forward(&q);
        let low = (0..2)
            .flat_map(|f| ev.points[f].iter().map(move |lp| (f, *lp)))
            .map(|(f, lp)| model.point_world(&poses, ev.calcn[f], &lp).z)
            .fold(f64::INFINITY, f64::min);
        if low.is_finite() {
            q[tz] += settings.ground_height_m - low;
        }
    }
    Ok(q)
}

#[cfg(test)]
mod tests;
