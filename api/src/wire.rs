//! The HTTP API's request and response bodies (docs/model.md §13).

use oga_engine::search::SegmentSpec;
use serde::{Deserialize, Serialize};

/// A stored word that names no variant of its enum.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("`{0}` is not a known value")]
pub struct UnknownVariant(pub String);

/// Implements `as_str`, `parse`, `ALL` and `TryFrom<String>` for a unit enum whose serde names
/// are the given words, so one list names every variant.
macro_rules! words {
    ($t:ident { $($v:ident => $w:literal),+ $(,)? }) => {
        impl $t {
            pub const ALL: &'static [$t] = &[$($t::$v),+];

            pub fn as_str(self) -> &'static str {
                match self { $($t::$v => $w),+ }
            }

            pub fn parse(s: &str) -> Option<Self> {
                match s { $($w => Some($t::$v),)+ _ => None }
            }
        }

        impl TryFrom<String> for $t {
            type Error = UnknownVariant;

            fn try_from(s: String) -> Result<Self, UnknownVariant> {
                $t::parse(&s).ok_or(UnknownVariant(s))
            }
        }

        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

/// Status of a job.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    Queued,
    Running,
    Done,
    Failed,
    Cancelled,
}

words!(JobStatus { Queued => "queued", Running => "running", Done => "done", Failed => "failed", Cancelled => "cancelled" });

impl JobStatus {
    /// Whether the job will not change any more.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            JobStatus::Done | JobStatus::Failed | JobStatus::Cancelled
        )
    }
}

/// Where a job is in its life (docs/model.md §12).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Planning and calibration.
    Prepare,
    /// The segments.
    Search,
    /// The hand-over and the check of the true stitched run.
    Verify,
    Finished,
}

words!(Phase { Prepare => "prepare", Search => "search", Verify => "verify", Finished => "finished" });

/// State of a task in the queue.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum TaskState {
    /// Waits for other tasks (verify and robustness, until every segment and the reference are
    /// done).
    Blocked,
    Queued,
    Leased,
    Done,
    Failed,
    Cancelled,
}

words!(TaskState { Blocked => "blocked", Queued => "queued", Leased => "leased", Done => "done", Failed => "failed", Cancelled => "cancelled" });

/// Formats of `GET /v1/jobs/{id}/schedule`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum ScheduleFormat {
    Json,
    Csv,
    /// LinuxCNC `halstreamer` data, one line per servo period.
    Halstreamer,
    /// The LinuxCNC HAL snippet that plays it.
    Hal,
}

words!(ScheduleFormat { Json => "json", Csv => "csv", Halstreamer => "halstreamer", Hal => "hal" });

/// Steps of the search done and in all.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Progress {
    pub steps_done: u64,
    pub steps_total: u64,
}

/// Tasks of the job's current phase ([`TaskKind::phase`]; every task once it is finished):
/// how many are done and how many there are so far. A phase's count can grow while it runs:
/// the prepare task is made when the last calibrate task is done, the pre-passes by it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PhaseTasks {
    pub done: u64,
    pub total: u64,
}

/// Links of a job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobLinks {
    #[serde(rename = "self")]
    pub self_: String,
    pub schedule: String,
    pub report: String,
    pub page: String,
}

/// A job as the API shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobView {
    pub id: String,
    pub name: Option<String>,
    pub submitter: Option<String>,
    pub status: JobStatus,
    pub phase: Phase,
    /// `kp`, `kf` or `both`.
    #[schema(value_type = String)]
    pub case: oga_engine::search::Case,
    pub priority: i64,
    pub progress: Progress,
    /// Tasks of the current phase, done and in all: the progress of the prepare and verify
    /// phases, whose steps `progress` does not count.
    #[serde(default)]
    pub phase_tasks: PhaseTasks,
    /// Estimated seconds until the current phase ends, when it can be estimated honestly
    /// (docs/design/eta.md). In the search phase: the larger of the steps left at the job's rate
    /// since its first segment started and the longest unfinished segment at one task's rate. In
    /// the prepare and verify phases: the longest remaining time the phase's unfinished tasks
    /// reported on their heartbeats, only while every one of them is leased and has reported one
    /// (a calibration descent and the prepare task report none: the descent's length is known
    /// only when it stops, and the pre-passes are queued only when the prepare task is done; a
    /// pre-pass reports an upper bound, its runs may stop early). The later phases are not
    /// included.
    pub eta_s: Option<f64>,
    pub ref_mean_abs_um: Option<f64>,
    pub oga_mean_abs_um: Option<f64>,
    pub error: Option<String>,
    pub created_ms: i64,
    pub updated_ms: i64,
    pub links: JobLinks,
}

/// A page of jobs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobList {
    pub jobs: Vec<JobView>,
    /// Pass as `cursor` for the next page; absent on the last page.
    pub next_cursor: Option<String>,
}

/// Kind of a task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum TaskKind {
    /// One descent of the calibration of `K*` (`Lease::calibration_start`): the job's first
    /// tasks when it calibrates, side by side; the last one done makes the prepare task.
    Calibrate,
    /// Plans the trajectory, joins the calibration's descents into `K*`
    /// (`Lease::calibration_results`) and simulates REF.
    Prepare,
    /// The pre-pass of one search (docs/model.md §12), with `restart: prepass`.
    Prepass,
    /// REF replayed on the perturbed models of the robustness check and on the held-out
    /// models; it needs only the prepared job, so it runs beside the pre-passes and segments.
    Reference,
    Segment,
    Verify,
    /// The job's schedule replayed on the first perturbed models of the robustness check
    /// (`oga_engine::robustness::TASK_MODELS`), beside the verify task, which replays the rest
    /// and the held-out models. Every job without `reconcile` has one; it stitches the same
    /// schedule as the verify task (a replay of the true run and the seam searches).
    Robustness,
}

words!(TaskKind { Calibrate => "calibrate", Prepare => "prepare", Prepass => "prepass", Reference => "reference", Segment => "segment", Verify => "verify", Robustness => "robustness" });

impl TaskKind {
    /// The job phase this kind of task is the work of: the phase ends when its tasks are done
    /// (the reference task, queued with the pre-passes, is waited for by the verify).
    pub fn phase(self) -> Phase {
        match self {
            TaskKind::Calibrate | TaskKind::Prepare | TaskKind::Prepass => Phase::Prepare,
            TaskKind::Reference | TaskKind::Segment => Phase::Search,
            TaskKind::Verify | TaskKind::Robustness => Phase::Verify,
        }
    }
}

/// The answer to a delivery (complete, fail, release).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Accepted {
    pub accepted: bool,
}

/// The worker protocol of this build: which task kinds and lease fields a worker parses. Raised
/// whenever a lease gains a kind or a field that a worker before it could not parse (1: the
/// `robustness` kind and `Lease::robustness_task`; the workers before it sent no protocol. 2:
/// a verify result carries the held-out figures and the gain activity the server checks. 3: a
/// job's search options may name `preset: robust`. 4: the `calibrate` kind,
/// `Lease::calibration_start` and `Lease::calibration_results`. 5: a segment result carries
/// its safeguard. 6: a verify result carries no figures; the server draws the job's plots
/// from its own simulation of the schedule. 7: a pre-pass result carries each start's error
/// held on the whole part where the plan has anchored seams, and a job with inner seams has a
/// robustness task. 8: the reference task's result carries REF on the held-out models, which
/// the verify task takes from it. 9: a verify result carries each held-out model's floor and
/// the share of what each model allows, which the server checks. 10: a heartbeat may carry the
/// task's remaining seconds, `Heartbeat::remaining_s`. 11: a robustness task also replays the
/// schedule on the last held-out models, `oga_engine::heldout::TASK_HELD_OUT_FROM` on, and the
/// verify task beside it on the first ones, `VerifyArtifact::held_out_part`; the server joins
/// the two. 12: a job's `search.members`, and the portfolio members `both_chords`, `kf_chords`
/// and `kp_chords` that a lease's segment or pre-pass may name).
/// A server leases work only to workers of its own protocol, so a worker of another version
/// is told so at its claim instead of taking a lease it cannot run.
pub const WORKER_PROTOCOL: u32 = 12;

/// `POST /v1/leases`: a worker asks for work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ClaimRequest {
    /// Stable worker name (one per process): 1–64 printable characters without spaces, `/`,
    /// `\` or `..` ([`worker_name_problem`]).
    #[schema(
        min_length = 1,
        max_length = 64,
        pattern = r"^(?!.*\.\.)(?!\.$)[^/\\\s\x00-\x1f\x7f-\x9f]{1,64}$"
    )]
    pub worker: String,
    #[schema(min_length = 1, max_length = 200)]
    pub host: String,
    /// The worker's [`WORKER_PROTOCOL`]; it must be the server's. Absent (a worker from before
    /// protocols) reads as 0 and is refused like any other.
    #[serde(default)]
    #[schema(required = true, minimum = 12, maximum = 12)]
    pub protocol: u32,
    /// Names this claim (1–64 letters, digits or `-`). A worker that gets no answer sends the
    /// claim again with the same key, and is answered with the lease that claim already
    /// granted, not a second one; without a key every claim is new.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(pattern = "^[A-Za-z0-9-]{1,64}$")]
    pub claim_key: Option<String>,
}

/// A granted lease: the task and everything needed to run it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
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
    /// Artefact hash of the prepared trajectory (every task after `prepare`).
    pub prepared_hash: Option<String>,
    /// The search of a prepass task: a portfolio's member, or absent for the job's own search.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<String>)]
    pub member: Option<oga_engine::search::Member>,
    /// The descent of a calibrate task: 0 from the starting gains, `i` from the calibration
    /// check's `i`-th seeded start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration_start: Option<usize>,
    /// Artefact hashes of the calibrate tasks' descents (the prepare task of a job that
    /// calibrates), in start order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub calibration_results: Vec<String>,
    /// The segment of a segment task (the engine's `SegmentSpec`).
    #[schema(value_type = Option<Object>)]
    pub segment: Option<SegmentSpec>,
    /// Artefact hash of the last checkpoint of an earlier attempt.
    pub checkpoint_hash: Option<String>,
    /// Artefact hashes of the segment results (verify and robustness tasks), in segment order.
    pub segment_results: Vec<String>,
    /// Artefact hash of the reference task's result (verify tasks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_result: Option<String>,
    /// A verify task of a job with a robustness task: it replays the schedule only on the
    /// perturbed models that task does not, and leaves the report's robustness to the server,
    /// which joins both.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub robustness_task: bool,
}

/// `POST /v1/leases/{token}/heartbeat`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Heartbeat {
    pub attempt: i64,
    pub steps_done: u64,
    /// 0 while the worker does not know its progress yet (loading a checkpoint, choosing a
    /// portfolio's searches): the progress the server holds then stands, so a resumed task never
    /// appears to go back to step 0.
    pub steps_total: u64,
    /// The engine's checkpoint JSON, if the worker took one.
    #[serde(default)]
    pub checkpoint: Option<String>,
    /// The worker's estimate of the seconds its task still needs, from the rates it measured
    /// (docs/design/eta.md); absent while it has none. At most [`MAX_REMAINING_S`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 0.0, maximum = 10_000_000.0)]
    pub remaining_s: Option<f64>,
}

/// The largest remaining time a heartbeat may report, s (about 116 days).
pub const MAX_REMAINING_S: f64 = 1e7;

/// Answer to a heartbeat.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct HeartbeatReply {
    pub expires_ms: i64,
    /// The job was cancelled or has failed: stop and drop the task.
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
pub struct PreparedArtifact {
    pub trajectory: oga_engine::trajectory::Trajectory,
    pub tuned: Vec<oga_engine::axis::Axis>,
    pub reference_gains: oga_engine::axis::PerAxis<oga_engine::axis::Gains>,
    pub calibration: Option<oga_engine::calibrate::Calibration>,
    /// Lattice offsets from `K*` of the restart gains (docs/model.md §12).
    #[serde(default)]
    pub restart: oga_engine::axis::PerAxis<oga_engine::search::Offsets>,
    /// The calibration of the restart gains, when they are not `K*`.
    #[serde(default)]
    pub restart_calibration: Option<oga_engine::calibrate::Calibration>,
    /// What the pre-pass found, with `restart: prepass`.
    #[serde(default)]
    pub prepass: Option<oga_engine::search::PrepassOutcome>,
    /// What the planner made of the tool path.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<oga_engine::plan::PlanSummary>,
    pub segments: Vec<SegmentSpec>,
    /// Mean |ε_C| of REF, µm.
    pub ref_mean_abs_um: f64,
}

/// Output of a `verify` task: the report and the final schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VerifyArtifact {
    pub report: crate::report::Report,
    pub schedule: ScheduleDoc,
    /// The job page's plots, drawn by the server from its own simulation of the schedule when
    /// it checks the verification (`oga_server::checks`); a worker sends none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plots: Option<Vec<crate::figures::Plot>>,
    /// With a robustness task (`Lease::robustness_task`): the schedule on the perturbed models
    /// that task leaves to the verify; the report's robustness is then absent until the server
    /// joins the two.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub on_models: Option<oga_engine::robustness::ScheduleOnModels>,
    /// With a robustness task: the verify's held-out replays (the first models, and every
    /// model's floor); the report's held-out figures are then absent until the server joins them
    /// with that task's replays on the rest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out_part: Option<oga_engine::heldout::HeldOutPart>,
}

/// Hex sha256 of a body: the name of an artefact in the server's store.
pub fn content_hash(body: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(body)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Output of a `robustness` task: the schedule on its share of the perturbed and of the held-out
/// models, and which schedule that was.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobustnessShare {
    /// [`ScheduleDoc::content_hash`] of the schedule replayed: the server joins the share only
    /// with a verification of the same schedule.
    pub schedule: String,
    pub on_models: oga_engine::robustness::ScheduleOnModels,
    /// The schedule on the held-out models from `oga_engine::heldout::TASK_HELD_OUT_FROM` on;
    /// `None` only in a result stored before protocol 11 (a server takes none from a worker).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out: Option<oga_engine::robustness::ScheduleOnModels>,
}

/// Why `name` cannot name a worker, `None` when it can: 1–64 printable characters, no path
/// separator and no `..` (a worker's name is also its spool directory's).
pub fn worker_name_problem(name: &str) -> Option<&'static str> {
    let count = name.chars().count();
    if count == 0 || count > 64 {
        Some("must be 1 … 64 characters")
    } else if name.chars().any(|c| c.is_control() || c.is_whitespace()) {
        Some("must be printable characters without spaces")
    } else if name.contains(['/', '\\']) || name.contains("..") || name == "." {
        Some("must not contain `/`, `\\` or `..` (it names a directory)")
    } else {
        None
    }
}

/// The unit of every `KP` a schedule gives, as CNCs display it: the server stores only schedules
/// in this unit, so an export's header is never a worker's text.
pub const KP_UNIT: &str = "(m/min)/mm for X Y Z, (rad/min)/mrad for A C";

/// A gain schedule as served: one row per IPO sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ScheduleDoc {
    /// IPO period, s.
    pub ipo_period_s: f64,
    /// Axis order of the gain columns.
    #[schema(value_type = Vec<String>)]
    pub axes: Vec<oga_engine::axis::Axis>,
    /// `KP` unit, as CNCs display it: [`KP_UNIT`].
    pub kp_unit: String,
    pub rows: Vec<ScheduleRow>,
}

/// One IPO sample of a schedule: time, arc length, `[KP, KF]` per axis in `axes` order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ScheduleRow {
    pub t_s: f64,
    pub s_mm: f64,
    pub gains: Vec<[f64; 2]>,
}

impl ScheduleDoc {
    /// The name the server's store gives this schedule as an artefact (its JSON's sha256).
    pub fn content_hash(&self) -> String {
        content_hash(
            serde_json::to_string(self)
                .expect("schedules serialise")
                .as_bytes(),
        )
    }

    /// CSV: a comment line with units and sampling, a header `t_s,s_mm,KP_<axis>,KF_<axis>…`,
    /// then one row per IPO sample (shortest round-trip decimal of every f64).
    pub fn to_csv(&self) -> String {
        self.csv_chunks(usize::MAX).collect()
    }

    /// [`ScheduleDoc::to_csv`] in pieces of at most `rows` rows (the first with the comment and
    /// the header): a server streams a schedule of 300 000 rows without holding its text whole.
    pub fn csv_chunks(&self, rows: usize) -> impl Iterator<Item = String> + '_ {
        use std::fmt::Write;
        let mut head = format!(
            "# OGA gain schedule; one row per IPO sample, Ts = {} s; KP in {}, KF dimensionless\n",
            self.ipo_period_s, self.kp_unit
        );
        head.push_str("t_s,s_mm");
        for a in &self.axes {
            let _ = write!(head, ",KP_{a},KF_{a}");
        }
        head.push('\n');
        let rows = rows.max(1);
        let body = self.rows.chunks(rows).map(|chunk| {
            let mut out = String::new();
            for r in chunk {
                let _ = write!(out, "{},{}", r.t_s, r.s_mm);
                for g in &r.gains {
                    let _ = write!(out, ",{},{}", g[0], g[1]);
                }
                out.push('\n');
            }
            out
        });
        std::iter::once(head).chain(body)
    }
}
