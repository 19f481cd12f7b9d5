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
    let n = 300;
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
    c.shutdown().await;
}
