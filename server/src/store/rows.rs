//! Typed rows of the store's tables and the values callers pass in. Enum columns are read
//! through the wire enums' `TryFrom<String>`, so a row with an unknown word is an error, never a
//! silent default.

use oga_api::wire::{JobStatus, Phase, TaskKind, TaskState};
use oga_engine::search::Member;
use oga_engine::search::{Case, SegmentSpec};

/// A job row.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct JobRow {
    pub id: String,
    pub name: Option<String>,
    pub submitter: Option<String>,
    #[sqlx(try_from = "String")]
    pub status: JobStatus,
    #[sqlx(try_from = "String")]
    pub phase: Phase,
    pub priority: i64,
    #[sqlx(try_from = "String")]
    pub search_case: Case,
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

pub(crate) const JOB_COLUMNS: &str =
    "id, name, submitter, status, phase, priority, search_case, spec_hash, prepared_hash, \
     steps_total, ref_mean_um, oga_mean_um, error, created_ms, updated_ms, started_ms, finished_ms";

/// A task row, as the pages and tests see it.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct TaskRow {
    pub id: i64,
    #[sqlx(try_from = "String")]
    pub kind: TaskKind,
    #[sqlx(try_from = "String")]
    pub state: TaskState,
    /// Claims so far: the fencing number.
    pub attempt: i64,
    /// Failed or expired attempts.
    pub failures: i64,
    pub steps_done: i64,
    pub steps_total: i64,
    pub checkpoint_hash: Option<String>,
    pub worker_id: Option<String>,
    pub error: Option<String>,
}

pub(crate) const TASK_COLUMNS: &str =
    "id, kind, state, attempt, failures, steps_done, steps_total, checkpoint_hash, worker_id, error";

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
    /// The search of a prepass task (`None`: the job's own).
    pub member: Option<Member>,
    pub checkpoint_hash: Option<String>,
    pub segment_results: Vec<String>,
    pub reference_result: Option<String>,
    /// A verify task whose job has a robustness task.
    pub robustness_task: bool,
    /// The descent of a calibrate task.
    pub calibration_start: Option<usize>,
    /// The descents a prepare task joins, in start order (artefact hashes).
    pub calibration_results: Vec<String>,
}

/// What the server knows of a lease's task.
#[derive(Clone, Debug, sqlx::FromRow)]
pub(crate) struct LeasedTask {
    pub id: i64,
    pub job_id: String,
    #[sqlx(try_from = "String")]
    pub kind: TaskKind,
    #[sqlx(try_from = "String")]
    pub job_status: JobStatus,
    pub segment_json: Option<String>,
    /// The search of a prepass task, as [`Member::name`] spells it (`None`: the job's own).
    pub member: Option<String>,
    pub checkpoint_hash: Option<String>,
    /// The descent of a calibrate task.
    pub calibration_start: Option<i64>,
}

/// A new job to store.
pub struct NewJob<'a> {
    pub name: Option<&'a str>,
    pub submitter: Option<&'a str>,
    pub priority: i64,
    pub search_case: Case,
    /// Canonical JSON of the validated spec.
    pub spec_json: &'a str,
    pub idempotency_key: Option<&'a str>,
    /// Hash of the request body, for idempotency.
    pub body_hash: &'a str,
    /// Its calibrate tasks ([`oga_api::spec::JobSpec::calibration_descents_at_submission`]); 0
    /// when `K*` is given.
    pub calibration_descents: usize,
}

/// The artefacts of a finished job.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct ResultHashes {
    #[sqlx(rename = "report_hash")]
    pub report: String,
    #[sqlx(rename = "schedule_hash")]
    pub schedule: String,
    /// The job page's plots as the server drew them (for a job verified before protocol 6,
    /// the series it drew them from); `None` for jobs finished before figures existed.
    #[sqlx(rename = "figures_hash")]
    pub figures: Option<String>,
}

/// A worker row.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct WorkerRow {
    pub id: String,
    pub name: String,
    pub host: String,
    pub last_seen_ms: i64,
    pub current_task: Option<i64>,
}

/// One claim of a task, from the lease ledger.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct LeaseRow {
    pub task_id: i64,
    pub attempt: i64,
    /// The claiming worker's name.
    pub worker_id: String,
    /// `active`, `completed`, `failed`, `expired`, `released` or `cancelled`.
    pub state: String,
    pub claimed_ms: i64,
    pub ended_ms: Option<i64>,
}

/// A task failure for the queue page.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct FailureRow {
    pub job_id: String,
    #[sqlx(try_from = "String")]
    pub kind: TaskKind,
    pub error: String,
    pub at_ms: i64,
}
