//! The HTTP API (DESIGN §13): routes, authentication, problem+json errors.

use crate::store::{content_hash, JobRow, NewJob, Store, StoreError};
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, FromRequest, FromRequestParts, Path, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use oga_api::spec::JobSpec;
use oga_api::wire::{
    ClaimRequest, Complete, Fail, Heartbeat, HeartbeatReply, JobLinks, JobList, JobStatus, JobView,
    Lease, Problem, Progress, Release, ScheduleDoc, TaskKind,
};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use std::sync::Arc;
use subtle::ConstantTimeEq;

/// The query string, deserialised; a bad one is a 422 problem with `field: "query"` (axum's own
/// extractor answers in plain text).
pub(crate) struct Query<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for Query<T> {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        _: &S,
    ) -> Result<Self, Self::Rejection> {
        axum::extract::Query::try_from_uri(&parts.uri)
            .map(|q| Query(q.0))
            .map_err(|e| ApiError::Invalid {
                field: "query".into(),
                message: e.body_text(),
            })
    }
}

/// Largest request body accepted, bytes.
pub const MAX_BODY_BYTES: usize = 32 * 1024 * 1024;

/// Bearer tokens of the two roles; `None` disables authentication (loopback only).
#[derive(Clone, Debug, Default)]
pub struct Tokens {
    /// Submit, read, cancel.
    pub client: Option<String>,
    /// Lease endpoints.
    pub worker: Option<String>,
}

/// Shared state of the handlers.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub tokens: Arc<Tokens>,
    /// How often workers should heartbeat, ms.
    pub heartbeat_ms: i64,
}

/// Who may call an endpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Role {
    Client,
    Worker,
}

/// Every error of the API; each becomes an `application/problem+json` answer.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// 400: the body is not JSON at all.
    #[error("{0}")]
    Malformed(String),
    /// 422: a field is missing, unknown or out of range.
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    /// 401: no or an unknown bearer token.
    #[error("a valid bearer token is required")]
    Unauthorized,
    /// 403: a token of the other role.
    #[error("this token may not call this endpoint")]
    Forbidden,
    /// 404.
    #[error("{0} not found")]
    NotFound(String),
    /// 409: the lease is not the current one of its task.
    #[error("the lease is not current: it expired and was reclaimed, or the task is finished")]
    StaleLease,
    /// 409: the job's result is not ready.
    #[error("{0}")]
    NotReady(String),
    /// 413.
    #[error("the body exceeds {MAX_BODY_BYTES} bytes")]
    TooLarge,
    /// 422: an idempotency key reused with another body.
    #[error("the Idempotency-Key was used with a different body")]
    IdempotencyConflict,
    /// 500: details are logged, never shown.
    #[error("internal error")]
    Internal(String),
}

impl ApiError {
    fn status(&self) -> StatusCode {
        match self {
            ApiError::Malformed(_) => StatusCode::BAD_REQUEST,
            ApiError::Invalid { .. } | ApiError::IdempotencyConflict => {
                StatusCode::UNPROCESSABLE_ENTITY
            }
            ApiError::Unauthorized => StatusCode::UNAUTHORIZED,
            ApiError::Forbidden => StatusCode::FORBIDDEN,
            ApiError::NotFound(_) => StatusCode::NOT_FOUND,
            ApiError::StaleLease | ApiError::NotReady(_) => StatusCode::CONFLICT,
            ApiError::TooLarge => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    fn slug(&self) -> &'static str {
        match self {
            ApiError::Malformed(_) => "malformed-body",
            ApiError::Invalid { .. } => "invalid-field",
            ApiError::Unauthorized => "unauthorized",
            ApiError::Forbidden => "forbidden",
            ApiError::NotFound(_) => "not-found",
            ApiError::StaleLease => "stale-lease",
            ApiError::NotReady(_) => "not-ready",
            ApiError::TooLarge => "body-too-large",
            ApiError::IdempotencyConflict => "idempotency-conflict",
            ApiError::Internal(_) => "internal",
        }
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::StaleLease => ApiError::StaleLease,
            StoreError::IdempotencyConflict => ApiError::IdempotencyConflict,
            StoreError::NotFound => ApiError::NotFound("resource".into()),
            StoreError::InvalidResult(m) => ApiError::Invalid {
                field: "result".into(),
                message: m,
            },
            other => ApiError::Internal(other.to_string()),
        }
    }
}

impl From<oga_engine::profile::FieldError> for ApiError {
    fn from(e: oga_engine::profile::FieldError) -> Self {
        ApiError::Invalid {
            field: e.field,
            message: e.message,
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        if let ApiError::Internal(detail) = &self {
            tracing::error!(%detail, "internal error");
        }
        let status = self.status();
        let field = match &self {
            ApiError::Invalid { field, .. } => Some(field.clone()),
            _ => None,
        };
        let problem = Problem {
            type_: format!("https://oga.invalid/problems/{}", self.slug()),
            title: status.canonical_reason().unwrap_or("error").to_string(),
            status: status.as_u16(),
            detail: self.to_string(),
            field,
        };
        let mut response = (
            status,
            serde_json::to_string(&problem).expect("problems serialise"),
        )
            .into_response();
        response.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if status == StatusCode::UNAUTHORIZED {
            response
                .headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}

/// A JSON body whose every rejection is a problem naming the field.
pub struct Json<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for Json<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let bytes = body_bytes(req, state).await?;
        parse_json(&bytes).map(Json)
    }
}

/// Refuses an announced oversized body before any of it is read.
fn refuse_announced_oversize(headers: &HeaderMap) -> Result<(), ApiError> {
    let announced = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if announced.is_some_and(|n| n > MAX_BODY_BYTES as u64) {
        return Err(ApiError::TooLarge);
    }
    Ok(())
}

async fn body_bytes<S: Send + Sync>(req: Request, state: &S) -> Result<Bytes, ApiError> {
    refuse_announced_oversize(req.headers())?;
    Bytes::from_request(req, state).await.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::TooLarge
        } else {
            ApiError::Malformed(e.body_text())
        }
    })
}

fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    if let Err(e) = serde_json::from_slice::<serde::de::IgnoredAny>(bytes) {
        return Err(ApiError::Malformed(format!(
            "the body is not valid JSON: {e}"
        )));
    }
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        ApiError::Invalid {
            field: if path == "." { "body".into() } else { path },
            message: e.into_inner().to_string(),
        }
    })
}

fn constant_time_eq(a: &str, b: &str) -> bool {
    a.len() == b.len() && bool::from(a.as_bytes().ct_eq(b.as_bytes()))
}

pub(crate) fn authorize(state: &AppState, headers: &HeaderMap, role: Role) -> Result<(), ApiError> {
    let t = &state.tokens;
    let (own, other) = match role {
        Role::Client => (&t.client, &t.worker),
        Role::Worker => (&t.worker, &t.client),
    };
    let Some(own) = own else { return Ok(()) };
    let presented = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .ok_or(ApiError::Unauthorized)?;
    if constant_time_eq(presented, own) {
        Ok(())
    } else if other
        .as_deref()
        .is_some_and(|o| constant_time_eq(presented, o))
    {
        Err(ApiError::Forbidden)
    } else {
        Err(ApiError::Unauthorized)
    }
}

/// [`authorize`] for the client role, with the token also accepted from the query string
/// (`?token=…`), for what a browser opens: pages and the downloads they link.
pub(crate) fn authorize_or_query_token(
    state: &AppState,
    headers: &HeaderMap,
    token: Option<&str>,
) -> Result<(), ApiError> {
    let mut headers = headers.clone();
    if let Some(t) = token {
        let value =
            HeaderValue::from_str(&format!("Bearer {t}")).map_err(|_| ApiError::Unauthorized)?;
        headers.insert(header::AUTHORIZATION, value);
    }
    authorize(state, &headers, Role::Client)
}

/// The router of the whole API.
pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/v1/jobs", post(submit).get(list))
        .route("/v1/jobs/{id}", get(job).delete(cancel))
        .route("/v1/jobs/{id}/schedule", get(schedule))
        .route("/v1/jobs/{id}/report", get(report))
        .route("/v1/leases", post(claim))
        .route("/v1/leases/{token}/heartbeat", post(heartbeat))
        .route("/v1/leases/{token}/complete", post(complete))
        .route("/v1/leases/{token}/fail", post(fail))
        .route("/v1/leases/{token}/release", post(release))
        .route("/v1/artifacts/{hash}", get(artifact))
        .route("/v1/openapi.json", get(crate::openapi::serve))
        .route("/healthz", get(healthz))
        .route("/", get(crate::pages::queue))
        .route("/jobs/{id}", get(crate::pages::job))
        .route("/metrics", get(crate::metrics::serve))
        .fallback(|| async { ApiError::NotFound("route".into()) })
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .with_state(state)
}

/// The JSON of a job row.
pub async fn view(store: &Store, row: &JobRow) -> Result<JobView, ApiError> {
    let (done, total) = store.progress(&row.id).await?;
    let total = total.max(row.steps_total);
    let status = JobStatus::parse(&row.status)
        .ok_or_else(|| ApiError::Internal(format!("status {}", row.status)))?;
    let eta_s = match (row.started_ms, status) {
        (Some(started), JobStatus::Running) if done > 0 && total > done => {
            let elapsed = (crate::store::now_ms() - started) as f64 / 1000.0;
            Some(elapsed * (total - done) as f64 / done as f64)
        }
        _ => None,
    };
    let base = format!("/v1/jobs/{}", row.id);
    Ok(JobView {
        id: row.id.clone(),
        name: row.name.clone(),
        submitter: row.submitter.clone(),
        status,
        phase: row.phase.clone(),
        case: row.search_case.clone(),
        priority: row.priority,
        progress: Progress {
            steps_done: done as u64,
            steps_total: total as u64,
        },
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

/// Parses and validates a spec body; every failure names the field.
pub fn validated_spec(body: &[u8]) -> Result<(JobSpec, String), ApiError> {
    let spec: JobSpec = parse_json(body)?;
    spec.validate()?;
    let canonical = serde_json::to_string(&spec).expect("specs serialise");
    Ok((spec, canonical))
}

/// Submit a job: a JSON spec, or `multipart/form-data` with a `program` file (APT/CL or G-code)
/// and an optional `spec` part (the JSON spec without `trajectory`). Honours `Idempotency-Key`:
/// the same key and spec return the same job (200), the same key with another spec is refused
/// (422).
#[utoipa::path(post, path = "/v1/jobs", params(("priority" = Option<i64>, Query, description = "−1000 … 1000, higher first"), ("submitter" = Option<String>, Query, description = "who submits")),
    responses((status = 202, description = "The job, created"), (status = 200, description = "The job an idempotency key already created"), (status = 400, description = "Malformed JSON"), (status = 413, description = "Body too large"), (status = 422, description = "A field is invalid; `field` names it")))]
pub(crate) async fn submit(
    State(state): State<AppState>,
    Query(query): Query<SubmitQuery>,
    headers: HeaderMap,
    req: Request,
) -> Result<Response, ApiError> {
    authorize(&state, &headers, Role::Client)?;
    let (spec, canonical) = if is_multipart(&headers) {
        refuse_announced_oversize(&headers)?;
        validated_spec(&crate::upload::spec_from_form(req).await?)?
    } else {
        validated_spec(&body_bytes(req, &()).await?)?
    };
    let key = headers.get("idempotency-key").and_then(|v| v.to_str().ok());
    if key.is_some_and(|k| k.is_empty() || k.len() > 200) {
        return Err(ApiError::Invalid {
            field: "Idempotency-Key".into(),
            message: "must be 1 … 200 characters".into(),
        });
    }
    let priority = query.priority.unwrap_or(0);
    if !(-1000..=1000).contains(&priority) {
        return Err(ApiError::Invalid {
            field: "priority".into(),
            message: "must lie in −1000 … 1000".into(),
        });
    }
    let (row, created) = state
        .store
        .submit(NewJob {
            name: spec.name.as_deref(),
            submitter: query.submitter.as_deref(),
            priority,
            search_case: spec.search.case.name(),
            spec_json: &canonical,
            idempotency_key: key,
            body_hash: &content_hash(canonical.as_bytes()),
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
    status: Option<String>,
    limit: Option<i64>,
    cursor: Option<String>,
}

/// List jobs, newest first.
#[utoipa::path(get, path = "/v1/jobs", params(("status" = Option<String>, Query, description = "queued | running | done | failed | cancelled"), ("limit" = Option<i64>, Query, description = "1 … 500"), ("cursor" = Option<String>, Query, description = "next_cursor of the previous page")),
    responses((status = 200, description = "A page of jobs")))]
pub(crate) async fn list(
    State(state): State<AppState>,
    headers: HeaderMap,
    Query(q): Query<ListQuery>,
) -> Result<axum::Json<JobList>, ApiError> {
    authorize(&state, &headers, Role::Client)?;
    if let Some(s) = &q.status {
        if JobStatus::parse(s).is_none() {
            return Err(ApiError::Invalid {
                field: "status".into(),
                message: format!("`{s}` is not one of queued, running, done, failed, cancelled"),
            });
        }
    }
    let limit = q.limit.unwrap_or(50);
    if !(1..=500).contains(&limit) {
        return Err(ApiError::Invalid {
            field: "limit".into(),
            message: "must lie in 1 … 500".into(),
        });
    }
    let after = match &q.cursor {
        None => None,
        Some(c) => {
            let (ms, id) = c.split_once('_').ok_or(ApiError::Invalid {
                field: "cursor".into(),
                message: "malformed cursor".into(),
            })?;
            Some((
                ms.parse().map_err(|_| ApiError::Invalid {
                    field: "cursor".into(),
                    message: "malformed cursor".into(),
                })?,
                id.to_string(),
            ))
        }
    };
    let rows = state.store.jobs(q.status.as_deref(), after, limit).await?;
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
#[utoipa::path(get, path = "/v1/jobs/{id}", params(("id" = String, Path)), responses((status = 200, description = "The job"), (status = 404, description = "No such job")))]
pub(crate) async fn job(
    State(state): State<AppState>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<axum::Json<JobView>, ApiError> {
    authorize(&state, &headers, Role::Client)?;
    let row = job_row_or_404(&state, &id).await?;
    Ok(axum::Json(view(&state.store, &row).await?))
}

/// Cancel a job; its workers stop at their next heartbeat.
#[utoipa::path(delete, path = "/v1/jobs/{id}", params(("id" = String, Path)), responses((status = 200, description = "The job")))]
pub(crate) async fn cancel(
    State(state): State<AppState>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<axum::Json<JobView>, ApiError> {
    authorize(&state, &headers, Role::Client)?;
    job_row_or_404(&state, &id).await?;
    state.store.cancel(&id).await?;
    let row = job_row_or_404(&state, &id).await?;
    Ok(axum::Json(view(&state.store, &row).await?))
}

async fn result_artifact(state: &AppState, id: &str, schedule: bool) -> Result<Vec<u8>, ApiError> {
    let row = job_row_or_404(state, id).await?;
    let (report, sched) = state.store.result(id).await?.ok_or_else(|| {
        ApiError::NotReady(format!(
            "job {id} is {}; its result is not ready",
            row.status
        ))
    })?;
    let hash = if schedule { sched } else { report };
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
    format: Option<String>,
    servo_period_s: Option<f64>,
    joints: Option<String>,
    /// The client token, for browsers (see [`authorize_or_query_token`]).
    token: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct TokenQuery {
    token: Option<String>,
}

/// The gain schedule: JSON; CSV (`format=csv` or `Accept: text/csv`); or for LinuxCNC the
/// `halstreamer` data file (`format=halstreamer`) and its HAL snippet (`format=hal`), resampled
/// to `servo_period_s` (default 0.001 s) for the axis → joint map `joints` (default
/// `x=0,y=1,z=2,a=3,c=4`).
#[utoipa::path(get, path = "/v1/jobs/{id}/schedule", params(("id" = String, Path), ("format" = Option<String>, Query, description = "json | csv | halstreamer | hal"), ("servo_period_s" = Option<f64>, Query, description = "LinuxCNC servo period, s (default 0.001)"), ("joints" = Option<String>, Query, description = "axis=joint pairs, e.g. y=1,z=2,a=3"), ("token" = Option<String>, Query, description = "client token, for browsers")), responses((status = 200, description = "One row per IPO sample, or per servo period for halstreamer"), (status = 409, description = "Not ready"), (status = 422, description = "A bad query parameter")))]
pub(crate) async fn schedule(
    State(state): State<AppState>,
    headers: HeaderMap,
    Path(id): Path<String>,
    Query(q): Query<ScheduleQuery>,
) -> Result<Response, ApiError> {
    use oga_api::export::{hal_snippet, halstreamer, JointMap};
    authorize_or_query_token(&state, &headers, q.token.as_deref())?;
    let wants_csv = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.contains("text/csv"));
    let format = q
        .format
        .as_deref()
        .unwrap_or(if wants_csv { "csv" } else { "json" });
    if !["json", "csv", "halstreamer", "hal"].contains(&format) {
        return Err(ApiError::Invalid {
            field: "format".into(),
            message: format!("`{format}` is not json, csv, halstreamer or hal"),
        });
    }
    let body = result_artifact(&state, &id, true).await?;
    if format == "json" {
        return Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response());
    }
    let doc: ScheduleDoc =
        serde_json::from_slice(&body).map_err(|e| ApiError::Internal(e.to_string()))?;
    let servo = q.servo_period_s.unwrap_or(0.001);
    let map = match &q.joints {
        Some(j) => JointMap::parse(j)?,
        None => JointMap::identity(),
    };
    let text = match format {
        "csv" => doc.to_csv(),
        "halstreamer" => halstreamer(&doc, servo, &map)?,
        _ => hal_snippet(&doc, servo, &map, &format!("oga-{id}.halstreamer"))?,
    };
    let media = if format == "csv" {
        "text/csv; charset=utf-8"
    } else {
        "text/plain; charset=utf-8"
    };
    Ok(([(header::CONTENT_TYPE, media)], text).into_response())
}

/// The report: metrics, constraint checks, per-step search log summary.
#[utoipa::path(get, path = "/v1/jobs/{id}/report", params(("id" = String, Path), ("token" = Option<String>, Query, description = "client token, for browsers")), responses((status = 200, description = "The report"), (status = 409, description = "Not ready")))]
pub(crate) async fn report(
    State(state): State<AppState>,
    headers: HeaderMap,
    Path(id): Path<String>,
    Query(q): Query<TokenQuery>,
) -> Result<Response, ApiError> {
    authorize_or_query_token(&state, &headers, q.token.as_deref())?;
    let body = result_artifact(&state, &id, false).await?;
    Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response())
}

fn check_worker_name(name: &str, field: &str) -> Result<(), ApiError> {
    if name.is_empty() || name.len() > 200 {
        return Err(ApiError::Invalid {
            field: field.into(),
            message: "must be 1 … 200 characters".into(),
        });
    }
    Ok(())
}

/// Claim a task (worker token).
#[utoipa::path(post, path = "/v1/leases", responses((status = 200, description = "A lease"), (status = 204, description = "Nothing to do")))]
pub(crate) async fn claim(
    State(state): State<AppState>,
    headers: HeaderMap,
    Json(req): Json<ClaimRequest>,
) -> Result<Response, ApiError> {
    authorize(&state, &headers, Role::Worker)?;
    check_worker_name(&req.worker, "worker")?;
    check_worker_name(&req.host, "host")?;
    match state.store.claim(&req.worker, &req.host).await? {
        None => Ok(StatusCode::NO_CONTENT.into_response()),
        Some(c) => Ok(axum::Json(Lease {
            token: c.token,
            attempt: c.attempt,
            expires_ms: c.expires_ms,
            heartbeat_ms: state.heartbeat_ms,
            task_id: c.task_id,
            job_id: c.job_id,
            kind: c.kind,
            spec_hash: c.spec_hash,
            prepared_hash: c.prepared_hash,
            segment: c.segment,
            checkpoint_hash: c.checkpoint_hash,
            segment_results: c.segment_results,
        })
        .into_response()),
    }
}

fn check_token(token: &str) -> Result<(), ApiError> {
    if token.len() != 64 || !token.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(ApiError::StaleLease);
    }
    Ok(())
}

/// Extend a lease, report progress, store a checkpoint.
#[utoipa::path(post, path = "/v1/leases/{token}/heartbeat", params(("token" = String, Path)), responses((status = 200, description = "New expiry; `cancel` when the job was cancelled"), (status = 409, description = "The lease is not current")))]
pub(crate) async fn heartbeat(
    State(state): State<AppState>,
    headers: HeaderMap,
    Path(token): Path<String>,
    Json(hb): Json<Heartbeat>,
) -> Result<axum::Json<HeartbeatReply>, ApiError> {
    authorize(&state, &headers, Role::Worker)?;
    check_token(&token)?;
    if hb.steps_done > hb.steps_total {
        return Err(ApiError::Invalid {
            field: "steps_done".into(),
            message: "exceeds steps_total".into(),
        });
    }
    if let Some(c) = &hb.checkpoint {
        check_checkpoint(&state, &token, hb.attempt, c).await?;
    }
    let (expires_ms, cancel) = state
        .store
        .heartbeat(
            &token,
            hb.attempt,
            (hb.steps_done as i64, hb.steps_total as i64),
            hb.checkpoint.as_deref(),
        )
        .await?;
    Ok(axum::Json(HeartbeatReply { expires_ms, cancel }))
}

/// Deliver a task's result.
#[utoipa::path(post, path = "/v1/leases/{token}/complete", params(("token" = String, Path)), responses((status = 200, description = "Accepted"), (status = 409, description = "The lease is not current")))]
pub(crate) async fn complete(
    State(state): State<AppState>,
    headers: HeaderMap,
    Path(token): Path<String>,
    Json(c): Json<Complete>,
) -> Result<axum::Json<serde_json::Value>, ApiError> {
    authorize(&state, &headers, Role::Worker)?;
    check_token(&token)?;
    state.store.complete(&token, c.attempt, &c.result).await?;
    Ok(axum::Json(serde_json::json!({"accepted": true})))
}

/// Report a failure; retried with exponential backoff up to a limit.
#[utoipa::path(post, path = "/v1/leases/{token}/fail", params(("token" = String, Path)), responses((status = 200, description = "Recorded"), (status = 409, description = "The lease is not current")))]
pub(crate) async fn fail(
    State(state): State<AppState>,
    headers: HeaderMap,
    Path(token): Path<String>,
    Json(f): Json<Fail>,
) -> Result<axum::Json<serde_json::Value>, ApiError> {
    authorize(&state, &headers, Role::Worker)?;
    check_token(&token)?;
    let error: String = f.error.chars().take(4000).collect();
    state
        .store
        .fail(&token, f.attempt, &error, f.retryable)
        .await?;
    Ok(axum::Json(serde_json::json!({"accepted": true})))
}

/// Refuses a checkpoint that is not the engine's state of the lease's own kind of task.
async fn check_checkpoint(
    state: &AppState,
    token: &str,
    attempt: i64,
    checkpoint: &str,
) -> Result<(), ApiError> {
    match state.store.lease_kind(token, attempt).await? {
        Some(TaskKind::Segment) => {
            oga_engine::search::Checkpoint::from_json(checkpoint)?;
        }
        Some(TaskKind::Verify) => {
            oga_engine::search::HandOverCheckpoint::from_json(checkpoint)?;
        }
        Some(TaskKind::Prepare) => {
            return Err(ApiError::Invalid {
                field: "checkpoint".into(),
                message: "a prepare task has no checkpoint".into(),
            })
        }
        None => return Err(ApiError::StaleLease),
    }
    Ok(())
}

/// Give a task back with its checkpoint (worker shutting down).
#[utoipa::path(post, path = "/v1/leases/{token}/release", params(("token" = String, Path)), responses((status = 200, description = "Released"), (status = 409, description = "The lease is not current")))]
pub(crate) async fn release(
    State(state): State<AppState>,
    headers: HeaderMap,
    Path(token): Path<String>,
    Json(r): Json<Release>,
) -> Result<axum::Json<serde_json::Value>, ApiError> {
    authorize(&state, &headers, Role::Worker)?;
    check_token(&token)?;
    if let Some(c) = &r.checkpoint {
        check_checkpoint(&state, &token, r.attempt, c).await?;
    }
    state
        .store
        .release(&token, r.attempt, r.checkpoint.as_deref())
        .await?;
    Ok(axum::Json(serde_json::json!({"accepted": true})))
}

/// An artefact by its sha256.
#[utoipa::path(get, path = "/v1/artifacts/{hash}", params(("hash" = String, Path)), responses((status = 200, description = "The artefact"), (status = 404, description = "Unknown")))]
pub(crate) async fn artifact(
    State(state): State<AppState>,
    headers: HeaderMap,
    Path(hash): Path<String>,
) -> Result<Response, ApiError> {
    authorize(&state, &headers, Role::Worker)?;
    if hash.len() != 64 || !hash.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(ApiError::Invalid {
            field: "hash".into(),
            message: "must be 64 hex digits (sha256)".into(),
        });
    }
    let (media, body) = state
        .store
        .artifact(&hash)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("artefact {hash}")))?;
    Ok((
        [
            (header::CONTENT_TYPE, media),
            (
                header::CACHE_CONTROL,
                "public, max-age=31536000, immutable".to_string(),
            ),
        ],
        body,
    )
        .into_response())
}

/// Liveness and database check.
#[utoipa::path(get, path = "/healthz", responses((status = 200, description = "ok")))]
pub(crate) async fn healthz(State(state): State<AppState>) -> Result<&'static str, ApiError> {
    state.store.job_counts().await?;
    Ok("ok\n")
}
