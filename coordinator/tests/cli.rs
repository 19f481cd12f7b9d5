//! The coordinator binary on bad study files: exit non-zero, name file, field and
//! value, and write nothing to the database.

use std::path::Path;
use std::process::Command;

const GOOD: &str = r#"name = "cli"
seed = 3
kind = "systematic"
trials = ["walk.c3d"]
[[grid.axis]]
name = "theta_seg_deg"
min = -12
max = 12
step = 2
[[grid.axis]]
name = "segment"
values = ["thigh"]
[[grid.axis]]
name = "config"
values = ["anterior"]
[[grid.axis]]
name = "theta_lat_deg"
values = [0]
"#;

fn run_with(dir: &Path, text: &str) -> (bool, String) {
    let spec = dir.join("study.toml");
    std::fs::write(&spec, text).unwrap();
    let db = dir.join("q.db");
    let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .arg("run")
        .arg(&spec)
        .arg("--db")
        .arg(&db)
        .args(["--workers", "1"])
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[test]
fn bad_study_files_are_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("walk.c3d"), b"not really a c3d").unwrap();
    let cases: Vec<(String, Vec<&str>)> = vec![
        (format!("{GOOD}colour = \"red\"\n"), vec!["study.toml", "colour"]),
        (GOOD.replace("max = 12", "max = -14"), vec!["study.toml", "grid.axis[0]", "max", "-14", "empty grid"]),
        (GOOD.replace("step = 2", "step = 0"), vec!["study.toml", "step", "0", "> 0"]),
        (GOOD.replace("step = 2", "step = -1"), vec!["study.toml", "step", "-1"]),
        (
            "name = \"mc\"\nseed = 1\nkind = \"monte_carlo\"\ntrials = [\"walk.c3d\"]\n[monte_carlo]\nn = 0\n".into(),
            vec!["study.toml", "monte_carlo.n", "0"],
        ),
        (GOOD.replace("walk.c3d", "missing.c3d"), vec!["study.toml", "trials[0]", "missing.c3d"]),
        ("name = \"x\"\nseed = = 1\n".into(), vec!["study.toml", "line 2"]),
        (GOOD.replace("[[grid.axis]]", "[grid]\naxis = []\n[[nothing]]"), vec!["study.toml"]),
    ];
    for (text, needles) in cases {
        let (ok, err) = run_with(dir.path(), &text);
        assert!(!ok, "accepted a bad study file:\n{text}");
        for n in needles {
            assert!(err.contains(n), "message lacks {n:?}: {err}");
        }
        assert!(
            !dir.path().join("q.db").exists(),
            "database written for a bad study file"
        );
    }
}

/// A marker-set file with an unknown segment or a landmark on a missing marker, and a
/// "trial" that is no C3D, are refused at submission with the file, field and marker
/// named; nothing is enumerated (no database).
#[test]
fn bad_marker_set_files_and_trials_are_refused_at_submission() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("walk.c3d"), b"7 bytes").unwrap();
    let builtin = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../data/markersets/plug_in_gait_lower_body.toml"),
    )
    .unwrap();
    let study = "name = \"v\"\nseed = 1\nkind = \"validation\"\ntrials = [\"walk.c3d\"]\n\
                 [pipeline]\nmarker_set = \"lab.toml\"\n";
    let cases = [
        (
            builtin.replace(
                "LTHI = { segment = \"femur_l\"",
                "LTHI = { segment = \"thighbone_l\"",
            ),
            vec![
                "study.toml",
                "pipeline.marker_set",
                "lab.toml",
                "markers.LTHI.segment",
                "thighbone_l",
            ],
        ),
        (
            builtin.replace("l_knee = \"LKNE\"", "l_knee = \"LKNX\""),
            vec!["lab.toml", "landmarks.l_knee", "LKNX", "not in [markers]"],
        ),
        (
            builtin.replace("foot = true", "foot = false"),
            vec!["lab.toml", "no foot marker"],
        ),
    ];
    for (set, needles) in cases {
        std::fs::write(dir.path().join("lab.toml"), set).unwrap();
        let (ok, err) = run_with(dir.path(), study);
        assert!(!ok, "accepted a bad marker-set file");
        for n in needles {
            assert!(err.contains(n), "message lacks {n:?}: {err}");
        }
        assert!(!dir.path().join("q.db").exists(), "database written");
    }
    // A good set file, but the trial is 7 bytes: refused before anything is stored.
    std::fs::write(
        dir.path().join("lab.toml"),
        builtin.replace("name = \"plug_in_gait_lower_body\"", "name = \"lab\""),
    )
    .unwrap();
    let (ok, err) = run_with(dir.path(), study);
    assert!(!ok, "accepted a 7-byte trial");
    for n in ["trials[0]", "walk.c3d", "malformed"] {
        assert!(err.contains(n), "message lacks {n:?}: {err}");
    }
    assert!(!dir.path().join("q.db").exists(), "database written");
}

#[test]
fn unknown_study_and_missing_database_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["status", "nope", "--db"])
        .arg(dir.path().join("absent.db"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("absent.db") && err.contains("no such database"),
        "{err}"
    );
}

/// A systematic study naming a segment or configuration this build does not have is
/// refused with the file, axis and value named, before anything is written.
#[test]
fn systematic_axes_with_unknown_values_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("walk.c3d"), b"not really a c3d").unwrap();
    for (from, to, needle) in [
        ("\"thigh\"", "\"elbow\"", "elbow"),
        ("\"anterior\"", "\"medial\"", "medial"),
    ] {
        let (ok, err) = run_with(dir.path(), &GOOD.replace(from, to));
        assert!(!ok, "accepted {to}");
        for n in ["study.toml", "grid.axis", needle] {
            assert!(err.contains(n), "message lacks {n:?}: {err}");
        }
        assert!(!dir.path().join("q.db").exists(), "database written");
    }
}

/// A sensors' source low-pass that cannot exist at the trial's marker rate (at or above
/// half of it) is refused at submission with the trial, the setting and the rate named,
/// instead of being silently replaced by the filtered reference.
#[test]
fn a_source_cutoff_above_nyquist_is_refused_at_submission() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/gait/overground_pig_fullbody.c3d"),
        dir.path().join("walk.c3d"),
    )
    .unwrap();
    let text = format!("{GOOD}[pipeline]\nimu_source_cutoff_hz = 80.0\n");
    let (ok, err) = run_with(dir.path(), &text);
    assert!(!ok, "accepted a source cut-off above Nyquist");
    for n in [
        "trials[0]",
        "walk.c3d",
        "imu_source_cutoff_hz",
        "80",
        "marker rate (100 Hz)",
    ] {
        assert!(err.contains(n), "message lacks {n:?}: {err}");
    }
    assert!(!dir.path().join("q.db").exists(), "database written");
}
