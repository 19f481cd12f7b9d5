//! Issue 15: `WatchStudy` streams end when their client goes away. A study that does not
//! change would otherwise keep each dropped stream polling the queue forever (2,000 of
//! them held a coordinator at 160–190 % CPU). Its own test binary: the open-stream
//! gauge is process-wide.

use std::sync::Arc;
use std::time::{Duration, Instant};

use i2s_tests::*;
use tokio_stream::StreamExt;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dropped_watch_streams_end() {
    // No workers: the study stays active and unchanged.
    let c = start_cluster(0, 1, Arc::new(TestExecutor::new())).await;
    c.submit(&grid_spec("idle", "validation", 5, ""), b"t")
        .await;
    let gauge = || i2s_coordinator::telemetry::global().watch_streams.get();
    let mut client = i2s_coordinator::cli::client(&c.server.url()).await.unwrap();
    // Must show 7: 2,000 streams opened, then dropped.
    let n = 2000;
    let mut streams = Vec::new();
    for _ in 0..n {
        let mut s = client
            .watch_study(i2s_proto::v1::WatchStudyRequest {
                study: "idle".into(),
            })
            .await
            .unwrap()
            .into_inner();
        // Each stream is live: its first status arrives.
        assert!(s.next().await.unwrap().is_ok());
        streams.push(s);
    }
    assert_eq!(gauge(), n, "every stream counted while open");
    drop(streams);
    let t0 = Instant::now();
    while gauge() > 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "{} of {n} dropped streams still running after 5 s",
            gauge()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Then idle: this process (coordinator and client) uses under 5 % of one core over
    // the next two seconds.
    let cpu = || {
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
        let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        s(u.ru_utime) + s(u.ru_stime)
    };
    let ended = t0.elapsed();
    let (c0, w0) = (cpu(), Instant::now());
    tokio::time::sleep(Duration::from_secs(2)).await;
    let share = (cpu() - c0) / w0.elapsed().as_secs_f64();
    println!(
        "{n} streams dropped; all ended after {:.2} s; then {:.1} % CPU",
        ended.as_secs_f64(),
        share * 100.0
    );
    assert!(
        share < 0.05,
        "{:.1} % CPU after the streams ended",
        share * 100.0
    );
    c.shutdown().await;
}
