//! `GET /v1/jobs/{id}/events`: a job's status and progress as server-sent
//! events.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::State;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use tracing::Instrument;

use super::super::AppState;
use super::super::events::JobEvent;
use super::super::store::JobRow;
use super::error::ApiError;
use super::views::{JobId, JobView, find};

/// How often an event stream re-reads its job's row (for jobs run on
/// other nodes).
const EVENTS_POLL: Duration = Duration::from_millis(500);

#[derive(Serialize)]
struct ProgressData<'a> {
    stage: &'a str,
    progress: f64,
}

fn job_event(row: JobRow) -> Event {
    Event::default()
        .event("job")
        .data(serde_json::to_string(&JobView::from(row)).expect("views serialise"))
}

/// Server-sent events: `job` (the whole status; first, and at every status
/// change) and `progress` ({stage, progress}); the stream ends after the job
/// event of a finished job. Events of jobs run in this process come at once;
/// jobs run by workers on other nodes are followed by re-reading the row
/// every [`EVENTS_POLL`].
pub async fn events(State(state): State<Arc<AppState>>, JobId(id): JobId) -> Result<Response, ApiError> {
    let mut rx = state.events.subscribe(); // before the snapshot: nothing is missed
    let row = find(&state, &id).await?;
    let (tx, out) = tokio::sync::mpsc::channel::<Event>(64);
    let mut stop = state.stop.subscribe();
    tokio::spawn(
        async move {
            let terminal = row.status.is_terminal();
            let mut seen = (row.status, row.stage.clone(), row.progress);
            if tx.send(job_event(row)).await.is_err() || terminal {
                return;
            }
            let mut poll = tokio::time::interval(EVENTS_POLL);
            poll.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tokio::select! {
                    _ = poll.tick() => {
                        // a job running here publishes its own events, fresher than its row
                        if state.running.contains(&id) {
                            continue;
                        }
                        let Ok(Some(row)) = state.store.get(&id).await else { continue };
                        if row.status != seen.0 {
                            seen = (row.status, row.stage.clone(), row.progress);
                            let terminal = row.status.is_terminal();
                            if tx.send(job_event(row)).await.is_err() || terminal {
                                return;
                            }
                        } else if let Some(stage) = row.stage.as_deref()
                            && (seen.1.as_deref() != Some(stage) || seen.2 != row.progress)
                        {
                            let data = serde_json::to_string(&ProgressData { stage, progress: row.progress }).expect("serialises");
                            seen = (row.status, row.stage.clone(), row.progress);
                            if tx.send(Event::default().event("progress").data(data)).await.is_err() {
                                return;
                            }
                        }
                    }
                    event = rx.recv() => match event {
                        Ok(JobEvent::Progress { id: j, stage, progress }) if j == id => {
                            seen.1 = Some(stage.clone());
                            seen.2 = progress;
                            let data = serde_json::to_string(&ProgressData { stage: &stage, progress }).expect("serialises");
                            if tx.send(Event::default().event("progress").data(data)).await.is_err() {
                                return;
                            }
                        }
                        Ok(JobEvent::Status { id: j }) if j == id => {
                            let Ok(Some(row)) = state.store.get(&id).await else { return };
                            if row.status == seen.0 && !row.status.is_terminal() {
                                continue;
                            }
                            seen = (row.status, row.stage.clone(), row.progress);
                            let terminal = row.status.is_terminal();
                            if tx.send(job_event(row)).await.is_err() || terminal {
                                return;
                            }
                        }
                        Ok(_) | Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                        Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
                    },
                    _ = async { let _ = stop.wait_for(|s| *s).await; } => return,
                    _ = tx.closed() => return,
                }
            }
        }
        .in_current_span(),
    );
    let stream = futures_util::stream::unfold(out, |mut rx| async move {
        rx.recv().await.map(|e| (Ok::<_, Infallible>(e), rx))
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()).into_response())
}
