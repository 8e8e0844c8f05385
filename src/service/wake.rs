//! Waking idle workers on other nodes when a job is queued: on PostgreSQL
//! every submission (and requeue) sends `NOTIFY homogenizer_queue`, and each
//! worker process LISTENs and wakes one idle worker per notification, so a
//! job starts within milliseconds wherever it was submitted. Polling
//! (`--poll-interval-ms`) stays as the fallback (a lost connection, SQLite,
//! where all processes are on one machine and submissions wake their own
//! process's workers).

use std::sync::Arc;
use std::time::Duration;

use sqlx::postgres::PgListener;
use tracing::{info, warn};

use super::AppState;
use super::store::{Backend, QUEUE_CHANNEL};

/// Spawns the listener of a worker process on PostgreSQL; nothing on SQLite.
pub fn spawn(state: &Arc<AppState>) -> Option<tokio::task::JoinHandle<()>> {
    if state.store.backend() != Backend::Postgres {
        return None;
    }
    let state = state.clone();
    Some(tokio::spawn(async move {
        let mut stop = state.stop.subscribe();
        let mut listener = loop {
            match connect(&state.config.database).await {
                Ok(l) => break l,
                Err(e) => {
                    warn!(error = %e, "cannot LISTEN for new jobs; polling only, retrying in 5 s");
                    tokio::select! {
                        _ = tokio::time::sleep(Duration::from_secs(5)) => {}
                        _ = async { let _ = stop.wait_for(|s| *s).await; } => return,
                    }
                }
            }
        };
        info!(channel = QUEUE_CHANNEL, "listening for new jobs");
        loop {
            tokio::select! {
                n = listener.recv() => match n {
                    Ok(_) => state.wake.notify_one(),
                    Err(e) => {
                        // recv reconnects on the next call; meanwhile the workers poll
                        warn!(error = %e, "LISTEN connection lost; reconnecting");
                        tokio::time::sleep(Duration::from_secs(1)).await;
                    }
                },
                _ = async { let _ = stop.wait_for(|s| *s).await; } => return,
            }
        }
    }))
}

async fn connect(database: &str) -> Result<PgListener, sqlx::Error> {
    let mut listener = PgListener::connect(database).await?;
    listener.listen(QUEUE_CHANNEL).await?;
    Ok(listener)
}
