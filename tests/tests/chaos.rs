//! Chaos (issue 15, must show 4): a 600-job study run by worker processes and a
//! coordinator process that are killed with SIGKILL at random moments (20 workers, 5
//! coordinators, each replaced at once / restarted on the same database and port).
//!
//! What is asserted, and why it shows the claim:
//!
//! * **Same results.** The final export's (index, params, status, metrics) equal those of
//!   a clean in-process run of the same spec: every job done, no result lost or altered.
//! * **No job accepted twice.** A completion is accepted only for a `leased` row holding
//!   the completion's attempt, and it moves the row to `done`; the `jobs_worker_done`
//!   trigger adds one to `study_workers.done` of the lease's holder in that transaction.
//!   A second acceptance would need `done → leased → done` and count the job twice, so
//!   Σ `study_workers.done` == number of jobs (and every row `done`) means one accepted
//!   completion per job. The worker side agrees: each survivor executed exactly as many
//!   jobs as it got accepted and none of its completions was rejected, and no
//!   (index, attempt) was run by two processes (the execution logs).
//! * **No attempt charged to coordinator downtime.** The queue charges a failed attempt
//!   (the `failures` column) to the lease's holder: the `jobs_worker_failure` trigger
//!   adds it to `study_workers.failures` of the worker id in the row. Every worker
//!   process has a unique name and the coordinator names its ids `<name>-<hex>`
//!   (a reconnecting worker keeps its id), so the counters sum per process. The only legitimate charge here is a lease that expired because its
//!   holder was SIGKILLed (the executor never fails). So: (a) right after each worker
//!   kill (before any of its leases can have expired: a live worker heartbeats every
//!   TTL/3) the victim has 0 failures, i.e. nothing was charged while it was alive;
//!   (b) every process that was never killed ends with 0 failures (and leases ≥ done: a
//!   lease may be given back untried, uncharged);
//!   (c) every killed process ends with failures ≤ leases − done (each lease it held at
//!   its death charged at most once); (d) the failures in the export
//!   sum to exactly those, and every row has attempts > failures. So every
//!   attempt charged in the study was a lease of a worker that had died, and none was
//!   charged to the 5 coordinator outages — although each outage lasts longer than the
//!   lease TTL: at each restart the leases the live workers held at the kill had
//!   already expired by their deadlines (asserted), so without the restart grace the
//!   reaper's first tick would have charged them and (b) would fail. A failure of
//!   (a) or (b) lists each charged lease of the process: whether it was stored at a
//!   coordinator kill (and how long before the kill it was leased) and whether its
//!   holder ever ran it. A lease the coordinator committed in the instant before its
//!   SIGKILL, whose reply never reached the worker, is given back untried when the
//!   restart's grace ends unclaimed (`Queue::open`); were it charged, it would show as
//!   "leased 0.x ms before coordinator kill k; never run by its holder".
//!
//! Kills happen at random moments from a seeded RNG: the kind order, the victims, the
//! outage lengths and small offsets are fixed by the seed; each event waits for a
//! progress threshold (jobs done, spread over the first two thirds of the study), so
//! the events spread over the run on a slow or a fast machine. Chaos starts once every
//! first worker has finished a job: the trial input is then in the workers' shared
//! cache, so no worker fetches an input over gRPC during an outage (a fetch cut by an
//! outage gives the lease back untried after the reconnect, `start_job` in
//! worker/src/client.rs).
//!
//! The worker processes are this test binary itself, re-executed to run the ignored
//! test `chaos_worker_process` (the tests' `TestExecutor` behind the real worker client
//! loop, a unique name per process, an execution log), since `test_worker` names every
//! process alike.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use i2s_coordinator::queue;
use i2s_tests::*;
use i2s_worker::executor::{Executor, JobError, JobInput, JobOutput};
use sqlx::{Row, SqlitePool};

/// The bundled walk: the trial `submit` checks.
const BUNDLED_TRIAL: &[u8] = include_bytes!("../../data/gait/overground_pig_fullbody.c3d");

const STUDY: &str = "chaos";
/// Grid samples; with the systematic kind's baseline, 600 jobs.
const SAMPLES: usize = 599;
const JOBS: usize = SAMPLES + 1;
/// Lease TTL of the coordinator (s); workers heartbeat every TTL/3.
const LEASE_TTL_S: f64 = 1.5;
/// Worker processes alive at a time, threads each, and the test executor's sleep per
/// job: at most 6 jobs run at once, so 600 jobs need ≥ 15 s of coordinator uptime.
const LIVE_WORKERS: usize = 3;
const THREADS: usize = 2;
const JOB_SLEEP_MS: u64 = 150;
const WORKER_KILLS: usize = 20;
const COORDINATOR_KILLS: usize = 5;
/// Events happen between these fractions of the jobs done.
const FIRST_EVENT_AT: f64 = 0.04;
const LAST_EVENT_AT: f64 = 0.64;
const SEED: u64 = 0x15_c4a0_5eed;
/// Set for a worker process: URL, cache dir, name, sleep ms, execution log (tab-separated).
const WORKER_ENV: &str = "I2S_CHAOS_WORKER";

/// A seeded splitmix64.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The study: the systematic kind's baseline and `SAMPLES` grid samples (as
/// `grid_spec`, with attempts to spare: a job may lose several leases to kills).
fn chaos_spec() -> String {
    format!(
        "name = \"{STUDY}\"\nseed = 15\nkind = \"systematic\"\ntrials = [\"trial.bin\"]\nmax_attempts = 10\n\
         [[grid.axis]]\nname = \"theta_seg_deg\"\nmin = 0\nmax = {}\nstep = 1\n\
         [[grid.axis]]\nname = \"segment\"\nvalues = [\"thigh\"]\n\
         [[grid.axis]]\nname = \"config\"\nvalues = [\"anterior\"]\n\
         [[grid.axis]]\nname = \"theta_lat_deg\"\nvalues = [0]\n",
        SAMPLES - 1
    )
}

/// The same spec run without chaos (in-process coordinator and workers).
async fn reference_export(spec: &str) -> Vec<(u64, String, JobState, String)> {
    let c = start_cluster(2, 2, Arc::new(TestExecutor::new())).await;
    c.submit(spec, BUNDLED_TRIAL).await;
    c.wait_finished(STUDY, Duration::from_secs(120)).await;
    let v = results_view(&c.export(STUDY).await);
    c.shutdown().await;
    v
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// The worker process a coordinator id `<name>-<8 hex>` belongs to.
fn process_of(worker_id: &str) -> &str {
    worker_id.rsplit_once('-').map_or(worker_id, |(p, _)| p)
}

// ---------------------------------------------------------------------------------
// The worker process.

/// The tests' executor, logging "index attempt" of every execution it starts.
struct LoggingExecutor {
    inner: TestExecutor,
    log: Mutex<std::fs::File>,
}

impl Executor for LoggingExecutor {
    fn execute(&self, job: &JobInput) -> Result<JobOutput, JobError> {
        // One write per line (append mode): complete lines even if killed.
        let line = format!("{} {}\n", job.index, job.attempt);
        self.log
            .lock()
            .unwrap()
            .write_all(line.as_bytes())
            .map_err(|e| e.to_string())?;
        self.inner.execute(job)
    }
}

/// A worker process of the chaos test (only when started by it with `I2S_CHAOS_WORKER`;
/// otherwise it returns at once). Runs until SIGTERM, then prints its stats.
#[test]
#[ignore = "a worker process of the chaos test, which starts it with I2S_CHAOS_WORKER set"]
fn chaos_worker_process() {
    let Ok(conf) = std::env::var(WORKER_ENV) else {
        return;
    };
    let f: Vec<&str> = conf.split('\t').collect();
    let &[url, cache, name, sleep_ms, log] = f.as_slice() else {
        panic!("bad {WORKER_ENV}: {conf:?}");
    };
    let exec = LoggingExecutor {
        inner: TestExecutor {
            sleep: Duration::from_millis(sleep_ms.parse().unwrap()),
            ..Default::default()
        },
        log: Mutex::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(log)
                .unwrap(),
        ),
    };
    let cfg = test_worker_config(url, name, THREADS, Path::new(cache));
    let rt = tokio::runtime::Runtime::new().unwrap();
    let stats = rt.block_on(async move {
        let mut term =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).unwrap();
        i2s_worker::client::run(cfg, Arc::new(exec), async move {
            term.recv().await;
        })
        .await
        .unwrap()
    });
    println!(
        "\nchaos-stats executed={} accepted={} rejected={} failed={}",
        stats.executed, stats.accepted, stats.rejected, stats.failed
    );
}

struct WorkerProc {
    name: String,
    child: Child,
}

/// The worker processes; kills whatever still runs when dropped (a failed test).
struct Fleet {
    dir: PathBuf,
    url: String,
    started: usize,
    live: Vec<WorkerProc>,
}

impl Fleet {
    fn exec_log(&self, name: &str) -> PathBuf {
        self.dir.join(format!("exec-{name}.log"))
    }

    fn spawn(&mut self) {
        let name = format!("chaos-w{}", self.started);
        self.started += 1;
        let conf = [
            self.url.clone(),
            // One cache for all: only the first workers fetch the trial.
            self.dir.join("cache").display().to_string(),
            name.clone(),
            JOB_SLEEP_MS.to_string(),
            self.exec_log(&name).display().to_string(),
        ]
        .join("\t");
        let child = Command::new(std::env::current_exe().unwrap())
            .args([
                "chaos_worker_process",
                "--exact",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(WORKER_ENV, conf)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        self.live.push(WorkerProc { name, child });
    }
}

impl Drop for Fleet {
    fn drop(&mut self) {
        for w in &mut self.live {
            let _ = w.child.kill();
            let _ = w.child.wait();
        }
    }
}

// ---------------------------------------------------------------------------------
// The coordinator process.

struct CoordinatorProc {
    db: PathBuf,
    dir: PathBuf,
    port: u16,
    starts: usize,
    child: Option<Child>,
}

impl CoordinatorProc {
    fn log(&self, n: usize) -> PathBuf {
        self.dir.join(format!("coordinator-{n}.log"))
    }

    /// Starts `coordinator serve` on the database and port; returns once it listens.
    async fn start(&mut self) {
        assert!(self.child.is_none());
        let log = std::fs::File::create(self.log(self.starts)).unwrap();
        self.starts += 1;
        let mut child = Command::new(coordinator_bin())
            .args(["serve", "--db"])
            .arg(&self.db)
            .args([
                "--listen",
                &format!("127.0.0.1:{}", self.port),
                "--lease-ttl",
                &LEASE_TTL_S.to_string(),
                "--retry-base",
                "0.02",
            ])
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        loop {
            if let Some(st) = child.try_wait().unwrap() {
                panic!(
                    "coordinator exited at start ({st}): {}",
                    std::fs::read_to_string(self.log(self.starts - 1)).unwrap_or_default()
                );
            }
            if tokio::net::TcpStream::connect(("127.0.0.1", self.port))
                .await
                .is_ok()
            {
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "coordinator not listening after 60 s"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        self.child = Some(child);
    }

    fn kill(&mut self) {
        let mut c = self.child.take().expect("coordinator running");
        c.kill().unwrap(); // SIGKILL
        c.wait().unwrap();
    }

    fn assert_alive(&mut self) {
        if let Some(c) = &mut self.child {
            if let Some(st) = c.try_wait().unwrap() {
                panic!("coordinator exited on its own: {st}");
            }
        }
    }

    /// The "lease expired" lines of every incarnation (which lease was charged to whom).
    fn expiries(&self) -> String {
        (0..self.starts)
            .flat_map(|n| {
                std::fs::read_to_string(self.log(n))
                    .unwrap_or_default()
                    .lines()
                    .filter(|l| l.contains("lease expired"))
                    .map(|l| format!("[coordinator {n}] {l}\n"))
                    .collect::<Vec<_>>()
            })
            .collect()
    }
}

impl Drop for CoordinatorProc {
    fn drop(&mut self) {
        if let Some(c) = &mut self.child {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

// ---------------------------------------------------------------------------------
// Reading the database.

/// A worker process's counters (`study_workers` summed over its ids) and the leases
/// it holds, read in one statement (one snapshot).
#[derive(Debug, Default, Clone, Copy, PartialEq)]
struct Counts {
    leases: u64,
    done: u64,
    failures: u64,
    held: u64,
}

async fn per_process(pool: &SqlitePool) -> BTreeMap<String, Counts> {
    let rows = sqlx::query(
        "SELECT sw.worker, sw.leases, sw.done, sw.failures,
                (SELECT COUNT(*) FROM jobs j WHERE j.study_id = sw.study_id AND j.worker = sw.worker AND j.state = 'leased')
         FROM study_workers sw JOIN studies s ON s.id = sw.study_id WHERE s.name = ?",
    )
    .bind(STUDY)
    .fetch_all(pool)
    .await
    .unwrap();
    let mut out: BTreeMap<String, Counts> = BTreeMap::new();
    for r in rows {
        let id: String = r.get(0);
        let c = out.entry(process_of(&id).to_string()).or_default();
        c.leases += r.get::<i64, _>(1) as u64;
        c.done += r.get::<i64, _>(2) as u64;
        c.failures += r.get::<i64, _>(3) as u64;
        c.held += r.get::<i64, _>(4) as u64;
    }
    out
}

/// A lease as stored.
#[derive(Debug, Clone)]
struct Lease {
    index: u64,
    attempt: u64,
    holder: String,
    leased_at: f64,
    deadline: f64,
}

/// Every leased job.
async fn leases(pool: &SqlitePool) -> Vec<Lease> {
    sqlx::query(
        "SELECT idx, attempt, worker, leased_at, lease_expires FROM jobs WHERE state = 'leased'",
    )
    .fetch_all(pool)
    .await
    .unwrap()
    .into_iter()
    .map(|r| Lease {
        index: r.get::<i64, _>(0) as u64,
        attempt: r.get::<i64, _>(1) as u64,
        holder: r.get::<Option<String>, _>(2).unwrap_or_default(),
        leased_at: r.get::<Option<f64>, _>(3).unwrap_or(0.0),
        deadline: r.get::<Option<f64>, _>(4).unwrap_or(0.0),
    })
    .collect()
}

async fn done_count(pool: &SqlitePool) -> (u64, StudyState) {
    let s = queue::status(pool, Some(STUDY)).await.unwrap().remove(0);
    (s.count(JobState::Done), s.state)
}

/// Waits until at least `n` jobs are done; the study must still be running.
async fn wait_done(pool: &SqlitePool, n: u64, coord: &mut CoordinatorProc) {
    let t0 = Instant::now();
    loop {
        coord.assert_alive();
        let (done, state) = done_count(pool).await;
        if done >= n {
            return;
        }
        assert_eq!(
            state,
            StudyState::Active,
            "the study ended before the chaos did ({done} done)"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no progress to {n} done jobs in 120 s ({done} done)"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Event {
    KillWorker,
    KillCoordinator,
}

/// A worker kill: the victim's counters right after its death.
struct Kill {
    name: String,
    at_death: Counts,
}

/// A coordinator kill: when, the leases stored at that moment, how many of them the live
/// workers held and how many of those had passed their deadline when the coordinator
/// came back, and the outage.
struct Outage {
    killed_at: f64,
    leases: Vec<Lease>,
    live_held: usize,
    expired_at_restart: usize,
    seconds: f64,
}

/// Removes the terminal colour codes of a log line.
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut it = s.chars();
    while let Some(c) = it.next() {
        if c == '\x1b' {
            for d in it.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// For a failed assertion: every expired lease the coordinators logged whose holder is
/// one of `names`, with what the test knows of it: was it stored at a coordinator kill
/// (then how long before the kill it was leased) and did its holder ever run it.
fn explain_charges(
    names: &BTreeSet<String>,
    coord: &CoordinatorProc,
    outages: &[Outage],
    fleet: &Fleet,
) -> String {
    let mut out = String::new();
    for line in coord.expiries().lines() {
        let l = strip_ansi(line);
        let parsed = (|| {
            let holder = l
                .split("lease expired: worker ")
                .nth(1)?
                .split_whitespace()
                .next()?;
            let attempt: u64 = l.split("(lease ").nth(1)?.split(')').next()?.parse().ok()?;
            let index: u64 = l
                .split("index=")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()?;
            Some((holder.to_string(), attempt, index))
        })();
        let Some((holder, attempt, index)) = parsed else {
            out.push_str(&format!("(unparsed) {l}\n"));
            continue;
        };
        let p = process_of(&holder);
        if !names.contains(p) {
            continue;
        }
        let ran = std::fs::read_to_string(fleet.exec_log(p))
            .unwrap_or_default()
            .lines()
            .any(|x| x == format!("{index} {attempt}"));
        let at_kill = outages.iter().enumerate().find_map(|(k, o)| {
            o.leases
                .iter()
                .find(|x| x.index == index && x.attempt == attempt)
                .map(|x| {
                    format!(
                        "leased {:.1} ms before coordinator kill {k}",
                        1e3 * (o.killed_at - x.leased_at)
                    )
                })
        });
        out.push_str(&format!(
            "charged: job {index} attempt {attempt} held by {holder}; {}; {} by its holder\n",
            at_kill.unwrap_or_else(|| "not leased at any coordinator kill".into()),
            if ran { "run" } else { "never run" }
        ));
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn chaos_random_sigkills_of_workers_and_coordinator_change_nothing() {
    let t_start = Instant::now();
    let spec = chaos_spec();
    let expected = reference_export(&spec).await;
    assert_eq!(expected.len(), JOBS);
    let t_reference = t_start.elapsed();

    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("queue.db");
    let spec_path = dir.path().join("chaos.toml");
    std::fs::write(&spec_path, &spec).unwrap();
    std::fs::write(dir.path().join("trial.bin"), BUNDLED_TRIAL).unwrap();
    let port = free_port();
    let url = format!("http://127.0.0.1:{port}");
    let mut coord = CoordinatorProc {
        db: db.clone(),
        dir: dir.path().to_path_buf(),
        port,
        starts: 0,
        child: None,
    };
    coord.start().await;
    // Submit with the CLI (gRPC).
    let out = Command::new(coordinator_bin())
        .arg("submit")
        .arg(&spec_path)
        .args(["--coordinator", &url])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains(&format!("{JOBS} jobs")),
        "submit failed: {stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let pool = queue::open_read_only(&db).await.unwrap();

    let mut fleet = Fleet {
        dir: dir.path().to_path_buf(),
        url: url.clone(),
        started: 0,
        live: Vec::new(),
    };
    for _ in 0..LIVE_WORKERS {
        fleet.spawn();
    }
    // Chaos starts when every first worker has a job done (the input is cached).
    let t0 = Instant::now();
    loop {
        let p = per_process(&pool).await;
        if fleet
            .live
            .iter()
            .all(|w| p.get(&w.name).is_some_and(|c| c.done > 0))
        {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the first workers did not all finish a job in 60 s: {p:?}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }

    let mut rng = Rng(SEED);
    let mut events = [
        vec![Event::KillWorker; WORKER_KILLS],
        vec![Event::KillCoordinator; COORDINATOR_KILLS],
    ]
    .concat();
    for i in (1..events.len()).rev() {
        let j = rng.below(i + 1);
        events.swap(i, j);
    }
    let mut kills: Vec<Kill> = Vec::new();
    let mut outages: Vec<Outage> = Vec::new();
    let t_chaos = Instant::now();
    let n_events = events.len() as f64;
    for (k, ev) in events.iter().enumerate() {
        let frac =
            FIRST_EVENT_AT + (LAST_EVENT_AT - FIRST_EVENT_AT) * (k as f64 + rng.unit()) / n_events;
        wait_done(&pool, (frac * JOBS as f64) as u64, &mut coord).await;
        tokio::time::sleep(Duration::from_millis(rng.below(120) as u64)).await;
        match ev {
            Event::KillWorker => {
                let mut w = fleet.live.remove(rng.below(fleet.live.len()));
                w.child.kill().unwrap(); // SIGKILL
                w.child.wait().unwrap();
                let at_death = per_process(&pool)
                    .await
                    .get(&w.name)
                    .copied()
                    .unwrap_or_default();
                assert_eq!(
                    at_death.failures,
                    0,
                    "{} had an attempt charged while it was alive: {at_death:?}\n{}",
                    w.name,
                    explain_charges(&BTreeSet::from([w.name.clone()]), &coord, &outages, &fleet)
                );
                // Every lease it got is done, still held, or was given back untried (a
                // start cut off by an outage, or a lease the restart found unclaimed):
                // never charged while it was alive (asserted above).
                assert!(
                    at_death.leases >= at_death.done + at_death.held,
                    "{at_death:?}"
                );
                kills.push(Kill {
                    name: w.name,
                    at_death,
                });
                fleet.spawn();
            }
            Event::KillCoordinator => {
                let killed_at = unix_now();
                coord.kill();
                let t_kill = Instant::now();
                let stored = leases(&pool).await;
                let live: BTreeSet<&str> = fleet.live.iter().map(|w| w.name.as_str()).collect();
                let live_deadlines: Vec<f64> = stored
                    .iter()
                    .filter(|l| live.contains(process_of(&l.holder)))
                    .map(|l| l.deadline)
                    .collect();
                // Longer than the TTL: every lease's deadline passes during the outage.
                let down = LEASE_TTL_S + 0.3 + 0.4 * rng.unit();
                tokio::time::sleep(Duration::from_secs_f64(down)).await;
                let now = unix_now();
                let expired = live_deadlines.iter().filter(|&&e| e < now).count();
                coord.start().await;
                outages.push(Outage {
                    killed_at,
                    leases: stored,
                    live_held: live_deadlines.len(),
                    expired_at_restart: expired,
                    seconds: t_kill.elapsed().as_secs_f64(),
                });
            }
        }
    }
    let chaos_seconds = t_chaos.elapsed().as_secs_f64();
    let (done_after_chaos, _) = done_count(&pool).await;

    // The study finishes.
    let t0 = Instant::now();
    loop {
        coord.assert_alive();
        let (done, state) = done_count(&pool).await;
        if state != StudyState::Active {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(180),
            "study not finished 180 s after the chaos ({done} done)"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let t_finished = t_start.elapsed();

    // Stop the survivors (SIGTERM: they report their stats), then the coordinator.
    let mut survivor_stats: BTreeMap<String, BTreeMap<String, u64>> = BTreeMap::new();
    for w in std::mem::take(&mut fleet.live) {
        unsafe {
            libc::kill(w.child.id() as i32, libc::SIGTERM);
        }
        let name = w.name.clone();
        let pid = w.child.id() as i32;
        let out = tokio::time::timeout(
            Duration::from_secs(60),
            tokio::task::spawn_blocking(move || w.child.wait_with_output().unwrap()),
        )
        .await
        .unwrap_or_else(|_| {
            unsafe {
                libc::kill(pid, libc::SIGKILL);
            }
            panic!("{name} did not stop within 60 s of SIGTERM")
        })
        .unwrap();
        assert!(out.status.success(), "{name} exited with {}", out.status);
        let text = String::from_utf8_lossy(&out.stdout);
        let line = text
            .lines()
            .find_map(|l| l.split_once("chaos-stats ").map(|(_, s)| s))
            .unwrap_or_else(|| panic!("{name} printed no stats: {text}"));
        let stats = line
            .split_whitespace()
            .filter_map(|kv| kv.split_once('='))
            .map(|(k, v)| (k.to_string(), v.parse().unwrap()))
            .collect();
        survivor_stats.insert(name, stats);
    }
    coord.kill();
    let expiries = coord.expiries();

    // 1. The export equals the clean run's.
    let rows = queue::export(&pool, STUDY, false).await.unwrap();
    assert_eq!(rows.len(), JOBS);
    assert!(rows.iter().all(|r| r.status == JobState::Done));
    let got = results_view(&rows);
    if let Some((g, e)) = got.iter().zip(&expected).find(|(g, e)| g != e) {
        panic!("export differs from an uninterrupted run: {g:?} against {e:?}");
    }

    // 2. One accepted completion per job. Every lease but the last of a job was charged
    // or given back untried (a worker whose connection went before the job started, or
    // a lease carried through a restart that never reached its worker): not more
    // failures than leases before the accepted one.
    let procs = per_process(&pool).await;
    let total_done: u64 = procs.values().map(|c| c.done).sum();
    assert_eq!(total_done, JOBS as u64, "accepted completions: {procs:?}");
    for r in &rows {
        assert!(
            r.attempts > r.failures,
            "job {}: {} attempts, {} failures",
            r.index,
            r.attempts,
            r.failures
        );
    }

    // 3. Every charged attempt was a lease of a killed worker, held at its death.
    let killed: BTreeSet<&str> = kills.iter().map(|k| k.name.as_str()).collect();
    let never_killed: BTreeSet<String> = procs
        .keys()
        .filter(|n| !killed.contains(n.as_str()))
        .cloned()
        .collect();
    let charged_to_live = explain_charges(&never_killed, &coord, &outages, &fleet);
    for (name, c) in &procs {
        assert_eq!(c.held, 0, "{name} still holds leases: {c:?}");
        if killed.contains(name.as_str()) {
            assert!(
                c.failures <= c.leases - c.done,
                "{name} (killed): a lease it held at its death is charged at most once: {c:?}\n{expiries}"
            );
        } else {
            assert_eq!(
                c.failures, 0,
                "{name} was never killed but had attempts charged: {c:?}\n{charged_to_live}"
            );
            assert!(c.leases >= c.done, "{name}: {c:?}");
        }
    }
    let charged_to_killed: u64 = kills
        .iter()
        .map(|k| procs.get(&k.name).map_or(0, |c| c.failures))
        .sum();
    let held_at_deaths: u64 = kills.iter().map(|k| k.at_death.held).sum();
    let export_failures: u64 = rows.iter().map(|r| r.failures).sum();
    assert_eq!(export_failures, charged_to_killed, "{expiries}");
    assert!(
        held_at_deaths > 0,
        "no kill caught a worker holding a lease"
    );
    // A request a victim sent just before its SIGKILL may be served after it: a lease
    // (charged as well) or a completion (accepted, so not charged).
    let after_death = |f: fn(&Counts) -> u64| -> u64 {
        kills
            .iter()
            .map(|k| f(&procs.get(&k.name).copied().unwrap_or_default()) - f(&k.at_death))
            .sum()
    };
    let (late_leases, late_done) = (after_death(|c| c.leases), after_death(|c| c.done));
    // The outages mattered: the live workers' leases had passed their deadlines.
    for (i, o) in outages.iter().enumerate() {
        assert!(
            o.live_held > 0 && o.expired_at_restart == o.live_held,
            "outage {i}: {} leases of live workers, {} past their deadline at the restart",
            o.live_held,
            o.expired_at_restart
        );
    }

    // 4. The workers' side: survivors got every executed job accepted, none rejected.
    for (name, s) in &survivor_stats {
        let c = procs.get(name).copied().unwrap_or_default();
        assert_eq!(s["rejected"], 0, "{name}: {s:?}");
        assert_eq!(s["failed"], 0, "{name}: {s:?}");
        assert_eq!(s["executed"], c.done, "{name}: {s:?} {c:?}");
    }
    // No lease ran in two processes; each job's accepted attempt ran in its holder.
    let mut ran_by: BTreeMap<(u64, u64), String> = BTreeMap::new();
    for n in 0..fleet.started {
        let name = format!("chaos-w{n}");
        let log = std::fs::read_to_string(fleet.exec_log(&name)).unwrap_or_default();
        for l in log.lines() {
            let (i, a) = l.split_once(' ').unwrap();
            let key = (i.parse().unwrap(), a.parse().unwrap());
            if let Some(other) = ran_by.insert(key, name.clone()) {
                panic!("lease {key:?} ran in {other} and {name}");
            }
        }
    }
    for r in &rows {
        let holder = process_of(r.worker.as_deref().unwrap_or_default());
        assert_eq!(
            ran_by.get(&(r.index, r.attempts)).map(String::as_str),
            Some(holder),
            "job {}: accepted attempt {} was not run by its holder",
            r.index,
            r.attempts
        );
    }

    // 5. The database is intact.
    drop(pool);
    let mut conn = <sqlx::SqliteConnection as sqlx::Connection>::connect(&format!(
        "sqlite://{}",
        db.display()
    ))
    .await
    .unwrap();
    let check: Vec<String> = sqlx::query("PRAGMA integrity_check")
        .fetch_all(&mut conn)
        .await
        .unwrap()
        .iter()
        .map(|r| r.get(0))
        .collect();
    assert_eq!(check, vec!["ok".to_string()]);

    let rerun = rows.iter().filter(|r| r.attempts > 1).count();
    eprintln!(
        "chaos: {JOBS} jobs, {} worker kills ({held_at_deaths} leases held at the kills, \
         served after the kill: {late_leases} leases and {late_done} completions; \
         {charged_to_killed} attempts charged, {rerun} jobs re-run), {} coordinator kills \
         (outages {:.1?} s; live workers' leases past their deadline at the restarts: {:?}); \
         {done_after_chaos} done when the chaos ended after {chaos_seconds:.1} s; \
         reference run {:.1} s, study finished at {:.1} s, total {:.1} s",
        kills.len(),
        outages.len(),
        outages.iter().map(|o| o.seconds).collect::<Vec<_>>(),
        outages
            .iter()
            .map(|o| o.expired_at_restart)
            .collect::<Vec<_>>(),
        t_reference.as_secs_f64(),
        t_finished.as_secs_f64(),
        t_start.elapsed().as_secs_f64()
    );
    assert_eq!(kills.len(), WORKER_KILLS);
    assert_eq!(outages.len(), COORDINATOR_KILLS);
}
