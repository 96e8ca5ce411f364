//! The two databases a store can live in, and the few places where their SQL or their
//! transactions differ. Every statement of the store is written once, in the SQL both accept
//! (`$N` parameters, `ON CONFLICT`, `RETURNING`, `CAST … AS BIGINT`), and runs through sqlx's
//! `Any` driver; what differs is here:
//!
//! | | SQLite | PostgreSQL |
//! |---|---|---|
//! | writers | one connection, `BEGIN IMMEDIATE`: every write transaction runs alone | a pool, `READ COMMITTED`, several servers at once |
//! | a job's transitions | serialised by the one writer | [`Store::lock_job`]: `SELECT … FOR UPDATE` on the job's row first |
//! | claims | the one writer | `FOR UPDATE OF t SKIP LOCKED`: concurrent claims take different tasks |
//! | the reaper | the one writer | one server at a time, `pg_try_advisory_xact_lock` |
//! | migrations | `migrations/sqlite` | `migrations/postgres`, applied under sqlx's advisory lock |
//! | a conflict | cannot happen | a deadlock or unique-key race aborts the transaction; [`Store::retrying`] runs it again |

use super::{Result, Store, StoreError};
use sqlx::any::AnyPoolOptions;
use sqlx::AnyConnection;
use sqlx::{Any, AnyPool, Connection, Transaction};
use std::fmt;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

/// Which database a store is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

impl Backend {
    /// The backend of an open connection (sqlx's `Any` names it).
    pub(super) fn of(conn: &AnyConnection) -> Backend {
        if conn.backend_name().eq_ignore_ascii_case("postgresql") {
            Backend::Postgres
        } else {
            Backend::Sqlite
        }
    }

    /// What a claim's choice of task ends with: on PostgreSQL the chosen row is locked, and a
    /// row another claim holds is passed over rather than waited for.
    pub(super) fn claim_lock(self) -> &'static str {
        match self {
            Backend::Sqlite => "",
            Backend::Postgres => " FOR UPDATE OF t SKIP LOCKED",
        }
    }
}

/// Default connections per server to PostgreSQL.
pub const DEFAULT_POSTGRES_POOL: u32 = 16;

/// Where a store is: `--db` / `OGA_DB`.
#[derive(Clone, PartialEq, Eq)]
pub enum Location {
    /// A SQLite file (created if missing): a path, or `sqlite:PATH` / `sqlite://PATH`.
    Sqlite(PathBuf),
    /// A PostgreSQL database (`postgres://…` or `postgresql://…`), with the server's pool size.
    Postgres { url: String, pool: u32 },
}

impl Location {
    /// The backend this location names.
    pub fn backend(&self) -> Backend {
        match self {
            Location::Sqlite(_) => Backend::Sqlite,
            Location::Postgres { .. } => Backend::Postgres,
        }
    }

    /// With `pool` connections, when this is a PostgreSQL database (SQLite has one writer).
    pub fn with_pool(self, pool: u32) -> Location {
        match self {
            Location::Postgres { url, .. } => Location::Postgres {
                url,
                pool: pool.max(1),
            },
            sqlite => sqlite,
        }
    }
}

impl FromStr for Location {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Location, String> {
        if s.starts_with("postgres://") || s.starts_with("postgresql://") {
            return Ok(Location::Postgres {
                url: s.to_string(),
                pool: DEFAULT_POSTGRES_POOL,
            });
        }
        let path = s
            .strip_prefix("sqlite://")
            .or_else(|| s.strip_prefix("sqlite:"))
            .unwrap_or(s);
        if path.is_empty() {
            return Err("names no database: give a file path or a postgres:// URL".into());
        }
        if path.contains("://") {
            return Err(format!(
                "{s:?} is neither a file path nor a sqlite: or postgres:// URL"
            ));
        }
        Ok(Location::Sqlite(PathBuf::from(path)))
    }
}

impl From<&Path> for Location {
    fn from(path: &Path) -> Location {
        Location::Sqlite(path.to_path_buf())
    }
}

/// The location without a password, for logs and error messages.
impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Sqlite(path) => write!(f, "{}", path.display()),
            Location::Postgres { url, .. } => match url::Url::parse(url) {
                Ok(mut u) if u.password().is_some() => {
                    let _ = u.set_password(Some("***"));
                    write!(f, "{u}")
                }
                _ => write!(f, "{url}"),
            },
        }
    }
}

impl fmt::Debug for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Location({self})")
    }
}

/// Makes a fresh, empty database `name` on the PostgreSQL cluster at `cluster` (a URL to any of
/// its databases), dropping one of that name first; returns its location. For tests and
/// benchmarks, which want a database of their own on a throw-away cluster (`.ci/postgres.sh`).
pub async fn fresh_postgres_database(cluster: &str, name: &str) -> Result<Location> {
    sqlx::any::install_default_drivers();
    if name.is_empty() || !name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
        return Err(StoreError::invalid(
            "name",
            "a database name of [A-Za-z0-9_]",
        ));
    }
    let mut url = url::Url::parse(cluster)
        .map_err(|e| StoreError::invalid("cluster", format!("not a URL: {e}")))?;
    let mut admin = AnyConnection::connect(cluster).await?;
    sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
        .execute(&mut admin)
        .await?;
    sqlx::query(&format!("CREATE DATABASE {name}"))
        .execute(&mut admin)
        .await?;
    admin.close().await?;
    url.set_path(name);
    Ok(Location::Postgres {
        url: url.to_string(),
        pool: DEFAULT_POSTGRES_POOL,
    })
}

/// The writer and reader pools of a location, migrated.
pub(super) async fn connect(location: &Location) -> Result<(AnyPool, AnyPool)> {
    sqlx::any::install_default_drivers();
    match location {
        Location::Sqlite(path) => {
            let url = |mode: &str| format!("sqlite://{}?mode={mode}", path.display());
            let writer = sqlite_pool(1)
                .after_connect(|conn, _| {
                    Box::pin(async move {
                        for pragma in [
                            "PRAGMA journal_mode = WAL",
                            "PRAGMA synchronous = FULL",
                            "PRAGMA busy_timeout = 10000",
                            "PRAGMA foreign_keys = ON",
                        ] {
                            sqlx::query(pragma).execute(&mut *conn).await?;
                        }
                        Ok(())
                    })
                })
                .connect(&url("rwc"))
                .await?;
            sqlx::migrate!("../migrations/sqlite").run(&writer).await?;
            let reader = sqlite_pool(4)
                .after_connect(|conn, _| {
                    Box::pin(async move {
                        sqlx::query("PRAGMA busy_timeout = 10000")
                            .execute(&mut *conn)
                            .await?;
                        Ok(())
                    })
                })
                .connect(&url("ro"))
                .await?;
            Ok((writer, reader))
        }
        Location::Postgres { url, pool } => {
            let pool = AnyPoolOptions::new()
                .max_connections(*pool)
                .acquire_timeout(Duration::from_secs(30))
                .connect(url)
                .await?;
            // sqlx holds `pg_advisory_lock` while it migrates: servers starting together wait
            // for one another, and the second finds the schema made.
            sqlx::migrate!("../migrations/postgres").run(&pool).await?;
            Ok((pool.clone(), pool))
        }
    }
}

fn sqlite_pool(connections: u32) -> AnyPoolOptions {
    AnyPoolOptions::new()
        .max_connections(connections)
        .acquire_timeout(Duration::from_secs(30))
}

/// PostgreSQL's SQLSTATE classes and codes the store acts on.
mod sqlstate {
    /// `serialization_failure`, `deadlock_detected`, `unique_violation`: the transaction lost a
    /// race with a concurrent one and may simply run again.
    pub const CONFLICTS: [&str; 3] = ["40001", "40P01", "23505"];
    /// `insufficient_resources` (a full disk) and `system_error` (I/O).
    pub const STORAGE_CLASSES: [&str; 2] = ["53", "58"];
}

impl StoreError {
    /// The PostgreSQL SQLSTATE of a database error, `None` for SQLite's and for other errors.
    fn sqlstate(&self) -> Option<String> {
        match self {
            StoreError::Database(sqlx::Error::Database(e)) => e
                .try_downcast_ref::<sqlx::postgres::PgDatabaseError>()
                .map(|pg| pg.code().to_string()),
            _ => None,
        }
    }

    /// Whether PostgreSQL aborted the transaction for a race with another one.
    pub(super) fn is_conflict(&self) -> bool {
        self.sqlstate()
            .is_some_and(|code| sqlstate::CONFLICTS.contains(&code.as_str()))
    }

    /// Whether the database could not write or read its files (a full disk, a file-size limit,
    /// an I/O error): the request may succeed once the storage is back, and nothing of it was
    /// stored (its transaction rolled back).
    pub fn is_storage_fault(&self) -> bool {
        /// SQLite's primary result codes `SQLITE_IOERR`, `SQLITE_FULL`, `SQLITE_CANTOPEN`.
        const SQLITE_FAULTS: [i64; 3] = [10, 13, 14];
        if let Some(code) = self.sqlstate() {
            return sqlstate::STORAGE_CLASSES
                .iter()
                .any(|c| code.starts_with(c));
        }
        match self {
            StoreError::Database(sqlx::Error::Database(e)) => e
                .code()
                .and_then(|c| c.parse::<i64>().ok())
                .is_some_and(|c| SQLITE_FAULTS.contains(&(c & 0xff))),
            StoreError::Database(
                sqlx::Error::Io(_)
                | sqlx::Error::InvalidSavePointStatement
                | sqlx::Error::WorkerCrashed,
            ) => true,
            _ => false,
        }
    }
}

/// Tries of one write before its conflict is returned.
const TRIES: u32 = 8;

impl Store {
    /// Runs the write transaction `op` again while PostgreSQL aborts it for a race with a
    /// concurrent transaction (a deadlock, a unique key another took meanwhile), at most
    /// [`TRIES`] times with a short randomised pause. Each try is one whole transaction, so a
    /// try starts from what is committed then, and an aborted one stored nothing. On SQLite a
    /// write runs alone and is never retried.
    pub(super) async fn retrying<T, F, Fut>(&self, mut op: F) -> Result<T>
    where
        F: FnMut() -> Fut,
        Fut: Future<Output = Result<T>>,
    {
        let mut tried = 1;
        loop {
            match op().await {
                Err(e) if e.is_conflict() && tried < TRIES => {
                    tracing::debug!(error = %e, tried, "a write lost a race; running it again");
                    let jitter = (uuid::Uuid::new_v4().as_u128() % 8) as u64;
                    tokio::time::sleep(Duration::from_millis((2 << tried) + jitter)).await;
                    tried += 1;
                }
                done => return done,
            }
        }
    }

    /// Locks a job's row for the rest of the transaction, so that two of its tasks finishing at
    /// once on two servers (the last segment and the reference, say) see each other: each
    /// decides what the job does next from the other's committed state. Every transaction that
    /// moves a job on beyond its own task takes this lock before it reads the job's tasks. On
    /// SQLite the one writer already serialises them.
    pub(super) async fn lock_job(tx: &mut Transaction<'static, Any>, job_id: &str) -> Result<()> {
        if Backend::of(tx) == Backend::Postgres {
            sqlx::query("SELECT id FROM jobs WHERE id = $1 FOR UPDATE")
                .bind(job_id)
                .fetch_optional(&mut **tx)
                .await?;
        }
        Ok(())
    }

    /// Whether this transaction is the one reaper among the servers on the database; it stays
    /// so until it ends. On SQLite it always is.
    pub(super) async fn is_the_reaper(tx: &mut Transaction<'static, Any>) -> Result<bool> {
        /// The advisory lock's key: "OGA reap" as ASCII.
        const REAPER_KEY: i64 = 0x4f47_4120_7265_6170;
        if Backend::of(tx) == Backend::Sqlite {
            return Ok(true);
        }
        Ok(sqlx::query_scalar("SELECT pg_try_advisory_xact_lock($1)")
            .bind(REAPER_KEY)
            .fetch_one(&mut **tx)
            .await?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_db_argument_names_a_sqlite_file_or_a_postgres_database() {
        assert_eq!(
            "oga.db".parse::<Location>().unwrap(),
            Location::Sqlite("oga.db".into())
        );
        assert_eq!(
            "sqlite:///var/lib/oga.db".parse::<Location>().unwrap(),
            Location::Sqlite("/var/lib/oga.db".into())
        );
        assert_eq!(
            "sqlite:oga.db".parse::<Location>().unwrap(),
            Location::Sqlite("oga.db".into())
        );
        let pg = "postgres://oga:secret@db:5432/oga"
            .parse::<Location>()
            .unwrap();
        assert_eq!(pg.backend(), Backend::Postgres);
        assert_eq!(pg.to_string(), "postgres://oga:***@db:5432/oga");
        assert!(matches!(
            pg.with_pool(4),
            Location::Postgres { pool: 4, .. }
        ));
        assert!("mysql://db/oga".parse::<Location>().is_err());
        assert!("sqlite:".parse::<Location>().is_err());
    }
}
