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
        })
    }

    /// Now, by the store's clock, ms since the Unix epoch.
    pub fn now_ms(&self) -> i64 {
        (self.clock)()
    }

    async fn write(&self) -> Result<Transaction<'static, Sqlite>> {
        Ok(self.writer.begin_with("BEGIN IMMEDIATE").await?)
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
