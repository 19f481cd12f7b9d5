//! Issue 15, must show 3: a study near the job limit is enumerated in chunks, in
//! bounded memory, while a running study's heartbeats keep being answered; a coordinator
//! killed mid-enumeration resumes it. (`oversized_studies_are_refused_with_the_limit_named`
//! in queue_e2e.rs shows the refusal of a 10⁸-sample Monte Carlo and a 10⁷-job grid.)

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use i2s_coordinator::queue::{self, ENUMERATE_CHUNK};
use i2s_coordinator::spec;
use i2s_tests::*;

const BUNDLED_TRIAL: &[u8] = include_bytes!("../../data/gait/overground_pig_fullbody.c3d");

fn mc_spec(name: &str, n: u64) -> String {
    format!(
        "name = \"{name}\"\nseed = 9\nkind = \"monte_carlo\"\ntrials = [\"trial.bin\"]\n\
         [monte_carlo]\nn = {n}\n\
         [monte_carlo.params.theta_seg_deg]\ndistribution = \"uniform\"\nmin = -6\nmax = 6\n\
         [monte_carlo.params.theta_lat_deg]\ndistribution = \"uniform\"\nmin = -6\nmax = 6\n"
    )
}

async fn stored_params(pool: &sqlx::SqlitePool, sid: i64, idx: u64) -> serde_json::Value {
    let p: String = sqlx::query_scalar("SELECT params FROM jobs WHERE study_id = ? AND idx = ?")
        .bind(sid)
        .bind(idx as i64)
        .fetch_one(pool)
        .await
        .unwrap();
    serde_json::from_str(&p).unwrap()
}

/// Peak resident set of this process so far, MB.
fn peak_rss_mb() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    u.ru_maxrss as f64 / 1024.0
}

/// A Monte Carlo study of N jobs (I2S_ENUM_JOBS, default 300,000; the note quotes a run
/// at the limit, 1,000,000) is `enumerating` at first and then active with every job,
/// the same jobs as one enumeration at once; meanwhile a held lease of another study
/// is heartbeat every 50 ms, each answered within 1 s. The peak RSS is printed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_large_study_enumerates_in_chunks_while_heartbeats_are_answered() {
    let n: u64 = std::env::var("I2S_ENUM_JOBS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300_000);
    let rss0 = peak_rss_mb();
    let c = start_cluster(0, 1, Arc::new(TestExecutor::new())).await;
    let q = c.server.queue.clone();
    let trial = BTreeMap::from([("trial.bin".to_string(), b"t".to_vec())]);
    // A running study with a held lease.
    q.submit(spec::prepare(&grid_spec("run", "validation", 3, ""), "r.toml", &trial).unwrap())
        .await
        .unwrap();
    q.register_worker("hb-1", "hb", 1, vec![]).await.unwrap();
    let held = q.lease("hb-1", 1).await.unwrap().remove(0).key;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let hb = {
        let (q, stop) = (q.clone(), stop.clone());
        tokio::spawn(async move {
            let mut worst = Duration::ZERO;
            let mut beats = 0u32;
            while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                let t = Instant::now();
                let lost = q.heartbeat("hb-1", vec![held]).await.unwrap();
                assert!(lost.is_empty(), "the held lease was lost");
                worst = worst.max(t.elapsed());
                beats += 1;
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            (worst, beats)
        })
    };
    let big = spec::prepare(&mc_spec("big", n - 1), "big.toml", &trial).unwrap();
    let t0 = Instant::now();
    let o = q.submit(big.clone()).await.unwrap();
    assert_eq!(o.job_count, n);
    assert!(o.enumerating, "{n} jobs > one chunk of {ENUMERATE_CHUNK}");
    let s = q.status(Some("big")).await.unwrap().remove(0);
    assert_eq!(s.state, StudyState::Enumerating, "{s:?}");
    // Neither extended (its range would collide with the chunks still to come) nor
    // deleted while it enumerates.
    let e = q.extend("big", n + 10).await.unwrap_err().to_string();
    assert!(e.contains("still enumerating"), "{e}");
    let e = q.delete("big").await.unwrap_err().to_string();
    assert!(e.contains("cancel it first"), "{e}");
    // Leasing skips it until it is complete.
    q.register_worker("other-1", "other", 1, vec![])
        .await
        .unwrap();
    let leased = q.lease("other-1", 8).await.unwrap();
    assert!(leased.iter().all(|j| j.study.name == "run"), "{leased:?}");
    let s = loop {
        let s = q.status(Some("big")).await.unwrap().remove(0);
        if s.state != StudyState::Enumerating {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(600), "{s:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let took = t0.elapsed();
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let (worst, beats) = hb.await.unwrap();
    assert_eq!(s.state, StudyState::Active, "{s:?}");
    let rss = peak_rss_mb();
    assert_eq!(s.job_count, n);
    let pool = q.read_pool().clone();
    let (rows, next): (i64, i64) =
        sqlx::query_as("SELECT COUNT(*), MAX(idx) + 1 FROM jobs WHERE study_id = ?")
            .bind(s.study_id)
            .fetch_one(&pool)
            .await
            .unwrap();
    assert_eq!((rows as u64, next as u64), (n, n), "every job once");
    // Spot checks against one enumeration at once of the first and last chunk.
    let head = spec::enumerate_range(&big.spec, 0..100);
    let tail = spec::enumerate_range(&big.spec, n - 100..n);
    for j in head.iter().chain(&tail) {
        assert_eq!(stored_params(&pool, s.study_id, j.index).await, j.params);
    }
    println!(
        "enumerated {n} jobs in {:.1} s ({:.0} jobs/s) in chunks of {ENUMERATE_CHUNK}; \
         {beats} heartbeats meanwhile, slowest {:.0} ms; peak RSS {rss:.0} MB (at start {rss0:.0} MB)",
        took.as_secs_f64(),
        n as f64 / took.as_secs_f64(),
        worst.as_secs_f64() * 1e3
    );
    assert!(worst < Duration::from_secs(1), "a heartbeat took {worst:?}");
    // All at once, N JobDefs alone would be about 0.3 kB each.
    assert!(rss - rss0 < 100.0, "peak RSS grew by {:.0} MB", rss - rss0);
    assert!(beats >= 3, "{beats} heartbeats");
    c.shutdown().await;
}

/// The coordinator binary killed with SIGKILL mid-enumeration: at its restart the
/// enumeration goes on from the last stored chunk, and the study ends with every job
/// exactly once, as enumerated at once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn enumeration_resumes_after_the_coordinator_is_killed() {
    let n: u64 = 200_000;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("queue.db");
    let spec_path = dir.path().join("big.toml");
    std::fs::write(&spec_path, mc_spec("big", n - 1)).unwrap();
    std::fs::write(dir.path().join("trial.bin"), BUNDLED_TRIAL).unwrap();
    let port = free_port();
    let url = format!("http://127.0.0.1:{port}");
    let serve = || {
        Command::new(coordinator_bin())
            .args(["serve", "--db"])
            .arg(&db)
            .args(["--listen", &format!("127.0.0.1:{port}")])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut coord = serve();
    let t0 = Instant::now();
    loop {
        match i2s_coordinator::cli::submit(&spec_path, &url).await {
            Ok(r) => {
                assert_eq!(r.job_count, n);
                break;
            }
            Err(e) => {
                assert!(
                    t0.elapsed() < Duration::from_secs(30),
                    "no coordinator: {e}"
                );
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    }
    // Kill once some chunks, but not all, are stored.
    let count = |pool: sqlx::SqlitePool| async move {
        let r: (i64, i64, String) = sqlx::query_as(
            "SELECT (SELECT COUNT(*) FROM jobs), (SELECT COALESCE(MAX(idx) + 1, 0) FROM jobs),
                    (SELECT state FROM studies WHERE name = 'big')",
        )
        .fetch_one(&pool)
        .await
        .unwrap();
        r
    };
    let pool = queue::open_read_only(&db).await.unwrap();
    let at_kill = loop {
        let (rows, _, state) = count(pool.clone()).await;
        if rows > 0 {
            assert_eq!(state, "enumerating", "finished before the kill: raise n");
            break rows;
        }
        assert!(t0.elapsed() < Duration::from_secs(60));
        tokio::time::sleep(Duration::from_millis(5)).await;
    };
    coord.kill().unwrap();
    coord.wait().unwrap();
    let (rows, _, state) = count(pool.clone()).await;
    assert_eq!(state, "enumerating");
    assert!((rows as u64) < n, "all {n} stored before the kill");
    assert_eq!(
        rows as u64 % ENUMERATE_CHUNK,
        0,
        "only whole chunks are stored"
    );
    let mut coord = serve();
    let t1 = Instant::now();
    let (rows, next, state) = loop {
        let r = count(pool.clone()).await;
        if r.2 != "enumerating" {
            break r;
        }
        assert!(t1.elapsed() < Duration::from_secs(300), "{r:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    coord.kill().unwrap();
    coord.wait().unwrap();
    assert_eq!(state, "active");
    assert_eq!((rows as u64, next as u64), (n, n), "every job once");
    let (text, inputs) = spec::read_study_file(&spec_path).unwrap();
    let prepared = spec::prepare(&text, "big.toml", &inputs).unwrap();
    let sid: i64 = sqlx::query_scalar("SELECT id FROM studies WHERE name = 'big'")
        .fetch_one(&pool)
        .await
        .unwrap();
    for k in [0, 1, at_kill as u64 - 1, at_kill as u64, n - 1] {
        let j = &spec::enumerate_range(&prepared.spec, k..k + 1)[0];
        assert_eq!(stored_params(&pool, sid, k).await, j.params);
    }
    println!("killed after {at_kill} of {n} jobs were stored; the restart stored the rest");
}
