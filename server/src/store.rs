//! Storage of jobs, tasks, leases, artefacts and results in SQLite (DESIGN §12).
//!
//! WAL journal, `synchronous = FULL`, `busy_timeout` on every connection through the connect
//! options, and every write in a `BEGIN IMMEDIATE` transaction on a single-connection writer
//! pool; reads go through a separate pool. Every state transition is one guarded `UPDATE` whose
//! `WHERE` clause names the state it leaves (and, for lease operations, the lease token and
//! attempt), so a stale or repeated request changes nothing.

use oga_api::wire::{PreparedArtifact, TaskKind};
use oga_engine::search::SegmentSpec;
use sha2::{Digest, Sha256};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{Row, Sqlite, Transaction};
use std::path::Path;
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// Hex sha256 of a body: the name of an artefact.
pub fn content_hash(body: &[u8]) -> String {
    Sha256::digest(body)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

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
    #[error("invalid result: {0}")]
    InvalidResult(String),
    #[error(transparent)]
    Database(#[from] sqlx::Error),
    #[error(transparent)]
    Migration(#[from] sqlx::migrate::MigrateError),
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

/// A job row.
#[derive(Clone, Debug, PartialEq)]
pub struct JobRow {
    pub id: String,
    pub name: Option<String>,
    pub submitter: Option<String>,
    pub status: String,
    pub phase: String,
    pub priority: i64,
    pub search_case: String,
    pub spec_hash: String,
    pub prepared_hash: Option<String>,
    pub steps_total: i64,
    pub ref_mean_um: Option<f64>,
    pub oga_mean_um: Option<f64>,
    pub error: Option<String>,
    pub created_ms: i64,
    pub updated_ms: i64,
    pub started_ms: Option<i64>,
    pub finished_ms: Option<i64>,
}

const JOB_COLUMNS: &str =
    "id, name, submitter, status, phase, priority, search_case, spec_hash, prepared_hash, \
     steps_total, ref_mean_um, oga_mean_um, error, created_ms, updated_ms, started_ms, finished_ms";

fn job_row(r: &sqlx::sqlite::SqliteRow) -> JobRow {
    JobRow {
        id: r.get("id"),
        name: r.get("name"),
        submitter: r.get("submitter"),
        status: r.get("status"),
        phase: r.get("phase"),
        priority: r.get("priority"),
        search_case: r.get("search_case"),
        spec_hash: r.get("spec_hash"),
        prepared_hash: r.get("prepared_hash"),
        steps_total: r.get("steps_total"),
        ref_mean_um: r.get("ref_mean_um"),
        oga_mean_um: r.get("oga_mean_um"),
        error: r.get("error"),
        created_ms: r.get("created_ms"),
        updated_ms: r.get("updated_ms"),
        started_ms: r.get("started_ms"),
        finished_ms: r.get("finished_ms"),
    }
}

/// A task handed to a worker.
#[derive(Clone, Debug, PartialEq)]
pub struct Claimed {
    pub task_id: i64,
    pub job_id: String,
    pub kind: TaskKind,
    pub attempt: i64,
    pub token: String,
    pub expires_ms: i64,
    pub spec_hash: String,
    pub prepared_hash: Option<String>,
    pub segment: Option<SegmentSpec>,
    pub checkpoint_hash: Option<String>,
    pub segment_results: Vec<String>,
}

/// What the server knows of a lease's task.
#[derive(Clone, Debug)]
struct LeasedTask {
    id: i64,
    job_id: String,
    kind: String,
    job_status: String,
}

/// A new job to store.
pub struct NewJob<'a> {
    pub name: Option<&'a str>,
    pub submitter: Option<&'a str>,
    pub priority: i64,
    pub search_case: &'a str,
    /// Canonical JSON of the validated spec.
    pub spec_json: &'a str,
    pub idempotency_key: Option<&'a str>,
    /// Hash of the request body, for idempotency.
    pub body_hash: &'a str,
}

/// The artefacts of a finished job.
#[derive(Clone, Debug, PartialEq)]
pub struct ResultHashes {
    pub report: String,
    pub schedule: String,
    /// `None` for jobs finished before figures existed.
    pub figures: Option<String>,
}

/// A task row, as tests and pages see it.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskRow {
    pub id: i64,
    pub kind: String,
    pub state: String,
    pub attempt: i64,
    pub steps_done: i64,
    pub steps_total: i64,
    pub checkpoint_hash: Option<String>,
}

/// A worker row.
#[derive(Clone, Debug, PartialEq)]
pub struct WorkerRow {
    pub id: String,
    pub name: String,
    pub host: String,
    pub last_seen_ms: i64,
    pub current_task: Option<i64>,
}

/// The database.
#[derive(Clone, Debug)]
pub struct Store {
    writer: SqlitePool,
    reader: SqlitePool,
    pub policy: Policy,
}

impl Store {
    /// Opens (creating if needed) the database file and applies the migrations.
    pub async fn open(path: &Path, policy: Policy) -> Result<Store> {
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
        })
    }

    async fn write(&self) -> Result<Transaction<'static, Sqlite>> {
        Ok(self.writer.begin_with("BEGIN IMMEDIATE").await?)
    }

    /// Stores an artefact (idempotent by content) and returns its hash.
    async fn put_artifact(
        tx: &mut Transaction<'static, Sqlite>,
        media_type: &str,
        body: &[u8],
    ) -> Result<String> {
        let hash = content_hash(body);
        sqlx::query("INSERT OR IGNORE INTO artifacts (hash, media_type, size, body, created_ms) VALUES (?, ?, ?, ?, ?)")
            .bind(&hash)
            .bind(media_type)
            .bind(body.len() as i64)
            .bind(body)
            .bind(now_ms())
            .execute(&mut **tx)
            .await?;
        Ok(hash)
    }

    /// An artefact's media type and body.
    pub async fn artifact(&self, hash: &str) -> Result<Option<(String, Vec<u8>)>> {
        let row = sqlx::query("SELECT media_type, body FROM artifacts WHERE hash = ?")
            .bind(hash)
            .fetch_optional(&self.reader)
            .await?;
        Ok(row.map(|r| (r.get("media_type"), r.get("body"))))
    }

    /// Creates a job and its `prepare` task, or returns the job an idempotency key already made.
    /// Returns the job and whether it was created now.
    pub async fn submit(&self, job: NewJob<'_>) -> Result<(JobRow, bool)> {
        let mut tx = self.write().await?;
        if let Some(key) = job.idempotency_key {
            let existing = sqlx::query("SELECT id, body_hash FROM jobs WHERE idempotency_key = ?")
                .bind(key)
                .fetch_optional(&mut *tx)
                .await?;
            if let Some(r) = existing {
                let body_hash: String = r.get("body_hash");
                let id: String = r.get("id");
                tx.commit().await?;
                if body_hash != job.body_hash {
                    return Err(StoreError::IdempotencyConflict);
                }
                let row = self.job(&id).await?.ok_or(StoreError::NotFound)?;
                return Ok((row, false));
            }
        }
        let spec_hash =
            Self::put_artifact(&mut tx, "application/json", job.spec_json.as_bytes()).await?;
        let id = uuid::Uuid::new_v4().to_string();
        let now = now_ms();
        sqlx::query(
            "INSERT INTO jobs (id, name, submitter, status, phase, priority, search_case, spec_hash, idempotency_key, \
             body_hash, created_ms, updated_ms) VALUES (?, ?, ?, 'queued', 'prepare', ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(&id)
        .bind(job.name)
        .bind(job.submitter)
        .bind(job.priority)
        .bind(job.search_case)
        .bind(&spec_hash)
        .bind(job.idempotency_key)
        .bind(job.body_hash)
        .bind(now)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        sqlx::query("INSERT INTO tasks (job_id, kind, state, priority, max_failures) VALUES (?, 'prepare', 'queued', ?, ?)")
            .bind(&id)
            .bind(job.priority)
            .bind(self.policy.max_failures)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok((self.job(&id).await?.ok_or(StoreError::NotFound)?, true))
    }

    pub async fn job(&self, id: &str) -> Result<Option<JobRow>> {
        let row = sqlx::query(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?"))
            .bind(id)
            .fetch_optional(&self.reader)
            .await?;
        Ok(row.as_ref().map(job_row))
    }

    /// Jobs newest first, optionally of one status, after the cursor `(created_ms, id)`.
    pub async fn jobs(
        &self,
        status: Option<&str>,
        after: Option<(i64, String)>,
        limit: i64,
    ) -> Result<Vec<JobRow>> {
        let (c_ms, c_id) = after.unwrap_or((i64::MAX, String::new()));
        let rows = sqlx::query(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE (?1 IS NULL OR status = ?1) \
             AND (created_ms < ?2 OR (created_ms = ?2 AND id < ?3) OR ?3 = '') ORDER BY created_ms DESC, id DESC LIMIT ?4"
        ))
        .bind(status)
        .bind(c_ms)
        .bind(c_id)
        .bind(limit)
        .fetch_all(&self.reader)
        .await?;
        Ok(rows.iter().map(job_row).collect())
    }

    /// Search steps done and in all over a job's segment tasks.
    pub async fn progress(&self, job_id: &str) -> Result<(i64, i64)> {
        let r = sqlx::query(
            "SELECT COALESCE(SUM(CASE WHEN state = 'done' THEN steps_total ELSE steps_done END), 0) AS done, \
             COALESCE(SUM(steps_total), 0) AS total FROM tasks WHERE job_id = ? AND kind = 'segment'",
        )
        .bind(job_id)
        .fetch_one(&self.reader)
        .await?;
        Ok((r.get("done"), r.get("total")))
    }

    /// Cancels a job that is not finished; its queued and blocked tasks are cancelled at once,
    /// leased ones at their next heartbeat.
    pub async fn cancel(&self, id: &str) -> Result<bool> {
        let mut tx = self.write().await?;
        let now = now_ms();
        let changed = sqlx::query(
            "UPDATE jobs SET status = 'cancelled', updated_ms = ?, finished_ms = ? \
             WHERE id = ? AND status IN ('queued', 'running')",
        )
        .bind(now)
        .bind(now)
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        sqlx::query("UPDATE tasks SET state = 'cancelled', finished_ms = ? WHERE job_id = ? AND state IN ('queued', 'blocked')")
            .bind(now)
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(changed == 1)
    }

    /// Claims the most urgent queued task: one `UPDATE … WHERE id IN (SELECT … LIMIT 1) RETURNING`.
    pub async fn claim(&self, worker: &str, host: &str) -> Result<Option<Claimed>> {
        let mut tx = self.write().await?;
        let now = now_ms();
        let token = format!(
            "{}{}",
            uuid::Uuid::new_v4().simple(),
            uuid::Uuid::new_v4().simple()
        );
        let expires = now + self.policy.lease_ms;
        let row = sqlx::query(
            "UPDATE tasks SET state = 'leased', attempt = attempt + 1, lease_token = ?1, lease_expires_ms = ?2, \
             worker_id = ?3, started_ms = COALESCE(started_ms, ?4) \
             WHERE id IN (SELECT t.id FROM tasks t JOIN jobs j ON j.id = t.job_id \
                          WHERE t.state = 'queued' AND t.not_before_ms <= ?4 AND j.status IN ('queued', 'running') \
                          ORDER BY t.priority DESC, t.id LIMIT 1) \
             RETURNING id, job_id, kind, attempt, segment_json, checkpoint_hash",
        )
        .bind(&token)
        .bind(expires)
        .bind(worker)
        .bind(now)
        .fetch_optional(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO workers (id, name, host, last_seen_ms, current_task) VALUES (?1, ?1, ?2, ?3, ?4) \
             ON CONFLICT (id) DO UPDATE SET host = ?2, last_seen_ms = ?3, current_task = ?4",
        )
        .bind(worker)
        .bind(host)
        .bind(now)
        .bind(row.as_ref().map(|r| r.get::<i64, _>("id")))
        .execute(&mut *tx)
        .await?;
        let Some(row) = row else {
            tx.commit().await?;
            return Ok(None);
        };
        let task_id: i64 = row.get("id");
        let job_id: String = row.get("job_id");
        let attempt: i64 = row.get("attempt");
        sqlx::query("INSERT INTO leases (token, task_id, attempt, worker_id, state, claimed_ms) VALUES (?, ?, ?, ?, 'active', ?)")
            .bind(&token)
            .bind(task_id)
            .bind(attempt)
            .bind(worker)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE jobs SET status = 'running', started_ms = ?1, updated_ms = ?1 WHERE id = ?2 AND status = 'queued'")
            .bind(now)
            .bind(&job_id)
            .execute(&mut *tx)
            .await?;
        let job = sqlx::query("SELECT spec_hash, prepared_hash FROM jobs WHERE id = ?")
            .bind(&job_id)
            .fetch_one(&mut *tx)
            .await?;
        let kind = TaskKind::parse(row.get("kind")).expect("kinds are checked by the schema");
        let segment_results = if kind == TaskKind::Verify {
            sqlx::query(
                "SELECT result_hash FROM tasks WHERE job_id = ? AND kind = 'segment' ORDER BY id",
            )
            .bind(&job_id)
            .fetch_all(&mut *tx)
            .await?
            .iter()
            .map(|r| r.get("result_hash"))
            .collect()
        } else {
            Vec::new()
        };
        tx.commit().await?;
        let segment_json: Option<String> = row.get("segment_json");
        Ok(Some(Claimed {
            task_id,
            job_id,
            kind,
            attempt,
            token,
            expires_ms: expires,
            spec_hash: job.get("spec_hash"),
            prepared_hash: job.get("prepared_hash"),
            segment: segment_json.and_then(|s| serde_json::from_str(&s).ok()),
            checkpoint_hash: row.get("checkpoint_hash"),
            segment_results,
        }))
    }

    /// The task of a current lease, inside a write transaction.
    async fn current(
        tx: &mut Transaction<'static, Sqlite>,
        token: &str,
        attempt: i64,
    ) -> Result<LeasedTask> {
        let row = sqlx::query(
            "SELECT t.id, t.job_id, t.kind, j.status FROM tasks t JOIN jobs j ON j.id = t.job_id \
             WHERE t.lease_token = ? AND t.attempt = ? AND t.state = 'leased'",
        )
        .bind(token)
        .bind(attempt)
        .fetch_optional(&mut **tx)
        .await?
        .ok_or(StoreError::StaleLease)?;
        Ok(LeasedTask {
            id: row.get("id"),
            job_id: row.get("job_id"),
            kind: row.get("kind"),
            job_status: row.get("status"),
        })
    }

    async fn end_lease(
        tx: &mut Transaction<'static, Sqlite>,
        token: &str,
        state: &str,
    ) -> Result<()> {
        sqlx::query(
            "UPDATE leases SET state = ?, ended_ms = ? WHERE token = ? AND state = 'active'",
        )
        .bind(state)
        .bind(now_ms())
        .bind(token)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// Extends a current lease, records progress and the checkpoint. Returns the new expiry and
    /// whether the job was cancelled (then the task is cancelled and the lease ended).
    pub async fn heartbeat(
        &self,
        token: &str,
        attempt: i64,
        steps: (i64, i64),
        checkpoint: Option<&str>,
    ) -> Result<(i64, bool)> {
        let mut tx = self.write().await?;
        let task = Self::current(&mut tx, token, attempt).await?;
        let now = now_ms();
        if task.job_status == "cancelled" {
            sqlx::query("UPDATE tasks SET state = 'cancelled', lease_token = NULL, finished_ms = ? WHERE id = ? AND lease_token = ? AND state = 'leased'")
                .bind(now)
                .bind(task.id)
                .bind(token)
                .execute(&mut *tx)
                .await?;
            Self::end_lease(&mut tx, token, "cancelled").await?;
            tx.commit().await?;
            return Ok((now, true));
        }
        let checkpoint_hash = match checkpoint {
            Some(c) => Some(Self::put_artifact(&mut tx, "application/json", c.as_bytes()).await?),
            None => None,
        };
        let expires = now + self.policy.lease_ms;
        sqlx::query(
            "UPDATE tasks SET lease_expires_ms = ?, steps_done = ?, steps_total = ?, \
             checkpoint_hash = COALESCE(?, checkpoint_hash) WHERE id = ? AND lease_token = ? AND attempt = ? AND state = 'leased'",
        )
        .bind(expires)
        .bind(steps.0)
        .bind(steps.1)
        .bind(checkpoint_hash)
        .bind(task.id)
        .bind(token)
        .bind(attempt)
        .execute(&mut *tx)
        .await?;
        sqlx::query("UPDATE workers SET last_seen_ms = ? WHERE current_task = ?")
            .bind(now)
            .bind(task.id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok((expires, false))
    }

    /// Accepts the result of a current lease and moves the job on.
    pub async fn complete(&self, token: &str, attempt: i64, result: &str) -> Result<()> {
        let mut tx = self.write().await?;
        let task = Self::current(&mut tx, token, attempt).await?;
        let now = now_ms();
        let hash = Self::put_artifact(&mut tx, "application/json", result.as_bytes()).await?;
        sqlx::query(
            "UPDATE tasks SET state = 'done', result_hash = ?, lease_token = NULL, finished_ms = ?, \
             completions = completions + 1, steps_done = steps_total WHERE id = ? AND lease_token = ? AND attempt = ? AND state = 'leased'",
        )
        .bind(&hash)
        .bind(now)
        .bind(task.id)
        .bind(token)
        .bind(attempt)
        .execute(&mut *tx)
        .await?;
        Self::end_lease(&mut tx, token, "completed").await?;
        sqlx::query("UPDATE workers SET current_task = NULL WHERE current_task = ?")
            .bind(task.id)
            .execute(&mut *tx)
            .await?;
        match task.kind.as_str() {
            "prepare" => {
                let prepared: PreparedArtifact = serde_json::from_str(result)
                    .map_err(|e| StoreError::InvalidResult(e.to_string()))?;
                let steps: i64 = prepared
                    .segments
                    .iter()
                    .map(|s| (s.end - s.origin()) as i64)
                    .sum();
                for s in &prepared.segments {
                    sqlx::query(
                        "INSERT INTO tasks (job_id, kind, state, priority, segment_json, max_failures, steps_total) \
                         SELECT id, 'segment', 'queued', priority, ?, ?, ? FROM jobs WHERE id = ?",
                    )
                    .bind(serde_json::to_string(s).expect("segment specs serialise"))
                    .bind(self.policy.max_failures)
                    .bind((s.end - s.origin()) as i64)
                    .bind(&task.job_id)
                    .execute(&mut *tx)
                    .await?;
                }
                sqlx::query(
                    "INSERT INTO tasks (job_id, kind, state, priority, max_failures) SELECT id, 'verify', 'blocked', priority, ? FROM jobs WHERE id = ?",
                )
                .bind(self.policy.max_failures)
                .bind(&task.job_id)
                .execute(&mut *tx)
                .await?;
                sqlx::query(
                    "UPDATE jobs SET phase = 'search', prepared_hash = ?, steps_total = ?, ref_mean_um = ?, updated_ms = ? \
                     WHERE id = ? AND phase = 'prepare'",
                )
                .bind(&hash)
                .bind(steps)
                .bind(prepared.ref_mean_abs_um)
                .bind(now)
                .bind(&task.job_id)
                .execute(&mut *tx)
                .await?;
                self.unblock_verify(&mut tx, &task.job_id, now).await?;
            }
            "segment" => self.unblock_verify(&mut tx, &task.job_id, now).await?,
            _ => {
                let verified: oga_api::wire::VerifyArtifact = serde_json::from_str(result)
                    .map_err(|e| StoreError::InvalidResult(e.to_string()))?;
                let report = serde_json::to_string(&verified.report).expect("reports serialise");
                let report_hash =
                    Self::put_artifact(&mut tx, "application/json", report.as_bytes()).await?;
                let schedule =
                    serde_json::to_string(&verified.schedule).expect("schedules serialise");
                let schedule_hash =
                    Self::put_artifact(&mut tx, "application/json", schedule.as_bytes()).await?;
                let figures_hash = match &verified.figures {
                    Some(f) => {
                        let body = serde_json::to_string(f).expect("figures serialise");
                        Some(
                            Self::put_artifact(&mut tx, "application/json", body.as_bytes())
                                .await?,
                        )
                    }
                    None => None,
                };
                sqlx::query("INSERT INTO results (job_id, report_hash, schedule_hash, figures_hash, created_ms) VALUES (?, ?, ?, ?, ?)")
                    .bind(&task.job_id)
                    .bind(&report_hash)
                    .bind(&schedule_hash)
                    .bind(&figures_hash)
                    .bind(now)
                    .execute(&mut *tx)
                    .await?;
                let metric = |a: &str| {
                    verified
                        .report
                        .get(a)
                        .and_then(|v| v.get("mean_abs_um"))
                        .and_then(|v| v.as_f64())
                };
                sqlx::query(
                    "UPDATE jobs SET status = 'done', phase = 'finished', oga_mean_um = ?1, ref_mean_um = COALESCE(?2, ref_mean_um), \
                     updated_ms = ?3, finished_ms = ?3 WHERE id = ?4 AND status = 'running'",
                )
                .bind(metric("oga"))
                .bind(metric("ref"))
                .bind(now)
                .bind(&task.job_id)
                .execute(&mut *tx)
                .await?;
            }
        }
        tx.commit().await?;
        Ok(())
    }

    /// Queues the verify task once every segment of the job is done.
    async fn unblock_verify(
        &self,
        tx: &mut Transaction<'static, Sqlite>,
        job_id: &str,
        now: i64,
    ) -> Result<()> {
        let changed = sqlx::query(
            "UPDATE tasks SET state = 'queued' WHERE job_id = ?1 AND kind = 'verify' AND state = 'blocked' \
             AND NOT EXISTS (SELECT 1 FROM tasks WHERE job_id = ?1 AND kind = 'segment' AND state != 'done')",
        )
        .bind(job_id)
        .execute(&mut **tx)
        .await?
        .rows_affected();
        if changed > 0 {
            sqlx::query("UPDATE jobs SET phase = 'verify', updated_ms = ? WHERE id = ? AND phase = 'search'")
                .bind(now)
                .bind(job_id)
                .execute(&mut **tx)
                .await?;
        }
        Ok(())
    }

    /// Records a failure of a current lease: the task goes back to the queue after a backoff, or
    /// fails with its job when it may not be retried or has failed too often.
    pub async fn fail(
        &self,
        token: &str,
        attempt: i64,
        error: &str,
        retryable: bool,
    ) -> Result<()> {
        let mut tx = self.write().await?;
        let task = Self::current(&mut tx, token, attempt).await?;
        Self::end_lease(&mut tx, token, "failed").await?;
        self.record_failure(&mut tx, task.id, Some(token), error, retryable)
            .await?;
        tx.commit().await?;
        Ok(())
    }

    async fn record_failure(
        &self,
        tx: &mut Transaction<'static, Sqlite>,
        task_id: i64,
        token: Option<&str>,
        error: &str,
        retryable: bool,
    ) -> Result<()> {
        let now = now_ms();
        let row = sqlx::query(
            "UPDATE tasks SET failures = failures + 1, error = ?1, lease_token = NULL, worker_id = NULL, \
             state = CASE WHEN ?2 AND failures + 1 < max_failures THEN 'queued' ELSE 'failed' END, \
             not_before_ms = ?3 + ?4 * (1 << MIN(failures, 16)), \
             finished_ms = CASE WHEN ?2 AND failures + 1 < max_failures THEN NULL ELSE ?3 END \
             WHERE id = ?5 AND state = 'leased' AND (?6 IS NULL OR lease_token = ?6) RETURNING state, job_id",
        )
        .bind(error)
        .bind(retryable)
        .bind(now)
        .bind(self.policy.backoff_ms)
        .bind(task_id)
        .bind(token)
        .fetch_optional(&mut **tx)
        .await?;
        if let Some(r) = row {
            let state: String = r.get("state");
            if state == "failed" {
                let job_id: String = r.get("job_id");
                sqlx::query(
                    "UPDATE jobs SET status = 'failed', error = ?1, updated_ms = ?2, finished_ms = ?2 WHERE id = ?3 AND status IN ('queued', 'running')",
                )
                .bind(format!("task {task_id} failed: {error}"))
                .bind(now)
                .bind(&job_id)
                .execute(&mut **tx)
                .await?;
                sqlx::query("UPDATE tasks SET state = 'cancelled' WHERE job_id = ? AND state IN ('queued', 'blocked')")
                    .bind(&job_id)
                    .execute(&mut **tx)
                    .await?;
            }
        }
        Ok(())
    }

    /// Gives a current lease's task back to the queue without counting a failure, keeping the
    /// checkpoint (a worker shutting down).
    pub async fn release(&self, token: &str, attempt: i64, checkpoint: Option<&str>) -> Result<()> {
        let mut tx = self.write().await?;
        let task = Self::current(&mut tx, token, attempt).await?;
        let checkpoint_hash = match checkpoint {
            Some(c) => Some(Self::put_artifact(&mut tx, "application/json", c.as_bytes()).await?),
            None => None,
        };
        sqlx::query(
            "UPDATE tasks SET state = 'queued', lease_token = NULL, worker_id = NULL, checkpoint_hash = COALESCE(?, checkpoint_hash) \
             WHERE id = ? AND lease_token = ? AND state = 'leased'",
        )
        .bind(checkpoint_hash)
        .bind(task.id)
        .bind(token)
        .execute(&mut *tx)
        .await?;
        Self::end_lease(&mut tx, token, "released").await?;
        tx.commit().await?;
        Ok(())
    }

    /// Returns every expired lease's task to the queue with its last checkpoint (or fails it
    /// after too many failures). Returns how many leases expired.
    pub async fn reap(&self) -> Result<usize> {
        let mut tx = self.write().await?;
        let now = now_ms();
        let expired = sqlx::query(
            "SELECT id, lease_token FROM tasks WHERE state = 'leased' AND lease_expires_ms < ?",
        )
        .bind(now)
        .fetch_all(&mut *tx)
        .await?;
        for r in &expired {
            let token: String = r.get("lease_token");
            Self::end_lease(&mut tx, &token, "expired").await?;
            self.record_failure(&mut tx, r.get("id"), Some(&token), "lease expired", true)
                .await?;
        }
        // A leased task of a cancelled job whose worker vanished.
        sqlx::query(
            "UPDATE tasks SET state = 'cancelled', lease_token = NULL WHERE state = 'queued' AND job_id IN (SELECT id FROM jobs WHERE status = 'cancelled')",
        )
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(expired.len())
    }

    /// The artefact hashes of a finished job's report and schedule.
    pub async fn result(&self, job_id: &str) -> Result<Option<(String, String)>> {
        Ok(self
            .result_hashes(job_id)
            .await?
            .map(|r| (r.report, r.schedule)))
    }

    /// The artefact hashes of a finished job's result, figures included.
    pub async fn result_hashes(&self, job_id: &str) -> Result<Option<ResultHashes>> {
        let row = sqlx::query(
            "SELECT report_hash, schedule_hash, figures_hash FROM results WHERE job_id = ?",
        )
        .bind(job_id)
        .fetch_optional(&self.reader)
        .await?;
        Ok(row.map(|r| ResultHashes {
            report: r.get("report_hash"),
            schedule: r.get("schedule_hash"),
            figures: r.get("figures_hash"),
        }))
    }

    /// The latest task errors, newest first: `(job id, task kind, error, when ms)`.
    pub async fn recent_failures(&self, limit: i64) -> Result<Vec<(String, String, String, i64)>> {
        let rows = sqlx::query(
            "SELECT job_id, kind, error, COALESCE(finished_ms, not_before_ms, started_ms, 0) AS at_ms \
             FROM tasks WHERE error IS NOT NULL ORDER BY at_ms DESC, id DESC LIMIT ?",
        )
        .bind(limit)
        .fetch_all(&self.reader)
        .await?;
        Ok(rows
            .iter()
            .map(|r| {
                (
                    r.get("job_id"),
                    r.get("kind"),
                    r.get("error"),
                    r.get("at_ms"),
                )
            })
            .collect())
    }

    /// What a task is: `(job id, kind)`.
    pub async fn task_of(&self, task_id: i64) -> Result<Option<(String, String)>> {
        let row = sqlx::query("SELECT job_id, kind FROM tasks WHERE id = ?")
            .bind(task_id)
            .fetch_optional(&self.reader)
            .await?;
        Ok(row.map(|r| (r.get("job_id"), r.get("kind"))))
    }

    /// Task counts per (kind, state), for metrics and tests.
    pub async fn task_counts(&self, job_id: Option<&str>) -> Result<Vec<(String, String, i64)>> {
        let rows = sqlx::query(
            "SELECT kind, state, COUNT(*) AS n FROM tasks WHERE (?1 IS NULL OR job_id = ?1) GROUP BY kind, state ORDER BY kind, state",
        )
        .bind(job_id)
        .fetch_all(&self.reader)
        .await?;
        Ok(rows
            .iter()
            .map(|r| (r.get("kind"), r.get("state"), r.get("n")))
            .collect())
    }

    /// Accepted results per task of a job (each must be 1 once done).
    pub async fn completions(&self, job_id: &str) -> Result<Vec<(String, i64)>> {
        let rows = sqlx::query("SELECT kind, completions FROM tasks WHERE job_id = ? ORDER BY id")
            .bind(job_id)
            .fetch_all(&self.reader)
            .await?;
        Ok(rows
            .iter()
            .map(|r| (r.get("kind"), r.get("completions")))
            .collect())
    }

    /// The kind of the task a current lease holds, if it is current.
    pub async fn lease_kind(&self, token: &str, attempt: i64) -> Result<Option<TaskKind>> {
        let kind: Option<String> = sqlx::query_scalar(
            "SELECT kind FROM tasks WHERE lease_token = ? AND attempt = ? AND state = 'leased'",
        )
        .bind(token)
        .bind(attempt)
        .fetch_optional(&self.reader)
        .await?;
        Ok(kind.as_deref().and_then(TaskKind::parse))
    }

    /// A job's tasks in creation order.
    pub async fn tasks(&self, job_id: &str) -> Result<Vec<TaskRow>> {
        let rows = sqlx::query(
            "SELECT id, kind, state, attempt, steps_done, steps_total, checkpoint_hash FROM tasks \
             WHERE job_id = ? ORDER BY id",
        )
        .bind(job_id)
        .fetch_all(&self.reader)
        .await?;
        Ok(rows
            .iter()
            .map(|r| TaskRow {
                id: r.get("id"),
                kind: r.get("kind"),
                state: r.get("state"),
                attempt: r.get("attempt"),
                steps_done: r.get("steps_done"),
                steps_total: r.get("steps_total"),
                checkpoint_hash: r.get("checkpoint_hash"),
            })
            .collect())
    }

    /// Job counts per status.
    pub async fn job_counts(&self) -> Result<Vec<(String, i64)>> {
        let rows =
            sqlx::query("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status ORDER BY status")
                .fetch_all(&self.reader)
                .await?;
        Ok(rows.iter().map(|r| (r.get("status"), r.get("n"))).collect())
    }

    /// Active leases and (count, total seconds) of finished tasks per kind.
    pub async fn lease_and_duration_stats(&self) -> Result<(i64, Vec<(String, i64, f64)>)> {
        let active: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM tasks WHERE state = 'leased'")
            .fetch_one(&self.reader)
            .await?;
        let rows = sqlx::query(
            "SELECT kind, COUNT(*) AS n, COALESCE(SUM(finished_ms - started_ms), 0) / 1000.0 AS secs FROM tasks \
             WHERE state = 'done' AND started_ms IS NOT NULL GROUP BY kind ORDER BY kind",
        )
        .fetch_all(&self.reader)
        .await?;
        Ok((
            active,
            rows.iter()
                .map(|r| (r.get("kind"), r.get("n"), r.get("secs")))
                .collect(),
        ))
    }

    /// Workers seen, most recent first.
    pub async fn workers(&self) -> Result<Vec<WorkerRow>> {
        let rows = sqlx::query("SELECT id, name, host, last_seen_ms, current_task FROM workers ORDER BY last_seen_ms DESC")
            .fetch_all(&self.reader)
            .await?;
        Ok(rows
            .iter()
            .map(|r| WorkerRow {
                id: r.get("id"),
                name: r.get("name"),
                host: r.get("host"),
                last_seen_ms: r.get("last_seen_ms"),
                current_task: r.get("current_task"),
            })
            .collect())
    }
}
