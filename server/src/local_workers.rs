//! Local workers: `oga-worker join` child processes of the server, restarted when they die.

use crate::Config;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tokio::process::Command;
use tokio::sync::watch;

/// Pause before a worker that exited is started again.
const RESTART_PAUSE: Duration = Duration::from_millis(500);
/// A worker that ran at least this long before it exited is restarted after [`RESTART_PAUSE`];
/// one that exited sooner waits twice as long as the last time, up to [`MAX_RESTART_PAUSE`].
const STABLE_RUN: Duration = Duration::from_secs(10);
const MAX_RESTART_PAUSE: Duration = Duration::from_secs(30);

/// The `oga-worker` binary: beside this executable, else on the `PATH`.
pub fn worker_binary() -> PathBuf {
    let name = format!("oga-worker{}", std::env::consts::EXE_SUFFIX);
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(|d| d.join(&name)))
        .filter(|p| p.exists())
        .unwrap_or_else(|| PathBuf::from(name))
}

/// Starts `config.local_workers` supervised workers; the returned task ends once `stop` is set
/// and every child has been stopped.
pub fn spawn(
    config: &Config,
    addr: SocketAddr,
    stop: watch::Receiver<bool>,
) -> Option<tokio::task::JoinHandle<()>> {
    if config.local_workers == 0 {
        return None;
    }
    let url = format!("http://{addr}");
    let handles: Vec<_> = (0..config.local_workers)
        .map(|i| {
            let url = url.clone();
            let token = config.tokens.worker.clone();
            let threads = config.worker_threads;
            let mut stop = stop.clone();
            tokio::spawn(async move {
                let name = format!("local-{}-{i}", std::process::id());
                let mut pause = RESTART_PAUSE;
                loop {
                    let started = Instant::now();
                    let mut cmd = Command::new(worker_binary());
                    cmd.args(["join", "--server", &url, "--name", &name]).kill_on_drop(true);
                    if threads > 0 {
                        cmd.args(["--threads", &threads.to_string()]);
                    }
                    if let Some(t) = &token {
                        cmd.env("OGA_WORKER_TOKEN", t);
                    }
                    let mut child = match cmd.spawn() {
                        Ok(c) => c,
                        Err(e) => {
                            tracing::error!(error = %e, binary = %worker_binary().display(), "cannot start a local worker");
                            return;
                        }
                    };
                    tokio::select! {
                        status = child.wait() => {
                            // One that keeps exiting at once (another version's binary, say)
                            // is restarted ever more slowly.
                            pause = if started.elapsed() < STABLE_RUN { (pause * 2).min(MAX_RESTART_PAUSE) } else { RESTART_PAUSE };
                            tracing::warn!(worker = %name, ?status, pause_s = pause.as_secs_f64(), "local worker exited; restarting");
                            tokio::select! {
                                _ = tokio::time::sleep(pause) => {}
                                _ = stop.changed() => return,
                            }
                        }
                        _ = stop.changed() => {
                            // Ask for a checkpoint and a release first, then insist.
                            if let Some(pid) = child.id() {
                                terminate(pid);
                            }
                            if tokio::time::timeout(Duration::from_secs(5), child.wait()).await.is_err() {
                                let _ = child.kill().await;
                            }
                            return;
                        }
                    }
                }
            })
        })
        .collect();
    Some(tokio::spawn(async move {
        for h in handles {
            let _ = h.await;
        }
    }))
}

/// Sends SIGTERM on Unix.
fn terminate(pid: u32) {
    #[cfg(unix)]
    {
        let _ = std::process::Command::new("kill")
            .args(["-TERM", &pid.to_string()])
            .status();
    }
    #[cfg(not(unix))]
    let _ = pid;
}
