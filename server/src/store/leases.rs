//! The lease ledger: claim, heartbeat, complete, fail, release, and the reaper. Every operation
//! after the claim names the lease token and attempt; [`Store::current`] finds the task only
//! while that lease is the current one (`WHERE lease_token = ? AND attempt = ? AND state =
//! 'leased'`), so a stale request changes nothing.

use super::rows::{Claimed, LeasedTask};
use super::{Backend, Result, Store, StoreError};
use oga_api::wire::{JobStatus, TaskKind};
use oga_engine::search::Member;
use sqlx::{Any, Transaction};

/// `id, job_id, kind, attempt, segment_json, member, checkpoint_hash, calibration_start` of a
/// claimed task.
type ClaimedRow = (
    i64,
    String,
    String,
    i64,
    Option<String>,
    Option<String>,
    Option<String>,
    Option<i64>,
);

impl Store {
    /// Claims the most urgent queued task: one `UPDATE … WHERE id = (SELECT … LIMIT 1) RETURNING`.
    pub async fn claim(&self, worker: &str, host: &str) -> Result<Option<Claimed>> {
        self.claim_keyed(worker, host, None).await
    }

    /// [`Store::claim`] under a claim key. A claim whose key (and worker) names a lease that is
    /// still current is answered with that lease again, extended, rather than a second one: the
    /// worker sent it again because it never got the first answer.
    pub async fn claim_keyed(
        &self,
        worker: &str,
        host: &str,
        key: Option<&str>,
    ) -> Result<Option<Claimed>> {
        self.retrying(|| async {
        let mut tx = self.write().await?;
        let now = self.now_ms();
        let expires = now + self.policy.lease_ms;
        let granted = match key {
            Some(key) => Self::granted_before(&mut tx, worker, key, expires).await?,
            None => None,
        };
        let (row, token) = match granted {
            Some((row, token)) => (Some(row), token),
            None => {
                let token = format!(
                    "{}{}",
                    uuid::Uuid::new_v4().simple(),
                    uuid::Uuid::new_v4().simple()
                );
                let row = Self::lease_next(&mut tx, worker, &token, expires, now).await?;
                if let Some(r) = &row {
                    sqlx::query(
                        "INSERT INTO leases (token, task_id, attempt, worker_id, state, claimed_ms, claim_key) \
                         VALUES ($1, $2, $3, $4, 'active', $5, $6)",
                    )
                    .bind(&token)
                    .bind(r.0)
                    .bind(r.3)
                    .bind(worker)
                    .bind(now)
                    .bind(key)
                    .execute(&mut *tx)
                    .await?;
                }
                (row, token)
            }
        };
        sqlx::query(
            "INSERT INTO workers (id, name, host, last_seen_ms, current_task) VALUES ($1, $1, $2, $3, $4) \
             ON CONFLICT (id) DO UPDATE SET host = $2, last_seen_ms = $3, current_task = $4",
        )
        .bind(worker)
        .bind(host)
        .bind(now)
        .bind(row.as_ref().map(|r| r.0))
        .execute(&mut *tx)
        .await?;
        let Some((
            task_id,
            job_id,
            kind,
            attempt,
            segment_json,
            member,
            checkpoint_hash,
            calibration_start,
        )) = row
        else {
            tx.commit().await?;
            return Ok(None);
        };
        let kind = TaskKind::try_from(kind).map_err(|e| StoreError::Corrupt(e.to_string()))?;
        sqlx::query("UPDATE jobs SET status = 'running', started_ms = $1, updated_ms = $1 WHERE id = $2 AND status = 'queued'")
            .bind(now)
            .bind(&job_id)
            .execute(&mut *tx)
            .await?;
        let (spec_hash, prepared_hash): (String, Option<String>) =
            sqlx::query_as("SELECT spec_hash, prepared_hash FROM jobs WHERE id = $1")
                .bind(&job_id)
                .fetch_one(&mut *tx)
                .await?;
        let segment_results = match kind {
            TaskKind::Verify | TaskKind::Robustness => sqlx::query_scalar(
                "SELECT result_hash FROM tasks WHERE job_id = $1 AND kind = 'segment' ORDER BY id",
            )
            .bind(&job_id)
            .fetch_all(&mut *tx)
            .await?,
            TaskKind::Calibrate
            | TaskKind::Prepare
            | TaskKind::Prepass
            | TaskKind::Reference
            | TaskKind::Segment => Vec::new(),
        };
        let calibration_results = match kind {
            TaskKind::Prepare => sqlx::query_scalar(
                "SELECT result_hash FROM tasks WHERE job_id = $1 AND kind = 'calibrate' \
                 ORDER BY calibration_start",
            )
            .bind(&job_id)
            .fetch_all(&mut *tx)
            .await?,
            _ => Vec::new(),
        };
        let calibration_start = calibration_start
            .map(|i| {
                usize::try_from(i).map_err(|_| {
                    StoreError::Corrupt(format!("calibration start {i} of task {task_id}"))
                })
            })
            .transpose()?;
        let (reference_result, robustness_task) = match kind {
            TaskKind::Verify => (
                sqlx::query_scalar(
                    "SELECT result_hash FROM tasks WHERE job_id = $1 AND kind = 'reference'",
                )
                .bind(&job_id)
                .fetch_optional(&mut *tx)
                .await?
                .flatten(),
                sqlx::query_scalar::<_, i64>(
                    "SELECT COUNT(*) FROM tasks WHERE job_id = $1 AND kind = 'robustness'",
                )
                .bind(&job_id)
                .fetch_one(&mut *tx)
                .await?
                    > 0,
            ),
            _ => (None, false),
        };
        // Parsed before the commit: a task that cannot be handed out is not leased (a claim sent
        // again under its key would otherwise get the same broken lease back, forever).
        let segment = segment_json
            .map(|s| serde_json::from_str(&s))
            .transpose()
            .map_err(|e| StoreError::Corrupt(format!("segment of task {task_id}: {e}")))?;
        let member = member
            .map(|m| {
                Member::from_name(&m)
                    .ok_or_else(|| StoreError::Corrupt(format!("member {m:?} of task {task_id}")))
            })
            .transpose()?;
        tx.commit().await?;
        Ok(Some(Claimed {
            task_id,
            job_id,
            kind,
            attempt,
            token,
            expires_ms: expires,
            spec_hash,
            prepared_hash,
            segment,
            member,
            checkpoint_hash,
            segment_results,
            reference_result,
            robustness_task,
            calibration_start,
            calibration_results,
        }))
        })
        .await
    }

    /// Leases the most urgent claimable task to `worker` under `token`.
    async fn lease_next(
        tx: &mut Transaction<'static, Any>,
        worker: &str,
        token: &str,
        expires: i64,
        now: i64,
    ) -> Result<Option<ClaimedRow>> {
        // `id = (…)`, not `id IN (…)`: PostgreSQL may run an `IN` subquery again for each row it
        // scans, and with `SKIP LOCKED` every run locks another task; a scalar subquery runs once.
        let lock = Backend::of(tx).claim_lock();
        Ok(sqlx::query_as(&format!(
            "UPDATE tasks SET state = 'leased', attempt = attempt + 1, lease_token = $1, lease_expires_ms = $2, \
             worker_id = $3, started_ms = COALESCE(started_ms, $4), remaining_s = NULL, remaining_ms = NULL \
             WHERE state = 'queued' AND id = (SELECT t.id FROM tasks t JOIN jobs j ON j.id = t.job_id \
                          WHERE t.state = 'queued' AND t.not_before_ms <= $4 AND j.status IN ('queued', 'running') \
                          ORDER BY t.priority DESC, t.id LIMIT 1{lock}) \
             RETURNING id, job_id, kind, attempt, segment_json, member, checkpoint_hash, calibration_start",
        ))
        .bind(token)
        .bind(expires)
        .bind(worker)
        .bind(now)
        .fetch_optional(&mut **tx)
        .await?)
    }

    /// The lease an earlier claim of `worker` under `key` granted, if it is still current,
    /// extended to `expires`; with its token.
    async fn granted_before(
        tx: &mut Transaction<'static, Any>,
        worker: &str,
        key: &str,
        expires: i64,
    ) -> Result<Option<(ClaimedRow, String)>> {
        let token: Option<String> = sqlx::query_scalar(
            "SELECT l.token FROM leases l JOIN tasks t ON t.id = l.task_id AND t.lease_token = l.token \
             JOIN jobs j ON j.id = t.job_id \
             WHERE l.worker_id = $1 AND l.claim_key = $2 AND l.state = 'active' AND t.state = 'leased' \
             AND j.status IN ('queued', 'running')",
        )
        .bind(worker)
        .bind(key)
        .fetch_optional(&mut **tx)
        .await?;
        let Some(token) = token else {
            return Ok(None);
        };
        let row: ClaimedRow = sqlx::query_as(
            "UPDATE tasks SET lease_expires_ms = CASE WHEN lease_expires_ms > $1 THEN lease_expires_ms ELSE $1 END \
             WHERE lease_token = $2 AND state = 'leased' \
             RETURNING id, job_id, kind, attempt, segment_json, member, checkpoint_hash, calibration_start",
        )
        .bind(expires)
        .bind(&token)
        .fetch_one(&mut **tx)
        .await?;
        Ok(Some((row, token)))
    }

    /// The task of a current lease, inside a write transaction.
    pub(super) async fn current(
        tx: &mut Transaction<'static, Any>,
        token: &str,
        attempt: i64,
    ) -> Result<LeasedTask> {
        sqlx::query_as(
            "SELECT t.id, t.job_id, t.kind, j.status AS job_status, t.segment_json, t.member, t.checkpoint_hash, \
             t.calibration_start FROM tasks t JOIN jobs j ON j.id = t.job_id \
             WHERE t.lease_token = $1 AND t.attempt = $2 AND t.state = 'leased'",
        )
        .bind(token)
        .bind(attempt)
        .fetch_optional(&mut **tx)
        .await?
        .ok_or(StoreError::StaleLease)
    }

    /// [`Store::current`] with the job's row locked first ([`Store::lock_job`]), for a
    /// transition that moves the job on: the lease is read again under the lock, as the job's
    /// last transition left it.
    pub(super) async fn current_locked(
        tx: &mut Transaction<'static, Any>,
        token: &str,
        attempt: i64,
    ) -> Result<LeasedTask> {
        let task = Self::current(tx, token, attempt).await?;
        if Backend::of(tx) == Backend::Sqlite {
            return Ok(task);
        }
        Self::lock_job(tx, &task.job_id).await?;
        Self::current(tx, token, attempt).await
    }

    /// The kind of the task a current lease holds, if it is current.
    pub async fn lease_kind(&self, token: &str, attempt: i64) -> Result<Option<TaskKind>> {
        let kind: Option<String> = sqlx::query_scalar(
            "SELECT kind FROM tasks WHERE lease_token = $1 AND attempt = $2 AND state = 'leased'",
        )
        .bind(token)
        .bind(attempt)
        .fetch_optional(&self.reader)
        .await?;
        kind.map(TaskKind::try_from)
            .transpose()
            .map_err(|e| StoreError::Corrupt(e.to_string()))
    }

    /// What the server knows of a current lease's task ([`crate::checks::TaskContext`]), read
    /// without the write lock; `None` when the lease is not current.
    pub async fn task_context(
        &self,
        token: &str,
        attempt: i64,
    ) -> Result<Option<crate::checks::TaskContext>> {
        let row: Option<(String, Vec<u8>, Option<Vec<u8>>)> = sqlx::query_as(
            "SELECT t.kind, s.body, p.body FROM tasks t JOIN jobs j ON j.id = t.job_id \
             JOIN artifacts s ON s.hash = j.spec_hash LEFT JOIN artifacts p ON p.hash = j.prepared_hash \
             WHERE t.lease_token = $1 AND t.attempt = $2 AND t.state = 'leased'",
        )
        .bind(token)
        .bind(attempt)
        .fetch_optional(&self.reader)
        .await?;
        let Some((kind, spec, prepared)) = row else {
            return Ok(None);
        };
        let text = |body: Vec<u8>| {
            String::from_utf8(body).map_err(|e| StoreError::Corrupt(format!("artefact: {e}")))
        };
        Ok(Some(crate::checks::TaskContext {
            kind: TaskKind::try_from(kind).map_err(|e| StoreError::Corrupt(e.to_string()))?,
            spec: text(spec)?,
            prepared: prepared.map(text).transpose()?,
        }))
    }

    pub(super) async fn end_lease(
        tx: &mut Transaction<'static, Any>,
        token: &str,
        state: &str,
        now: i64,
    ) -> Result<()> {
        sqlx::query(
            "UPDATE leases SET state = $1, ended_ms = $2 WHERE token = $3 AND state = 'active'",
        )
        .bind(state)
        .bind(now)
        .bind(token)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// The worker that held `task_id` holds nothing now.
    pub(super) async fn free_worker(
        tx: &mut Transaction<'static, Any>,
        task_id: i64,
    ) -> Result<()> {
        sqlx::query("UPDATE workers SET current_task = NULL WHERE current_task = $1")
            .bind(task_id)
            .execute(&mut **tx)
            .await?;
        Ok(())
    }

    /// Extends a current lease, records progress (unless `steps.1` is 0: the worker does not know
    /// it yet), the worker's remaining seconds (`None`: it has no estimate now) and the
    /// checkpoint (deleting the one it supersedes). Returns the new expiry and whether the worker
    /// must stop: the job was cancelled or has failed (then the task is cancelled and the lease
    /// ended).
    pub async fn heartbeat(
        &self,
        token: &str,
        attempt: i64,
        steps: (i64, i64),
        remaining_s: Option<f64>,
        checkpoint: Option<&str>,
    ) -> Result<(i64, bool)> {
        self.retrying(|| async {
        let mut tx = self.write().await?;
        let task = Self::current(&mut tx, token, attempt).await?;
        let now = self.now_ms();
        if matches!(task.job_status, JobStatus::Cancelled | JobStatus::Failed) {
            sqlx::query("UPDATE tasks SET state = 'cancelled', lease_token = NULL, finished_ms = $1 WHERE id = $2 AND lease_token = $3 AND state = 'leased'")
                .bind(now)
                .bind(task.id)
                .bind(token)
                .execute(&mut *tx)
                .await?;
            Self::end_lease(&mut tx, token, "cancelled", now).await?;
            Self::free_worker(&mut tx, task.id).await?;
            tx.commit().await?;
            return Ok((now, true));
        }
        let checkpoint_hash = match checkpoint {
            Some(c) => {
                Some(Self::put_artifact(&mut tx, "application/json", c.as_bytes(), now).await?)
            }
            None => None,
        };
        let expires = now + self.policy.lease_ms;
        sqlx::query(
            "UPDATE tasks SET lease_expires_ms = $1, \
             steps_done = CASE WHEN $2 > 0 THEN $3 ELSE steps_done END, \
             steps_total = CASE WHEN $4 > 0 THEN $5 ELSE steps_total END, \
             checkpoint_hash = COALESCE($6, checkpoint_hash), \
             remaining_s = CASE WHEN $10 >= 0 THEN $10 ELSE NULL END, \
             remaining_ms = CASE WHEN $10 >= 0 THEN $11 ELSE NULL END \
             WHERE id = $7 AND lease_token = $8 AND attempt = $9 AND state = 'leased'",
        )
        .bind(expires)
        // `steps_total = 0`: the worker does not know its progress yet (it is still loading a
        // checkpoint, say), so the progress stored stands.
        .bind(steps.1)
        .bind(steps.0)
        .bind(steps.1)
        .bind(steps.1)
        .bind(&checkpoint_hash)
        .bind(task.id)
        .bind(token)
        .bind(attempt)
        // Always a number (−1: no estimate), never a NULL: PostgreSQL keeps the type a prepared
        // statement's parameter was first bound with, and a NULL `f64` then refused the
        // numbers after it ("incorrect binary data format in bind parameter 10").
        .bind(remaining_s.unwrap_or(-1.0))
        .bind(now)
        .execute(&mut *tx)
        .await?;
        if let (Some(old), Some(new)) = (&task.checkpoint_hash, &checkpoint_hash) {
            if old != new {
                Self::drop_artifact_if_unused(&mut tx, old).await?;
            }
        }
        sqlx::query("UPDATE workers SET last_seen_ms = $1 WHERE current_task = $2")
            .bind(now)
            .bind(task.id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok((expires, false))
        })
        .await
    }

    /// Accepts the result of a current lease, once it fits the job's plan, and moves the job on.
    pub async fn complete(&self, token: &str, attempt: i64, result: &str) -> Result<()> {
        self.retrying(|| async {
        let mut tx = self.write().await?;
        let task = Self::current_locked(&mut tx, token, attempt).await?;
        let now = self.now_ms();
        let checked = self.check_result(&mut tx, &task, result).await?;
        let hash = Self::put_artifact(&mut tx, "application/json", result.as_bytes(), now).await?;
        sqlx::query(
            "UPDATE tasks SET state = 'done', result_hash = $1, lease_token = NULL, finished_ms = $2, checkpoint_hash = NULL, \
             completions = completions + 1, steps_done = steps_total WHERE id = $3 AND lease_token = $4 AND attempt = $5 AND state = 'leased'",
        )
        .bind(&hash)
        .bind(now)
        .bind(task.id)
        .bind(token)
        .bind(attempt)
        .execute(&mut *tx)
        .await?;
        if let Some(old) = &task.checkpoint_hash {
            Self::drop_artifact_if_unused(&mut tx, old).await?;
        }
        Self::end_lease(&mut tx, token, "completed", now).await?;
        Self::free_worker(&mut tx, task.id).await?;
        self.file_result(&mut tx, &task, checked, &hash, now)
            .await?;
        tx.commit().await?;
        Ok(())
        })
        .await
    }

    /// Queues the verify task (and the robustness task, when the job has one) once every segment
    /// of the job and its reference task are done.
    pub(super) async fn unblock_verify(
        tx: &mut Transaction<'static, Any>,
        job_id: &str,
        now: i64,
    ) -> Result<()> {
        let changed = sqlx::query(
            "UPDATE tasks SET state = 'queued' WHERE job_id = $1 AND kind IN ('verify', 'robustness') AND state = 'blocked' \
             AND NOT EXISTS (SELECT 1 FROM tasks WHERE job_id = $1 AND kind IN ('segment', 'reference') AND state != 'done')",
        )
        .bind(job_id)
        .execute(&mut **tx)
        .await?
        .rows_affected();
        if changed > 0 {
            sqlx::query("UPDATE jobs SET phase = 'verify', updated_ms = $1 WHERE id = $2 AND phase = 'search'")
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
        self.retrying(|| async {
            let mut tx = self.write().await?;
            let task = Self::current_locked(&mut tx, token, attempt).await?;
            let now = self.now_ms();
            Self::end_lease(&mut tx, token, "failed", now).await?;
            Self::free_worker(&mut tx, task.id).await?;
            self.record_failure(&mut tx, task.id, Some(token), error, retryable, now)
                .await?;
            tx.commit().await?;
            Ok(())
        })
        .await
    }

    async fn record_failure(
        &self,
        tx: &mut Transaction<'static, Any>,
        task_id: i64,
        token: Option<&str>,
        error: &str,
        retryable: bool,
        now: i64,
    ) -> Result<()> {
        let row: Option<(String, String)> = sqlx::query_as(
            "UPDATE tasks SET failures = failures + 1, error = $1, lease_token = NULL, worker_id = NULL, \
             state = CASE WHEN $2 AND failures + 1 < max_failures THEN 'queued' ELSE 'failed' END, \
             not_before_ms = $3 + $4 * (1 << CAST(CASE WHEN failures < 16 THEN failures ELSE 16 END AS INTEGER)), \
             finished_ms = CASE WHEN $2 AND failures + 1 < max_failures THEN NULL ELSE $3 END \
             WHERE id = $5 AND state = 'leased' AND ($6 IS NULL OR lease_token = $6) RETURNING state, job_id",
        )
        .bind(error)
        .bind(retryable)
        .bind(now)
        .bind(self.policy.backoff_ms)
        .bind(task_id)
        .bind(token)
        .fetch_optional(&mut **tx)
        .await?;
        if let Some((state, job_id)) = row {
            if state == "failed" {
                sqlx::query(
                    "UPDATE jobs SET status = 'failed', error = $1, updated_ms = $2, finished_ms = $2 WHERE id = $3 AND status IN ('queued', 'running')",
                )
                .bind(format!("task {task_id} failed: {error}"))
                .bind(now)
                .bind(&job_id)
                .execute(&mut **tx)
                .await?;
                // Queued and blocked tasks stop now; leased ones at their next heartbeat.
                sqlx::query("UPDATE tasks SET state = 'cancelled', finished_ms = $1 WHERE job_id = $2 AND state IN ('queued', 'blocked')")
                    .bind(now)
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
        self.retrying(|| async {
        let mut tx = self.write().await?;
        let task = Self::current(&mut tx, token, attempt).await?;
        let now = self.now_ms();
        let checkpoint_hash = match checkpoint {
            Some(c) => {
                Some(Self::put_artifact(&mut tx, "application/json", c.as_bytes(), now).await?)
            }
            None => None,
        };
        sqlx::query(
            "UPDATE tasks SET state = 'queued', lease_token = NULL, worker_id = NULL, checkpoint_hash = COALESCE($1, checkpoint_hash) \
             WHERE id = $2 AND lease_token = $3 AND state = 'leased'",
        )
        .bind(&checkpoint_hash)
        .bind(task.id)
        .bind(token)
        .execute(&mut *tx)
        .await?;
        if let (Some(old), Some(new)) = (&task.checkpoint_hash, &checkpoint_hash) {
            if old != new {
                Self::drop_artifact_if_unused(&mut tx, old).await?;
            }
        }
        Self::end_lease(&mut tx, token, "released", now).await?;
        Self::free_worker(&mut tx, task.id).await?;
        tx.commit().await?;
        Ok(())
        })
        .await
    }

    /// Gives every live lease one full lease length from now; returns how many there are. A
    /// server calls it once as it starts, before its reaper: while it was away no worker could
    /// renew or deliver, so its absence is not charged to them. An outage shorter than the lease
    /// then counts no failure whatever the phase of the heartbeats, or of a delivery's backoff,
    /// when it began; a worker that died meanwhile is reaped one lease after the start.
    pub async fn renew_every_lease(&self) -> Result<usize> {
        self.retrying(|| async {
        let mut tx = self.write().await?;
        let until = self.now_ms() + self.policy.lease_ms;
        let renewed = sqlx::query(
            "UPDATE tasks SET lease_expires_ms = CASE WHEN lease_expires_ms > $1 THEN lease_expires_ms ELSE $1 END \
             WHERE state = 'leased'",
        )
        .bind(until)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        Ok(renewed as usize)
        })
        .await
    }

    /// Returns every expired lease's task to the queue with its last checkpoint (or fails it
    /// after too many failures). Returns how many leases expired.
    pub async fn reap(&self) -> Result<usize> {
        self.retrying(|| async {
            let mut tx = self.write().await?;
            if !Self::is_the_reaper(&mut tx).await? {
                tx.commit().await?;
                return Ok(0);
            }
            let now = self.now_ms();
            let expired: Vec<(i64, String, String)> = sqlx::query_as(
                "SELECT id, lease_token, job_id FROM tasks \
                 WHERE state = 'leased' AND lease_expires_ms < $1 ORDER BY id",
            )
            .bind(now)
            .fetch_all(&mut *tx)
            .await?;
            let mut reaped = 0;
            for (id, token, job) in &expired {
                Self::lock_job(&mut tx, job).await?;
                // Read again under the job's lock: a delivery or a heartbeat through another
                // server may have come in since the list was read.
                let still: Option<i64> = sqlx::query_scalar(
                    "SELECT id FROM tasks WHERE id = $1 AND lease_token = $2 AND state = 'leased' \
                     AND lease_expires_ms < $3",
                )
                .bind(id)
                .bind(token)
                .bind(now)
                .fetch_optional(&mut *tx)
                .await?;
                if still.is_none() {
                    continue;
                }
                reaped += 1;
                Self::end_lease(&mut tx, token, "expired", now).await?;
                Self::free_worker(&mut tx, *id).await?;
                self.record_failure(&mut tx, *id, Some(token), "lease expired", true, now)
                    .await?;
            }
            // A queued task of a cancelled or failed job whose worker vanished.
            sqlx::query(
                "UPDATE tasks SET state = 'cancelled', lease_token = NULL WHERE state = 'queued' \
                 AND job_id IN (SELECT id FROM jobs WHERE status IN ('cancelled', 'failed'))",
            )
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(reaped)
        })
        .await
    }
}
