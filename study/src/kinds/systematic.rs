//! Kind `systematic` (thesis §4.1.1 substudies 3–4): one segment's IMU, one placement
//! configuration, a θ_seg × θ_lat grid; every sample is compared with the error-free
//! track (the baseline, job 0). Enumerated and stored today; its jobs need the IMU
//! simulation and tracking stages, which this build does not have yet, so workers of
//! this build do not declare it and are never leased its jobs.

use super::Kind;
use crate::context::ContextCache;
use crate::job::{JobInput, JobOutput};
use crate::sample as spec;
use crate::schema::{JobDef, StudySpec};
use crate::settings::PipelineSettings;
use crate::Result;

/// The `systematic` kind.
pub struct Systematic;

impl Kind for Systematic {
    fn name(&self) -> &'static str {
        "systematic"
    }

    fn about(&self) -> &'static str {
        "one IMU's sensor-to-segment error over a θ_seg × θ_lat grid (thesis tables 4.5–4.8)"
    }

    fn example_toml(&self) -> &'static str {
        "name = \"systematic-example\"\nseed = 1\nkind = \"systematic\"\ntrials = [\"walk.c3d\"]\n\
         [[grid.axis]]\nname = \"segment\"\nvalues = [\"thigh\", \"shank\"]\n\
         [[grid.axis]]\nname = \"theta_seg_deg\"\nmin = -12\nmax = 12\nstep = 2\n"
    }

    fn missing(&self) -> Option<&'static str> {
        Some(super::NEEDS_TRACKING)
    }

    fn has_baseline(&self) -> bool {
        true
    }

    fn validate(&self, spec: &StudySpec, file: &str) -> Result<()> {
        spec::require_grid(spec, file).map(|_| ())
    }

    fn enumerate(&self, spec: &StudySpec) -> Vec<JobDef> {
        spec::baseline_then_grid(spec)
    }

    fn job_count(&self, spec: &StudySpec) -> u64 {
        1 + spec::grid_size(spec)
    }

    fn run(&self, _: &ContextCache, _: &JobInput, _: &PipelineSettings) -> Result<JobOutput> {
        Err(super::not_built(self))
    }
}
