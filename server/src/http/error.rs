//! The API's one error type: each variant documents its status, and every one becomes an
//! `application/problem+json` answer (RFC 9457) with a `detail` and, for a bad field, `field`.

use super::extract::MAX_URI_BYTES;
use crate::store::StoreError;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use oga_api::wire::Problem;
use oga_engine::program::quoted;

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
    /// 413: the body exceeds the route's `limit`, bytes.
    #[error("the body exceeds {limit} bytes")]
    TooLarge { limit: usize },
    /// 405: the route exists, the method does not.
    #[error("this method is not allowed here")]
    MethodNotAllowed,
    /// 414.
    #[error("the request URI exceeds {MAX_URI_BYTES} bytes")]
    UriTooLong,
    /// 422: an idempotency key reused with another body.
    #[error("the Idempotency-Key was used by this submitter with a different body or priority")]
    IdempotencyConflict,
    /// 503: the database cannot write (a full disk, a file-size limit); nothing was stored,
    /// and the request may be sent again once the storage is back.
    #[error("the server cannot store anything now ({0}); nothing of this request was stored")]
    Unavailable(String),
    /// 500: details are logged, never shown.
    #[error("internal error")]
    Internal(String),
}

/// Marks a response whose request failed for want of storage, so the router's layer records it
/// in the store ([`crate::store::Store::note_fault`]) and `/healthz` answers 503.
#[derive(Clone, Copy, Debug)]
pub(crate) struct StorageFault;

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
            ApiError::TooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            ApiError::UriTooLong => StatusCode::URI_TOO_LONG,
            ApiError::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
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
            ApiError::TooLarge { .. } => "body-too-large",
            ApiError::MethodNotAllowed => "method-not-allowed",
            ApiError::UriTooLong => "uri-too-long",
            ApiError::IdempotencyConflict => "idempotency-conflict",
            ApiError::Unavailable(_) => "storage-unavailable",
            ApiError::Internal(_) => "internal",
        }
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        if e.is_storage_fault() {
            return ApiError::Unavailable(e.to_string());
        }
        match e {
            StoreError::StaleLease => ApiError::StaleLease,
            StoreError::IdempotencyConflict => ApiError::IdempotencyConflict,
            StoreError::NotFound => ApiError::NotFound("resource".into()),
            StoreError::InvalidResult { field, message } => ApiError::Invalid { field, message },
            other => ApiError::Internal(other.to_string()),
        }
    }
}

impl From<oga_engine::error::FieldError> for ApiError {
    fn from(e: oga_engine::error::FieldError) -> Self {
        ApiError::Invalid {
            field: e.field,
            message: e.message,
        }
    }
}

/// Most characters of a problem's `detail`.
const DETAIL_CHARS: usize = 2_000;

/// `text` with every part between backticks or double quotes cut to
/// [`oga_engine::program::QUOTE_CHARS`] characters, and the whole to [`DETAIL_CHARS`]: a
/// problem quotes what a request said, it does not echo it (a 20 MB field name is not sent
/// back).
fn cut_quotes(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(open) = rest.find(['`', '"']) {
        let mark = rest[open..].chars().next().expect("found");
        out.push_str(&rest[..=open]);
        let after = &rest[open + 1..];
        let Some(close) = after.find(mark) else {
            out.push_str(&quoted(after));
            rest = "";
            break;
        };
        out.push_str(&quoted(&after[..close]));
        out.push(mark);
        rest = &after[close + 1..];
    }
    out.push_str(rest);
    if out.chars().nth(DETAIL_CHARS).is_some() {
        out = out.chars().take(DETAIL_CHARS).collect();
        out.push('…');
    }
    out
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        if let ApiError::Internal(detail) = &self {
            tracing::error!(%detail, "internal error");
        }
        let status = self.status();
        let field = match &self {
            ApiError::Invalid { field, .. } => {
                Some(field.split('.').map(quoted).collect::<Vec<_>>().join("."))
            }
            _ => None,
        };
        let problem = Problem {
            type_: format!("https://oga.invalid/problems/{}", self.slug()),
            title: status.canonical_reason().unwrap_or("error").to_string(),
            status: status.as_u16(),
            detail: match (&self, &field) {
                (ApiError::Invalid { message, .. }, Some(f)) => {
                    format!("{f}: {}", cut_quotes(message))
                }
                _ => cut_quotes(&self.to_string()),
            },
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
        if matches!(self, ApiError::Unavailable(_)) {
            response.extensions_mut().insert(StorageFault);
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("5"));
        }
        if status == StatusCode::UNAUTHORIZED {
            response
                .headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}

#[cfg(test)]
mod tests {
    use super::cut_quotes;

    #[test]
    fn a_problem_quotes_at_most_forty_characters_of_what_it_was_sent() {
        let long = "x".repeat(20_000_000);
        let detail = cut_quotes(&format!("unknown field `{long}`, expected one of `a`, `b`"));
        assert_eq!(
            detail,
            format!(
                "unknown field `{}…`, expected one of `a`, `b`",
                "x".repeat(40)
            )
        );
        let unclosed = cut_quotes(&format!("bad value \"{long}"));
        assert_eq!(unclosed, format!("bad value \"{}…", "x".repeat(40)));
        assert!(cut_quotes(&long).chars().count() <= 2_001);
    }
}
