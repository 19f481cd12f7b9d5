//! The dashboard: an HTTP server (axum) on the coordinator's runtime and read pool.
//!
//! Read-only JSON (`/api/studies`, `/api/studies/{name}`, `/api/workers`,
//! `/api/workers/{id}`), Prometheus metrics (`/metrics`), server-rendered pages (`/`,
//! `/studies/{name}`, `/workers/{id}`) updated live by Server-Sent Events, the study's
//! report and plots, and its CSV/JSON export. The only write is cancelling a study
//! (POST, with confirmation), and only when the server was started with it allowed.
//!
//! Every figure comes from aggregate queries over counts the queue keeps (migration
//! 0003): a page costs a handful of index lookups whatever the study's size. The one
//! expensive thing, a study's report (and plots) over all its rows, is computed in the
//! background, at most once per [`REPORT_EVERY`], and served from a cache.
//!
//! Serving is refused on a non-loopback address unless `insecure` is set: the dashboard
//! has no authentication and no TLS.

pub mod bench;
pub mod client;
mod hub;
mod metrics;
mod pages;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Form, Json, Router};
use serde::Serialize;
use sqlx::SqlitePool;
use tokio::net::TcpListener;

use crate::queue::{self, FailureGroup, Queue, StudyInfo, StudyState, StudyWorker, WorkerInfo};
use crate::{Error, Result};

pub use pages::escape;

/// A study's report is recomputed at most this often while it changes.
pub const REPORT_EVERY: Duration = Duration::from_secs(5);
/// Plots drawn from each job's artifact are skipped past this many jobs (a validation
/// study's per-job plots); `export --plots` writes them all.
pub const MAX_ARTIFACT_PLOTS: u64 = 200;

/// Dashboard settings.
#[derive(Debug, Clone)]
pub struct HttpOptions {
    /// Address to bind, e.g. `127.0.0.1:8080` (port 0: any).
    pub listen: String,
    /// Serve on a non-loopback address although nothing protects the dashboard.
    pub insecure: bool,
    /// Offer the cancel action (POST). Off: the dashboard is read-only.
    pub allow_cancel: bool,
}

impl HttpOptions {
    pub fn new(listen: &str) -> Self {
        HttpOptions {
            listen: listen.into(),
            insecure: false,
            allow_cancel: false,
        }
    }
}

/// Resolves `listen` and refuses a non-loopback address unless `insecure`.
pub async fn check_listen(listen: &str, insecure: bool) -> Result<Vec<SocketAddr>> {
    let addrs: Vec<SocketAddr> = tokio::net::lookup_host(listen)
        .await
        .map_err(|e| Error::BadRequest(format!("--http {listen}: not an address: {e}")))?
        .collect();
    if addrs.is_empty() {
        return Err(Error::BadRequest(format!(
            "--http {listen}: resolves to no address"
        )));
    }
    if let Some(open) = addrs.iter().find(|a| !a.ip().is_loopback()) {
        if !insecure {
            return Err(Error::BadRequest(format!(
                "--http {listen}: refusing to serve the dashboard on {}, which is not a loopback \
                 address: the dashboard has no authentication and no TLS, so anyone who can reach \
                 it could read every study's parameters, results and error messages{}. Serve it on \
                 127.0.0.1 (and reach it through an SSH tunnel or an authenticating proxy), or pass \
                 --insecure to serve it there anyway.",
                open.ip(),
                " (and cancel studies where --http-cancel is on)"
            )));
        }
    }
    Ok(addrs)
}

/// A running dashboard.
pub struct HttpHandle {
    pub addr: SocketAddr,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
    hub_task: tokio::task::JoinHandle<()>,
}

impl HttpHandle {
    /// The dashboard's URL.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }
    /// Stops serving (open event streams are dropped).
    pub async fn stop(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        self.hub_task.abort();
        self.task.abort();
        let _ = self.task.await;
    }
}

/// A computed report and the plots that go with it.
#[derive(Clone)]
struct Report {
    /// Finished jobs when it was computed.
    finished: u64,
    job_count: u64,
    state: StudyState,
    at: Instant,
    text: String,
    plots: Arc<Vec<(String, Vec<u8>)>>,
    plots_note: Option<String>,
}

pub(crate) struct App {
    queue: Queue,
    pool: SqlitePool,
    allow_cancel: bool,
    hub: hub::Hub,
    /// Open event streams.
    sse_clients: AtomicI64,
    reports: tokio::sync::Mutex<HashMap<String, Report>>,
}

type Shared = Arc<App>;

/// Starts the dashboard on `opts.listen` with the coordinator's queue.
pub async fn start(queue: Queue, opts: &HttpOptions) -> Result<HttpHandle> {
    let addrs = check_listen(&opts.listen, opts.insecure).await?;
    let listener = TcpListener::bind(&addrs[..]).await.map_err(|e| Error::Io {
        path: opts.listen.clone(),
        source: e,
    })?;
    let addr = listener.local_addr().map_err(|e| Error::Io {
        path: opts.listen.clone(),
        source: e,
    })?;
    let app = Arc::new(App {
        pool: queue.read_pool().clone(),
        queue,
        allow_cancel: opts.allow_cancel,
        hub: hub::Hub::default(),
        sse_clients: AtomicI64::new(0),
        reports: tokio::sync::Mutex::new(HashMap::new()),
    });
    let hub_task = tokio::spawn(hub::run(app.clone()));
    let router = router(app);
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        let r = axum::serve(listener, router)
            .with_graceful_shutdown(async {
                let _ = rx.await;
            })
            .await;
        if let Err(e) = r {
            tracing::error!("dashboard stopped: {e}");
        }
    });
    tracing::info!(%addr, "dashboard serving");
    Ok(HttpHandle {
        addr,
        shutdown: Some(tx),
        task,
        hub_task,
    })
}

fn router(app: Shared) -> Router {
    Router::new()
        .route("/", get(index_page))
        .route("/studies/{name}", get(study_page))
        .route("/studies/{name}/report", get(report_fragment))
        .route("/studies/{name}/plots/{file}", get(plot_file))
        .route("/studies/{name}/export.csv", get(export_csv))
        .route("/studies/{name}/export.json", get(export_json))
        .route("/studies/{name}/events", get(hub::study_events))
        .route("/studies/{name}/cancel", post(cancel_study))
        .route("/workers/{id}", get(worker_page))
        .route("/events", get(hub::list_events))
        .route("/api/studies", get(api_studies))
        .route("/api/studies/{name}", get(api_study))
        .route("/api/workers", get(api_workers))
        .route("/api/workers/{id}", get(api_worker))
        .route("/metrics", get(metrics::metrics))
        .route("/assets/dashboard.js", get(asset_js))
        .route("/assets/dashboard.css", get(asset_css))
        .fallback(not_found)
        .with_state(app)
}

/// An error as the dashboard shows it.
pub(crate) struct HttpError(StatusCode, String);

impl From<Error> for HttpError {
    fn from(e: Error) -> Self {
        let code = match &e {
            Error::NotFound(_) => StatusCode::NOT_FOUND,
            Error::BadRequest(_) | Error::Spec(_) => StatusCode::BAD_REQUEST,
            Error::Conflict(_) => StatusCode::CONFLICT,
            _ => StatusCode::INTERNAL_SERVER_ERROR,
        };
        HttpError(code, e.to_string())
    }
}

impl From<sqlx::Error> for HttpError {
    fn from(e: sqlx::Error) -> Self {
        HttpError::from(Error::from(e))
    }
}

impl IntoResponse for HttpError {
    fn into_response(self) -> Response {
        let body = pages::error_page(self.0, &self.1);
        (self.0, page_headers(), Html(body)).into_response()
    }
}

type HResult<T> = std::result::Result<T, HttpError>;

/// Headers of every HTML page: scripts and styles only from this server's own files.
fn page_headers() -> [(header::HeaderName, HeaderValue); 3] {
    [
        (
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(
                "default-src 'self'; img-src 'self'; style-src 'self'; script-src 'self'; \
                 object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'",
            ),
        ),
        (
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        ),
        (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
    ]
}

fn html(body: String) -> Response {
    (page_headers(), Html(body)).into_response()
}

async fn not_found() -> HttpError {
    HttpError(StatusCode::NOT_FOUND, "no such page".into())
}

async fn asset_js() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/javascript; charset=utf-8"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        include_str!("../../assets/dashboard.js"),
    )
        .into_response()
}

async fn asset_css() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/css; charset=utf-8"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        include_str!("../../assets/dashboard.css"),
    )
        .into_response()
}

/// One study with the figures its page shows.
#[derive(Debug, Clone, Serialize)]
pub struct StudyDetail {
    #[serde(flatten)]
    pub info: StudyInfo,
    /// Finished (done, failed or cancelled) jobs over all jobs.
    pub fraction_finished: f64,
    pub failure_groups: Vec<FailureGroup>,
    pub workers: Vec<StudyWorker>,
    /// Export links and the page.
    pub links: Links,
}

/// Where a study's things are.
#[derive(Debug, Clone, Serialize)]
pub struct Links {
    pub page: String,
    pub csv: String,
    pub json: String,
    pub events: String,
}

/// A study's name as a URL path segment.
pub fn path_segment(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    for b in name.bytes() {
        if b.is_ascii_alphanumeric() || b"-_.~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

fn links(name: &str) -> Links {
    let p = format!("/studies/{}", path_segment(name));
    Links {
        csv: format!("{p}/export.csv"),
        json: format!("{p}/export.json"),
        events: format!("{p}/events"),
        page: p,
    }
}

/// Fraction of a study's jobs in a final state.
pub fn fraction_finished(s: &StudyInfo) -> f64 {
    if s.job_count == 0 {
        1.0
    } else {
        (s.finished_jobs() as f64 / s.job_count as f64).min(1.0)
    }
}

pub(crate) async fn summaries(pool: &SqlitePool) -> Result<Vec<StudyInfo>> {
    queue::status(pool, None).await
}

pub(crate) async fn detail(pool: &SqlitePool, name: &str) -> Result<StudyDetail> {
    let info = queue::status(pool, Some(name)).await?.remove(0);
    let failure_groups = queue::failure_groups(pool, info.study_id, 50).await?;
    let workers = queue::study_workers(pool, Some(info.study_id), None).await?;
    Ok(StudyDetail {
        fraction_finished: fraction_finished(&info),
        links: links(&info.name),
        info,
        failure_groups,
        workers,
    })
}

/// `/api/studies` entries: a study's progress and its links.
#[derive(Debug, Clone, Serialize)]
pub struct StudySummary {
    #[serde(flatten)]
    pub info: StudyInfo,
    pub fraction_finished: f64,
    pub links: Links,
}

pub(crate) fn summary(info: StudyInfo) -> StudySummary {
    StudySummary {
        fraction_finished: fraction_finished(&info),
        links: links(&info.name),
        info,
    }
}

async fn api_studies(State(app): State<Shared>) -> HResult<Json<Vec<StudySummary>>> {
    Ok(Json(
        summaries(&app.pool)
            .await?
            .into_iter()
            .map(summary)
            .collect(),
    ))
}

async fn api_study(
    State(app): State<Shared>,
    Path(name): Path<String>,
) -> HResult<Json<StudyDetail>> {
    Ok(Json(detail(&app.pool, &name).await?))
}

async fn api_workers(State(app): State<Shared>) -> HResult<Json<Vec<WorkerInfo>>> {
    Ok(Json(queue::workers(&app.pool, None).await?))
}

/// A worker and what it ran.
#[derive(Debug, Clone, Serialize)]
pub struct WorkerDetail {
    #[serde(flatten)]
    pub worker: WorkerInfo,
    pub studies: Vec<StudyWorker>,
}

async fn worker_detail(pool: &SqlitePool, id: &str) -> Result<WorkerDetail> {
    let worker = queue::workers(pool, Some(id))
        .await?
        .into_iter()
        .next()
        .ok_or_else(|| Error::NotFound(format!("no worker with id `{id}`")))?;
    let studies = queue::study_workers(pool, None, Some(id)).await?;
    Ok(WorkerDetail { worker, studies })
}

async fn api_worker(
    State(app): State<Shared>,
    Path(id): Path<String>,
) -> HResult<Json<WorkerDetail>> {
    Ok(Json(worker_detail(&app.pool, &id).await?))
}

async fn index_page(State(app): State<Shared>) -> HResult<Response> {
    let studies = summaries(&app.pool).await?;
    let workers = queue::workers(&app.pool, None).await?;
    Ok(html(pages::index(&studies, &workers)))
}

async fn study_page(State(app): State<Shared>, Path(name): Path<String>) -> HResult<Response> {
    let d = detail(&app.pool, &name).await?;
    // The cached report if there is one; the page's script fetches a fresh one.
    let cached = app.reports.lock().await.get(&d.info.name).cloned();
    let report = cached
        .as_ref()
        .map(|r| pages::report(&d.info.name, &r.into()));
    Ok(html(pages::study(&d, report.as_deref(), app.allow_cancel)))
}

async fn worker_page(State(app): State<Shared>, Path(id): Path<String>) -> HResult<Response> {
    let w = worker_detail(&app.pool, &id).await?;
    Ok(html(pages::worker(&w)))
}

/// What the report fragment shows.
pub(crate) struct ReportView {
    pub finished: u64,
    pub job_count: u64,
    pub state: StudyState,
    pub text: String,
    pub plots: Vec<String>,
    pub plots_note: Option<String>,
}

impl From<&Report> for ReportView {
    fn from(r: &Report) -> Self {
        ReportView {
            finished: r.finished,
            job_count: r.job_count,
            state: r.state,
            text: r.text.clone(),
            plots: r.plots.iter().map(|(n, _)| n.clone()).collect(),
            plots_note: r.plots_note.clone(),
        }
    }
}

/// Progress over time: jobs finished (done, failed, cancelled) against the time since
/// the first lease, as an SVG polyline (at most 200 points); `None` before any finish.
fn progress_svg(rows: &[queue::ExportRow]) -> Option<String> {
    let mut t: Vec<f64> = rows.iter().filter_map(|r| r.finished_at).collect();
    if t.is_empty() {
        return None;
    }
    t.sort_by(f64::total_cmp);
    let t0 = rows.iter().filter_map(|r| r.leased_at).fold(t[0], f64::min);
    let span = (t[t.len() - 1] - t0).max(1e-3);
    let total = rows.len().max(1) as f64;
    let (w, h, m) = (600.0, 160.0, 30.0);
    let step = (t.len() / 200).max(1);
    let mut pts = format!("{m:.1},{:.1}", h - m);
    for (i, ti) in t.iter().enumerate() {
        if i % step == 0 || i + 1 == t.len() {
            let x = m + (w - 2.0 * m) * (ti - t0) / span;
            let y = h - m - (h - 2.0 * m) * (i + 1) as f64 / total;
            pts.push_str(&format!(" {x:.1},{y:.1}"));
        }
    }
    let dur = crate::human::fmt_secs(span);
    Some(format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" \
         font-family=\"sans-serif\" font-size=\"11\">\
         <rect x=\"{m}\" y=\"{m}\" width=\"{iw}\" height=\"{ih}\" fill=\"none\" stroke=\"#bbb\"/>\
         <polyline points=\"{pts}\" fill=\"none\" stroke=\"#2a6\" stroke-width=\"2\"/>\
         <text x=\"{m}\" y=\"18\">jobs finished: {n} of {total} over {dur}</text>\
         <text x=\"{m}\" y=\"{yb}\">0</text><text x=\"{xr}\" y=\"{yb}\" text-anchor=\"end\">{dur}</text>\
         </svg>",
        iw = w - 2.0 * m,
        ih = h - 2.0 * m,
        n = t.len(),
        total = rows.len(),
        yb = h - 10.0,
        xr = w - m,
    ))
}

/// The study's report, from the cache while it is fresh (unchanged, or computed less
/// than [`REPORT_EVERY`] ago), else computed now (one study at a time).
async fn report_for(app: &App, name: &str) -> Result<Report> {
    let info = queue::status(&app.pool, Some(name)).await?.remove(0);
    let finished = info.finished_jobs();
    let fresh = |r: &Report| {
        (r.finished == finished && r.state == info.state)
            || (r.at.elapsed() < REPORT_EVERY && info.state == StudyState::Active)
    };
    if let Some(r) = app.reports.lock().await.get(name) {
        if fresh(r) {
            return Ok(r.clone());
        }
    }
    // One computation at a time: a second caller waits, then finds it fresh.
    static COMPUTING: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());
    let _one = COMPUTING.lock().await;
    if let Some(r) = app.reports.lock().await.get(name) {
        if fresh(r) {
            return Ok(r.clone());
        }
    }
    let kind = crate::kinds::lookup(&info.kind);
    let need_artifacts = kind.is_some_and(|k| k.plots_need_artifacts());
    let artifact_plots = need_artifacts && finished <= MAX_ARTIFACT_PLOTS;
    let rows = queue::export(&app.pool, name, artifact_plots).await?;
    let kind_name = info.kind.clone();
    let study = info.name.clone();
    let (text, plots, plots_note) = tokio::task::spawn_blocking(move || {
        let text = crate::kinds::report(&kind_name, &rows);
        let mut note = None;
        let mut plots = Vec::new();
        if need_artifacts && !artifact_plots {
            note = Some(format!(
                "per-job plots are drawn only for studies of at most {MAX_ARTIFACT_PLOTS} finished \
                 jobs here; `coordinator export {study} --plots DIR` writes them all"
            ));
        } else {
            let dir = std::env::temp_dir().join(format!(
                "i2s-dashboard-{}-{}",
                std::process::id(),
                rand::random::<u64>()
            ));
            match crate::kinds::plots(&kind_name, &rows, &dir) {
                Ok(files) => {
                    for f in files {
                        if let (Some(n), Ok(b)) = (
                            f.file_name().map(|n| n.to_string_lossy().into_owned()),
                            std::fs::read(&f),
                        ) {
                            plots.push((n, b));
                        }
                    }
                }
                Err(e) => note = Some(format!("plots not drawn: {e}")),
            }
            let _ = std::fs::remove_dir_all(&dir);
        }
        plots.sort_by(|a, b| a.0.cmp(&b.0));
        if let Some(svg) = progress_svg(&rows) {
            plots.insert(0, ("progress.svg".to_string(), svg.into_bytes()));
        }
        (text, plots, note)
    })
    .await
    .map_err(|e| Error::Transport(format!("report task failed: {e}")))?;
    let r = Report {
        finished,
        job_count: info.job_count,
        state: info.state,
        at: Instant::now(),
        text,
        plots: Arc::new(plots),
        plots_note,
    };
    app.reports.lock().await.insert(name.to_string(), r.clone());
    Ok(r)
}

async fn report_fragment(State(app): State<Shared>, Path(name): Path<String>) -> HResult<Response> {
    let r = report_for(&app, &name).await?;
    Ok(html(pages::report(&name, &(&r).into())))
}

async fn plot_file(
    State(app): State<Shared>,
    Path((name, file)): Path<(String, String)>,
) -> HResult<Response> {
    let r = report_for(&app, &name).await?;
    let svg = r
        .plots
        .iter()
        .find(|(n, _)| *n == file)
        .map(|(_, b)| b.clone())
        .ok_or_else(|| HttpError(StatusCode::NOT_FOUND, format!("no plot named {file:?}")))?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/svg+xml"),
            // A plot is an image: nothing in it runs.
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'none'; style-src 'unsafe-inline'",
            ),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        ],
        svg,
    )
        .into_response())
}

fn attachment(name: &str, ext: &str) -> HeaderValue {
    let safe: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    HeaderValue::from_str(&format!("attachment; filename=\"{safe}.{ext}\""))
        .unwrap_or_else(|_| HeaderValue::from_static("attachment"))
}

/// A study's export as a download: `render` (CSV or JSON) off the runtime.
async fn export_file(
    app: &App,
    name: &str,
    ext: &str,
    content_type: &'static str,
    render: fn(&[queue::ExportRow]) -> String,
) -> HResult<Response> {
    let rows = queue::export(&app.pool, name, false).await?;
    let body = tokio::task::spawn_blocking(move || render(&rows))
        .await
        .map_err(|e| HttpError(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    let mut h = HeaderMap::new();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    h.insert(header::CONTENT_DISPOSITION, attachment(name, ext));
    Ok((h, body).into_response())
}

async fn export_csv(State(app): State<Shared>, Path(name): Path<String>) -> HResult<Response> {
    export_file(
        &app,
        &name,
        "csv",
        "text/csv; charset=utf-8",
        crate::export::to_csv,
    )
    .await
}

async fn export_json(State(app): State<Shared>, Path(name): Path<String>) -> HResult<Response> {
    export_file(
        &app,
        &name,
        "json",
        "application/json",
        crate::export::to_json,
    )
    .await
}

/// The cancel form's fields: the study's name typed again (or sent by the confirmed
/// dialog).
#[derive(serde::Deserialize)]
struct CancelForm {
    confirm: String,
}

/// Whether a request comes from this dashboard's own pages (the browser's Origin or
/// Sec-Fetch-Site), so another site cannot make a visitor's browser cancel a study.
fn same_origin(h: &HeaderMap) -> bool {
    if let Some(site) = h.get("sec-fetch-site").and_then(|v| v.to_str().ok()) {
        return site == "same-origin" || site == "none";
    }
    match (h.get(header::ORIGIN), h.get(header::HOST)) {
        (Some(o), Some(host)) => {
            let o = o.to_str().unwrap_or("");
            let host = host.to_str().unwrap_or("");
            o.strip_prefix("http://")
                .or_else(|| o.strip_prefix("https://"))
                == Some(host)
        }
        (None, _) => true,
        _ => false,
    }
}

async fn cancel_study(
    State(app): State<Shared>,
    Path(name): Path<String>,
    headers: HeaderMap,
    Form(form): Form<CancelForm>,
) -> HResult<Response> {
    if !app.allow_cancel {
        return Err(HttpError(
            StatusCode::FORBIDDEN,
            "this dashboard is read-only: start the coordinator with --http-cancel to allow \
             cancelling studies from it"
                .into(),
        ));
    }
    if !same_origin(&headers) {
        return Err(HttpError(
            StatusCode::FORBIDDEN,
            "cancel refused: the request did not come from this dashboard's page".into(),
        ));
    }
    if form.confirm != name {
        return Err(HttpError(
            StatusCode::BAD_REQUEST,
            "cancel not confirmed: the confirmation must be the study's name".into(),
        ));
    }
    let n = app.queue.cancel(&name).await?;
    tracing::warn!(study = %name, jobs = n, "study cancelled from the dashboard");
    Ok(html(pages::cancelled(&name, n)))
}

pub(crate) fn sse_client_count(app: &App) -> i64 {
    app.sse_clients.load(Ordering::Relaxed)
}
