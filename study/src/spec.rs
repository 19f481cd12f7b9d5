//! Study specs (TOML), their validation, normalization, identity hash and enumeration
//! into jobs.
//!
//! A spec names the study, its seed, its kind, its trial file(s), the sample space
//! (grid axes, or Monte Carlo N with per-parameter distributions) and the pipeline
//! settings. Unknown fields are refused; every error names the file, the field and the
//! value. The study's identity is the SHA-256 of the normalized spec, in which input
//! paths are replaced by the content hashes of the files: a moved file is the same
//! study, a changed file is a different one.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{json, Value};
use sha2::{Digest, Sha256};

use crate::kinds::{self, Kind};
use crate::{Error, Result};

use crate::sample::spec_err;
pub use crate::sample::{job_seed, splitmix64};
pub use crate::schema::*;

/// An input file of a study, read and hashed.
#[derive(Debug, Clone)]
pub struct InputBlob {
    /// `trial` or `model`.
    pub role: String,
    /// The path as written in the spec.
    pub name: String,
    pub sha256: String,
    pub content: Vec<u8>,
}

/// A validated spec, its inputs, normalized form and hash: ready to be stored.
#[derive(Debug, Clone)]
pub struct PreparedStudy {
    pub spec: StudySpec,
    pub spec_toml: String,
    pub normalized: Value,
    pub hash: String,
    pub inputs: Vec<InputBlob>,
    pub job_count: u64,
}

/// SHA-256 of bytes, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// Parses and validates a spec's text. `file` is used in messages only.
pub fn parse_spec(text: &str, file: &str) -> Result<StudySpec> {
    let spec: StudySpec = toml::from_str(text).map_err(|e| {
        let mut msg = e.message().to_string();
        if let Some(span) = e.span() {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            let snippet = text[span.clone()].trim();
            msg = if snippet.is_empty() {
                format!("line {line}: {msg}")
            } else {
                format!("line {line}: {msg} (at `{snippet}`)")
            };
        }
        Error::Spec(format!("{file}: {msg}"))
    })?;
    if kinds::lookup(&spec.kind).is_none() {
        // Name the line as the parser does for its own errors.
        let line = text
            .lines()
            .position(|l| l.trim_start().starts_with("kind") && l.contains('='))
            .map(|i| format!("line {}: ", i + 1))
            .unwrap_or_default();
        return Err(Error::Spec(format!(
            "{file}: {line}{}",
            unknown_kind(&spec.kind)
        )));
    }
    validate(&spec, file)?;
    Ok(spec)
}

/// Checks a parsed spec; every error names file, field and value.
pub fn validate(spec: &StudySpec, file: &str) -> Result<()> {
    if spec.name.trim().is_empty()
        || !spec
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    {
        return Err(spec_err(
            file,
            "name",
            format!("{:?}", spec.name),
            "must be non-empty and use only letters, digits, '-', '_' and '.'",
        ));
    }
    if spec.trials.is_empty() {
        return Err(spec_err(
            file,
            "trials",
            "[]",
            "needs at least one trial file",
        ));
    }
    if spec.priority == 0 {
        return Err(spec_err(file, "priority", 0, "must be at least 1"));
    }
    if spec.max_attempts == 0 {
        return Err(spec_err(file, "max_attempts", 0, "must be at least 1"));
    }
    if let Some(m) = spec.subject.mass_kg {
        if !(m.is_finite() && m > 0.0) {
            return Err(spec_err(file, "subject.mass_kg", m, "must be a number > 0"));
        }
    }
    if let Some(h) = spec.subject.height_m {
        if !(h.is_finite() && h > 0.3 && h < 3.0) {
            return Err(spec_err(
                file,
                "subject.height_m",
                h,
                "must be in metres, 0.3 … 3",
            ));
        }
    }
    spec.pipeline
        .validate()
        .map_err(|e| Error::Spec(format!("{file}: {e}")))?;
    let kind = spec
        .kind()
        .map_err(|_| Error::Spec(format!("{file}: {}", unknown_kind(&spec.kind))))?;
    if kind.has_baseline() && spec.trials.len() != 1 {
        return Err(spec_err(
            file,
            "trials",
            spec.trials.len(),
            &format!(
                "a `{}` study compares with its baseline on one trial: give exactly one",
                spec.kind
            ),
        ));
    }
    kind.validate(spec, file)
}

fn unknown_kind(kind: &str) -> String {
    format!(
        "field `kind` = {kind:?}: unknown study kind (known: {})",
        kinds::names().join(", ")
    )
}

impl<I, P> crate::schema::Spec<I, P> {
    /// The spec's kind from the registry; an error names the field and the known kinds.
    pub fn kind(&self) -> Result<&'static dyn Kind> {
        kinds::lookup(&self.kind).ok_or_else(|| Error::Spec(unknown_kind(&self.kind)))
    }
}

/// Enumerates a validated spec into jobs (the kind's enumeration). Deterministic:
/// depends only on the spec.
pub fn enumerate(spec: &StudySpec) -> Vec<JobDef> {
    enumerate_range(spec, 0..job_count(spec))
}

/// The jobs with indexes in `range` (clipped to the study), built without the others.
pub fn enumerate_range(spec: &StudySpec, range: std::ops::Range<u64>) -> Vec<JobDef> {
    spec.kind()
        .map(|k| {
            let end = range.end.min(k.job_count(spec));
            k.jobs(spec, range.start.min(end)..end)
        })
        .unwrap_or_default()
}

/// Number of jobs a validated spec enumerates to, without building them.
pub fn job_count(spec: &StudySpec) -> u64 {
    spec.kind().map(|k| k.job_count(spec)).unwrap_or(0)
}

/// Reads a study file and every input it names (relative to the file's folder).
/// Errors name the file, field and path; nothing is written anywhere.
pub fn read_study_file(path: &Path) -> Result<(String, BTreeMap<String, Vec<u8>>)> {
    read_study_file_within(path, &InputPolicy::anywhere())
}

/// Which local files a study may name when its inputs are sent to a coordinator
/// (whose clients can download them): by default only files inside the study file's
/// folder, after resolving `..` and symbolic links, plus any `roots`. An absolute path,
/// a `../..` or a symbolic link that leads elsewhere is refused unless `anywhere`.
#[derive(Debug, Clone, Default)]
pub struct InputPolicy {
    /// Further folders inputs may lie in (`--input-root`).
    pub roots: Vec<std::path::PathBuf>,
    /// Accept any path (`--allow-outside-paths`).
    pub anywhere: bool,
}

impl InputPolicy {
    /// No restriction (a local `run`, whose inputs stay on this machine).
    pub fn anywhere() -> Self {
        InputPolicy {
            roots: Vec::new(),
            anywhere: true,
        }
    }

    /// Refuses `resolved` (the path `p` of `field` as written) unless it lies in the
    /// study's folder `dir` or a root.
    fn check(&self, file: &str, field: &str, p: &Path, dir: &Path, resolved: &Path) -> Result<()> {
        if self.anywhere {
            return Ok(());
        }
        let canon = |q: &Path| std::fs::canonicalize(q).map_err(|e| Error::io(q.to_path_buf(), e));
        let real = canon(resolved)?;
        let mut allowed = vec![canon(if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        })?];
        for r in &self.roots {
            allowed.push(canon(r)?);
        }
        if allowed.iter().any(|a| real.starts_with(a)) {
            return Ok(());
        }
        Err(spec_err(
            file,
            field,
            format!("{:?}", p.display().to_string()),
            &format!(
                "resolves to {}, outside the study's folder {}{}: its content would be \
                 uploaded to the coordinator, where its clients can download it. Move the \
                 file into the study's folder, name a folder it may come from with \
                 --input-root, or pass --allow-outside-paths",
                real.display(),
                allowed[0].display(),
                if allowed.len() > 1 {
                    " and the --input-root folders"
                } else {
                    ""
                }
            ),
        ))
    }
}

/// [`read_study_file`], refusing inputs outside what `policy` allows.
pub fn read_study_file_within(
    path: &Path,
    policy: &InputPolicy,
) -> Result<(String, BTreeMap<String, Vec<u8>>)> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path.to_path_buf(), e))?;
    let spec = parse_spec(&text, &file)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut inputs = BTreeMap::new();
    let named = spec
        .trials
        .iter()
        .enumerate()
        .map(|(i, p)| (format!("trials[{i}]"), p))
        .chain(
            spec.model_files
                .iter()
                .enumerate()
                .map(|(i, p)| (format!("model_files[{i}]"), p)),
        );
    let marker_set_file = match spec.pipeline.marker_set_choice()? {
        crate::settings::MarkerSetChoice::File(p) => Some(std::path::PathBuf::from(p)),
        _ => None,
    };
    let named = named.chain(
        marker_set_file
            .as_ref()
            .map(|p| ("pipeline.marker_set".to_string(), p)),
    );
    for (field, p) in named {
        let resolved = if p.is_absolute() {
            p.clone()
        } else {
            dir.join(p)
        };
        if !resolved.exists() {
            // Reported below with the field, as before.
        } else {
            policy.check(&file, &field, p, dir, &resolved)?;
        }
        let bytes = std::fs::read(&resolved).map_err(|e| {
            spec_err(
                &file,
                &field,
                format!("{:?}", p.display().to_string()),
                &format!("cannot read {}: {e}", resolved.display()),
            )
        })?;
        inputs.insert(p.display().to_string(), bytes);
    }
    Ok((text, inputs))
}

/// Validates a spec's text against the given input contents (keyed by the paths as
/// written), normalizes it and computes its identity hash.
pub fn prepare(
    spec_toml: &str,
    file: &str,
    contents: &BTreeMap<String, Vec<u8>>,
) -> Result<PreparedStudy> {
    let spec = parse_spec(spec_toml, file)?;
    let mut inputs = Vec::new();
    let mut add = |role: &str, field: String, p: &Path| -> Result<Value> {
        let key = p.display().to_string();
        let content = contents.get(&key).ok_or_else(|| {
            spec_err(
                file,
                &field,
                format!("{key:?}"),
                "the file's content was not supplied with the study",
            )
        })?;
        let sha = sha256_hex(content);
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| key.clone());
        inputs.push(InputBlob {
            role: role.into(),
            name: name.clone(),
            sha256: sha.clone(),
            content: content.clone(),
        });
        Ok(json!({ "name": name, "sha256": sha }))
    };
    let trials: Vec<Value> = spec
        .trials
        .iter()
        .enumerate()
        .map(|(i, p)| add("trial", format!("trials[{i}]"), p))
        .collect::<Result<_>>()?;
    let models: Vec<Value> = spec
        .model_files
        .iter()
        .enumerate()
        .map(|(i, p)| add("model", format!("model_files[{i}]"), p))
        .collect::<Result<_>>()?;
    // A marker-set file: checked here (file, field and marker named), shipped as an
    // input, and named by its hash in the stored spec.
    let marker_set_sha = match spec.pipeline.marker_set_choice()? {
        crate::settings::MarkerSetChoice::File(path) => {
            let p = Path::new(path);
            let v = add("marker_set", "pipeline.marker_set".into(), p)?;
            let content = &contents[&p.display().to_string()];
            let text = std::str::from_utf8(content).map_err(|_| {
                spec_err(
                    file,
                    "pipeline.marker_set",
                    format!("{path:?}"),
                    "not UTF-8 text",
                )
            })?;
            i2s_biomech::trial::MarkerSet::from_file_text(text, path)
                .map_err(|e| Error::Spec(format!("{file}: field `pipeline.marker_set`: {e}")))?;
            v["sha256"].as_str().map(str::to_string)
        }
        _ => None,
    };
    if let Some(g) = &spec.grid {
        for (i, a) in g.axis.iter().enumerate() {
            if a.name != "marker_set" {
                continue;
            }
            for v in a.values.iter().flatten() {
                if let Some(t) = v.as_str() {
                    if let Ok(crate::settings::MarkerSetChoice::File(_)) =
                        crate::settings::MarkerSetChoice::of(t)
                    {
                        return Err(spec_err(
                            file,
                            &format!("grid.axis[{i}] (marker_set).values"),
                            format!("{t:?}"),
                            "a marker-set file goes in [pipeline] marker_set; grid values \
                             name built-in sets or auto",
                        ));
                    }
                }
            }
        }
    }
    let mut normalized =
        serde_json::to_value(&spec).map_err(|e| Error::Spec(format!("{file}: {e}")))?;
    normalized["trials"] = Value::Array(trials);
    normalized["model_files"] = Value::Array(models);
    if let Some(sha) = marker_set_sha {
        normalized["pipeline"]["marker_set"] = Value::String(format!("file:{sha}"));
    }
    let hash = spec_hash(&normalized);
    let job_count = job_count(&spec);
    Ok(PreparedStudy {
        spec,
        spec_toml: spec_toml.to_string(),
        normalized,
        hash,
        inputs,
        job_count,
    })
}

/// The submission check (`submit` and `run`, before anything is stored): reads every
/// trial's C3D and resolves its marker set — the `[pipeline]` one and each value of a
/// `marker_set` grid axis. A corrupt file, or a trial without the required markers of
/// its set, is refused with the file named (for `auto`: each built-in set and what the
/// trial misses of it). Returns one line per trial and set: which set it uses.
pub fn check_trials(p: &PreparedStudy) -> Result<Vec<String>> {
    let settings = &p.spec.pipeline;
    let mut choices = Vec::new();
    if let Some(g) = &p.spec.grid {
        for a in g.axis.iter().filter(|a| a.name == "marker_set") {
            for v in a.values.iter().flatten() {
                if let Some(t) = v.as_str() {
                    if !choices.iter().any(|c| c == t) {
                        choices.push(t.to_string());
                    }
                }
            }
        }
    }
    if choices.is_empty() {
        choices.push(settings.marker_set.clone());
    }
    let set_file = p.inputs.iter().find(|i| i.role == "marker_set");
    let imu = settings.imu_setup(i2s_biomech::imu::Configuration::Anterior);
    let mut notes = Vec::new();
    for (k, (blob, path)) in p
        .inputs
        .iter()
        .filter(|i| i.role == "trial")
        .zip(&p.spec.trials)
        .enumerate()
    {
        let source = path.display().to_string();
        let trial = i2s_biomech::trial::Trial::from_c3d_bytes(
            &blob.content,
            &source,
            &settings.trial_options(),
        )
        .map_err(|e| Error::Spec(format!("trials[{k}]: {e}")))?;
        // The sensors' source low-pass must exist at this trial's marker rate.
        i2s_biomech::tracking::pipeline::source_cutoff(&imu, trial.marker_rate_hz)
            .map_err(|e| Error::Spec(format!("trials[{k}]: {source}: [pipeline] {e}")))?;
        for choice in &choices {
            let s = crate::settings::PipelineSettings {
                marker_set: choice.clone(),
                ..settings.clone()
            };
            let set = s
                .marker_set_with(
                    &|| Ok(i2s_biomech::trial::MarkerSet::auto(&trial)?),
                    &|path| match set_file {
                        Some(f) => {
                            Ok((path.to_string(), String::from_utf8_lossy(&f.content).into()))
                        }
                        None => Err(Error::input(format!(
                            "marker-set file {path:?} not supplied"
                        ))),
                    },
                )
                .map_err(|e| Error::Spec(format!("trials[{k}]: {e}")))?;
            let missing = set.missing_in(&trial);
            if !missing.is_empty() {
                return Err(Error::Spec(format!(
                    "trials[{k}]: {source}: lacks markers of marker set {}: {}",
                    set.name,
                    missing.join(", ")
                )));
            }
            notes.push(format!(
                "{source}: marker set {}{}",
                set.name,
                if choice == crate::settings::AUTO {
                    " (chosen by marker_set = auto)"
                } else {
                    ""
                }
            ));
        }
    }
    Ok(notes)
}

/// JSON with object keys sorted (serde_json's default map is ordered by key).
/// A study's identity: the SHA-256 of its normalized spec's canonical JSON.
pub fn spec_hash(normalized: &Value) -> String {
    sha256_hex(canonical_json(normalized).as_bytes())
}

/// A stored Monte Carlo spec with `[monte_carlo] n` raised ([`extend_monte_carlo`]).
pub struct ExtendedSpec {
    /// The stored spec with the new n, as [`prepare`] would normalize its file.
    pub normalized: Value,
    pub hash: String,
    pub old_n: u64,
    /// The extended study, to enumerate its new jobs ([`enumerate_range`]).
    pub spec: StudySpec,
}

/// Raises N of the stored Monte Carlo spec `spec_json` (study `name`) to `n`. Samples are
/// per index, so the first jobs equal the stored ones; the hash is the one [`prepare`]
/// gives the study file with `n` set to the new value.
pub fn extend_monte_carlo(spec_json: &str, name: &str, n: u64) -> Result<ExtendedSpec> {
    let mut stored: StoredSpec = serde_json::from_str(spec_json)
        .map_err(|e| Error::Spec(format!("study `{name}`: stored spec: {e}")))?;
    let Some(mc) = stored.monte_carlo.as_mut() else {
        return Err(Error::Spec(format!(
            "study `{name}` is a `{}` study: only a Monte Carlo study (`[monte_carlo] n`) can be extended",
            stored.kind
        )));
    };
    let old_n = mc.n;
    if n <= old_n {
        return Err(Error::Spec(format!(
            "study `{name}`: --n {n} must exceed the stored monte_carlo.n = {old_n}; nothing was changed"
        )));
    }
    mc.n = n;
    let normalized =
        serde_json::to_value(&stored).map_err(|e| Error::Spec(format!("study `{name}`: {e}")))?;
    Ok(ExtendedSpec {
        hash: spec_hash(&normalized),
        normalized,
        old_n,
        spec: stored_study_spec(&stored, name)?,
    })
}

/// The study of a stored spec (`spec_json` of the queue), as far as enumerating its
/// jobs needs it: kind, seed and sample space; the inputs only by name.
pub fn study_spec_from_stored(spec_json: &str, name: &str) -> Result<StudySpec> {
    let stored: StoredSpec = serde_json::from_str(spec_json)
        .map_err(|e| Error::Spec(format!("study `{name}`: stored spec: {e}")))?;
    stored_study_spec(&stored, name)
}

fn stored_study_spec(stored: &StoredSpec, name: &str) -> Result<StudySpec> {
    let names =
        |v: &[crate::schema::StoredInput]| v.iter().map(|i| i.name.clone().into()).collect();
    Ok(StudySpec {
        name: stored.name.clone(),
        seed: stored.seed,
        kind: stored.kind.clone(),
        trials: names(&stored.trials),
        model_files: names(&stored.model_files),
        priority: stored.priority,
        max_attempts: stored.max_attempts,
        subject: stored.subject.clone(),
        grid: stored.grid.clone(),
        monte_carlo: stored.monte_carlo.clone(),
        pipeline: serde_json::from_value(Value::Object(stored.pipeline.clone()))
            .map_err(|e| Error::Spec(format!("study `{name}`: stored [pipeline]: {e}")))?,
    })
}

pub fn canonical_json(v: &Value) -> String {
    // serde_json::Map is a BTreeMap without the preserve_order feature.
    serde_json::to_string(v).expect("JSON values serialize")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 15: a study sent to a coordinator names only files in its folder (or an
    /// --input-root): an absolute path, `..` and a symbolic link leading out are refused.
    #[test]
    fn inputs_outside_the_study_folder_are_refused_unless_allowed() {
        let tmp = tempfile::tempdir().unwrap();
        let study_dir = tmp.path().join("study");
        let outside = tmp.path().join("secret");
        std::fs::create_dir_all(study_dir.join("trials")).unwrap();
        std::fs::create_dir_all(&outside).unwrap();
        std::fs::write(study_dir.join("trials/walk.c3d"), b"walk").unwrap();
        std::fs::write(outside.join("passwd"), b"root:x:0:0").unwrap();
        #[cfg(unix)]
        std::os::unix::fs::symlink(outside.join("passwd"), study_dir.join("link.c3d")).unwrap();
        let spec = |trial: &str| {
            let f = study_dir.join("s.toml");
            std::fs::write(&f, BASE.replace("\"walk.c3d\"", &format!("{:?}", trial))).unwrap();
            f
        };
        let confined = InputPolicy::default();
        let f = spec("trials/walk.c3d");
        read_study_file_within(&f, &confined).unwrap();
        let abs = outside.join("passwd").display().to_string();
        let mut refused = vec!["../secret/passwd", abs.as_str()];
        if cfg!(unix) {
            refused.push("link.c3d");
        }
        for bad in refused {
            let f = spec(bad);
            let e = read_study_file_within(&f, &confined)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("trials[0]") && e.contains("outside the study's folder"),
                "{bad}: {e}"
            );
            read_study_file_within(&f, &InputPolicy::anywhere()).unwrap();
            let rooted = InputPolicy {
                roots: vec![outside.clone()],
                anywhere: false,
            };
            read_study_file_within(&f, &rooted).unwrap();
        }
    }

    const BASE: &str = r#"
name = "t"
seed = 7
kind = "systematic"
trials = ["walk.c3d"]
[[grid.axis]]
name = "segment"
values = ["pelvis", "thigh"]
[[grid.axis]]
name = "theta_seg_deg"
min = -12
max = 12
step = 2
[[grid.axis]]
name = "config"
values = ["anterior"]
[[grid.axis]]
name = "theta_lat_deg"
values = [0.0]
"#;

    fn contents() -> BTreeMap<String, Vec<u8>> {
        BTreeMap::from([("walk.c3d".to_string(), b"abc".to_vec())])
    }

    #[test]
    fn grid_enumeration_has_baseline_first_and_all_points() {
        let spec = parse_spec(BASE, "s.toml").unwrap();
        let jobs = enumerate(&spec);
        assert_eq!(jobs.len(), 1 + 2 * 13);
        assert_eq!(job_count(&spec), jobs.len() as u64);
        assert!(jobs[0].baseline && jobs[0].depends_on.is_none());
        assert!(jobs[1..].iter().all(|j| j.depends_on == Some(0)));
        let p = |seg: &str, t: f64| json!({"segment": seg, "theta_seg_deg": t, "config": "anterior", "theta_lat_deg": 0.0});
        assert_eq!(jobs[1].params, p("pelvis", -12.0));
        assert_eq!(jobs[26].params, p("thigh", 12.0));
        // No duplicated samples.
        let set: std::collections::BTreeSet<String> =
            jobs.iter().map(|j| j.params.to_string()).collect();
        assert_eq!(set.len(), jobs.len());
    }

    /// The baseline is job 0 by position: a parameter named `baseline` marks nothing.
    #[test]
    fn baseline_is_by_position_not_by_parameter() {
        let t = format!("{BASE}[[grid.axis]]\nname = \"baseline\"\nvalues = [true, false]\n");
        let jobs = enumerate(&parse_spec(&t, "s.toml").unwrap());
        assert!(jobs[0].baseline);
        assert!(jobs[1..]
            .iter()
            .all(|j| !j.baseline && j.depends_on == Some(0)));
        assert!(
            jobs.iter()
                .filter(|j| j.params["baseline"] == json!(true))
                .count()
                > 1
        );
    }

    #[test]
    fn fractional_steps_reach_the_end() {
        let t = r#"name = "f"
seed = 1
kind = "foot_posture"
trials = ["walk.c3d"]
[[grid.axis]]
name = "apf_deg"
min = -15
max = 15
step = 2.5
[[grid.axis]]
name = "sev_deg"
min = -15
max = 15
step = 2.5
"#;
        let spec = parse_spec(t, "f.toml").unwrap();
        assert_eq!(enumerate(&spec).len(), 1 + 169);
    }

    #[test]
    fn monte_carlo_is_deterministic_per_index() {
        let t = r#"name = "mc"
seed = 11
kind = "monte_carlo"
trials = ["walk.c3d"]
[monte_carlo]
n = 50
[monte_carlo.params.theta_seg_deg]
distribution = "uniform"
min = -12
max = 12
[monte_carlo.params.theta_lat_deg]
distribution = "uniform"
min = -6
max = 6
[monte_carlo.params.config]
distribution = "choice"
values = ["anterior", "lateral"]
"#;
        let spec = parse_spec(t, "mc.toml").unwrap();
        let a = enumerate(&spec);
        let b = enumerate(&spec);
        assert_eq!(a, b);
        assert_eq!(a.len(), 51);
        for j in &a[1..] {
            for sensor in crate::i2s::LOWER_BODY_MOUNTS {
                let th = j.params[format!("{sensor}_theta_seg_deg")]
                    .as_f64()
                    .unwrap();
                assert!((-12.0..=12.0).contains(&th));
                let tl = j.params[format!("{sensor}_theta_lat_deg")]
                    .as_f64()
                    .unwrap();
                assert!((-6.0..=6.0).contains(&tl));
            }
            assert!(["anterior", "lateral"].contains(&j.params["config"].as_str().unwrap()));
        }
        // Sample k is the same whatever n is.
        let fewer = parse_spec(&t.replace("n = 50", "n = 10"), "mc.toml").unwrap();
        assert_eq!(enumerate(&fewer)[..], a[..11]);
        // Different indices draw differently.
        assert_ne!(a[1].params, a[2].params);
    }

    /// What the queue stores and sends with every job reads back as the typed stored
    /// spec: inputs by name and hash, the subject and the `[pipeline]` table.
    #[test]
    fn normalized_spec_reads_as_the_stored_spec() {
        let text = format!(
            "{BASE}[subject]\nmass_kg = 61.5\n[pipeline]\nfriction_model = \"actuators\"\n"
        );
        let p = prepare(&text, "s.toml", &contents()).unwrap();
        let wire = canonical_json(&p.normalized);
        let s: StoredSpec = serde_json::from_str(&wire).unwrap();
        assert_eq!(
            (s.name.as_str(), s.seed, s.kind.as_str()),
            ("t", 7, "systematic")
        );
        assert_eq!(
            s.trials,
            vec![StoredInput {
                name: "walk.c3d".into(),
                sha256: sha256_hex(b"abc")
            }]
        );
        assert_eq!(s.subject.mass_kg, Some(61.5));
        assert_eq!(s.grid, p.spec.grid);
        let settings = crate::settings::job_settings(&s.pipeline, &json!({})).unwrap();
        assert_eq!(settings, p.spec.pipeline);
        assert_eq!(
            settings.friction_model,
            crate::settings::FrictionModel::Actuators
        );
    }

    #[test]
    fn hash_ignores_paths_but_not_content() {
        let a = prepare(BASE, "s.toml", &contents()).unwrap();
        let moved = BASE.replace("walk.c3d", "../elsewhere/walk.c3d");
        let b = prepare(
            &moved,
            "s.toml",
            &BTreeMap::from([("../elsewhere/walk.c3d".to_string(), b"abc".to_vec())]),
        )
        .unwrap();
        assert_eq!(a.hash, b.hash);
        let c = prepare(
            BASE,
            "s.toml",
            &BTreeMap::from([("walk.c3d".to_string(), b"abd".to_vec())]),
        )
        .unwrap();
        assert_ne!(a.hash, c.hash);
        let d = prepare(&BASE.replace("seed = 7", "seed = 8"), "s.toml", &contents()).unwrap();
        assert_ne!(a.hash, d.hash);
    }

    fn err(t: &str) -> String {
        parse_spec(t, "bad.toml").unwrap_err().to_string()
    }

    #[test]
    fn bad_specs_name_file_field_and_value() {
        let e = err(&format!("{BASE}\nfrobnicate = 3\n"));
        assert!(e.contains("bad.toml") && e.contains("frobnicate"), "{e}");
        let e = err(&BASE.replace("step = 2", "step = 0"));
        assert!(
            e.contains("bad.toml") && e.contains("step") && e.contains("= 0"),
            "{e}"
        );
        let e = err(&BASE.replace("max = 12", "max = -20"));
        assert!(e.contains("empty grid") && e.contains("-20"), "{e}");
        let e = err(&BASE.replace("values = [\"pelvis\", \"thigh\"]", "values = []"));
        assert!(e.contains("values") && e.contains("empty"), "{e}");
        let e = err("name = \"x\"\nseed = 1\nkind = \"monte_carlo\"\ntrials = [\"a\"]\n[monte_carlo]\nn = 0\n");
        assert!(e.contains("monte_carlo.n") && e.contains("= 0"), "{e}");
        let e = err("name = \"x\"\nseed = = 1\n");
        assert!(e.contains("bad.toml") && e.contains("line 2"), "{e}");
        let e = err(&BASE.replace("kind = \"systematic\"", "kind = \"sideways\""));
        assert!(
            e.contains("bad.toml: line 4:") && e.contains("sideways") && e.contains("monte_carlo"),
            "{e}"
        );
        let e = err(&format!("{BASE}\n[pipeline]\nrecruitment_exponent = 5\n"));
        assert!(
            e.contains("pipeline.recruitment_exponent") && e.contains('5'),
            "{e}"
        );
    }

    /// Every study the repository ships parses and validates (its trial files are only
    /// needed at submission).
    #[test]
    fn shipped_studies_are_valid() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                let text = std::fs::read_to_string(&p).unwrap();
                parse_spec(&text, &p.display().to_string())
                    .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                n += 1;
            }
        }
        assert!(n >= 4, "{n} studies in {}", dir.display());
    }

    #[test]
    fn validation_and_foot_posture_axes_must_be_read() {
        let validation = |axis: &str, values: &str| {
            format!(
                "name = \"v\"\nseed = 1\nkind = \"validation\"\ntrials = [\"a.c3d\"]\n\
                 [[grid.axis]]\nname = \"{axis}\"\nvalues = {values}\n"
            )
        };
        assert!(parse_spec(
            &validation("friction_model", r#"["cone", "actuators"]"#),
            "v.toml"
        )
        .is_ok());
        // A misspelt setting would run the same job twice under two labels.
        let e = err(&validation("friction_modle", r#"["cone", "actuators"]"#));
        assert!(
            e.contains("grid.axis[0].name")
                && e.contains("friction_modle")
                && e.contains("friction_model"),
            "{e}"
        );
        // A value the setting does not take names the axis and the value.
        let e = err(&validation("friction_model", r#"["cone", "sphere"]"#));
        assert!(
            e.contains("grid.axis[0] (friction_model).values") && e.contains("sphere"),
            "{e}"
        );
        let e = err(&validation("recruitment_exponent", "[3, 7]"));
        assert!(e.contains("recruitment_exponent") && e.contains('7'), "{e}");
        let posture = |axes: &str| {
            format!("name = \"f\"\nseed = 1\nkind = \"foot_posture\"\ntrials = [\"a.c3d\"]\n{axes}")
        };
        let apf = "[[grid.axis]]\nname = \"apf_deg\"\nvalues = [0, 5]\n";
        let sev = "[[grid.axis]]\nname = \"sev_deg\"\nvalues = [0, 5]\n";
        assert!(parse_spec(&posture(&format!("{apf}{sev}")), "f.toml").is_ok());
        let e = err(&posture(apf));
        assert!(e.contains("sev_deg") && e.contains("foot_posture"), "{e}");
        let e = err(&posture(&format!(
            "{apf}{sev}[[grid.axis]]\nname = \"tilt\"\nvalues = [1]\n"
        )));
        assert!(e.contains("grid.axis[2].name") && e.contains("tilt"), "{e}");
        let sev_words = "[[grid.axis]]\nname = \"sev_deg\"\nvalues = [\"x\"]\n";
        let e = err(&posture(&format!("{apf}{sev_words}")));
        assert!(
            e.contains("grid.axis[1] (sev_deg).values") && e.contains("numbers"),
            "{e}"
        );
        // A marker set this build does not ship, in [pipeline] or on an axis.
        let e = err(&format!(
            "{}[pipeline]\nmarker_set = \"nonexistent\"\n",
            validation("friction_model", r#"["cone"]"#)
        ));
        assert!(e.contains("marker_set") && e.contains("nonexistent"), "{e}");
        let e = err(&validation(
            "marker_set",
            r#"["plug_in_gait_lower_body", "nonexistent"]"#,
        ));
        assert!(
            e.contains("grid.axis[0] (marker_set).values") && e.contains("nonexistent"),
            "{e}"
        );
        // A long range is checked by its ends and first step: a non-integer step of an
        // integer setting is refused.
        let range = |step: &str| {
            format!(
                "name = \"v\"\nseed = 1\nkind = \"validation\"\ntrials = [\"a.c3d\"]\n\
                 [[grid.axis]]\nname = \"max_gap_frames\"\nmin = 0\nmax = 100000\nstep = {step}\n"
            )
        };
        let e = err(&range("0.5"));
        assert!(e.contains("max_gap_frames") && e.contains("0.5"), "{e}");
        assert!(parse_spec(&range("1"), "v.toml").is_ok());
    }
}
