//! Kind `monte_carlo` (thesis §4.1.1 substudy 5): N samples, each with its parameters
//! drawn from the `[monte_carlo.params]` distributions; every sample is compared with
//! the error-free track (the baseline, job 0). Sample k's draws come from the seed of
//! job k alone (study seed, index), so sample k is the same whatever N is. Enumerated
//! and stored today; its jobs need the IMU simulation and tracking stages, which this
//! build does not have yet.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::Distribution as _;
use serde_json::{json, Value};

use super::Kind;
use crate::context::ContextCache;
use crate::job::{JobInput, JobOutput};
use crate::sample as spec;
use crate::schema::{Distribution, JobDef, StudySpec};
use crate::settings::PipelineSettings;
use crate::Result;

/// The `monte_carlo` kind.
pub struct MonteCarlo;

impl Kind for MonteCarlo {
    fn name(&self) -> &'static str {
        "monte_carlo"
    }

    fn about(&self) -> &'static str {
        "random sensor-to-segment errors at every IMU (thesis tables 4.9–4.12)"
    }

    fn example_toml(&self) -> &'static str {
        "name = \"monte-carlo-example\"\nseed = 1\nkind = \"monte_carlo\"\ntrials = [\"walk.c3d\"]\n\
         [monte_carlo]\nn = 20\n\
         [monte_carlo.params.theta_seg_deg]\ndistribution = \"uniform\"\nmin = -12\nmax = 12\n\
         [monte_carlo.params.config]\ndistribution = \"choice\"\nvalues = [\"anterior\", \"lateral\"]\n"
    }

    fn missing(&self) -> Option<&'static str> {
        Some(super::NEEDS_TRACKING)
    }

    fn has_baseline(&self) -> bool {
        true
    }

    fn validate(&self, spec: &StudySpec, file: &str) -> Result<()> {
        spec::validate_monte_carlo(spec, file)
    }

    fn enumerate(&self, spec: &StudySpec) -> Vec<JobDef> {
        let mut jobs = vec![spec::job_def(
            spec,
            0,
            json!({ "baseline": true }),
            None,
            true,
        )];
        let Some(mc) = spec.monte_carlo.as_ref() else {
            return jobs;
        };
        for _ in 0..mc.n {
            let index = jobs.len() as u64;
            let mut rng = ChaCha8Rng::seed_from_u64(spec::job_seed(spec.seed, index));
            let mut m = serde_json::Map::new();
            for (name, d) in &mc.params {
                let v = match d {
                    Distribution::Uniform { min, max } => {
                        if min == max {
                            json!(*min)
                        } else {
                            json!(rng.gen_range(*min..=*max))
                        }
                    }
                    Distribution::Normal { mean, sd } => {
                        match rand_distr::Normal::new(*mean, *sd) {
                            Ok(n) => json!(n.sample(&mut rng)),
                            Err(_) => json!(*mean),
                        }
                    }
                    Distribution::Choice { values } => {
                        let k = rng.gen_range(0..values.len());
                        spec::scalar_json(&values[k]).unwrap_or(Value::Null)
                    }
                };
                m.insert(name.clone(), v);
            }
            jobs.push(spec::job_def(spec, index, Value::Object(m), Some(0), false));
        }
        jobs
    }

    fn job_count(&self, spec: &StudySpec) -> u64 {
        1 + spec.monte_carlo.as_ref().map(|m| m.n).unwrap_or(0)
    }

    fn run(&self, _: &ContextCache, _: &JobInput, _: &PipelineSettings) -> Result<JobOutput> {
        Err(super::not_built(self))
    }
}
