//! Deliveries (complete, release, fail) kept on disk until the server answers them.
//!
//! A finished result is written to the spool before it is sent, and sent again with backoff
//! while the server cannot be reached (a restart, a network blip). Only an answer removes it:
//! accepted, or refused (409: the lease is no longer current, so the work belongs to someone
//! else). A worker that is itself restarted delivers what its spool still holds before it claims
//! anything; the server's lease fencing decides whether it still counts.

use oga_api::client::{Client, ClientError};
use oga_api::wire::{Complete, Fail, Release};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What a lease ends with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Message {
    Complete(Complete),
    Release(Release),
    Fail(Fail),
}

/// A message for one lease.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Delivery {
    pub task_id: i64,
    pub token: String,
    pub message: Message,
}

impl Delivery {
    fn send_once(&self, client: &Client) -> Result<(), ClientError> {
        match &self.message {
            Message::Complete(c) => client.complete(&self.token, c),
            Message::Release(r) => client.release(&self.token, r),
            Message::Fail(f) => client.fail(&self.token, f),
        }
        .map(|_| ())
    }

    /// Sends the message, again and again with backoff while the server cannot be reached or
    /// answers 5xx, for at most `patience` (or until `stop`). Returns the server's answer, or the
    /// last transport error.
    pub fn send(
        &self,
        client: &Client,
        patience: Duration,
        stop: &AtomicBool,
    ) -> Result<(), ClientError> {
        let deadline = Instant::now() + patience;
        let mut backoff = Duration::from_millis(100);
        loop {
            match self.send_once(client) {
                Err(e) if is_passing(&e) && Instant::now() < deadline => {
                    if stop.load(Ordering::SeqCst) && Instant::now() + backoff >= deadline {
                        return Err(e);
                    }
                    std::thread::sleep(
                        backoff.min(deadline.saturating_duration_since(Instant::now())),
                    );
                    backoff = (backoff * 2).min(Duration::from_secs(2));
                }
                answered => return answered,
            }
        }
    }
}

/// A failure that may pass: no answer at all, or a server error.
fn is_passing(e: &ClientError) -> bool {
    match e.status() {
        None => true,
        Some(s) => s >= 500,
    }
}

/// A directory of deliveries not yet answered.
#[derive(Clone, Debug)]
pub struct Spool {
    dir: PathBuf,
}

impl Spool {
    /// The spool in `dir`, created if needed.
    pub fn open(dir: &Path) -> std::io::Result<Spool> {
        std::fs::create_dir_all(dir)?;
        Ok(Spool {
            dir: dir.to_path_buf(),
        })
    }

    fn path(&self, d: &Delivery) -> PathBuf {
        self.dir.join(format!(
            "task-{}-{}.json",
            d.task_id,
            &d.token[..d.token.len().min(16)]
        ))
    }

    /// Writes `d` durably (temporary file, fsync, rename) and returns its path.
    pub fn keep(&self, d: &Delivery) -> std::io::Result<PathBuf> {
        use std::io::Write;
        let path = self.path(d);
        let tmp = path.with_extension("tmp");
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(
            serde_json::to_string(d)
                .expect("deliveries serialise")
                .as_bytes(),
        )?;
        f.sync_all()?;
        std::fs::rename(&tmp, &path)?;
        Ok(path)
    }

    /// Removes a delivery the server answered.
    pub fn forget(&self, path: &Path) {
        let _ = std::fs::remove_file(path);
    }

    /// Every delivery still waiting, oldest file name first; unreadable files are set aside
    /// with a `.bad` extension.
    pub fn pending(&self) -> Vec<(PathBuf, Delivery)> {
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return Vec::new();
        };
        let mut out: Vec<(PathBuf, Delivery)> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .filter_map(|p| {
                let parsed = std::fs::read_to_string(&p)
                    .ok()
                    .and_then(|t| serde_json::from_str(&t).ok());
                if parsed.is_none() {
                    let _ = std::fs::rename(&p, p.with_extension("bad"));
                }
                parsed.map(|d| (p, d))
            })
            .collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        out
    }
}
