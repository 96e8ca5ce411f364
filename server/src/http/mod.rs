//! The HTTP API (docs/model.md §13).
//!
//! - [`error`]: `ApiError`, every answer that is not a success, as problem+json.
//! - [`extract`]: body, query and path extractors whose rejections are problems; body limits.
//! - [`auth`]: the roles as typed extractors, checked before anything else of a request.
//! - [`jobs`]: the client side (submit, list, show, cancel, schedule, report).
//! - [`leases`]: the worker side (claim, heartbeat, complete, fail, release, artefacts).
//! - [`upload`]: a CAM program uploaded as `multipart/form-data`, turned into a job spec.
//! - [`pages`]: the queue and job pages (HTML, server-side SVG figures).
//! - [`metrics`], [`openapi`]: `/metrics` and `/v1/openapi.json`.

mod auth;
mod error;
mod extract;
pub(crate) mod jobs;
pub(crate) mod leases;
pub mod metrics;
pub mod openapi;
pub mod pages;
pub(crate) mod upload;

pub use auth::Tokens;
pub(crate) use auth::{BrowserAuth, ClientAuth, MetricsAuth, WorkerAuth};
pub use error::ApiError;
pub(crate) use extract::{Path, Query};
pub use extract::{MAX_BODY_BYTES, MAX_DELIVERY_BYTES, MAX_URI_BYTES};
pub(crate) use jobs::{job_row_or_404, parse_cursor};
pub use jobs::{validated_spec, view, ValidSpec};

use crate::store::Store;
use axum::extract::{DefaultBodyLimit, State};
use axum::routing::{get, post};
use axum::Router;
use std::sync::Arc;

/// Shared state of the handlers.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub tokens: Arc<Tokens>,
    /// How often workers should heartbeat, ms.
    pub heartbeat_ms: i64,
    /// Permits to read a large body (see [`extract`]).
    pub body_permits: Arc<tokio::sync::Semaphore>,
}

impl AppState {
    pub fn new(store: Store, tokens: Tokens, heartbeat_ms: i64) -> Self {
        AppState {
            store,
            tokens: Arc::new(tokens),
            heartbeat_ms,
            body_permits: Arc::new(tokio::sync::Semaphore::new(extract::BODY_PERMITS)),
        }
    }
}

/// The router of the whole API.
pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/v1/jobs", post(jobs::submit).get(jobs::list))
        .route("/v1/jobs/{id}", get(jobs::job).delete(jobs::cancel))
        .route("/v1/jobs/{id}/spec", get(jobs::spec))
        .route("/v1/jobs/{id}/schedule", get(jobs::schedule))
        .route("/v1/jobs/{id}/report", get(jobs::report))
        .route("/v1/leases", post(leases::claim))
        .route("/v1/leases/{token}/heartbeat", post(leases::heartbeat))
        .route(
            "/v1/leases/{token}/complete",
            post(leases::complete).layer(DefaultBodyLimit::max(MAX_DELIVERY_BYTES)),
        )
        .route("/v1/leases/{token}/fail", post(leases::fail))
        .route("/v1/leases/{token}/release", post(leases::release))
        .route("/v1/artifacts/{hash}", get(leases::artifact))
        .route("/v1/openapi.json", get(openapi::serve))
        .route("/healthz", get(healthz))
        .route("/", get(pages::queue))
        .route("/jobs/{id}", get(pages::job))
        .route("/metrics", get(metrics::serve))
        .fallback(|| async { ApiError::NotFound("route".into()) })
        .method_not_allowed_fallback(|| async { ApiError::MethodNotAllowed })
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .layer(axum::middleware::from_fn(extract::limit_uri))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            note_storage_faults,
        ))
        .with_state(state)
}

/// Records in the store every answer that failed for want of storage ([`error::StorageFault`]).
async fn note_storage_faults(
    State(state): State<AppState>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    let response = next.run(request).await;
    if response.extensions().get::<error::StorageFault>().is_some() {
        state
            .store
            .mark_write_fault("a request failed for want of storage");
    }
    response
}

/// Liveness and database check: 503 while the database does not answer or, after a write
/// failed for want of storage, until a write works again.
#[utoipa::path(get, path = "/healthz", tag = "service",
    responses((status = 200, description = "ok", body = String, content_type = "text/plain"),
               (status = 503, description = "The database cannot read or write", body = oga_api::wire::Problem, content_type = "application/problem+json")))]
pub(crate) async fn healthz(State(state): State<AppState>) -> Result<&'static str, ApiError> {
    let unhealthy = |e: crate::store::StoreError| ApiError::Unavailable(e.to_string());
    state.store.check_writes().await.map_err(unhealthy)?;
    state.store.job_counts().await.map_err(unhealthy)?;
    Ok("ok\n")
}
