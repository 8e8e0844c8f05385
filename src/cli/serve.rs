//! `homogenizer serve` (the HTTP job service, with or without workers),
//! `homogenizer worker` (workers only) and `homogenizer migrate` (the
//! database's migrations only); see `crate::service`.

use super::Failure;
use crate::service::{self, Role, ServeConfig};

fn runtime() -> Result<tokio::runtime::Runtime, Failure> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("http")
        .build()
        .map_err(|e| Failure::Runtime(format!("cannot start the async runtime: {e}")))
}

/// The configuration with `--database-file` read.
fn resolved(config: &ServeConfig) -> Result<ServeConfig, Failure> {
    let mut config = config.clone();
    config
        .read_database_file()
        .map_err(|e| Failure::Input(format!("{e:#}")))?;
    Ok(config)
}

/// `homogenizer migrate`: applies the migrations and exits (a deployment's
/// migration step, before the new nodes start; they would also apply them).
pub fn run_migrate(config: &ServeConfig) -> Result<(), Failure> {
    init_logging(config.log_json);
    let mut config = resolved(config)?;
    config
        .apply_database_ca_file()
        .map_err(|e| Failure::Input(format!("{e:#}")))?;
    runtime()?.block_on(async {
        let store = service::store::Store::open_with(&config.database, 1)
            .await
            .map_err(|e| Failure::Runtime(format!("{e:#}")))?;
        store.close().await;
        println!("migrated {}", service::store::redacted(&config.database));
        Ok(())
    })
}

/// `homogenizer worker`: what `serve --role worker` would be.
pub fn run_worker(config: &ServeConfig) -> Result<(), Failure> {
    init_logging(config.log_json);
    let config = &resolved(config)?;
    if config.role == Role::Api {
        return Err(Failure::Input(
            "homogenizer worker runs jobs: --role api contradicts it (use `homogenizer serve --role api`)".into(),
        ));
    }
    let runtime = runtime()?;
    runtime.block_on(async {
        println!("worker on {}", service::store::redacted(&config.database));
        let ops = match config.metrics_bind {
            None => None,
            Some(addr) => {
                let listener = tokio::net::TcpListener::bind(addr)
                    .await
                    .map_err(|e| Failure::Runtime(format!("--metrics-bind {addr}: {e}")))?;
                let addr = listener.local_addr().map_err(|e| Failure::Runtime(e.to_string()))?;
                println!("listening on http://{addr}");
                Some(listener)
            }
        };
        service::run_workers(config.clone(), ops, shutdown_signal())
            .await
            .map_err(|e| Failure::Runtime(format!("{e:#}")))
    })
}

pub fn run(config: &ServeConfig) -> Result<(), Failure> {
    init_logging(config.log_json);
    let config = &resolved(config)?;
    if config.role == Role::Worker {
        return Err(Failure::Input(
            "--role worker serves no HTTP: run `homogenizer worker` instead".into(),
        ));
    }
    let runtime = runtime()?;
    runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind(config.bind)
            .await
            .map_err(|e| Failure::Runtime(format!("--bind {}: {e}", config.bind)))?;
        let addr = listener.local_addr().map_err(|e| Failure::Runtime(e.to_string()))?;
        // the first stdout line: scripts (and tests) read the port from it
        println!("listening on http://{addr}");
        service::serve(listener, config.clone(), shutdown_signal())
            .await
            .map_err(|e| Failure::Runtime(format!("{e:#}")))
    })
}

fn init_logging(json: bool) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,sqlx=warn"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = if json {
        builder.json().try_init()
    } else {
        builder.try_init()
    };
}

/// SIGTERM or Ctrl-C.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
