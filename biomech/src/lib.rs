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
pub mod imu;
pub mod measured;
pub mod model;
pub mod muscle;
pub mod numeric;
pub mod table;
pub mod tracking;
pub mod trial;

pub use error::{Error, Result};

/// Test fixtures: the bundled walk, assembled once per test process.
#[doc(hidden)]
pub mod testdata;
