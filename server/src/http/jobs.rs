//! The client side of the API: submit, list, show and cancel jobs; their schedules and reports.

use super::extract::{body_bytes, body_permit, parse_json, Path, Query, MAX_BODY_BYTES};
use super::{ApiError, AppState, BrowserAuth, ClientAuth};
use crate::progress::{phase_eta_s, SearchProgress};
use crate::store::{content_hash, JobRow, NewJob, Store};
use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use oga_api::spec::JobSpec;
use oga_api::wire::{
    JobLinks, JobList, JobStatus, JobView, Phase, Progress, ScheduleDoc, ScheduleFormat,
};
use serde::Deserialize;

/// The JSON of a job row.
pub async fn view(store: &Store, row: &JobRow) -> Result<JobView, ApiError> {
    let progress = store.progress(&row.id).await?;
    let phase_tasks = store.phase_tasks(&row.id, row.phase).await?;
    let (done, total) = (progress.done, progress.total.max(row.steps_total));
    let status = row.status;
    // The search phase's own rates: the prepare phase (planning, calibration, pre-pass), which
    // on a long part takes minutes, does not slow them down. The prepare and verify phases'
    // tasks are few and unlike each other: their workers' own estimates.
    let now = store.now_ms();
    let eta_s = match (status, row.phase) {
        (JobStatus::Running, Phase::Search) => SearchProgress { total, ..progress }.eta_s(now),
        (JobStatus::Running, phase @ (Phase::Prepare | Phase::Verify)) => {
            phase_eta_s(&store.unfinished_tasks(&row.id, phase).await?, now)
        }
        _ => None,
    };
    let base = format!("/v1/jobs/{}", row.id);
    Ok(JobView {
        id: row.id.clone(),
        name: row.name.clone(),
        submitter: row.submitter.clone(),
        status,
        phase: row.phase,
        case: row.search_case,
        priority: row.priority,
        progress: Progress {
            steps_done: done as u64,
            steps_total: total as u64,
        },
        phase_tasks,
        eta_s,
        ref_mean_abs_um: row.ref_mean_um,
        oga_mean_abs_um: row.oga_mean_um,
        error: row.error.clone(),
        created_ms: row.created_ms,
        updated_ms: row.updated_ms,
        links: JobLinks {
            schedule: format!("{base}/schedule"),
            report: format!("{base}/report"),
            page: format!("/jobs/{}", row.id),
            self_: base,
        },
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct SubmitQuery {
    priority: Option<i64>,
    submitter: Option<String>,
}

fn is_multipart(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.trim_start().starts_with("multipart/form-data"))
}

/// A spec body parsed and validated.
pub struct ValidSpec {
    pub spec: JobSpec,
    /// Its canonical JSON, as stored.
    pub canonical: String,
    /// Its calibrate tasks ([`JobSpec::calibration_descents_at_submission`]).
    pub calibration_descents: usize,
}

/// Parses and validates a spec body and counts its calibrate tasks; every failure names the
/// field.
pub fn validated_spec(body: &[u8]) -> Result<ValidSpec, ApiError> {
    let spec: JobSpec = parse_json(body)?;
    spec.validate()?;
    let calibration_descents = spec.calibration_descents_at_submission();
    let canonical = serde_json::to_string(&spec).expect("specs serialise");
    Ok(ValidSpec {
        spec,
        canonical,
        calibration_descents,
    })
}

/// Submit a job: a JSON spec, or `multipart/form-data` with a `program` file (APT/CL or G-code)
/// and an optional `spec` part (the JSON spec without `trajectory`). Honours `Idempotency-Key`:
/// a key is its submitter's; the same submitter, key, spec and priority return the same job
/// (200), the same key with another spec or priority is refused (422).
#[utoipa::path(post, path = "/v1/jobs", tag = "jobs",
    params(("priority" = Option<i64>, Query, minimum = -1000, maximum = 1000, description = "−1000 … 1000, higher first"),
           ("submitter" = Option<String>, Query, description = "who submits"),
           ("Idempotency-Key" = Option<String>, Header, description = "1 … 200 characters, scoped to the submitter; the same key, spec and priority return the same job")),
    request_body(description = "A job spec (JSON), or a multipart upload of a program",
        content((Object = "application/json"), (super::upload::ProgramUpload = "multipart/form-data"))),
    security(("client" = [])),
    responses((status = 202, description = "The job, created", body = JobView),
               (status = 200, description = "The job an idempotency key already created", body = JobView),
               (status = 400, description = "Malformed JSON", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 401, description = "No or an unknown token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 403, description = "The worker token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 413, description = "Body too large", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 422, description = "A field is invalid; `field` names it", body = oga_api::wire::Problem, content_type = "application/problem+json")))]
pub(crate) async fn submit(
    State(state): State<AppState>,
    _: ClientAuth,
    Query(query): Query<SubmitQuery>,
    headers: HeaderMap,
    req: Request,
) -> Result<Response, ApiError> {
    let key = headers.get("idempotency-key").map(|v| v.to_str());
    let key = match key {
        None => None,
        Some(Ok(k)) if !k.is_empty() && k.len() <= 200 => Some(k.to_string()),
        Some(_) => {
            return Err(ApiError::Invalid {
                field: "Idempotency-Key".into(),
                message: "must be 1 … 200 visible ASCII characters".into(),
            })
        }
    };
    let priority = query.priority.unwrap_or(0);
    if !(-1000..=1000).contains(&priority) {
        return Err(ApiError::Invalid {
            field: "priority".into(),
            message: "must lie in −1000 … 1000".into(),
        });
    }
    if query.submitter.as_deref().is_some_and(|s| s.len() > 200) {
        return Err(ApiError::Invalid {
            field: "submitter".into(),
            message: "must be at most 200 characters".into(),
        });
    }
    let body = if is_multipart(&headers) {
        let _permit = body_permit(&state, &headers, MAX_BODY_BYTES).await?;
        super::upload::spec_from_form(req).await?
    } else {
        body_bytes(req, &state, MAX_BODY_BYTES).await?.to_vec()
    };
    // Validation plans programs and checks a custom profile's stability: off the async threads.
    let ValidSpec {
        spec,
        canonical,
        calibration_descents,
    } = tokio::task::spawn_blocking(move || validated_spec(&body))
        .await
        .map_err(|e| ApiError::Internal(e.to_string()))??;
    let (row, created) = state
        .store
        .submit(NewJob {
            name: spec.name.as_deref(),
            submitter: query.submitter.as_deref(),
            priority,
            search_case: spec.search.case,
            spec_json: &canonical,
            idempotency_key: key.as_deref(),
            body_hash: &content_hash(canonical.as_bytes()),
            calibration_descents,
        })
        .await?;
    let view = view(&state.store, &row).await?;
    let status = if created {
        StatusCode::ACCEPTED
    } else {
        StatusCode::OK
    };
    let mut response = (status, axum::Json(&view)).into_response();
    response.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&view.links.self_).expect("ids are ASCII"),
    );
    Ok(response)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ListQuery {
    status: Option<JobStatus>,
    limit: Option<i64>,
    cursor: Option<String>,
}

/// A cursor `created_ms_id`, both parts required.
pub(crate) fn parse_cursor(c: &str) -> Result<(i64, String), ApiError> {
    let malformed = || ApiError::Invalid {
        field: "cursor".into(),
        message: "malformed cursor; pass `next_cursor` of the previous page".into(),
    };
    let (ms, id) = c.split_once('_').ok_or_else(malformed)?;
    if id.is_empty() || id.len() > 64 {
        return Err(malformed());
    }
    Ok((ms.parse().map_err(|_| malformed())?, id.to_string()))
}

/// List jobs, newest first.
#[utoipa::path(get, path = "/v1/jobs", tag = "jobs",
    params(("status" = Option<JobStatus>, Query, description = "only jobs of this status"),
           ("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "1 … 500, default 50"),
           ("cursor" = Option<String>, Query, description = "next_cursor of the previous page")),
    security(("client" = [])),
    responses((status = 200, description = "A page of jobs", body = JobList),
               (status = 401, description = "No or an unknown token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 403, description = "The worker token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 422, description = "A bad query parameter", body = oga_api::wire::Problem, content_type = "application/problem+json")))]
pub(crate) async fn list(
    State(state): State<AppState>,
    _: ClientAuth,
    Query(q): Query<ListQuery>,
) -> Result<axum::Json<JobList>, ApiError> {
    let limit = q.limit.unwrap_or(50);
    if !(1..=500).contains(&limit) {
        return Err(ApiError::Invalid {
            field: "limit".into(),
            message: "must lie in 1 … 500".into(),
        });
    }
    let after = q.cursor.as_deref().map(parse_cursor).transpose()?;
    let rows = state.store.jobs(q.status, after, limit).await?;
    let mut jobs = Vec::with_capacity(rows.len());
    for r in &rows {
        jobs.push(view(&state.store, r).await?);
    }
    let next_cursor = (rows.len() as i64 == limit).then(|| {
        let last = rows.last().expect("a full page");
        format!("{}_{}", last.created_ms, last.id)
    });
    Ok(axum::Json(JobList { jobs, next_cursor }))
}

pub(crate) async fn job_row_or_404(state: &AppState, id: &str) -> Result<JobRow, ApiError> {
    state
        .store
        .job(id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("job {id}")))
}

/// A job: status, phase, progress (steps done / total), ETA, REF and OGA metrics.
#[utoipa::path(get, path = "/v1/jobs/{id}", tag = "jobs", params(("id" = String, Path)),
    security(("client" = [])),
    responses((status = 200, description = "The job", body = JobView),
               (status = 401, description = "No or an unknown token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 403, description = "The worker token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 404, description = "No such job", body = oga_api::wire::Problem, content_type = "application/problem+json")))]
pub(crate) async fn job(
    State(state): State<AppState>,
    _: ClientAuth,
    Path(id): Path<String>,
) -> Result<axum::Json<JobView>, ApiError> {
    let row = job_row_or_404(&state, &id).await?;
    Ok(axum::Json(view(&state.store, &row).await?))
}

/// The job's spec as stored: validated and canonical, with its whole machine profile when it
/// was submitted with one (`machine.profile`, e.g. from `oga-worker profile merge`).
#[utoipa::path(get, path = "/v1/jobs/{id}/spec", tag = "jobs", params(("id" = String, Path)),
    security(("client" = [])),
    responses((status = 200, description = "The stored spec", content((Object = "application/json"))),
               (status = 401, description = "No or an unknown token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 403, description = "The worker token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 404, description = "No such job", body = oga_api::wire::Problem, content_type = "application/problem+json")))]
pub(crate) async fn spec(
    State(state): State<AppState>,
    _: ClientAuth,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let row = job_row_or_404(&state, &id).await?;
    let (media, body) = state
        .store
        .artifact(&row.spec_hash)
        .await?
        .ok_or_else(|| ApiError::Internal(format!("the spec of job {id} is missing")))?;
    Ok(([(header::CONTENT_TYPE, media)], body).into_response())
}

/// Cancel a job; its workers stop at their next heartbeat.
#[utoipa::path(delete, path = "/v1/jobs/{id}", tag = "jobs", params(("id" = String, Path)),
    security(("client" = [])),
    responses((status = 200, description = "The job", body = JobView),
               (status = 401, description = "No or an unknown token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 403, description = "The worker token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 404, description = "No such job", body = oga_api::wire::Problem, content_type = "application/problem+json")))]
pub(crate) async fn cancel(
    State(state): State<AppState>,
    _: ClientAuth,
    Path(id): Path<String>,
) -> Result<axum::Json<JobView>, ApiError> {
    job_row_or_404(&state, &id).await?;
    state.store.cancel(&id).await?;
    let row = job_row_or_404(&state, &id).await?;
    Ok(axum::Json(view(&state.store, &row).await?))
}

async fn result_artifact(state: &AppState, id: &str, schedule: bool) -> Result<Vec<u8>, ApiError> {
    let row = job_row_or_404(state, id).await?;
    let hashes = state.store.result_hashes(id).await?.ok_or_else(|| {
        ApiError::NotReady(format!(
            "job {id} is {}; its result is not ready",
            row.status.as_str()
        ))
    })?;
    let hash = if schedule {
        hashes.schedule
    } else {
        hashes.report
    };
    let (_, body) = state
        .store
        .artifact(&hash)
        .await?
        .ok_or_else(|| ApiError::Internal(format!("artefact {hash} missing")))?;
    Ok(body)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ScheduleQuery {
    format: Option<ScheduleFormat>,
    servo_period_s: Option<f64>,
    joints: Option<String>,
    /// The client token, for browsers (see [`BrowserAuth`]).
    #[allow(dead_code)]
    token: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct TokenQuery {
    #[allow(dead_code)]
    token: Option<String>,
}

/// Lines per streamed chunk of a `halstreamer` file.
const STREAM_CHUNK_LINES: usize = 4096;

/// The gain schedule: JSON; CSV (`format=csv` or `Accept: text/csv`); or for LinuxCNC the
/// `halstreamer` data file (`format=halstreamer`, streamed) and its HAL snippet (`format=hal`),
/// resampled to `servo_period_s` (default 0.001 s) for the axis → joint map `joints` (default
/// `x=0,y=1,z=2,a=3,c=4`).
#[utoipa::path(get, path = "/v1/jobs/{id}/schedule", tag = "jobs",
    params(("id" = String, Path), ("format" = Option<ScheduleFormat>, Query),
           ("servo_period_s" = Option<f64>, Query, minimum = 0.0001, maximum = 0.006, description = "LinuxCNC servo period, s (default 0.001, at most the IPO period)"),
           ("joints" = Option<String>, Query, description = "axis=joint pairs, e.g. y=1,z=2,a=3"),
           ("token" = Option<String>, Query, description = "client token, for browsers")),
    security(("client" = []), ()),
    responses((status = 200, description = "One row per IPO sample, or per servo period for halstreamer", content((ScheduleDoc = "application/json"), (String = "text/csv"), (String = "text/plain"))),
               (status = 401, description = "No or an unknown token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 403, description = "The worker token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 404, description = "No such job", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 409, description = "Not ready", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 422, description = "A bad query parameter", body = oga_api::wire::Problem, content_type = "application/problem+json")))]
pub(crate) async fn schedule(
    State(state): State<AppState>,
    _: BrowserAuth,
    Path(id): Path<String>,
    Query(q): Query<ScheduleQuery>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    use oga_api::export::{hal_snippet, halstreamer_chunks, JointMap};
    let wants_csv = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(prefers_csv);
    let format = q.format.unwrap_or(if wants_csv {
        ScheduleFormat::Csv
    } else {
        ScheduleFormat::Json
    });
    let servo = q.servo_period_s.unwrap_or(0.001);
    let map = match &q.joints {
        Some(j) => JointMap::parse(j)?,
        None => JointMap::identity(),
    };
    let body = result_artifact(&state, &id, true).await?;
    let doc: ScheduleDoc =
        serde_json::from_slice(&body).map_err(|e| ApiError::Internal(e.to_string()))?;
    check_export(&state, &id, &doc).await?;
    if format == ScheduleFormat::Json {
        return Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response());
    }
    // The parsed schedule is the one copy held from here on: long files are streamed.
    drop(body);
    match format {
        ScheduleFormat::Hal => {
            let text = hal_snippet(&doc, servo, &map, &format!("oga-{id}.halstreamer"))?;
            Ok(([(header::CONTENT_TYPE, "text/plain; charset=utf-8")], text).into_response())
        }
        ScheduleFormat::Csv => Ok(stream_chunks("text/csv; charset=utf-8", move |send| {
            for chunk in doc.csv_chunks(STREAM_CHUNK_LINES) {
                if !send(chunk) {
                    break;
                }
            }
        })),
        ScheduleFormat::Halstreamer => {
            // Checked here, streamed from a thread: a long file is never held whole.
            drop(halstreamer_chunks(&doc, servo, &map, STREAM_CHUNK_LINES)?);
            Ok(stream_chunks("text/plain; charset=utf-8", move |send| {
                let chunks = halstreamer_chunks(&doc, servo, &map, STREAM_CHUNK_LINES)
                    .expect("checked above");
                for chunk in chunks {
                    if !send(chunk) {
                        break;
                    }
                }
            }))
        }
        ScheduleFormat::Json => unreachable!("answered above"),
    }
}

/// The quality an `Accept` header gives `media` (`type/subtype`): that of the most specific range
/// that matches it (`type/subtype`, then `type/*`, then `*/*`; RFC 9110 §12.5.1), 0 when none
/// does.
fn quality(accept: &str, media: &str) -> f64 {
    let kind = media.split('/').next().unwrap_or("");
    let mut best: Option<(u8, f64)> = None;
    for range in accept.split(',') {
        let mut parts = range.split(';').map(str::trim);
        let name = parts.next().unwrap_or("").to_ascii_lowercase();
        let specificity = if name == media {
            3
        } else if name.strip_suffix("/*") == Some(kind) {
            2
        } else if name == "*/*" {
            1
        } else {
            continue;
        };
        let q = parts
            .filter_map(|p| p.split_once('='))
            .find(|(k, _)| k.trim().eq_ignore_ascii_case("q"))
            .and_then(|(_, v)| v.trim().parse::<f64>().ok())
            .filter(|q| (0.0..=1.0).contains(q))
            .unwrap_or(1.0);
        if best.is_none_or(|(s, _)| specificity > s) {
            best = Some((specificity, q));
        }
    }
    best.map_or(0.0, |(_, q)| q)
}

/// Whether an `Accept` header prefers CSV to JSON (JSON on a tie: it is the default).
fn prefers_csv(accept: &str) -> bool {
    let csv = quality(accept, "text/csv");
    csv > 0.0 && csv > quality(accept, "application/json")
}

/// Checks the gains an export writes against the job's profile once more
/// ([`crate::checks::check_gains`]): a stored schedule that fails is an internal error, never a
/// file for a machine.
async fn check_export(state: &AppState, id: &str, doc: &ScheduleDoc) -> Result<(), ApiError> {
    let spec = state
        .store
        .job_spec_text(id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("job {id}")))?;
    let spec = oga_api::spec::JobSpec::from_json(&spec)
        .map_err(|e| ApiError::Internal(format!("spec of job {id}: {e}")))?;
    // The profile's ranges as the job was run on them, not the whole spec validated again: a
    // finished job keeps its exports whatever a later version would refuse at submit.
    let profile = match spec.machine {
        oga_api::MachineSpec::Builtin(name) => oga_engine::profile::MachineProfile::builtin(&name)
            .ok_or_else(|| ApiError::Internal(format!("job {id}: unknown machine {name}")))?,
        oga_api::MachineSpec::Profile(p) => *p,
    };
    crate::checks::check_gains(doc, &profile)
        .map_err(|e| ApiError::Internal(format!("stored schedule of job {id}: {e}")))
}

/// A response streamed from a blocking thread: `produce` sends its chunks in order through
/// `send`, which answers `false` once the client went away.
fn stream_chunks(
    media: &'static str,
    produce: impl FnOnce(&mut dyn FnMut(String) -> bool) + Send + 'static,
) -> Response {
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<String, std::io::Error>>(4);
    tokio::task::spawn_blocking(move || {
        produce(&mut |chunk| tx.blocking_send(Ok(chunk)).is_ok());
    });
    let stream = tokio_stream::wrappers::ReceiverStream::new(rx);
    ([(header::CONTENT_TYPE, media)], Body::from_stream(stream)).into_response()
}

/// The report: metrics, constraint checks, segments, search summary.
#[utoipa::path(get, path = "/v1/jobs/{id}/report", tag = "jobs",
    params(("id" = String, Path), ("token" = Option<String>, Query, description = "client token, for browsers")),
    security(("client" = []), ()),
    responses((status = 200, description = "The report", body = oga_api::report::Report),
               (status = 401, description = "No or an unknown token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 403, description = "The worker token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 404, description = "No such job", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 409, description = "Not ready", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 422, description = "A bad query parameter", body = oga_api::wire::Problem, content_type = "application/problem+json")))]
pub(crate) async fn report(
    State(state): State<AppState>,
    _: BrowserAuth,
    Path(id): Path<String>,
    Query(_token): Query<TokenQuery>,
) -> Result<Response, ApiError> {
    let body = result_artifact(&state, &id, false).await?;
    Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response())
}

#[cfg(test)]
mod tests {
    use super::prefers_csv;

    #[test]
    fn accept_is_read_with_its_q_values() {
        assert!(prefers_csv("text/csv"));
        assert!(prefers_csv("application/json;q=0.5, text/csv"));
        assert!(prefers_csv("Text/CSV; Q=0.9, */*;q=0.1"));
        assert!(!prefers_csv("text/csv;q=0"));
        assert!(!prefers_csv("*/*"));
        assert!(!prefers_csv("text/csv;q=0.5, application/json"));
        assert!(!prefers_csv("text/*;q=0.4, application/*"));
        assert!(!prefers_csv("text/html"));
    }
}
