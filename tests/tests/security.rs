//! Issue 15, must show 1 and 2: tokens with roles, leases bound to their holder by a
//! secret, limits on what a result may carry, TLS and mTLS on loopback with a test CA.

use std::sync::Arc;
use std::time::Duration;

use i2s_coordinator::auth::{Security, ServerTls, Tokens};
use i2s_coordinator::server::{self, ServeOptions, ServerHandle};
use i2s_proto as pb;
use i2s_tests::*;
use i2s_worker::auth::{Client, ClientAuth};
use tonic::Code;

const WORKER_TOKEN: &str = "w0rker-t0ken-0123456789abcdef";
const CLIENT_TOKEN: &str = "cl1ent-t0ken-0123456789abcdef";

fn tokens() -> Tokens {
    Tokens::parse(
        "tokens",
        &format!("worker {WORKER_TOKEN}\nclient {CLIENT_TOKEN}\n"),
    )
    .unwrap()
}

async fn secured(dir: &std::path::Path, tls: Option<ServerTls>) -> ServerHandle {
    server::start_with(
        &dir.join("queue.db"),
        "127.0.0.1:0",
        test_queue_config(),
        ServeOptions {
            security: Security {
                tokens: Some(tokens()),
                tls,
                insecure: false,
            },
            health_listen: None,
        },
    )
    .await
    .unwrap()
}

async fn connect(url: &str, token: Option<&str>) -> Client {
    i2s_coordinator::cli::client_with(
        url,
        &ClientAuth {
            token: token.map(String::from),
            ..Default::default()
        },
    )
    .await
    .unwrap()
}

fn submit_request(name: &str) -> pb::SubmitStudyRequest {
    pb::SubmitStudyRequest {
        spec_toml: grid_spec(name, "validation", 4, ""),
        spec_path: "study.toml".into(),
        inputs: vec![pb::InputFile {
            role: "trial".into(),
            name: "trial.bin".into(),
            content: b"trial".to_vec(),
        }],
    }
}

fn register(name: &str) -> pb::RegisterWorkerRequest {
    pb::RegisterWorkerRequest {
        protocol_version: pb::PROTOCOL_VERSION,
        worker_name: name.into(),
        threads: 1,
        kinds: vec![],
        pipeline_schema: i2s_study::settings::schema_fingerprint(),
        resume_worker_id: String::new(),
    }
}

/// Everything a forger could change, per job.
fn snapshot(rows: &[ExportRow]) -> Vec<String> {
    rows.iter()
        .map(|r| {
            format!(
                "{} {:?} {} {} {:?} {}",
                r.index,
                r.status,
                r.attempts,
                r.failures,
                r.worker,
                serde_json::to_string(&r.metrics).unwrap()
            )
        })
        .collect()
}

/// Must show 1: no token, an unknown token, or the other role's token is refused, and
/// nothing is stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calls_without_the_right_token_are_refused_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let srv = secured(dir.path(), None).await;
    let url = srv.url();
    // No token, an unknown one: UNAUTHENTICATED, for every role's calls.
    for token in [None, Some("not-a-token-0123456789")] {
        let mut c = connect(&url, token).await;
        let e = c.submit_study(submit_request("s")).await.unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
        let e = c
            .get_study_status(pb::GetStudyStatusRequest::default())
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
        let e = c.register_worker(register("w")).await.unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
    }
    // A worker token may not submit, watch or cancel; a client token may not lease.
    let mut w = connect(&url, Some(WORKER_TOKEN)).await;
    let e = w.submit_study(submit_request("s")).await.unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    assert!(e.message().contains("client token"), "{}", e.message());
    let e = w
        .cancel_study(pb::CancelStudyRequest { study: "s".into() })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    let mut c = connect(&url, Some(CLIENT_TOKEN)).await;
    let e = c.register_worker(register("w")).await.unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    let e = c
        .lease_jobs(pb::LeaseJobsRequest {
            worker_id: "w".into(),
            max_jobs: 4,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    // Nothing was stored.
    assert!(srv.queue.status(None).await.unwrap().is_empty());
    // The right token does it.
    let r = c
        .submit_study(submit_request("s"))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.job_count, 4);
    srv.stop().await;
}

/// Must show 1: a lease is bound to its holder. Another registered worker, with the
/// attempt right and the secret wrong (or even right), cannot complete, heartbeat,
/// release or fail it; an unregistered id cannot lease or fail anything; a worker
/// without a pipeline schema is refused. The database is unchanged by all of it, and
/// the holder then completes normally.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lease_is_bound_to_its_holder_and_secret() {
    let dir = tempfile::tempdir().unwrap();
    let srv = secured(dir.path(), None).await;
    let url = srv.url();
    let mut c = connect(&url, Some(CLIENT_TOKEN)).await;
    c.submit_study(submit_request("bound")).await.unwrap();
    let mut a = connect(&url, Some(WORKER_TOKEN)).await;
    let mut b = connect(&url, Some(WORKER_TOKEN)).await;
    let mut no_schema = register("noschema");
    no_schema.pipeline_schema.clear();
    let e = a.register_worker(no_schema).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    let e = a.register_worker(register("evil\nname")).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    let aid = a
        .register_worker(register("holder"))
        .await
        .unwrap()
        .into_inner()
        .worker_id;
    let bid = b
        .register_worker(register("forger"))
        .await
        .unwrap()
        .into_inner()
        .worker_id;
    // An unregistered id is leased nothing.
    let e = b
        .lease_jobs(pb::LeaseJobsRequest {
            worker_id: "never-registered".into(),
            max_jobs: 4,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    let job = a
        .lease_jobs(pb::LeaseJobsRequest {
            worker_id: aid.clone(),
            max_jobs: 1,
        })
        .await
        .unwrap()
        .into_inner()
        .jobs
        .remove(0);
    assert_eq!(job.lease_secret.len(), 32);
    let before = snapshot(&srv.queue.export("bound", false).await.unwrap());
    let real = pb::LeaseRef {
        study_id: job.study_id,
        index: job.index,
        attempt: job.attempt,
        secret: job.lease_secret.clone(),
    };
    let guessed = pb::LeaseRef {
        secret: format!("{:032x}", 1u128),
        ..real.clone()
    };
    let forged = pb::JobResult {
        metrics: vec![pb::Metric {
            name: "u0".into(),
            value: -1.0,
        }],
        artifact: None,
        run_seconds: 0.1,
    };
    let denied = |r: Result<_, tonic::Status>, what: &str| {
        let e = r.err().unwrap_or_else(|| panic!("{what} was accepted"));
        assert_eq!(e.code(), Code::PermissionDenied, "{what}: {e:?}");
    };
    // The holder's id with a guessed secret, or another worker with the real secret.
    for (wid, lease) in [(&aid, &guessed), (&bid, &guessed), (&bid, &real)] {
        let complete = pb::CompleteJobsRequest {
            worker_id: wid.clone(),
            completions: vec![pb::Completion {
                lease: Some(lease.clone()),
                result: Some(forged.clone()),
            }],
        };
        denied(
            b.complete_jobs(complete).await.map(|_| ()),
            "forged completion",
        );
        let hb = pb::HeartbeatRequest {
            worker_id: wid.clone(),
            leases: vec![lease.clone()],
        };
        denied(b.heartbeat(hb).await.map(|_| ()), "forged heartbeat");
        for (release, permanent) in [(true, false), (false, true)] {
            let fail = pb::FailJobRequest {
                worker_id: wid.clone(),
                lease: Some(lease.clone()),
                error: "forged".into(),
                release,
                permanent,
            };
            denied(b.fail_job(fail).await.map(|_| ()), "forged fail/release");
        }
    }
    // No secret at all.
    let bare = pb::LeaseRef {
        secret: String::new(),
        ..real.clone()
    };
    let fail = pb::FailJobRequest {
        worker_id: aid.clone(),
        lease: Some(bare),
        error: "x".into(),
        release: false,
        permanent: true,
    };
    denied(b.fail_job(fail).await.map(|_| ()), "fail without a secret");
    // A never-registered id failing the job permanently.
    let fail = pb::FailJobRequest {
        worker_id: "never-registered".into(),
        lease: Some(real.clone()),
        error: "x".into(),
        release: false,
        permanent: true,
    };
    let e = b.fail_job(fail).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    // A non-finite metric from the holder is refused too (and names the metric).
    let nan = pb::CompleteJobsRequest {
        worker_id: aid.clone(),
        completions: vec![pb::Completion {
            lease: Some(real.clone()),
            result: Some(pb::JobResult {
                metrics: vec![pb::Metric {
                    name: "r_fz".into(),
                    value: f64::NAN,
                }],
                artifact: None,
                run_seconds: 0.1,
            }),
        }],
    };
    let e = a.complete_jobs(nan).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(e.message().contains("r_fz"), "{}", e.message());
    let after = snapshot(&srv.queue.export("bound", false).await.unwrap());
    assert_eq!(before, after, "the database changed");
    // The holder heartbeats and completes.
    let hb = a
        .heartbeat(pb::HeartbeatRequest {
            worker_id: aid.clone(),
            leases: vec![real.clone()],
        })
        .await
        .unwrap()
        .into_inner();
    assert!(hb.lost.is_empty());
    let ok = a
        .complete_jobs(pb::CompleteJobsRequest {
            worker_id: aid.clone(),
            completions: vec![pb::Completion {
                lease: Some(real.clone()),
                result: Some(pb::JobResult {
                    metrics: vec![pb::Metric {
                        name: "u0".into(),
                        value: 0.25,
                    }],
                    artifact: None,
                    run_seconds: 0.1,
                }),
            }],
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(ok.outcomes, vec![pb::CompletionOutcome::Accepted as i32]);
    let rows = srv.queue.export("bound", false).await.unwrap();
    let r = rows.iter().find(|r| r.index == job.index).unwrap();
    assert_eq!(r.status, JobState::Done);
    assert_eq!(r.metrics["u0"], Some(0.25));
    srv.stop().await;
}

/// Must show 2 and the worker side of must show 1: with TLS, mTLS and tokens, real
/// workers run a study to the end; a caller without a client certificate, or trusting
/// another CA, gets nowhere; a worker with the wrong token stops with an error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_and_mtls_end_to_end_on_loopback() {
    use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let write = |n: &str, s: &str| std::fs::write(dir.path().join(n), s).unwrap();
    let ca_key = KeyPair::generate().unwrap();
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca_params
        .distinguished_name
        .push(DnType::CommonName, "i2s test CA");
    let ca_cert = ca_params.self_signed(&ca_key).unwrap();
    write("ca.pem", &ca_cert.pem());
    let ca = Issuer::new(ca_params, ca_key);
    let leaf = |names: Vec<String>, file: &str| {
        let key = KeyPair::generate().unwrap();
        let cert = CertificateParams::new(names)
            .unwrap()
            .signed_by(&key, &ca)
            .unwrap();
        write(&format!("{file}.pem"), &cert.pem());
        write(&format!("{file}.key"), &key.serialize_pem());
    };
    leaf(vec!["localhost".into(), "127.0.0.1".into()], "server");
    leaf(vec!["worker-1".into()], "client");
    // Another CA, which the server does not trust.
    let other_key = KeyPair::generate().unwrap();
    let mut other_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    other_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    write(
        "other-ca.pem",
        &other_params.self_signed(&other_key).unwrap().pem(),
    );

    let srv = secured(
        dir.path(),
        Some(ServerTls {
            cert: p("server.pem"),
            key: p("server.key"),
            client_ca: Some(p("ca.pem")),
        }),
    )
    .await;
    let url = srv.url();
    assert!(url.starts_with("https://"), "{url}");
    let full = |token: &str| ClientAuth {
        token: Some(token.into()),
        ca: Some(p("ca.pem")),
        cert: Some(p("client.pem")),
        key: Some(p("client.key")),
        domain: Some("localhost".into()),
    };
    // A client with certificate and token submits over TLS.
    let mut c = i2s_coordinator::cli::client_with(&url, &full(CLIENT_TOKEN))
        .await
        .unwrap();
    c.submit_study(submit_request("tls")).await.unwrap();
    // Without a client certificate the handshake is refused: no call gets through.
    let no_cert = ClientAuth {
        cert: None,
        key: None,
        ..full(CLIENT_TOKEN)
    };
    let refused = match i2s_coordinator::cli::client_with(&url, &no_cert).await {
        Err(_) => true,
        Ok(mut c) => c
            .get_study_status(pb::GetStudyStatusRequest::default())
            .await
            .is_err(),
    };
    assert!(refused, "a caller without a client certificate got through");
    // Trusting another CA, the client refuses the server.
    let wrong_ca = ClientAuth {
        ca: Some(p("other-ca.pem")),
        ..full(CLIENT_TOKEN)
    };
    let refused = match i2s_coordinator::cli::client_with(&url, &wrong_ca).await {
        Err(_) => true,
        Ok(mut c) => c
            .get_study_status(pb::GetStudyStatusRequest::default())
            .await
            .is_err(),
    };
    assert!(refused, "a client trusting another CA talked to the server");
    // A plaintext client cannot talk to the TLS port.
    let plain = connect(&url.replace("https://", "http://"), Some(CLIENT_TOKEN)).await;
    let mut plain = plain;
    assert!(plain
        .get_study_status(pb::GetStudyStatusRequest::default())
        .await
        .is_err());

    // A worker with certificate and the worker token runs the study over TLS.
    let exec = Arc::new(TestExecutor::new());
    let (stop, _) = tokio::sync::watch::channel(false);
    let mut cfg = test_worker_config(&url, "tls-worker", 2, &p("cache"));
    cfg.auth = full(WORKER_TOKEN);
    let mut rx = stop.subscribe();
    let worker = tokio::spawn(i2s_worker::client::run(cfg, exec.clone(), async move {
        let _ = rx.changed().await;
    }));
    let s = wait_finished(&srv.queue, "tls", Duration::from_secs(60)).await;
    assert_eq!(s.count(JobState::Done), 4, "{s:?}");
    let _ = stop.send(true);
    let stats = worker.await.unwrap().unwrap();
    assert_eq!(stats.accepted, 4);
    // A worker with the client token (or no token) stops with the coordinator's reason
    // instead of retrying for ever.
    for token in [Some(CLIENT_TOKEN), None] {
        let mut cfg = test_worker_config(&url, "wrong-token", 1, &p("cache2"));
        cfg.auth = ClientAuth {
            token: token.map(String::from),
            ..full(WORKER_TOKEN)
        };
        let r = tokio::time::timeout(
            Duration::from_secs(20),
            i2s_worker::client::run(cfg, exec.clone(), std::future::pending()),
        )
        .await
        .expect("a worker with a wrong token kept retrying");
        let e = r.unwrap_err().to_string();
        assert!(e.contains("token"), "{e}");
    }
    srv.stop().await;
}

/// A non-loopback listen address without TLS and tokens is refused, naming what is
/// missing and `--insecure`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn exposure_without_tls_and_tokens_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let e = server::start_with(
        &dir.path().join("q.db"),
        "0.0.0.0:0",
        test_queue_config(),
        ServeOptions::default(),
    )
    .await
    .err()
    .expect("served on 0.0.0.0 without protection")
    .to_string();
    assert!(
        e.contains("not a loopback") && e.contains("TLS") && e.contains("--insecure"),
        "{e}"
    );
    // Nothing was created either.
    assert!(!dir.path().join("q.db").exists());
}

/// The gRPC health service answers SERVING without a token, on the main port and on
/// the plaintext health-only port; the health-only port serves nothing else.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_service_answers_for_probes() {
    use tonic_health::pb::health_client::HealthClient;
    use tonic_health::pb::{health_check_response::ServingStatus, HealthCheckRequest};
    let dir = tempfile::tempdir().unwrap();
    let srv = server::start_with(
        &dir.path().join("q.db"),
        "127.0.0.1:0",
        test_queue_config(),
        ServeOptions {
            security: Security {
                tokens: Some(tokens()),
                ..Default::default()
            },
            health_listen: Some("127.0.0.1:0".into()),
        },
    )
    .await
    .unwrap();
    let health_url = format!("http://{}", srv.health_addr.unwrap());
    for url in [srv.url(), health_url.clone()] {
        let ch = tonic::transport::Endpoint::from_shared(url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let mut h = HealthClient::new(ch);
        for service in ["", "i2s.v1.Coordinator"] {
            let r = h
                .check(HealthCheckRequest {
                    service: service.into(),
                })
                .await
                .unwrap()
                .into_inner();
            assert_eq!(r.status, ServingStatus::Serving as i32, "{url} {service:?}");
        }
    }
    let mut c = connect(&health_url, Some(CLIENT_TOKEN)).await;
    let e = c
        .get_study_status(pb::GetStudyStatusRequest::default())
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unimplemented, "{e:?}");
    srv.stop().await;
}
