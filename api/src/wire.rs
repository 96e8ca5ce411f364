//! The HTTP API's request and response bodies (DESIGN §13).

use oga_engine::search::SegmentSpec;
use serde::{Deserialize, Serialize};

/// Status of a job.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    Queued,
    Running,
    Done,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Done => "done",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        [
            JobStatus::Queued,
            JobStatus::Running,
            JobStatus::Done,
            JobStatus::Failed,
            JobStatus::Cancelled,
        ]
        .into_iter()
        .find(|v| v.as_str() == s)
    }

    /// Whether the job will not change any more.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            JobStatus::Done | JobStatus::Failed | JobStatus::Cancelled
        )
    }
}

/// Steps of the search done and in all.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub steps_done: u64,
    pub steps_total: u64,
}

/// Links of a job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobLinks {
    #[serde(rename = "self")]
    pub self_: String,
    pub schedule: String,
    pub report: String,
    pub page: String,
}

/// A job as the API shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobView {
    pub id: String,
    pub name: Option<String>,
    pub submitter: Option<String>,
    pub status: JobStatus,
    /// `prepare`, `search`, `verify` or `finished`.
    pub phase: String,
    pub case: String,
    pub priority: i64,
    pub progress: Progress,
    /// Estimated seconds to completion, when it can be estimated.
    pub eta_s: Option<f64>,
    pub ref_mean_abs_um: Option<f64>,
    pub oga_mean_abs_um: Option<f64>,
    pub error: Option<String>,
    pub created_ms: i64,
    pub updated_ms: i64,
    pub links: JobLinks,
}

/// A page of jobs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobList {
    pub jobs: Vec<JobView>,
    /// Pass as `cursor` for the next page; absent on the last page.
    pub next_cursor: Option<String>,
}

/// Kind of a task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskKind {
    Prepare,
    Segment,
    Verify,
}

impl TaskKind {
    pub fn as_str(self) -> &'static str {
        match self {
            TaskKind::Prepare => "prepare",
            TaskKind::Segment => "segment",
            TaskKind::Verify => "verify",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        [TaskKind::Prepare, TaskKind::Segment, TaskKind::Verify]
            .into_iter()
            .find(|v| v.as_str() == s)
    }
}

/// `POST /v1/leases`: a worker asks for work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ClaimRequest {
    /// Stable worker name (one per process).
    pub worker: String,
    pub host: String,
}

/// A granted lease: the task and everything needed to run it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lease {
    pub token: String,
    pub attempt: i64,
    pub expires_ms: i64,
    /// Send a heartbeat at least this often, ms.
    pub heartbeat_ms: i64,
    pub task_id: i64,
    pub job_id: String,
    pub kind: TaskKind,
    /// Artefact hash of the job spec.
    pub spec_hash: String,
    /// Artefact hash of the prepared trajectory (segment and verify tasks).
    pub prepared_hash: Option<String>,
    pub segment: Option<SegmentSpec>,
    /// Artefact hash of the last checkpoint of an earlier attempt.
    pub checkpoint_hash: Option<String>,
    /// Artefact hashes of the segment results (verify tasks), in segment order.
    pub segment_results: Vec<String>,
}

/// `POST /v1/leases/{token}/heartbeat`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Heartbeat {
    pub attempt: i64,
    pub steps_done: u64,
    pub steps_total: u64,
    /// The engine's checkpoint JSON, if the worker took one.
    #[serde(default)]
    pub checkpoint: Option<String>,
}

/// Answer to a heartbeat.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeartbeatReply {
    pub expires_ms: i64,
    /// The job was cancelled: stop and drop the task.
    pub cancel: bool,
}

/// `POST /v1/leases/{token}/complete`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Complete {
    pub attempt: i64,
    /// The task's result as JSON text (prepared trajectory, segment result, or verification).
    pub result: String,
}

/// `POST /v1/leases/{token}/fail`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Fail {
    pub attempt: i64,
    pub error: String,
    /// Whether trying again may help (false for a spec the engine refuses).
    #[serde(default = "yes")]
    pub retryable: bool,
}

fn yes() -> bool {
    true
}

/// `POST /v1/leases/{token}/release`: give the task back (worker shutting down); the last
/// checkpoint is kept and the attempt is not counted as a failure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Release {
    pub attempt: i64,
    #[serde(default)]
    pub checkpoint: Option<String>,
}

/// RFC 9457 problem details.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Problem {
    #[serde(rename = "type")]
    pub type_: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// The offending field, when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// Output of a `prepare` task: the planned trajectory, `K*` and the segmentation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PreparedArtifact {
    pub trajectory: oga_engine::trajectory::Trajectory,
    pub tuned: Vec<oga_engine::axis::Axis>,
    pub reference_gains: oga_engine::axis::PerAxis<oga_engine::drive::Gains>,
    pub calibration: Option<oga_engine::calibrate::Calibration>,
    /// Lattice offsets from `K*` of the restart gains (DESIGN §12).
    #[serde(default)]
    pub restart: oga_engine::axis::PerAxis<oga_engine::search::candidates::Offsets>,
    /// The calibration of the restart gains, when they are not `K*`.
    #[serde(default)]
    pub restart_calibration: Option<oga_engine::calibrate::Calibration>,
    pub segments: Vec<SegmentSpec>,
    /// Mean |ε_C| of REF, µm.
    pub ref_mean_abs_um: f64,
}

/// Output of a `verify` task: the report (JSON object) and the final schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VerifyArtifact {
    pub report: serde_json::Value,
    pub schedule: ScheduleDoc,
    /// The series the job page plots.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub figures: Option<Box<crate::figures::Figures>>,
}

/// A gain schedule as served: one row per IPO sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScheduleDoc {
    /// IPO period, s.
    pub ipo_period_s: f64,
    /// Axis order of the gain columns.
    pub axes: Vec<oga_engine::axis::Axis>,
    /// `KP` unit, as CNCs display it.
    pub kp_unit: String,
    pub rows: Vec<ScheduleRow>,
}

/// One IPO sample of a schedule: time, arc length, `[KP, KF]` per axis in `axes` order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScheduleRow {
    pub t_s: f64,
    pub s_mm: f64,
    pub gains: Vec<[f64; 2]>,
}

impl ScheduleDoc {
    /// CSV: a comment line with units and sampling, a header `t_s,s_mm,KP_<axis>,KF_<axis>…`,
    /// then one row per IPO sample (shortest round-trip decimal of every f64).
    pub fn to_csv(&self) -> String {
        let mut out = format!(
            "# OGA gain schedule; one row per IPO sample, Ts = {} s; KP in {}, KF dimensionless\n",
            self.ipo_period_s, self.kp_unit
        );
        out.push_str("t_s,s_mm");
        for a in &self.axes {
            out.push_str(&format!(",KP_{a},KF_{a}"));
        }
        out.push('\n');
        for r in &self.rows {
            out.push_str(&format!("{},{}", r.t_s, r.s_mm));
            for g in &r.gains {
                out.push_str(&format!(",{},{}", g[0], g[1]));
            }
            out.push('\n');
        }
        out
    }
}
