//! End-to-end guarantees of the backbone: coordinator + workers over loopback gRPC,
//! real SQLite files in temp dirs.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use i2s_coordinator::queue::{CompletionOutcome, LeaseKey, StoredResult};
use i2s_tests::*;

/// Must show 1: 2,000 jobs, 4 workers, every job done exactly once; export equals the
/// 1-worker run.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_thousand_jobs_four_workers_equal_one_worker() {
    let spec = grid_spec("big", "systematic", 1999, "");
    let mut views = Vec::new();
    for workers in [4usize, 1] {
        let exec = Arc::new(TestExecutor::new());
        let c = start_cluster(workers, 4, exec.clone()).await;
        c.submit(&spec, b"trial-bytes").await;
        let s = c.wait_finished("big", Duration::from_secs(240)).await;
        assert_eq!(s.count(JobState::Done), 2000, "{s:?}");
        let rows = c.export("big").await;
        assert_eq!(rows.len(), 2000);
        // Exactly once: each index executed once (no failures or expiries happened).
        let mut per_index: BTreeMap<u64, usize> = BTreeMap::new();
        for (_, idx, _) in exec.executions() {
            *per_index.entry(idx).or_default() += 1;
        }
        assert_eq!(per_index.len(), 2000);
        assert!(per_index.values().all(|&n| n == 1), "a job ran twice");
        assert!(rows
            .iter()
            .all(|r| r.status == JobState::Done && r.attempts == 1));
        // Dependents saw the baseline's result.
        let b = rows[0].metrics["u0"];
        assert!(rows[1..].iter().all(|r| r.metrics["baseline_u0"] == b));
        if workers == 4 {
            let names: std::collections::BTreeSet<_> =
                rows.iter().filter_map(|r| r.worker.clone()).collect();
            assert!(names.len() >= 2, "work spread over workers: {names:?}");
        }
        views.push(results_view(&rows));
        let stats = c.shutdown().await;
        assert_eq!(stats.iter().map(|s| s.rejected).sum::<u64>(), 0);
    }
    assert_eq!(views[0], views[1], "4-worker and 1-worker exports differ");
}

/// Must show 4: a job that always fails ends `failed` after max_attempts with its
/// error; the rest is unaffected; a failed baseline fails its dependents.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn failing_jobs_and_failed_baseline() {
    let exec = Arc::new(TestExecutor {
        always_fail: vec![7],
        ..Default::default()
    });
    let c = start_cluster(2, 2, exec.clone()).await;
    c.submit(&grid_spec("flaky", "validation", 20, ""), b"t")
        .await;
    let s = c.wait_finished("flaky", Duration::from_secs(60)).await;
    assert_eq!(s.count(JobState::Done), 19);
    assert_eq!(s.count(JobState::Failed), 1);
    assert_eq!(s.failures[0].index, 7);
    assert!(
        s.failures[0].error.contains("synthetic failure of job 7"),
        "{:?}",
        s.failures
    );
    let rows = c.export("flaky").await;
    let r7 = &rows[7];
    assert_eq!(r7.status, JobState::Failed);
    assert_eq!(r7.attempts, 3);
    assert!(r7.error.as_deref().unwrap().contains("synthetic failure"));
    // One count: the message's attempt number is the failures column (issue 15).
    assert_eq!(r7.failures, 3);
    assert!(
        r7.error
            .as_deref()
            .unwrap()
            .contains("failed attempt 3 of 3"),
        "{:?}",
        r7.error
    );
    assert_eq!(exec.executions().iter().filter(|e| e.1 == 7).count(), 3);
    let json = i2s_coordinator::export::to_json(&rows);
    assert!(json.contains("synthetic failure of job 7"));
    let csv = i2s_coordinator::export::to_csv(&rows);
    assert!(csv.lines().nth(8).unwrap().contains("synthetic failure"));

    // A baseline (index 0) that always fails: dependents fail naming it, never run.
    let exec2 = Arc::new(TestExecutor {
        always_fail: vec![0],
        ..Default::default()
    });
    let c2 = start_cluster(1, 2, exec2.clone()).await;
    c2.submit(&grid_spec("nobase", "systematic", 5, ""), b"t")
        .await;
    let s = c2.wait_finished("nobase", Duration::from_secs(60)).await;
    assert_eq!(s.count(JobState::Failed), 6, "{s:?}");
    let rows = c2.export("nobase").await;
    for r in &rows[1..] {
        assert!(
            r.error
                .as_deref()
                .unwrap()
                .contains("baseline job 0 failed"),
            "{:?}",
            r.error
        );
        assert_eq!(r.attempts, 0, "a dependent of a failed baseline never runs");
    }
    assert!(exec2.executions().iter().all(|e| e.1 == 0));
    c.shutdown().await;
    c2.shutdown().await;
}

/// A deterministic failure (bad input) fails its job at the first attempt, with the
/// worker's message; a deterministic baseline failure fails its dependents unrun.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deterministic_failures_are_not_retried() {
    let exec = Arc::new(TestExecutor {
        permanent_fail: vec![4],
        always_fail: vec![6],
        ..Default::default()
    });
    let c = start_cluster(2, 2, exec.clone()).await;
    c.submit(&grid_spec("bad", "validation", 10, ""), b"t")
        .await;
    let s = c.wait_finished("bad", Duration::from_secs(60)).await;
    assert_eq!(s.count(JobState::Done), 8, "{s:?}");
    assert_eq!(s.count(JobState::Failed), 2, "{s:?}");
    let rows = c.export("bad").await;
    let r4 = &rows[4];
    assert_eq!((r4.status.as_str(), r4.attempts), ("failed", 1));
    let e4 = r4.error.as_deref().unwrap();
    assert!(
        e4.contains("synthetic bad input of job 4") && e4.contains("not retried"),
        "{e4}"
    );
    assert_eq!(exec.executions().iter().filter(|e| e.1 == 4).count(), 1);
    // A failure of the attempt is still retried up to max_attempts.
    assert_eq!((rows[6].status.as_str(), rows[6].attempts), ("failed", 3));

    let exec2 = Arc::new(TestExecutor {
        permanent_fail: vec![0],
        ..Default::default()
    });
    let c2 = start_cluster(1, 2, exec2.clone()).await;
    c2.submit(&grid_spec("badbase", "systematic", 5, ""), b"t")
        .await;
    let s = c2.wait_finished("badbase", Duration::from_secs(60)).await;
    assert_eq!(s.count(JobState::Failed), 6, "{s:?}");
    let rows = c2.export("badbase").await;
    assert_eq!(rows[0].attempts, 1);
    for r in &rows[1..] {
        let e = r.error.as_deref().unwrap();
        assert!(e.contains("baseline job 0 failed after 1 attempt"), "{e}");
        assert_eq!(r.attempts, 0);
    }
    assert_eq!(exec2.executions().len(), 1);
    c.shutdown().await;
    c2.shutdown().await;
}

/// Must show 5: another protocol version is refused naming both versions.
#[tokio::test]
async fn other_protocol_version_is_refused() {
    let c = start_cluster(0, 1, Arc::new(TestExecutor::new())).await;
    let mut cfg = test_worker_config(&c.server.url(), "old", 1, &c.dir.path().join("cache"));
    cfg.protocol_version = i2s_proto::PROTOCOL_VERSION + 6;
    let e = i2s_worker::client::run(cfg, Arc::new(TestExecutor::new()), std::future::pending())
        .await
        .unwrap_err()
        .to_string();
    let ours = i2s_proto::PROTOCOL_VERSION.to_string();
    let theirs = (i2s_proto::PROTOCOL_VERSION + 6).to_string();
    assert!(
        e.contains(&format!("version {theirs}")) && e.contains(&format!("version {ours}")),
        "{e}"
    );
    c.shutdown().await;
}

/// A worker built with other pipeline settings is refused, naming the differing fields.
#[tokio::test]
async fn worker_with_other_pipeline_settings_is_refused() {
    let c = start_cluster(0, 1, Arc::new(TestExecutor::new())).await;
    let mut cfg = test_worker_config(&c.server.url(), "skewed", 1, &c.dir.path().join("cache"));
    cfg.pipeline_schema = cfg
        .pipeline_schema
        .replace("friction_mu", "friction_coefficient");
    let e = i2s_worker::client::run(cfg, Arc::new(TestExecutor::new()), std::future::pending())
        .await
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("friction_mu") && e.contains("friction_coefficient"),
        "{e}"
    );
    // The same names with other default values (another release's tracker, say).
    let mut cfg = test_worker_config(&c.server.url(), "skewed2", 1, &c.dir.path().join("cache"));
    let at = cfg
        .pipeline_schema
        .find("defaults=")
        .expect("fingerprint has defaults=");
    cfg.pipeline_schema = format!("{}defaults=0000000000000000", &cfg.pipeline_schema[..at]);
    let e = i2s_worker::client::run(cfg, Arc::new(TestExecutor::new()), std::future::pending())
        .await
        .unwrap_err()
        .to_string();
    assert!(e.contains("defaults=0000000000000000"), "{e}");
    c.shutdown().await;
}

/// Must show 6: two active studies both progress (fair leasing), including priority.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_studies_progress_together() {
    let exec = Arc::new(TestExecutor {
        sleep: Duration::from_millis(3),
        ..Default::default()
    });
    let c = start_cluster(0, 2, exec.clone()).await;
    c.submit(&grid_spec("a", "validation", 300, ""), b"t").await;
    c.submit(&grid_spec("b", "validation", 300, "priority = 3"), b"t")
        .await;
    let mut c = c;
    c.add_worker("w0", 2, exec.clone());
    // Sample progress while both are active.
    let mut sampled = false;
    for _ in 0..500 {
        let sa = c.server.queue.status(Some("a")).await.unwrap().remove(0);
        let sb = c.server.queue.status(Some("b")).await.unwrap().remove(0);
        let (da, db) = (sa.count(JobState::Done), sb.count(JobState::Done));
        if da + db >= 120 && sa.state == StudyState::Active && sb.state == StudyState::Active {
            assert!(da >= 15 && db >= 15, "both progress: a {da}, b {db}");
            assert!(db > da, "priority 3 study gets more: a {da}, b {db}");
            sampled = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(sampled, "never saw both studies active with progress");
    c.wait_finished("a", Duration::from_secs(60)).await;
    c.wait_finished("b", Duration::from_secs(60)).await;
    c.shutdown().await;
}

/// Queue semantics without workers: stale tokens, idempotent completion, resubmission.
#[tokio::test]
async fn fencing_tokens_idempotence_and_resubmission() {
    let c = start_cluster(0, 1, Arc::new(TestExecutor::new())).await;
    let q = &c.server.queue;
    let p = c.submit(&grid_spec("f", "validation", 3, ""), b"t").await;
    // Same spec again: attached, nothing enumerated twice.
    let again = q.submit(p.clone()).await.unwrap();
    assert!(!again.created);
    assert_eq!(q.export("f", false).await.unwrap().len(), 3);
    // Different spec under the same name: refused with advice.
    let other = i2s_coordinator::spec::prepare(
        &grid_spec("f", "validation", 4, ""),
        "x.toml",
        &BTreeMap::from([("trial.bin".to_string(), b"t".to_vec())]),
    )
    .unwrap();
    let e = q.submit(other).await.unwrap_err().to_string();
    assert!(
        e.contains("already exists") && e.contains("new `name`"),
        "{e}"
    );
    // A changed input file is a different study.
    let changed = i2s_coordinator::spec::prepare(
        &grid_spec("f", "validation", 3, ""),
        "x.toml",
        &BTreeMap::from([("trial.bin".to_string(), b"T".to_vec())]),
    )
    .unwrap();
    assert!(q.submit(changed).await.is_err());

    // A worker id the queue never registered is told to register, not handed jobs.
    let e = q.lease("ghost", 1).await.unwrap_err().to_string();
    assert!(e.contains("ghost") && e.contains("register"), "{e}");
    assert!(q
        .export("f", false)
        .await
        .unwrap()
        .iter()
        .all(|r| r.attempts == 0));
    q.register_worker("w", "w", 1, vec![]).await.unwrap();
    let jobs = q.lease("w", 1).await.unwrap();
    let k = jobs[0].key;
    let stale = LeaseKey {
        attempt: k.attempt + 1,
        ..k
    };
    let res = StoredResult {
        metrics: BTreeMap::from([("m".to_string(), 1.0)]),
        ..Default::default()
    };
    assert_eq!(
        q.complete("w", vec![(stale, res.clone())]).await.unwrap(),
        vec![CompletionOutcome::Rejected]
    );
    assert_eq!(
        q.complete("w", vec![(k, res.clone())]).await.unwrap(),
        vec![CompletionOutcome::Accepted]
    );
    let res2 = StoredResult {
        metrics: BTreeMap::from([("m".to_string(), 2.0)]),
        ..Default::default()
    };
    assert_eq!(
        q.complete("w", vec![(k, res2)]).await.unwrap(),
        vec![CompletionOutcome::Duplicate]
    );
    let rows = q.export("f", false).await.unwrap();
    assert_eq!(
        rows[0].metrics["m"],
        Some(1.0),
        "a duplicate changes nothing"
    );
    // Heartbeat on a finished lease reports it lost.
    assert_eq!(q.heartbeat("w", vec![k]).await.unwrap(), vec![k]);
    // Cancel: unfinished jobs cancelled, done kept, completions rejected.
    let more = q.lease("w", 1).await.unwrap();
    assert_eq!(q.cancel("f").await.unwrap(), 2);
    assert_eq!(
        q.complete("w", vec![(more[0].key, res)]).await.unwrap(),
        vec![CompletionOutcome::Rejected]
    );
    let s = q.status(Some("f")).await.unwrap().remove(0);
    assert_eq!(
        (
            s.state,
            s.count(JobState::Done),
            s.count(JobState::Cancelled)
        ),
        (StudyState::Cancelled, 1, 2)
    );
    c.shutdown().await;
}

/// Inputs are served over gRPC and verified: a worker with an empty cache gets the trial.
#[tokio::test]
async fn inputs_are_streamed_to_workers() {
    let big: Vec<u8> = (0..3_000_000u32).map(|i| (i % 251) as u8).collect();
    let exec = Arc::new(TestExecutor::new());
    let c = start_cluster(1, 1, exec).await;
    c.submit(&grid_spec("inp", "validation", 2, ""), &big).await;
    c.wait_finished("inp", Duration::from_secs(30)).await;
    let rows = c.export("inp").await;
    assert!(rows
        .iter()
        .all(|r| r.metrics["trial_bytes"] == Some(big.len() as f64)));
    c.shutdown().await;
}

/// `status --watch` over gRPC: WatchStudy streams progress until the study is finished.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watch_study_streams_until_finished() {
    let exec = Arc::new(TestExecutor {
        sleep: Duration::from_millis(2),
        ..Default::default()
    });
    let c = start_cluster(1, 2, exec).await;
    c.submit(&grid_spec("watched", "validation", 200, ""), b"t")
        .await;
    let src = i2s_coordinator::cli::Source::Coordinator(c.server.url());
    // Three watchers of the one study (they share its status reader) each end with it.
    let watch = || {
        tokio::time::timeout(
            Duration::from_secs(60),
            i2s_coordinator::cli::watch(&src, "watched"),
        )
    };
    let (a, b, last) = tokio::join!(watch(), watch(), watch());
    for w in [a, b] {
        let w = w.expect("watch ended").unwrap();
        assert_eq!(
            (w.state, w.count(JobState::Done)),
            (StudyState::Finished, 200)
        );
    }
    let last = last.expect("watch ended").unwrap();
    assert_eq!(last.state, StudyState::Finished);
    assert_eq!(last.count(JobState::Done), 200);
    // A watcher that comes after the end gets the final status and ends.
    let late = watch().await.expect("watch ended").unwrap();
    assert_eq!(late.count(JobState::Done), 200);
    // Status through gRPC and through the database agree.
    let via_grpc = i2s_coordinator::cli::status(&src, Some("watched"))
        .await
        .unwrap();
    let via_db = i2s_coordinator::cli::status(
        &i2s_coordinator::cli::Source::Db(c.dir.path().join("queue.db")),
        Some("watched"),
    )
    .await
    .unwrap();
    assert_eq!(via_grpc[0].counts, via_db[0].counts);
    // An unknown study is a clear error.
    let e = i2s_coordinator::cli::watch(&src, "nope")
        .await
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope"), "{e}");
    c.shutdown().await;
}

/// Wraps [`TestExecutor`], declaring only the `validation` kind, and records every job
/// of another kind it is handed (the queue must never lease it one).
struct ValidationOnly {
    inner: TestExecutor,
    foreign: std::sync::Mutex<Vec<(String, i64, u64)>>,
}

impl i2s_worker::executor::Executor for ValidationOnly {
    fn kinds(&self) -> Vec<String> {
        vec!["validation".to_string()]
    }
    fn execute(
        &self,
        job: &i2s_worker::executor::JobInput,
    ) -> Result<i2s_worker::executor::JobOutput, i2s_worker::executor::JobError> {
        if job.kind != "validation" {
            self.foreign
                .lock()
                .unwrap()
                .push((job.kind.clone(), job.study_id, job.index));
        }
        self.inner.execute(job)
    }
}

/// A worker declaring only `validation` never receives a `foot_posture` job: while it is
/// the only worker the foot_posture study stays untouched (pending/waiting, never
/// leased); a worker of any kind then runs it to the end, so the jobs were runnable.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn validation_only_worker_never_gets_foot_posture_jobs() {
    let restricted = Arc::new(ValidationOnly {
        inner: TestExecutor::new(),
        foreign: Default::default(),
    });
    let mut c = start_cluster(0, 2, restricted.clone()).await;
    // Both studies are active before any worker asks for work, so every lease of the
    // restricted worker has a runnable foot_posture job to (wrongly) pick.
    c.submit(&grid_spec("val", "validation", 20, ""), b"t")
        .await;
    let fp_spec = "name = \"fp\"\nseed = 7\nkind = \"foot_posture\"\ntrials = [\"trial.bin\"]\n\
                   max_attempts = 3\n\
                   [[grid.axis]]\nname = \"apf_deg\"\nvalues = [0, 5]\n\
                   [[grid.axis]]\nname = \"sev_deg\"\nvalues = [0, 5]\n";
    let fp = c.submit(fp_spec, b"t").await;
    assert_eq!(fp.job_count, 5, "baseline + 2×2 grid");
    c.add_worker("restricted", 2, restricted.clone());

    let s = c.wait_finished("val", Duration::from_secs(30)).await;
    assert_eq!(s.count(JobState::Done), 20, "{s:?}");
    // Leave the restricted worker idle-polling a while longer with only foot_posture
    // work left in the queue.
    tokio::time::sleep(Duration::from_millis(300)).await;

    let s = c.server.queue.status(Some("fp")).await.unwrap().remove(0);
    assert_eq!(s.state, StudyState::Active, "{s:?}");
    // Status says why it waits: no live worker runs the kind.
    assert_eq!(s.live_workers_for_kind, Some(0), "{s:?}");
    let line = i2s_coordinator::cli::status_line(&s);
    assert!(
        line.contains("no worker") && line.contains("`foot_posture`"),
        "{line}"
    );
    let v = c.server.queue.status(Some("val")).await.unwrap().remove(0);
    assert_eq!(v.live_workers_for_kind, Some(1), "{v:?}");
    assert_eq!(
        s.count(JobState::Pending) + s.count(JobState::Waiting),
        5,
        "foot_posture jobs all still pending/waiting: {s:?}"
    );
    for st in [JobState::Leased, JobState::Done, JobState::Failed] {
        assert_eq!(s.count(st), 0, "no foot_posture job {st:?}: {s:?}");
    }
    let rows = c.export("fp").await;
    assert!(
        rows.iter().all(|r| r.attempts == 0 && r.worker.is_none()),
        "a foot_posture job was leased: {rows:?}"
    );
    assert!(
        restricted.foreign.lock().unwrap().is_empty(),
        "the validation-only worker was handed: {:?}",
        restricted.foreign.lock().unwrap()
    );
    assert_eq!(restricted.inner.executions().len(), 20);

    // A worker of any kind (the default: none declared) runs them, while the restricted
    // worker keeps polling beside it.
    let any = Arc::new(TestExecutor::new());
    c.add_worker("anykind", 2, any.clone());
    let s = c.wait_finished("fp", Duration::from_secs(30)).await;
    assert_eq!(s.count(JobState::Done), 5, "{s:?}");
    let rows = c.export("fp").await;
    assert!(
        rows.iter().all(|r| r.status == JobState::Done
            && r.worker
                .as_deref()
                .is_some_and(|w| w.starts_with("anykind-"))),
        "every foot_posture job ran on the any-kind worker: {rows:?}"
    );
    let b = rows[0].metrics["u0"];
    assert!(rows[1..].iter().all(|r| r.metrics["baseline_u0"] == b));
    assert_eq!(any.executions().len(), 5);
    assert!(restricted.foreign.lock().unwrap().is_empty());
    assert_eq!(restricted.inner.executions().len(), 20);
    let stats = c.shutdown().await;
    assert_eq!(stats.iter().map(|s| s.rejected).sum::<u64>(), 0);
}

/// A Monte Carlo spec of `n` samples for the test executor (its metric `u0` is
/// uniform on [0, 1), drawn from the job's seed).
fn monte_carlo_spec(name: &str, n: u64, extra: &str) -> String {
    format!(
        "name = \"{name}\"\nseed = 9\nkind = \"monte_carlo\"\ntrials = [\"trial.bin\"]\n\
         [monte_carlo]\nn = {n}\n{extra}\n\
         [monte_carlo.params.theta_seg_deg]\ndistribution = \"uniform\"\nmin = -6\nmax = 6\n\
         [monte_carlo.params.theta_lat_deg]\ndistribution = \"uniform\"\nmin = -6\nmax = 6\n"
    )
}

/// Issue 14, must show 5: `stop_when` ends a Monte Carlo study once the bootstrap CI
/// of the metric's mean is narrow enough. With u0 ~ U(0, 1) (sd 0.289) a half-width of
/// 0.04 needs about (1.96 · 0.289 / 0.04)² ≈ 200 samples of the 800.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_when_ends_a_monte_carlo_study_early() {
    let exec = Arc::new(TestExecutor::new());
    let c = start_cluster(2, 2, exec.clone()).await;
    let spec = monte_carlo_spec(
        "mc-stop",
        800,
        "stop_when = { metric = \"u0\", ci_half_width = 0.04 }",
    );
    c.submit(&spec, b"trial").await;
    let s = c.wait_finished("mc-stop", Duration::from_secs(120)).await;
    let rows = c.export("mc-stop").await;
    let done: Vec<f64> = rows
        .iter()
        .filter(|r| !r.baseline && r.status == JobState::Done)
        .map(|r| r.metrics["u0"].unwrap())
        .collect();
    let cancelled: Vec<_> = rows
        .iter()
        .filter(|r| r.status == JobState::Cancelled)
        .collect();
    assert_eq!(s.state, StudyState::Finished, "{s:?}");
    assert!(
        (100..=400).contains(&done.len()),
        "{} samples done before stopping",
        done.len()
    );
    assert_eq!(
        done.len() + cancelled.len(),
        800,
        "every sample done or cancelled"
    );
    assert!(cancelled
        .iter()
        .all(|r| r.error.as_deref().unwrap_or("").contains("stop_when")));
    // The decision's own numbers, as the reason states them: "... over N samples is ±H".
    let why = cancelled[0].error.as_deref().unwrap();
    let stated_n: usize = why
        .split(" over ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no sample count in {why:?}"));
    let stated_half: f64 = why
        .split('±')
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no half-width in {why:?}"));
    assert!(stated_half <= 0.04, "{why}");
    // Jobs already leased when the study stopped still finish (4 worker slots, each
    // with at most one job in hand and one prefetched), and are kept.
    assert!(
        (stated_n..=stated_n + 16).contains(&done.len()),
        "{} done, {stated_n} at the decision",
        done.len()
    );
    // The final set's CI: a few more samples move a bootstrap half-width of 0.04 by
    // its sampling noise (sd of a sample sd of U(0, 1) at n = 200: 3 %), so 20 %.
    let (lo, hi) = i2s_biomech::numeric::stats::bootstrap_ci(&done, 1000, 7);
    assert!(
        0.5 * (hi - lo) <= 0.048,
        "CI half-width {}",
        0.5 * (hi - lo)
    );
    // No sample ran twice, nothing cancelled ran at all.
    let ran: std::collections::BTreeSet<u64> = exec.executions().iter().map(|e| e.1).collect();
    assert_eq!(ran.len(), exec.executions().len());
    assert!(cancelled.iter().all(|r| !ran.contains(&r.index)));
    c.shutdown().await;
}

/// Issue 14, must show 5: `extend` from N = 50 to 100 runs exactly the 50 new samples,
/// and the export equals a fresh N = 100 study's; the file with n = 100 then attaches
/// to the extended study.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn extend_runs_only_the_new_samples() {
    let exec = Arc::new(TestExecutor::new());
    let c = start_cluster(2, 2, exec.clone()).await;
    c.submit(&monte_carlo_spec("mc-ext", 50, ""), b"trial")
        .await;
    c.wait_finished("mc-ext", Duration::from_secs(60)).await;
    assert_eq!(exec.executions().len(), 51);
    // Shrinking or a grid study is refused, nothing changes.
    assert!(c.server.queue.extend("mc-ext", 50).await.is_err());
    let o = c.server.queue.extend("mc-ext", 100).await.unwrap();
    assert_eq!((o.old_n, o.new_n, o.added), (50, 100, 50));
    let s = c.wait_finished("mc-ext", Duration::from_secs(60)).await;
    assert_eq!(s.count(JobState::Done), 101, "{s:?}");
    let runs = exec.executions();
    assert_eq!(runs.len(), 101, "only the 50 new samples ran");
    let new: std::collections::BTreeSet<u64> = runs[51..].iter().map(|e| e.1).collect();
    assert_eq!(new, (51..101).collect());
    // The same spec file with n = 100 is the extended study.
    let p = i2s_coordinator::spec::prepare(
        &monte_carlo_spec("mc-ext", 100, ""),
        "test.toml",
        &BTreeMap::from([("trial.bin".to_string(), b"trial".to_vec())]),
    )
    .unwrap();
    assert_eq!(p.hash, o.hash);
    let again = c.server.queue.submit(p).await.unwrap();
    assert!(!again.created);
    // A fresh N = 100 study of the same seed gives the same export.
    c.submit(&monte_carlo_spec("mc-fresh", 100, ""), b"trial")
        .await;
    c.wait_finished("mc-fresh", Duration::from_secs(60)).await;
    let a = results_view(&c.export("mc-ext").await);
    let b = results_view(&c.export("mc-fresh").await);
    assert_eq!(a, b);
    c.shutdown().await;
}

/// Issue 15 (restarts that cost nothing): a coordinator down for longer than the lease
/// TTL charges no attempt at startup; the still-running worker's heartbeat and
/// completion are accepted.
#[tokio::test]
async fn a_coordinator_restart_costs_no_attempts() {
    use i2s_coordinator::queue::Queue;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("restart.db");
    let cfg = test_queue_config();
    let q = Queue::open(&db, cfg.clone()).await.unwrap();
    let p = i2s_coordinator::spec::prepare(
        &grid_spec("r", "validation", 3, ""),
        "test.toml",
        &BTreeMap::from([("trial.bin".to_string(), b"t".to_vec())]),
    )
    .unwrap();
    q.submit(p).await.unwrap();
    q.register_worker("w", "w", 1, vec![]).await.unwrap();
    let jobs = q.lease("w", 2).await.unwrap();
    assert_eq!(jobs.len(), 2);
    drop(q);
    // Down for twice the TTL.
    tokio::time::sleep(cfg.lease_ttl * 2).await;
    let q = Queue::open(&db, cfg.clone()).await.unwrap();
    assert_eq!(q.reap().await.unwrap(), 0, "the downtime expired a lease");
    let keys: Vec<LeaseKey> = jobs.iter().map(|j| j.key).collect();
    assert!(
        q.heartbeat("w", keys.clone()).await.unwrap().is_empty(),
        "leases lost"
    );
    let res = StoredResult {
        metrics: BTreeMap::from([("m".to_string(), 1.0)]),
        ..Default::default()
    };
    assert_eq!(
        q.complete("w", vec![(keys[0], res)]).await.unwrap(),
        vec![CompletionOutcome::Accepted]
    );
    let rows = q.export("r", false).await.unwrap();
    assert!(
        rows.iter().all(|r| r.failures == 0),
        "an attempt was charged"
    );
    // A lease whose worker never comes back still expires, one TTL after the restart.
    tokio::time::sleep(cfg.lease_ttl + Duration::from_millis(300)).await;
    assert_eq!(q.reap().await.unwrap(), 1);
}

/// Issue 15 (bounded requests): a 10⁸-sample Monte Carlo and a 10⁷-job grid are refused
/// at submission with the limit named, before anything is enumerated; nothing is stored.
#[tokio::test]
async fn oversized_studies_are_refused_with_the_limit_named() {
    let c = start_cluster(0, 1, Arc::new(TestExecutor::new())).await;
    let q = &c.server.queue;
    let prep = |text: &str| {
        i2s_coordinator::spec::prepare(
            text,
            "big.toml",
            &BTreeMap::from([("trial.bin".to_string(), b"t".to_vec())]),
        )
        .unwrap()
    };
    let mc = prep(&monte_carlo_spec("huge-mc", 100_000_000, ""));
    let grid = prep(
        "name = \"huge-grid\"\nseed = 1\nkind = \"systematic\"\ntrials = [\"trial.bin\"]\n\
         [[grid.axis]]\nname = \"segment\"\nvalues = [\"thigh\"]\n\
         [[grid.axis]]\nname = \"config\"\nvalues = [\"anterior\"]\n\
         [[grid.axis]]\nname = \"theta_seg_deg\"\nmin = 0\nmax = 3999\nstep = 1\n\
         [[grid.axis]]\nname = \"theta_lat_deg\"\nmin = 0\nmax = 2499\nstep = 1\n",
    );
    assert_eq!(grid.job_count, 10_000_001);
    for p in [mc, grid] {
        let name = p.spec.name.clone();
        let e = q.submit(p).await.unwrap_err().to_string();
        assert!(
            e.contains(&name) && e.contains("max_jobs_per_study = 1000000"),
            "{e}"
        );
    }
    assert!(q.status(None).await.unwrap().is_empty(), "nothing stored");
    c.shutdown().await;
}

/// A study submitted by a build of other pipeline defaults (here: another default
/// `filter_cutoff_hz`) keeps its done jobs, but this build neither resumes, leases nor
/// extends it, the refusal names the changed default, and so does its status (`held`);
/// the submitting build goes on.
#[tokio::test]
async fn a_study_of_other_pipeline_defaults_is_not_resumed() {
    use i2s_coordinator::queue::Queue;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("builds.db");
    let mut older: serde_json::Value =
        serde_json::from_str(&i2s_study::settings::defaults_json()).unwrap();
    older["filter_cutoff_hz"] = serde_json::json!(6.0);
    let old_cfg = QueueConfig {
        pipeline_defaults: older.to_string(),
        ..test_queue_config()
    };
    let prep = || {
        i2s_coordinator::spec::prepare(
            &monte_carlo_spec("builds", 4, ""),
            "test.toml",
            &BTreeMap::from([("trial.bin".to_string(), b"t".to_vec())]),
        )
        .unwrap()
    };
    let done = |q: &Queue| {
        let q = q.clone();
        async move {
            q.export("builds", false)
                .await
                .unwrap()
                .iter()
                .filter(|r| r.status == JobState::Done)
                .count()
        }
    };
    let q = Queue::open(&db, old_cfg.clone()).await.unwrap();
    assert!(q.submit(prep()).await.unwrap().created);
    q.register_worker("w", "w", 1, vec![]).await.unwrap();
    let jobs = q.lease("w", 1).await.unwrap();
    assert_eq!(jobs.len(), 1, "the baseline");
    let res = StoredResult {
        metrics: BTreeMap::from([("u0".to_string(), 0.5)]),
        ..Default::default()
    };
    q.complete("w", vec![(jobs[0].key, res)]).await.unwrap();
    assert_eq!(done(&q).await, 1);
    drop(q);

    // This build: refused with the setting named, nothing leased or added, nothing lost.
    let q = Queue::open(&db, test_queue_config()).await.unwrap();
    let e = q.submit(prep()).await.unwrap_err().to_string();
    assert!(
        e.contains("`builds`") && e.contains("filter_cutoff_hz: 6.0 → 5.0") && e.contains("kept"),
        "{e}"
    );
    q.register_worker("w2", "w2", 1, vec![]).await.unwrap();
    assert!(q.lease("w2", 4).await.unwrap().is_empty(), "leased");
    // Its status says why it does not progress, in the queue's and in gRPC's form.
    let st = q.status(Some("builds")).await.unwrap().remove(0);
    let why = st.held.clone().unwrap_or_default();
    assert!(
        why.contains("filter_cutoff_hz: 6.0 → 5.0") && why.contains("not leased"),
        "{st:?}"
    );
    let back =
        i2s_coordinator::server::info_from_pb(i2s_coordinator::server::info_to_pb(&st)).unwrap();
    assert_eq!(back.held, st.held);
    assert!(
        i2s_coordinator::cli::status_text(&st).contains("filter_cutoff_hz: 6.0 → 5.0"),
        "{}",
        i2s_coordinator::cli::status_text(&st)
    );
    let e = q.extend("builds", 8).await.unwrap_err().to_string();
    assert!(
        e.contains("filter_cutoff_hz") && e.contains("extended"),
        "{e}"
    );
    assert_eq!(q.export("builds", false).await.unwrap().len(), 5);
    assert_eq!(done(&q).await, 1);
    drop(q);

    // The build that submitted it resumes it.
    let q = Queue::open(&db, old_cfg).await.unwrap();
    assert!(!q.submit(prep()).await.unwrap().created);
    assert_eq!(q.status(Some("builds")).await.unwrap()[0].held, None);
    q.register_worker("w", "w", 1, vec![]).await.unwrap();
    assert_eq!(q.lease("w", 4).await.unwrap().len(), 4);
}
