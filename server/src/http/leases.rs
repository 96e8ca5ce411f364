//! The worker side of the API: claim a task, heartbeat with checkpoints, deliver, fail or
//! release it, fetch artefacts. Every request after the claim names its lease (token and
//! attempt); the store refuses (409) anything from a lease that is no longer current.

use super::extract::{Json, Path, MAX_DELIVERY_BYTES};
use super::{ApiError, AppState, WorkerAuth};
use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use oga_api::wire::{
    Accepted, ClaimRequest, Complete, Fail, Heartbeat, HeartbeatReply, Lease, Problem, Release,
    TaskKind, MAX_REMAINING_S, WORKER_PROTOCOL,
};

type Problems = Problem;

fn check_host(name: &str) -> Result<(), ApiError> {
    if name.is_empty() || name.len() > 200 {
        return Err(ApiError::Invalid {
            field: "host".into(),
            message: "must be 1 … 200 characters".into(),
        });
    }
    Ok(())
}

/// A worker of another protocol could not run every lease this server hands out (an older
/// one fails to parse a newer kind, and each such lease would expire as a failure of its job),
/// so it gets none.
fn check_protocol(protocol: u32) -> Result<(), ApiError> {
    if protocol == WORKER_PROTOCOL {
        return Ok(());
    }
    let theirs = match protocol {
        0 => "none (a worker from before protocols)".to_string(),
        p => p.to_string(),
    };
    Err(ApiError::Invalid {
        field: "protocol".into(),
        message: format!(
            "this server leases work to workers of protocol {WORKER_PROTOCOL}, the worker \
             speaks {theirs}: run the oga-worker of the server's version"
        ),
    })
}

/// A claim key is 1–64 ASCII letters, digits or `-` (the schema's pattern).
fn check_claim_key(key: &str) -> Result<(), ApiError> {
    if key.is_empty()
        || key.len() > 64
        || !key.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-')
    {
        return Err(ApiError::Invalid {
            field: "claim_key".into(),
            message: "must be 1 … 64 letters, digits or `-`".into(),
        });
    }
    Ok(())
}

/// A lease token has 64 hex digits; anything else cannot be a current lease.
fn check_token(token: &str) -> Result<(), ApiError> {
    if token.len() != 64 || !token.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(ApiError::StaleLease);
    }
    Ok(())
}

/// Claim a task (worker token).
#[utoipa::path(post, path = "/v1/leases", tag = "leases", request_body = ClaimRequest,
    security(("worker" = [])),
    responses((status = 200, description = "A lease", body = Lease),
               (status = 204, description = "Nothing to do"),
               (status = 400, description = "Malformed JSON", body = Problems, content_type = "application/problem+json"),
               (status = 401, description = "No or an unknown token", body = Problems, content_type = "application/problem+json"),
               (status = 403, description = "The client token", body = Problems, content_type = "application/problem+json"),
               (status = 422, description = "A field is invalid", body = Problems, content_type = "application/problem+json")))]
pub(crate) async fn claim(
    State(state): State<AppState>,
    _: WorkerAuth,
    Json(req): Json<ClaimRequest>,
) -> Result<Response, ApiError> {
    if let Some(problem) = oga_api::wire::worker_name_problem(&req.worker) {
        return Err(ApiError::Invalid {
            field: "worker".into(),
            message: problem.into(),
        });
    }
    check_host(&req.host)?;
    check_protocol(req.protocol)?;
    if let Some(key) = &req.claim_key {
        check_claim_key(key)?;
    }
    match state
        .store
        .claim_keyed(&req.worker, &req.host, req.claim_key.as_deref())
        .await?
    {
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
            member: c.member,
            checkpoint_hash: c.checkpoint_hash,
            segment_results: c.segment_results,
            reference_result: c.reference_result,
            robustness_task: c.robustness_task,
            calibration_start: c.calibration_start,
            calibration_results: c.calibration_results,
        })
        .into_response()),
    }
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
        Some(
            kind @ (TaskKind::Calibrate
            | TaskKind::Prepare
            | TaskKind::Prepass
            | TaskKind::Reference
            | TaskKind::Robustness),
        ) => {
            return Err(ApiError::Invalid {
                field: "checkpoint".into(),
                message: format!("a {} task has no checkpoint", kind.as_str()),
            })
        }
        None => return Err(ApiError::StaleLease),
    }
    Ok(())
}

/// Extend a lease, report progress, store a checkpoint.
#[utoipa::path(post, path = "/v1/leases/{token}/heartbeat", tag = "leases", params(("token" = String, Path)),
    request_body = Heartbeat, security(("worker" = [])),
    responses((status = 200, description = "New expiry; `cancel` when the job was cancelled or failed", body = HeartbeatReply),
               (status = 400, description = "Malformed JSON", body = Problems, content_type = "application/problem+json"),
               (status = 401, description = "No or an unknown token", body = Problems, content_type = "application/problem+json"),
               (status = 403, description = "The client token", body = Problems, content_type = "application/problem+json"),
               (status = 409, description = "The lease is not current", body = Problems, content_type = "application/problem+json"),
               (status = 422, description = "A field is invalid", body = Problems, content_type = "application/problem+json")))]
pub(crate) async fn heartbeat(
    State(state): State<AppState>,
    _: WorkerAuth,
    Path(token): Path<String>,
    Json(hb): Json<Heartbeat>,
) -> Result<axum::Json<HeartbeatReply>, ApiError> {
    check_token(&token)?;
    if hb.steps_done > hb.steps_total || hb.steps_total > i64::MAX as u64 {
        return Err(ApiError::Invalid {
            field: "steps_done".into(),
            message: "exceeds steps_total".into(),
        });
    }
    if let Some(r) = hb.remaining_s {
        if !(0.0..=MAX_REMAINING_S).contains(&r) {
            return Err(ApiError::Invalid {
                field: "remaining_s".into(),
                message: format!("must be a number of seconds in 0 … {MAX_REMAINING_S:e}, got {r}"),
            });
        }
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
            hb.remaining_s,
            hb.checkpoint.as_deref(),
        )
        .await?;
    Ok(axum::Json(HeartbeatReply { expires_ms, cancel }))
}

/// Deliver a task's result; it is checked against what the server knows (the job's plan, the
/// profile's ranges, the schedule simulated again) before it is accepted.
#[utoipa::path(post, path = "/v1/leases/{token}/complete", tag = "leases", params(("token" = String, Path)),
    request_body = Complete, security(("worker" = [])),
    responses((status = 200, description = "Accepted", body = Accepted),
               (status = 400, description = "Malformed JSON", body = Problems, content_type = "application/problem+json"),
               (status = 401, description = "No or an unknown token", body = Problems, content_type = "application/problem+json"),
               (status = 403, description = "The client token", body = Problems, content_type = "application/problem+json"),
               (status = 409, description = "The lease is not current", body = Problems, content_type = "application/problem+json"),
               (status = 413, description = "Body too large", body = Problems, content_type = "application/problem+json"),
               (status = 422, description = "The result does not fit the task", body = Problems, content_type = "application/problem+json")))]
pub(crate) async fn complete(
    State(state): State<AppState>,
    _: WorkerAuth,
    Path(token): Path<String>,
    Json(c): Json<Complete, MAX_DELIVERY_BYTES>,
) -> Result<axum::Json<Accepted>, ApiError> {
    check_token(&token)?;
    let context = state
        .store
        .task_context(&token, c.attempt)
        .await?
        .ok_or(ApiError::StaleLease)?;
    // Planning and simulating take seconds on a long part: on a blocking thread, before the
    // store's write transaction.
    let result =
        tokio::task::spawn_blocking(move || crate::checks::check_delivery(&context, c.result))
            .await
            .map_err(|e| ApiError::Internal(format!("result check: {e}")))?
            .map_err(|refusal| match refusal {
                crate::checks::Refusal::Invalid(e) => ApiError::from(e),
                // Answered 500, which the worker retries: the task is not failed for the server's fault.
                crate::checks::Refusal::Server(e) => ApiError::Internal(e),
            })?;
    state.store.complete(&token, c.attempt, &result).await?;
    Ok(axum::Json(Accepted { accepted: true }))
}

/// Report a failure; retried with exponential backoff up to a limit.
#[utoipa::path(post, path = "/v1/leases/{token}/fail", tag = "leases", params(("token" = String, Path)),
    request_body = Fail, security(("worker" = [])),
    responses((status = 200, description = "Recorded", body = Accepted),
               (status = 400, description = "Malformed JSON", body = Problems, content_type = "application/problem+json"),
               (status = 401, description = "No or an unknown token", body = Problems, content_type = "application/problem+json"),
               (status = 403, description = "The client token", body = Problems, content_type = "application/problem+json"),
               (status = 409, description = "The lease is not current", body = Problems, content_type = "application/problem+json"),
               (status = 422, description = "A field is invalid", body = Problems, content_type = "application/problem+json")))]
pub(crate) async fn fail(
    State(state): State<AppState>,
    _: WorkerAuth,
    Path(token): Path<String>,
    Json(f): Json<Fail>,
) -> Result<axum::Json<Accepted>, ApiError> {
    check_token(&token)?;
    let error: String = f.error.chars().take(4000).collect();
    state
        .store
        .fail(&token, f.attempt, &error, f.retryable)
        .await?;
    Ok(axum::Json(Accepted { accepted: true }))
}

/// Give a task back with its checkpoint (worker shutting down).
#[utoipa::path(post, path = "/v1/leases/{token}/release", tag = "leases", params(("token" = String, Path)),
    request_body = Release, security(("worker" = [])),
    responses((status = 200, description = "Released", body = Accepted),
               (status = 400, description = "Malformed JSON", body = Problems, content_type = "application/problem+json"),
               (status = 401, description = "No or an unknown token", body = Problems, content_type = "application/problem+json"),
               (status = 403, description = "The client token", body = Problems, content_type = "application/problem+json"),
               (status = 409, description = "The lease is not current", body = Problems, content_type = "application/problem+json"),
               (status = 422, description = "A field is invalid", body = Problems, content_type = "application/problem+json")))]
pub(crate) async fn release(
    State(state): State<AppState>,
    _: WorkerAuth,
    Path(token): Path<String>,
    Json(r): Json<Release>,
) -> Result<axum::Json<Accepted>, ApiError> {
    check_token(&token)?;
    if let Some(c) = &r.checkpoint {
        check_checkpoint(&state, &token, r.attempt, c).await?;
    }
    state
        .store
        .release(&token, r.attempt, r.checkpoint.as_deref())
        .await?;
    Ok(axum::Json(Accepted { accepted: true }))
}

/// An artefact by its sha256.
#[utoipa::path(get, path = "/v1/artifacts/{hash}", tag = "leases", params(("hash" = String, Path, description = "64 hex digits")),
    security(("worker" = [])),
    responses((status = 200, description = "The artefact", content((Object = "application/json"))),
               (status = 401, description = "No or an unknown token", body = Problems, content_type = "application/problem+json"),
               (status = 403, description = "The client token", body = Problems, content_type = "application/problem+json"),
               (status = 404, description = "Unknown", body = Problems, content_type = "application/problem+json"),
               (status = 422, description = "Not a sha256", body = Problems, content_type = "application/problem+json")))]
pub(crate) async fn artifact(
    State(state): State<AppState>,
    _: WorkerAuth,
    Path(hash): Path<String>,
) -> Result<Response, ApiError> {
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
