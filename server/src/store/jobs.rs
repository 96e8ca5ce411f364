//! Jobs: submit (with idempotency), read, list, progress, cancel, results.

use super::rows::{JobRow, NewJob, ResultHashes, JOB_COLUMNS};
use super::{Result, Store, StoreError};
use crate::progress::{SearchProgress, UnfinishedTask};
use oga_api::wire::{JobStatus, Phase, PhaseTasks, TaskKind};
use oga_api::workflow::{self, Step};

impl Store {
    /// Creates a job and its first tasks ([`workflow::submitted`]: its calibrate tasks, or its
    /// `prepare` task when `K*` is given), or returns the job an idempotency key already made.
    /// Returns the job and whether it was created now. A key is its submitter's: two submitters
    /// may use the same key for two jobs; the same submitter's key sent again with another body
    /// or another priority is a conflict.
    pub async fn submit(&self, job: NewJob<'_>) -> Result<(JobRow, bool)> {
        self.retrying(|| async {
        let mut tx = self.write().await?;
        // Stored scoped by the submitter (the column is unique): `submitter \u{1f} key`.
        let scoped_key = job
            .idempotency_key
            .map(|k| format!("{}\u{1f}{k}", job.submitter.unwrap_or("")));
        if let Some(key) = &scoped_key {
            let existing: Option<(String, String, i64)> = sqlx::query_as(
                "SELECT id, body_hash, priority FROM jobs WHERE idempotency_key = $1",
            )
            .bind(key)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some((id, body_hash, priority)) = existing {
                tx.commit().await?;
                if body_hash != job.body_hash || priority != job.priority {
                    return Err(StoreError::IdempotencyConflict);
                }
                let row = self.job(&id).await?.ok_or(StoreError::NotFound)?;
                return Ok((row, false));
            }
        }
        let now = self.now_ms();
        let spec_hash =
            Self::put_artifact(&mut tx, "application/json", job.spec_json.as_bytes(), now).await?;
        let id = uuid::Uuid::new_v4().to_string();
        sqlx::query(
            "INSERT INTO jobs (id, name, submitter, status, phase, priority, search_case, spec_hash, idempotency_key, \
             body_hash, created_ms, updated_ms) VALUES ($1, $2, $3, 'queued', 'prepare', $4, $5, $6, $7, $8, $9, $10)",
        )
        .bind(&id)
        .bind(job.name)
        .bind(job.submitter)
        .bind(job.priority)
        .bind(job.search_case.name())
        .bind(&spec_hash)
        .bind(&scoped_key)
        .bind(job.body_hash)
        .bind(now)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        for step in workflow::submitted(job.calibration_descents) {
            match step {
                Step::MakeCalibrations(n) => self.make_calibrations(&mut tx, &id, n).await?,
                Step::MakePrepare => self.make_prepare(&mut tx, &id).await?,
                other => unreachable!("a submission makes its first tasks, not {other:?}"),
            }
        }
        tx.commit().await?;
        Ok((self.job(&id).await?.ok_or(StoreError::NotFound)?, true))
        })
        .await
    }

    pub async fn job(&self, id: &str) -> Result<Option<JobRow>> {
        Ok(
            sqlx::query_as(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1"))
                .bind(id)
                .fetch_optional(&self.reader)
                .await?,
        )
    }

    /// Jobs newest first, optionally of one status, after the cursor `(created_ms, id)`.
    pub async fn jobs(
        &self,
        status: Option<JobStatus>,
        after: Option<(i64, String)>,
        limit: i64,
    ) -> Result<Vec<JobRow>> {
        let (c_ms, c_id) = after.unwrap_or((i64::MAX, String::new()));
        Ok(sqlx::query_as(&format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE ($1 IS NULL OR status = $1) \
             AND (created_ms < $2 OR (created_ms = $2 AND id < $3) OR $3 = '') ORDER BY created_ms DESC, id DESC LIMIT $4"
        ))
        .bind(status.map(|s| s.as_str()))
        .bind(c_ms)
        .bind(c_id)
        .bind(limit)
        .fetch_all(&self.reader)
        .await?)
    }

    /// What a job's segment tasks have done so far (the search phase's progress).
    pub async fn progress(&self, job_id: &str) -> Result<SearchProgress> {
        let now = self.now_ms();
        let (done, total, started_ms, busy_ms, longest_left, leased): (
            i64,
            i64,
            Option<i64>,
            i64,
            i64,
            i64,
        ) =
            sqlx::query_as(
                "SELECT CAST(COALESCE(SUM(CASE WHEN state = 'done' THEN steps_total ELSE steps_done END), 0) AS BIGINT), \
                 CAST(COALESCE(SUM(steps_total), 0) AS BIGINT), MIN(started_ms), \
                 CAST(COALESCE(SUM(CASE WHEN state = 'done' THEN finished_ms - started_ms \
                                        WHEN state = 'leased' THEN $2 - started_ms ELSE 0 END), 0) AS BIGINT), \
                 CAST(COALESCE(MAX(CASE WHEN state = 'done' THEN 0 ELSE steps_total - steps_done END), 0) AS BIGINT), \
                 CAST(COALESCE(SUM(CASE WHEN state = 'leased' THEN 1 ELSE 0 END), 0) AS BIGINT) \
                 FROM tasks WHERE job_id = $1 AND kind = 'segment'",
            )
            .bind(job_id)
            .bind(now)
            .fetch_one(&self.reader)
            .await?;
        Ok(SearchProgress {
            done,
            total,
            started_ms,
            busy_ms,
            longest_left,
            leased,
        })
    }

    /// The unfinished tasks (not done, failed or cancelled) of a job in `phase`
    /// ([`TaskKind::phase`]), with their reported remaining times: the phase's ETA
    /// ([`crate::progress::phase_eta_s`]).
    pub async fn unfinished_tasks(
        &self,
        job_id: &str,
        phase: Phase,
    ) -> Result<Vec<UnfinishedTask>> {
        let rows: Vec<(String, String, Option<f64>, Option<i64>)> = sqlx::query_as(
            "SELECT kind, state, remaining_s, remaining_ms FROM tasks \
             WHERE job_id = $1 AND state NOT IN ('done', 'failed', 'cancelled')",
        )
        .bind(job_id)
        .fetch_all(&self.reader)
        .await?;
        Ok(rows
            .into_iter()
            .filter(|(kind, ..)| TaskKind::parse(kind).is_some_and(|k| k.phase() == phase))
            .map(|(_, state, remaining_s, remaining_ms)| UnfinishedTask {
                leased: state == "leased",
                reported: remaining_s.zip(remaining_ms),
            })
            .collect())
    }

    /// Tasks of a job in `phase` ([`TaskKind::phase`]; every task for a finished job): how many
    /// are done and how many there are.
    pub async fn phase_tasks(&self, job_id: &str, phase: Phase) -> Result<PhaseTasks> {
        let kinds: Vec<(String, i64, i64)> = sqlx::query_as(
            "SELECT kind, CAST(SUM(CASE WHEN state = 'done' THEN 1 ELSE 0 END) AS BIGINT), \
             CAST(COUNT(*) AS BIGINT) FROM tasks WHERE job_id = $1 GROUP BY kind",
        )
        .bind(job_id)
        .fetch_all(&self.reader)
        .await?;
        let in_phase = |kind: &str| {
            phase == Phase::Finished || TaskKind::parse(kind).is_some_and(|k| k.phase() == phase)
        };
        Ok(kinds.iter().filter(|(kind, ..)| in_phase(kind)).fold(
            PhaseTasks::default(),
            |sum, &(_, done, total)| PhaseTasks {
                done: sum.done + done.max(0) as u64,
                total: sum.total + total.max(0) as u64,
            },
        ))
    }

    /// Cancels a job that is not finished; its queued and blocked tasks are cancelled at once,
    /// leased ones at their next heartbeat.
    pub async fn cancel(&self, id: &str) -> Result<bool> {
        self.retrying(|| async {
        let mut tx = self.write().await?;
        let now = self.now_ms();
        let changed = sqlx::query(
            "UPDATE jobs SET status = 'cancelled', updated_ms = $1, finished_ms = $2 \
             WHERE id = $3 AND status IN ('queued', 'running')",
        )
        .bind(now)
        .bind(now)
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        sqlx::query("UPDATE tasks SET state = 'cancelled', finished_ms = $1 WHERE job_id = $2 AND state IN ('queued', 'blocked')")
            .bind(now)
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(changed == 1)
        })
        .await
    }

    /// The spec a job was submitted with (its JSON text); `None` for an unknown job.
    pub async fn job_spec_text(&self, job_id: &str) -> Result<Option<String>> {
        let body: Option<Vec<u8>> = sqlx::query_scalar(
            "SELECT a.body FROM jobs j JOIN artifacts a ON a.hash = j.spec_hash WHERE j.id = $1",
        )
        .bind(job_id)
        .fetch_optional(&self.reader)
        .await?;
        body.map(|b| {
            String::from_utf8(b).map_err(|e| StoreError::Corrupt(format!("spec of {job_id}: {e}")))
        })
        .transpose()
    }

    /// The artefact hashes of a finished job's result.
    pub async fn result_hashes(&self, job_id: &str) -> Result<Option<ResultHashes>> {
        Ok(sqlx::query_as(
            "SELECT report_hash, schedule_hash, figures_hash FROM results WHERE job_id = $1",
        )
        .bind(job_id)
        .fetch_optional(&self.reader)
        .await?)
    }
}
