//! Issue 15, operations: a backup while serving, deleting a study with its inputs,
//! pruning workers that are gone.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use i2s_coordinator::queue::{self, Queue, QueueConfig, StoredResult};
use i2s_coordinator::spec;
use i2s_tests::*;

/// `backup` while a study runs: the copy passes its integrity check and holds every
/// job; a backup after the end exports exactly what the live database does; an
/// existing file is never overwritten.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn backup_while_serving_is_consistent() {
    let exec = Arc::new(TestExecutor {
        sleep: Duration::from_millis(5),
        ..Default::default()
    });
    let c = start_cluster(2, 2, exec).await;
    c.submit(&grid_spec("bk", "validation", 300, ""), b"trial")
        .await;
    let db = c.dir.path().join("queue.db");
    // Mid-run.
    let mid = c.dir.path().join("mid.db");
    let o = queue::backup(&db, &mid).await.unwrap();
    assert_eq!((o.studies, o.jobs), (1, 300), "{o:?}");
    let e = queue::backup(&db, &mid).await.unwrap_err().to_string();
    assert!(e.contains("never overwrites"), "{e}");
    c.wait_finished("bk", Duration::from_secs(120)).await;
    let end = c.dir.path().join("end.db");
    queue::backup(&db, &end).await.unwrap();
    let live = c.export("bk").await;
    let pool = queue::open_read_only(&end).await.unwrap();
    let copied = queue::export(&pool, "bk", true).await.unwrap();
    assert_eq!(results_view(&live), results_view(&copied));
    c.shutdown().await;
}

/// `delete`: refused while active; removes the study's jobs and the inputs no other
/// study uses; a shared input stays until its last study goes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delete_removes_a_study_and_its_unshared_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let q = Queue::open(&dir.path().join("q.db"), test_queue_config())
        .await
        .unwrap();
    let submit = |name: &str, trial: &[u8]| {
        spec::prepare(
            &grid_spec(name, "validation", 3, ""),
            "t.toml",
            &BTreeMap::from([("trial.bin".to_string(), trial.to_vec())]),
        )
        .unwrap()
    };
    q.submit(submit("a", b"shared trial")).await.unwrap();
    q.submit(submit("b", b"shared trial")).await.unwrap();
    q.submit(submit("c", b"trial of c only")).await.unwrap();
    let e = q.delete("a").await.unwrap_err().to_string();
    assert!(e.contains("cancel it first"), "{e}");
    for s in ["a", "b", "c"] {
        q.cancel(s).await.unwrap();
    }
    let inputs = |q: &Queue| {
        let pool = q.read_pool().clone();
        async move { sqlx_count(&pool, "SELECT COUNT(*) FROM inputs").await }
    };
    assert_eq!(inputs(&q).await, 2);
    let o = q.delete("a").await.unwrap();
    assert_eq!((o.jobs, o.inputs), (3, 0), "the shared trial stays: {o:?}");
    let o = q.delete("c").await.unwrap();
    assert_eq!((o.jobs, o.inputs, o.input_bytes), (3, 1, 15), "{o:?}");
    assert_eq!(inputs(&q).await, 1);
    let o = q.delete("b").await.unwrap();
    assert_eq!((o.jobs, o.inputs), (3, 1), "{o:?}");
    assert_eq!(inputs(&q).await, 0);
    assert!(q.status(None).await.unwrap().is_empty());
    assert!(q.export("a", false).await.is_err());
    // The name is free again, and a new study under it starts clean.
    let o = q.submit(submit("a", b"new")).await.unwrap();
    assert!(o.created);
    assert_eq!(q.export("a", false).await.unwrap().len(), 3);
}

async fn sqlx_count(pool: &sqlx::SqlitePool, sql: &str) -> i64 {
    sqlx::query_scalar(sql).fetch_one(pool).await.unwrap()
}

/// Workers not seen for the worker TTL are pruned, unless they hold a lease.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gone_workers_are_pruned_after_their_ttl() {
    let dir = tempfile::tempdir().unwrap();
    let q = Queue::open(
        &dir.path().join("q.db"),
        QueueConfig {
            lease_ttl: Duration::from_secs(60),
            worker_ttl: Duration::from_millis(500),
            ..QueueConfig::default()
        },
    )
    .await
    .unwrap();
    q.submit(
        spec::prepare(
            &grid_spec("p", "validation", 2, ""),
            "t.toml",
            &BTreeMap::from([("trial.bin".to_string(), b"t".to_vec())]),
        )
        .unwrap(),
    )
    .await
    .unwrap();
    q.register_worker("idle-1", "idle", 1, vec![])
        .await
        .unwrap();
    q.register_worker("busy-1", "busy", 1, vec![])
        .await
        .unwrap();
    let job = q.lease("busy-1", 1).await.unwrap().remove(0);
    tokio::time::sleep(Duration::from_millis(700)).await;
    q.reap().await.unwrap();
    let ids = |q: &Queue| {
        let pool = q.read_pool().clone();
        async move {
            queue::workers(&pool, None)
                .await
                .unwrap()
                .into_iter()
                .map(|w| w.id)
                .collect::<Vec<_>>()
        }
    };
    assert_eq!(ids(&q).await, vec!["busy-1".to_string()]);
    // Once its job is done and its TTL passes, it goes too.
    q.complete("busy-1", vec![(job.key, StoredResult::default())])
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(700)).await;
    q.reap().await.unwrap();
    assert!(ids(&q).await.is_empty());
}

/// A worker keeps its id across a coordinator restart (it sends it back at its new
/// registration), so the job it held before the restart is still its own: it completes
/// at the first attempt, with no failure charged.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_keeps_its_leases_across_a_coordinator_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("q.db");
    let port = free_port();
    let listen = format!("127.0.0.1:{port}");
    let cfg = QueueConfig {
        lease_ttl: Duration::from_secs(3),
        ..test_queue_config()
    };
    let srv = i2s_coordinator::server::start(&db, &listen, cfg.clone())
        .await
        .unwrap();
    srv.queue
        .submit(
            spec::prepare(
                &grid_spec("rs", "validation", 2, ""),
                "t.toml",
                &BTreeMap::from([("trial.bin".to_string(), b"t".to_vec())]),
            )
            .unwrap(),
        )
        .await
        .unwrap();
    let exec = Arc::new(TestExecutor {
        sleep: Duration::from_millis(1500),
        ..Default::default()
    });
    let (stop, _) = tokio::sync::watch::channel(false);
    let mut wcfg = test_worker_config(&srv.url(), "keeper", 2, &dir.path().join("cache"));
    wcfg.max_backoff = Duration::from_millis(100);
    let mut rx = stop.subscribe();
    let worker = tokio::spawn(i2s_worker::client::run(wcfg, exec.clone(), async move {
        let _ = rx.changed().await;
    }));
    // Both jobs leased, then the coordinator goes away while they run.
    let t0 = std::time::Instant::now();
    while exec.executions().len() < 2 {
        assert!(t0.elapsed() < Duration::from_secs(20));
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let before = srv.queue.export("rs", false).await.unwrap();
    let holder = before[0].worker.clone().unwrap();
    srv.stop().await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let srv = i2s_coordinator::server::start(&db, &listen, cfg)
        .await
        .unwrap();
    let s = wait_finished(&srv.queue, "rs", Duration::from_secs(30)).await;
    assert_eq!(s.count(JobState::Done), 2, "{s:?}");
    for r in srv.queue.export("rs", false).await.unwrap() {
        assert_eq!((r.attempts, r.failures), (1, 0), "{r:?}");
        assert_eq!(r.worker.as_deref(), Some(holder.as_str()));
    }
    assert_eq!(exec.executions().len(), 2, "nothing ran twice");
    let _ = stop.send(true);
    let stats = worker.await.unwrap().unwrap();
    assert_eq!((stats.accepted, stats.rejected), (2, 0), "{stats:?}");
    srv.stop().await;
}
