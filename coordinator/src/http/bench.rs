//! `coordinator bench-http`: response times of the dashboard and `status` over large
//! synthetic studies (default 10 studies of 100,000 jobs, a quarter of them finished,
//! some failed), measured over loopback against a real dashboard on the database.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use crate::queue::{self, FailMode, Queue, QueueConfig, StoredResult};
use crate::spec;
use crate::Result;

fn study_name(i: usize) -> String {
    format!("bench-http-{i}")
}

/// Creates the synthetic studies in `db` unless they are there already.
pub async fn populate(q: &Queue, studies: usize, jobs: u64) -> Result<()> {
    let have = q.status(None).await?;
    let inputs = BTreeMap::from([("bench.bin".to_string(), b"bench".to_vec())]);
    let t0 = Instant::now();
    let mut created = false;
    for i in 0..studies {
        let name = study_name(i);
        if have.iter().any(|s| s.name == name) {
            continue;
        }
        let text = format!(
            "name = \"{name}\"\nseed = {i}\nkind = \"systematic\"\ntrials = [\"bench.bin\"]\n\
             [[grid.axis]]\nname = \"theta_seg_deg\"\nmin = 0\nmax = {}\nstep = 1\n\
             [[grid.axis]]\nname = \"segment\"\nvalues = [\"thigh\"]\n\
             [[grid.axis]]\nname = \"config\"\nvalues = [\"anterior\"]\n\
             [[grid.axis]]\nname = \"theta_lat_deg\"\nvalues = [0]\n",
            jobs.saturating_sub(2)
        );
        q.submit(spec::prepare(&text, "bench.toml", &inputs)?)
            .await?;
        created = true;
    }
    if !created {
        return Ok(());
    }
    eprintln!(
        "submitted {studies} studies in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    // A quarter of all jobs finished by one worker: every 50th fails (with markup in
    // its message), every 500th is left leased.
    let t1 = Instant::now();
    q.register_worker("bench-worker", "bench <worker>", 8, Vec::new())
        .await?;
    let target = studies as u64 * jobs / 4;
    let mut finished = 0u64;
    while finished < target {
        let leased = q.lease("bench-worker", 512).await?;
        if leased.is_empty() {
            break;
        }
        let mut done = Vec::new();
        for j in leased {
            if j.key.index % 500 == 499 {
                continue;
            }
            if j.key.index % 50 == 49 {
                let msg = if j.key.index % 100 == 99 {
                    "solver <b>infeasible</b> at frame 12"
                } else {
                    "trial unreadable: <script>alert(1)</script>"
                };
                q.fail("bench-worker", j.key, msg, FailMode::Permanent)
                    .await?;
            } else {
                let metrics = BTreeMap::from([
                    ("r_fz".to_string(), (j.key.index % 97) as f64 / 97.0),
                    ("e_r_fz".to_string(), (j.key.index % 89) as f64 / 89.0),
                ]);
                done.push((
                    j.key,
                    StoredResult {
                        metrics,
                        artifact: None,
                        run_seconds: 0.01,
                    },
                ));
            }
            finished += 1;
        }
        q.complete("bench-worker", done).await?;
    }
    eprintln!(
        "finished {finished} jobs in {:.1} s",
        t1.elapsed().as_secs_f64()
    );
    Ok(())
}

/// median / 95th percentile / max of `n` timings (after one warm-up call) of `f`, ms.
async fn time<F, Fut>(n: usize, mut f: F) -> Result<(f64, f64, f64)>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<()>>,
{
    f().await?; // warm-up, not counted
    let mut ms = Vec::with_capacity(n);
    for _ in 0..n.max(1) {
        let t = Instant::now();
        f().await?;
        ms.push(t.elapsed().as_secs_f64() * 1000.0);
    }
    ms.sort_by(f64::total_cmp);
    let p95 = ms[(ms.len() * 95 / 100).min(ms.len() - 1)];
    Ok((ms[ms.len() / 2], p95, ms[ms.len() - 1]))
}

/// Runs the benchmark and prints one line per endpoint.
pub async fn bench_http(db: &Path, studies: usize, jobs: u64, requests: usize) -> Result<()> {
    // Leases outlive the benchmark: the jobs left leased stay leased.
    let cfg = QueueConfig {
        lease_ttl: Duration::from_secs(7 * 24 * 3600),
        ..QueueConfig::default()
    };
    let q = Queue::open(db, cfg).await?;
    populate(&q, studies, jobs).await?;
    let d = super::start(q.clone(), &super::HttpOptions::new("127.0.0.1:0")).await?;
    let addr = d.addr;
    let first = study_name(0);
    let page = format!("/studies/{first}");
    let api = format!("/api/studies/{first}");
    let report = format!("/studies/{first}/report");
    let info = q.status(Some(&first)).await?.remove(0);
    println!(
        "bench-http: {} studies, {} jobs in `{first}` ({} finished, {} failed), database {}",
        q.status(None).await?.len(),
        info.job_count,
        info.finished_jobs(),
        info.count(queue::JobState::Failed),
        db.display()
    );
    println!(
        "{:<34} {:>9} {:>9} {:>9}",
        "request", "median ms", "p95", "max"
    );
    let get = |path: String| async move {
        let r = super::client::get(addr, &path)
            .await
            .map_err(|e| crate::Error::Transport(format!("GET {path}: {e}")))?;
        if r.status != 200 {
            return Err(crate::Error::Transport(format!(
                "GET {path}: status {}",
                r.status
            )));
        }
        Ok(())
    };
    // The report over every row: computed once (then cached), timed on its own.
    let t = Instant::now();
    get(report.clone()).await?;
    println!(
        "{:<34} {:>9.1}   (first computation, then cached for {} s)",
        format!("GET {report}"),
        t.elapsed().as_secs_f64() * 1000.0,
        super::REPORT_EVERY.as_secs()
    );
    for path in [
        "/api/studies".to_string(),
        page,
        api,
        "/metrics".into(),
        "/".into(),
    ] {
        let (a, m, b) = time(requests, || get(path.clone())).await?;
        println!("{:<34} {a:>9.1} {m:>9.1} {b:>9.1}", format!("GET {path}"));
    }
    let pool = q.read_pool().clone();
    let (a, m, b) = time(requests, || {
        let pool = pool.clone();
        async move { queue::status(&pool, None).await.map(|_| ()) }
    })
    .await?;
    println!(
        "{:<34} {a:>9.1} {m:>9.1} {b:>9.1}",
        "status (all studies, open pool)"
    );
    let (a, m, b) = time(requests, || async {
        crate::cli::status(&crate::cli::Source::Db(db.to_path_buf()), None)
            .await
            .map(|_| ())
    })
    .await?;
    println!(
        "{:<34} {a:>9.1} {m:>9.1} {b:>9.1}",
        "status --db (new pool each time)"
    );
    d.stop().await;
    tokio::time::sleep(Duration::from_millis(10)).await;
    Ok(())
}
