//! The HTTP job service (`homogenizer serve`): jobs are submitted as the
//! CLI's job JSON, committed to SQLite, run by workers through the same
//! [`crate::pipeline::run_cancellable`] the CLI calls, and their results
//! stored in the database.
//!
//! - [`config`]: the documented clap configuration (flags and env vars).
//! - [`routes`]: the API of openapi.yaml, auth and request-id middleware.
//! - [`store`]: the job store (sqlx, SQLite WAL, migrations/).
//! - [`worker`]: the workers (blocking threads, one bounded rayon pool each).
//! - [`events`], [`metrics`], [`error`]: SSE fan-out, Prometheus text, the problem+json error.
//!
//! The numerics never import from here.

pub mod config;
pub mod error;
pub mod events;
pub mod metrics;
pub mod routes;
pub mod store;
pub mod worker;

use std::future::Future;
use std::sync::Arc;

use tokio::net::TcpListener;
use tokio::sync::{Notify, watch};
use tracing::{info, warn};

pub use config::ServeConfig;

/// What every handler and worker shares.
pub struct AppState {
    pub config: ServeConfig,
    /// SHA-256 of the API token, when one is configured.
    pub token_digest: Option<[u8; 32]>,
    pub store: store::Store,
    pub events: events::Events,
    pub metrics: metrics::Metrics,
    pub running: worker::Running,
    /// Wakes an idle worker when a job is queued.
    pub wake: Notify,
    /// `true` once shutdown began: workers take no more jobs.
    pub stop: watch::Sender<bool>,
}

/// Serves the API on `listener` until `shutdown` completes; then takes no
/// more jobs, gives running ones `config.grace_period` to finish, stops and
/// re-queues the rest, and returns.
pub async fn serve(
    listener: TcpListener,
    config: ServeConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    use sha2::Digest;
    let token_digest = config.token()?.map(|t| sha2::Sha256::digest(t.as_bytes()).into());
    if let Some(cache) = &config.cache {
        std::fs::create_dir_all(cache).map_err(|e| anyhow::anyhow!("--cache {}: {e}", cache.display()))?;
    }
    let store = store::Store::open(&config.database).await?;
    let recovery = store.recover(config.max_attempts).await?;
    if recovery.requeued + recovery.failed + recovery.cancelled > 0 {
        warn!(
            requeued = recovery.requeued,
            failed = recovery.failed,
            cancelled = recovery.cancelled,
            "recovered jobs a previous run left running"
        );
    }
    let state = Arc::new(AppState {
        config,
        token_digest,
        store,
        events: events::Events::default(),
        metrics: metrics::Metrics::default(),
        running: worker::Running::default(),
        wake: Notify::new(),
        stop: watch::channel(false).0,
    });
    let mut workers = worker::spawn_all(&state)?;
    let (http_stop_tx, http_stop_rx) = tokio::sync::oneshot::channel::<()>();
    let app = routes::router(state.clone());
    info!(addr = %listener.local_addr()?, workers = state.config.workers, threads = state.config.threads_per_job(), "serving");
    let http = tokio::spawn(async move {
        axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                let _ = http_stop_rx.await;
            })
            .await
    });

    shutdown.await;
    let grace = state.config.grace();
    info!(
        running = state.running.len(),
        grace_s = grace.as_secs_f64(),
        "shutting down: no new jobs"
    );
    state.stop.send_replace(true);
    let finished = tokio::time::timeout(grace, async {
        for w in workers.iter_mut() {
            let _ = w.await;
        }
    })
    .await;
    if finished.is_err() {
        let n = state.running.abort_all();
        warn!(jobs = n, "grace period over: stopping running jobs; they are re-queued");
        for w in workers {
            let _ = w.await;
        }
    }
    let _ = http_stop_tx.send(());
    http.await??;
    state.store.close().await;
    info!("stopped");
    Ok(())
}
