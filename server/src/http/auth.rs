//! Bearer-token authentication as typed extractors. A handler names its role in its arguments
//! (`ClientAuth`, `WorkerAuth`, `BrowserAuth`, `MetricsAuth`) before its path, query and body
//! extractors, so a request without the right token is refused before anything else of it is
//! parsed or read.
//!
//! No tokens configured ⇒ open (allowed on loopback only, see [`crate::check_exposure`]); with
//! tokens, no or an unknown bearer ⇒ 401, the other role's token ⇒ 403.

use super::{ApiError, AppState};
use axum::extract::FromRequestParts;
use axum::http::{header, request::Parts, HeaderMap};
use serde::Deserialize;
use subtle::ConstantTimeEq;

/// Bearer tokens of the roles; `None` disables that role's authentication.
#[derive(Clone, Debug, Default)]
pub struct Tokens {
    /// Submit, read, cancel; also accepted by `/metrics`.
    pub client: Option<String>,
    /// Lease endpoints and artefacts.
    pub worker: Option<String>,
    /// `/metrics` only, for a scraper that should not be able to submit or cancel.
    pub metrics: Option<String>,
}

/// Who may call an endpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Role {
    Client,
    Worker,
}

fn constant_time_eq(a: &str, b: &str) -> bool {
    a.len() == b.len() && bool::from(a.as_bytes().ct_eq(b.as_bytes()))
}

/// The bearer token of the `Authorization` header: the scheme matched case-insensitively
/// (RFC 9110 §11.1), `None` without one; a request with two `Authorization` headers is refused,
/// since a proxy and the server could each read another one.
fn bearer(headers: &HeaderMap) -> Result<Option<&str>, ApiError> {
    let mut values = headers.get_all(header::AUTHORIZATION).iter();
    let Some(value) = values.next() else {
        return Ok(None);
    };
    if values.next().is_some() {
        return Err(ApiError::Malformed(
            "the request carries more than one Authorization header; send one".into(),
        ));
    }
    Ok(value.to_str().ok().and_then(|v| {
        let (scheme, token) = v.split_once(' ')?;
        scheme
            .eq_ignore_ascii_case("bearer")
            .then(|| token.trim_matches(' '))
    }))
}

/// Checks `presented` against the role's token: 401 unless it is the role's own, 403 when it is
/// the other role's.
fn check(tokens: &Tokens, role: Role, presented: Option<&str>) -> Result<(), ApiError> {
    let (own, other) = match role {
        Role::Client => (&tokens.client, &tokens.worker),
        Role::Worker => (&tokens.worker, &tokens.client),
    };
    let Some(own) = own else { return Ok(()) };
    let presented = presented.ok_or(ApiError::Unauthorized)?;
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

/// The client role: `Authorization: Bearer <client token>`.
pub(crate) struct ClientAuth;

impl FromRequestParts<AppState> for ClientAuth {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        check(&state.tokens, Role::Client, bearer(&parts.headers)?).map(|_| ClientAuth)
    }
}

/// The worker role: `Authorization: Bearer <worker token>`.
pub(crate) struct WorkerAuth;

impl FromRequestParts<AppState> for WorkerAuth {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        check(&state.tokens, Role::Worker, bearer(&parts.headers)?).map(|_| WorkerAuth)
    }
}

/// Only the `token` parameter of a query string; the handler's own `Query` checks the rest.
#[derive(Deserialize)]
struct TokenParameter {
    token: Option<String>,
}

/// The client role for what a browser opens (pages and the downloads they link): the bearer
/// header, or `?token=<client token>` since a browser cannot send a header. Carries the token
/// so pages can put it into their links.
pub(crate) struct BrowserAuth {
    pub token: Option<String>,
}

impl FromRequestParts<AppState> for BrowserAuth {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        let query: Option<String> =
            axum::extract::Query::<TokenParameter>::try_from_uri(&parts.uri)
                .ok()
                .and_then(|q| q.0.token);
        let header = bearer(&parts.headers)?;
        let presented = query.as_deref().or(header);
        check(&state.tokens, Role::Client, presented)?;
        Ok(BrowserAuth { token: query })
    }
}

/// `/metrics`: the metrics token or the client token. Queue depths and task counts tell who
/// runs what in the workshop, so they are not open when the API is not; a Prometheus scrape
/// job sends a bearer token (`authorization: {credentials: …}`), and a metrics-only token keeps
/// the scraper from submitting or cancelling.
pub(crate) struct MetricsAuth;

impl FromRequestParts<AppState> for MetricsAuth {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        let t = &state.tokens;
        let presented = bearer(&parts.headers)?;
        if let (Some(m), Some(p)) = (&t.metrics, presented) {
            if constant_time_eq(p, m) {
                return Ok(MetricsAuth);
            }
        }
        if t.client.is_none() && t.metrics.is_some() {
            return Err(ApiError::Unauthorized);
        }
        check(t, Role::Client, presented).map(|_| MetricsAuth)
    }
}
