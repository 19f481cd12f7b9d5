//! Kind `monte_carlo` (thesis §4.1.1 substudy 5): N samples; per sample a configuration
//! (`[monte_carlo.params.config]`, default a fair choice of anterior and lateral), then
//! θ_seg and θ_lat at each of the seven lower-body IMUs, drawn independently from
//! `[monte_carlo.params.theta_seg_deg]` and `[monte_carlo.params.theta_lat_deg]`
//! (any distribution the spec format allows). Other `params` are drawn as they are
//! (e.g. a `[pipeline]` setting). Sample k's draws come from the seed of job k alone
//! (study seed, index), in a fixed order, so sample k is the same whatever N is. Every
//! sample is compared with the error-free track of its configuration ([`crate::i2s`]).
//! Job parameters: `config`, `<sensor>_theta_seg_deg`, `<sensor>_theta_lat_deg`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::Distribution as _;
use serde_json::{json, Value};

use super::Kind;
use crate::context::ContextCache;
use crate::i2s::{self, I2sSample, LOWER_BODY_MOUNTS};
use crate::job::{JobInput, JobOutput};
use crate::sample as spec;
use crate::schema::{Distribution, JobDef, StudySpec};
use crate::settings::PipelineSettings;
use crate::Result;
use i2s_biomech::imu::{Configuration, I2sError};

/// The thesis' Monte Carlo statistics (tables 4.9/4.10, N = 100, Quattracker and
/// AnyBody's TLEM model on walk 1), printed beside ours; the total activation r from
/// tables 4.11/4.12.
const THESIS_TABLES: &str = "\
thesis, tables 4.9 (±12°) and 4.10 (±6°):
                   fx       fy       fz       mx       my       mz
±12° r x̄        0.90     0.71     0.96     0.35     0.84     0.57
±12° r x̃        0.94     0.78     0.96     0.35     0.85     0.63
±12° r x̌        0.70    -0.11     0.77    -0.16     0.52    -0.36
±12° eR x̄      0.090    0.217    0.110    0.323    0.191    0.178
±6°  r x̄        0.97     0.91     0.99     0.60     0.94     0.78
±6°  r x̃        0.99     0.91     0.99     0.58     0.96     0.81
±6°  r x̌        0.82     0.76     0.97     0.29     0.70     0.37
±6°  eR x̄      0.052    0.130    0.056    0.256    0.106    0.130
total activation r (weighted): 0.70 at ±12°, 0.86 at ±6°
";

/// The `monte_carlo` kind.
pub struct MonteCarlo;

/// The parameters with a meaning of their own (the rest are drawn as given).
const ANGLES: [&str; 2] = ["theta_seg_deg", "theta_lat_deg"];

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
         [monte_carlo.params.theta_lat_deg]\ndistribution = \"uniform\"\nmin = -12\nmax = 12\n\
         [monte_carlo.params.config]\ndistribution = \"choice\"\nvalues = [\"anterior\", \"lateral\"]\n"
    }

    fn has_baseline(&self) -> bool {
        true
    }

    fn validate(&self, spec: &StudySpec, file: &str) -> Result<()> {
        spec::validate_monte_carlo(spec, file)?;
        let mc = spec.monte_carlo.as_ref().expect("validated");
        for name in ANGLES {
            if !mc.params.contains_key(name) {
                return Err(spec::spec_err(
                    file,
                    &format!("monte_carlo.params.{name}"),
                    "(missing)",
                    "a `monte_carlo` study draws θ_seg and θ_lat per sensor from these two distributions",
                ));
            }
            if let Some(Distribution::Choice { .. }) = mc.params.get(name) {
                return Err(spec::spec_err(
                    file,
                    &format!("monte_carlo.params.{name}"),
                    "choice",
                    "must be a numeric distribution (uniform or normal)",
                ));
            }
        }
        if let Some(d) = mc.params.get("config") {
            let ok = match d {
                Distribution::Choice { values } => values
                    .iter()
                    .all(|v| v.as_str().and_then(Configuration::parse).is_some()),
                _ => false,
            };
            if !ok {
                return Err(spec::spec_err(
                    file,
                    "monte_carlo.params.config",
                    "…",
                    "must be a choice of \"anterior\" and/or \"lateral\"",
                ));
            }
        }
        Ok(())
    }

    fn jobs(&self, spec: &StudySpec, range: std::ops::Range<u64>) -> Vec<JobDef> {
        range
            .map(|index| {
                if index == 0 {
                    spec::job_def(spec, 0, json!({ "baseline": true }), None, true)
                } else {
                    spec::job_def(spec, index, sample_params(spec, index), Some(0), false)
                }
            })
            .collect()
    }

    fn job_count(&self, spec: &StudySpec) -> u64 {
        1 + spec.monte_carlo.as_ref().map(|m| m.n).unwrap_or(0)
    }

    fn report(&self, rows: &[crate::job::ExportRow]) -> String {
        let mut s = String::new();
        let stopped: Vec<&crate::job::ExportRow> = rows
            .iter()
            .filter(|r| {
                r.status == crate::job::JobState::Cancelled
                    && r.error
                        .as_deref()
                        .is_some_and(|e| e.starts_with(crate::schema::STOP_WHEN_REASON))
            })
            .collect();
        if let Some(first) = stopped.first() {
            s.push_str(&format!(
                "stopped early, {} samples cancelled: {}\n",
                stopped.len(),
                first.error.as_deref().unwrap_or_default()
            ));
        }
        s.push_str(&i2s::report(rows, &[]));
        s.push_str(&i2s::muscle_table(rows));
        s.push_str(THESIS_TABLES);
        s
    }

    /// The running mean with its 95 % CI against N for r of Fz, My and the total
    /// activation.
    fn plots(
        &self,
        rows: &[crate::job::ExportRow],
        dir: &std::path::Path,
    ) -> Result<Vec<std::path::PathBuf>> {
        let mut written = Vec::new();
        crate::plots::ensure_dir(dir)?;
        let all: Vec<&crate::job::ExportRow> = rows.iter().collect();
        let path = dir.join("monte_carlo_boxplots.svg");
        if crate::plots::boxplots(&all, "r and e_R per component over the samples", &path)? {
            written.push(path);
        }
        for m in ["r_fz", "r_my", "r_activation_total"] {
            crate::plots::ensure_dir(dir)?;
            let path = dir.join(format!("monte_carlo_running_mean_{m}.svg"));
            let title = format!("running mean of {m} with its 95 % bootstrap CI");
            if crate::plots::running_mean(rows, m, &title, &path)? {
                written.push(path);
            }
        }
        Ok(written)
    }

    fn run(
        &self,
        cache: &ContextCache,
        job: &JobInput,
        settings: &PipelineSettings,
    ) -> Result<JobOutput> {
        let ctx = cache.get(job, settings)?;
        if super::is_baseline(&job.params) {
            return i2s::baseline_job(
                &ctx,
                settings,
                &[Configuration::Anterior, Configuration::Lateral],
                job.spec.seed,
            );
        }
        let p = &job.params;
        let mut errors = Vec::with_capacity(LOWER_BODY_MOUNTS.len());
        for m in LOWER_BODY_MOUNTS {
            errors.push((
                m.to_string(),
                I2sError::from_degrees(
                    i2s::num_param(p, &format!("{m}_theta_seg_deg"))?,
                    i2s::num_param(p, &format!("{m}_theta_lat_deg"))?,
                ),
            ));
        }
        let sample = I2sSample {
            config: i2s::config_param(p, "config")?,
            errors,
        };
        i2s::sample_job(&ctx, settings, &sample, job.spec.seed)
    }
}

fn draw(d: &Distribution, rng: &mut ChaCha8Rng) -> Value {
    match d {
        Distribution::Uniform { min, max } => {
            if min == max {
                json!(*min)
            } else {
                json!(rng.gen_range(*min..=*max))
            }
        }
        Distribution::Normal { mean, sd } => match rand_distr::Normal::new(*mean, *sd) {
            Ok(n) => json!(n.sample(rng)),
            Err(_) => json!(*mean),
        },
        Distribution::Choice { values } => {
            let k = rng.gen_range(0..values.len());
            spec::scalar_json(&values[k]).unwrap_or(Value::Null)
        }
    }
}

/// The parameters of sample `index`: from its own seed, in a fixed order (the
/// configuration, then θ_seg and θ_lat per sensor in [`LOWER_BODY_MOUNTS`] order, then
/// any other parameters by name).
pub fn sample_params(spec: &StudySpec, index: u64) -> Value {
    let mut rng = ChaCha8Rng::seed_from_u64(spec::job_seed(spec.seed, index));
    let mut m = serde_json::Map::new();
    let Some(mc) = spec.monte_carlo.as_ref() else {
        return Value::Object(m);
    };
    let config = match mc.params.get("config") {
        Some(d) => draw(d, &mut rng),
        None => json!(if rng.gen_bool(0.5) {
            "anterior"
        } else {
            "lateral"
        }),
    };
    m.insert("config".into(), config);
    for sensor in LOWER_BODY_MOUNTS {
        for a in ANGLES {
            if let Some(d) = mc.params.get(a) {
                m.insert(format!("{sensor}_{a}"), draw(d, &mut rng));
            }
        }
    }
    for (name, d) in &mc.params {
        if name != "config" && !ANGLES.contains(&name.as_str()) {
            m.insert(name.clone(), draw(d, &mut rng));
        }
    }
    Value::Object(m)
}
