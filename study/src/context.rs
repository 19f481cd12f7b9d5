//! The per-trial context the jobs of a study share — the assembled trial
//! ([`i2s_biomech::assemble::TrialData`]) and the undisturbed prediction per dynamics
//! setting — and the cache that builds each context once per process and input, so
//! that a job's result depends only on the spec and its parameters.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use serde_json::Value;

use i2s_biomech::assemble::TrialData;
use i2s_biomech::dynamics::DynamicsResult;

use i2s_biomech::trial::{MarkerSet, Trial};

use crate::job::{JobInput, LocalInput};
use crate::settings::PipelineSettings;
use crate::{Error, Result};

/// A value computed once and shared; `Err` keeps the message of a failed computation.
type Shared<T> = Arc<OnceLock<std::result::Result<Arc<T>, String>>>;

/// The cell of `key` in a cache map (created empty if new). The lock is held only to find
/// the cell, so computing one value never blocks the other keys.
fn shared_cell<T>(map: &Mutex<HashMap<String, Shared<T>>>, key: String) -> Shared<T> {
    map.lock()
        .expect("cache lock")
        .entry(key)
        .or_default()
        .clone()
}

/// Everything a study's jobs on one trial share.
pub struct TrialContext {
    /// The assembled trial: reference kinematics, measured reactions, arms, muscles.
    pub data: TrialData,
    /// Undisturbed prediction per recruitment/friction setting (cache).
    undisturbed: Mutex<HashMap<String, Shared<DynamicsResult>>>,
    /// Error-free track and its prediction per (settings, configuration, noise seed).
    tracked: Mutex<HashMap<String, Shared<TrackedBaseline>>>,
}

/// The error-free track of a configuration and the prediction from it.
pub type TrackedBaseline = (i2s_biomech::tracking::pipeline::Tracked, DynamicsResult);

impl std::ops::Deref for TrialContext {
    type Target = TrialData;
    fn deref(&self) -> &TrialData {
        &self.data
    }
}

impl TrialContext {
    /// Builds the context from a trial file's bytes with the marker set `set`
    /// ([`marker_set_for`]).
    pub fn build(
        bytes: &[u8],
        source: &str,
        set: &MarkerSet,
        settings: &PipelineSettings,
        mass_kg: Option<f64>,
        height_m: Option<f64>,
    ) -> Result<Self> {
        settings.validate()?;
        let data = TrialData::build(
            bytes,
            source,
            set,
            &settings.assemble_settings(),
            mass_kg,
            height_m,
        )?;
        Ok(TrialContext {
            data,
            undisturbed: Mutex::new(HashMap::new()),
            tracked: Mutex::new(HashMap::new()),
        })
    }

    /// Inverse dynamics with GRF prediction on (possibly modified) filtered kinematics.
    pub fn solve(&self, q: &[Vec<f64>], settings: &PipelineSettings) -> Result<DynamicsResult> {
        Ok(self.data.solve(q, &settings.dynamics_settings())?)
    }

    /// The undisturbed prediction for these settings, computed once.
    pub fn undisturbed(&self, settings: &PipelineSettings) -> Result<Arc<DynamicsResult>> {
        let key = serde_json::to_string(settings).expect("settings serialize");
        shared_cell(&self.undisturbed, key)
            .get_or_init(|| {
                self.solve(&self.reference.ik.q_filtered, settings)
                    .map(Arc::new)
                    .map_err(|e| e.to_string())
            })
            .clone()
            .map_err(Error::Job)
    }
}

impl TrialContext {
    /// The error-free track of `config` with the sensor noise of `noise_seed`, and the
    /// prediction from it, computed once (the I2S kinds' baseline).
    pub fn tracked_baseline(
        &self,
        settings: &PipelineSettings,
        config: i2s_biomech::imu::Configuration,
        noise_seed: u64,
    ) -> Result<Arc<TrackedBaseline>> {
        let key = format!(
            "{}|{}|{noise_seed}",
            serde_json::to_string(settings).expect("settings serialize"),
            config.name()
        );
        shared_cell(&self.tracked, key)
            .get_or_init(|| {
                let setup = settings.imu_setup(config);
                let t = i2s_biomech::tracking::pipeline::simulate_and_track(
                    &self.data,
                    &setup,
                    &[],
                    noise_seed,
                )
                .map_err(|e| e.to_string())?;
                if t.health.diverged {
                    return Err(format!(
                        "the error-free {} track diverged: {}",
                        config.name(),
                        t.health.reason.clone().unwrap_or_default()
                    ));
                }
                let d = self
                    .solve(&t.q_filtered, settings)
                    .map_err(|e| e.to_string())?;
                Ok(Arc::new((t, d)))
            })
            .clone()
            .map_err(Error::Job)
    }
}

/// The marker set of `settings` for the trial in `bytes` on a worker: `auto` reads the
/// trial and chooses; a stored file is read from the job's inputs (role `marker_set`).
pub fn marker_set_for(
    bytes: &[u8],
    source: &str,
    settings: &PipelineSettings,
    inputs: &[LocalInput],
) -> Result<MarkerSet> {
    settings.marker_set_with(
        &|| {
            let trial = Trial::from_c3d_bytes(bytes, source, &settings.trial_options())
                .map_err(i2s_biomech::Error::from)?;
            Ok(MarkerSet::auto(&trial).map_err(i2s_biomech::Error::from)?)
        },
        &|sha| {
            let input = inputs
                .iter()
                .find(|i| i.role == "marker_set" && i.sha256 == sha)
                .ok_or_else(|| {
                    Error::input(format!(
                        "pipeline.marker_set = {sha:?}: the job carries no such marker-set input \
                         (a path is resolved at submission; the stored spec names file:<sha256>)"
                    ))
                })?;
            let text = std::fs::read_to_string(&input.path)
                .map_err(|e| Error::io(input.path.clone(), e))?;
            Ok((input.name.clone(), text))
        },
    )
}

/// Caches contexts per (input hash, settings, subject overrides).
#[derive(Default)]
pub struct ContextCache {
    map: Mutex<HashMap<String, Shared<TrialContext>>>,
}

impl ContextCache {
    /// The context for a job's trial (parameter `trial`, default the first).
    pub fn get(&self, job: &JobInput, settings: &PipelineSettings) -> Result<Arc<TrialContext>> {
        let trial_index = job
            .params
            .get("trial")
            .and_then(Value::as_f64)
            .unwrap_or(0.0) as usize;
        let trials: Vec<_> = job.inputs.iter().filter(|i| i.role == "trial").collect();
        let input = trials.get(trial_index).ok_or_else(|| {
            Error::input(format!(
                "job {}: no trial input number {trial_index}",
                job.index
            ))
        })?;
        let (mass, height) = (job.spec.subject.mass_kg, job.spec.subject.height_m);
        // Every setting and override, so that no setting which shapes the reference
        // (marker set, gaps, filter, corrections, mass convention, …) can be missed.
        let key = format!(
            "{}|{}|{mass:?}|{height:?}",
            input.sha256,
            serde_json::to_string(settings).expect("settings serialize")
        );
        let cell = shared_cell(&self.map, key);
        // The file is read outside the cell: an I/O error is this attempt's (retried, and
        // not cached), while what the trial's content gives — a context or a refusal of
        // bad input — is the same every time and cached either way.
        if cell.get().is_none() {
            let bytes = std::fs::read(&input.path)
                .map_err(|source| Error::io(input.path.clone(), source))?;
            cell.get_or_init(|| {
                marker_set_for(&bytes, &input.name, settings, &job.inputs)
                    .and_then(|set| {
                        TrialContext::build(&bytes, &input.name, &set, settings, mass, height)
                    })
                    .map(Arc::new)
                    .map_err(|e| e.to_string())
            });
        }
        cell.get()
            .expect("initialised above")
            .clone()
            .map_err(Error::input)
    }
}
