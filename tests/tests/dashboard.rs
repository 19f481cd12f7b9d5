//! The dashboard (`--http`): metrics against `status`, escaping, event streams that end
//! with their clients, live progress over the API and in a headless browser.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use i2s_coordinator::cli;
use i2s_coordinator::http::{self, client, HttpHandle, HttpOptions};
use i2s_tests::*;
use i2s_worker::executor::{Executor, JobError, JobInput, JobOutput};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// The tests of this file run one at a time: one of them measures the process's CPU.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

async fn dashboard(c: &Cluster, allow_cancel: bool) -> HttpHandle {
    let mut o = HttpOptions::new("127.0.0.1:0");
    o.allow_cancel = allow_cancel;
    http::start(c.server.queue.clone(), &o).await.unwrap()
}

async fn get(addr: SocketAddr, path: &str) -> client::Reply {
    let r = client::get(addr, path).await.unwrap();
    assert_eq!(r.status, 200, "GET {path}: {}", r.body);
    r
}

async fn get_json(addr: SocketAddr, path: &str) -> serde_json::Value {
    serde_json::from_str(&get(addr, path).await.body).unwrap()
}

fn value(v: &prometheus_parse::Value) -> f64 {
    match v {
        prometheus_parse::Value::Counter(x)
        | prometheus_parse::Value::Gauge(x)
        | prometheus_parse::Value::Untyped(x) => *x,
        other => panic!("unexpected metric value {other:?}"),
    }
}

fn sample(scrape: &prometheus_parse::Scrape, metric: &str, labels: &[(&str, &str)]) -> f64 {
    let s = scrape
        .samples
        .iter()
        .find(|s| s.metric == metric && labels.iter().all(|(k, v)| s.labels.get(k) == Some(*v)))
        .unwrap_or_else(|| panic!("no sample {metric} {labels:?}"));
    value(&s.value)
}

/// `/metrics` parses as Prometheus text and its figures are `status`'s (and the counts
/// the triggers keep equal a count of the exported rows).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_parse_and_match_status() {
    let _serial = SERIAL.lock().await;
    let exec = Arc::new(TestExecutor {
        always_fail: vec![3],
        permanent_fail: vec![5, 6],
        ..Default::default()
    });
    let c = start_cluster(2, 2, exec).await;
    c.submit(&grid_spec("m", "systematic", 30, ""), b"t").await;
    c.submit(&grid_spec("other", "validation", 5, ""), b"t")
        .await;
    c.wait_finished("m", Duration::from_secs(60)).await;
    c.wait_finished("other", Duration::from_secs(60)).await;
    let d = dashboard(&c, false).await;
    let r = get(d.addr, "/metrics").await;
    assert!(
        r.header("content-type").unwrap().contains("text"),
        "{:?}",
        r.headers
    );
    let scrape =
        prometheus_parse::Scrape::parse(r.body.lines().map(|l| Ok(l.to_string()))).unwrap();
    let db = c.dir.path().join("queue.db");
    let via_cli = cli::status(&cli::Source::Db(db), None).await.unwrap();
    assert_eq!(via_cli.len(), 2);
    for s in &via_cli {
        let rows = c.export(&s.name).await;
        let mut tally: BTreeMap<String, u64> = BTreeMap::new();
        for r in &rows {
            *tally.entry(r.status.as_str().to_string()).or_default() += 1;
        }
        assert_eq!(s.counts, tally, "kept counts vs rows of {}", s.name);
        for st in JobState::ALL {
            let l = [("study", s.name.as_str()), ("state", st.as_str())];
            assert_eq!(
                sample(&scrape, "i2s_study_jobs", &l),
                s.count(st) as f64,
                "{} {st}",
                s.name
            );
            if st.is_final() {
                assert_eq!(
                    sample(&scrape, "i2s_study_jobs_finished_total", &l),
                    s.count(st) as f64
                );
            }
        }
        assert_eq!(
            sample(&scrape, "i2s_study_job_count", &[("study", &s.name)]),
            s.job_count as f64
        );
    }
    let m = via_cli.iter().find(|s| s.name == "m").unwrap();
    assert_eq!(m.count(JobState::Failed), 3, "{m:?}");
    assert_eq!(m.count(JobState::Done), 28);
    assert_eq!(sample(&scrape, "i2s_workers", &[("state", "live")]), 2.0);
    // Leases: none held once both studies are finished; the expiry counter exists.
    assert_eq!(sample(&scrape, "i2s_leases_held", &[]), 0.0);
    assert!(sample(&scrape, "i2s_leases_expired_total", &[]) >= 0.0);
    // Histograms (process-lifetime, so other tests in this binary may add to them):
    // every accepted job's run time by kind, every writer transaction.
    let hist_count = |metric: &str, labels: &[(&str, &str)]| -> u64 {
        let s = scrape
            .samples
            .iter()
            .find(|s| s.metric == metric && labels.iter().all(|(k, v)| s.labels.get(k) == Some(*v)))
            .unwrap_or_else(|| panic!("no histogram {metric} {labels:?}"));
        match &s.value {
            prometheus_parse::Value::Histogram(b) => {
                b.iter().map(|c| c.count as u64).max().unwrap_or(0)
            }
            other => value(other) as u64,
        }
    };
    for st in &via_cli {
        let n = hist_count("i2s_job_run_seconds", &[("kind", st.kind.as_str())]);
        assert!(n >= st.count(JobState::Done), "{}: {n}", st.kind);
    }
    assert!(hist_count("i2s_queue_write_transaction_seconds", &[]) > 0);
    // Progress over time, with the study's plots.
    let svg = get(d.addr, "/studies/m/plots/progress.svg").await;
    assert_eq!(svg.status, 200);
    let finished = m_finished(&via_cli);
    assert!(
        svg.body.contains("<polyline")
            && svg.body.contains(&format!("jobs finished: {finished} of")),
        "{}",
        svg.body
    );
    // The API says the same.
    let api = get_json(d.addr, "/api/studies").await;
    let am = api
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "m")
        .unwrap();
    assert_eq!(am["counts"]["failed"], 3);
    assert_eq!(am["fraction_finished"], 1.0);
    let detail = get_json(d.addr, "/api/studies/m").await;
    let groups = detail["failure_groups"].as_array().unwrap();
    // Job 3's three attempts and jobs 5, 6: two messages, one group each.
    assert_eq!(groups.len(), 3, "{groups:?}");
    let workers = detail["workers"].as_array().unwrap();
    let done: u64 = workers.iter().map(|w| w["done"].as_u64().unwrap()).sum();
    assert_eq!(done, 28, "{workers:?}");
    assert_eq!(
        get_json(d.addr, "/api/workers")
            .await
            .as_array()
            .unwrap()
            .len(),
        2
    );
    assert_eq!(
        client::get(d.addr, "/api/studies/nope")
            .await
            .unwrap()
            .status,
        404
    );
    d.stop().await;
    c.shutdown().await;
}

/// Finished jobs of study `m`.
fn m_finished(s: &[i2s_coordinator::queue::StudyInfo]) -> u64 {
    s.iter().find(|s| s.name == "m").unwrap().finished_jobs()
}

/// Fails every job with markup in its message.
struct MarkupFail;

impl Executor for MarkupFail {
    fn execute(&self, job: &JobInput) -> Result<JobOutput, JobError> {
        if job.index % 2 == 1 {
            return Err(JobError::permanent(
                "bad <script>alert('x')</script> & \"quotes\"".to_string(),
            ));
        }
        Ok(JobOutput {
            metrics: deterministic_metrics(job),
            artifact: None,
        })
    }
}

/// Error messages and worker names reach the pages escaped; the API keeps them as they
/// are (JSON).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn markup_in_errors_and_names_is_escaped() {
    let _serial = SERIAL.lock().await;
    let mut c = start_cluster(0, 1, Arc::new(MarkupFail)).await;
    // Registration now refuses such a name (`limits::check_worker_name`); a database
    // written by an older release may still hold one, and the pages escape it.
    c.server
        .queue
        .register_worker(
            "<img src=x onerror=alert(1)>-00000001",
            "<img src=x onerror=alert(1)>",
            2,
            vec![],
        )
        .await
        .unwrap();
    c.add_worker("markup", 2, Arc::new(MarkupFail));
    c.submit(&grid_spec("esc", "systematic", 6, ""), b"t").await;
    c.wait_finished("esc", Duration::from_secs(60)).await;
    let d = dashboard(&c, false).await;
    let page = get(d.addr, "/studies/esc").await;
    assert!(
        page.header("content-security-policy")
            .unwrap()
            .contains("script-src 'self'"),
        "{:?}",
        page.headers
    );
    let escaped = "bad &lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt; &amp; &quot;quotes&quot;";
    assert!(page.body.contains(escaped), "{}", page.body);
    for (path, body) in [
        ("/studies/esc", page.body.clone()),
        ("/", get(d.addr, "/").await.body),
        (
            "/studies/esc/report",
            get(d.addr, "/studies/esc/report").await.body,
        ),
    ] {
        assert!(!body.contains("<script>alert"), "{path}: {body}");
        assert!(!body.contains("<img src=x"), "{path}: {body}");
    }
    assert!(get(d.addr, "/")
        .await
        .body
        .contains("&lt;img src=x onerror=alert(1)&gt;"));
    let api = get_json(d.addr, "/api/studies/esc").await;
    assert!(api["failure_groups"][0]["message"]
        .as_str()
        .unwrap()
        .starts_with("bad <script>alert('x')</script>"));
    // An unknown study's name comes back escaped in the error page too.
    let r = client::get(d.addr, "/studies/%3Cscript%3Ex").await.unwrap();
    assert_eq!(r.status, 404);
    assert!(!r.body.contains("<script>x"), "{}", r.body);
    d.stop().await;
    c.shutdown().await;
}

/// CPU time of this process, s.
fn cpu_seconds() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 / 1e6;
    t(u.ru_utime) + t(u.ru_stime)
}

async fn sse_clients(addr: SocketAddr) -> f64 {
    let r = get(addr, "/metrics").await;
    let scrape =
        prometheus_parse::Scrape::parse(r.body.lines().map(|l| Ok(l.to_string()))).unwrap();
    sample(&scrape, "i2s_dashboard_sse_clients", &[])
}

/// Opens an event stream and reads until its first event.
async fn open_stream(addr: SocketAddr, path: &str) -> TcpStream {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n")
            .as_bytes(),
    )
    .await
    .unwrap();
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    while !String::from_utf8_lossy(&buf).contains("data: ") {
        let n = tokio::time::timeout(Duration::from_secs(10), s.read(&mut chunk))
            .await
            .expect("no event within 10 s")
            .unwrap();
        assert!(n > 0, "stream closed: {}", String::from_utf8_lossy(&buf));
        buf.extend_from_slice(&chunk[..n]);
    }
    assert!(String::from_utf8_lossy(&buf).contains("text/event-stream"));
    s
}

/// 200 event-stream clients connected, then dropped: the streams end and the server is
/// idle again within 5 s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dropped_event_streams_end_and_leave_the_server_idle() {
    let _serial = SERIAL.lock().await;
    let c = start_cluster(0, 1, Arc::new(TestExecutor::new())).await;
    c.submit(&grid_spec("sse", "systematic", 50, ""), b"t")
        .await;
    let d = dashboard(&c, false).await;
    let t0 = Instant::now();
    let mut streams = Vec::new();
    for i in 0..200 {
        let path = if i % 2 == 0 {
            "/studies/sse/events"
        } else {
            "/events"
        };
        streams.push(open_stream(d.addr, path).await);
    }
    println!("200 streams open in {:.2} s", t0.elapsed().as_secs_f64());
    assert_eq!(sse_clients(d.addr).await, 200.0);
    let cpu0 = cpu_seconds();
    tokio::time::sleep(Duration::from_secs(2)).await;
    let connected = (cpu_seconds() - cpu0) / 2.0;
    drop(streams);
    let t1 = Instant::now();
    loop {
        let n = sse_clients(d.addr).await;
        if n == 0.0 {
            break;
        }
        assert!(
            t1.elapsed() < Duration::from_secs(5),
            "{n} streams still open 5 s after their clients went away"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let ended = t1.elapsed().as_secs_f64();
    let cpu1 = cpu_seconds();
    tokio::time::sleep(Duration::from_secs(2)).await;
    let idle = (cpu_seconds() - cpu1) / 2.0;
    println!(
        "streams ended {ended:.2} s after the clients went away; CPU with 200 clients \
         {:.1} % of a core, after {:.2} %",
        connected * 100.0,
        idle * 100.0
    );
    assert!(ended < 5.0);
    assert!(
        idle < 0.03,
        "server not idle: {:.1} % of a core",
        idle * 100.0
    );
    d.stop().await;
    c.shutdown().await;
}

/// The API of a running study shows its progress changing, and so does its event
/// stream.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn api_and_events_show_progress_of_a_running_study() {
    let _serial = SERIAL.lock().await;
    let exec = Arc::new(TestExecutor {
        sleep: Duration::from_millis(60),
        ..Default::default()
    });
    let c = start_cluster(2, 1, exec).await;
    c.submit(&grid_spec("live", "systematic", 60, ""), b"t")
        .await;
    let d = dashboard(&c, false).await;
    let mut seen = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(60) {
        let s = get_json(d.addr, "/api/studies/live").await;
        let fin = s["counts"]["done"].as_u64().unwrap_or(0);
        if seen.last() != Some(&fin) {
            seen.push(fin);
        }
        if s["state"] != "active" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    assert!(seen.len() >= 3, "progress seen: {seen:?}");
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
    assert_eq!(*seen.last().unwrap(), 61);
    // The finished study's page, report and exports.
    let page = get(d.addr, "/studies/live").await.body;
    assert!(
        page.contains("id=\"count-done\" data-state=\"done\">61<"),
        "{page}"
    );
    let report = get(d.addr, "/studies/live/report").await.body;
    assert!(report.contains("finished study: 61 of 61"), "{report}");
    let csv = get(d.addr, "/studies/live/export.csv").await;
    assert_eq!(csv.body.lines().count(), 62);
    assert!(csv
        .header("content-disposition")
        .unwrap()
        .contains("live.csv"));
    d.stop().await;
    c.shutdown().await;

    // Events of a running study carry changing counts.
    let exec = Arc::new(TestExecutor {
        sleep: Duration::from_millis(100),
        ..Default::default()
    });
    let c = start_cluster(1, 2, exec).await;
    c.submit(&grid_spec("ev", "systematic", 40, ""), b"t").await;
    let d = dashboard(&c, false).await;
    let mut s = open_stream(d.addr, "/studies/ev/events").await;
    let mut text = String::new();
    let mut chunk = [0u8; 8192];
    let t0 = Instant::now();
    let mut done_values = std::collections::BTreeSet::new();
    while t0.elapsed() < Duration::from_secs(30) && done_values.len() < 3 {
        let n = tokio::time::timeout(Duration::from_secs(5), s.read(&mut chunk))
            .await
            .unwrap()
            .unwrap();
        text.push_str(&String::from_utf8_lossy(&chunk[..n]));
        for line in text.lines().filter(|l| l.starts_with("data: {")) {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&line[6..]) {
                done_values.insert(v["counts"]["done"].as_u64().unwrap_or(0));
            }
        }
    }
    assert!(done_values.len() >= 3, "{done_values:?}");
    drop(s);
    d.stop().await;
    c.shutdown().await;
}

/// Cancelling is off unless allowed, needs the name as confirmation and a request from
/// the dashboard's own page; the listen address must be loopback unless insecure.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_is_guarded_and_non_loopback_is_refused() {
    let _serial = SERIAL.lock().await;
    let c = start_cluster(0, 1, Arc::new(TestExecutor::new())).await;
    c.submit(&grid_spec("cx", "systematic", 10, ""), b"t").await;
    let ro = dashboard(&c, false).await;
    let page = get(ro.addr, "/studies/cx").await.body;
    assert!(!page.contains("cancel-form"));
    let r = client::request(
        ro.addr,
        "POST",
        "/studies/cx/cancel",
        &[],
        Some("confirm=cx"),
    )
    .await
    .unwrap();
    assert_eq!(r.status, 403, "{}", r.body);
    ro.stop().await;
    let rw = dashboard(&c, true).await;
    assert!(get(rw.addr, "/studies/cx")
        .await
        .body
        .contains("cancel-form"));
    let evil = [("Origin", "http://evil.example")];
    let r = client::request(
        rw.addr,
        "POST",
        "/studies/cx/cancel",
        &evil,
        Some("confirm=cx"),
    )
    .await
    .unwrap();
    assert_eq!(r.status, 403, "{}", r.body);
    let r = client::request(
        rw.addr,
        "POST",
        "/studies/cx/cancel",
        &[],
        Some("confirm=no"),
    )
    .await
    .unwrap();
    assert_eq!(r.status, 400, "{}", r.body);
    assert_eq!(
        c.server.queue.status(Some("cx")).await.unwrap()[0].state,
        StudyState::Active
    );
    let origin = format!("http://{}", rw.addr);
    let r = client::request(
        rw.addr,
        "POST",
        "/studies/cx/cancel",
        &[("Origin", &origin)],
        Some("confirm=cx"),
    )
    .await
    .unwrap();
    assert_eq!(r.status, 200, "{}", r.body);
    let s = c.server.queue.status(Some("cx")).await.unwrap().remove(0);
    assert_eq!(s.state, StudyState::Cancelled);
    assert_eq!(s.count(JobState::Cancelled), 11);
    rw.stop().await;

    let e = http::check_listen("0.0.0.0:0", false).await.unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("not a loopback") && msg.contains("--insecure"),
        "{msg}"
    );
    assert!(msg.contains("no authentication"), "{msg}");
    assert!(http::check_listen("0.0.0.0:0", true).await.is_ok());
    assert!(http::check_listen("localhost:0", false).await.is_ok());
    assert!(http::check_listen("[::1]:0", false).await.is_ok());
    c.shutdown().await;
}

/// The headless browser this machine has, if any.
fn chromium() -> Option<std::path::PathBuf> {
    if let Ok(p) = std::env::var("I2S_CHROMIUM") {
        return Some(p.into());
    }
    [
        "chromium",
        "chromium-browser",
        "google-chrome",
        "google-chrome-stable",
    ]
    .iter()
    .find_map(|n| {
        let out = std::process::Command::new("which").arg(n).output().ok()?;
        out.status
            .success()
            .then(|| String::from_utf8_lossy(&out.stdout).trim().into())
    })
}

/// Runs headless Chromium on `url` for `ms` milliseconds of page time; `extra` picks
/// the output (`--dump-dom` or `--screenshot=FILE`).
fn run_chromium(bin: &std::path::Path, url: &str, ms: u64, extra: &[&str]) -> String {
    let profile = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--hide-scrollbars",
            "--window-size=1280,1400",
            &format!("--user-data-dir={}", profile.path().display()),
            &format!("--timeout={ms}"),
        ])
        .args(extra)
        .arg(url)
        .output()
        .expect("chromium runs");
    assert!(
        out.status.success(),
        "chromium failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A transparent loopback proxy in front of the dashboard that adds one image that never
/// loads to the study page: the page's load event then waits, so headless Chromium's
/// `--timeout` decides when it dumps the DOM (it dumps at the load event otherwise,
/// before any live update). Everything else (script, styles, the event stream) is piped
/// through unchanged.
async fn holding_proxy(dashboard: SocketAddr, page: String) -> SocketAddr {
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    tokio::spawn(async move {
        while let Ok((mut inbound, _)) = l.accept().await {
            let page = page.clone();
            tokio::spawn(async move {
                let mut head = Vec::new();
                let mut b = [0u8; 1];
                while !head.ends_with(b"\r\n\r\n") {
                    if inbound.read(&mut b).await.unwrap_or(0) == 0 {
                        return;
                    }
                    head.push(b[0]);
                }
                let text = String::from_utf8_lossy(&head).into_owned();
                let path = text.split(' ').nth(1).unwrap_or("/").to_string();
                if path == "/hold" {
                    tokio::time::sleep(Duration::from_secs(120)).await;
                    return;
                }
                if path == page {
                    let r = client::get(dashboard, &path).await.unwrap();
                    let body = r
                        .body
                        .replace("</body>", "<img src=\"/hold\" alt=\"\"></body>");
                    let ct = r.header("content-type").unwrap_or("text/html").to_string();
                    let _ = inbound
                        .write_all(
                            format!(
                                "HTTP/1.1 200 OK\r\ncontent-type: {ct}\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
                                body.len()
                            )
                            .as_bytes(),
                        )
                        .await;
                    return;
                }
                let Ok(mut out) = TcpStream::connect(dashboard).await else {
                    return;
                };
                if out.write_all(&head).await.is_ok() {
                    let _ = tokio::io::copy_bidirectional(&mut inbound, &mut out).await;
                }
            });
        }
    });
    addr
}

/// The finished counts the page's script logged, in order.
fn logged_finished(dom: &str) -> Vec<u64> {
    dom.match_indices("<li data-finished=\"")
        .filter_map(|(i, m)| {
            let rest = &dom[i + m.len()..];
            rest[..rest.find('"')?].parse().ok()
        })
        .collect()
}

/// A running study's page in headless Chromium: the figures change between two moments
/// without a reload (the page's own log of live updates), and a screenshot is taken
/// (to `I2S_SCREENSHOT` if set, e.g. docs/dashboard.png).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn browser_sees_progress_without_reload() {
    let _serial = SERIAL.lock().await;
    let Some(bin) = chromium() else {
        println!("SKIPPED: no chromium, chromium-browser or google-chrome on PATH (apt-get install chromium)");
        return;
    };
    let exec = Arc::new(TestExecutor {
        sleep: Duration::from_millis(120),
        always_fail: vec![7, 19],
        permanent_fail: vec![11, 23, 31],
        ..Default::default()
    });
    let c = start_cluster(2, 2, exec).await;
    c.submit(&grid_spec("walk-sweep", "systematic", 400, ""), b"t")
        .await;
    let d = dashboard(&c, true).await;
    let proxy = holding_proxy(d.addr, "/studies/walk-sweep".into()).await;
    let url = format!("http://{proxy}/studies/walk-sweep");
    let (b2, u2) = (bin.clone(), url.clone());
    let dom = tokio::task::spawn_blocking(move || run_chromium(&b2, &u2, 4000, &["--dump-dom"]))
        .await
        .unwrap();
    let seen = logged_finished(&dom);
    println!("one page load, live updates of `finished`: {seen:?}");
    assert!(seen.len() >= 2, "fewer than two live updates: {dom}");
    assert!(
        seen.first() < seen.last(),
        "progress did not change on the page: {seen:?}"
    );
    assert!(dom.contains("id=\"progress\""), "{dom}");
    // The visible figure is the last update's, not the one the page was served with.
    let shown = format!("<span id=\"finished\">{}</span>", seen.last().unwrap());
    assert!(dom.contains(&shown), "{shown} not on the page: {dom}");
    let shot = std::env::var("I2S_SCREENSHOT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| c.dir.path().join("dashboard.png"));
    let arg = format!("--screenshot={}", shot.display());
    let (b3, u2) = (bin.clone(), url.clone());
    tokio::task::spawn_blocking(move || run_chromium(&b3, &u2, 2500, &[&arg]))
        .await
        .unwrap();
    let png = std::fs::read(&shot).unwrap();
    assert!(png.starts_with(b"\x89PNG"), "not a PNG: {}", shot.display());
    println!("screenshot: {} ({} bytes)", shot.display(), png.len());
    // A second moment, a second load: further on.
    let (b2, u2) = (bin.clone(), url.clone());
    let dom2 = tokio::task::spawn_blocking(move || run_chromium(&b2, &u2, 2500, &["--dump-dom"]))
        .await
        .unwrap();
    let seen2 = logged_finished(&dom2);
    assert!(seen2.last() > seen.last(), "{seen:?} then {seen2:?}");
    d.stop().await;
    c.shutdown().await;
}
