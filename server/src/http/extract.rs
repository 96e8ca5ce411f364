//! Extractors whose every rejection is the API's own problem: a JSON body naming the bad field,
//! the query string and the path parameters; and the bounds on what a request may send.
//!
//! Bodies are read only after authentication (the auth extractors come first in every handler),
//! and at most [`BODY_PERMITS`] bodies larger than [`SMALL_BODY_BYTES`] (or of unknown length)
//! are read at once, so unauthenticated or concurrent large uploads cannot exhaust memory.

use super::{ApiError, AppState};
use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::{header, request::Parts, HeaderMap, StatusCode};
use axum::middleware::Next;
use axum::response::Response;
use serde::de::DeserializeOwned;

/// Largest request body accepted, bytes; but [`MAX_DELIVERY_BYTES`] for a task's result.
pub const MAX_BODY_BYTES: usize = 32 * 1024 * 1024;
/// Largest task result a worker may deliver (`POST /v1/leases/{token}/complete`), bytes. A
/// delivery grows with the part: a prepared trajectory is about 120 bytes per sample and a
/// verified schedule about 100, so a 30-minute part (300 000 samples) delivers some 36 MB.
pub const MAX_DELIVERY_BYTES: usize = 128 * 1024 * 1024;
/// Largest request URI accepted, bytes.
pub const MAX_URI_BYTES: usize = 8 * 1024;
/// A body up to this size is read without waiting for a permit, bytes.
pub const SMALL_BODY_BYTES: u64 = 1024 * 1024;
/// Larger bodies read at once.
pub const BODY_PERMITS: usize = 4;

/// A JSON body of at most `LIMIT` bytes whose every rejection is a problem naming the field.
/// A route with a larger `LIMIT` than [`MAX_BODY_BYTES`] also needs its own `DefaultBodyLimit`.
pub struct Json<T, const LIMIT: usize = MAX_BODY_BYTES>(pub T);

impl<T: DeserializeOwned, const LIMIT: usize> FromRequest<AppState> for Json<T, LIMIT> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        let bytes = body_bytes(req, state, LIMIT).await?;
        parse_json(&bytes).map(Json)
    }
}

/// The query string, deserialised; a bad one is a 422 problem with `field: "query"` (axum's own
/// extractor answers in plain text).
pub struct Query<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for Query<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        axum::extract::Query::try_from_uri(&parts.uri)
            .map(|q| Query(q.0))
            .map_err(|e| {
                let text = e.body_text();
                // serde_urlencoded names the parameter first: "…query string: format: …".
                let named = text
                    .strip_prefix("Failed to deserialize query string: ")
                    .and_then(|rest| rest.split_once(": "))
                    .filter(|(name, _)| {
                        !name.is_empty()
                            && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
                    });
                match named {
                    Some((field, message)) => ApiError::Invalid {
                        field: field.to_string(),
                        message: message.to_string(),
                    },
                    None => ApiError::Invalid {
                        field: "query".into(),
                        message: text,
                    },
                }
            })
    }
}

/// Path parameters; a bad one (not UTF-8, say) is a 422 problem with `field: "path"`.
pub struct Path<T>(pub T);

impl<T: DeserializeOwned + Send, S: Send + Sync> FromRequestParts<S> for Path<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        axum::extract::Path::<T>::from_request_parts(parts, state)
            .await
            .map(|p| Path(p.0))
            .map_err(|e| ApiError::Invalid {
                field: "path".into(),
                message: e.body_text(),
            })
    }
}

/// The announced length of a body, if any.
fn announced_length(headers: &HeaderMap) -> Option<u64> {
    headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok())
}

/// Refuses a body announced longer than `limit` bytes before any of it is read.
pub fn refuse_announced_oversize(headers: &HeaderMap, limit: usize) -> Result<(), ApiError> {
    if announced_length(headers).is_some_and(|n| n > limit as u64) {
        return Err(ApiError::TooLarge { limit });
    }
    Ok(())
}

/// A permit to read a large body (see the module documentation); `None` for a small one.
pub async fn body_permit(
    state: &AppState,
    headers: &HeaderMap,
    limit: usize,
) -> Result<Option<tokio::sync::OwnedSemaphorePermit>, ApiError> {
    refuse_announced_oversize(headers, limit)?;
    if announced_length(headers).is_some_and(|n| n <= SMALL_BODY_BYTES) {
        return Ok(None);
    }
    let permit = state
        .body_permits
        .clone()
        .acquire_owned()
        .await
        .map_err(|_| ApiError::Internal("the body permits are closed".into()))?;
    Ok(Some(permit))
}

/// Reads a whole body within `limit` bytes (the route's `DefaultBodyLimit` enforces it while
/// reading), holding a permit while it is large.
pub async fn body_bytes(req: Request, state: &AppState, limit: usize) -> Result<Bytes, ApiError> {
    let _permit = body_permit(state, req.headers(), limit).await?;
    Bytes::from_request(req, &()).await.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::TooLarge { limit }
        } else {
            ApiError::Malformed(e.body_text())
        }
    })
}

/// Parses JSON; malformed text is 400, a wrong field 422 naming its path.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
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

/// Refuses a URI longer than [`MAX_URI_BYTES`] with a 414 problem (longer ones than the HTTP
/// layer's own buffer never reach the router).
pub async fn limit_uri(req: Request, next: Next) -> Response {
    use axum::response::IntoResponse;
    if req.uri().to_string().len() > MAX_URI_BYTES {
        return ApiError::UriTooLong.into_response();
    }
    next.run(req).await
}
