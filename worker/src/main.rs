//! `worker --coordinator URL --threads N`: leases jobs and runs the numeric pipeline.
//! Its token and TLS files come from the environment (`i2s_worker::auth`).

use std::path::PathBuf;
use std::sync::Arc;

use clap::Parser;
use i2s_worker::client::{run, WorkerConfig};
use i2s_worker::executor::PipelineExecutor;

#[derive(Parser, Debug)]
#[command(
    name = "worker",
    about = "i2s-sweep worker: leases jobs from a coordinator and runs them"
)]
struct Args {
    /// Coordinator URL.
    #[arg(long, env = "I2S_COORDINATOR", default_value = "http://127.0.0.1:7070")]
    coordinator: String,
    /// Jobs run at once (default: number of cores).
    #[arg(long, env = "I2S_THREADS")]
    threads: Option<usize>,
    /// Worker name shown in status and export.
    #[arg(long, env = "I2S_WORKER_NAME")]
    name: Option<String>,
    /// Folder of the input cache.
    #[arg(long, env = "I2S_CACHE_DIR")]
    cache_dir: Option<PathBuf>,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let mut cfg = WorkerConfig::new(args.coordinator, threads);
    // Token and TLS from the environment only (I2S_TOKEN_FILE or I2S_TOKEN, I2S_TLS_CA,
    // I2S_TLS_CERT, I2S_TLS_KEY, I2S_TLS_DOMAIN): a token on the command line would
    // show in `ps`.
    cfg.auth = i2s_worker::auth::ClientAuth::from_env()?;
    if let Some(n) = args.name {
        cfg.name = n;
    }
    if let Some(d) = args.cache_dir {
        cfg.cache_dir = d;
    }
    let stats = run(
        cfg,
        Arc::new(PipelineExecutor::default()),
        shutdown_signal(),
    )
    .await?;
    tracing::info!(?stats, "worker stopped");
    Ok(())
}

async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .expect("SIGTERM handler");
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}
