//! The HTTP/1.1 server loop with connection hygiene, in place of
//! `axum::serve` (which has neither timeouts nor a connection bound):
//!
//! - a client has `--header-timeout` seconds to send a request's headers;
//!   the same bound holds for a kept-alive connection's wait for its next
//!   request, so idle and slow-header (slowloris) connections are closed;
//! - at most `--max-connections` connections are open: further ones wait in
//!   the kernel's listen backlog, which costs this process no file
//!   descriptor, so accepting never fails on "Too many open files";
//! - the process's open-file limit is raised to fit (to the hard limit);
//! - graceful shutdown: idle connections close, requests in flight finish;
//! - the request head's bounds ([`super::middleware::head_limits`]): a request over them is
//!   answered 431 / 414 with problem+json like every other 4xx. hyper's own
//!   bounds sit well above them: only a head beyond those (or one that does
//!   not parse as HTTP/1.1) is answered by hyper itself, with a bare status,
//!   as it is refused before any handler runs.
//!
//! (The request-body bound, `--body-timeout`, is the submit handler's.)

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::{Semaphore, watch};
use tracing::{debug, warn};

/// File descriptors kept free of connections: database connections, the
/// cache directory, the listener, logs.
const FD_RESERVE: u64 = 64;

/// hyper's bounds on a request head, above [`super::middleware`]'s (a head beyond them gets
/// hyper's bare 431; at most this much is buffered per connection).
const HYPER_MAX_HEADERS: usize = 512;
const HYPER_MAX_HEAD_BYTES: usize = 256 * 1024;

/// The connection bound and the header timeout.
#[derive(Clone, Copy, Debug)]
pub struct HttpLimits {
    pub max_connections: usize,
    pub header_timeout: Duration,
}

/// Raises the soft open-file limit to the hard limit; returns the soft
/// limit in force afterwards (None where it cannot be read).
pub fn raise_open_file_limit() -> Option<u64> {
    #[cfg(unix)]
    {
        let mut lim = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit/setrlimit with a valid pointer to a local rlimit.
        unsafe {
            if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) != 0 {
                return None;
            }
            if lim.rlim_cur < lim.rlim_max {
                let raised = libc::rlimit {
                    rlim_cur: lim.rlim_max,
                    rlim_max: lim.rlim_max,
                };
                if libc::setrlimit(libc::RLIMIT_NOFILE, &raised) == 0 {
                    lim = raised;
                }
            }
        }
        #[allow(clippy::unnecessary_cast)] // rlim_t is not u64 everywhere
        Some(lim.rlim_cur as u64)
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// The connection bound in force: `configured`, within the open-file
/// limit less a reserve.
pub fn connection_bound(configured: usize) -> usize {
    match raise_open_file_limit() {
        Some(files) => {
            let fit = files.saturating_sub(FD_RESERVE).max(1);
            if (configured as u64) > fit {
                warn!(
                    configured,
                    open_file_limit = files,
                    "--max-connections exceeds the open-file limit: at most {fit} connections"
                );
            }
            configured.min(fit as usize)
        }
        None => configured,
    }
}

/// Serves `app` on `listener` until `shutdown` completes, then shuts the
/// connections down gracefully and waits for them.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    limits: HttpLimits,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let permits = Arc::new(Semaphore::new(limits.max_connections));
    let (stop_tx, stop_rx) = watch::channel(false);
    tokio::pin!(shutdown);
    loop {
        let permit = tokio::select! {
            _ = &mut shutdown => break,
            p = permits.clone().acquire_owned() => p.expect("the semaphore is never closed"),
        };
        let (stream, peer) = tokio::select! {
            _ = &mut shutdown => break,
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    // e.g. EMFILE: wait for descriptors to be freed instead of spinning
                    warn!(error = %e, "accept error");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
        };
        let service = TowerToHyperService::new(app.clone());
        let mut stop = stop_rx.clone();
        tokio::spawn(async move {
            let _permit = permit;
            let mut builder = hyper::server::conn::http1::Builder::new();
            builder
                .timer(TokioTimer::new())
                .header_read_timeout(limits.header_timeout)
                .max_headers(HYPER_MAX_HEADERS)
                .max_header_size(HYPER_MAX_HEAD_BYTES)
                .keep_alive(true);
            let conn = builder.serve_connection(TokioIo::new(stream), service).with_upgrades();
            tokio::pin!(conn);
            let mut stopping = false;
            loop {
                tokio::select! {
                    result = conn.as_mut() => {
                        if let Err(e) = result {
                            debug!(%peer, error = %e, "connection ended with an error");
                        }
                        break;
                    }
                    changed = stop.changed(), if !stopping => {
                        if changed.is_err() || *stop.borrow() {
                            stopping = true;
                            conn.as_mut().graceful_shutdown();
                        }
                    }
                }
            }
        });
    }
    drop(listener);
    stop_tx.send_replace(true);
    // every connection returns its permit when it ends
    let _all = permits
        .acquire_many(limits.max_connections as u32)
        .await
        .expect("the semaphore is never closed");
    Ok(())
}
