//! Live updates: one task reads the figures every [`TICK`] for whatever some open page
//! is watching (the study list, or one study) and publishes them through `watch`
//! channels; each Server-Sent Events stream sends the latest value, at most once per
//! [`MIN_GAP`] however often it changes (coalesced), plus a keep-alive comment every
//! [`KEEP_ALIVE`] that also finds a client that went away (the write fails, the
//! stream is dropped). Nothing is read while no page is open.

use std::collections::HashMap;
use std::convert::Infallible;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::{Path, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures::Stream;
use tokio::sync::watch;

use super::{HResult, Shared};

/// How often the hub reads the figures while someone watches.
pub const TICK: Duration = Duration::from_millis(500);
/// Least time between two events of one stream.
pub const MIN_GAP: Duration = Duration::from_millis(400);
/// Keep-alive comment period.
pub const KEEP_ALIVE: Duration = Duration::from_secs(1);

type Json = Option<Arc<String>>;

#[derive(Default)]
pub(crate) struct Hub {
    list: Mutex<Option<watch::Sender<Json>>>,
    studies: Mutex<HashMap<String, watch::Sender<Json>>>,
}

impl Hub {
    fn subscribe_list(&self) -> watch::Receiver<Json> {
        let mut l = self.list.lock().unwrap_or_else(|e| e.into_inner());
        match &*l {
            Some(tx) => tx.subscribe(),
            None => {
                let (tx, rx) = watch::channel(None);
                *l = Some(tx);
                rx
            }
        }
    }
    fn subscribe_study(&self, name: &str) -> watch::Receiver<Json> {
        let mut m = self.studies.lock().unwrap_or_else(|e| e.into_inner());
        m.entry(name.to_string())
            .or_insert_with(|| watch::channel(None).0)
            .subscribe()
    }
}

fn publish(tx: &watch::Sender<Json>, json: String) {
    tx.send_if_modified(|cur| {
        if cur.as_deref() == Some(&json) {
            false
        } else {
            *cur = Some(Arc::new(json));
            true
        }
    });
}

/// The hub's task: runs until the dashboard stops.
pub(crate) async fn run(app: Shared) {
    let mut iv = tokio::time::interval(TICK);
    iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        iv.tick().await;
        let list = app
            .hub
            .list
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .filter(|tx| tx.receiver_count() > 0)
            .cloned();
        if let Some(tx) = list {
            match super::summaries(&app.pool).await {
                Ok(s) => {
                    let s: Vec<_> = s.into_iter().map(super::summary).collect();
                    publish(&tx, serde_json::to_string(&s).unwrap_or_default());
                }
                Err(e) => tracing::warn!("dashboard: {e}"),
            }
        }
        let watched: Vec<(String, watch::Sender<Json>)> = {
            let mut m = app.hub.studies.lock().unwrap_or_else(|e| e.into_inner());
            m.retain(|_, tx| tx.receiver_count() > 0);
            m.iter().map(|(k, v)| (k.clone(), v.clone())).collect()
        };
        for (name, tx) in watched {
            match super::detail(&app.pool, &name).await {
                Ok(d) => publish(&tx, serde_json::to_string(&d).unwrap_or_default()),
                Err(e) => tracing::warn!("dashboard: study {name}: {e}"),
            }
        }
    }
}

/// Counts an open stream while it lives.
struct ClientGuard(Shared);

impl Drop for ClientGuard {
    fn drop(&mut self) {
        self.0.sse_clients.fetch_sub(1, Ordering::Relaxed);
    }
}

fn stream(
    app: Shared,
    event: &'static str,
    rx: watch::Receiver<Json>,
) -> impl Stream<Item = Result<Event, Infallible>> {
    app.sse_clients.fetch_add(1, Ordering::Relaxed);
    let guard = ClientGuard(app);
    futures::stream::unfold(
        (rx, guard, true),
        move |(mut rx, guard, first)| async move {
            if !first {
                tokio::time::sleep(MIN_GAP).await;
            }
            loop {
                // The current value first (a new page sees the figures at once), then
                // each change; None until the hub has read something.
                if !first || rx.borrow().is_none() {
                    rx.changed().await.ok()?;
                }
                let v = rx.borrow_and_update().clone();
                if let Some(json) = v {
                    let ev = Event::default().event(event).data(json.as_str());
                    return Some((Ok(ev), (rx, guard, false)));
                }
            }
        },
    )
}

fn sse<S>(s: S) -> Response
where
    S: Stream<Item = Result<Event, Infallible>> + Send + 'static,
{
    Sse::new(s)
        .keep_alive(KeepAlive::new().interval(KEEP_ALIVE).text("ka"))
        .into_response()
}

/// `/events`: the study list (`event: studies`, data as `/api/studies`).
pub(crate) async fn list_events(State(app): State<Shared>) -> Response {
    let rx = app.hub.subscribe_list();
    sse(stream(app, "studies", rx))
}

/// `/studies/{name}/events`: one study (`event: study`, data as `/api/studies/{name}`).
pub(crate) async fn study_events(
    State(app): State<Shared>,
    Path(name): Path<String>,
) -> HResult<Response> {
    // An unknown study is a 404, not an empty stream.
    crate::queue::status(&app.pool, Some(&name)).await?;
    let rx = app.hub.subscribe_study(&name);
    Ok(sse(stream(app, "study", rx)))
}
