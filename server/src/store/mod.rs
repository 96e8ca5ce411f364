//! Storage of jobs, tasks, leases, artefacts and results in SQLite or PostgreSQL (docs/model.md
//! §12).
//!
//! SQLite (the default, one file): WAL journal, `synchronous = FULL`, `busy_timeout` on every
//! connection, and every write in a `BEGIN IMMEDIATE` transaction on a single-connection writer
//! pool; reads go through a separate pool. PostgreSQL (several servers on one database): one
//! pool, each job's transitions serialised by a lock on its row; [`backend`] says what differs.
//! Every state transition is one guarded `UPDATE` whose
//! `WHERE` clause names the state it leaves (and, for lease operations, the lease token and
//! attempt), so a stale or repeated request changes nothing.
//!
//! - [`backend`]: where a store is ([`Location`]) and what differs between SQLite and PostgreSQL.
//! - [`rows`]: typed rows (`sqlx::FromRow`) and what callers pass in.
//! - `jobs`: submit, read, list, cancel.
//! - `leases`: claim, heartbeat, complete, fail, release, reap — the lease ledger.
//! - `results`: checks a worker's result against the job's plan and files it.
//! - `stats`: what the pages and `/metrics` count.
//!
//! The interface takes and returns only domain values (rows, enums of `oga_api::wire`, hashes),
//! never SQL types, so `http` does not know which database it is on. Time comes from an injected
//! [`Clock`].

mod backend;
mod jobs;
mod leases;
mod results;
pub mod rows;
mod stats;

pub use rows::*;

pub use backend::{fresh_postgres_database, Backend, Location, DEFAULT_POSTGRES_POOL};

use sqlx::{Any, AnyPool, Transaction};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{SystemTime, UNIX_EPOCH};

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
    /// SQLite: the one writer connection; PostgreSQL: the pool, as `reader` is.
    writer: AnyPool,
    reader: AnyPool,
    backend: Backend,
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
    /// Opens (creating if needed) the SQLite database file and applies the migrations.
    pub async fn open(path: &Path, policy: Policy) -> Result<Store> {
        Self::connect(&Location::from(path), policy).await
    }

    /// [`Store::open`] with the time taken from `clock`.
    pub async fn open_with_clock(path: &Path, policy: Policy, clock: Clock) -> Result<Store> {
        Self::connect_with_clock(&Location::from(path), policy, clock).await
    }

    /// Opens the store at `location`, SQLite or PostgreSQL, and applies its migrations.
    pub async fn connect(location: &Location, policy: Policy) -> Result<Store> {
        Self::connect_with_clock(location, policy, system_clock()).await
    }

    /// [`Store::connect`] with the time taken from `clock`.
    pub async fn connect_with_clock(
        location: &Location,
        policy: Policy,
        clock: Clock,
    ) -> Result<Store> {
        let (writer, reader) = backend::connect(location).await?;
        Ok(Store {
            writer,
            reader,
            backend: location.backend(),
            policy,
            clock,
            write_fault: Arc::default(),
        })
    }

    /// The database this store is in.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Now, by the store's clock, ms since the Unix epoch.
    pub fn now_ms(&self) -> i64 {
        (self.clock)()
    }

    /// A write transaction: on SQLite `BEGIN IMMEDIATE` on the writer connection, on PostgreSQL
    /// a `READ COMMITTED` transaction from the pool ([`backend`]). When SQLite rolled back a failed write
    /// itself (a full disk does), the driver's own `ROLLBACK` fails and the connection counts a
    /// transaction that no longer exists, refusing every `BEGIN` after it: that connection is
    /// closed and a fresh one opened, so the next write works once space is back.
    async fn write(&self) -> Result<Transaction<'static, Any>> {
        let begin = match self.backend {
            Backend::Sqlite => "BEGIN IMMEDIATE",
            Backend::Postgres => "BEGIN",
        };
        match self.writer.begin_with(begin).await {
            Err(sqlx::Error::InvalidSavePointStatement) => {
                tracing::warn!("the writer connection lost track of a failed write; reopening it");
                let _ = self.writer.acquire().await?.close().await;
                self.begun(self.writer.begin_with(begin).await)
            }
            begun => self.begun(begun),
        }
    }

    fn begun(
        &self,
        begun: std::result::Result<Transaction<'static, Any>, sqlx::Error>,
    ) -> Result<Transaction<'static, Any>> {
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
        self.retrying(|| async {
            if !self.write_fault.load(Ordering::SeqCst) {
                return Ok(());
            }
            let mut tx = self.write().await?;
            let probed = sqlx::query(
                "INSERT INTO health (id, probed_ms) VALUES (1, $1) \
             ON CONFLICT (id) DO UPDATE SET probed_ms = $1",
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
        })
        .await
    }

    /// Stores an artefact (idempotent by content) and returns its hash.
    async fn put_artifact(
        tx: &mut Transaction<'static, Any>,
        media_type: &str,
        body: &[u8],
        now: i64,
    ) -> Result<String> {
        let hash = content_hash(body);
        sqlx::query(
            "INSERT INTO artifacts (hash, media_type, size, body, created_ms) VALUES ($1, $2, $3, $4, $5) \
             ON CONFLICT (hash) DO NOTHING",
        )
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
    async fn drop_artifact_if_unused(tx: &mut Transaction<'static, Any>, hash: &str) -> Result<()> {
        sqlx::query(
            "DELETE FROM artifacts WHERE hash = $1 \
             AND NOT EXISTS (SELECT 1 FROM tasks WHERE checkpoint_hash = $1 OR result_hash = $1) \
             AND NOT EXISTS (SELECT 1 FROM jobs WHERE spec_hash = $1 OR prepared_hash = $1) \
             AND NOT EXISTS (SELECT 1 FROM results WHERE report_hash = $1 OR schedule_hash = $1 OR figures_hash = $1)",
        )
        .bind(hash)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// An artefact's media type and body.
    pub async fn artifact(&self, hash: &str) -> Result<Option<(String, Vec<u8>)>> {
        let row: Option<(String, Vec<u8>)> =
            sqlx::query_as("SELECT media_type, body FROM artifacts WHERE hash = $1")
                .bind(hash)
                .fetch_optional(&self.reader)
                .await?;
        Ok(row)
    }
}
