//! Shared helpers of the end-to-end tests: a cluster (coordinator + workers over
//! loopback gRPC, real SQLite in a temp dir) and deterministic test executors.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

pub use i2s_coordinator::queue::{ExportRow, JobState, QueueConfig, StudyState};
use i2s_coordinator::server::{self, ServerHandle};
use i2s_coordinator::spec;
use i2s_worker::client::{WorkerConfig, WorkerStats};
use i2s_worker::executor::{Executor, JobError, JobInput, JobOutput};
use tokio::sync::watch;
use tokio::task::JoinHandle;

/// Metrics that depend only on (seed, params, baseline): the same on every worker.
pub fn deterministic_metrics(job: &JobInput) -> BTreeMap<String, f64> {
    let mut x = job.seed;
    let mut next = || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut m = BTreeMap::new();
    m.insert("u0".into(), next());
    m.insert("u1".into(), next());
    let p: f64 = job
        .params
        .as_object()
        .map(|o| o.values().filter_map(|v| v.as_f64()).sum())
        .unwrap_or(0.0);
    m.insert("param_sum".into(), p);
    if let Some((_, b)) = &job.baseline {
        m.insert(
            "baseline_u0".into(),
            b.metrics.get("u0").copied().unwrap_or(f64::NAN),
        );
    }
    m
}

/// A deterministic test executor that records every execution and can be told to fail
/// some indices always (a failure of the attempt, retried), to fail some as
/// deterministic (not retried), or to sleep.
#[derive(Default)]
pub struct TestExecutor {
    pub sleep: Duration,
    pub always_fail: Vec<u64>,
    pub permanent_fail: Vec<u64>,
    pub executions: Mutex<Vec<(i64, u64, u64)>>,
    pub count: AtomicU64,
}

impl TestExecutor {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn executions(&self) -> Vec<(i64, u64, u64)> {
        self.executions.lock().unwrap().clone()
    }
}

impl Executor for TestExecutor {
    fn execute(&self, job: &JobInput) -> Result<JobOutput, JobError> {
        self.executions
            .lock()
            .unwrap()
            .push((job.study_id, job.index, job.attempt));
        self.count.fetch_add(1, Ordering::SeqCst);
        if !self.sleep.is_zero() {
            std::thread::sleep(self.sleep);
        }
        if self.always_fail.contains(&job.index) {
            return Err(format!("synthetic failure of job {}", job.index).into());
        }
        if self.permanent_fail.contains(&job.index) {
            return Err(JobError::permanent(format!(
                "synthetic bad input of job {}",
                job.index
            )));
        }
        // The trial input must be there and match what was submitted.
        let trial = job
            .inputs
            .iter()
            .find(|i| i.role == "trial")
            .ok_or("no trial input")?;
        let bytes = std::fs::read(&trial.path).map_err(|e| e.to_string())?;
        let mut metrics = deterministic_metrics(job);
        metrics.insert("trial_bytes".into(), bytes.len() as f64);
        Ok(JobOutput {
            metrics,
            artifact: Some(format!("index,{}\n", job.index).into_bytes()),
        })
    }
}

/// A coordinator with in-process workers.
pub struct Cluster {
    pub dir: tempfile::TempDir,
    pub server: ServerHandle,
    stop: watch::Sender<bool>,
    pub workers: Vec<JoinHandle<i2s_worker::Result<WorkerStats>>>,
}

/// Fast timings for tests.
pub fn test_queue_config() -> QueueConfig {
    QueueConfig {
        lease_ttl: Duration::from_millis(1500),
        retry_base: Duration::from_millis(20),
        retry_max: Duration::from_millis(200),
        ..QueueConfig::default()
    }
}

/// Worker settings for tests.
pub fn test_worker_config(url: &str, name: &str, threads: usize, cache: &Path) -> WorkerConfig {
    let mut c = WorkerConfig::new(url, threads);
    c.name = name.into();
    c.cache_dir = cache.to_path_buf();
    c.idle_poll = Duration::from_millis(20);
    c.max_backoff = Duration::from_millis(200);
    c
}

/// Starts a coordinator on 127.0.0.1:0 with a fresh database and `n` workers of
/// `threads` threads each running `executor`.
pub async fn start_cluster(n: usize, threads: usize, executor: Arc<dyn Executor>) -> Cluster {
    let dir = tempfile::tempdir().unwrap();
    let server = server::start(
        &dir.path().join("queue.db"),
        "127.0.0.1:0",
        test_queue_config(),
    )
    .await
    .unwrap();
    let (stop, _) = watch::channel(false);
    let mut c = Cluster {
        dir,
        server,
        stop,
        workers: Vec::new(),
    };
    for i in 0..n {
        c.add_worker(&format!("w{i}"), threads, executor.clone());
    }
    c
}

impl Cluster {
    pub fn add_worker(&mut self, name: &str, threads: usize, executor: Arc<dyn Executor>) {
        let cfg = test_worker_config(
            &self.server.url(),
            name,
            threads,
            &self.dir.path().join(format!("cache-{name}")),
        );
        let mut rx = self.stop.subscribe();
        self.workers.push(tokio::spawn(i2s_worker::client::run(
            cfg,
            executor,
            async move {
                let _ = rx.changed().await;
            },
        )));
    }

    /// Submits a spec text with one trial file named `trial.bin` of given content.
    pub async fn submit(&self, text: &str, trial: &[u8]) -> spec::PreparedStudy {
        let prepared = spec::prepare(
            text,
            "test.toml",
            &BTreeMap::from([("trial.bin".to_string(), trial.to_vec())]),
        )
        .unwrap();
        self.server.queue.submit(prepared.clone()).await.unwrap();
        prepared
    }

    pub async fn wait_finished(
        &self,
        name: &str,
        timeout: Duration,
    ) -> i2s_coordinator::queue::StudyInfo {
        wait_finished(&self.server.queue, name, timeout).await
    }

    pub async fn export(&self, name: &str) -> Vec<ExportRow> {
        self.server.queue.export(name, true).await.unwrap()
    }

    pub async fn shutdown(self) -> Vec<WorkerStats> {
        let _ = self.stop.send(true);
        let mut out = Vec::new();
        for w in self.workers {
            if let Ok(Ok(s)) = w.await {
                out.push(s);
            }
        }
        self.server.stop().await;
        out
    }
}

/// Waits until a study is no longer active.
pub async fn wait_finished(
    q: &i2s_coordinator::queue::Queue,
    name: &str,
    timeout: Duration,
) -> i2s_coordinator::queue::StudyInfo {
    let t0 = std::time::Instant::now();
    loop {
        let s = q.status(Some(name)).await.unwrap().remove(0);
        if !s.state.is_open() {
            return s;
        }
        assert!(
            t0.elapsed() < timeout,
            "study {name} not finished after {timeout:?}: {s:?}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// A grid study spec of `n` sample jobs (plus a baseline when `kind` has one). A
/// validation study's axes must be pipeline settings: its axis is `max_gap_frames`
/// (any count is valid), the others' a free parameter `x`.
pub fn grid_spec(name: &str, kind: &str, n: usize, extra: &str) -> String {
    let (axis, fixed) = if kind == "validation" {
        ("max_gap_frames", "")
    } else {
        // A systematic study's other three axes, one value each: n samples.
        (
            "theta_seg_deg",
            "[[grid.axis]]\nname = \"segment\"\nvalues = [\"thigh\"]\n\
             [[grid.axis]]\nname = \"config\"\nvalues = [\"anterior\"]\n\
             [[grid.axis]]\nname = \"theta_lat_deg\"\nvalues = [0]\n",
        )
    };
    format!(
        "name = \"{name}\"\nseed = 42\nkind = \"{kind}\"\ntrials = [\"trial.bin\"]\nmax_attempts = 3\n{extra}\n\
         [[grid.axis]]\nname = \"{axis}\"\nmin = 0\nmax = {}\nstep = 1\n{fixed}",
        n - 1
    )
}

/// The deterministic part of an export (no worker names, timings or attempts).
pub fn results_view(rows: &[ExportRow]) -> Vec<(u64, String, JobState, String)> {
    rows.iter()
        .map(|r| {
            (
                r.index,
                r.params.to_string(),
                r.status,
                serde_json::to_string(&r.metrics).unwrap(),
            )
        })
        .collect()
}

/// The coordinator binary built by this workspace (target/<profile>/coordinator).
pub fn coordinator_bin() -> PathBuf {
    if let Ok(p) = std::env::var("I2S_COORDINATOR_BIN") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let p = dir.join("coordinator");
    assert!(
        p.exists(),
        "coordinator binary not found at {} (run the tests with `cargo test --workspace`)",
        p.display()
    );
    p
}

/// A free TCP port on 127.0.0.1.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}
