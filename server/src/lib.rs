//! # OGA job server
//!
//! Orchestrates and stores; workers compute. A job becomes tasks — `prepare`, `prepass` (one per
//! search, with `restart: prepass`), `reference`, `segment` ×n, `verify` and, when every
//! boundary is independent, `robustness` beside it — that workers lease over HTTP
//! (docs/model.md §12–13).
//!
//! ## Layout
//! - [`checks`]: what a worker's result must say, as pure functions (the trust boundary).
//! - [`progress`]: a job's search progress and its ETA.
//! - [`connections`]: the accept loop, with a header-read timeout and a bounded shutdown.
//! - [`store`]: SQLite or PostgreSQL storage; every state transition is one guarded statement.
//! - [`http`]: routes, authentication, problem+json errors, the pages, `/metrics` and
//!   `/v1/openapi.json`.
//! - [`local_workers`]: `oga-worker` child processes, restarted when they die.
//! - [`demo`]: `oga-server demo`, the README's main command.
//!
//! `main.rs` only parses arguments and calls [`serve`] or [`demo::run`].

pub mod checks;
pub mod connections;
pub mod demo;
pub mod http;
pub mod local_workers;
pub mod progress;
pub mod store;

use http::{AppState, Tokens};
use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;
use store::{Location, Policy, Store};
use tokio::net::TcpListener;

/// Everything `serve` needs besides the listener.
#[derive(Clone, Debug)]
pub struct Config {
    /// The store: a SQLite file or a PostgreSQL database.
    pub db: Location,
    pub tokens: Tokens,
    pub policy: Policy,
    /// Local `oga-worker` processes to run.
    pub local_workers: usize,
    /// Threads of each local worker (0: all cores).
    pub worker_threads: usize,
}

/// Refuses to expose the API beyond loopback without tokens.
pub fn check_exposure(addr: &SocketAddr, tokens: &Tokens) -> Result<(), String> {
    if !addr.ip().is_loopback() && (tokens.client.is_none() || tokens.worker.is_none()) {
        return Err(format!(
            "refusing to listen on {addr} without authentication: anyone who can reach it could submit, cancel \
             or lease work. Set --client-token and --worker-token (or OGA_CLIENT_TOKEN and OGA_WORKER_TOKEN), \
             or bind a loopback address such as 127.0.0.1"
        ));
    }
    Ok(())
}

/// Runs the server on `listener` until `shutdown` resolves: the API, the lease reaper and the
/// local workers.
pub async fn serve(
    listener: TcpListener,
    config: Config,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), String> {
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    check_exposure(&addr, &config.tokens)?;
    let store = Store::connect(&config.db, config.policy)
        .await
        .map_err(|e| format!("{}: {e}", config.db))?;
    let renewed = store
        .renew_every_lease()
        .await
        .map_err(|e| format!("{}: {e}", config.db))?;
    if renewed > 0 {
        tracing::info!(
            renewed,
            "gave the leases held before the start one lease length"
        );
    }
    let state = AppState::new(
        store.clone(),
        config.tokens.clone(),
        (config.policy.lease_ms / 4).max(200),
    );
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let reaper = {
        let store = store.clone();
        let mut stop = stop_rx.clone();
        let period = Duration::from_millis((config.policy.lease_ms as u64 / 10).clamp(100, 1000));
        tokio::spawn(async move {
            loop {
                tokio::select! {
                    _ = tokio::time::sleep(period) => {
                        match store.reap().await {
                            Ok(0) => {}
                            Ok(n) => tracing::warn!(expired = n, "returned expired leases to the queue"),
                            Err(e) => tracing::error!(error = %e, "reaper"),
                        }
                    }
                    _ = stop.changed() => break,
                }
            }
        })
    };
    let workers = local_workers::spawn(&config, addr, stop_rx.clone());
    tracing::info!(%addr, db = %config.db, "OGA server listening");
    let app = http::router(state);
    // Stop the local workers while the API still answers, so they can hand their leases back.
    connections::serve(listener, app, async move {
        shutdown.await;
        let _ = stop_tx.send(true);
        if let Some(w) = workers {
            let _ = w.await;
        }
    })
    .await;
    let _ = reaper.await;
    Ok(())
}

/// Makes a write beyond the file-size limit (`ulimit -f`) fail with `EFBIG`, which the store
/// answers with 503, instead of killing the server with `SIGXFSZ`.
pub fn ignore_file_size_signal() {
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to `SIG_IGN` installs no handler of ours and
    // touches no memory; it is done once, at start.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

/// Resolves on ctrl-c or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
    tracing::info!("shutting down");
}
