//! A blocking HTTP client of the OGA API, shared by the worker and the tests.

use crate::wire::{
    Accepted, ClaimRequest, Complete, Fail, Heartbeat, HeartbeatReply, JobList, JobStatus, JobView,
    Lease, Problem, Release,
};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::time::Duration;

/// A failed call.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The server answered with a problem document.
    #[error("{status}: {detail}")]
    Problem {
        status: u16,
        detail: String,
        problem: Option<Box<Problem>>,
    },
    /// The server could not be reached or the body was unreadable.
    #[error("{0}")]
    Transport(#[from] reqwest::Error),
}

impl ClientError {
    /// HTTP status of a problem answer.
    pub fn status(&self) -> Option<u16> {
        match self {
            ClientError::Problem { status, .. } => Some(*status),
            ClientError::Transport(e) => e.status().map(|s| s.as_u16()),
        }
    }

    /// The problem document of a problem answer.
    pub fn problem(&self) -> Option<&Problem> {
        match self {
            ClientError::Problem { problem, .. } => problem.as_deref(),
            ClientError::Transport(_) => None,
        }
    }
}

/// A client of one server, or of several that share one database (`base` a comma-separated
/// list): a call that cannot reach its server moves the client on to the next, and the
/// caller's retry goes there. Every call of the API may be sent again (claims carry their key,
/// lease calls their token and attempt), so which server answers does not matter.
#[derive(Clone, Debug)]
pub struct Client {
    bases: Vec<String>,
    /// The index in `bases` of the server calls go to.
    current: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    token: Option<String>,
    http: reqwest::blocking::Client,
}

impl Client {
    pub fn new(base: &str, token: Option<String>) -> Self {
        let mut bases: Vec<String> = base
            .split(',')
            .map(|b| b.trim().trim_end_matches('/').to_string())
            .filter(|b| !b.is_empty())
            .collect();
        if bases.is_empty() {
            bases.push(String::new());
        }
        Client {
            bases,
            current: Default::default(),
            token,
            http: reqwest::blocking::Client::builder()
                .timeout(Duration::from_secs(60))
                .build()
                .expect("HTTP client builds"),
        }
    }

    /// The server calls go to now.
    pub fn base(&self) -> &str {
        let k = self.current.load(std::sync::atomic::Ordering::Relaxed);
        &self.bases[k % self.bases.len()]
    }

    fn request(&self, method: reqwest::Method, path: &str) -> reqwest::blocking::RequestBuilder {
        let r = self.http.request(method, format!("{}{path}", self.base()));
        match &self.token {
            Some(t) => r.bearer_auth(t),
            None => r,
        }
    }

    /// Sends `r`; when its server cannot be reached, the next call goes to the next server.
    fn send(
        &self,
        r: reqwest::blocking::RequestBuilder,
    ) -> Result<reqwest::blocking::Response, ClientError> {
        r.send().map_err(|e| {
            if self.bases.len() > 1 && (e.is_connect() || e.is_timeout()) {
                self.current
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            ClientError::Transport(e)
        })
    }

    fn decode<T: DeserializeOwned>(
        response: reqwest::blocking::Response,
    ) -> Result<Option<T>, ClientError> {
        let status = response.status();
        if status == reqwest::StatusCode::NO_CONTENT {
            return Ok(None);
        }
        if status.is_success() {
            return Ok(Some(response.json()?));
        }
        let text = response.text().unwrap_or_default();
        let problem: Option<Box<Problem>> = serde_json::from_str(&text).ok();
        Err(ClientError::Problem {
            status: status.as_u16(),
            detail: problem.as_ref().map_or(text, |p| p.detail.clone()),
            problem,
        })
    }

    fn post<B: Serialize, T: DeserializeOwned>(
        &self,
        path: &str,
        body: &B,
    ) -> Result<Option<T>, ClientError> {
        Self::decode(self.send(self.request(reqwest::Method::POST, path).json(body))?)
    }

    fn get<T: DeserializeOwned>(&self, path: &str) -> Result<T, ClientError> {
        Ok(
            Self::decode(self.send(self.request(reqwest::Method::GET, path))?)?
                .expect("GET answers with a body"),
        )
    }

    /// `POST /v1/jobs` with a JSON spec (any serialisable value or raw text).
    pub fn submit_json(
        &self,
        spec: &str,
        idempotency_key: Option<&str>,
    ) -> Result<JobView, ClientError> {
        let mut r = self
            .request(reqwest::Method::POST, "/v1/jobs")
            .header("content-type", "application/json")
            .body(spec.to_string());
        if let Some(k) = idempotency_key {
            r = r.header("idempotency-key", k);
        }
        Ok(Self::decode(self.send(r)?)?.expect("submit answers with the job"))
    }

    /// `POST /v1/jobs` as `multipart/form-data`, the way `curl -F program=@FILE` uploads: the
    /// program file (its format from `file_name`'s extension) and optionally the rest of the
    /// spec as JSON.
    pub fn submit_program(
        &self,
        file_name: &str,
        program: &str,
        spec: Option<&str>,
    ) -> Result<JobView, ClientError> {
        use reqwest::blocking::multipart::{Form, Part};
        let mut form = Form::new().part(
            "program",
            Part::text(program.to_string()).file_name(file_name.to_string()),
        );
        if let Some(spec) = spec {
            form = form.text("spec", spec.to_string());
        }
        let r = self
            .request(reqwest::Method::POST, "/v1/jobs")
            .multipart(form);
        Ok(Self::decode(self.send(r)?)?.expect("submit answers with the job"))
    }

    /// `GET /v1/jobs`: the newest `limit` jobs, of one status if given.
    pub fn list(&self, status: Option<JobStatus>, limit: u32) -> Result<JobList, ClientError> {
        let mut path = format!("/v1/jobs?limit={limit}");
        if let Some(s) = status {
            path.push_str(&format!("&status={}", s.as_str()));
        }
        self.get(&path)
    }

    pub fn job(&self, id: &str) -> Result<JobView, ClientError> {
        self.get(&format!("/v1/jobs/{id}"))
    }

    pub fn cancel(&self, id: &str) -> Result<JobView, ClientError> {
        Ok(Self::decode(
            self.send(self.request(reqwest::Method::DELETE, &format!("/v1/jobs/{id}")))?,
        )?
        .expect("cancel answers with the job"))
    }

    /// `GET /v1/jobs/{id}/schedule` as JSON.
    pub fn schedule(&self, id: &str) -> Result<serde_json::Value, ClientError> {
        self.get(&format!("/v1/jobs/{id}/schedule"))
    }

    /// `GET /v1/jobs/{id}/spec`: the spec as the server stored it.
    pub fn spec(&self, id: &str) -> Result<serde_json::Value, ClientError> {
        self.get(&format!("/v1/jobs/{id}/spec"))
    }

    pub fn report(&self, id: &str) -> Result<serde_json::Value, ClientError> {
        self.get(&format!("/v1/jobs/{id}/report"))
    }

    /// `POST /v1/leases`; `None` when there is no work.
    pub fn claim(&self, request: &ClaimRequest) -> Result<Option<Lease>, ClientError> {
        self.post("/v1/leases", request)
    }

    pub fn heartbeat(&self, token: &str, body: &Heartbeat) -> Result<HeartbeatReply, ClientError> {
        Ok(self
            .post(&format!("/v1/leases/{token}/heartbeat"), body)?
            .expect("heartbeat answers"))
    }

    pub fn complete(&self, token: &str, body: &Complete) -> Result<Accepted, ClientError> {
        self.accepted(&format!("/v1/leases/{token}/complete"), body)
    }

    pub fn fail(&self, token: &str, body: &Fail) -> Result<Accepted, ClientError> {
        self.accepted(&format!("/v1/leases/{token}/fail"), body)
    }

    pub fn release(&self, token: &str, body: &Release) -> Result<Accepted, ClientError> {
        self.accepted(&format!("/v1/leases/{token}/release"), body)
    }

    fn accepted<B: Serialize>(&self, path: &str, body: &B) -> Result<Accepted, ClientError> {
        Ok(self
            .post(path, body)?
            .unwrap_or(Accepted { accepted: true }))
    }

    /// `GET /v1/artifacts/{hash}` as text.
    pub fn artifact(&self, hash: &str) -> Result<String, ClientError> {
        let response =
            self.send(self.request(reqwest::Method::GET, &format!("/v1/artifacts/{hash}")))?;
        if response.status().is_success() {
            Ok(response.text()?)
        } else {
            Self::decode::<serde_json::Value>(response).map(|_| String::new())
        }
    }
}
