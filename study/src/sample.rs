//! Sample spaces of the study kinds: grid axes and their values, the cartesian grid,
//! Monte Carlo distributions, job seeds, and the checks the kinds share. Every error
//! names the file, the field and the value.

use std::collections::BTreeMap;

use serde_json::{json, Value};

use crate::schema::{Axis, Distribution, Grid, JobDef, StudySpec};
use crate::settings::PipelineSettings;
use crate::{Error, Result};

/// An error naming the spec file, a field and its value.
pub(crate) fn spec_err(file: &str, field: &str, value: impl std::fmt::Display, why: &str) -> Error {
    Error::Spec(format!("{file}: field `{field}` = {value}: {why}"))
}

/// Checks the Monte Carlo sample space of a spec (`[monte_carlo]`, no `[grid]`).
pub(crate) fn validate_monte_carlo(spec: &StudySpec, file: &str) -> Result<()> {
    if spec.grid.is_some() {
        return Err(spec_err(
            file,
            "grid",
            "[grid]",
            &format!("a `{}` study takes [monte_carlo], not [grid]", spec.kind),
        ));
    }
    let Some(mc) = &spec.monte_carlo else {
        return Err(spec_err(
            file,
            "monte_carlo",
            "(missing)",
            &format!("a `{}` study needs [monte_carlo] with n", spec.kind),
        ));
    };
    if mc.n == 0 {
        return Err(spec_err(file, "monte_carlo.n", 0, "must be at least 1"));
    }
    if let Some(s) = &mc.stop_when {
        if s.metric.trim().is_empty() {
            return Err(spec_err(
                file,
                "monte_carlo.stop_when.metric",
                "\"\"",
                "must name a metric the sample jobs write (e.g. \"r_fz\")",
            ));
        }
        if !(s.ci_half_width.is_finite() && s.ci_half_width > 0.0) {
            return Err(spec_err(
                file,
                "monte_carlo.stop_when.ci_half_width",
                s.ci_half_width,
                "must be a finite number > 0",
            ));
        }
        if s.min_samples < 2 {
            return Err(spec_err(
                file,
                "monte_carlo.stop_when.min_samples",
                s.min_samples,
                "must be at least 2 (a CI needs two samples)",
            ));
        }
    }
    for (name, d) in &mc.params {
        let field = format!("monte_carlo.params.{name}");
        match d {
            Distribution::Uniform { min, max } => {
                // The width too: rand's inclusive uniform scales `max − min` by
                // 1 / (1 − ε), which must stay finite (else the first draw panics).
                let width = max - min;
                let drawable = width.is_finite() && (width / (1.0 - f64::EPSILON)).is_finite();
                if !(min.is_finite() && max.is_finite() && min <= max && drawable) {
                    return Err(spec_err(
                        file,
                        &field,
                        format!("uniform [{min}, {max}]"),
                        "needs finite min ≤ max (and a finite max − min)",
                    ));
                }
            }
            Distribution::Normal { mean, sd } => {
                if !(mean.is_finite() && sd.is_finite() && *sd >= 0.0) {
                    return Err(spec_err(
                        file,
                        &field,
                        format!("normal mean {mean} sd {sd}"),
                        "needs finite mean and sd ≥ 0",
                    ));
                }
            }
            Distribution::Choice { values } => {
                if values.is_empty() {
                    return Err(spec_err(
                        file,
                        &format!("{field}.values"),
                        "[]",
                        "needs at least one value",
                    ));
                }
                for v in values {
                    scalar_json(v)
                        .map_err(|why| spec_err(file, &format!("{field}.values"), v, &why))?;
                }
            }
        }
    }
    Ok(())
}

/// Checks the grid sample space of a kind that needs one (`[grid]`, no
/// `[monte_carlo]`); returns the grid.
pub(crate) fn require_grid<'a>(spec: &'a StudySpec, file: &str) -> Result<&'a Grid> {
    if spec.monte_carlo.is_some() {
        return Err(spec_err(
            file,
            "monte_carlo",
            "[monte_carlo]",
            &format!("a `{}` study takes [grid]", spec.kind),
        ));
    }
    let Some(g) = &spec.grid else {
        return Err(spec_err(
            file,
            "grid",
            "(missing)",
            &format!("a `{}` study needs [[grid.axis]] entries", spec.kind),
        ));
    };
    validate_grid(g, file)?;
    Ok(g)
}

/// The axes of a study kind whose jobs take no parameters of their own beyond `own`
/// (validation: none; foot posture: its two offsets, both required) must each name a
/// `[pipeline]` setting, and every value must make valid settings — an axis the
/// pipeline would not read must not silently run the same job N times.
pub(crate) fn validate_setting_axes(
    spec: &StudySpec,
    g: &Grid,
    file: &str,
    own: &[&str],
) -> Result<()> {
    let known = serde_json::to_value(PipelineSettings::default()).expect("settings serialize");
    let base = match serde_json::to_value(&spec.pipeline).expect("settings serialize") {
        Value::Object(m) => m,
        _ => unreachable!("settings serialize to a table"),
    };
    for name in own {
        if !g.axis.iter().any(|a| a.name == *name) {
            return Err(spec_err(
                file,
                "grid.axis",
                format!("(no `{name}`)"),
                &format!(
                    "a `{}` study needs a [[grid.axis]] named `{name}`",
                    spec.kind
                ),
            ));
        }
    }
    for (i, a) in g.axis.iter().enumerate() {
        if own.contains(&a.name.as_str()) {
            // The kind's own parameters are angles: numbers.
            if let Some(v) = axis_values(a, file, i)?.iter().find(|v| !v.is_number()) {
                return Err(spec_err(
                    file,
                    &format!("grid.axis[{i}] ({}).values", a.name),
                    v,
                    "must be numbers",
                ));
            }
            continue;
        }
        let field = format!("grid.axis[{i}].name");
        if known.get(&a.name).is_none() {
            let mut names: Vec<&str> = own.to_vec();
            if let Some(o) = known.as_object() {
                names.extend(o.keys().map(String::as_str));
            }
            return Err(spec_err(
                file,
                &field,
                &a.name,
                &format!(
                    "not a parameter of a `{}` study: an axis must be one of {}",
                    spec.kind,
                    names.join(", ")
                ),
            ));
        }
        // A hand-written list is checked value by value; a min/max/step range by its ends
        // and first step (the settings' checks are ranges and integrality), so that a
        // long range costs no more than a short one.
        let values = axis_values(a, file, i)?;
        let probe: Vec<&Value> = if a.values.is_some() || values.len() <= 3 {
            values.iter().collect()
        } else {
            vec![&values[0], &values[1], &values[values.len() - 1]]
        };
        for v in probe {
            let params = json!({ a.name.clone(): v.clone() });
            crate::settings::job_settings(&base, &params).map_err(|e| {
                spec_err(
                    file,
                    &format!("grid.axis[{i}] ({}).values", a.name),
                    v,
                    &e.to_string(),
                )
            })?;
        }
    }
    Ok(())
}

pub(crate) fn scalar_json(v: &toml::Value) -> std::result::Result<Value, String> {
    match v {
        toml::Value::Integer(i) => Ok(json!(*i as f64)),
        toml::Value::Float(f) if f.is_finite() => Ok(json!(*f)),
        toml::Value::Float(f) => Err(format!("{f} is not a finite number")),
        toml::Value::String(s) => Ok(json!(s)),
        toml::Value::Boolean(b) => Ok(json!(b)),
        other => Err(format!(
            "{} is not a number, string or boolean",
            other.type_str()
        )),
    }
}

/// The values of a grid axis (validated).
pub(crate) fn axis_values(a: &Axis, file: &str, i: usize) -> Result<Vec<Value>> {
    let n = axis_len(a, file, i)?;
    if let Some(values) = &a.values {
        let field = format!("grid.axis[{i}] ({}).values", a.name);
        return values
            .iter()
            .map(|v| scalar_json(v).map_err(|why| spec_err(file, &field, v, &why)))
            .collect();
    }
    let (min, step) = (a.min.unwrap_or(0.0), a.step.unwrap_or(1.0));
    Ok((0..n)
        .map(|k| {
            // Round to 1e-9 so 2.5-steps print as 2.5, not 2.4999999.
            let v = min + k as f64 * step;
            json!((v * 1e9).round() / 1e9)
        })
        .collect())
}

/// Number of grid values an axis has, with the checks of [`axis_values`] but without
/// building the values: a refused 5-million-value range costs nothing (it took 150 MB
/// and a few tenths of a second, for a 1 KB study file, to count before).
pub(crate) fn axis_len(a: &Axis, file: &str, i: usize) -> Result<u64> {
    let field = |f: &str| format!("grid.axis[{i}] ({}).{f}", a.name);
    if let Some(values) = &a.values {
        if a.min.is_some() || a.max.is_some() || a.step.is_some() {
            return Err(spec_err(
                file,
                &field("values"),
                "values with min/max/step",
                "give either `values` or `min`, `max` and `step`",
            ));
        }
        if values.is_empty() {
            return Err(spec_err(file, &field("values"), "[]", "empty grid axis"));
        }
        for v in values {
            scalar_json(v).map_err(|why| spec_err(file, &field("values"), v, &why))?;
        }
        return Ok(values.len() as u64);
    }
    let (Some(min), Some(max), Some(step)) = (a.min, a.max, a.step) else {
        return Err(spec_err(
            file,
            &field("min/max/step"),
            "(missing)",
            "an axis needs `min`, `max` and `step`, or `values`",
        ));
    };
    for (n, v) in [("min", min), ("max", max), ("step", step)] {
        if !v.is_finite() {
            return Err(spec_err(file, &field(n), v, "must be a finite number"));
        }
    }
    if step <= 0.0 {
        return Err(spec_err(file, &field("step"), step, "must be > 0"));
    }
    if max < min {
        return Err(spec_err(
            file,
            &field("max"),
            max,
            &format!("empty grid: max < min = {min}"),
        ));
    }
    // Counted in f64 first: `(1e308 - -1e308) / step` is infinite, and an infinite or
    // huge count cast to u64 saturates (then `+ 1` overflows).
    let steps = ((max - min) / step + 1e-9).floor();
    if !(steps.is_finite() && steps < 10_000_000.0) {
        return Err(spec_err(
            file,
            &field("step"),
            step,
            "gives more than 10 million values",
        ));
    }
    Ok(steps as u64 + 1)
}

pub(crate) fn validate_grid(g: &Grid, file: &str) -> Result<()> {
    if g.axis.is_empty() {
        return Err(spec_err(
            file,
            "grid.axis",
            "[]",
            "empty grid: add at least one [[grid.axis]]",
        ));
    }
    let mut seen = std::collections::BTreeSet::new();
    let mut total: u64 = 1;
    for (i, a) in g.axis.iter().enumerate() {
        if a.name.trim().is_empty() {
            return Err(spec_err(
                file,
                &format!("grid.axis[{i}].name"),
                "\"\"",
                "must be non-empty",
            ));
        }
        if !seen.insert(a.name.clone()) {
            return Err(spec_err(
                file,
                &format!("grid.axis[{i}].name"),
                &a.name,
                "appears twice",
            ));
        }
        total = total.saturating_mul(axis_len(a, file, i)?);
    }
    if total > 10_000_000 {
        return Err(spec_err(
            file,
            "grid",
            total,
            "more than 10 million samples",
        ));
    }
    Ok(())
}

pub use i2s_biomech::numeric::splitmix64;

/// The seed of job `index` of a study with seed `study_seed`.
pub fn job_seed(study_seed: u64, index: u64) -> u64 {
    splitmix64(study_seed ^ splitmix64(index.wrapping_add(1)))
}

/// A job of index `index` with its seed from the study's; `baseline` marks the study's
/// baseline job (by position, never by a parameter's value).
pub(crate) fn job_def(
    spec: &StudySpec,
    index: u64,
    params: Value,
    depends_on: Option<u64>,
    baseline: bool,
) -> JobDef {
    JobDef {
        index,
        baseline,
        params,
        seed: job_seed(spec.seed, index),
        depends_on,
    }
}

/// Whether a job's parameters mark it as the study's baseline.
pub fn is_baseline(params: &Value) -> bool {
    params
        .get("baseline")
        .and_then(Value::as_bool)
        .unwrap_or(false)
}

/// The points of the spec's grid (first axis slowest); one empty point without a grid.
/// Built all at once: the reference that [`GridIndex`] is tested against.
#[cfg(test)]
pub(crate) fn grid_points(spec: &StudySpec) -> Vec<BTreeMap<String, Value>> {
    match &spec.grid {
        Some(g) => {
            let axes: Vec<(String, Vec<Value>)> = g
                .axis
                .iter()
                .enumerate()
                .map(|(i, a)| (a.name.clone(), axis_values(a, "", i).unwrap_or_default()))
                .collect();
            cartesian(&axes)
        }
        None => vec![BTreeMap::new()],
    }
}

/// Number of points of the spec's grid (1 without a grid).
pub(crate) fn grid_size(spec: &StudySpec) -> u64 {
    spec.grid
        .as_ref()
        .map(|g| {
            g.axis
                .iter()
                .enumerate()
                .map(|(i, a)| axis_len(a, "", i).unwrap_or(0))
                .product::<u64>()
        })
        .unwrap_or(1)
}

/// The spec's grid, addressed by point number (first axis slowest, as
/// [`grid_points`]), without building the other points.
pub(crate) struct GridIndex {
    axes: Vec<(String, Vec<Value>)>,
}

impl GridIndex {
    pub(crate) fn new(spec: &StudySpec) -> Self {
        GridIndex {
            axes: spec
                .grid
                .as_ref()
                .map(|g| {
                    g.axis
                        .iter()
                        .enumerate()
                        .map(|(i, a)| (a.name.clone(), axis_values(a, "", i).unwrap_or_default()))
                        .collect()
                })
                .unwrap_or_default(),
        }
    }

    /// Point `k` (mixed radix: the last axis fastest).
    pub(crate) fn point(&self, mut k: u64) -> BTreeMap<String, Value> {
        let mut m = BTreeMap::new();
        for (name, values) in self.axes.iter().rev() {
            let n = values.len().max(1) as u64;
            if let Some(v) = values.get((k % n) as usize) {
                m.insert(name.clone(), v.clone());
            }
            k /= n;
        }
        m
    }
}

/// A baseline job (index 0), then one job per grid point depending on it: the jobs
/// with indexes in `range`.
pub(crate) fn baseline_then_grid(spec: &StudySpec, range: std::ops::Range<u64>) -> Vec<JobDef> {
    let grid = GridIndex::new(spec);
    range
        .map(|index| {
            if index == 0 {
                job_def(spec, 0, json!({ "baseline": true }), None, true)
            } else {
                let p = grid.point(index - 1);
                job_def(
                    spec,
                    index,
                    Value::Object(p.into_iter().collect()),
                    Some(0),
                    false,
                )
            }
        })
        .collect()
}

#[cfg(test)]
fn cartesian(axes: &[(String, Vec<Value>)]) -> Vec<BTreeMap<String, Value>> {
    let mut out = vec![BTreeMap::new()];
    for (name, values) in axes {
        let mut next = Vec::with_capacity(out.len() * values.len());
        for base in &out {
            for v in values {
                let mut m = base.clone();
                m.insert(name.clone(), v.clone());
                next.push(m);
            }
        }
        out = next;
    }
    out
}

#[cfg(test)]
mod tests {
    use crate::spec::parse_spec;
    use serde_json::Value;

    /// Chunked enumeration gives the same jobs as all at once, and a grid's point k is
    /// the k-th point of the full cartesian product (first axis slowest).
    #[test]
    fn chunks_and_grid_index_match_the_full_enumeration() {
        let text = r#"
name = "g"
seed = 5
kind = "systematic"
trials = ["w.c3d"]
[[grid.axis]]
name = "segment"
values = ["pelvis", "thigh", "shank"]
[[grid.axis]]
name = "config"
values = ["anterior", "lateral"]
[[grid.axis]]
name = "theta_seg_deg"
min = -4
max = 4
step = 2
[[grid.axis]]
name = "theta_lat_deg"
values = [0, 3]
"#;
        let spec = parse_spec(text, "g.toml").unwrap();
        let all = crate::spec::enumerate(&spec);
        assert_eq!(all.len() as u64, 1 + 3 * 2 * 5 * 2);
        let points = super::grid_points(&spec);
        assert_eq!(points.len(), all.len() - 1);
        for (j, p) in all[1..].iter().zip(&points) {
            assert_eq!(j.params, Value::Object(p.clone().into_iter().collect()));
        }
        let mut chunked = Vec::new();
        let mut k = 0;
        while k < all.len() as u64 {
            chunked.extend(crate::spec::enumerate_range(&spec, k..k + 7));
            k += 7;
        }
        assert_eq!(chunked, all);
        assert!(crate::spec::enumerate_range(&spec, 100..200).is_empty());
    }

    const MC: &str = r#"name = "mc"
seed = 1
kind = "monte_carlo"
trials = ["walk.c3d"]
[monte_carlo]
n = 20
[monte_carlo.params.theta_seg_deg]
distribution = "uniform"
min = -12
max = 12
[monte_carlo.params.theta_lat_deg]
distribution = "uniform"
min = MIN
max = MAX
"#;

    /// Found by the fuzzer (`study/examples/fuzz.rs`, target study): `max =
    /// 1.7976931348623157e308` passed the finite-ends check, and drawing the first
    /// sample panicked in rand (`Uniform::new_inclusive: range overflow`).
    #[test]
    fn uniform_without_a_finite_width_is_refused() {
        for (min, max) in [
            ("-12", "1.7976931348623157e308"),
            ("0", "1.7976931348623157e308"),
            ("-1e308", "1e308"),
        ] {
            let t = MC.replace("MIN", min).replace("MAX", max);
            let e = parse_spec(&t, "mc.toml").unwrap_err().to_string();
            assert!(
                e.contains("mc.toml")
                    && e.contains("monte_carlo.params.theta_lat_deg")
                    && e.contains("finite max − min"),
                "{e}"
            );
        }
        for (min, max) in [
            ("-1e300", "1e300"),
            ("1.7976931348623157e308", "1.7976931348623157e308"),
        ] {
            let ok = MC.replace("MIN", min).replace("MAX", max);
            let spec = parse_spec(&ok, "mc.toml").unwrap();
            assert_eq!(crate::spec::enumerate(&spec).len(), 21);
        }
    }

    /// A grid axis from -1e308 to 1e308: `(max − min) / step` is infinite; cast to u64
    /// it saturated and `+ 1` overflowed (a panic with overflow checks, an empty axis
    /// — a study of no samples — without).
    #[test]
    fn grid_axis_with_an_infinite_span_is_refused() {
        let t = r#"name = "s"
seed = 1
kind = "systematic"
trials = ["walk.c3d"]
[[grid.axis]]
name = "segment"
values = ["pelvis"]
[[grid.axis]]
name = "config"
values = ["anterior"]
[[grid.axis]]
name = "theta_lat_deg"
values = [0.0]
[[grid.axis]]
name = "theta_seg_deg"
min = -1e308
max = 1e308
step = 1
"#;
        let e = parse_spec(t, "s.toml").unwrap_err().to_string();
        assert!(
            e.contains("s.toml")
                && e.contains("grid.axis[3] (theta_seg_deg).step")
                && e.contains("more than 10 million values"),
            "{e}"
        );
    }
}
