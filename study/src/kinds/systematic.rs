//! Kind `systematic` (thesis §4.1.1 substudies 3–4): one leg's pelvis, thigh, shank or
//! foot IMU (`segment`) × configuration (`config`) × `theta_seg_deg` × `theta_lat_deg`,
//! each sample compared with the error-free track of its configuration
//! ([`crate::i2s`]). The leg is the setting `i2s_leg` (default right). Job 0 is the
//! baseline: the error-free tracks of the grid's configurations against the
//! marker-based prediction.

use serde_json::Value;

use super::Kind;
use crate::context::ContextCache;
use crate::i2s::{self, I2sSample};
use crate::job::{JobInput, JobOutput};
use crate::sample as spec;
use crate::schema::{JobDef, StudySpec};
use crate::settings::{FootSide, PipelineSettings};
use crate::Result;
use i2s_biomech::imu::{Configuration, I2sError};

/// The `systematic` kind.
pub struct Systematic;

/// The segments a systematic study perturbs.
pub const SEGMENTS: [&str; 4] = ["pelvis", "thigh", "shank", "foot"];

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
         [[grid.axis]]\nname = \"config\"\nvalues = [\"anterior\", \"lateral\"]\n\
         [[grid.axis]]\nname = \"theta_seg_deg\"\nmin = -12\nmax = 12\nstep = 2\n\
         [[grid.axis]]\nname = \"theta_lat_deg\"\nmin = -12\nmax = 12\nstep = 2\n"
    }

    fn has_baseline(&self) -> bool {
        true
    }

    fn validate(&self, spec: &StudySpec, file: &str) -> Result<()> {
        let g = spec::require_grid(spec, file)?;
        for name in ["segment", "config", "theta_seg_deg", "theta_lat_deg"] {
            if !g.axis.iter().any(|a| a.name == name) {
                return Err(spec::spec_err(
                    file,
                    "grid.axis",
                    format!("(no `{name}`)"),
                    "a `systematic` study needs the axes segment, config, theta_seg_deg and theta_lat_deg",
                ));
            }
        }
        for (i, a) in g.axis.iter().enumerate() {
            let values = spec::axis_values(a, file, i)?;
            let field = format!("grid.axis[{i}] ({})", a.name);
            for v in &values {
                let ok = match a.name.as_str() {
                    "segment" => v.as_str().is_some_and(|s| SEGMENTS.contains(&s)),
                    "config" => v.as_str().and_then(Configuration::parse).is_some(),
                    "theta_seg_deg" | "theta_lat_deg" => v.as_f64().is_some_and(f64::is_finite),
                    _ => true,
                };
                if !ok {
                    return Err(spec::spec_err(
                        file,
                        &field,
                        v,
                        match a.name.as_str() {
                            "segment" => "must be pelvis, thigh, shank or foot",
                            "config" => "must be anterior or lateral",
                            _ => "must be an angle in degrees",
                        },
                    ));
                }
            }
        }
        Ok(())
    }

    fn jobs(&self, spec: &StudySpec, range: std::ops::Range<u64>) -> Vec<JobDef> {
        spec::baseline_then_grid(spec, range)
    }

    fn report(&self, rows: &[crate::job::ExportRow]) -> String {
        i2s::report(rows, &["segment", "config"]) + &crate::findings::report(rows)
    }

    /// Error surfaces over θ_seg × θ_lat per segment, configuration and metric (thesis
    /// figures A.8–A.15): `r` of Fx, Fz and My and e_R of Fz.
    fn plots(
        &self,
        rows: &[crate::job::ExportRow],
        dir: &std::path::Path,
    ) -> Result<Vec<std::path::PathBuf>> {
        let samples: Vec<&crate::job::ExportRow> = rows.iter().filter(|r| !r.baseline).collect();
        let mut written = Vec::new();
        for (key, group) in
            crate::report::group_by_params_except(&samples, &["theta_seg_deg", "theta_lat_deg"])
        {
            crate::plots::ensure_dir(dir)?;
            let slug: String = key
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                .collect();
            let path = dir.join(format!("systematic_boxplots_{slug}.svg"));
            if crate::plots::boxplots(&group, &format!("r and e_R per component, {key}"), &path)? {
                written.push(path);
            }
            for m in ["r_fx", "r_fz", "r_my", "eR_fz"] {
                let path = dir.join(format!("systematic_{m}_{slug}.svg"));
                let title = format!("{m} over θ_seg × θ_lat, {key}");
                if crate::plots::heat_map(
                    &group,
                    "theta_seg_deg",
                    "theta_lat_deg",
                    m,
                    &title,
                    &path,
                )? {
                    written.push(path);
                }
            }
        }
        Ok(written)
    }

    fn job_count(&self, spec: &StudySpec) -> u64 {
        1 + spec::grid_size(spec)
    }

    fn run(
        &self,
        cache: &ContextCache,
        job: &JobInput,
        settings: &PipelineSettings,
    ) -> Result<JobOutput> {
        let ctx = cache.get(job, settings)?;
        if super::is_baseline(&job.params) {
            let configs = grid_configs(job);
            return i2s::baseline_job(&ctx, settings, &configs, job.spec.seed);
        }
        let p = &job.params;
        let segment = p
            .get("segment")
            .and_then(Value::as_str)
            .ok_or_else(|| crate::Error::input("systematic job needs a parameter `segment`"))?;
        let side = match settings.i2s_leg {
            FootSide::Right => "r",
            FootSide::Left => "l",
        };
        let mount = if segment == "pelvis" {
            "pelvis".to_string()
        } else {
            format!("{segment}_{side}")
        };
        let sample = I2sSample {
            config: i2s::config_param(p, "config")?,
            errors: vec![(
                mount,
                I2sError::from_degrees(
                    i2s::num_param(p, "theta_seg_deg")?,
                    i2s::num_param(p, "theta_lat_deg")?,
                ),
            )],
        };
        i2s::sample_job(&ctx, settings, &sample, job.spec.seed)
    }
}

/// The configurations of the job's study grid (both when it names none).
fn grid_configs(job: &JobInput) -> Vec<Configuration> {
    let from_spec: Vec<Configuration> = job
        .spec
        .grid
        .as_ref()
        .and_then(|g| g.axis.iter().find(|a| a.name == "config"))
        .and_then(|a| a.values.as_ref())
        .map(|vs| {
            vs.iter()
                .filter_map(|v| v.as_str().and_then(Configuration::parse))
                .collect()
        })
        .unwrap_or_default();
    if from_spec.is_empty() {
        vec![Configuration::Anterior, Configuration::Lateral]
    } else {
        from_spec
    }
}
