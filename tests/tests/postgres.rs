//! Several servers on one PostgreSQL database: a job submitted to one finishes through the
//! other, and a server killed mid-run loses nothing. They need a cluster (`OGA_TEST_POSTGRES`,
//! which `.ci/postgres.sh` starts); without one they are reported as ignored, with the reason,
//! and `--include-ignored` without a cluster fails with the same reason.

use oga_api::wire::{ClaimRequest, Complete, Heartbeat, JobStatus, WORKER_PROTOCOL};
use oga_e2e::*;
use oga_engine::search::Case;
use std::time::{Duration, Instant};

const NEEDS: &str = "needs a PostgreSQL cluster: OGA_TEST_POSTGRES=postgres://… (.ci/postgres.sh)";

fn cluster() {
    assert!(postgres_cluster().is_some(), "{NEEDS}");
}

/// Every task of `job` accepted exactly once, read through the store.
fn assert_done_exactly_once(db: &std::path::Path, job: &str) {
    let (rt, store) = open_store(db);
    let completions = rt.block_on(store.completions(job)).unwrap();
    assert!(
        !completions.is_empty() && completions.iter().all(|(_, n)| *n == 1),
        "{job}: {completions:?}"
    );
}

#[test]
#[ignore = "needs a PostgreSQL cluster: OGA_TEST_POSTGRES=postgres://… (.ci/postgres.sh)"]
fn a_job_submitted_to_one_server_finishes_through_the_other() {
    cluster();
    let dir = temp_dir("pg-two-servers");
    let db = dir.join("shared.db");
    let a = TestServer::start(&db, ServerOptions::default());
    let b = TestServer::start(&db, ServerOptions::default());
    let _worker = TestWorker::start_logged(&b, "only-on-b", &dir.join("w.log"));
    let spec = serde_json::to_string(&wave_job(Case::Kf, 150)).unwrap();
    let job = a.client().submit_json(&spec, Some("once")).unwrap();
    // The same key sent to the other server is the same job.
    let again = b.client().submit_json(&spec, Some("once")).unwrap();
    assert_eq!(again.id, job.id);
    let done = wait_final(&a.client(), &job.id, Duration::from_secs(240));
    assert_eq!(done.status, JobStatus::Done, "{done:?}");
    let through_b = b.client().job(&job.id).unwrap();
    assert_eq!(through_b.status, JobStatus::Done);
    assert_eq!(
        a.client().report(&job.id).unwrap(),
        b.client().report(&job.id).unwrap(),
        "both servers serve the one report"
    );
    assert_done_exactly_once(&db, &job.id);
    let (rt, store) = open_store(&db);
    let leases = rt.block_on(store.leases(&job.id)).unwrap();
    assert!(
        leases
            .iter()
            .all(|l| l.worker_id == "only-on-b" && l.state == "completed"),
        "{leases:?}"
    );
}

#[test]
#[ignore = "needs a PostgreSQL cluster: OGA_TEST_POSTGRES=postgres://… (.ci/postgres.sh)"]
fn a_server_killed_mid_run_loses_nothing_and_its_workers_go_on_with_the_other() {
    cluster();
    let dir = temp_dir("pg-kill-a-server");
    let db = dir.join("shared.db");
    let options = ServerOptions {
        lease_secs: 4.0,
        ..Default::default()
    };
    let mut a = TestServer::start(&db, options.clone());
    let b = TestServer::start(&db, options);
    let ids: Vec<String> = (0..6)
        .map(|i| {
            let mut spec = wave_job(Case::Kf, 150);
            spec.name = Some(format!("shared {i}"));
            let text = serde_json::to_string(&spec).unwrap();
            a.client().submit_json(&text, None).unwrap().id
        })
        .collect();
    let logs = [dir.join("wa.log"), dir.join("wb.log")];
    let _workers = [
        TestWorker::start_on_servers(&[&a, &b], "a-first", &logs[0]),
        TestWorker::start_on_servers(&[&b, &a], "b-first", &logs[1]),
    ];
    // Kill -9 server a once some job is done and others are under way.
    let finished = |server: &TestServer| {
        ids.iter()
            .filter(|id| server.client().job(id).unwrap().status.is_final())
            .count()
    };
    let deadline = Instant::now() + Duration::from_secs(120);
    while finished(&b) < 1 {
        assert!(Instant::now() < deadline, "no job finished before the kill");
        std::thread::sleep(Duration::from_millis(100));
    }
    a.kill();
    let killed_at = Instant::now();
    let deadline = Instant::now() + Duration::from_secs(360);
    while finished(&b) < ids.len() {
        assert!(
            Instant::now() < deadline,
            "the jobs did not finish on the server left"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let (rt, store) = open_store(&db);
    for id in &ids {
        let v = b.client().job(id).unwrap();
        assert_eq!(v.status, JobStatus::Done, "{v:?}");
        assert_done_exactly_once(&db, id);
        // The workers lived through the kill, so no lease expired: nothing was charged.
        let leases = rt.block_on(store.leases(id)).unwrap();
        assert!(
            leases.iter().all(|l| l.state == "completed"),
            "{id}: {leases:?}"
        );
    }
    // Both workers claimed after the kill: the one that began on a went on with b.
    let since = killed_at.elapsed().as_millis() as i64;
    let now = store.now_ms();
    let mut after: Vec<String> = ids
        .iter()
        .flat_map(|id| rt.block_on(store.leases(id)).unwrap())
        .filter(|l| l.claimed_ms >= now - since)
        .map(|l| l.worker_id)
        .collect();
    after.sort();
    after.dedup();
    assert_eq!(after, ["a-first", "b-first"], "claims after the kill");
}

#[test]
#[ignore = "needs a PostgreSQL cluster: OGA_TEST_POSTGRES=postgres://… (.ci/postgres.sh)"]
fn servers_started_together_share_leases_fencing_and_pages() {
    cluster();
    let dir = temp_dir("pg-together");
    let db = dir.join("shared.db");
    let options = ServerOptions {
        lease_secs: 0.5,
        ..Default::default()
    };
    // Both migrate the fresh database at once: sqlx's advisory lock makes one wait.
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(|| TestServer::start(&db, options.clone()));
        let b = s.spawn(|| TestServer::start(&db, options.clone()));
        (a.join().unwrap(), b.join().unwrap())
    });
    let spec = serde_json::to_string(&wave_job(Case::Kf, 500)).unwrap();
    let job = a.client().submit_json(&spec, None).unwrap();
    let claim = |server: &TestServer, name: &str| {
        server
            .worker_client()
            .claim(&ClaimRequest {
                worker: name.into(),
                host: "test".into(),
                protocol: WORKER_PROTOCOL,
                claim_key: None,
            })
            .unwrap()
    };
    let heartbeat = |attempt| Heartbeat {
        attempt,
        steps_done: 0,
        steps_total: 0,
        checkpoint: None,
        remaining_s: None,
    };
    // A lease granted by a is renewed through b.
    let old = claim(&a, "worker-via-a").expect("the prepare task");
    assert!(
        !b.worker_client()
            .heartbeat(&old.token, &heartbeat(old.attempt))
            .unwrap()
            .cancel
    );
    // Let it expire; whichever server reaps it, b hands it out again.
    let deadline = Instant::now() + Duration::from_secs(15);
    let new = loop {
        if let Some(l) = claim(&b, "worker-via-b") {
            break l;
        }
        assert!(
            Instant::now() < deadline,
            "the expired lease was not reclaimed"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!((new.task_id, new.attempt), (old.task_id, old.attempt + 1));
    // The old lease is fenced on both servers (409), and the current one works on both.
    for server in [&a, &b] {
        let stale = server.worker_client();
        assert_eq!(
            stale
                .heartbeat(&old.token, &heartbeat(old.attempt))
                .unwrap_err()
                .status(),
            Some(409)
        );
        let complete = Complete {
            attempt: old.attempt,
            result: "{}".into(),
        };
        assert_eq!(
            stale.complete(&old.token, &complete).unwrap_err().status(),
            Some(409)
        );
        assert!(
            !stale
                .heartbeat(&new.token, &heartbeat(new.attempt))
                .unwrap()
                .cancel
        );
    }
    // The queue page of either server lists the job and the workers both servers saw.
    for server in [&a, &b] {
        let page = reqwest::blocking::get(format!("{}/", server.url))
            .unwrap()
            .text()
            .unwrap();
        assert!(page.contains(&job.id), "the job on {}", server.url);
        assert!(
            page.contains("worker-via-a") && page.contains("worker-via-b"),
            "both workers on {}",
            server.url
        );
    }
}
