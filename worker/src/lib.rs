//! # OGA worker
//!
//! The compute process. Its offline subcommands run the engine on a job file in one process;
//! `join` runs a server's tasks. `main.rs` only parses arguments and calls [`commands`].
//!
//! ## Layout
//! - [`commands`]: one function per subcommand, returning what goes to standard output.
//! - [`identify`]: `identify`, `simulate --replay`, `profile merge`, `example excitation`.
//! - [`job`]: a job's phases (prepare → segments → verify), and `run`: all of them in one
//!   process; its report building and its output files.
//! - [`join`]: `join`: claim tasks from a server, heartbeat with checkpoints, deliver results.
//! - [`offline`]: `example`, `stability`, `simulate`: load a job, run the engine, build reports.
//! - [`recording`]: the CSV format of a recorded servo trace, read and checked.
//! - [`spool`]: deliveries kept on disk until the server answers them.
//! - [`trace`]: the per-sample CSV trace of a simulated run.

pub mod commands;
pub mod eta;
pub mod identify;
pub mod job;
pub mod join;
pub mod offline;
pub mod recording;
pub mod spool;
pub mod trace;

/// Runs `f` on a thread of rayon's pool, so that the engine's parallel loops inside it run on the
/// pool directly. Called from outside the pool, each of them hands its work to the pool and waits
/// for it, step after step: with `--threads 1` the caller and the pool's one thread then both
/// keep a core busy (measured with `top -H`: a `join` worker of one thread used 1.8 cores, and
/// its tasks ran up to 30 % slower than `run --threads 1`).
pub fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| f())
}

/// A failure of a worker command or task, reported to the user as one line naming the problem.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("{0}")]
    Spec(#[from] oga_engine::error::FieldError),
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("{0}")]
    Csv(#[from] csv::Error),
    #[error("{0}")]
    Threads(#[from] rayon::ThreadPoolBuildError),
}

/// Raises the calling thread's niceness to `nice` (never lowers it: a worker started nicer stays
/// so), so the threads it starts afterwards compute at a lower CPU priority than the rest of the
/// machine (`join --nice`).
#[cfg(unix)]
pub fn lower_priority(nice: i32) -> std::io::Result<()> {
    // SAFETY: `getpriority` and `setpriority` read and change only the scheduling priority of the
    // calling thread (`who` 0); they touch no memory of ours. `getpriority` cannot fail for the
    // calling thread, so its -1 is a niceness, not an error.
    let current = unsafe { libc::getpriority(libc::PRIO_PROCESS as _, 0) };
    if current >= nice {
        return Ok(());
    }
    let r = unsafe { libc::setpriority(libc::PRIO_PROCESS as _, 0, nice) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Priorities are left as they are where there is no `setpriority`.
#[cfg(not(unix))]
pub fn lower_priority(_nice: i32) -> std::io::Result<()> {
    Ok(())
}
