//! What a hostile test and a flaky network found (issue 13), each kept fixed by a test: poison
//! specs, results lost in a server blip, authentication after the body, answers that were not
//! problem+json, and a chaos run of killed workers and a killed server.

use oga_api::wire::{JobStatus, TaskKind};
use oga_e2e::*;
use oga_engine::search::Case;
use std::time::{Duration, Instant};

const MINUTE: Duration = Duration::from_secs(60);

/// A raw request: status, content type and body.
fn send(
    method: reqwest::Method,
    url: &str,
    token: Option<&str>,
    body: Option<String>,
) -> (u16, String, String) {
    let mut r = reqwest::blocking::Client::new().request(method, url);
    if let Some(t) = token {
        r = r.bearer_auth(t);
    }
    if let Some(b) = body {
        r = r.header("content-type", "application/json").body(b);
    }
    let response = r.send().unwrap();
    let status = response.status().as_u16();
    let media = response
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    (status, media, response.text().unwrap())
}

/// A problem+json answer: its status and `field`.
fn problem(answer: &(u16, String, String)) -> (u16, Option<String>) {
    assert_eq!(
        answer.1, "application/problem+json",
        "not a problem: {answer:?}"
    );
    let p: oga_api::wire::Problem = serde_json::from_str(&answer.2).unwrap();
    assert_eq!(p.status, answer.0);
    (p.status, p.field)
}

fn secured() -> ServerOptions {
    ServerOptions {
        client_token: Some("client-secret".into()),
        worker_token: Some("worker-secret".into()),
        ..Default::default()
    }
}

#[test]
fn poison_specs_are_refused_with_the_field_named_before_any_worker_sees_them() {
    let dir = temp_dir("poison");
    let server = TestServer::start(&dir.join("oga.db"), secured());
    let valid = serde_json::to_value(wave_job(Case::Kf, 500)).unwrap();
    let line = |feed: f64, length: f64| {
        let mut v = valid.clone();
        v["trajectory"]["toolpath"]["blocks"] = serde_json::json!([{
            "cutting": true, "feed_mm_min": feed,
            "poses": [[0.0, 0.0, 0.0, 0.0, 0.0, 1.0], [length, 0.0, 0.0, 0.0, 0.0, 1.0]]
        }]);
        v.to_string()
    };
    let mut far = valid.clone();
    far["trajectory"]["toolpath"]["blocks"][0]["poses"][3][0] = serde_json::json!(1e9);
    let setpoints =
        serde_json::json!({"samples": [[0.0, 0.0, 0.0, 0.0, 0.0], [1e9, 0.0, 0.0, 0.0, 0.0]]});
    let mut far_setpoints = valid.clone();
    far_setpoints["trajectory"] = serde_json::json!({ "setpoints": setpoints });
    let mut window = valid.clone();
    window["search"]["n_b"] = serde_json::json!(0);
    let cases = [
        (
            "1e-300 mm/min over 1 mm",
            line(1e-300, 1.0),
            "trajectory.toolpath.blocks[0].feed_mm_min",
        ),
        (
            "0.1 mm/min over 100 mm",
            line(0.1, 100.0),
            "trajectory.toolpath.blocks[0].feed_mm_min",
        ),
        (
            "1 mm/min over 10 m: 7 days of motion",
            line(1.0, 10_000.0),
            "trajectory.toolpath.blocks",
        ),
        (
            "a pose at x = 1e9 mm",
            far.to_string(),
            "trajectory.toolpath.blocks[0].poses[3]",
        ),
        (
            "a setpoint at 1e9 mm",
            far_setpoints.to_string(),
            "trajectory.setpoints.samples[1]",
        ),
        ("n_b = 0", window.to_string(), "search.n_b"),
    ];
    for (what, body, field) in cases {
        let answer = send(
            reqwest::Method::POST,
            &format!("{}/v1/jobs", server.url),
            Some("client-secret"),
            Some(body),
        );
        assert_eq!(
            problem(&answer),
            (422, Some(field.to_string())),
            "{what}: {}",
            answer.2
        );
    }
    let jobs = server.client().list(None, 10).unwrap();
    assert!(jobs.jobs.is_empty(), "a poison spec was stored");
}

#[test]
fn requests_without_a_token_are_refused_before_their_body_or_query_is_read() {
    let dir = temp_dir("auth-first");
    let server = TestServer::start(&dir.join("oga.db"), secured());
    let token = "0".repeat(64);
    for (method, path, body) in [
        (
            reqwest::Method::POST,
            "/v1/leases".to_string(),
            Some("{\"worker\":".to_string()),
        ),
        (
            reqwest::Method::POST,
            format!("/v1/leases/{token}/heartbeat"),
            Some("not json".into()),
        ),
        (
            reqwest::Method::POST,
            format!("/v1/leases/{token}/complete"),
            Some("[]".into()),
        ),
        (
            reqwest::Method::POST,
            "/v1/jobs".into(),
            Some("{\"machine\":".into()),
        ),
        (
            reqwest::Method::GET,
            "/v1/jobs?limit=not-a-number".into(),
            None,
        ),
        (reqwest::Method::GET, "/v1/artifacts/xyz".into(), None),
        (reqwest::Method::GET, "/metrics".into(), None),
    ] {
        let answer = send(method.clone(), &format!("{}{path}", server.url), None, body);
        assert_eq!(problem(&answer).0, 401, "{method} {path}: {}", answer.2);
    }
    // The other role's token is refused before the body too.
    let answer = send(
        reqwest::Method::POST,
        &format!("{}/v1/leases", server.url),
        Some("client-secret"),
        Some("{\"worker\":".into()),
    );
    assert_eq!(problem(&answer).0, 403);
}

#[test]
fn every_refusal_is_a_problem_naming_what_is_wrong() {
    let dir = temp_dir("problems");
    let (server, _workers, id) = {
        let server = TestServer::start(&dir.join("oga.db"), secured());
        let workers = vec![TestWorker::start(&server, "w")];
        let job = server
            .client()
            .submit_json(
                &serde_json::to_string(&wave_job(Case::Kf, 1000)).unwrap(),
                None,
            )
            .unwrap();
        let done = wait_final(&server.client(), &job.id, 2 * MINUTE);
        assert_eq!(done.status, JobStatus::Done, "{done:?}");
        (server, workers, job.id)
    };
    let url = |p: &str| format!("{}{p}", server.url);
    let c = Some("client-secret");
    let get = |p: &str| send(reqwest::Method::GET, &url(p), c, None);
    // A wrong method, an overlong URI, a path that is not UTF-8.
    assert_eq!(
        problem(&send(reqwest::Method::PUT, &url("/v1/jobs"), c, None)).0,
        405
    );
    assert_eq!(
        problem(&get(&format!("/v1/jobs?cursor={}", "9".repeat(9000)))).0,
        414
    );
    assert_eq!(problem(&get("/v1/jobs/%FF%FE")), (422, Some("path".into())));
    // A cursor without its id, a servo period that would multiply the stream 600×.
    assert_eq!(
        problem(&get("/v1/jobs?cursor=1_")),
        (422, Some("cursor".into()))
    );
    assert_eq!(
        problem(&get(&format!(
            "/v1/jobs/{id}/schedule?format=halstreamer&servo_period_s=0.00001"
        ))),
        (422, Some("servo_period_s".into()))
    );
    assert_eq!(
        problem(&get(&format!("/v1/jobs/{id}/schedule?format=xml"))),
        (422, Some("format".into()))
    );
    // The halstreamer file of a valid period streams whole.
    let (status, _, text) = get(&format!("/v1/jobs/{id}/schedule?format=halstreamer"));
    assert_eq!(status, 200);
    let lines = text.lines().filter(|l| !l.starts_with('#')).count();
    assert_eq!(
        lines,
        735 * 6,
        "one line per millisecond of the 735 IPO intervals"
    );
}

#[test]
fn a_program_error_quotes_a_few_dozen_characters_not_the_program() {
    let dir = temp_dir("quote");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let line = "Q".repeat(1_000_000);
    let form = reqwest::blocking::multipart::Form::new().part(
        "program",
        reqwest::blocking::multipart::Part::text(format!("PARTNO/X\n{line}\nFINI\n"))
            .file_name("part.apt"),
    );
    let r = reqwest::blocking::Client::new()
        .post(format!("{}/v1/jobs", server.url))
        .multipart(form)
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);
    let body = r.text().unwrap();
    assert!(body.len() < 1_000, "{} bytes of problem", body.len());
    assert!(body.contains("line 2, column 1"), "{body}");
}

#[test]
fn the_openapi_document_describes_bodies_responses_limits_and_tokens() {
    let dir = temp_dir("openapi");
    let open = TestServer::start(&dir.join("open.db"), ServerOptions::default());
    let doc: serde_json::Value = reqwest::blocking::get(format!("{}/v1/openapi.json", open.url))
        .unwrap()
        .json()
        .unwrap();
    assert!(
        doc["paths"]["/v1/jobs"]["post"].get("security").is_none(),
        "without tokens the document describes an open server"
    );
    let server = TestServer::start(&dir.join("oga.db"), secured());
    let doc: serde_json::Value = reqwest::blocking::get(format!("{}/v1/openapi.json", server.url))
        .unwrap()
        .json()
        .unwrap();
    let submit = &doc["paths"]["/v1/jobs"]["post"];
    for media in ["application/json", "multipart/form-data"] {
        assert!(
            submit["requestBody"]["content"][media].is_object(),
            "POST /v1/jobs takes {media}"
        );
    }
    let schemes = &doc["components"]["securitySchemes"];
    for s in ["client", "worker", "metrics"] {
        assert_eq!(schemes[s]["scheme"], "bearer", "{s}");
    }
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            let responses = op["responses"].as_object().unwrap();
            assert!(
                responses.keys().any(|k| k.starts_with('2')),
                "{method} {path} documents no success"
            );
            if op.get("security").is_some() && path != "/metrics" {
                assert!(
                    responses.contains_key("401"),
                    "{method} {path} documents no 401"
                );
            }
        }
    }
    let limit = doc["paths"]["/v1/jobs"]["get"]["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "limit")
        .unwrap();
    assert_eq!(
        (&limit["schema"]["minimum"], &limit["schema"]["maximum"]),
        (&serde_json::json!(1), &serde_json::json!(500))
    );
}

/// The lines of worker logs other than tasks completed, to say why a test failed.
fn unusual_lines(logs: &[std::path::PathBuf]) -> String {
    logs.iter()
        .flat_map(|path| {
            let text = std::fs::read_to_string(path).unwrap_or_default();
            text.lines()
                .filter(|l| !l.ends_with(": Completed"))
                .map(|l| format!("{}: {l}", path.display()))
                .collect::<Vec<_>>()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every task's failures of a job, with the last error of those that failed.
fn failures(server: &TestServer, job: &str) -> Vec<(TaskKind, i64, Option<String>)> {
    let (rt, store) = open_store(&server.db);
    rt.block_on(store.tasks(job))
        .unwrap()
        .into_iter()
        .map(|t| (t.kind, t.failures, t.error))
        .collect()
}

#[test]
fn a_server_outage_shorter_than_the_lease_counts_no_failure_and_loses_no_result() {
    let dir = temp_dir("outage");
    let db = dir.join("oga.db");
    // The outage must be shorter than the lease with room for what follows it: the last
    // heartbeat before it (up to a quarter lease), the restart, and the worker's reconnect
    // backoff. With 8 s the room was ~4 s, and CI under the load of the other tests of this file
    // once counted one failure; 15 s keeps the outage at 2 s well inside.
    let options = ServerOptions {
        lease_secs: 15.0,
        ..Default::default()
    };
    let mut server = TestServer::start(&db, options.clone());
    let port = server.url.rsplit(':').next().unwrap().to_string();
    // Many short segments, so some finish while the server is away.
    let spec = wave_job(Case::Kf, 40);
    let job = server
        .client()
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    let logs = [dir.join("w1.log"), dir.join("w2.log")];
    let _w1 = TestWorker::start_logged(&server, "w1", &logs[0]);
    let _w2 = TestWorker::start_logged(&server, "w2", &logs[1]);
    wait_for(&server.client(), &job.id, 2 * MINUTE, |v| {
        v.progress.steps_done > 100
    });
    server.kill();
    std::thread::sleep(Duration::from_secs(2));
    let restarted = TestServer::start_on(&db, &port, options);
    let done = wait_final(&restarted.client(), &job.id, 3 * MINUTE);
    assert_eq!(done.status, JobStatus::Done, "{done:?}");
    let counted = failures(&restarted, &job.id);
    assert!(
        counted.iter().all(|(_, n, _)| *n == 0),
        "a server outage of 2 s counted failures: {counted:?}\n{}",
        unusual_lines(&logs)
    );
    let (rt, store) = open_store(&db);
    let completions = rt.block_on(store.completions(&job.id)).unwrap();
    assert!(completions.iter().all(|(_, n)| *n == 1), "{completions:?}");
    assert!(same_bits(
        &served_schedule(&restarted, &job.id),
        &offline_schedule(&spec, &dir)
    ));
}

#[test]
fn chaos_killed_workers_and_a_killed_server_end_with_every_job_done_exactly_once() {
    let dir = temp_dir("chaos");
    let db = dir.join("oga.db");
    let options = ServerOptions {
        lease_secs: 4.0,
        max_failures: 10,
        ..Default::default()
    };
    let mut server = TestServer::start(&db, options.clone());
    let port = server.url.rsplit(':').next().unwrap().to_string();
    let mut ids = Vec::new();
    for i in 0..20 {
        let mut spec = wave_job(Case::Kf, 150);
        spec.name = Some(format!("chaos {i}"));
        spec.search.restart = oga_engine::search::Restart::Reference;
        spec.search.horizon = 10 + i % 5;
        let job = server
            .client()
            .submit_json(&serde_json::to_string(&spec).unwrap(), None)
            .unwrap();
        ids.push(job.id);
    }
    let mut logs = Vec::new();
    let mut logged = |server: &TestServer, name: String| {
        let log = dir.join(format!("{name}.log"));
        logs.push(log.clone());
        TestWorker::start_logged(server, &name, &log)
    };
    let mut workers: Vec<TestWorker> = (0..3).map(|i| logged(&server, format!("w{i}"))).collect();
    let progress = |server: &TestServer| -> usize {
        ids.iter()
            .filter(|id| server.client().job(id).unwrap().status.is_final())
            .count()
    };
    // Kill every worker once (kill -9) while jobs run, restarting each under a new name.
    let mut kills = 0;
    for (i, worker) in workers.iter_mut().enumerate() {
        let deadline = Instant::now() + MINUTE;
        while progress(&server) < 2 + 3 * i && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(200));
        }
        worker.kill();
        kills += 1;
        *worker = logged(&server, format!("w{i}-again"));
    }
    // Then the server, for 1.5 s: shorter than the lease.
    server.kill();
    std::thread::sleep(Duration::from_millis(1500));
    let server = TestServer::start_on(&db, &port, options);
    let deadline = Instant::now() + 6 * MINUTE;
    while progress(&server) < ids.len() {
        assert!(Instant::now() < deadline, "the chaos run did not finish");
        std::thread::sleep(Duration::from_millis(300));
    }
    let (rt, store) = open_store(&db);
    let (mut counted, mut failed, mut expired) = (0, Vec::new(), Vec::new());
    for id in &ids {
        let v = server.client().job(id).unwrap();
        assert_eq!(v.status, JobStatus::Done, "{v:?}");
        let completions = rt.block_on(store.completions(id)).unwrap();
        assert!(
            completions.iter().all(|(_, n)| *n == 1),
            "{id}: {completions:?}"
        );
        for (kind, n, error) in failures(&server, id) {
            if n > 0 {
                counted += n;
                failed.push(format!("{id} {kind:?}: {n} ({error:?})"));
            }
        }
        let leases = rt.block_on(store.leases(id)).unwrap();
        expired.extend(
            leases
                .into_iter()
                .filter(|l| l.state == "expired")
                .map(|l| l.worker_id),
        );
    }
    // Every failure is an expired lease, of a killed worker (a worker killed while it held
    // nothing leaves none), at most one each; the outage expires none.
    expired.sort();
    let killed: Vec<String> = (0..kills).map(|i| format!("w{i}")).collect();
    assert!(
        expired.iter().all(|w| killed.contains(w)) && expired.windows(2).all(|p| p[0] != p[1]),
        "leases expired of {expired:?}; killed: {killed:?}\n{}",
        unusual_lines(&logs)
    );
    assert_eq!(
        counted,
        expired.len() as i64,
        "failures that are no expiry: {failed:#?}"
    );
    drop(workers);
}

#[test]
fn a_claim_of_another_worker_protocol_is_refused_and_leases_nothing() {
    let dir = temp_dir("protocol");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let job = server
        .client()
        .submit_json(
            &serde_json::to_string(&wave_job(Case::Kf, 40)).unwrap(),
            None,
        )
        .unwrap();
    let claim = |body: &str| {
        send(
            reqwest::Method::POST,
            &format!("{}/v1/leases", server.url),
            None,
            Some(body.into()),
        )
    };
    // A worker from before protocols sends none, an older one a lower number, a newer one a
    // higher number.
    let older = oga_api::wire::WORKER_PROTOCOL - 1;
    let newer = oga_api::wire::WORKER_PROTOCOL + 1;
    for body in [
        r#"{"worker":"old","host":"h"}"#.to_string(),
        format!(r#"{{"worker":"older","host":"h","protocol":{older}}}"#),
        format!(r#"{{"worker":"new","host":"h","protocol":{newer}}}"#),
    ] {
        let answer = claim(&body);
        assert_eq!(problem(&answer), (422, Some("protocol".into())), "{body}");
        assert!(answer
            .2
            .contains("run the oga-worker of the server's version"));
    }
    let (rt, store) = open_store(&server.db);
    let tasks = rt.block_on(store.tasks(&job.id)).unwrap();
    assert!(
        tasks
            .iter()
            .all(|t| t.state == oga_api::wire::TaskState::Queued && t.attempt == 0),
        "{tasks:?}"
    );
    // The document names the one protocol served (the schema's bounds are literals).
    let (_, _, doc) = send(
        reqwest::Method::GET,
        &format!("{}/v1/openapi.json", server.url),
        None,
        None,
    );
    let doc: serde_json::Value = serde_json::from_str(&doc).unwrap();
    let field = &doc["components"]["schemas"]["ClaimRequest"]["properties"]["protocol"];
    assert_eq!(field["minimum"], oga_api::wire::WORKER_PROTOCOL, "{field}");
    assert_eq!(field["maximum"], oga_api::wire::WORKER_PROTOCOL, "{field}");
    // A worker of the server's protocol gets the job's first task.
    let body = format!(
        r#"{{"worker":"current","host":"h","protocol":{}}}"#,
        oga_api::wire::WORKER_PROTOCOL
    );
    let (status, _, lease) = claim(&body);
    assert_eq!(status, 200, "{lease}");
    let lease: oga_api::wire::Lease = serde_json::from_str(&lease).unwrap();
    assert_eq!((lease.kind, lease.attempt), (TaskKind::Prepare, 1));
}

#[test]
fn a_heartbeats_remaining_time_is_the_phases_eta_and_an_impossible_one_is_refused_by_name() {
    let dir = temp_dir("remaining");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let client = server.client();
    let job = client
        .submit_json(
            &serde_json::to_string(&wave_job(Case::Kf, 40)).unwrap(),
            None,
        )
        .unwrap();
    let claim = format!(
        r#"{{"worker":"w","host":"h","protocol":{}}}"#,
        oga_api::wire::WORKER_PROTOCOL
    );
    let (status, _, lease) = send(
        reqwest::Method::POST,
        &format!("{}/v1/leases", server.url),
        None,
        Some(claim),
    );
    assert_eq!(status, 200, "{lease}");
    let lease: oga_api::wire::Lease = serde_json::from_str(&lease).unwrap();
    assert_eq!(lease.kind, TaskKind::Prepare);
    let beat = |remaining: &str| {
        send(
            reqwest::Method::POST,
            &format!("{}/v1/leases/{}/heartbeat", server.url, lease.token),
            None,
            Some(format!(
                r#"{{"attempt":{},"steps_done":0,"steps_total":0{remaining}}}"#,
                lease.attempt
            )),
        )
    };
    // Leased but without a report: the phase's end is unknown.
    assert_eq!(client.job(&job.id).unwrap().eta_s, None);
    for bad in [r#","remaining_s":-1"#, r#","remaining_s":2e7"#] {
        assert_eq!(
            problem(&beat(bad)),
            (422, Some("remaining_s".into())),
            "{bad}"
        );
    }
    assert_eq!(
        client.job(&job.id).unwrap().eta_s,
        None,
        "a refused one is not kept"
    );
    let (status, _, body) = beat(r#","remaining_s":42.0"#);
    assert_eq!(status, 200, "{body}");
    let eta = client
        .job(&job.id)
        .unwrap()
        .eta_s
        .expect("every task reported");
    assert!(eta <= 42.0 && eta > 30.0, "{eta}");
    // A heartbeat without an estimate withdraws it.
    assert_eq!(beat("").0, 200);
    let v = client.job(&job.id).unwrap();
    assert_eq!((v.eta_s, v.status), (None, JobStatus::Running));
}
