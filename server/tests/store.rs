//! Every state transition of the store, one guarded statement each.

use oga_api::wire::{PreparedArtifact, TaskKind, VerifyArtifact};
use oga_engine::search::SegmentSpec;
use oga_server::store::{NewJob, Policy, Store, StoreError};
use std::path::PathBuf;

fn db_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("oga-store-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("oga.db")
}

async fn store(name: &str, policy: Policy) -> Store {
    Store::open(&db_path(name), policy).await.unwrap()
}

fn job<'a>(key: Option<&'a str>, body: &'a str) -> NewJob<'a> {
    NewJob {
        name: Some("t"),
        submitter: None,
        priority: 0,
        search_case: "kf",
        spec_json: "{}",
        idempotency_key: key,
        body_hash: body,
    }
}

/// A prepared artefact with `n` segments of 10 steps (the trajectory content is irrelevant here).
fn prepared(n: usize) -> String {
    let segments = (0..n)
        .map(|i| SegmentSpec {
            index: i,
            start: 10 * i,
            end: 10 * (i + 1),
            warmup: 0,
            boundary: oga_engine::search::Boundary::Independent,
        })
        .collect();
    let trajectory =
        oga_engine::trajectory::Trajectory::from_setpoints(vec![[0.0; 5]; 2], vec![true; 2]);
    let gains = oga_engine::profile::MachineProfile::mikron_ucp710()
        .axes
        .map(|_, p| p.default_gains);
    serde_json::to_string(&PreparedArtifact {
        trajectory,
        tuned: vec![],
        reference_gains: gains,
        calibration: None,
        restart: Default::default(),
        restart_calibration: None,
        segments,
        ref_mean_abs_um: 2.0,
    })
    .unwrap()
}

fn verified() -> String {
    let report = serde_json::json!({"ref": {"mean_abs_um": 2.0}, "oga": {"mean_abs_um": 0.5}});
    let schedule = oga_api::wire::ScheduleDoc {
        ipo_period_s: 0.006,
        axes: vec![],
        kp_unit: "x".into(),
        rows: vec![],
    };
    serde_json::to_string(&VerifyArtifact {
        report,
        schedule,
        figures: None,
    })
    .unwrap()
}

async fn state_of(s: &Store, job: &str) -> Vec<(String, String, i64)> {
    s.task_counts(Some(job)).await.unwrap()
}

#[tokio::test]
async fn submit_creates_a_queued_job_with_a_prepare_task_and_honours_idempotency() {
    let s = store("submit", Policy::default()).await;
    let (a, created) = s.submit(job(Some("k1"), "h1")).await.unwrap();
    assert!(created);
    assert_eq!((a.status.as_str(), a.phase.as_str()), ("queued", "prepare"));
    assert_eq!(
        state_of(&s, &a.id).await,
        vec![("prepare".into(), "queued".into(), 1)]
    );
    let (b, created) = s.submit(job(Some("k1"), "h1")).await.unwrap();
    assert!(!created);
    assert_eq!(a.id, b.id);
    assert!(matches!(
        s.submit(job(Some("k1"), "other")).await,
        Err(StoreError::IdempotencyConflict)
    ));
    assert_eq!(
        s.jobs(None, None, 10).await.unwrap().len(),
        1,
        "no job was added"
    );
}

#[tokio::test]
async fn a_job_runs_through_prepare_segments_and_verify_to_done() {
    let s = store("flow", Policy::default()).await;
    let (j, _) = s.submit(job(None, "h")).await.unwrap();
    let c = s.claim("w1", "h").await.unwrap().unwrap();
    assert_eq!((c.kind, c.attempt), (TaskKind::Prepare, 1));
    assert_eq!(s.job(&j.id).await.unwrap().unwrap().status, "running");
    assert!(
        s.claim("w2", "h").await.unwrap().is_none(),
        "nothing else to do yet"
    );
    s.complete(&c.token, c.attempt, &prepared(2)).await.unwrap();
    let row = s.job(&j.id).await.unwrap().unwrap();
    assert_eq!((row.phase.as_str(), row.steps_total), ("search", 20));
    let mut counts = state_of(&s, &j.id).await;
    counts.sort();
    assert_eq!(
        counts,
        vec![
            ("prepare".into(), "done".into(), 1),
            ("segment".into(), "queued".into(), 2),
            ("verify".into(), "blocked".into(), 1)
        ]
    );
    let a = s.claim("w1", "h").await.unwrap().unwrap();
    let b = s.claim("w2", "h").await.unwrap().unwrap();
    assert_eq!((a.kind, b.kind), (TaskKind::Segment, TaskKind::Segment));
    assert_eq!(a.segment.unwrap().index, 0);
    s.complete(&a.token, a.attempt, "{}").await.unwrap();
    assert!(
        s.claim("w1", "h").await.unwrap().is_none(),
        "verify waits for every segment"
    );
    s.complete(&b.token, b.attempt, "{}").await.unwrap();
    let v = s.claim("w1", "h").await.unwrap().unwrap();
    assert_eq!(v.kind, TaskKind::Verify);
    assert_eq!(v.segment_results.len(), 2);
    s.complete(&v.token, v.attempt, &verified()).await.unwrap();
    let row = s.job(&j.id).await.unwrap().unwrap();
    assert_eq!(
        (row.status.as_str(), row.phase.as_str()),
        ("done", "finished")
    );
    assert_eq!(row.oga_mean_um, Some(0.5));
    assert!(s.result(&j.id).await.unwrap().is_some());
    assert!(s
        .completions(&j.id)
        .await
        .unwrap()
        .iter()
        .all(|(_, n)| *n == 1));
}

#[tokio::test]
async fn a_lease_that_is_not_current_changes_nothing() {
    let s = store(
        "stale",
        Policy {
            lease_ms: 1,
            ..Policy::default()
        },
    )
    .await;
    let (j, _) = s.submit(job(None, "h")).await.unwrap();
    let old = s.claim("w1", "h").await.unwrap().unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    assert_eq!(s.reap().await.unwrap(), 1);
    // Backoff after the expiry counts as a failure; wait it out.
    tokio::time::sleep(std::time::Duration::from_millis(1100)).await;
    let new = s.claim("w2", "h").await.unwrap().unwrap();
    assert_eq!(new.attempt, 2);
    assert!(matches!(
        s.heartbeat(&old.token, old.attempt, (0, 0), None).await,
        Err(StoreError::StaleLease)
    ));
    assert!(matches!(
        s.complete(&old.token, old.attempt, &prepared(1)).await,
        Err(StoreError::StaleLease)
    ));
    assert!(matches!(
        s.fail(&old.token, old.attempt, "x", true).await,
        Err(StoreError::StaleLease)
    ));
    assert!(matches!(
        s.release(&old.token, old.attempt, None).await,
        Err(StoreError::StaleLease)
    ));
    // The current lease with a wrong attempt is stale too.
    assert!(matches!(
        s.heartbeat(&new.token, 1, (0, 0), None).await,
        Err(StoreError::StaleLease)
    ));
    assert_eq!(
        state_of(&s, &j.id).await,
        vec![("prepare".into(), "leased".into(), 1)]
    );
}

#[tokio::test]
async fn heartbeats_extend_the_lease_and_keep_the_checkpoint_for_the_next_attempt() {
    let s = store(
        "heartbeat",
        Policy {
            lease_ms: 200,
            backoff_ms: 1,
            ..Policy::default()
        },
    )
    .await;
    s.submit(job(None, "h")).await.unwrap();
    let c = s.claim("w1", "h").await.unwrap().unwrap();
    let checkpoint = r#"{"k":1}"#;
    let (expires, cancel) = s
        .heartbeat(&c.token, c.attempt, (3, 10), Some(checkpoint))
        .await
        .unwrap();
    assert!(!cancel && expires >= c.expires_ms);
    tokio::time::sleep(std::time::Duration::from_millis(250)).await;
    assert_eq!(s.reap().await.unwrap(), 1);
    tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    let again = s.claim("w2", "h").await.unwrap().unwrap();
    let hash = again
        .checkpoint_hash
        .expect("the checkpoint survives the expiry");
    assert_eq!(
        s.artifact(&hash).await.unwrap().unwrap().1,
        checkpoint.as_bytes()
    );
}

#[tokio::test]
async fn failures_retry_with_backoff_then_fail_the_job_keeping_the_error() {
    let s = store(
        "fail",
        Policy {
            max_failures: 2,
            backoff_ms: 50,
            ..Policy::default()
        },
    )
    .await;
    let (j, _) = s.submit(job(None, "h")).await.unwrap();
    let c = s.claim("w1", "h").await.unwrap().unwrap();
    s.fail(&c.token, c.attempt, "disk full", true)
        .await
        .unwrap();
    assert!(s.claim("w1", "h").await.unwrap().is_none(), "backing off");
    tokio::time::sleep(std::time::Duration::from_millis(120)).await;
    let c = s.claim("w1", "h").await.unwrap().unwrap();
    assert_eq!(c.attempt, 2);
    s.fail(&c.token, c.attempt, "disk full again", true)
        .await
        .unwrap();
    let row = s.job(&j.id).await.unwrap().unwrap();
    assert_eq!(row.status, "failed");
    assert!(row.error.unwrap().contains("disk full again"));
}

#[tokio::test]
async fn a_non_retryable_failure_fails_at_once() {
    let s = store("fatal", Policy::default()).await;
    let (j, _) = s.submit(job(None, "h")).await.unwrap();
    let c = s.claim("w1", "h").await.unwrap().unwrap();
    s.fail(
        &c.token,
        c.attempt,
        "the planner cannot meet the limits",
        false,
    )
    .await
    .unwrap();
    assert_eq!(s.job(&j.id).await.unwrap().unwrap().status, "failed");
}

#[tokio::test]
async fn release_requeues_without_counting_a_failure() {
    let s = store("release", Policy::default()).await;
    s.submit(job(None, "h")).await.unwrap();
    let c = s.claim("w1", "h").await.unwrap().unwrap();
    s.release(&c.token, c.attempt, Some(r#"{"k":2}"#))
        .await
        .unwrap();
    let again = s.claim("w2", "h").await.unwrap().unwrap();
    assert_eq!(again.attempt, 2);
    assert!(again.checkpoint_hash.is_some());
}

#[tokio::test]
async fn cancel_stops_queued_tasks_at_once_and_leased_ones_at_their_heartbeat() {
    let s = store("cancel", Policy::default()).await;
    let (j, _) = s.submit(job(None, "h")).await.unwrap();
    let c = s.claim("w1", "h").await.unwrap().unwrap();
    s.complete(&c.token, c.attempt, &prepared(2)).await.unwrap();
    let a = s.claim("w1", "h").await.unwrap().unwrap();
    assert!(s.cancel(&j.id).await.unwrap());
    assert!(
        !s.cancel(&j.id).await.unwrap(),
        "a second cancel changes nothing"
    );
    assert!(
        s.claim("w2", "h").await.unwrap().is_none(),
        "queued tasks were cancelled"
    );
    let (_, cancel) = s
        .heartbeat(&a.token, a.attempt, (1, 10), None)
        .await
        .unwrap();
    assert!(cancel);
    assert!(state_of(&s, &j.id)
        .await
        .iter()
        .all(|(k, st, _)| k == "prepare" || st == "cancelled"));
    assert_eq!(s.job(&j.id).await.unwrap().unwrap().status, "cancelled");
}

#[tokio::test]
async fn higher_priority_tasks_are_claimed_first() {
    let s = store("priority", Policy::default()).await;
    let (low, _) = s.submit(job(None, "a")).await.unwrap();
    let mut urgent = job(None, "b");
    urgent.priority = 5;
    let (high, _) = s.submit(urgent).await.unwrap();
    assert_eq!(s.claim("w", "h").await.unwrap().unwrap().job_id, high.id);
    assert_eq!(s.claim("w", "h").await.unwrap().unwrap().job_id, low.id);
}

#[tokio::test]
async fn jobs_survive_reopening_the_database() {
    let path = db_path("reopen");
    let id = {
        let s = Store::open(&path, Policy::default()).await.unwrap();
        s.submit(job(None, "h")).await.unwrap().0.id
    };
    let s = Store::open(&path, Policy::default()).await.unwrap();
    assert_eq!(s.job(&id).await.unwrap().unwrap().status, "queued");
    assert_eq!(s.jobs(Some("queued"), None, 10).await.unwrap().len(), 1);
}
