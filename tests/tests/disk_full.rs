//! Issue 15, must show 5: a full database (SQLite `max_page_count`, what `--max-db-bytes`
//! sets; a full disk gives the same SQLITE_FULL). A submission fails with an error that
//! says so, completions in flight are refused as retryable and workers keep them, and
//! once there is space again the study finishes with every job done once.
//! `PRAGMA integrity_check` stays `ok` throughout.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use i2s_coordinator::spec;
use i2s_tests::*;

async fn integrity(pool: &sqlx::SqlitePool) -> String {
    sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_one(pool)
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_database_fails_clearly_and_the_study_finishes_after() {
    let exec = Arc::new(TestExecutor {
        sleep: Duration::from_millis(300),
        ..Default::default()
    });
    let c = start_cluster(2, 2, exec.clone()).await;
    let q = c.server.queue.clone();
    let pool = q.read_pool().clone();
    let trial = |n: usize| BTreeMap::from([("trial.bin".to_string(), vec![7u8; n])]);
    q.submit(
        spec::prepare(
            &grid_spec("full", "validation", 40, ""),
            "f.toml",
            &trial(10),
        )
        .unwrap(),
    )
    .await
    .unwrap();
    // Jobs in flight, then no room to grow.
    let t0 = Instant::now();
    while exec.executions().len() < 4 {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "workers ran nothing"
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    q.set_max_db_bytes(Some(1)).await.unwrap();
    let more = || {
        spec::prepare(
            &grid_spec("more", "validation", 50, ""),
            "m.toml",
            &trial(300_000),
        )
        .unwrap()
    };
    let e = q.submit(more()).await.unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, i2s_coordinator::Error::Full(_)) && msg.contains("database is full"),
        "{msg}"
    );
    assert_eq!(integrity(&pool).await, "ok");
    assert!(
        q.status(Some("more")).await.is_err(),
        "nothing of it stored"
    );
    // The results of the jobs in flight need new pages and are refused as full
    // (UNAVAILABLE): the workers keep them and send them again.
    tokio::time::sleep(Duration::from_millis(700)).await;
    let stuck = q.status(Some("full")).await.unwrap().remove(0);
    assert!(stuck.count(JobState::Done) < 40, "{stuck:?}");
    assert_eq!(integrity(&pool).await, "ok");
    // Space returns.
    q.set_max_db_bytes(None).await.unwrap();
    let s = c.wait_finished("full", Duration::from_secs(120)).await;
    assert_eq!(s.count(JobState::Done), 40, "{s:?}");
    assert_eq!(s.count(JobState::Failed), 0, "{s:?}");
    assert_eq!(integrity(&pool).await, "ok");
    let rows = c.export("full").await;
    assert!(rows.iter().all(|r| r.metrics.contains_key("u0")));
    // The one refused submission can be sent again now.
    q.submit(more()).await.unwrap();
    println!(
        "while full: {} of 40 done; after: all 40 done, {} executions",
        stuck.count(JobState::Done),
        exec.executions().len()
    );
    c.shutdown().await;
}
