//! Other labs' marker names: a relabelled copy of the bundled walk with a marker-set
//! file (check-trial and a one-job validation through the queue give the built-in set's
//! metrics), `auto` that finds no set, and bad set files refused at submission.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use i2s_biomech::testdata::{bytes, relabel_points};
use i2s_coordinator::cli::{self, RunOptions};
use i2s_coordinator::queue::{self, QueueConfig};
use i2s_tests::coordinator_bin;
use i2s_worker::executor::PipelineExecutor;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Plug-in-Gait lower-body labels → OpenSim-style labels of another lab.
const RENAME: &[(&str, &str)] = &[
    ("LASI", "L.ASIS"),
    ("RASI", "R.ASIS"),
    ("LPSI", "L.PSIS"),
    ("RPSI", "R.PSIS"),
    ("LTHI", "L.Thigh"),
    ("RTHI", "R.Thigh"),
    ("LKNE", "L.Knee.Lat"),
    ("RKNE", "R.Knee.Lat"),
    ("LTIB", "L.Shank"),
    ("RTIB", "R.Shank"),
    ("LANK", "L.Ankle.Lat"),
    ("RANK", "R.Ankle.Lat"),
    ("LHEE", "L.Heel"),
    ("RHEE", "R.Heel"),
    ("LTOE", "L.Toe2"),
    ("RTOE", "R.Toe2"),
    // the trunk markers too: no built-in set fits the file any more
    ("C7", "Neck.C7"),
    ("CLAV", "Clavicle"),
];

/// The built-in lower-body set rewritten for the new labels (the wand landmarks named,
/// as a set with other labels must).
fn relabelled_set() -> String {
    let text = std::fs::read_to_string(repo().join("data/markersets/plug_in_gait_lower_body.toml"))
        .unwrap();
    let mut out = String::new();
    for line in text.lines() {
        let mut l = line.to_string();
        for (old, new) in RENAME {
            l = l.replace(&format!("\"{old}\""), &format!("\"{new}\""));
            if l.starts_with(&format!("{old} =")) {
                l = l.replacen(old, &format!("\"{new}\""), 1);
            }
        }
        out.push_str(&l);
        out.push('\n');
    }
    out = out.replace(
        "name = \"plug_in_gait_lower_body\"",
        "name = \"other_lab_lower_body\"",
    );
    out.push_str(
        "l_thigh = \"L.Thigh\"\nr_thigh = \"R.Thigh\"\nl_tibia = \"L.Shank\"\nr_tibia = \"R.Shank\"\n",
    );
    out
}

fn write_study(dir: &Path, name: &str, trial: &str, marker_set: &str) -> PathBuf {
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        format!(
            "name = \"{name}\"\nseed = 1\nkind = \"validation\"\ntrials = [\"{trial}\"]\n\
             [pipeline]\nmarker_set = \"{marker_set}\"\nfriction_model = \"actuators\"\n\
             body_mass = \"force_plates\"\n"
        ),
    )
    .unwrap();
    p
}

async fn one_job(dir: &Path, spec: PathBuf, name: &str) -> std::collections::BTreeMap<String, f64> {
    let db = dir.join(format!("{name}.db"));
    let opts = RunOptions {
        spec,
        db: db.clone(),
        workers: 1,
        listen: "127.0.0.1:0".into(),
        out_dir: Some(dir.join(format!("{name}-out"))),
        queue: QueueConfig::default(),
    };
    cli::run(opts, Arc::new(PipelineExecutor::default()))
        .await
        .unwrap();
    let pool = queue::open_read_only(&db).await.unwrap();
    let rows = queue::export(&pool, name, false).await.unwrap();
    assert_eq!(rows.len(), 1);
    rows[0]
        .metrics
        .iter()
        .filter_map(|(k, v)| v.map(|v| (k.clone(), v)))
        .collect()
}

fn check_trial(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(coordinator_bin())
        .arg("check-trial")
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_relabelled_walk_with_a_marker_set_file_gives_the_built_in_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("walk.c3d"), relabel_points(bytes(), RENAME)).unwrap();
    std::fs::write(d.join("other_lab.toml"), relabelled_set()).unwrap();
    std::fs::copy(
        repo().join("data/gait/overground_pig_fullbody.c3d"),
        d.join("bundled.c3d"),
    )
    .unwrap();
    let walk = d.join("walk.c3d").display().to_string();
    let set = d.join("other_lab.toml").display().to_string();

    // check-trial: no built-in set fits the relabelled file (non-zero exit, every set
    // with what it misses, how to go on); the set file fits; auto on the bundled file
    // takes the full-body set and says so.
    let (ok, _, err) = check_trial(&[&walk]);
    assert!(!ok, "auto accepted a file no built-in set fits");
    for n in [
        "walk.c3d",
        "plug_in_gait_full_body: misses",
        "plug_in_gait_lower_body: misses",
        "cluster_lower_body: misses",
        "LASI",
        "marker-set file",
    ] {
        assert!(err.contains(n), "message lacks {n:?}: {err}");
    }
    let (ok, out, err) = check_trial(&[&walk, "--marker-set", &set]);
    assert!(ok, "{err}");
    assert!(out.contains("marker set other_lab_lower_body"), "{out}");
    assert!(out.contains("trunk modelled"), "{out}");
    let bundled = d.join("bundled.c3d").display().to_string();
    let (ok, out, err) = check_trial(&[&bundled]);
    assert!(ok, "{err}");
    assert!(
        out.contains("marker set plug_in_gait_full_body (chosen by marker_set = auto)"),
        "{out}"
    );

    // One validation job each: the built-in set on the original file, the set file on the
    // relabelled one (shipped with the study as an input). Same metrics to 1e-9 (the
    // set keeps the file's marker order, so the arithmetic is the same: in fact equal).
    let a = one_job(
        d,
        write_study(d, "builtin", "bundled.c3d", "plug_in_gait_lower_body"),
        "builtin",
    )
    .await;
    let b = one_job(
        d,
        write_study(d, "from-file", "walk.c3d", "other_lab.toml"),
        "from-file",
    )
    .await;
    let timing = |k: &str| k.contains("time") || k.contains("native") || k.contains("reused");
    let mut compared = 0;
    for (k, va) in a.iter().filter(|(k, _)| !timing(k)) {
        let vb = b
            .get(k)
            .unwrap_or_else(|| panic!("{k} missing with the set file"));
        assert!((va - vb).abs() <= 1e-9, "{k}: {va} vs {vb}");
        compared += 1;
    }
    assert!(compared > 30 && a.contains_key("r_fz"), "{compared}: {a:?}");
    // The balanced trunk (no trunk markers) keeps the frontal plane: r Fy .66 and Mx .25
    // on this walk (README, "Other labs"). With the GRF prediction's liberal contact
    // windows deciding its stance frames they were .54 and −.22; the upright trunk alone
    // gives .23 and −.36.
    let (fy, mx) = (a["r_fy"], a["r_mx"]);
    assert!(fy > 0.6 && mx > 0.15, "balanced trunk: r Fy {fy}, Mx {mx}");
    // And README's lower-body rows are this job's numbers (printed to 3 decimals): a
    // change of a shared default that moves them fails here until README is re-measured.
    for (row, prefix) in [
        ("| bundled | balanced (lower body), r |", "r"),
        ("| bundled | balanced, e_R |", "eR"),
    ] {
        let readme = readme_row(row);
        for (c, want) in ["fx", "fy", "fz", "mx", "my", "mz"].iter().zip(readme) {
            let got = a[&format!("{prefix}_{c}")];
            assert!(
                (got - want).abs() <= 0.0005 + 1e-9,
                "README row {row:?}: {prefix}_{c} is {got:.4} now, README says {want}"
            );
        }
    }
}

/// The six numbers of the README table row that starts with `start`.
fn readme_row(start: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with(start))
        .unwrap_or_else(|| panic!("README has no row {start:?}"));
    let v: Vec<f64> = line[start.len()..]
        .split('|')
        .map(str::trim)
        .filter(|c| !c.is_empty())
        .map(|c| {
            let c = c.replace('\u{2212}', "-");
            c.parse().unwrap_or_else(|e| panic!("{start}: {c:?}: {e}"))
        })
        .collect();
    assert_eq!(v.len(), 6, "{start}: {v:?}");
    v
}
