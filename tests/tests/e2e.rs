//! End-to-end: the real `oga-server` and `oga-worker` binaries on loopback, temp databases.

use oga_api::report::Report;
use oga_api::wire::{
    ClaimRequest, Complete, Heartbeat, JobStatus, Phase, TaskKind, TaskState, WORKER_PROTOCOL,
};
use oga_e2e::*;
use oga_engine::plan::StopCause;
use oga_engine::search::{Case, Member, Preset};
use std::process::Command;
use std::time::{Duration, Instant};

const MINUTE: Duration = Duration::from_secs(60);

#[test]
fn a_submitted_job_finishes_with_the_schedule_of_oga_worker_run() {
    let dir = temp_dir("submit");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let _w1 = TestWorker::start(&server, "w1");
    let _w2 = TestWorker::start(&server, "w2");
    // The portfolio named by the job: `kf` and `kf_chords`, which searches against the chords
    // and is measured, as `kf` is, against the path.
    let mut spec = wave_job(Case::Kf, 300);
    spec.search.members = Some(vec![Member::Kf, Member::KfChords]);
    let job = server
        .client()
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    assert_eq!(job.status, JobStatus::Queued);
    let done = wait_final(&server.client(), &job.id, 2 * MINUTE);
    assert_eq!(done.status, JobStatus::Done, "{done:?}");
    assert!(done.oga_mean_abs_um.unwrap() < done.ref_mean_abs_um.unwrap());
    assert_eq!(done.progress.steps_done, done.progress.steps_total);
    let served = served_schedule(&server, &job.id);
    let offline = offline_schedule(&spec, &dir);
    assert!(
        same_bits(&served, &offline),
        "the distributed schedule differs from `oga-worker run`"
    );
    let report = server.client().report(&job.id).unwrap();
    let report: Report = serde_json::from_value(report).unwrap();
    assert_eq!(report.oga.violations, 0);
    // Three pieces, each searched as `kf` and `kf_chords`.
    assert_eq!(report.segments.per_segment.len(), 3);
    assert_eq!(report.search.searches_per_segment, 2);
    assert_eq!(report.search.members, [Member::Kf, Member::KfChords]);
    assert_eq!(report.segments.count, 6);
    let json = server.client().schedule(&job.id).unwrap();
    assert_eq!(json["rows"].as_array().unwrap().len(), served.len());
}

#[test]
fn a_worker_killed_mid_segment_is_resumed_from_its_checkpoint_bit_identically() {
    let dir = temp_dir("kill-worker");
    let server = TestServer::start(
        &dir.join("oga.db"),
        ServerOptions {
            lease_secs: 2.0,
            ..Default::default()
        },
    );
    let client = server.client();
    let spec = long_job();
    let job = client
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    let mut first = TestWorker::start(&server, "first");
    let seen = wait_for(&client, &job.id, 2 * MINUTE, |v| {
        v.progress.steps_done >= 150
    });
    first.kill();
    let at_kill = seen.progress.steps_done;
    let mut second = TestWorker::start(&server, "second");
    // Progress never falls back: the second worker resumes from a checkpoint, not from step 0.
    let deadline = Instant::now() + 3 * MINUTE;
    let mut lowest_after_restart = u64::MAX;
    let done = loop {
        let v = client.job(&job.id).unwrap();
        lowest_after_restart = lowest_after_restart.min(v.progress.steps_done);
        if v.status.is_final() {
            break v;
        }
        assert!(Instant::now() < deadline, "timed out: {v:?}");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(done.status, JobStatus::Done, "{done:?}");
    assert!(
        lowest_after_restart + 60 >= at_kill,
        "progress fell from {at_kill} to {lowest_after_restart}"
    );
    let (rt, store) = open_store(&server.db);
    let completions = rt.block_on(store.completions(&job.id)).unwrap();
    assert!(completions.iter().all(|(_, n)| *n == 1), "{completions:?}");
    let served = served_schedule(&server, &job.id);
    second.kill();
    assert!(
        same_bits(&served, &offline_schedule(&spec, &dir)),
        "the resumed schedule differs from an uninterrupted run"
    );
}

#[test]
fn a_job_of_independent_segments_gives_the_offline_schedule_bit_for_bit_with_one_and_three_workers()
{
    let dir = temp_dir("independent");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let client = server.client();
    // Three passes, two links long enough to settle: three segments, independent by construction.
    let mut spec = wave_job(Case::Kf, 1000);
    spec.name = Some("wave --passes 3".into());
    spec.trajectory = oga_api::spec::JobSpec::wave_example(3).trajectory;
    let body = serde_json::to_string(&spec).unwrap();
    let (offline, offline_report) = offline_run(&spec, &dir);
    let mut workers = vec![TestWorker::start(&server, "w1")];
    for count in [1, 3] {
        while workers.len() < count {
            let name = format!("w{}", workers.len() + 1);
            workers.push(TestWorker::start(&server, &name));
        }
        let job = client.submit_json(&body, None).unwrap();
        let done = wait_final(&client, &job.id, 2 * MINUTE);
        assert_eq!(done.status, JobStatus::Done, "{count} workers: {done:?}");
        assert!(
            same_bits(&served_schedule(&server, &job.id), &offline),
            "{count} workers: the schedule differs from `oga-worker run`"
        );
        let report = client.report(&job.id).unwrap();
        let report: Report = serde_json::from_value(report).unwrap();
        // Through the server the held-out replays are split between the verify and robustness
        // tasks and joined by the server; offline one process makes them all.
        assert!(report.held_out.is_some());
        assert_eq!(report.held_out, offline_report.held_out, "{count} workers");
        assert_eq!(
            report.robustness, offline_report.robustness,
            "{count} workers"
        );
        let segments = &report.segments;
        assert_eq!(segments.count, 6, "three pieces, two searches each");
        assert_eq!(segments.independent_boundaries, 2);
        assert_eq!(segments.inner_seams, 0);
        assert_eq!(
            segments.seam_steps, 0,
            "nothing is searched again at an independent boundary"
        );
        assert_eq!(segments.independent_share, 1.0);
        assert!(segments.max_independent_residual_nm.unwrap() < 1e-3);
        assert_eq!(report.oga.violations, 0);
    }
}

#[test]
fn a_portfolio_job_gives_the_offline_schedule_bit_for_bit_through_the_server() {
    let dir = temp_dir("portfolio");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let client = server.client();
    // Case both with the default preset (`extended`): each of the two passes is searched five
    // times (both, kf, kp, kf_coarse, kp_coarse), ten segment tasks, and the verify task keeps
    // one search per pass.
    let mut spec = wave_job(Case::Both, 1000);
    spec.search.levels = vec![-1, 0, 1];
    spec.name = Some("wave --passes 2, both, extended".into());
    spec.trajectory = oga_api::spec::JobSpec::wave_example(2).trajectory;
    let offline = offline_schedule(&spec, &dir);
    let _workers = [
        TestWorker::start(&server, "w1"),
        TestWorker::start(&server, "w2"),
    ];
    let job = client
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    let done = wait_final(&client, &job.id, 3 * MINUTE);
    assert_eq!(done.status, JobStatus::Done, "{done:?}");
    assert!(
        same_bits(&served_schedule(&server, &job.id), &offline),
        "the schedule differs from `oga-worker run`"
    );
    let report = client.report(&job.id).unwrap();
    let report: Report = serde_json::from_value(report).unwrap();
    assert_eq!(report.search.preset, Preset::Extended);
    assert_eq!(report.search.searches_per_segment, 5);
    assert_eq!(report.segments.count, 10, "ten segment tasks");
    let pieces = &report.segments.per_segment;
    assert_eq!(pieces.len(), 2, "one kept search per pass");
    for p in pieces {
        let searches = &p.searches;
        let members: Vec<Member> = searches.iter().map(|s| s.member).collect();
        assert_eq!(
            members,
            [
                Member::Both,
                Member::Kf,
                Member::Kp,
                Member::KfCoarse,
                Member::KpCoarse
            ]
        );
        let best = searches
            .iter()
            .min_by(|a, b| a.mean_abs_um.total_cmp(&b.mean_abs_um))
            .unwrap();
        assert_eq!(p.member, Some(best.member), "the lowest error is kept");
    }
    assert_eq!(report.oga.violations, 0);
}

#[test]
fn a_verify_killed_during_an_inner_seam_search_resumes_from_its_checkpoint() {
    let dir = temp_dir("kill-verify");
    let server = TestServer::start(
        &dir.join("oga.db"),
        ServerOptions {
            lease_secs: 2.0,
            ..Default::default()
        },
    );
    let client = server.client();
    // One pass of `both` cut into seven inner segments: the verify task searches most of the
    // pass again from the true state at the seams, on one thread.
    let mut spec = wave_job(Case::Both, 100);
    spec.search.restart = oga_engine::search::Restart::Reference;
    spec.search.warmup_steps = 20;
    let job = client
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    let (rt, store) = open_store(&server.db);
    let verify = |store: &oga_server::store::Store| {
        rt.block_on(store.tasks(&job.id))
            .unwrap()
            .into_iter()
            .find(|t| t.kind == TaskKind::Verify)
    };
    let mut first = TestWorker::start(&server, "first");
    let deadline = Instant::now() + 3 * MINUTE;
    let at_kill = loop {
        if let Some(t) = verify(&store) {
            if t.state == TaskState::Leased && t.checkpoint_hash.is_some() && t.steps_done > 0 {
                break t;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the verify task never checkpointed"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    first.kill();
    // The checkpoint the next attempt will be given: the last one the dead worker stored (read
    // now: the next attempt's own checkpoints supersede it, and superseded ones are deleted).
    std::thread::sleep(Duration::from_millis(200));
    let given = verify(&store).unwrap().checkpoint_hash.unwrap();
    let (_, body) = rt.block_on(store.artifact(&given)).unwrap().unwrap();
    let cp = oga_engine::search::HandOverCheckpoint::from_json(std::str::from_utf8(&body).unwrap())
        .unwrap();
    let log = dir.join("second.log");
    let mut second = TestWorker::start_logged(&server, "second", &log);
    let mut lowest_after_restart = i64::MAX;
    let done = loop {
        let v = client.job(&job.id).unwrap();
        if let Some(t) = verify(&store) {
            if t.attempt > at_kill.attempt && t.state == TaskState::Leased {
                lowest_after_restart = lowest_after_restart.min(t.steps_done);
            }
        }
        if v.status.is_final() {
            break v;
        }
        assert!(Instant::now() < deadline, "timed out: {v:?}");
        std::thread::sleep(Duration::from_millis(50));
    };
    second.kill();
    assert_eq!(done.status, JobStatus::Done, "{done:?}");
    let t = verify(&store).unwrap();
    assert!(t.attempt > at_kill.attempt, "the verify task ran again");
    assert!(
        lowest_after_restart != i64::MAX,
        "the second attempt was never seen leased"
    );
    // Where the checkpoint the second attempt was given stands: a hand-over with inner seams
    // counts its progress in seam-search steps (the boundaries' and the one under way).
    let search = cp.search.as_ref().expect("killed inside a seam search");
    let concluded: usize = cp.repairs.iter().map(|r| r.steps).sum();
    let at = (concluded + search.state.k - search.segment.start) as i64;
    eprintln!(
        "verify killed at step {}, checkpoint at {at}, second attempt seen from {lowest_after_restart}",
        at_kill.steps_done
    );
    assert!(
        lowest_after_restart >= at,
        "the second attempt reported step {lowest_after_restart}, before its checkpoint at {at}"
    );
    let said = std::fs::read_to_string(&log).unwrap();
    assert!(
        said.contains(&format!(
            "resuming verify task {} from its checkpoint at {at} of ",
            at_kill.id
        )),
        "the second worker did not resume the verify task from its checkpoint:\n{said}"
    );
    let report = client.report(&job.id).unwrap();
    let report: Report = serde_json::from_value(report).unwrap();
    assert!(report.segments.seam_steps > 0);
    // A plan with inner seams replays its schedule beside the verify too: the robustness task
    // hands the segments over itself, and the server joined its share (it refuses a share of
    // another schedule than the verify's).
    let robustness = rt
        .block_on(store.tasks(&job.id))
        .unwrap()
        .into_iter()
        .find(|t| t.kind == TaskKind::Robustness)
        .expect("a job with inner seams has a robustness task");
    assert_eq!(robustness.state, TaskState::Done);
    assert!(report.robustness.is_some(), "the joined robustness");
    assert!(
        same_bits(
            &served_schedule(&server, &job.id),
            &offline_schedule(&spec, &dir)
        ),
        "the resumed verify differs from an uninterrupted run"
    );
}

#[test]
fn killing_the_server_mid_job_loses_nothing_and_runs_nothing_twice() {
    let dir = temp_dir("kill-server");
    let db = dir.join("oga.db");
    let mut server = TestServer::start(
        &db,
        ServerOptions {
            lease_secs: 2.0,
            ..Default::default()
        },
    );
    let port = server.url.rsplit(':').next().unwrap().to_string();
    let spec = wave_job(Case::Kf, 150);
    let job = server
        .client()
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    let _w = TestWorker::start(&server, "w");
    wait_for(&server.client(), &job.id, 2 * MINUTE, |v| {
        v.progress.steps_done > 0
    });
    server.kill();
    std::thread::sleep(Duration::from_millis(300));
    // Same database, same port, so the worker finds it again.
    let restarted = TestServer::start_on(
        &db,
        &port,
        ServerOptions {
            lease_secs: 2.0,
            ..Default::default()
        },
    );
    let done = wait_final(&restarted.client(), &job.id, 3 * MINUTE);
    assert_eq!(done.status, JobStatus::Done, "{done:?}");
    let (rt, store) = open_store(&db);
    let completions = rt.block_on(store.completions(&job.id)).unwrap();
    let report = restarted.client().report(&job.id).unwrap();
    let report: Report = serde_json::from_value(report).unwrap();
    let segments = report.segments.count;
    assert!(segments >= 4);
    assert_eq!(
        completions.iter().filter(|(k, _)| k == "segment").count(),
        segments
    );
    assert!(
        completions.iter().all(|(_, n)| *n == 1),
        "a task completed twice or never: {completions:?}"
    );
    assert!(same_bits(
        &served_schedule(&restarted, &job.id),
        &offline_schedule(&spec, &dir)
    ));
}

#[test]
fn a_stale_lease_cannot_heartbeat_or_complete() {
    let dir = temp_dir("stale");
    let server = TestServer::start(
        &dir.join("oga.db"),
        ServerOptions {
            lease_secs: 0.5,
            ..Default::default()
        },
    );
    let spec = wave_job(Case::Kf, 500);
    let job = server
        .client()
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    let workers = server.worker_client();
    let claim = |name: &str| {
        workers
            .claim(&ClaimRequest {
                worker: name.into(),
                host: "test".into(),
                protocol: WORKER_PROTOCOL,
                claim_key: None,
            })
            .unwrap()
    };
    let old = claim("a").expect("the prepare task");
    // Let it expire and be reclaimed (backoff after the expiry included), bounded.
    let deadline = Instant::now() + Duration::from_secs(15);
    let new = loop {
        if let Some(l) = claim("b") {
            break l;
        }
        assert!(
            Instant::now() < deadline,
            "the expired lease was not reclaimed"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!((new.task_id, new.attempt), (old.task_id, old.attempt + 1));
    let hb = Heartbeat {
        attempt: old.attempt,
        steps_done: 0,
        steps_total: 0,
        checkpoint: None,
        remaining_s: None,
    };
    assert_eq!(
        workers.heartbeat(&old.token, &hb).unwrap_err().status(),
        Some(409)
    );
    let complete = Complete {
        attempt: old.attempt,
        result: "{}".into(),
    };
    assert_eq!(
        workers
            .complete(&old.token, &complete)
            .unwrap_err()
            .status(),
        Some(409)
    );
    // The current lease is untouched and still works.
    let hb = Heartbeat {
        attempt: new.attempt,
        steps_done: 0,
        steps_total: 0,
        checkpoint: None,
        remaining_s: None,
    };
    assert!(!workers.heartbeat(&new.token, &hb).unwrap().cancel);
    assert_eq!(server.client().job(&job.id).unwrap().phase, Phase::Prepare);
}

#[test]
fn cancel_stops_the_workers_and_idempotent_submission_returns_the_same_job() {
    let dir = temp_dir("cancel");
    let server = TestServer::start(
        &dir.join("oga.db"),
        ServerOptions {
            lease_secs: 2.0,
            ..Default::default()
        },
    );
    let client = server.client();
    let body = serde_json::to_string(&long_job()).unwrap();
    let job = client.submit_json(&body, Some("key-1")).unwrap();
    let again = client.submit_json(&body, Some("key-1")).unwrap();
    assert_eq!(job.id, again.id);
    let other = serde_json::to_string(&wave_job(Case::Kf, 100_000)).unwrap();
    assert_eq!(
        client
            .submit_json(&other, Some("key-1"))
            .unwrap_err()
            .status(),
        Some(422)
    );
    let mut worker = TestWorker::start(&server, "w");
    wait_for(&client, &job.id, 2 * MINUTE, |v| v.progress.steps_done > 20);
    assert_eq!(client.cancel(&job.id).unwrap().status, JobStatus::Cancelled);
    // The worker learns it at its next heartbeat and drops the task.
    let (rt, store) = open_store(&server.db);
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let counts = rt.block_on(store.task_counts(Some(&job.id))).unwrap();
        if !counts.iter().any(|(_, s, _)| s == "leased") {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "a task is still leased: {counts:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let progress = client.job(&job.id).unwrap().progress.steps_done;
    std::thread::sleep(Duration::from_secs(1));
    assert_eq!(
        client.job(&job.id).unwrap().progress.steps_done,
        progress,
        "work went on after the cancel"
    );
    assert!(
        worker.child.try_wait().unwrap().is_none(),
        "the worker stays up for other jobs"
    );
    worker.kill();
}

#[test]
fn bad_requests_get_their_own_problem_and_the_server_stays_up() {
    let dir = temp_dir("bad");
    let server = TestServer::start(
        &dir.join("oga.db"),
        ServerOptions {
            client_token: Some("client-secret".into()),
            worker_token: Some("worker-secret".into()),
            ..Default::default()
        },
    );
    let http = reqwest::blocking::Client::new();
    let valid = serde_json::to_value(wave_job(Case::Kf, 500)).unwrap();
    let with = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = valid.clone();
        edit(&mut v);
        v.to_string()
    };
    let nan_body = valid.to_string().replacen("1.2", "NaN", 1);
    struct Bad<'a> {
        what: &'a str,
        token: Option<&'a str>,
        body: String,
        status: u16,
        field: Option<&'a str>,
    }
    let cases = [
        Bad {
            what: "malformed JSON",
            token: Some("client-secret"),
            body: "{\"machine\":".into(),
            status: 400,
            field: None,
        },
        Bad {
            what: "NaN literal",
            token: Some("client-secret"),
            body: nan_body,
            status: 400,
            field: None,
        },
        Bad {
            what: "unknown field",
            token: Some("client-secret"),
            body: with(&|v| v["colour"] = "red".into()),
            status: 422,
            field: Some("colour"),
        },
        Bad {
            what: "wrong pose length",
            token: Some("client-secret"),
            body: with(&|v| {
                v["trajectory"]["toolpath"]["blocks"][0]["poses"][0] = serde_json::json!([1, 2, 3])
            }),
            status: 422,
            field: Some("trajectory.toolpath.blocks[0].poses[0]"),
        },
        Bad {
            what: "out-of-range gain",
            token: Some("client-secret"),
            body: with(&|v| v["reference_gains"]["y"]["kp"] = 9.0.into()),
            status: 422,
            field: Some("reference_gains.y.kp"),
        },
        Bad {
            what: "horizon over the limit",
            token: Some("client-secret"),
            body: with(&|v| v["search"]["horizon"] = 5000.into()),
            status: 422,
            field: Some("search.horizon"),
        },
        Bad {
            what: "too many levels",
            token: Some("client-secret"),
            body: with(&|v| {
                v["search"]["levels"] = serde_json::json!([-5, -4, -3, -2, -1, 0, 1, 2, 3, 4, 5])
            }),
            status: 422,
            field: Some("search.levels"),
        },
        Bad {
            what: "missing token",
            token: None,
            body: valid.to_string(),
            status: 401,
            field: None,
        },
        Bad {
            what: "unknown token",
            token: Some("nope"),
            body: valid.to_string(),
            status: 401,
            field: None,
        },
        Bad {
            what: "worker token on a client endpoint",
            token: Some("worker-secret"),
            body: valid.to_string(),
            status: 403,
            field: None,
        },
    ];
    for c in cases {
        let mut r = http
            .post(format!("{}/v1/jobs", server.url))
            .header("content-type", "application/json")
            .body(c.body);
        if let Some(t) = c.token {
            r = r.bearer_auth(t);
        }
        let response = r.send().unwrap();
        assert_eq!(response.status().as_u16(), c.status, "{}", c.what);
        assert_eq!(
            response.headers()["content-type"],
            "application/problem+json",
            "{}",
            c.what
        );
        let problem: serde_json::Value = response.json().unwrap();
        assert_eq!(problem["status"], c.status, "{}", c.what);
        assert!(
            !problem["detail"].as_str().unwrap().is_empty(),
            "{}",
            c.what
        );
        if let Some(f) = c.field {
            assert_eq!(problem["field"], f, "{}: {problem}", c.what);
        }
    }
    // An oversized body is refused from its Content-Length, before it is read.
    let problem = oversized_post(&server.url, "/v1/jobs", "client-secret", 40 << 20);
    assert!(problem.starts_with("HTTP/1.1 413"), "{problem}");
    assert!(
        problem.contains("application/problem+json") && problem.contains("\"status\":413"),
        "{problem}"
    );
    // A worker's delivery may be larger (a long part's trajectory or schedule), up to its own
    // bound: 40 MiB is read (and answered as a stale lease), 129 MiB refused unread.
    let complete = format!("/v1/leases/{}/complete", "0".repeat(64));
    let big = format!(r#"{{"attempt": 1, "result": "{}"}}"#, "x".repeat(40 << 20));
    let r = http
        .post(format!("{}{complete}", server.url))
        .bearer_auth("worker-secret")
        .header("content-type", "application/json")
        .body(big)
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 409, "a 40 MiB delivery is read");
    let problem = oversized_post(&server.url, &complete, "worker-secret", 129 << 20);
    assert!(problem.starts_with("HTTP/1.1 413"), "{problem}");
    assert!(
        problem.contains(&format!("exceeds {} bytes", 128 << 20)),
        "{problem}"
    );
    // Client token on a worker endpoint, and a lease that does not exist.
    let r = http
        .post(format!("{}/v1/leases", server.url))
        .bearer_auth("client-secret")
        .json(&serde_json::json!({"worker": "w", "host": "h"}))
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 403);
    let r = http
        .post(format!(
            "{}/v1/leases/{}/complete",
            server.url,
            "0".repeat(64)
        ))
        .bearer_auth("worker-secret")
        .json(&serde_json::json!({"attempt": 1, "result": "{}"}))
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 409);
    let r = http
        .get(format!("{}/v1/jobs?status=bogus", server.url))
        .bearer_auth("client-secret")
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);
    // Nothing was stored, and the server is still up.
    let list: serde_json::Value = http
        .get(format!("{}/v1/jobs", server.url))
        .bearer_auth("client-secret")
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 0);
    assert!(http
        .get(format!("{}/healthz", server.url))
        .send()
        .unwrap()
        .status()
        .is_success());
    let metrics = http
        .get(format!("{}/metrics", server.url))
        .bearer_auth("client-secret")
        .send()
        .unwrap()
        .text()
        .unwrap();
    assert!(
        metrics.contains("oga_jobs{status=\"queued\"} 0"),
        "{metrics}"
    );
    let openapi: serde_json::Value = http
        .get(format!("{}/v1/openapi.json", server.url))
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert!(openapi["paths"]["/v1/jobs"]["post"].is_object());
    assert!(openapi["paths"]["/v1/leases/{token}/heartbeat"]["post"].is_object());
}

#[test]
fn binding_beyond_loopback_without_tokens_is_refused() {
    let dir = temp_dir("exposure");
    let out = std::process::Command::new(binary("oga-server"))
        .args(["serve", "--bind", "0.0.0.0:0", "--db"])
        .arg(dir.join("oga.db"))
        .env_remove("OGA_CLIENT_TOKEN")
        .env_remove("OGA_WORKER_TOKEN")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("without authentication"), "{err}");
}

#[test]
fn listing_filters_by_status_and_pages() {
    let dir = temp_dir("list");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let client = server.client();
    let body = serde_json::to_string(&wave_job(Case::Kf, 500)).unwrap();
    let ids: Vec<String> = (0..3)
        .map(|i| {
            client
                .submit_json(&body, Some(&format!("k{i}")))
                .unwrap()
                .id
        })
        .collect();
    client.cancel(&ids[1]).unwrap();
    let http = reqwest::blocking::Client::new();
    let page = |q: &str| -> serde_json::Value {
        http.get(format!("{}/v1/jobs?{q}", server.url))
            .send()
            .unwrap()
            .json()
            .unwrap()
    };
    assert_eq!(page("status=queued")["jobs"].as_array().unwrap().len(), 2);
    assert_eq!(page("status=cancelled")["jobs"][0]["id"], ids[1].as_str());
    let first = page("limit=2");
    assert_eq!(first["jobs"].as_array().unwrap().len(), 2);
    let cursor = first["next_cursor"].as_str().unwrap();
    let second = page(&format!("limit=2&cursor={cursor}"));
    assert_eq!(second["jobs"].as_array().unwrap().len(), 1);
    let mut all: Vec<String> = first["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .chain(second["jobs"].as_array().unwrap())
        .map(|j| j["id"].as_str().unwrap().to_string())
        .collect();
    all.sort();
    let mut expected = ids.clone();
    expected.sort();
    assert_eq!(all, expected);
}

/// Posts headers announcing a 40 MiB job body over a raw socket and returns the server's answer,
/// which comes before any of the body is sent.
/// A POST to `path` that announces `length` bytes and sends none of them: the answer's head.
fn oversized_post(url: &str, path: &str, token: &str, length: usize) -> String {
    use std::io::{Read, Write};
    let addr = url.trim_start_matches("http://");
    let mut stream = std::net::TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    write!(stream, "POST {path} HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}\r\nContent-Type: application/json\r\nContent-Length: {length}\r\n\r\n").unwrap();
    let mut answer = vec![0; 4096];
    let n = stream.read(&mut answer).unwrap_or(0);
    String::from_utf8_lossy(&answer[..n]).to_string()
}

#[test]
fn sigterm_makes_a_worker_checkpoint_and_release_its_lease() {
    let dir = temp_dir("sigterm");
    let server = TestServer::start(
        &dir.join("oga.db"),
        ServerOptions {
            lease_secs: 30.0,
            ..Default::default()
        },
    );
    let client = server.client();
    let spec = long_job();
    let job = client
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    let mut first = TestWorker::start(&server, "first");
    let seen = wait_for(&client, &job.id, 2 * MINUTE, |v| {
        v.progress.steps_done >= 100
    });
    let status = first.terminate().expect("the worker exits after SIGTERM");
    assert!(status.success(), "{status:?}");
    // Released at once (not after the lease expires), with a checkpoint at least as far as seen.
    let (rt, store) = open_store(&server.db);
    let counts = rt.block_on(store.task_counts(Some(&job.id))).unwrap();
    assert!(
        counts.contains(&("segment".into(), "queued".into(), 1)),
        "{counts:?}"
    );
    let released = client.job(&job.id).unwrap().progress.steps_done;
    assert!(
        released >= seen.progress.steps_done,
        "{released} < {}",
        seen.progress.steps_done
    );
    let _second = TestWorker::start(&server, "second");
    let done = wait_final(&client, &job.id, 3 * MINUTE);
    assert_eq!(done.status, JobStatus::Done);
    assert!(same_bits(
        &served_schedule(&server, &job.id),
        &offline_schedule(&spec, &dir)
    ));
}

#[test]
fn an_uploaded_apt_program_gives_the_schedule_of_the_same_program_inline() {
    let dir = temp_dir("upload");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let client = server.client();
    let spec = wave_job(Case::Kf, 300);
    let apt = Command::new(binary("oga-worker"))
        .args(["example", "wave", "--passes", "1", "--format", "apt"])
        .output()
        .unwrap();
    assert!(apt.status.success());
    // As a commercial post would write it: words without effect on the path around the moves
    // (listed in the report), CRLF line ends.
    let apt = format!(
        "MACHIN/MILL,1\nMODE/MILL\nCSI_TOOL_PATH/START,FINISH\nSPINDL/RPM,12000,CLW\n\
         COOLNT/FLOOD\n{}",
        String::from_utf8(apt.stdout)
            .unwrap()
            .replace("FINI", "OPSTOP\nFINI")
    )
    .replace('\n', "\r\n");

    // The rest of the spec, without the trajectory (the program) and the tool (its CUTTER/).
    let mut rest = serde_json::to_value(&spec).unwrap();
    let object = rest.as_object_mut().unwrap();
    object.remove("trajectory");
    object.remove("tool");
    let rest = rest.to_string();

    // Malformed programs and parts are refused with the line or the part named; no job is made.
    // The third GOTO gets eight values.
    let third = apt.match_indices("GOTO/").nth(2).unwrap().0;
    let broken = format!("{}GOTO/1,2,{}", &apt[..third], &apt[third + 5..]);
    let bad_line = 1 + apt[..third].matches('\n').count();
    let refusals = [
        (
            "wave.apt",
            broken.as_str(),
            "trajectory.program.text",
            format!("line {bad_line},"),
        ),
        ("wave.txt", apt.as_str(), "format", "file name".to_string()),
    ];
    for (file_name, text, field, detail) in refusals {
        let e = client
            .submit_program(file_name, text, Some(&rest))
            .unwrap_err();
        let problem = e.problem().unwrap_or_else(|| panic!("{e}"));
        assert_eq!(
            (e.status(), problem.field.as_deref()),
            (Some(422), Some(field))
        );
        assert!(problem.detail.contains(&detail), "{}", problem.detail);
    }
    // Parts the form does not know, or without the program: refused, naming the part.
    let form_problem = |form: reqwest::blocking::multipart::Form| -> serde_json::Value {
        let r = reqwest::blocking::Client::new()
            .post(format!("{}/v1/jobs", server.url))
            .multipart(form)
            .send()
            .unwrap();
        assert_eq!(r.status().as_u16(), 422);
        r.json().unwrap()
    };
    use reqwest::blocking::multipart::{Form, Part};
    let program = || Part::text(apt.clone()).file_name("wave.apt");
    let p = form_problem(Form::new().part("program", program()).text("colour", "red"));
    assert_eq!(p["field"], "colour", "{p}");
    let p = form_problem(Form::new().text("spec", rest.clone()));
    assert_eq!(p["field"], "program", "{p}");
    let p = form_problem(
        Form::new()
            .part("program", program())
            .part("program", program()),
    );
    assert_eq!(p["field"], "program", "{p}");
    assert!(p["detail"].as_str().unwrap().contains("twice"), "{p}");
    let with_trajectory = serde_json::to_string(&spec).unwrap();
    let p = form_problem(
        Form::new()
            .part("program", program())
            .text("spec", with_trajectory),
    );
    assert_eq!(p["field"], "trajectory", "{p}");
    let p = form_problem(
        Form::new()
            .part("program", program())
            .text("format", "step"),
    );
    assert_eq!(p["field"], "format", "{p}");

    let conflicting = rest.replace(
        "\"search\"",
        "\"tool\":{\"torus_radius_mm\":0.0,\"tube_radius_mm\":3.0},\"search\"",
    );
    let e = client
        .submit_program("wave.apt", &apt, Some(&conflicting))
        .unwrap_err();
    assert_eq!(
        e.problem().and_then(|p| p.field.as_deref()),
        Some("tool"),
        "{e}"
    );
    let listed: serde_json::Value = reqwest::blocking::get(format!("{}/v1/jobs", server.url))
        .unwrap()
        .json()
        .unwrap();
    assert_eq!(listed["jobs"].as_array().unwrap().len(), 0, "{listed}");

    let uploaded = client
        .submit_program("wave.apt", &apt, Some(&rest))
        .unwrap();
    // The same program inline in a JSON spec, with the tool its CUTTER/ gives.
    let mut inline = spec.clone();
    inline.trajectory = oga_api::spec::TrajectorySpec::Program(oga_api::spec::ProgramSpec::new(
        oga_engine::program::ProgramFormat::Apt,
        apt.clone(),
    ));
    let submitted = client
        .submit_json(&serde_json::to_string(&inline).unwrap(), None)
        .unwrap();
    let _w1 = TestWorker::start(&server, "w1");
    let _w2 = TestWorker::start(&server, "w2");
    for id in [&uploaded.id, &submitted.id] {
        let done = wait_final(&client, id, 4 * MINUTE);
        assert_eq!(done.status, JobStatus::Done, "{done:?}");
    }
    let (a, b) = (
        served_schedule(&server, &uploaded.id),
        served_schedule(&server, &submitted.id),
    );
    assert!(!a.is_empty());
    assert!(same_bits(&a, &b), "the uploaded program's schedule differs");
    let report: Report =
        reqwest::blocking::get(format!("{}/v1/jobs/{}/report", server.url, uploaded.id))
            .unwrap()
            .json()
            .unwrap();
    let program = report.program.as_ref().expect("program notes");
    let (applied, ignored) = (&program.applied, &program.ignored);
    for word in ["MACHIN", "MODE", "CSI_TOOL_PATH", "SPINDL", "COOLNT", "$$"] {
        assert_eq!(ignored.get(word), Some(&1), "{word}: {program:?}");
    }
    for word in ["UNITS", "OPSTOP"] {
        assert_eq!(applied.get(word), Some(&1), "{word}: {program:?}");
    }
    // Planned within the default tolerance, every point measured; the optional stop is the
    // last rest.
    let plan = report.trajectory.plan.as_ref().expect("a plan");
    let tolerance = plan.tolerance.map(|t| t.position_mm);
    assert_eq!(tolerance, Some(0.01), "{plan}");
    assert!(plan.deviation.max_um <= 10.0, "{plan}");
    assert_eq!(plan.deviation.points, 805, "{plan}");
    let optional_stops = plan.stops.get(&StopCause::OptionalStop);
    assert_eq!(optional_stops, Some(&1), "{plan}");
}

#[test]
fn a_job_submitted_with_its_own_machine_profile_is_stored_and_run_on_it() {
    use oga_api::identification::{merge, AxisIdentification, Identification};
    use oga_engine::identify::{Estimate, Parameter, Residuals};
    let dir = temp_dir("own-profile");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let client = server.client();
    let base = oga_engine::profile::MachineProfile::mikron_ucp710();

    // A heavier Y (as `identify` might find it) is stable only up to KP ≈ 3.17: the raw profile
    // with the built-in range up to 3.4 is refused at submit, naming the range.
    let mut raw = base.clone();
    raw.axes.y.inertia_kg_m2 = 0.0123;
    let mut spec = wave_job(Case::Kf, 300);
    spec.machine = oga_api::MachineSpec::Profile(Box::new(raw));
    let refused = client
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap_err();
    assert_eq!(refused.status(), Some(422));
    assert_eq!(
        refused.problem().unwrap().field.as_deref(),
        Some("machine.profile.axes.y.kp_range")
    );

    // `profile merge` narrows the range to the fitted drive's bound; that profile is kept.
    let estimate = |parameter, value| Estimate {
        parameter,
        value,
        std_error: Some(1e-5),
        ci95: Some([value - 2e-5, value + 2e-5]),
        initial: 0.0105,
    };
    let fit = Identification {
        base: base.name.clone(),
        trace: "trace.csv".into(),
        axes: [(
            "y".to_string(),
            AxisIdentification {
                estimates: vec![estimate(Parameter::InertiaKgM2, 0.0123)],
                residuals: Residuals {
                    rms_position: 0.0,
                    rms_tracking_error: 0.1,
                    rms_current_a: None,
                    rms_measured_current_a: None,
                },
                samples: 1000,
                iterations: 4,
                start: "base profile".into(),
                warnings: vec![],
            },
        )]
        .into(),
    };
    let (mut profile, notes) = merge(&base, &[fit]).unwrap();
    profile.name = "fitted".into();
    assert!(profile.axes.y.kp_range[1] < 3.4, "{notes:?}");
    assert_eq!(notes.len(), 1, "{notes:?}");
    spec.machine = oga_api::MachineSpec::Profile(Box::new(profile.clone()));
    let job = client
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    let stored = client.spec(&job.id).unwrap();
    let back: oga_engine::profile::MachineProfile =
        serde_json::from_value(stored["machine"]["profile"].clone()).unwrap();
    assert_eq!(back, profile);
    let missing = client.spec("no-such-job").unwrap_err();
    assert_eq!(missing.status(), Some(404));

    let _worker = TestWorker::start(&server, "w");
    let done = wait_final(&client, &job.id, 2 * MINUTE);
    assert_eq!(done.status, JobStatus::Done, "{done:?}");
    let report = client.report(&job.id).unwrap();
    let report: Report = serde_json::from_value(report).unwrap();
    assert_eq!(report.machine, "fitted");
    assert!(
        same_bits(
            &served_schedule(&server, &job.id),
            &offline_schedule(&spec, &dir)
        ),
        "the served schedule differs from `oga-worker run` on the same profile"
    );
}
