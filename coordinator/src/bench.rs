//! `coordinator bench-queue`: job round-trips per second (lease → no-op job → complete)
//! over loopback gRPC with real SQLite, for several worker counts and batch sizes.

use std::sync::Arc;
use std::time::{Duration, Instant};

use i2s_worker::client::WorkerConfig;
use i2s_worker::executor::{Executor, JobInput, JobOutput};

use crate::queue::QueueConfig;
use crate::server;
use crate::spec;
use crate::Result;

/// An executor that does nothing but return one metric.
pub struct NoopExecutor;

impl Executor for NoopExecutor {
    fn execute(
        &self,
        job: &JobInput,
    ) -> std::result::Result<JobOutput, i2s_worker::executor::JobError> {
        let mut out = JobOutput::default();
        out.metrics.insert("index".into(), job.index as f64);
        Ok(out)
    }
}

/// One measured configuration.
#[derive(Debug, Clone)]
pub struct BenchRow {
    pub workers: usize,
    pub batch: usize,
    pub jobs: u64,
    pub seconds: f64,
}

impl BenchRow {
    pub fn per_second(&self) -> f64 {
        self.jobs as f64 / self.seconds
    }
}

/// Runs one configuration on a fresh database in `dir`.
pub async fn bench_one(
    dir: &std::path::Path,
    workers: usize,
    batch: usize,
    jobs: u64,
) -> Result<BenchRow> {
    let db = dir.join(format!("bench-w{workers}-b{batch}.db"));
    let _ = std::fs::remove_file(&db);
    let srv = server::start(&db, "127.0.0.1:0", QueueConfig::default()).await?;
    let text = format!(
        "name = \"bench\"\nseed = 1\nkind = \"validation\"\ntrials = [\"noop.bin\"]\n\
         [[grid.axis]]\nname = \"max_gap_frames\"\nmin = 0\nmax = {}\nstep = 1\n",
        jobs - 1
    );
    let inputs = std::collections::BTreeMap::from([("noop.bin".to_string(), b"noop".to_vec())]);
    let prepared = spec::prepare(&text, "bench.toml", &inputs)?;
    srv.queue.submit(prepared).await?;
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let t0 = Instant::now();
    let mut hs = Vec::new();
    for i in 0..workers {
        let mut cfg = WorkerConfig::new(srv.url(), batch);
        cfg.name = format!("bench-{i}");
        cfg.cache_dir = dir.join("cache");
        cfg.idle_poll = Duration::from_millis(5);
        let mut rx = stop_rx.clone();
        hs.push(tokio::spawn(i2s_worker::client::run(
            cfg,
            Arc::new(NoopExecutor),
            async move {
                let _ = rx.changed().await;
            },
        )));
    }
    loop {
        let s = srv.queue.status(Some("bench")).await?;
        if !s[0].state.is_open() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let seconds = t0.elapsed().as_secs_f64();
    let _ = stop_tx.send(true);
    for h in hs {
        let _ = h.await;
    }
    let s = srv.queue.status(Some("bench")).await?;
    assert_eq!(
        s[0].count(crate::queue::JobState::Done),
        jobs,
        "every bench job done"
    );
    srv.stop().await;
    let _ = std::fs::remove_file(&db);
    Ok(BenchRow {
        workers,
        batch,
        jobs,
        seconds,
    })
}

/// Runs the whole matrix and prints one line per configuration.
pub async fn bench_queue(jobs: u64, workers: &[usize], batches: &[usize]) -> Result<Vec<BenchRow>> {
    let dir = tempfile_dir();
    let mut rows = Vec::new();
    for &w in workers {
        for &b in batches {
            let r = bench_one(&dir, w, b, jobs).await?;
            println!(
                "queue_round_trips_per_s workers={:<3} batch={:<3} jobs={} seconds={:.3} round_trips_per_s={:.0}",
                r.workers,
                r.batch,
                r.jobs,
                r.seconds,
                r.per_second()
            );
            rows.push(r);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(rows)
}

fn tempfile_dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("i2s-bench-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&d);
    d
}
