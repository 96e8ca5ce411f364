//! Storage of jobs, tasks, leases, artefacts and results in SQLite (docs/model.md §12).
//!
//! WAL journal, `synchronous = FULL`, `busy_timeout` on every connection through the connect
//! options, and every write in a `BEGIN IMMEDIATE` transaction on a single-connection writer
//! pool; reads go through a separate pool. Every state transition is one guarded `UPDATE` whose
//! `WHERE` clause names the state it leaves (and, for lease operations, the lease token and
//! attempt), so a stale or repeated request changes nothing.
//!
//! - [`rows`]: typed rows (`sqlx::FromRow`) and what callers pass in.
//! - `jobs`: submit, read, list, cancel.
//! - `leases`: claim, heartbeat, complete, fail, release, reap — the lease ledger.
//! - `results`: checks a worker's result against the job's plan and files it.
//! - `stats`: what the pages and `/metrics` count.
//!
//! The interface takes and returns only domain values (rows, enums of `oga_api::wire`, hashes),
//! never SQL types, so a second backend (PostgreSQL, for several servers on one database) can
//! implement the same methods without `http` changing. Time comes from an injected [`Clock`].

mod jobs;
mod leases;
mod results;
pub mod rows;
mod stats;

pub use rows::*;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{Sqlite, Transaction};
use std::path::Path;
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Milliseconds since the Unix epoch, from the system clock.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// The store's source of time, ms since the Unix epoch; tests inject one they advance.
pub type Clock = Arc<dyn Fn() -> i64 + Send + Sync>;

/// The system clock.
pub fn system_clock() -> Clock {
    Arc::new(now_ms)
}

pub use oga_api::wire::content_hash;

/// Storage errors.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The lease is not the current one of its task (expired and reclaimed, finished, unknown).
    #[error("the lease is not current")]
    StaleLease,
    /// The idempotency key was used with another body.
    #[error("idempotency key reused with a different body")]
    IdempotencyConflict,
    #[error("not found")]
    NotFound,
    /// A worker's result does not fit its task; nothing was stored. `field` names the part.
    #[error("{field}: {message}")]
    InvalidResult { field: String, message: String },
    /// A stored value no variant of its enum names (a database written by something else).
    #[error("corrupt row: {0}")]
    Corrupt(String),
    #[error(transparent)]
    Database(#[from] sqlx::Error),
    #[error(transparent)]
    Migration(#[from] sqlx::migrate::MigrateError),
}

impl From<oga_engine::error::FieldError> for StoreError {
    fn from(e: oga_engine::error::FieldError) -> Self {
        StoreError::InvalidResult {
            field: e.field,
            message: e.message,
        }
    }
}

impl StoreError {
    /// Whether the database could not write or read its files (a full disk, a file-size limit,
    /// an I/O error): the request may succeed once the storage is back, and nothing of it was
    /// stored (its transaction rolled back).
    pub fn is_storage_fault(&self) -> bool {
        /// SQLite's primary result codes `SQLITE_IOERR`, `SQLITE_FULL`, `SQLITE_CANTOPEN`.
        const FAULTS: [i64; 3] = [10, 13, 14];
        match self {
            StoreError::Database(sqlx::Error::Database(e)) => e
                .code()
                .and_then(|c| c.parse::<i64>().ok())
                .is_some_and(|c| FAULTS.contains(&(c & 0xff))),
            StoreError::Database(
                sqlx::Error::Io(_)
                | sqlx::Error::InvalidSavePointStatement
                | sqlx::Error::WorkerCrashed,
            ) => true,
            _ => false,
        }
    }
}

impl StoreError {
    pub(crate) fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        StoreError::InvalidResult {
            field: field.into(),
            message: message.into(),
        }
    }
}

pub type Result<T> = std::result::Result<T, StoreError>;

/// Retry and lease policy.
#[derive(Clone, Copy, Debug)]
pub struct Policy {
    /// Lease length, ms; a heartbeat extends it by as much.
    pub lease_ms: i64,
    /// Failed or expired attempts before a task (and its job) fails.
    pub max_failures: i64,
    /// First retry delay, ms; doubled at every further failure.
    pub backoff_ms: i64,
}

impl Default for Policy {
    fn default() -> Self {
        Policy {
            lease_ms: 30_000,
            max_failures: 4,
            backoff_ms: 1_000,
        }
    }
}

/// The database.
#[derive(Clone)]
pub struct Store {
    writer: SqlitePool,
    reader: SqlitePool,
    pub policy: Policy,
    clock: Clock,
    /// Set when a write failed for want of storage ([`StoreError::is_storage_fault`]), cleared
    /// by the first write that succeeds in [`Store::check_writes`].
    write_fault: Arc<AtomicBool>,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("policy", &self.policy)
            .finish()
    }
}

impl Store {
    /// Opens (creating if needed) the database file and applies the migrations.
    pub async fn open(path: &Path, policy: Policy) -> Result<Store> {
        Self::open_with_clock(path, policy, system_clock()).await
    }

    /// [`Store::open`] with the time taken from `clock`.
    pub async fn open_with_clock(path: &Path, policy: Policy, clock: Clock) -> Result<Store> {
        let options = SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(options.clone())
            .await?;
        sqlx::migrate!("../migrations").run(&writer).await?;
        let reader = SqlitePoolOptions::new()
            .max_connections(4)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(options.read_only(true))
            .await?;
        Ok(Store {
            writer,
            reader,
            policy,
            clock,
            write_fault: Arc::default(),
        })
    }

    /// Now, by the store's clock, ms since the Unix epoch.
    pub fn now_ms(&self) -> i64 {
        (self.clock)()
    }

    /// A write transaction on the writer connection. When SQLite rolled back a failed write
    /// itself (a full disk does), the driver's own `ROLLBACK` fails and the connection counts a
    /// transaction that no longer exists, refusing every `BEGIN` after it: that connection is
    /// closed and a fresh one opened, so the next write works once space is back.
    async fn write(&self) -> Result<Transaction<'static, Sqlite>> {
        match self.writer.begin_with("BEGIN IMMEDIATE").await {
            Err(sqlx::Error::InvalidSavePointStatement) => {
                tracing::warn!("the writer connection lost track of a failed write; reopening it");
                let _ = self.writer.acquire().await?.close().await;
                self.begun(self.writer.begin_with("BEGIN IMMEDIATE").await)
            }
            begun => self.begun(begun),
        }
    }

    fn begun(
        &self,
        begun: std::result::Result<Transaction<'static, Sqlite>, sqlx::Error>,
    ) -> Result<Transaction<'static, Sqlite>> {
        begun.map_err(|e| {
            let e = StoreError::from(e);
            self.note_fault(&e);
            e
        })
    }

    /// Records `e` when it is a storage fault, so `/healthz` answers 503 until a write works.
    pub fn note_fault(&self, e: &StoreError) {
        if e.is_storage_fault() {
            self.mark_write_fault(&e.to_string());
        }
    }

    /// Records that a write failed for want of storage (`cause`, for the log).
    pub fn mark_write_fault(&self, cause: &str) {
        if !self.write_fault.swap(true, Ordering::SeqCst) {
            tracing::error!(
                cause,
                "a write failed for want of storage; /healthz answers 503"
            );
        }
    }

    /// Whether the store can write: after a storage fault, a small write is tried again
    /// (and its success clears the fault); otherwise a read.
    pub async fn check_writes(&self) -> Result<()> {
        if !self.write_fault.load(Ordering::SeqCst) {
            return Ok(());
        }
        let mut tx = self.write().await?;
        let probed = sqlx::query(
            "INSERT INTO health (id, probed_ms) VALUES (1, ?1) \
             ON CONFLICT (id) DO UPDATE SET probed_ms = ?1",
        )
        .bind(self.now_ms())
        .execute(&mut *tx)
        .await;
        let committed = match probed {
            Ok(_) => tx.commit().await,
            Err(e) => Err(e),
        };
        committed.map_err(StoreError::from)?;
        self.write_fault.store(false, Ordering::SeqCst);
        tracing::info!("writes work again");
        Ok(())
    }

    /// Stores an artefact (idempotent by content) and returns its hash.
    async fn put_artifact(
        tx: &mut Transaction<'static, Sqlite>,
        media_type: &str,
        body: &[u8],
        now: i64,
    ) -> Result<String> {
        let hash = content_hash(body);
        sqlx::query("INSERT OR IGNORE INTO artifacts (hash, media_type, size, body, created_ms) VALUES (?, ?, ?, ?, ?)")
            .bind(&hash)
            .bind(media_type)
            .bind(body.len() as i64)
            .bind(body)
            .bind(now)
            .execute(&mut **tx)
            .await?;
        Ok(hash)
    }

    /// Deletes an artefact nothing refers to any more (a superseded checkpoint).
    async fn drop_artifact_if_unused(
        tx: &mut Transaction<'static, Sqlite>,
        hash: &str,
    ) -> Result<()> {
        sqlx::query(
            "DELETE FROM artifacts WHERE hash = ?1 \
             AND NOT EXISTS (SELECT 1 FROM tasks WHERE checkpoint_hash = ?1 OR result_hash = ?1) \
             AND NOT EXISTS (SELECT 1 FROM jobs WHERE spec_hash = ?1 OR prepared_hash = ?1) \
             AND NOT EXISTS (SELECT 1 FROM results WHERE report_hash = ?1 OR schedule_hash = ?1 OR figures_hash = ?1)",
        )
        .bind(hash)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// An artefact's media type and body.
    pub async fn artifact(&self, hash: &str) -> Result<Option<(String, Vec<u8>)>> {
        let row: Option<(String, Vec<u8>)> =
            sqlx::query_as("SELECT media_type, body FROM artifacts WHERE hash = ?")
                .bind(hash)
                .fetch_optional(&self.reader)
                .await?;
        Ok(row)
    }
}
