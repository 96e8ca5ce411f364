//! What the pages, `/metrics` and the tests count: tasks, failures, workers, durations.

use super::rows::{FailureRow, LeaseRow, TaskRow, WorkerRow, TASK_COLUMNS};
use super::{Result, Store};
use oga_api::wire::TaskKind;

impl Store {
    /// The latest task errors, newest first.
    pub async fn recent_failures(&self, limit: i64) -> Result<Vec<FailureRow>> {
        Ok(sqlx::query_as(
            "SELECT job_id, kind, error, COALESCE(finished_ms, not_before_ms, started_ms, 0) AS at_ms \
             FROM tasks WHERE error IS NOT NULL ORDER BY at_ms DESC, id DESC LIMIT $1",
        )
        .bind(limit)
        .fetch_all(&self.reader)
        .await?)
    }

    /// What a task is: its job and kind.
    pub async fn task_of(&self, task_id: i64) -> Result<Option<(String, TaskKind)>> {
        let row: Option<(String, String)> =
            sqlx::query_as("SELECT job_id, kind FROM tasks WHERE id = $1")
                .bind(task_id)
                .fetch_optional(&self.reader)
                .await?;
        row.map(|(job, kind)| {
            TaskKind::try_from(kind)
                .map(|k| (job, k))
                .map_err(|e| super::StoreError::Corrupt(e.to_string()))
        })
        .transpose()
    }

    /// Task counts per (kind, state), for metrics and tests.
    pub async fn task_counts(&self, job_id: Option<&str>) -> Result<Vec<(String, String, i64)>> {
        Ok(sqlx::query_as(
            "SELECT kind, state, COUNT(*) AS n FROM tasks WHERE ($1 IS NULL OR job_id = $1) GROUP BY kind, state ORDER BY kind, state",
        )
        .bind(job_id)
        .fetch_all(&self.reader)
        .await?)
    }

    /// Accepted results per task of a job (each must be 1 once done).
    pub async fn completions(&self, job_id: &str) -> Result<Vec<(String, i64)>> {
        Ok(
            sqlx::query_as("SELECT kind, completions FROM tasks WHERE job_id = $1 ORDER BY id")
                .bind(job_id)
                .fetch_all(&self.reader)
                .await?,
        )
    }

    /// Job counts per status.
    pub async fn job_counts(&self) -> Result<Vec<(String, i64)>> {
        Ok(
            sqlx::query_as(
                "SELECT status, COUNT(*) AS n FROM jobs GROUP BY status ORDER BY status",
            )
            .fetch_all(&self.reader)
            .await?,
        )
    }

    /// Active leases and (count, total seconds) of finished tasks per kind.
    pub async fn lease_and_duration_stats(&self) -> Result<(i64, Vec<(String, i64, f64)>)> {
        let active: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM tasks WHERE state = 'leased'")
            .fetch_one(&self.reader)
            .await?;
        let rows = sqlx::query_as(
            "SELECT kind, COUNT(*) AS n, CAST(COALESCE(SUM(finished_ms - started_ms), 0) AS DOUBLE PRECISION) / 1000 AS secs FROM tasks \
             WHERE state = 'done' AND started_ms IS NOT NULL GROUP BY kind ORDER BY kind",
        )
        .fetch_all(&self.reader)
        .await?;
        Ok((active, rows))
    }

    /// Workers seen since `since_ms`, most recent first.
    pub async fn workers(&self, since_ms: i64) -> Result<Vec<WorkerRow>> {
        Ok(sqlx::query_as(
            "SELECT id, name, host, last_seen_ms, current_task FROM workers WHERE last_seen_ms >= $1 \
             ORDER BY last_seen_ms DESC",
        )
        .bind(since_ms)
        .fetch_all(&self.reader)
        .await?)
    }

    /// Every claim of a job's tasks, in claim order.
    pub async fn leases(&self, job_id: &str) -> Result<Vec<LeaseRow>> {
        Ok(sqlx::query_as(
            "SELECT l.task_id, l.attempt, l.worker_id, l.state, l.claimed_ms, l.ended_ms \
             FROM leases l JOIN tasks t ON t.id = l.task_id WHERE t.job_id = $1 \
             ORDER BY l.claimed_ms, l.task_id, l.attempt",
        )
        .bind(job_id)
        .fetch_all(&self.reader)
        .await?)
    }

    /// A job's tasks in creation order.
    pub async fn tasks(&self, job_id: &str) -> Result<Vec<TaskRow>> {
        Ok(sqlx::query_as(&format!(
            "SELECT {TASK_COLUMNS} FROM tasks WHERE job_id = $1 ORDER BY id"
        ))
        .bind(job_id)
        .fetch_all(&self.reader)
        .await?)
    }
}
