//! The smaller defects of the hostile test (issue 27), each kept fixed by a test: quotes cut to
//! 40 characters, worker names, implausible profiles, paging of the queue page, idempotency
//! keys per submitter, the `Bearer` scheme and duplicate `Authorization` headers.

use oga_api::wire::{ClaimRequest, WORKER_PROTOCOL};
use oga_e2e::*;
use oga_engine::search::Case;
use std::process::Command;

fn post(url: &str, headers: &[(&str, &str)], body: String) -> (u16, String) {
    let mut r = reqwest::blocking::Client::new()
        .post(url)
        .header("content-type", "application/json")
        .body(body);
    for (k, v) in headers {
        r = r.header(*k, *v);
    }
    let response = r.send().unwrap();
    (response.status().as_u16(), response.text().unwrap())
}

fn problem_of(text: &str) -> oga_api::wire::Problem {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not a problem ({e}): {text}"))
}

fn spec_value() -> serde_json::Value {
    serde_json::to_value(wave_job(Case::Kf, 500)).unwrap()
}

#[test]
fn a_refusal_quotes_at_most_forty_characters_of_a_huge_field_name() {
    let dir = temp_dir("quotes");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let mut v = spec_value();
    let name = "n".repeat(1_000_000);
    v["search"][&name] = 1.into();
    let (status, text) = post(&format!("{}/v1/jobs", server.url), &[], v.to_string());
    assert_eq!(status, 422, "{}", &text[..text.len().min(300)]);
    assert!(text.len() < 3_000, "a {} byte answer", text.len());
    let p = problem_of(&text);
    assert!(
        p.detail.contains(&format!("{}…", "n".repeat(40))),
        "{}",
        p.detail
    );
    assert!(!p.detail.contains(&"n".repeat(41)), "{}", p.detail);
}

#[test]
fn a_profile_with_an_implausible_inertia_or_acceleration_is_refused_at_submit() {
    let dir = temp_dir("plausible");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let profile =
        serde_json::to_value(oga_engine::profile::MachineProfile::mikron_ucp710()).unwrap();
    for (field, value) in [
        ("inertia_kg_m2", 1e-300),
        ("a_max", 1e-300),
        ("v_max", 1e12),
        ("j_max", 0.0),
    ] {
        let mut p = profile.clone();
        p["axes"]["y"][field] = value.into();
        let mut v = spec_value();
        v["machine"] = serde_json::json!({ "profile": p });
        let (status, text) = post(&format!("{}/v1/jobs", server.url), &[], v.to_string());
        assert_eq!(status, 422, "{field} = {value}: {text}");
        let named = problem_of(&text).field.unwrap_or_default();
        assert!(
            named.ends_with(&format!("axes.y.{field}")),
            "{field}: named {named}"
        );
    }
    assert!(server.client().list(None, 10).unwrap().jobs.is_empty());
}

#[test]
fn a_worker_name_that_could_name_another_directory_is_refused_by_worker_and_server() {
    let dir = temp_dir("names");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    for name in ["..", "a/b", "x..y", "", &"w".repeat(65)] {
        let out = Command::new(binary("oga-worker"))
            .args(["join", "--server", &server.url, "--name", name])
            .output()
            .unwrap();
        assert!(!out.status.success(), "`join --name {name}` ran");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("worker name"), "{name}: {err}");
        let claim = ClaimRequest {
            worker: name.to_string(),
            host: "h".into(),
            protocol: WORKER_PROTOCOL,
            claim_key: None,
        };
        let e = server.worker_client().claim(&claim).unwrap_err();
        let p = e.problem().unwrap_or_else(|| panic!("{name}: {e}"));
        assert_eq!(
            (p.status, p.field.as_deref()),
            (422, Some("worker")),
            "{name}"
        );
    }
}

#[test]
fn idempotency_keys_belong_to_their_submitter_and_a_new_priority_is_a_conflict() {
    let dir = temp_dir("idempotency");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let body = spec_value().to_string();
    let submit = |query: &str| {
        post(
            &format!("{}/v1/jobs?{query}", server.url),
            &[("idempotency-key", "part-4711")],
            body.clone(),
        )
    };
    let (a, alice) = submit("submitter=alice&priority=5");
    let (b, bob) = submit("submitter=bob&priority=5");
    assert_eq!((a, b), (202, 202), "{alice} {bob}");
    let id = |t: &str| serde_json::from_str::<serde_json::Value>(t).unwrap()["id"].clone();
    assert_ne!(id(&alice), id(&bob), "bob got alice's job");
    let (again, same) = submit("submitter=alice&priority=5");
    assert_eq!((again, id(&same)), (200, id(&alice)));
    let (other, text) = submit("submitter=alice&priority=3");
    assert_eq!(other, 422, "{text}");
    assert!(problem_of(&text).type_.ends_with("idempotency-conflict"));
}

#[test]
fn the_bearer_scheme_is_case_insensitive_and_two_authorization_headers_are_refused() {
    let dir = temp_dir("bearer");
    let options = ServerOptions {
        client_token: Some("client-secret".into()),
        worker_token: Some("worker-secret".into()),
        ..Default::default()
    };
    let server = TestServer::start(&dir.join("oga.db"), options);
    let get = |headers: &[&str]| {
        let mut map = reqwest::header::HeaderMap::new();
        for h in headers {
            map.append(reqwest::header::AUTHORIZATION, h.parse().unwrap());
        }
        reqwest::blocking::Client::new()
            .get(format!("{}/v1/jobs", server.url))
            .headers(map)
            .send()
            .unwrap()
            .status()
            .as_u16()
    };
    assert_eq!(get(&["Bearer client-secret"]), 200);
    assert_eq!(get(&["bearer client-secret"]), 200);
    assert_eq!(get(&["BEARER client-secret"]), 200);
    assert_eq!(get(&["Basic Y2xpZW50LXNlY3JldA=="]), 401);
    assert_eq!(get(&["Bearer client-secret", "Bearer client-secret"]), 400);
    assert_eq!(get(&["Bearer worker-secret", "Bearer client-secret"]), 400);
}

#[test]
fn the_queue_page_pages_its_jobs_and_always_shows_the_running_ones() {
    let dir = temp_dir("queue-pages");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let client = server.client();
    let body = spec_value().to_string();
    let first = client.submit_json(&body, None).unwrap();
    // Claimed by hand: the first job runs, with no worker to finish it.
    let claim = ClaimRequest {
        worker: "hand".into(),
        host: "h".into(),
        protocol: WORKER_PROTOCOL,
        claim_key: None,
    };
    let lease = server.worker_client().claim(&claim).unwrap().unwrap();
    assert_eq!(lease.job_id, first.id);
    for _ in 0..100 {
        client.submit_json(&body, None).unwrap();
    }
    let page = |path: &str| {
        reqwest::blocking::get(format!("{}{path}", server.url))
            .unwrap()
            .text()
            .unwrap()
    };
    let front = page("/");
    let (running, rest) = front.split_once("<h2>Jobs</h2>").expect("a jobs table");
    assert!(running.contains(&first.id), "the running job is not shown");
    assert!(
        !rest.contains(&format!("data-job=\"{}\"", first.id)),
        "page 1 holds 101 jobs"
    );
    let older = rest
        .split("id=\"older\" href=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .expect("a link to the older jobs")
        .replace("&amp;", "&");
    let second = page(&older);
    let (_, rest) = second.split_once("<h2>Jobs</h2>").unwrap();
    assert!(
        rest.contains(&format!("data-job=\"{}\"", first.id)),
        "{older}"
    );
}

/// A request a stand-in server received: method, path, body.
type Received = (String, String, String);

/// A stand-in server on loopback that answers every request with `answer(method, path)` (status
/// and JSON body) and records what it received; it serves at most 200 connections.
fn stand_in(
    answer: impl Fn(&str, &str) -> (u16, String) + Send + Sync + 'static,
) -> (String, std::sync::Arc<std::sync::Mutex<Vec<Received>>>) {
    use std::io::{BufRead, BufReader, Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let received = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let log = received.clone();
    let answer = std::sync::Arc::new(answer);
    std::thread::spawn(move || {
        for stream in listener.incoming().take(200) {
            let Ok(mut stream) = stream else { continue };
            let (log, answer) = (log.clone(), answer.clone());
            std::thread::spawn(move || {
                let mut reader = BufReader::new(stream.try_clone().unwrap());
                let mut line = String::new();
                reader.read_line(&mut line).unwrap();
                let mut parts = line.split_whitespace();
                let (method, path) = (
                    parts.next().unwrap_or("").to_string(),
                    parts.next().unwrap_or("").to_string(),
                );
                let mut length = 0;
                loop {
                    let mut header = String::new();
                    reader.read_line(&mut header).unwrap();
                    if header.trim().is_empty() {
                        break;
                    }
                    if let Some((k, v)) = header.split_once(':') {
                        if k.eq_ignore_ascii_case("content-length") {
                            length = v.trim().parse().unwrap();
                        }
                    }
                }
                let mut body = vec![0; length];
                reader.read_exact(&mut body).unwrap();
                let (status, text) = answer(&method, &path);
                // Logged before the answer: a test that reads the log once its call returned
                // sees every request of it.
                log.lock().unwrap().push((
                    method,
                    path,
                    String::from_utf8_lossy(&body).into_owned(),
                ));
                let media = if status >= 400 {
                    "application/problem+json"
                } else {
                    "application/json"
                };
                let _ = write!(
                    stream,
                    "HTTP/1.1 {status} X\r\nContent-Type: {media}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{text}",
                    text.len()
                );
            });
        }
    });
    (url, received)
}

fn problem_json(status: u16, field: &str, detail: &str) -> String {
    serde_json::json!({
        "type": "https://oga.invalid/problems/invalid-field", "title": "Unprocessable Entity",
        "status": status, "detail": detail, "field": field
    })
    .to_string()
}

#[test]
fn a_worker_whose_result_is_refused_fails_the_task_with_the_servers_reason_at_once() {
    let spec = serde_json::to_string(&wave_job(Case::Kf, 500)).unwrap();
    let spec_hash = oga_api::wire::content_hash(spec.as_bytes());
    let token = "a".repeat(64);
    let (url, received) = {
        let (spec, spec_hash) = (spec.clone(), spec_hash.clone());
        stand_in(move |method, path| match (method, path) {
            ("GET", p) if p == format!("/v1/artifacts/{spec_hash}") => (200, spec.clone()),
            ("POST", p) if p.ends_with("/heartbeat") => {
                (200, r#"{"expires_ms":0,"cancel":false}"#.into())
            }
            ("POST", p) if p.ends_with("/complete") => (
                422,
                problem_json(
                    422,
                    "result.trajectory.setpoints[0]",
                    "result.trajectory.setpoints[0]: differs from the server's plan",
                ),
            ),
            ("POST", p) if p.ends_with("/fail") => (200, r#"{"accepted":true}"#.into()),
            _ => (404, problem_json(404, "path", "not here")),
        })
    };
    let lease = oga_api::wire::Lease {
        token: token.clone(),
        attempt: 1,
        expires_ms: 0,
        heartbeat_ms: 60_000,
        task_id: 7,
        job_id: "job".into(),
        kind: oga_api::wire::TaskKind::Prepare,
        spec_hash,
        prepared_hash: None,
        segment: None,
        member: None,
        checkpoint_hash: None,
        segment_results: Vec::new(),
        reference_result: None,
        robustness_task: false,
        calibration_start: None,
        calibration_results: Vec::new(),
    };
    let client = oga_api::client::Client::new(&url, None);
    let stop = std::sync::atomic::AtomicBool::new(false);
    let outcome = oga_worker::join::execute(
        &client,
        &lease,
        &stop,
        &mut oga_worker::join::Cache::default(),
    );
    let oga_worker::join::LeaseEnd::Failed(error) = outcome else {
        panic!("{outcome:?}");
    };
    assert!(error.contains("differs from the server's plan"), "{error}");
    let received = received.lock().unwrap();
    let fail = received
        .iter()
        .find(|(m, p, _)| m == "POST" && *p == format!("/v1/leases/{token}/fail"))
        .unwrap_or_else(|| panic!("no failure reported: {received:?}"));
    let body: serde_json::Value = serde_json::from_str(&fail.2).unwrap();
    assert_eq!(body["retryable"], false, "{body}");
    assert!(
        body["error"]
            .as_str()
            .unwrap()
            .contains("result.trajectory.setpoints[0]"),
        "{body}"
    );
}

#[test]
fn a_worker_whose_claims_are_refused_for_good_exits_with_the_servers_message() {
    let (url, received) =
        stand_in(|_, _| (422, problem_json(422, "host", "must be 1 … 200 characters")));
    let mut worker = Command::new(binary("oga-worker"))
        .args(["join", "--server", &url, "--name", "refused"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    let status = loop {
        if let Some(status) = worker.try_wait().unwrap() {
            break status;
        }
        if std::time::Instant::now() > deadline {
            let _ = worker.kill();
            panic!("the worker kept claiming");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    assert!(!status.success());
    let mut err = String::new();
    std::io::Read::read_to_string(&mut worker.stderr.take().unwrap(), &mut err).unwrap();
    assert!(err.contains("must be 1 … 200 characters"), "{err}");
    let claims = received
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, p, _)| p == "/v1/leases")
        .count();
    assert_eq!(claims, 1, "claimed {claims} times");
}
