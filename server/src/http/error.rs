//! The API's one error type: each variant documents its status, and every one becomes an
//! `application/problem+json` answer (RFC 9457) with a `detail` and, for a bad field, `field`.

use super::extract::{MAX_BODY_BYTES, MAX_URI_BYTES};
use crate::store::StoreError;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use oga_api::wire::Problem;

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
    /// 405: the route exists, the method does not.
    #[error("this method is not allowed here")]
    MethodNotAllowed,
    /// 414.
    #[error("the request URI exceeds {MAX_URI_BYTES} bytes")]
    UriTooLong,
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
            ApiError::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            ApiError::UriTooLong => StatusCode::URI_TOO_LONG,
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
            ApiError::MethodNotAllowed => "method-not-allowed",
            ApiError::UriTooLong => "uri-too-long",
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
            StoreError::InvalidResult { field, message } => ApiError::Invalid { field, message },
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
