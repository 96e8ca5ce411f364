//! `GET /metrics`: Prometheus text — queue depth per state, active leases, task durations.

use super::{ApiError, AppState, MetricsAuth};
use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;
use std::fmt::Write;

/// Prometheus metrics. With tokens configured it needs the metrics token (`OGA_METRICS_TOKEN`)
/// or the client token: queue depths tell who runs what in the workshop.
#[utoipa::path(get, path = "/metrics", tag = "service", security(("metrics" = []), ("client" = [])),
    responses((status = 200, description = "Prometheus text", body = String, content_type = "text/plain"),
               (status = 401, description = "No or an unknown token", body = oga_api::wire::Problem, content_type = "application/problem+json"),
               (status = 403, description = "The worker token", body = oga_api::wire::Problem, content_type = "application/problem+json")))]
pub(crate) async fn serve(
    State(state): State<AppState>,
    _: MetricsAuth,
) -> Result<impl IntoResponse, ApiError> {
    let mut out = String::new();
    let jobs = state.store.job_counts().await?;
    let tasks = state.store.task_counts(None).await?;
    let (leases, durations) = state.store.lease_and_duration_stats().await?;
    let _ = writeln!(
        out,
        "# HELP oga_jobs Jobs per status.\n# TYPE oga_jobs gauge"
    );
    for status in ["queued", "running", "done", "failed", "cancelled"] {
        let n = jobs.iter().find(|(s, _)| s == status).map_or(0, |j| j.1);
        let _ = writeln!(out, "oga_jobs{{status=\"{status}\"}} {n}");
    }
    let _ = writeln!(
        out,
        "# HELP oga_tasks Tasks per kind and state (queue depth).\n# TYPE oga_tasks gauge"
    );
    for (kind, st, n) in &tasks {
        let _ = writeln!(out, "oga_tasks{{kind=\"{kind}\",state=\"{st}\"}} {n}");
    }
    let _ = writeln!(out, "# HELP oga_leases_active Leases held by workers.\n# TYPE oga_leases_active gauge\noga_leases_active {leases}");
    let _ = writeln!(out, "# HELP oga_task_duration_seconds Wall time of finished tasks, first claim to result.\n# TYPE oga_task_duration_seconds summary");
    for (kind, n, secs) in &durations {
        let _ = writeln!(
            out,
            "oga_task_duration_seconds_count{{kind=\"{kind}\"}} {n}"
        );
        let _ = writeln!(
            out,
            "oga_task_duration_seconds_sum{{kind=\"{kind}\"}} {secs}"
        );
    }
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], out))
}
