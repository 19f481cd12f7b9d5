//! The real pipeline through the queue: `run` on the shipped validation study (the
//! bundled trial, four variants) with two local workers over loopback gRPC.

use std::path::PathBuf;
use std::sync::Arc;

use i2s_coordinator::cli::{self, RunOptions};
use i2s_coordinator::queue::{self, JobState, QueueConfig};
use i2s_worker::executor::PipelineExecutor;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn validation_study_runs_end_to_end_with_artifacts() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("v.db");
    let opts = RunOptions {
        spec: repo().join("studies/validation.toml"),
        db: db.clone(),
        workers: 2,
        listen: "127.0.0.1:0".into(),
        out_dir: Some(dir.path().join("out")),
        queue: QueueConfig::default(),
    };
    let s = cli::run(opts.clone(), Arc::new(PipelineExecutor::default()))
        .await
        .unwrap();
    assert_eq!(s.study.count(JobState::Done), 6, "{:?}", s.study);
    // One SVG of predicted vs measured curves per job, next to the results.
    assert_eq!(s.plots.len(), 6, "{:?}", s.plots);
    for p in &s.plots {
        assert!(
            p.starts_with(dir.path().join("out").join("plots")),
            "{}",
            p.display()
        );
        let svg = std::fs::read_to_string(p).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("Fz / BW"),
            "{}",
            p.display()
        );
    }
    let pool = queue::open_read_only(&db).await.unwrap();
    let rows = queue::export(&pool, "validation", true).await.unwrap();
    let mut variants = std::collections::BTreeSet::new();
    for r in &rows {
        variants.insert(r.params.to_string());
        for name in [
            "r_fx",
            "r_fz",
            "eR_fz",
            "r_fz_left",
            "r_fz_right",
            "frames_with_residuals",
        ] {
            assert!(
                r.metrics.get(name).copied().flatten().is_some(),
                "job {} lacks {name}",
                r.index
            );
        }
        // Vertical force is predicted well on this walk (measured: r ≈ 0.95 on both feet).
        assert!(r.metrics["r_fz"].unwrap() > 0.9, "{:?}", r.metrics);
        let csv = String::from_utf8(r.artifact.clone().unwrap()).unwrap();
        let header = csv.lines().next().unwrap();
        for col in [
            "time_s",
            "pred_fz_right",
            "meas_fz_left",
            "pred_cop_x_right",
            "act_soleus_r",
        ] {
            assert!(
                header.split(',').any(|c| c == col),
                "artifact lacks column {col}"
            );
        }
        assert_eq!(csv.lines().count(), 338, "one row per frame plus header");
    }
    assert_eq!(variants.len(), 6);
    // The friction model matters little, the exponent a little: the variants differ.
    let fz: Vec<f64> = rows.iter().map(|r| r.metrics["eR_fz"].unwrap()).collect();
    assert!(fz.iter().any(|v| (v - fz[0]).abs() > 1e-6), "{fz:?}");
    let n = i2s_coordinator::export::write_artifacts(&rows, &dir.path().join("art")).unwrap();
    assert_eq!(n, 6);
    // Running it again resumes: nothing re-enumerated, nothing re-run.
    let again = cli::run(opts, Arc::new(PipelineExecutor::default()))
        .await
        .unwrap();
    assert_eq!(again.study.count(JobState::Done), 6);
    let rows2 = queue::export(&pool, "validation", false).await.unwrap();
    assert!(rows2.iter().all(|r| r.attempts == 1));
}
