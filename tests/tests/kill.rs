//! Kill scenarios: a worker process and the coordinator process killed with SIGKILL.

use std::collections::{BTreeMap, BTreeSet};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use i2s_coordinator::queue::{self, CompletionOutcome, StoredResult};
use i2s_tests::*;

/// The bundled walk: the trial `cli::submit` checks.
const BUNDLED_TRIAL: &[u8] = include_bytes!("../../data/gait/overground_pig_fullbody.c3d");

/// Must show 2: a worker process killed mid-job; its leases expire and run elsewhere;
/// no job has two accepted results; a late completion of the dead lease is rejected.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_worker_leases_expire_and_rerun_elsewhere() {
    let c = start_cluster(0, 1, Arc::new(TestExecutor::new())).await;
    c.submit(&grid_spec("kw", "validation", 40, ""), b"t").await;
    let bin = env!("CARGO_BIN_EXE_test_worker");
    let mut child = Command::new(bin)
        .arg(c.server.url())
        .arg(c.dir.path().join("cache-doomed"))
        .arg("5000")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the doomed worker holds leases.
    let t0 = Instant::now();
    let held = loop {
        let rows = c.server.queue.export("kw", false).await.unwrap();
        let held: Vec<_> = rows
            .iter()
            .filter(|r| r.status == JobState::Leased)
            .map(|r| (r.index, r.attempts, r.worker.clone().unwrap_or_default()))
            .collect();
        if !held.is_empty() {
            break held;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "doomed worker never leased"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let exec = Arc::new(TestExecutor::new());
    let mut c = c;
    c.add_worker("healthy", 2, exec.clone());
    let s = c.wait_finished("kw", Duration::from_secs(60)).await;
    assert_eq!(s.count(JobState::Done), 40, "{s:?}");
    let rows = c.export("kw").await;
    let sid = s.study_id;
    for (idx, attempt, doomed) in &held {
        let r = &rows[*idx as usize];
        assert!(
            r.attempts > *attempt,
            "job {idx} ran again after the lease expired"
        );
        assert_eq!(
            r.worker.as_deref().map(|w| w.starts_with("healthy")),
            Some(true)
        );
        // The dead lease's late completion (its worker id, an old attempt) is rejected
        // and changes nothing, whatever secret it carries.
        let late = queue::LeaseKey {
            study_id: sid,
            index: *idx,
            attempt: *attempt,
            secret: 0,
        };
        let bogus = StoredResult {
            metrics: BTreeMap::from([("u0".to_string(), -1.0)]),
            ..Default::default()
        };
        let o = c
            .server
            .queue
            .complete(doomed, vec![(late, bogus)])
            .await
            .unwrap();
        assert_eq!(o, vec![CompletionOutcome::Rejected]);
    }
    let after = c.export("kw").await;
    assert_eq!(results_view(&rows), results_view(&after));
    // Exactly one accepted result per job: the healthy worker executed each job once.
    let mut per: BTreeMap<u64, usize> = BTreeMap::new();
    for (_, i, _) in exec.executions() {
        *per.entry(i).or_default() += 1;
    }
    assert!(per.values().all(|&n| n == 1));
    c.shutdown().await;
}

async fn reference_export(spec: &str) -> Vec<(u64, String, JobState, String)> {
    let c = start_cluster(2, 2, Arc::new(TestExecutor::new())).await;
    c.submit(spec, BUNDLED_TRIAL).await;
    c.wait_finished("kc", Duration::from_secs(120)).await;
    let v = results_view(&c.export("kc").await);
    c.shutdown().await;
    v
}

/// Must show 3: the coordinator binary killed with SIGKILL mid-study and restarted on
/// the same database: the study finishes, no done job re-runs, export identical.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_coordinator_resumes_without_rerunning_done_jobs() {
    let spec = grid_spec("kc", "systematic", 299, "");
    let expected = reference_export(&spec).await;

    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("queue.db");
    let spec_path = dir.path().join("kc.toml");
    std::fs::write(&spec_path, &spec).unwrap();
    // `submit` reads the trial (a real C3D) and resolves its marker set first.
    std::fs::write(dir.path().join("trial.bin"), BUNDLED_TRIAL).unwrap();
    let port = free_port();
    let url = format!("http://127.0.0.1:{port}");
    let serve = || {
        Command::new(coordinator_bin())
            .args(["serve", "--db"])
            .arg(&db)
            .args([
                "--listen",
                &format!("127.0.0.1:{port}"),
                "--lease-ttl",
                "1.5",
                "--retry-base",
                "0.02",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut coord = serve();
    // Submit through the CLI path (gRPC), retrying until the server is up.
    let t0 = Instant::now();
    loop {
        match i2s_coordinator::cli::submit(&spec_path, &url).await {
            Ok(r) => {
                assert_eq!(r.job_count, 300);
                break;
            }
            Err(e) => {
                assert!(
                    t0.elapsed() < Duration::from_secs(20),
                    "coordinator did not come up: {e}"
                );
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    }
    let exec = Arc::new(TestExecutor {
        sleep: Duration::from_millis(4),
        ..Default::default()
    });
    let (stop, _) = tokio::sync::watch::channel(false);
    let mut workers = Vec::new();
    for i in 0..2 {
        let cfg = test_worker_config(&url, &format!("w{i}"), 2, &dir.path().join("cache"));
        let mut rx = stop.subscribe();
        workers.push(tokio::spawn(i2s_worker::client::run(
            cfg,
            exec.clone(),
            async move {
                let _ = rx.changed().await;
            },
        )));
    }
    // Kill once some, but not all, jobs are done.
    let pool = loop {
        if let Ok(p) = queue::open_read_only(&db).await {
            break p;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    loop {
        let s = queue::status(&pool, Some("kc")).await.unwrap().remove(0);
        if s.count(JobState::Done) >= 60 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    coord.kill().unwrap(); // SIGKILL
    coord.wait().unwrap();
    let kill_mark = exec.executions().len();
    let done_at_kill: BTreeSet<u64> = queue::export(&pool, "kc", false)
        .await
        .unwrap()
        .into_iter()
        .filter(|r| r.status == JobState::Done)
        .map(|r| r.index)
        .collect();
    assert!(
        done_at_kill.len() >= 60 && done_at_kill.len() < 300,
        "{}",
        done_at_kill.len()
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut coord = serve();
    let t0 = Instant::now();
    loop {
        let s = queue::status(&pool, Some("kc")).await.unwrap().remove(0);
        if !s.state.is_open() {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "not finished after restart: {s:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let rows = queue::export(&pool, "kc", false).await.unwrap();
    assert!(rows.iter().all(|r| r.status == JobState::Done));
    // No job that was done at the kill ran again afterwards.
    let rerun: Vec<u64> = exec.executions()[kill_mark..]
        .iter()
        .map(|e| e.1)
        .filter(|i| done_at_kill.contains(i))
        .collect();
    assert!(
        rerun.is_empty(),
        "done jobs re-run after restart: {rerun:?}"
    );
    assert_eq!(
        results_view(&rows),
        expected,
        "export differs from an uninterrupted run"
    );
    let _ = stop.send(true);
    for w in workers {
        let _ = w.await;
    }
    coord.kill().unwrap();
    coord.wait().unwrap();
}

/// SIGTERM: the worker stops leasing, finishes the jobs it holds and reports them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_finishes_held_jobs_and_stops_leasing() {
    let c = start_cluster(0, 1, Arc::new(TestExecutor::new())).await;
    c.submit(&grid_spec("term", "validation", 10, ""), b"t")
        .await;
    let child = Command::new(env!("CARGO_BIN_EXE_test_worker"))
        .arg(c.server.url())
        .arg(c.dir.path().join("cache-term"))
        .arg("800")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let held: Vec<u64> = loop {
        let rows = c.server.queue.export("term", false).await.unwrap();
        let held: Vec<u64> = rows
            .iter()
            .filter(|r| r.status == JobState::Leased)
            .map(|r| r.index)
            .collect();
        if held.len() == 2 {
            break held;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "worker never leased two jobs"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    let out = tokio::task::spawn_blocking(move || child.wait_with_output().unwrap())
        .await
        .unwrap();
    assert!(out.status.success(), "worker exit status {:?}", out.status);
    let rows = c.server.queue.export("term", false).await.unwrap();
    for i in &held {
        assert_eq!(
            rows[*i as usize].status,
            JobState::Done,
            "held job {i} finished before exit"
        );
    }
    // It stopped leasing: nothing else is leased or done by it.
    assert_eq!(
        rows.iter().filter(|r| r.status == JobState::Done).count(),
        held.len()
    );
    assert_eq!(
        rows.iter().filter(|r| r.status == JobState::Leased).count(),
        0
    );
    c.shutdown().await;
}
