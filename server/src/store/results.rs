//! A worker's result, checked against what the store knows of its job (the other tasks'
//! results, the plan of its segments) before anything of it is stored, then filed: the steps
//! its completion means for the job come from [`oga_api::workflow::steps`], a pure function
//! that `oga-worker run` walks too, and are executed here in the transaction that files it.

use super::rows::LeasedTask;
use super::{Result, Store, StoreError};
use crate::checks;
use oga_api::spec::JobSpec;
use oga_api::wire::{JobStatus, PreparedArtifact, RobustnessShare, TaskKind, VerifyArtifact};
use oga_api::workflow::{self, Completed, Step};
use oga_engine::calibrate::Descent;
use oga_engine::heldout::{self, TASK_HELD_OUT_FROM};
use oga_engine::robustness::{self, ReferenceOnModels, ScheduleOnModels, TASK_MODELS};
use oga_engine::search::{combine_prepasses, prepass_searches, PrepassOutcome};
use oga_engine::search::{SegmentResult, SegmentSpec};
use sqlx::{Any, Transaction};

/// A result that fits its task.
pub(super) enum Checked {
    Calibrate,
    Prepared(Box<PreparedArtifact>),
    Prepass,
    Reference,
    Segment,
    /// With the verification, when the verify task is already done.
    Robustness(Box<RobustnessShare>, Option<Box<VerifyArtifact>>),
    /// With the robustness task's share, when it is already done.
    Verified(Box<VerifyArtifact>, Option<Box<RobustnessShare>>),
}

/// Refuses `means` unless it has `expected` finite, non-negative entries (µm); `field` names it.
fn check_means(means: &[f64], expected: usize, field: &str, what: &str) -> Result<()> {
    if means.len() != expected {
        return Err(StoreError::invalid(
            field,
            format!("has {} entries for the {expected} {what}", means.len()),
        ));
    }
    if let Some(k) = means.iter().position(|e| !e.is_finite() || *e < 0.0) {
        return Err(StoreError::invalid(
            format!("{field}[{k}]"),
            "must be a finite mean",
        ));
    }
    Ok(())
}

/// Refuses held-out cases (`field`: the whole report's, or a verify's part) that are not the
/// first `models` held-out models or whose REF is not the job's reference task's (`reference`;
/// empty in a result stored before that task replayed them).
fn check_held_out_reference(
    cases: &[heldout::HeldOutCase],
    models: usize,
    field: &str,
    reference: &[f64],
) -> Result<()> {
    if reference.is_empty() {
        return Ok(());
    }
    let wrong = (cases.iter().map(|c| c.ref_mean_abs_um))
        .zip(reference)
        .position(|(reported, &r)| reported != r);
    match wrong {
        _ if cases.len() != models => Err(StoreError::invalid(
            field,
            format!(
                "has {} entries for the {models} held-out models replayed here",
                cases.len()
            ),
        )),
        Some(i) => Err(StoreError::invalid(
            format!("{field}[{i}].ref_mean_abs_um"),
            "is not REF on that model as the job's reference task replayed it",
        )),
        None => Ok(()),
    }
}

/// Refuses a replay of the schedule that is not on the models `models` (of `what`: the
/// perturbed or the held-out ones).
fn check_on_models(
    part: &ScheduleOnModels,
    models: std::ops::Range<usize>,
    field: &str,
    what: &str,
) -> Result<()> {
    if part.from != models.start {
        return Err(StoreError::invalid(
            format!("{field}.from"),
            format!(
                "is {}, the replays here start at model {}",
                part.from, models.start
            ),
        ));
    }
    check_means(
        &part.mean_abs_um,
        models.len(),
        &format!("{field}.mean_abs_um"),
        &format!("{what} replayed here"),
    )
}

/// Whether a job gets a robustness task: when the hand-over may keep segments as
/// they are (no `reconcile`), so the robustness task stitches the same schedule at the price of
/// the seam searches alone (none where every boundary is independent; on the whole impeller,
/// 14 inner seams, about 70 s, run beside the verify's own), and replays it beside the verify
/// task. With `reconcile` every differing segment would be searched again in full by both.
pub(super) fn has_robustness_task(reconcile: bool) -> bool {
    !reconcile
}

/// `text` as one JSON document of `T` and nothing after it (a result with trailing characters
/// would be stored as an artefact no one can read back).
fn parse<T: serde::de::DeserializeOwned>(text: &str, what: &str) -> Result<T> {
    let de = &mut serde_json::Deserializer::from_str(text);
    let value = serde_path_to_error::deserialize(&mut *de).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." {
            "result".to_string()
        } else {
            format!("result.{path}")
        };
        StoreError::invalid(field, format!("not a {what}: {}", e.into_inner()))
    })?;
    de.end()
        .map_err(|e| StoreError::invalid("result", format!("not a {what}: {e}")))?;
    Ok(value)
}

impl Store {
    async fn artifact_text(tx: &mut Transaction<'static, Any>, hash: &str) -> Result<String> {
        let body: Vec<u8> = sqlx::query_scalar("SELECT body FROM artifacts WHERE hash = $1")
            .bind(hash)
            .fetch_one(&mut **tx)
            .await?;
        String::from_utf8(body).map_err(|e| StoreError::Corrupt(format!("artefact {hash}: {e}")))
    }

    async fn job_spec(tx: &mut Transaction<'static, Any>, job_id: &str) -> Result<JobSpec> {
        let hash: String = sqlx::query_scalar("SELECT spec_hash FROM jobs WHERE id = $1")
            .bind(job_id)
            .fetch_one(&mut **tx)
            .await?;
        JobSpec::from_json(&Self::artifact_text(tx, &hash).await?)
            .map_err(|e| StoreError::Corrupt(format!("spec of job {job_id}: {e}")))
    }

    async fn prepared(
        tx: &mut Transaction<'static, Any>,
        job_id: &str,
    ) -> Result<PreparedArtifact> {
        let hash: Option<String> =
            sqlx::query_scalar("SELECT prepared_hash FROM jobs WHERE id = $1")
                .bind(job_id)
                .fetch_one(&mut **tx)
                .await?;
        let hash =
            hash.ok_or_else(|| StoreError::Corrupt(format!("job {job_id} is not prepared")))?;
        serde_json::from_str(&Self::artifact_text(tx, &hash).await?)
            .map_err(|e| StoreError::Corrupt(format!("prepared artefact of job {job_id}: {e}")))
    }

    /// Checks `result` against what the task must produce.
    pub(super) async fn check_result(
        &self,
        tx: &mut Transaction<'static, Any>,
        task: &LeasedTask,
        result: &str,
    ) -> Result<Checked> {
        match task.kind {
            TaskKind::Calibrate => {
                let descent: Descent = parse(result, "calibration descent")?;
                let start = task
                    .calibration_start
                    .and_then(|i| usize::try_from(i).ok())
                    .ok_or_else(|| {
                        StoreError::Corrupt(format!("task {} has no calibration start", task.id))
                    })?;
                let others = Self::descents(tx, &task.job_id).await?;
                checks::check_descent_of_job(&descent, start, &others)?;
                Ok(Checked::Calibrate)
            }
            TaskKind::Prepare => {
                let prepared: PreparedArtifact = parse(result, "prepared job")?;
                let spec = Self::job_spec(tx, &task.job_id).await?;
                checks::check_prepared(&spec, &prepared)?;
                let descents = Self::descents(tx, &task.job_id).await?;
                checks::check_joined_calibration(&spec, &prepared, &descents)?;
                Ok(Checked::Prepared(Box::new(prepared)))
            }
            TaskKind::Prepass => {
                let outcome: PrepassOutcome = parse(result, "pre-pass outcome")?;
                let base = Self::prepared(tx, &task.job_id).await?;
                checks::check_prepass(&outcome, task.member.as_deref(), &base)?;
                Ok(Checked::Prepass)
            }
            TaskKind::Reference => {
                let done: ReferenceOnModels = parse(result, "reference on the perturbed models")?;
                check_means(
                    &done.mean_abs_um,
                    robustness::cases().len(),
                    "result.mean_abs_um",
                    "perturbed models",
                )?;
                check_means(
                    &done.held_out_um,
                    heldout::variants().len(),
                    "result.held_out_um",
                    "held-out models",
                )?;
                Ok(Checked::Reference)
            }
            TaskKind::Robustness => {
                let done: RobustnessShare = parse(result, "robustness share")?;
                check_on_models(
                    &done.on_models,
                    0..TASK_MODELS,
                    "result.on_models",
                    "perturbed models",
                )?;
                let Some(held_out) = &done.held_out else {
                    return Err(StoreError::invalid(
                        "result.held_out",
                        "is missing: a robustness task replays the schedule on the last held-out \
                         models",
                    ));
                };
                check_on_models(
                    held_out,
                    TASK_HELD_OUT_FROM..heldout::variants().len(),
                    "result.held_out",
                    "held-out models",
                )?;
                let verified: Option<VerifyArtifact> =
                    Self::done_artifact(tx, &task.job_id, "verify").await?;
                if verified
                    .as_ref()
                    .is_some_and(|v| v.schedule.content_hash() != done.schedule)
                {
                    return Err(StoreError::invalid(
                        "result.schedule",
                        "is not the schedule the verify task stitched",
                    ));
                }
                Ok(Checked::Robustness(Box::new(done), verified.map(Box::new)))
            }
            TaskKind::Segment => {
                let done: SegmentResult = parse(result, "segment result")?;
                let own: SegmentSpec = task
                    .segment_json
                    .as_deref()
                    .map(serde_json::from_str)
                    .transpose()
                    .map_err(|e| StoreError::Corrupt(format!("segment of task {}: {e}", task.id)))?
                    .ok_or_else(|| {
                        StoreError::Corrupt(format!("task {} has no segment", task.id))
                    })?;
                checks::check_segment(&own, &done)?;
                Ok(Checked::Segment)
            }
            TaskKind::Verify => {
                let verified: VerifyArtifact = parse(result, "verification")?;
                let prepared = Self::prepared(tx, &task.job_id).await?;
                let samples = prepared.trajectory.len();
                let rows = &verified.schedule.rows;
                if rows.len() != samples {
                    return Err(StoreError::invalid(
                        "result.schedule.rows",
                        format!(
                            "has {} rows for the {samples} samples of the job",
                            rows.len()
                        ),
                    ));
                }
                let axes = verified.schedule.axes.len();
                if let Some(k) = rows.iter().position(|r| {
                    r.gains.len() != axes || r.gains.iter().flatten().any(|g| !g.is_finite())
                }) {
                    return Err(StoreError::invalid(
                        format!("result.schedule.rows[{k}].gains"),
                        format!("needs {axes} pairs of finite gains"),
                    ));
                }
                let segments: i64 = sqlx::query_scalar(
                    "SELECT COUNT(*) FROM tasks WHERE job_id = $1 AND kind = 'segment'",
                )
                .bind(&task.job_id)
                .fetch_one(&mut **tx)
                .await?;
                if verified.report.segments.count as i64 != segments {
                    return Err(StoreError::invalid(
                        "result.report.segments.count",
                        format!(
                            "is {}, the job has {segments} segments",
                            verified.report.segments.count
                        ),
                    ));
                }
                let reference: Option<ReferenceOnModels> =
                    Self::done_artifact(tx, &task.job_id, "reference").await?;
                let robustness_task = Self::task_state(tx, &task.job_id, "robustness")
                    .await?
                    .is_some();
                let mut share = None;
                match (&verified.on_models, robustness_task) {
                    (Some(part), true) => {
                        check_on_models(
                            part,
                            TASK_MODELS..robustness::cases().len(),
                            "result.on_models",
                            "perturbed models",
                        )?;
                        if verified.report.robustness.is_some() {
                            return Err(StoreError::invalid(
                                "result.report.robustness",
                                "is joined by the server from the job's robustness task",
                            ));
                        }
                        share =
                            Self::done_artifact::<RobustnessShare>(tx, &task.job_id, "robustness")
                                .await?;
                        if share
                            .as_ref()
                            .is_some_and(|r| verified.schedule.content_hash() != r.schedule)
                        {
                            return Err(StoreError::invalid(
                                "result.schedule",
                                "is not the schedule the robustness task replayed",
                            ));
                        }
                    }
                    (None, true) => {
                        return Err(StoreError::invalid(
                            "result.on_models",
                            "is missing: the job has a robustness task, and the verify task \
                             replays the schedule on the perturbed models that task does not",
                        ))
                    }
                    (Some(_), false) => {
                        return Err(StoreError::invalid(
                            "result.on_models",
                            "the job has no robustness task: the report's robustness is whole",
                        ))
                    }
                    (None, false) if verified.report.robustness.is_none() => {
                        return Err(StoreError::invalid(
                            "result.report.robustness",
                            "is missing: the job has no robustness task, so the verify replays \
                             the schedule on every perturbed model",
                        ))
                    }
                    (None, false) => {}
                }
                let held_out_cases =
                    match (&verified.held_out_part, robustness_task) {
                        (Some(part), true) => {
                            if verified.report.held_out.is_some() {
                                return Err(StoreError::invalid(
                                    "result.report.held_out",
                                    "is joined by the server from the job's robustness task",
                                ));
                            }
                            if part.cases.len() != TASK_HELD_OUT_FROM {
                                return Err(StoreError::invalid(
                                    "result.held_out_part.cases",
                                    format!(
                                        "has {} cases; the verify replays the first \
                                     {TASK_HELD_OUT_FROM} held-out models",
                                        part.cases.len()
                                    ),
                                ));
                            }
                            if part.floors_um.len() != heldout::variants().len() {
                                return Err(StoreError::invalid(
                                    "result.held_out_part.floors_um",
                                    "needs one floor per held-out model",
                                ));
                            }
                            (
                                &part.cases,
                                TASK_HELD_OUT_FROM,
                                "result.held_out_part.cases",
                            )
                        }
                        (None, true) => {
                            return Err(StoreError::invalid(
                                "result.held_out_part",
                                "is missing: the job has a robustness task, and the verify task \
                             replays the schedule on the held-out models that task does not",
                            ))
                        }
                        (Some(_), false) => return Err(StoreError::invalid(
                            "result.held_out_part",
                            "the job has no robustness task: the report's held-out figures are \
                             whole",
                        )),
                        (None, false) => {
                            match &verified.report.held_out {
                                Some(h) => (
                                    &h.cases,
                                    heldout::variants().len(),
                                    "result.report.held_out.cases",
                                ),
                                None => return Err(StoreError::invalid(
                                    "result.report.held_out",
                                    "is missing: the job has no robustness task, so the verify \
                                 replays the schedule on every held-out model",
                                )),
                            }
                        }
                    };
                if let Some(reference) = &reference {
                    let (cases, models, field) = held_out_cases;
                    check_held_out_reference(cases, models, field, &reference.held_out_um)?;
                }
                Ok(Checked::Verified(Box::new(verified), share.map(Box::new)))
            }
        }
    }

    /// Files a checked result (stored as `hash`) and moves the job on: what the completion means
    /// for the job is [`workflow::steps`]; this executes the steps.
    pub(super) async fn file_result(
        &self,
        tx: &mut Transaction<'static, Any>,
        task: &LeasedTask,
        checked: Checked,
        hash: &str,
        now: i64,
    ) -> Result<()> {
        let live = matches!(task.job_status, JobStatus::Queued | JobStatus::Running);
        let job = &task.job_id;
        // What the steps work on: the prepared job (as its artefact `hash`) and the verification.
        let mut prepared: Option<(PreparedArtifact, String)> = None;
        let mut finish: Option<(VerifyArtifact, Option<RobustnessShare>)> = None;
        let completed = match checked {
            Checked::Calibrate => Completed::Calibrate {
                pending: Self::pending(tx, job, "calibrate").await?,
            },
            Checked::Prepared(p) => {
                let prepasses = match p.prepass {
                    Some(_) => Vec::new(),
                    None => prepass_searches(&Self::job_spec(tx, job).await?.search),
                };
                prepared = Some((*p, hash.to_string()));
                Completed::Prepare { prepasses }
            }
            Checked::Prepass => Completed::Prepass {
                pending: Self::pending(tx, job, "prepass").await?,
            },
            Checked::Reference | Checked::Segment => Completed::SearchPart,
            Checked::Robustness(share, verified) => {
                let done = verified.is_some();
                finish = verified.map(|v| (*v, Some(*share)));
                Completed::Robustness { verified: done }
            }
            Checked::Verified(verified, share) => {
                let waits = verified.on_models.is_some() && share.is_none();
                finish = Some((*verified, share.map(|s| *s)));
                Completed::Verify { waits }
            }
        };
        for step in workflow::steps(completed, live) {
            match step {
                Step::MakeCalibrations(_) => {
                    unreachable!("calibrate tasks are made at submission")
                }
                Step::MakePrepare => self.make_prepare(tx, job).await?,
                Step::MakePrepasses(searches) => {
                    let (p, hash) = prepared.as_ref().expect("a prepare result");
                    self.make_prepasses(tx, job, &searches, p, hash, now)
                        .await?
                }
                Step::JoinPrepasses => prepared = Some(self.join_prepasses(tx, job, now).await?),
                Step::StartSearch => {
                    let (p, hash) = prepared.as_ref().expect("a prepared job");
                    self.start_search(tx, job, p, hash, now).await?
                }
                Step::UnblockVerify => Self::unblock_verify(tx, job, now).await?,
                Step::FinishJob => {
                    let (verified, share) = finish.take().expect("a verification");
                    self.finish_job(tx, task, verified, share, now).await?
                }
            }
        }
        Ok(())
    }

    /// The job's calibrate tasks, descents `0 .. n` ([`Step::MakeCalibrations`]), queued.
    pub(super) async fn make_calibrations(
        &self,
        tx: &mut Transaction<'static, Any>,
        job: &str,
        n: usize,
    ) -> Result<()> {
        for start in 0..n {
            sqlx::query(
                "INSERT INTO tasks (job_id, kind, state, priority, calibration_start, max_failures) \
                 SELECT id, 'calibrate', 'queued', priority, $1, $2 FROM jobs WHERE id = $3",
            )
            .bind(start as i64)
            .bind(self.policy.max_failures)
            .bind(job)
            .execute(&mut **tx)
            .await?;
        }
        Ok(())
    }

    /// The job's prepare task, queued ([`Step::MakePrepare`]).
    pub(super) async fn make_prepare(
        &self,
        tx: &mut Transaction<'static, Any>,
        job: &str,
    ) -> Result<()> {
        sqlx::query(
            "INSERT INTO tasks (job_id, kind, state, priority, max_failures) \
             SELECT id, 'prepare', 'queued', priority, $1 FROM jobs WHERE id = $2",
        )
        .bind(self.policy.max_failures)
        .bind(job)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// The descents of the job's calibrate tasks that are done, in start order.
    async fn descents(tx: &mut Transaction<'static, Any>, job: &str) -> Result<Vec<Descent>> {
        let hashes: Vec<String> = sqlx::query_scalar(
            "SELECT result_hash FROM tasks WHERE job_id = $1 AND kind = 'calibrate' \
             AND state = 'done' ORDER BY calibration_start",
        )
        .bind(job)
        .fetch_all(&mut **tx)
        .await?;
        Self::results_of(tx, &hashes, "descent").await
    }

    /// The job's tasks of `kind` not done yet.
    async fn pending(tx: &mut Transaction<'static, Any>, job: &str, kind: &str) -> Result<usize> {
        let pending: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM tasks WHERE job_id = $1 AND kind = $2 AND state != 'done'",
        )
        .bind(job)
        .bind(kind)
        .fetch_one(&mut **tx)
        .await?;
        Ok(pending as usize)
    }

    /// The results stored as `hashes`, each read as a `T` (`what` names it when one cannot be).
    async fn results_of<T: serde::de::DeserializeOwned>(
        tx: &mut Transaction<'static, Any>,
        hashes: &[String],
        what: &str,
    ) -> Result<Vec<T>> {
        let mut results = Vec::with_capacity(hashes.len());
        for h in hashes {
            results.push(
                serde_json::from_str::<T>(&Self::artifact_text(tx, h).await?)
                    .map_err(|e| StoreError::Corrupt(format!("{what} {h}: {e}")))?,
            );
        }
        Ok(results)
    }

    /// One pre-pass task per search (member order) and the reference task beside them; the job
    /// is prepared (`hash`: its artefact) with the restart point still to choose.
    async fn make_prepasses(
        &self,
        tx: &mut Transaction<'static, Any>,
        job: &str,
        searches: &[Option<oga_engine::search::Member>],
        prepared: &PreparedArtifact,
        hash: &str,
        now: i64,
    ) -> Result<()> {
        for member in searches {
            sqlx::query(
                "INSERT INTO tasks (job_id, kind, state, priority, member, max_failures) \
                 SELECT id, 'prepass', 'queued', priority, $1, $2 FROM jobs WHERE id = $3",
            )
            .bind(member.map(|m| m.name()))
            .bind(self.policy.max_failures)
            .bind(job)
            .execute(&mut **tx)
            .await?;
        }
        // After the pre-passes, so the longest work is claimed first.
        self.add_reference_task(tx, job).await?;
        sqlx::query(
            "UPDATE jobs SET prepared_hash = $1, ref_mean_um = $2, updated_ms = $3 \
             WHERE id = $4 AND phase = 'prepare'",
        )
        .bind(hash)
        .bind(prepared.ref_mean_abs_um)
        .bind(now)
        .bind(job)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// Joins every search's pre-pass, in the order the tasks were made (member order), as
    /// `oga-worker run` does, into the prepared job; returns it and its new artefact's hash.
    async fn join_prepasses(
        &self,
        tx: &mut Transaction<'static, Any>,
        job: &str,
        now: i64,
    ) -> Result<(PreparedArtifact, String)> {
        let hashes: Vec<String> = sqlx::query_scalar(
            "SELECT result_hash FROM tasks WHERE job_id = $1 AND kind = 'prepass' ORDER BY id",
        )
        .bind(job)
        .fetch_all(&mut **tx)
        .await?;
        let outcomes: Vec<PrepassOutcome> = Self::results_of(tx, &hashes, "pre-pass").await?;
        let outcome = combine_prepasses(outcomes)
            .ok_or_else(|| StoreError::Corrupt(format!("job {job} has no pre-pass")))?;
        let mut prepared = Self::prepared(tx, job).await?;
        prepared.restart = outcome.restart;
        prepared.prepass = Some(outcome);
        let body = serde_json::to_string(&prepared).expect("artefacts serialise");
        let joined = Self::put_artifact(tx, "application/json", body.as_bytes(), now).await?;
        Ok((prepared, joined))
    }

    /// The state of the job's task of `kind` (one of a kind), `None` when it has none.
    async fn task_state(
        tx: &mut Transaction<'static, Any>,
        job_id: &str,
        kind: &str,
    ) -> Result<Option<String>> {
        Ok(
            sqlx::query_scalar("SELECT state FROM tasks WHERE job_id = $1 AND kind = $2 LIMIT 1")
                .bind(job_id)
                .bind(kind)
                .fetch_optional(&mut **tx)
                .await?,
        )
    }

    /// The result of the job's task of `kind` (one of a kind) once it is done; `None` before.
    async fn done_artifact<T: serde::de::DeserializeOwned>(
        tx: &mut Transaction<'static, Any>,
        job_id: &str,
        kind: &str,
    ) -> Result<Option<T>> {
        let hash: Option<String> = sqlx::query_scalar(
            "SELECT result_hash FROM tasks WHERE job_id = $1 AND kind = $2 AND state = 'done' LIMIT 1",
        )
        .bind(job_id)
        .bind(kind)
        .fetch_optional(&mut **tx)
        .await?
        .flatten();
        let Some(hash) = hash else {
            return Ok(None);
        };
        serde_json::from_str(&Self::artifact_text(tx, &hash).await?)
            .map(Some)
            .map_err(|e| StoreError::Corrupt(format!("result {hash} of the {kind} task: {e}")))
    }

    /// Stores a verification as the job's report, schedule and plots and ends the job. With a
    /// robustness task (its `share`, checked against the verification), the report's robustness is
    /// first joined from REF and the schedule on the perturbed models: the reference task's, the
    /// robustness task's and the verify's own.
    async fn finish_job(
        &self,
        tx: &mut Transaction<'static, Any>,
        task: &LeasedTask,
        mut verified: VerifyArtifact,
        share: Option<RobustnessShare>,
        now: i64,
    ) -> Result<()> {
        if let Some(own) = verified.on_models.take() {
            let corrupt = |what: &str| StoreError::Corrupt(format!("job {}: {what}", task.job_id));
            let reference: ReferenceOnModels = Self::done_artifact(tx, &task.job_id, "reference")
                .await?
                .ok_or_else(|| corrupt("the reference task is not done"))?;
            let first = share.ok_or_else(|| corrupt("the robustness task is not done"))?;
            let nominal = verified.report.oga.improvement_pct;
            let joined = robustness::summarize(&reference, &[first.on_models, own], nominal);
            verified.report.robustness =
                Some(joined.ok_or_else(|| corrupt("the replays miss a perturbed model"))?);
            let models = heldout::variants().len();
            match (verified.held_out_part.take(), &first.held_out) {
                (Some(part), Some(rest)) if reference.held_out_um.len() == models => {
                    let joined = heldout::join(part, rest, &reference.held_out_um, nominal);
                    verified.report.held_out =
                        Some(joined.ok_or_else(|| corrupt("the replays miss a held-out model"))?);
                }
                // Stored before the protocol that made them: a robustness result (before 11)
                // replayed no held-out model, a reference result (before 8) has no REF there. The
                // job ends without held-out figures rather than not at all.
                (Some(_), _) => verified.report.held_out = None,
                (None, _) => {}
            }
        }
        let report = serde_json::to_string(&verified.report).expect("reports serialise");
        let report_hash =
            Self::put_artifact(tx, "application/json", report.as_bytes(), now).await?;
        let schedule = serde_json::to_string(&verified.schedule).expect("schedules serialise");
        let schedule_hash =
            Self::put_artifact(tx, "application/json", schedule.as_bytes(), now).await?;
        let figures_hash = match &verified.plots {
            Some(plots) => {
                let body = serde_json::to_string(plots).expect("plots serialise");
                Some(Self::put_artifact(tx, "application/json", body.as_bytes(), now).await?)
            }
            None => None,
        };
        sqlx::query("INSERT INTO results (job_id, report_hash, schedule_hash, figures_hash, created_ms) VALUES ($1, $2, $3, $4, $5)")
            .bind(&task.job_id)
            .bind(&report_hash)
            .bind(&schedule_hash)
            .bind(&figures_hash)
            .bind(now)
            .execute(&mut **tx)
            .await?;
        sqlx::query(
            "UPDATE jobs SET status = 'done', phase = 'finished', oga_mean_um = $1, ref_mean_um = $2, \
             updated_ms = $3, finished_ms = $3 WHERE id = $4 AND status = 'running'",
        )
        .bind(verified.report.oga.mean_abs_um)
        .bind(verified.report.reference.mean_abs_um)
        .bind(now)
        .bind(&task.job_id)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// Makes the job's reference task unless it has one.
    async fn add_reference_task(
        &self,
        tx: &mut Transaction<'static, Any>,
        job_id: &str,
    ) -> Result<()> {
        sqlx::query(
            "INSERT INTO tasks (job_id, kind, state, priority, max_failures) \
             SELECT id, 'reference', 'queued', priority, $1 FROM jobs WHERE id = $2 \
             AND NOT EXISTS (SELECT 1 FROM tasks WHERE job_id = $2 AND kind = 'reference')",
        )
        .bind(self.policy.max_failures)
        .bind(job_id)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// Makes the segment tasks of a prepared job (`hash`: its artefact, with the restart point
    /// final), its blocked verify task and, when [`has_robustness_task`], its blocked robustness
    /// task, and moves the job to the search ([`Step::StartSearch`]).
    async fn start_search(
        &self,
        tx: &mut Transaction<'static, Any>,
        job_id: &str,
        prepared: &PreparedArtifact,
        hash: &str,
        now: i64,
    ) -> Result<()> {
        let steps: i64 = prepared.segments.iter().map(|s| s.steps() as i64).sum();
        for s in &prepared.segments {
            sqlx::query(
                "INSERT INTO tasks (job_id, kind, state, priority, segment_json, max_failures, steps_total) \
                 SELECT id, 'segment', 'queued', priority, $1, $2, $3 FROM jobs WHERE id = $4",
            )
            .bind(serde_json::to_string(s).expect("segment specs serialise"))
            .bind(self.policy.max_failures)
            .bind(s.steps() as i64)
            .bind(job_id)
            .execute(&mut **tx)
            .await?;
        }
        self.add_reference_task(tx, job_id).await?;
        sqlx::query(
            "INSERT INTO tasks (job_id, kind, state, priority, max_failures) SELECT id, 'verify', 'blocked', priority, $1 FROM jobs WHERE id = $2",
        )
        .bind(self.policy.max_failures)
        .bind(job_id)
        .execute(&mut **tx)
        .await?;
        let spec = Self::job_spec(tx, job_id).await?;
        if has_robustness_task(spec.search.reconcile) {
            sqlx::query(
                "INSERT INTO tasks (job_id, kind, state, priority, max_failures) SELECT id, 'robustness', 'blocked', priority, $1 FROM jobs WHERE id = $2",
            )
            .bind(self.policy.max_failures)
            .bind(job_id)
            .execute(&mut **tx)
            .await?;
        }
        sqlx::query(
            "UPDATE jobs SET phase = 'search', prepared_hash = $1, steps_total = $2, ref_mean_um = $3, updated_ms = $4 \
             WHERE id = $5 AND phase = 'prepare'",
        )
        .bind(hash)
        .bind(steps)
        .bind(prepared.ref_mean_abs_um)
        .bind(now)
        .bind(job_id)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }
}
