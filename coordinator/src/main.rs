//! `coordinator`: run, serve, submit, status, cancel, export, check-trial, bench-queue,
//! bench-http.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use clap::{Parser, Subcommand, ValueEnum};
use i2s_coordinator::auth::{Security, ServerTls, Tokens};
use i2s_coordinator::cli::{self, RunOptions, Source};
use i2s_coordinator::http::HttpOptions;
use i2s_coordinator::limits::Limits;
use i2s_coordinator::queue::{self, JobState, QueueConfig};
use i2s_coordinator::server::ServeOptions;
use i2s_coordinator::{bench, export, kinds, server};
use i2s_worker::executor::PipelineExecutor;

#[derive(Parser, Debug)]
#[command(
    name = "coordinator",
    about = "i2s-sweep coordinator: studies, job queue, workers, results"
)]
struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Format {
    Csv,
    Json,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Serve, submit STUDY.toml, run N local workers, show progress, export when done.
    Run {
        spec: PathBuf,
        #[arg(long, env = "I2S_DB", default_value = "i2s-sweep.db")]
        db: PathBuf,
        /// Local workers (one job each at a time).
        #[arg(long, default_value_t = default_threads())]
        workers: usize,
        /// Where results.csv/results.json go (default: next to the database).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        http: HttpArgs,
    },
    /// Serve the queue to remote workers.
    Serve {
        #[arg(long, env = "I2S_DB", default_value = "i2s-sweep.db")]
        db: PathBuf,
        #[arg(long, env = "I2S_LISTEN", default_value = "127.0.0.1:7070")]
        listen: String,
        /// Seconds a lease lives without a heartbeat.
        #[arg(long, env = "I2S_LEASE_TTL", default_value_t = 30.0)]
        lease_ttl: f64,
        /// Backoff after a first failure, seconds (doubles per failure).
        #[arg(long, env = "I2S_RETRY_BASE", default_value_t = 0.5)]
        retry_base: f64,
        /// Largest study accepted, in jobs; larger ones are refused at submission.
        #[arg(long, env = "I2S_MAX_JOBS_PER_STUDY", default_value_t = queue::MAX_JOBS_PER_STUDY)]
        max_jobs_per_study: u64,
        /// Largest the database may grow, bytes; beyond it, writes fail as on a full
        /// disk (clearly, and retried by workers) instead of filling the disk.
        #[arg(long, env = "I2S_MAX_DB_BYTES")]
        max_db_bytes: Option<u64>,
        /// Hours after which a worker not seen (and holding no lease) is removed.
        #[arg(long, env = "I2S_WORKER_TTL_HOURS", default_value_t = 24.0)]
        worker_ttl_hours: f64,
        /// Also serve the gRPC health service alone, in plaintext, on this address (for
        /// probes that cannot speak TLS).
        #[arg(long, env = "I2S_HEALTH_LISTEN")]
        health_listen: Option<String>,
        #[command(flatten)]
        security: SecurityArgs,
        #[command(flatten)]
        limits: LimitArgs,
        #[command(flatten)]
        http: HttpArgs,
    },
    /// Submit a study to a running coordinator. Its inputs must lie in the study
    /// file's folder (after resolving `..` and symbolic links) or an --input-root.
    Submit {
        spec: PathBuf,
        #[arg(long, env = "I2S_COORDINATOR", default_value = "http://127.0.0.1:7070")]
        coordinator: String,
        /// A further folder the study's inputs may come from (repeatable).
        #[arg(long)]
        input_root: Vec<PathBuf>,
        /// Send inputs from anywhere (absolute paths, `..`, symbolic links out).
        #[arg(long)]
        allow_outside_paths: bool,
    },
    /// Delete a study that is not active (cancel it first), and the stored inputs no
    /// other study uses.
    Delete {
        study: String,
        #[arg(long, env = "I2S_DB", conflicts_with = "coordinator")]
        db: Option<PathBuf>,
        #[arg(long, env = "I2S_COORDINATOR")]
        coordinator: Option<String>,
    },
    /// A consistent copy of the database (SQLite VACUUM INTO), safe while a coordinator
    /// serves it; the copy is integrity-checked. Never overwrites.
    Backup {
        #[arg(long, env = "I2S_DB", default_value = "i2s-sweep.db")]
        db: PathBuf,
        #[arg(long)]
        to: PathBuf,
    },
    /// Counts per state, jobs/s, ETA and failures of one study (or all).
    Status {
        study: Option<String>,
        #[arg(long, env = "I2S_DB", conflicts_with = "coordinator")]
        db: Option<PathBuf>,
        #[arg(long, env = "I2S_COORDINATOR")]
        coordinator: Option<String>,
        /// Follow progress until the study is finished.
        #[arg(long)]
        watch: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Cancel a study: unfinished jobs become cancelled; done ones are kept.
    Cancel {
        study: String,
        #[arg(long, env = "I2S_DB", conflicts_with = "coordinator")]
        db: Option<PathBuf>,
        #[arg(long, env = "I2S_COORDINATOR")]
        coordinator: Option<String>,
    },
    /// Raise N of a stored Monte Carlo study: the new samples' jobs are added, the done
    /// ones are kept (sample k is the same whatever N), the study is active again. Run
    /// it against the database, whether or not a coordinator serves it; workers (or
    /// `run` with the file's `n` set to the new N) then compute only the new samples.
    Extend {
        study: String,
        /// The new number of samples (more than the stored one).
        #[arg(long)]
        n: u64,
        #[arg(long, env = "I2S_DB", default_value = "i2s-sweep.db")]
        db: PathBuf,
    },
    /// One row per job: parameters, status, attempts, worker, timings, metrics.
    Export {
        study: String,
        #[arg(long, env = "I2S_DB", default_value = "i2s-sweep.db")]
        db: PathBuf,
        #[arg(long, value_enum, default_value_t = Format::Csv)]
        format: Format,
        /// Write to this file instead of standard output.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also write every job's artifact into this folder.
        #[arg(long)]
        artifacts: Option<PathBuf>,
        /// Also write the study's SVG plots into this folder (validation: predicted vs
        /// measured curves per job; foot posture: heat maps over the offsets).
        #[arg(long)]
        plots: Option<PathBuf>,
    },
    /// Check a trial before a study: subject, markers, plates, contacts, IK residuals and
    /// the comparisons with the file's own Vicon outputs.
    CheckTrial {
        file: PathBuf,
        /// Marker set: `auto` (the first shipped set whose required markers the trial
        /// has), a shipped name (plug_in_gait_full_body, plug_in_gait_lower_body,
        /// cluster_lower_body) or the path of a marker-set file (.toml).
        #[arg(long, default_value = "auto")]
        marker_set: String,
        /// Cut the trial to the longest stretch of frames with every required marker
        /// (the pipeline setting `trim_to_markers`).
        #[arg(long)]
        trim_to_markers: bool,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
        /// Also write kinematics, marker residuals and plate forces as CSV files here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Body mass override, kg.
        #[arg(long)]
        mass_kg: Option<f64>,
        /// Height override, m.
        #[arg(long)]
        height_m: Option<f64>,
    },
    /// Simulate error-free IMUs with sensor noise on a trial, track them, and compare with
    /// the marker-based reference: joint-angle RMSE per DoF, the tracked GRF/GRM
    /// prediction against the marker-based one, health and tracking speed.
    CheckTracking {
        file: PathBuf,
        /// Sensor placement on the legs: anterior or lateral.
        #[arg(long, default_value = "anterior")]
        config: String,
        /// Seed of the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Marker set of the reference (as for check-trial).
        #[arg(long, default_value = "auto")]
        marker_set: String,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
        /// Body mass override, kg.
        #[arg(long)]
        mass_kg: Option<f64>,
        /// Height override, m.
        #[arg(long)]
        height_m: Option<f64>,
        /// Force-plate low-pass, Hz (the pipeline setting `plate_lowpass_hz`).
        #[arg(long)]
        plate_lowpass_hz: Option<f64>,
        /// Tracker settings as JSON, e.g. `{"smoother": false}` (the fields of
        /// `[pipeline.tracker]`; the others keep their defaults).
        #[arg(long)]
        tracker: Option<String>,
        /// Pipeline settings as JSON, e.g. `{"ground_correction": true}` (the fields of
        /// a study's `[pipeline]`; the others keep their defaults).
        #[arg(long)]
        pipeline: Option<String>,
    },
    /// Print a study's report (validation table, or statistics over its samples).
    Report {
        study: String,
        #[arg(long, env = "I2S_DB", default_value = "i2s-sweep.db")]
        db: PathBuf,
    },
    /// Dashboard benchmark: response times of /api/studies, a study page, status and
    /// /metrics over synthetic studies.
    BenchHttp {
        /// Studies to create.
        #[arg(long, default_value_t = 10)]
        studies: usize,
        /// Jobs per study.
        #[arg(long, default_value_t = 100_000)]
        jobs: u64,
        /// Database (kept, so a second run measures without creating it again).
        #[arg(long, default_value = "target/bench-http.db")]
        db: PathBuf,
        /// Requests per endpoint.
        #[arg(long, default_value_t = 20)]
        requests: usize,
    },
    /// Queue benchmark: no-op job round-trips per second over loopback gRPC.
    BenchQueue {
        #[arg(long, default_value_t = 4000)]
        jobs: u64,
        #[arg(long, value_delimiter = ',', default_value = "1,8,64")]
        workers: Vec<usize>,
        #[arg(long, value_delimiter = ',', default_value = "1,16,64")]
        batch: Vec<usize>,
    },
}

fn default_threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Who may call the coordinator (see `i2s_coordinator::auth`).
#[derive(clap::Args, Debug)]
struct SecurityArgs {
    /// Tokens file: lines `worker TOKEN` / `client TOKEN`. Without it, any caller may
    /// call anything (allowed on loopback only, or with --insecure).
    #[arg(long, env = "I2S_TOKEN_FILE")]
    token_file: Option<PathBuf>,
    /// Server certificate (PEM) for TLS.
    #[arg(long, env = "I2S_TLS_CERT", requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// Private key (PEM) of --tls-cert.
    #[arg(long, env = "I2S_TLS_KEY", requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// CA (PEM) whose client certificates every caller must present (mTLS).
    #[arg(long, env = "I2S_CLIENT_CA", requires = "tls_cert")]
    client_ca: Option<PathBuf>,
}

/// Request limits (see `i2s_coordinator::limits`); the defaults are far above any real
/// study's needs.
#[derive(clap::Args, Debug)]
struct LimitArgs {
    /// Largest gRPC message either way, bytes.
    #[arg(long, env = "I2S_MAX_MESSAGE_BYTES", default_value_t = Limits::default().max_message_bytes)]
    max_message_bytes: usize,
    /// Trials one study may name.
    #[arg(long, env = "I2S_MAX_TRIALS_PER_STUDY", default_value_t = Limits::default().max_trials_per_study)]
    max_trials_per_study: usize,
    /// Largest single study input (trial, model, marker set), bytes.
    #[arg(long, env = "I2S_MAX_INPUT_BYTES", default_value_t = Limits::default().max_input_bytes)]
    max_input_bytes: u64,
    /// Metrics one job result may carry.
    #[arg(long, env = "I2S_MAX_METRICS_PER_JOB", default_value_t = Limits::default().max_metrics_per_job)]
    max_metrics_per_job: usize,
    /// Longest metric name, bytes.
    #[arg(long, env = "I2S_MAX_METRIC_NAME_BYTES", default_value_t = Limits::default().max_metric_name_bytes)]
    max_metric_name_bytes: usize,
    /// Largest job artifact, bytes.
    #[arg(long, env = "I2S_MAX_ARTIFACT_BYTES", default_value_t = Limits::default().max_artifact_bytes)]
    max_artifact_bytes: usize,
    /// Longest worker name, bytes (letters, digits, `.`, `_`, `-`).
    #[arg(long, env = "I2S_MAX_WORKER_NAME_BYTES", default_value_t = Limits::default().max_worker_name_bytes)]
    max_worker_name_bytes: usize,
}

impl LimitArgs {
    fn limits(self) -> Limits {
        Limits {
            max_message_bytes: self.max_message_bytes,
            max_trials_per_study: self.max_trials_per_study,
            max_input_bytes: self.max_input_bytes,
            max_metrics_per_job: self.max_metrics_per_job,
            max_metric_name_bytes: self.max_metric_name_bytes,
            max_artifact_bytes: self.max_artifact_bytes,
            max_worker_name_bytes: self.max_worker_name_bytes,
            ..Limits::default()
        }
    }
}

impl SecurityArgs {
    fn security(self, insecure: bool) -> anyhow::Result<Security> {
        Ok(Security {
            tokens: match &self.token_file {
                Some(f) => Some(Tokens::load(f)?),
                None => None,
            },
            tls: match (self.tls_cert, self.tls_key) {
                (Some(cert), Some(key)) => Some(ServerTls {
                    cert,
                    key,
                    client_ca: self.client_ca,
                }),
                _ => None,
            },
            insecure,
        })
    }
}

/// Resolves on Ctrl-C or SIGTERM (what `docker stop` and the kubelet send).
async fn stop_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = ctrl_c => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = ctrl_c.await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

/// The dashboard's flags, shared by `run` and `serve`.
#[derive(clap::Args, Debug)]
struct HttpArgs {
    /// Also serve the dashboard (HTML, JSON API, /metrics) on this address, e.g.
    /// 127.0.0.1:8080. Only loopback addresses unless --insecure.
    #[arg(long, env = "I2S_HTTP")]
    http: Option<String>,
    /// Serve on a non-loopback address without protection: the dashboard (--http),
    /// which has no authentication and no TLS, and with `serve` the gRPC port without
    /// TLS or tokens.
    #[arg(long)]
    insecure: bool,
    /// Offer the dashboard's one write, cancelling a study (POST, confirmed).
    #[arg(long, requires = "http")]
    http_cancel: bool,
}

impl HttpArgs {
    fn options(self) -> Option<HttpOptions> {
        self.http.map(|listen| HttpOptions {
            listen,
            insecure: self.insecure,
            allow_cancel: self.http_cancel,
        })
    }
}

fn source(db: Option<PathBuf>, coordinator: Option<String>) -> Source {
    match (db, coordinator) {
        (_, Some(url)) => Source::Coordinator(url),
        (Some(p), None) => Source::Db(p),
        (None, None) => Source::Db(PathBuf::from("i2s-sweep.db")),
    }
}

#[tokio::main]
async fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    match real_main(args).await {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

async fn real_main(args: Args) -> anyhow::Result<ExitCode> {
    match args.cmd {
        Cmd::Run {
            spec,
            db,
            workers,
            out,
            http,
        } => {
            let s = cli::run_with_http(
                RunOptions {
                    spec,
                    db: db.clone(),
                    workers,
                    listen: "127.0.0.1:0".into(),
                    out_dir: out,
                    queue: QueueConfig::default(),
                },
                Arc::new(PipelineExecutor::default()),
                http.options(),
            )
            .await?;
            println!("{}", cli::status_text(&s.study));
            println!("\n{}", kinds::report(&s.study.kind, &s.rows));
            println!(
                "results: {} and {}",
                s.results_csv.display(),
                s.results_json.display()
            );
            if let Some(first) = s.plots.first() {
                println!(
                    "plots: {} SVG files in {}",
                    s.plots.len(),
                    first.parent().unwrap_or(Path::new(".")).display()
                );
            }
            println!(
                "export again with: coordinator export {} --db {} --format csv|json",
                s.study.name,
                db.display()
            );
            Ok(if s.study.count(JobState::Failed) > 0 {
                ExitCode::from(1)
            } else {
                ExitCode::SUCCESS
            })
        }
        Cmd::Serve {
            db,
            listen,
            lease_ttl,
            retry_base,
            max_jobs_per_study,
            worker_ttl_hours,
            max_db_bytes,
            health_listen,
            security,
            limits,
            http,
        } => {
            let security = security.security(http.insecure)?;
            let http = http.options();
            if let Some(h) = &http {
                i2s_coordinator::http::check_listen(&h.listen, h.insecure).await?;
            }
            let cfg = QueueConfig {
                lease_ttl: Duration::from_secs_f64(lease_ttl),
                retry_base: Duration::from_secs_f64(retry_base),
                max_jobs_per_study,
                limits: limits.limits(),
                worker_ttl: Duration::from_secs_f64(worker_ttl_hours.max(0.0) * 3600.0),
                max_db_bytes,
                ..QueueConfig::default()
            };
            let srv = server::start_with(
                &db,
                &listen,
                cfg,
                ServeOptions {
                    security,
                    health_listen,
                },
            )
            .await?;
            println!("serving on {} (database {})", srv.url(), db.display());
            let dashboard = match &http {
                Some(h) => {
                    let d = i2s_coordinator::http::start(srv.queue.clone(), h).await?;
                    println!("dashboard on {}", d.url());
                    Some(d)
                }
                None => None,
            };
            stop_signal().await;
            if let Some(d) = dashboard {
                d.stop().await;
            }
            srv.stop().await;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Submit {
            spec,
            coordinator,
            input_root,
            allow_outside_paths,
        } => {
            let policy = i2s_coordinator::spec::InputPolicy {
                roots: input_root,
                anywhere: allow_outside_paths,
            };
            let r = cli::submit_with(&spec, &coordinator, &policy).await?;
            if r.created {
                println!(
                    "submitted study `{}`: {} jobs (spec {})",
                    r.study_name,
                    r.job_count,
                    &r.spec_hash[..12]
                );
            } else {
                println!(
                    "study `{}` already stored with this spec: attached ({} jobs)",
                    r.study_name, r.job_count
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Status {
            study,
            db,
            coordinator,
            watch,
            json,
        } => {
            let src = source(db, coordinator);
            if watch {
                let name = study.ok_or_else(|| anyhow::anyhow!("--watch needs a STUDY name"))?;
                let s = cli::watch(&src, &name).await?;
                println!("{}", cli::status_text(&s));
                return Ok(ExitCode::SUCCESS);
            }
            let infos = cli::status(&src, study.as_deref()).await?;
            if json {
                println!("{}", serde_json::to_string_pretty(&infos)?);
            } else if infos.is_empty() {
                println!("no studies");
            } else {
                for s in &infos {
                    println!("{}", cli::status_text(s));
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Cancel {
            study,
            db,
            coordinator,
        } => {
            let n = cli::cancel(&source(db, coordinator), &study).await?;
            println!("cancelled study `{study}`: {n} unfinished jobs cancelled");
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Delete {
            study,
            db,
            coordinator,
        } => {
            let o = cli::delete(&source(db, coordinator), &study).await?;
            println!(
                "deleted study `{study}`: {} jobs, {} stored inputs ({} bytes) no other study used",
                o.jobs, o.inputs, o.input_bytes
            );
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Backup { db, to } => {
            let o = queue::backup(&db, &to).await?;
            println!(
                "backup of {} written to {}: {} bytes, {} studies, {} jobs, integrity ok",
                db.display(),
                to.display(),
                o.bytes,
                o.studies,
                o.jobs
            );
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Extend { study, n, db } => {
            let o = cli::extend(&db, &study, n).await?;
            println!(
                "extended study `{study}`: monte_carlo.n {} → {}, {} new jobs (hash {}); set n = {} in its file to run it again",
                o.old_n,
                o.new_n,
                o.added,
                &o.hash[..12],
                o.new_n
            );
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Export {
            study,
            db,
            format,
            out,
            artifacts,
            plots,
        } => {
            let pool = queue::open_read_only(&db).await?;
            let kind = queue::status(&pool, Some(&study))
                .await?
                .first()
                .map(|s| s.kind.clone())
                .unwrap_or_default();
            // Only some kinds' plots read the artifacts.
            let need_artifacts = artifacts.is_some()
                || (plots.is_some()
                    && kinds::lookup(&kind).is_some_and(|k| k.plots_need_artifacts()));
            let rows = queue::export(&pool, &study, need_artifacts).await?;
            let text = match format {
                Format::Csv => export::to_csv(&rows),
                Format::Json => export::to_json(&rows),
            };
            match out {
                Some(p) => {
                    std::fs::write(&p, text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
                }
                None => print!("{text}"),
            }
            if let Some(dir) = artifacts {
                let n = export::write_artifacts(&rows, &dir)?;
                eprintln!("wrote {n} artifacts to {}", dir.display());
            }
            if let Some(dir) = plots {
                let files = kinds::plots(&kind, &rows, &dir)?;
                if files.is_empty() {
                    eprintln!("no plots for a `{kind}` study");
                } else {
                    eprintln!("wrote {} plots to {}", files.len(), dir.display());
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::CheckTrial {
            file,
            marker_set,
            trim_to_markers,
            json,
            out,
            mass_kg,
            height_m,
        } => {
            let bytes =
                std::fs::read(&file).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            let name = file.display().to_string();
            let settings = i2s_study::settings::PipelineSettings {
                trim_to_markers,
                ..Default::default()
            };
            let r = i2s_study::check::check_trial(
                &bytes,
                &name,
                &marker_set,
                &settings,
                mass_kg,
                height_m,
            )?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r.report)?);
            } else {
                print!("{}", r.to_text());
            }
            if let Some(dir) = out {
                std::fs::create_dir_all(&dir)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
                for (n, text) in r.csv_files() {
                    let p = dir.join(n);
                    std::fs::write(&p, text)
                        .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
                    eprintln!("wrote {}", p.display());
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::CheckTracking {
            file,
            config,
            seed,
            marker_set,
            json,
            mass_kg,
            height_m,
            plate_lowpass_hz,
            tracker,
            pipeline,
        } => {
            let cfg =
                i2s_study::check_tracking::Configuration::parse(&config).ok_or_else(|| {
                    anyhow::anyhow!("--config {config:?}: must be anterior or lateral")
                })?;
            let bytes =
                std::fs::read(&file).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            let name = file.display().to_string();
            let mut settings: i2s_study::settings::PipelineSettings = match &pipeline {
                Some(p) => {
                    serde_json::from_str(p).map_err(|e| anyhow::anyhow!("--pipeline {p:?}: {e}"))?
                }
                None => Default::default(),
            };
            if let Some(hz) = plate_lowpass_hz {
                settings.plate_lowpass_hz = hz;
            }
            if let Some(t) = tracker {
                settings.tracker = serde_json::from_str(&t)
                    .map_err(|e| anyhow::anyhow!("--tracker {t:?}: {e}"))?;
            }
            let (set, _) =
                i2s_study::check::marker_set_for_check(&marker_set, &bytes, &name, &settings)?;
            let ctx = i2s_study::context::TrialContext::build(
                &bytes, &name, &set, &settings, mass_kg, height_m,
            )?;
            let r = i2s_study::check_tracking::check_tracking(&ctx, &settings, cfg, seed)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                print!("{}", r.to_text());
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Report { study, db } => {
            let pool = queue::open_read_only(&db).await?;
            let info = queue::status(&pool, Some(&study)).await?.remove(0);
            let rows = queue::export(&pool, &study, false).await?;
            println!("{}", cli::status_text(&info));
            println!("\n{}", kinds::report(&info.kind, &rows));
            Ok(ExitCode::SUCCESS)
        }
        Cmd::BenchHttp {
            studies,
            jobs,
            db,
            requests,
        } => {
            i2s_coordinator::http::bench::bench_http(&db, studies, jobs, requests).await?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::BenchQueue {
            jobs,
            workers,
            batch,
        } => {
            bench::bench_queue(jobs, &workers, &batch).await?;
            Ok(ExitCode::SUCCESS)
        }
    }
}
