//! The HTTP job service (`homogenizer serve`, `homogenizer worker`): jobs
//! are submitted as the CLI's job JSON, committed to the database (SQLite,
//! or PostgreSQL shared by several nodes), run by workers through the same
//! [`crate::pipeline::run`] the CLI calls, and their results
//! stored in the database.
//!
//! A process has a role: `all` (API and workers), `api` or `worker`. Any
//! number of processes may share one PostgreSQL database: every API node
//! answers for every job (all state is in the database), workers claim
//! jobs under leases (see [`store`]'s queue), and the fine-model cache is
//! in the database too.
//!
//! - [`config`]: the documented clap configuration (flags and env vars).
//! - [`http`]: the API of openapi.yaml (router, middlewares, handlers by
//!   resource, the views shared by the job routes and the event streams,
//!   problem+json errors) and the HTTP server loop.
//! - [`store`]: the job store (sqlx `Any`: SQLite or PostgreSQL, migrations/).
//! - [`worker`]: the workers (blocking threads, one bounded rayon pool each).
//! - [`events`], [`metrics`]: SSE fan-out, Prometheus text (prometheus-client).
//! - [`client`]: the HTTP client builder of the CLI's `submit`/`status`/`fetch`
//!   (reqwest with ring as rustls's provider).
//!
//! The numerics never import from here.

pub mod client;
pub mod config;
pub mod events;
pub mod fine_cache;
pub mod http;
pub mod metrics;
pub mod store;
pub mod wake;
pub mod worker;

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use tokio::net::TcpListener;
use tokio::sync::{Notify, watch};
use tracing::{info, warn};

pub use config::{CacheConfig, Role, ServeConfig};

/// What every handler and worker shares.
pub struct AppState {
    pub config: ServeConfig,
    /// This process's name in the job record (workers are `<node>/w<i>`).
    pub node: String,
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

/// Serves the API on `listener` (and, in role `all`, runs workers) until
/// `shutdown` completes; then takes no more jobs, gives running ones
/// `config.grace_period` to finish, stops and re-queues the rest, and
/// returns.
pub async fn serve(
    listener: TcpListener,
    config: ServeConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        config.role.serves_http(),
        "role `worker` serves no HTTP: run `homogenizer worker`"
    );
    run(Some(listener), config, shutdown).await
}

/// Runs workers only (role `worker`: no job API; with `ops`, health,
/// readiness and metrics on it) until `shutdown` completes, with the same
/// shutdown sequence as [`serve`].
pub async fn run_workers(
    mut config: ServeConfig,
    ops: Option<TcpListener>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    config.role = Role::Worker;
    run(ops, config, shutdown).await
}

async fn run(
    listener: Option<TcpListener>,
    mut config: ServeConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    config.apply_database_ca_file()?;
    use sha2::Digest;
    let token_digest = config.token()?.map(|t| sha2::Sha256::digest(t.as_bytes()).into());
    if let CacheConfig::Dir(dir) = &config.cache {
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("--cache {}: {e}", dir.display()))?;
    }
    let store = store::Store::open_with(&config.database, config.database_connections).await?;
    let state = Arc::new(AppState {
        node: config.node(),
        config,
        token_digest,
        store,
        events: events::Events::default(),
        metrics: metrics::Metrics::default(),
        running: worker::Running::default(),
        wake: Notify::new(),
        stop: watch::channel(false).0,
    });
    let (mut workers, listener_task) = if state.config.role.runs_jobs() {
        (worker::spawn_all(&state)?, wake::spawn(&state))
    } else {
        (Vec::new(), None)
    };
    let (http_stop_tx, http_stop_rx) = tokio::sync::oneshot::channel::<()>();
    let http = match listener {
        Some(listener) => {
            let app = if state.config.role.serves_http() {
                http::router(state.clone())
            } else {
                http::ops_router(state.clone())
            };
            let limits = http::HttpLimits {
                max_connections: http::connection_bound(state.config.max_connections as usize),
                header_timeout: Duration::from_secs_f64(state.config.header_timeout),
            };
            info!(addr = %listener.local_addr()?, role = ?state.config.role, node = %state.node, workers = workers.len(), threads = state.config.threads_per_job(), backend = ?state.store.backend(), max_connections = limits.max_connections, "serving");
            Some(tokio::spawn(http::serve(listener, app, limits, async move {
                let _ = http_stop_rx.await;
            })))
        }
        None => {
            info!(node = %state.node, workers = workers.len(), threads = state.config.threads_per_job(), backend = ?state.store.backend(), "running workers");
            None
        }
    };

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
    if let Some(task) = listener_task {
        let _ = task.await;
    }
    let _ = http_stop_tx.send(());
    if let Some(http) = http {
        http.await??;
    }
    state.store.close().await;
    info!("stopped");
    Ok(())
}
