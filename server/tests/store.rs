//! Every state transition of the store, one guarded statement each. With `OGA_TEST_POSTGRES`
//! set (a URL to a throw-away cluster, `.ci/postgres.sh`) every test runs on a fresh PostgreSQL
//! database instead of a SQLite file; the one migration test of SQLite's own schema history
//! stays on SQLite.

use oga_api::wire::{JobStatus, PreparedArtifact, RobustnessShare, TaskKind, VerifyArtifact};
use oga_engine::axis::{Axis, Gains, PerAxis};
use oga_engine::calibrate::{Calibration, Descent, WindowsSummary};
use oga_engine::drive::DriveParams;
use oga_engine::heldout::{HeldOutPart, TASK_HELD_OUT_FROM};
use oga_engine::profile::MachineProfile;
use oga_engine::robustness::{ScheduleOnModels, TASK_MODELS};
use oga_engine::search::Member;
use oga_engine::search::PrepassOutcome;
use oga_engine::search::{plan_segments, Case, SearchState, SegmentResult, SegmentSpec};
use oga_engine::trajectory::Trajectory;
use oga_server::store::{fresh_postgres_database, Location, NewJob, Policy, Store, StoreError};
use std::path::PathBuf;

fn db_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("oga-store-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("oga.db")
}

/// The store of test `name`: a fresh SQLite file, or a fresh database on the PostgreSQL cluster
/// that `OGA_TEST_POSTGRES` names.
async fn location(name: &str) -> Location {
    match std::env::var("OGA_TEST_POSTGRES") {
        Ok(cluster) if !cluster.is_empty() => {
            let db = format!("oga_store_{}", name.replace('-', "_"));
            fresh_postgres_database(&cluster, &db).await.unwrap()
        }
        _ => Location::Sqlite(db_path(name)),
    }
}

async fn store(name: &str, policy: Policy) -> Store {
    Store::connect(&location(name).await, policy).await.unwrap()
}

/// A clock the test moves by hand, so lease expiry and backoff need no sleeping.
#[derive(Clone)]
struct ManualClock(std::sync::Arc<std::sync::atomic::AtomicI64>);

impl ManualClock {
    fn advance(&self, ms: i64) {
        self.0.fetch_add(ms, std::sync::atomic::Ordering::SeqCst);
    }
}

async fn clocked_store(name: &str, policy: Policy) -> (Store, ManualClock) {
    let clock = ManualClock(std::sync::Arc::new(std::sync::atomic::AtomicI64::new(
        1_700_000_000_000,
    )));
    let reading = clock.0.clone();
    let s = Store::connect_with_clock(
        &location(name).await,
        policy,
        std::sync::Arc::new(move || reading.load(std::sync::atomic::Ordering::SeqCst)),
    )
    .await
    .unwrap();
    (s, clock)
}

/// A job spec whose plan cuts every 10 steps (`restart: carry`, `segment_steps: 10`).
fn spec_json() -> &'static str {
    static SPEC: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    SPEC.get_or_init(|| {
        let mut spec = oga_api::spec::JobSpec::wave_example(1);
        spec.search.case = Case::Kf;
        // One search per segment, so the plan has one task per piece.
        spec.search.preset = oga_engine::search::Preset::Paper;
        spec.search.restart = oga_engine::search::Restart::Carry;
        spec.search.segment_steps = 10;
        spec.search.warmup_steps = 0;
        // `K*` given: the job starts with its prepare task (calibrating jobs: below).
        spec.reference_gains = Some(default_gains());
        serde_json::to_string(&spec).unwrap()
    })
}

fn default_gains() -> oga_api::spec::PartialAxes<Gains> {
    oga_api::spec::PartialAxes::from_all(
        &MachineProfile::mikron_ucp710()
            .axes
            .map(|_, p| p.default_gains),
    )
}

/// [`spec_json`] without reference gains: `K*` is calibrated in 3 descents (2 checking starts).
fn calibrating_spec_json() -> &'static str {
    static SPEC: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    SPEC.get_or_init(|| {
        let mut spec = oga_api::spec::JobSpec::from_json(spec_json()).unwrap();
        spec.reference_gains = None;
        spec.search.calibration_starts = 2;
        serde_json::to_string(&spec).unwrap()
    })
}

/// Descent `start` of a calibration of Y ending at Y's KF `kf`, `mean` µm on the windows.
fn descent(start: usize, kf: f64, mean: f64) -> Descent {
    let mut gains = MachineProfile::mikron_ucp710()
        .axes
        .map(|_, p| p.default_gains);
    gains[Axis::Y].kf = kf;
    Descent {
        start,
        axes: vec![Axis::Y],
        gains,
        windows_mean_abs_um: mean,
        sweeps: 2,
        evaluations: 100 + start,
        simulations: 10,
        windows: WindowsSummary {
            count: 1,
            samples: 11,
            trajectory_samples: 11,
            start_mean_abs_um: 3.0,
        },
    }
}

/// [`spec_json`] with `restart: prepass` and the `extended` portfolio of case kf: two searches,
/// kf and kf_coarse, so two pre-pass tasks.
fn prepass_spec_json() -> &'static str {
    static SPEC: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    SPEC.get_or_init(|| {
        let mut spec = oga_api::spec::JobSpec::from_json(spec_json()).unwrap();
        spec.search.preset = oga_engine::search::Preset::Extended;
        spec.search.restart = oga_engine::search::Restart::Prepass;
        serde_json::to_string(&spec).unwrap()
    })
}

/// REF on the perturbed models `mean_abs_um` and on the held-out models as [`verified`]'s
/// report has them, as a reference task delivers it.
fn reference_done(mean_abs_um: Vec<f64>) -> String {
    reference_done_with(mean_abs_um, sample_held_out_ref())
}

fn reference_done_with(mean_abs_um: Vec<f64>, held_out_um: Vec<f64>) -> String {
    serde_json::to_string(&oga_engine::robustness::ReferenceOnModels {
        mean_abs_um,
        held_out_um,
    })
    .unwrap()
}

/// REF on each held-out model in [`sample_report`].
fn sample_held_out_ref() -> Vec<f64> {
    let h = sample_report()
        .held_out
        .expect("a verify reports the held-out models");
    h.cases.iter().map(|c| c.ref_mean_abs_um).collect()
}

/// The pre-pass of `member` that ends with Y's KF `y_kf` steps above `K*`.
fn prepass_done(
    member: Option<Member>,
    first_run_um: Vec<f64>,
    chosen: usize,
    y_kf: i32,
) -> String {
    let mut restart = PerAxis::default();
    restart[Axis::Y] = [0, y_kf];
    serde_json::to_string(&PrepassOutcome {
        restart,
        first_run_um,
        held_um: Vec::new(),
        chosen,
        member,
        members: Vec::new(),
    })
    .unwrap()
}

/// [`prepass_done`] with each start's error held on the whole part.
fn prepass_held(member: Option<Member>, first_run_um: Vec<f64>, held_um: Vec<f64>) -> String {
    let mut outcome: PrepassOutcome =
        serde_json::from_str(&prepass_done(member, first_run_um, 0, 0)).unwrap();
    outcome.held_um = held_um;
    serde_json::to_string(&outcome).unwrap()
}

/// [`spec_json`] with `reconcile`: the hand-over searches every differing segment again, so
/// the verify replays every perturbed model itself (no robustness task).
fn reconciling_spec_json() -> &'static str {
    static SPEC: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    SPEC.get_or_init(|| {
        let mut spec = oga_api::spec::JobSpec::from_json(spec_json()).unwrap();
        spec.search.reconcile = true;
        serde_json::to_string(&spec).unwrap()
    })
}

fn job<'a>(key: Option<&'a str>, body: &'a str) -> NewJob<'a> {
    NewJob {
        name: Some("t"),
        submitter: None,
        priority: 0,
        search_case: Case::Kf,
        spec_json: spec_json(),
        idempotency_key: key,
        body_hash: body,
        calibration_descents: 0,
    }
}

/// A trajectory of `10·n + 1` samples at rest: `n` segments of 10 steps under [`spec_json`].
fn trajectory(n: usize) -> Trajectory {
    let samples = 10 * n + 1;
    Trajectory {
        setpoints: vec![[0.0; 5]; samples],
        cutting: vec![true; samples],
        programmed_feed_mm_s: vec![0.0; samples],
    }
}

/// The prepared artefact of a job with `n` segments, as the job's plan cuts its trajectory.
fn prepared(n: usize) -> String {
    prepared_for(spec_json(), n, n)
}

/// The prepared artefact of a job of `spec` on [`trajectory`]`(n)`, whose plan has `tasks`
/// segment tasks.
fn prepared_for(spec: &str, n: usize, tasks: usize) -> String {
    let trajectory = trajectory(n);
    let spec = oga_api::spec::JobSpec::from_json(spec).unwrap();
    let segments = plan_segments(&trajectory, &spec.search);
    assert_eq!(segments.len(), tasks);
    let gains = MachineProfile::mikron_ucp710()
        .axes
        .map(|_, p| p.default_gains);
    serde_json::to_string(&PreparedArtifact {
        trajectory,
        tuned: vec![Axis::Y],
        reference_gains: gains,
        calibration: None,
        restart: Default::default(),
        restart_calibration: None,
        prepass: None,
        plan: None,
        segments,
        ref_mean_abs_um: 2.0,
    })
    .unwrap()
}

/// A segment result that fits `segment`.
fn segment_done(segment: SegmentSpec) -> String {
    let profile = MachineProfile::mikron_ucp710();
    let drives = PerAxis::from_fn(|a| DriveParams::new(&profile, a).at_rest(0.0));
    serde_json::to_string(&SegmentResult {
        segment,
        offsets: vec![PerAxis::default(); segment.end - segment.start],
        tally: Default::default(),
        start_state: SearchState {
            k: segment.start,
            drives,
            offsets: PerAxis::default(),
        },
        error_um: segment.member.map(|_| 1.0),
        safeguard: None,
    })
    .unwrap()
}

/// A verification of a job with `n` segments: the report of a real run with those counts and a
/// schedule of one row per sample.
fn verified(n: usize) -> String {
    let mut report = sample_report();
    report.segments.count = n;
    report.oga.mean_abs_um = 0.5;
    let samples = 10 * n + 1;
    let schedule = oga_api::wire::ScheduleDoc {
        ipo_period_s: 0.006,
        axes: Axis::ALL.to_vec(),
        kp_unit: "x".into(),
        rows: (0..samples)
            .map(|k| oga_api::wire::ScheduleRow {
                t_s: k as f64 * 0.006,
                s_mm: 0.0,
                gains: vec![[1.0, 0.5]; 5],
            })
            .collect(),
    };
    serde_json::to_string(&VerifyArtifact {
        report,
        schedule,
        plots: None,
        on_models: None,
        held_out_part: None,
    })
    .unwrap()
}

/// [`verified`] of a job with a robustness task: the verify's share of the replays, no robustness
/// and no held-out summary.
fn verified_share(n: usize, share: &ScheduleOnModels) -> String {
    let mut v: VerifyArtifact = serde_json::from_str(&verified(n)).unwrap();
    v.report.robustness = None;
    v.report.held_out = None;
    v.on_models = Some(share.clone());
    v.held_out_part = Some(held_out_split().0);
    serde_json::to_string(&v).unwrap()
}

/// The sample report's held-out replays split as a server splits them: the verify's part (the
/// first models, every floor) and the robustness task's replays on the rest.
fn held_out_split() -> (HeldOutPart, ScheduleOnModels) {
    let h = sample_report()
        .held_out
        .expect("a verify reports the held-out models");
    let part = HeldOutPart {
        cases: h.cases[..TASK_HELD_OUT_FROM].to_vec(),
        floors_um: h.cases.iter().map(|c| c.floor_um.unwrap()).collect(),
    };
    let rest = ScheduleOnModels {
        from: TASK_HELD_OUT_FROM,
        mean_abs_um: (h.cases[TASK_HELD_OUT_FROM..].iter())
            .map(|c| c.oga_mean_abs_um)
            .collect(),
    };
    (part, rest)
}

/// The schedule on the perturbed models `from..to`, as replays deliver it.
fn on_models(from: usize, to: usize) -> ScheduleOnModels {
    ScheduleOnModels {
        from,
        mean_abs_um: (from..to).map(|i| 0.2 + 0.01 * i as f64).collect(),
    }
}

/// The report of a short real run (one pass of `wave`, 40 steps), for its shape.
fn sample_report() -> oga_api::report::Report {
    static REPORT: std::sync::OnceLock<oga_api::report::Report> = std::sync::OnceLock::new();
    REPORT
        .get_or_init(|| {
            let mut spec = oga_api::spec::JobSpec::wave_example(1);
            spec.search.case = Case::Kf;
            spec.reference_gains = Some(oga_api::spec::PartialAxes::from_all(
                &MachineProfile::mikron_ucp710()
                    .axes
                    .map(|_, p| p.default_gains),
            ));
            let text = serde_json::to_string(&spec).unwrap();
            let spec = oga_api::spec::JobSpec::from_json(&text).unwrap();
            let profile = spec.validate().unwrap();
            oga_worker::job::run_job(&spec, profile, &mut |_, _| {})
                .unwrap()
                .report
        })
        .clone()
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
async fn a_job_that_calibrates_runs_its_descents_first_and_the_last_makes_the_prepare_task() {
    let s = store("calibrate", Policy::default()).await;
    let (j, _) = s
        .submit(NewJob {
            spec_json: calibrating_spec_json(),
            calibration_descents: 3,
            ..job(None, "h")
        })
        .await
        .unwrap();
    assert_eq!(
        state_of(&s, &j.id).await,
        vec![("calibrate".into(), "queued".into(), 3)],
        "no prepare task before the descents"
    );
    let mut leases = Vec::new();
    for w in ["w1", "w2", "w3"] {
        let c = s.claim(w, "h").await.unwrap().unwrap();
        assert_eq!(c.kind, TaskKind::Calibrate);
        leases.push(c);
    }
    assert_eq!(
        leases
            .iter()
            .map(|c| c.calibration_start)
            .collect::<Vec<_>>(),
        [Some(0), Some(1), Some(2)]
    );
    assert!(
        s.claim("w4", "h").await.unwrap().is_none(),
        "all three leased"
    );
    let json = |d: &Descent| serde_json::to_string(d).unwrap();
    let refused = |answer: Result<(), StoreError>, field: &str| match answer {
        Err(StoreError::InvalidResult { field: f, .. }) => assert_eq!(f, field),
        other => panic!("{field}: {other:?}"),
    };
    let (l0, l1, l2) = (&leases[0], &leases[1], &leases[2]);
    // A descent delivered for another start is refused.
    refused(
        s.complete(&l0.token, l0.attempt, &json(&descent(1, 0.5, 1.0)))
            .await,
        "result.start",
    );
    s.complete(&l0.token, l0.attempt, &json(&descent(0, 0.8, 1.0)))
        .await
        .unwrap();
    // One that calibrates other axes than the job's first descent is refused.
    let other_axes = Descent {
        axes: vec![],
        ..descent(2, 0.5, 1.0)
    };
    refused(
        s.complete(&l2.token, l2.attempt, &json(&other_axes)).await,
        "result.axes",
    );
    // Descent 0 is done; 1 is the best (strictly lower), 2 ties it and is not taken.
    s.complete(&l1.token, l1.attempt, &json(&descent(1, 0.6, 0.5)))
        .await
        .unwrap();
    let mut counts = state_of(&s, &j.id).await;
    counts.sort();
    assert_eq!(
        counts,
        vec![
            ("calibrate".into(), "done".into(), 2),
            ("calibrate".into(), "leased".into(), 1)
        ]
    );
    s.complete(&l2.token, l2.attempt, &json(&descent(2, 0.7, 0.5)))
        .await
        .unwrap();
    let p = s.claim("w1", "h").await.unwrap().unwrap();
    assert_eq!(p.kind, TaskKind::Prepare);
    assert_eq!(
        p.calibration_results.len(),
        3,
        "every descent, in start order"
    );
    let (_, body) = s
        .artifact(&p.calibration_results[1])
        .await
        .unwrap()
        .unwrap();
    let d1: Descent = serde_json::from_slice(&body).unwrap();
    assert_eq!(d1.start, 1);
    // The prepared job must carry the best descent's gains as K*, and every evaluation.
    let prepared_with = |kf: f64, evaluations: usize| {
        let mut a: PreparedArtifact = serde_json::from_str(&prepared(2)).unwrap();
        a.reference_gains[Axis::Y].kf = kf;
        a.calibration = Some(Calibration {
            gains: a.reference_gains,
            method: "windowed".into(),
            sweeps: 2,
            simulations: 30,
            evaluations,
            mean_abs_um: 0.5,
            check: None,
        });
        serde_json::to_string(&a).unwrap()
    };
    for (body, field) in [
        (prepared(2), "result.calibration"),
        (prepared_with(0.8, 303), "result.calibration.gains"),
        (prepared_with(0.6, 7), "result.calibration.evaluations"),
    ] {
        refused(s.complete(&p.token, p.attempt, &body).await, field);
    }
    s.complete(&p.token, p.attempt, &prepared_with(0.6, 303))
        .await
        .unwrap();
    let row = s.job(&j.id).await.unwrap().unwrap();
    assert_eq!((row.phase.as_str(), row.steps_total), ("search", 20));
}

#[tokio::test]
async fn a_job_runs_through_prepare_segments_and_verify_to_done() {
    let s = store("flow", Policy::default()).await;
    let (j, _) = s
        .submit(NewJob {
            spec_json: reconciling_spec_json(),
            ..job(None, "h")
        })
        .await
        .unwrap();
    let c = s.claim("w1", "h").await.unwrap().unwrap();
    assert_eq!((c.kind, c.attempt), (TaskKind::Prepare, 1));
    assert_eq!(
        s.job(&j.id).await.unwrap().unwrap().status,
        JobStatus::Running
    );
    assert!(
        s.claim("w2", "h").await.unwrap().is_none(),
        "nothing else to do yet"
    );
    s.complete(
        &c.token,
        c.attempt,
        &prepared_for(reconciling_spec_json(), 2, 2),
    )
    .await
    .unwrap();
    let row = s.job(&j.id).await.unwrap().unwrap();
    assert_eq!((row.phase.as_str(), row.steps_total), ("search", 20));
    let mut counts = state_of(&s, &j.id).await;
    counts.sort();
    assert_eq!(
        counts,
        vec![
            ("prepare".into(), "done".into(), 1),
            ("reference".into(), "queued".into(), 1),
            ("segment".into(), "queued".into(), 2),
            ("verify".into(), "blocked".into(), 1)
        ]
    );
    let a = s.claim("w1", "h").await.unwrap().unwrap();
    let b = s.claim("w2", "h").await.unwrap().unwrap();
    assert_eq!((a.kind, b.kind), (TaskKind::Segment, TaskKind::Segment));
    assert_eq!(a.segment.unwrap().index, 0);
    s.complete(&a.token, a.attempt, &segment_done(a.segment.unwrap()))
        .await
        .unwrap();
    let r = s.claim("w1", "h").await.unwrap().unwrap();
    assert_eq!(r.kind, TaskKind::Reference);
    s.complete(&b.token, b.attempt, &segment_done(b.segment.unwrap()))
        .await
        .unwrap();
    assert!(
        s.claim("w2", "h").await.unwrap().is_none(),
        "verify waits for every segment and the reference"
    );
    let models = oga_engine::robustness::cases().len();
    for (field, means) in [
        ("result.mean_abs_um", vec![1.0; models - 1]),
        ("result.mean_abs_um[2]", {
            let mut m = vec![1.0; models];
            m[2] = -1.0;
            m
        }),
    ] {
        match s
            .complete(&r.token, r.attempt, &reference_done(means))
            .await
        {
            Err(StoreError::InvalidResult { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
    }
    match s
        .complete(
            &r.token,
            r.attempt,
            &reference_done_with(vec![1.0; models], vec![1.0; 3]),
        )
        .await
    {
        Err(StoreError::InvalidResult { field, .. }) => assert_eq!(field, "result.held_out_um"),
        other => panic!("{other:?}"),
    }
    s.complete(&r.token, r.attempt, &reference_done(vec![1.0; models]))
        .await
        .unwrap();
    let v = s.claim("w1", "h").await.unwrap().unwrap();
    assert_eq!(v.kind, TaskKind::Verify);
    assert_eq!(v.segment_results.len(), 2);
    let reference = s.artifact(&v.reference_result.unwrap()).await.unwrap();
    assert_eq!(
        reference.unwrap().1,
        reference_done(vec![1.0; models]).into_bytes(),
        "the verify lease names the reference result"
    );
    // REF on the held-out models is the reference task's: a report with another is refused.
    let mut other: VerifyArtifact = serde_json::from_str(&verified(2)).unwrap();
    other.report.held_out.as_mut().unwrap().cases[0].ref_mean_abs_um *= 1.5;
    match s
        .complete(&v.token, v.attempt, &serde_json::to_string(&other).unwrap())
        .await
    {
        Err(StoreError::InvalidResult { field, .. }) => {
            assert_eq!(field, "result.report.held_out.cases[0].ref_mean_abs_um")
        }
        other => panic!("{other:?}"),
    }
    s.complete(&v.token, v.attempt, &verified(2)).await.unwrap();
    let row = s.job(&j.id).await.unwrap().unwrap();
    assert_eq!(
        (row.status.as_str(), row.phase.as_str()),
        ("done", "finished")
    );
    assert_eq!(row.oga_mean_um, Some(0.5));
    assert!(s.result_hashes(&j.id).await.unwrap().is_some());
    assert!(s
        .completions(&j.id)
        .await
        .unwrap()
        .iter()
        .all(|(_, n)| *n == 1));
}

#[tokio::test]
async fn each_searchs_pre_pass_is_a_task_and_the_search_starts_from_the_best_of_them() {
    let s = store("prepass", Policy::default()).await;
    let (j, _) = s
        .submit(NewJob {
            spec_json: prepass_spec_json(),
            ..job(None, "h")
        })
        .await
        .unwrap();
    let p = s.claim("w1", "h").await.unwrap().unwrap();
    s.complete(
        &p.token,
        p.attempt,
        &prepared_for(prepass_spec_json(), 2, 4),
    )
    .await
    .unwrap();
    let mut counts = state_of(&s, &j.id).await;
    counts.sort();
    assert_eq!(
        counts,
        vec![
            ("prepare".into(), "done".into(), 1),
            ("prepass".into(), "queued".into(), 2),
            ("reference".into(), "queued".into(), 1)
        ],
        "no segment before the restart point is known; the reference needs none"
    );
    assert_eq!(
        s.job(&j.id).await.unwrap().unwrap().phase.as_str(),
        "prepare"
    );
    let a = s.claim("w1", "h").await.unwrap().unwrap();
    let b = s.claim("w2", "h").await.unwrap().unwrap();
    assert_eq!((a.kind, b.kind), (TaskKind::Prepass, TaskKind::Prepass));
    assert_eq!(
        (a.member, b.member),
        (Some(Member::Kf), Some(Member::KfCoarse))
    );
    assert_eq!(
        a.prepared_hash,
        p_hash(&s, &j.id).await,
        "the prepared job as delivered"
    );
    // Results that are not this task's pre-pass are refused; the lease stays.
    for (field, body) in [
        (
            "result.member",
            prepass_done(Some(Member::Kf), vec![1.0], 0, 0),
        ),
        ("result.member", prepass_done(None, vec![1.0], 0, 0)),
        (
            "result.first_run_um[1]",
            prepass_done(b.member, vec![1.0, -1.0], 0, 0),
        ),
        (
            "result.chosen",
            prepass_done(b.member, vec![1.0, 2.0], 2, 0),
        ),
        (
            "result.chosen",
            prepass_done(b.member, vec![1.0, 0.5], 0, 0),
        ),
        (
            "result.restart",
            prepass_done(b.member, vec![0.5, 1.0], 0, 3),
        ),
        // This plan has no anchored seam: it rests only in non-cutting motion, so no start is
        // scored held.
        (
            "result.held_um",
            prepass_held(b.member, vec![0.5, 1.0], vec![0.2, 0.3]),
        ),
        (
            "result.held_um[1]",
            prepass_held(b.member, vec![0.5, 1.0], vec![0.2, -1.0]),
        ),
    ] {
        match s.complete(&b.token, b.attempt, &body).await {
            Err(StoreError::InvalidResult { field: f, .. }) => assert_eq!(f, field, "{body:.80}"),
            other => panic!("{field}: {other:?}"),
        }
    }
    // kf_coarse did best from where its first run ended (0.5 µm); kf best from K* (2.0 µm).
    s.complete(
        &b.token,
        b.attempt,
        &prepass_done(b.member, vec![3.0, 0.5], 1, 7),
    )
    .await
    .unwrap();
    let r = s.claim("w2", "h").await.unwrap().unwrap();
    assert_eq!(
        r.kind,
        TaskKind::Reference,
        "the segments wait for every pre-pass"
    );
    s.complete(
        &a.token,
        a.attempt,
        &prepass_done(a.member, vec![2.0], 0, 0),
    )
    .await
    .unwrap();
    let row = s.job(&j.id).await.unwrap().unwrap();
    assert_eq!((row.phase.as_str(), row.steps_total), ("search", 40));
    let seg = s.claim("w1", "h").await.unwrap().unwrap();
    assert_eq!(seg.kind, TaskKind::Segment);
    let hash = seg
        .prepared_hash
        .expect("a segment lease names the prepared job");
    assert_ne!(
        Some(hash.clone()),
        a.prepared_hash,
        "the joined artefact, not the first"
    );
    let (_, body) = s.artifact(&hash).await.unwrap().unwrap();
    let joined: PreparedArtifact = serde_json::from_slice(&body).unwrap();
    let outcome = joined.prepass.expect("the joined pre-pass");
    assert_eq!(
        joined.restart[Axis::Y],
        [0, 7],
        "kf_coarse's start is the restart point"
    );
    assert_eq!(outcome.restart, joined.restart);
    assert_eq!(
        (outcome.member, outcome.chosen),
        (Some(Member::KfCoarse), 1)
    );
    let members: Vec<_> = outcome.members.iter().map(|m| m.member).collect();
    assert_eq!(members, [Member::Kf, Member::KfCoarse]);
    assert_eq!(joined.segments.len(), 4);
}

async fn p_hash(s: &Store, job: &str) -> Option<String> {
    s.job(job).await.unwrap().unwrap().prepared_hash
}

#[tokio::test]
async fn a_lease_that_is_not_current_changes_nothing() {
    let (s, clock) = clocked_store(
        "stale",
        Policy {
            lease_ms: 1_000,
            ..Policy::default()
        },
    )
    .await;
    let (j, _) = s.submit(job(None, "h")).await.unwrap();
    let old = s.claim("w1", "h").await.unwrap().unwrap();
    assert_eq!(s.reap().await.unwrap(), 0, "the lease runs");
    clock.advance(1_001);
    assert_eq!(s.reap().await.unwrap(), 1);
    // The expiry counts as a failure: the retry waits for its backoff.
    assert!(s.claim("w2", "h").await.unwrap().is_none());
    clock.advance(2_000);
    let new = s.claim("w2", "h").await.unwrap().unwrap();
    assert_eq!(new.attempt, 2);
    assert!(matches!(
        s.heartbeat(&old.token, old.attempt, (0, 0), None, None)
            .await,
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
        s.heartbeat(&new.token, 1, (0, 0), None, None).await,
        Err(StoreError::StaleLease)
    ));
    assert_eq!(
        state_of(&s, &j.id).await,
        vec![("prepare".into(), "leased".into(), 1)]
    );
}

#[tokio::test]
async fn heartbeats_extend_the_lease_and_keep_the_checkpoint_for_the_next_attempt() {
    let (s, clock) = clocked_store(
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
    clock.advance(150);
    let first = r#"{"k":1}"#;
    let (expires, cancel) = s
        .heartbeat(&c.token, c.attempt, (3, 10), None, Some(first))
        .await
        .unwrap();
    assert!(!cancel);
    assert_eq!(expires, c.expires_ms + 150, "a heartbeat extends the lease");
    clock.advance(150);
    assert_eq!(
        s.reap().await.unwrap(),
        0,
        "still current after the first lease length"
    );
    let checkpoint = r#"{"k":2}"#;
    s.heartbeat(&c.token, c.attempt, (5, 10), None, Some(checkpoint))
        .await
        .unwrap();
    assert!(
        s.artifact(&oga_server::store::content_hash(first.as_bytes()))
            .await
            .unwrap()
            .is_none(),
        "a superseded checkpoint is deleted"
    );
    clock.advance(250);
    assert_eq!(s.reap().await.unwrap(), 1);
    clock.advance(10);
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
async fn a_heartbeat_that_does_not_know_its_progress_yet_keeps_the_progress_stored() {
    let (s, clock) = clocked_store(
        "progress-unknown",
        Policy {
            lease_ms: 200,
            backoff_ms: 1,
            ..Policy::default()
        },
    )
    .await;
    let (job_row, _) = s.submit(job(None, "p")).await.unwrap();
    let job_id = job_row.id;
    let c = s.claim("w1", "p").await.unwrap().unwrap();
    s.heartbeat(&c.token, c.attempt, (5, 10), None, Some(r#"{"k":5}"#))
        .await
        .unwrap();
    clock.advance(250);
    assert_eq!(s.reap().await.unwrap(), 1);
    clock.advance(10);
    let again = s.claim("w2", "p").await.unwrap().unwrap();
    // The next attempt is still loading its checkpoint: it reports 0 of 0.
    s.heartbeat(&again.token, again.attempt, (0, 0), None, None)
        .await
        .unwrap();
    let progress = |tasks: Vec<oga_server::store::TaskRow>| {
        let t = tasks.iter().find(|t| t.id == again.task_id).unwrap();
        (t.steps_done, t.steps_total)
    };
    let tasks = s.tasks(&job_id).await.unwrap();
    assert_eq!(progress(tasks), (5, 10), "the stored progress stands");
    s.heartbeat(&again.token, again.attempt, (6, 10), None, None)
        .await
        .unwrap();
    assert_eq!(progress(s.tasks(&job_id).await.unwrap()), (6, 10));
}

#[tokio::test]
async fn a_remaining_time_belongs_to_its_lease_and_a_new_attempt_starts_without_one() {
    let (s, clock) = clocked_store(
        "remaining",
        Policy {
            lease_ms: 200,
            backoff_ms: 1,
            ..Policy::default()
        },
    )
    .await;
    let (job_row, _) = s.submit(job(None, "r")).await.unwrap();
    let phase = oga_api::wire::Phase::Prepare;
    let c = s.claim("w1", "r").await.unwrap().unwrap();
    // Without an estimate first, then with one, as a worker's heartbeats go.
    s.heartbeat(&c.token, c.attempt, (0, 0), None, None)
        .await
        .unwrap();
    s.heartbeat(&c.token, c.attempt, (0, 0), Some(42.0), None)
        .await
        .unwrap();
    let now = clock.0.load(std::sync::atomic::Ordering::SeqCst);
    let reported = |tasks: Vec<oga_server::progress::UnfinishedTask>| {
        tasks
            .iter()
            .map(|t| (t.leased, t.reported))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        reported(s.unfinished_tasks(&job_row.id, phase).await.unwrap()),
        vec![(true, Some((42.0, now)))]
    );
    clock.advance(250);
    assert_eq!(s.reap().await.unwrap(), 1);
    assert!(
        !reported(s.unfinished_tasks(&job_row.id, phase).await.unwrap())[0].0,
        "expired: queued again"
    );
    clock.advance(10);
    let again = s.claim("w2", "r").await.unwrap().unwrap();
    assert_eq!(again.task_id, c.task_id);
    assert_eq!(
        reported(s.unfinished_tasks(&job_row.id, phase).await.unwrap()),
        vec![(true, None)],
        "the expired attempt's estimate is not the new one's"
    );
    assert!(s
        .unfinished_tasks(&job_row.id, oga_api::wire::Phase::Verify)
        .await
        .unwrap()
        .is_empty());
}

#[tokio::test]
async fn failures_retry_with_backoff_then_fail_the_job_keeping_the_error() {
    let (s, clock) = clocked_store(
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
    clock.advance(49);
    assert!(
        s.claim("w1", "h").await.unwrap().is_none(),
        "the first retry waits 50 ms"
    );
    clock.advance(2);
    let c = s.claim("w1", "h").await.unwrap().unwrap();
    assert_eq!(c.attempt, 2);
    s.fail(&c.token, c.attempt, "disk full again", true)
        .await
        .unwrap();
    let row = s.job(&j.id).await.unwrap().unwrap();
    assert_eq!(row.status, JobStatus::Failed);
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
    assert_eq!(
        s.job(&j.id).await.unwrap().unwrap().status,
        JobStatus::Failed
    );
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
        .heartbeat(&a.token, a.attempt, (1, 10), None, None)
        .await
        .unwrap();
    assert!(cancel);
    assert!(state_of(&s, &j.id)
        .await
        .iter()
        .all(|(k, st, _)| k == "prepare" || st == "cancelled"));
    assert_eq!(
        s.job(&j.id).await.unwrap().unwrap().status,
        JobStatus::Cancelled
    );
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
    let at = location("reopen").await;
    let id = {
        let s = Store::connect(&at, Policy::default()).await.unwrap();
        s.submit(job(None, "h")).await.unwrap().0.id
    };
    let s = Store::connect(&at, Policy::default()).await.unwrap();
    assert_eq!(s.job(&id).await.unwrap().unwrap().status, JobStatus::Queued);
    assert_eq!(
        s.jobs(Some(JobStatus::Queued), None, 10)
            .await
            .unwrap()
            .len(),
        1
    );
}

/// A prepared job with two segments, both leased; returns the store, the job and both leases.
async fn two_leased_segments(
    name: &str,
) -> (
    Store,
    ManualClock,
    String,
    oga_server::store::Claimed,
    oga_server::store::Claimed,
) {
    let (s, clock) = clocked_store(name, Policy::default()).await;
    let (j, _) = s.submit(job(None, "h")).await.unwrap();
    let p = s.claim("w0", "h").await.unwrap().unwrap();
    s.complete(&p.token, p.attempt, &prepared(2)).await.unwrap();
    let a = s.claim("w1", "h").await.unwrap().unwrap();
    let b = s.claim("w2", "h").await.unwrap().unwrap();
    assert_eq!((a.kind, b.kind), (TaskKind::Segment, TaskKind::Segment));
    (s, clock, j.id, a, b)
}

#[tokio::test]
async fn a_failed_jobs_other_leases_are_told_to_stop_at_their_heartbeat() {
    let (s, _, job, a, b) = two_leased_segments("failed-stops").await;
    s.fail(&a.token, a.attempt, "the engine refused", false)
        .await
        .unwrap();
    assert_eq!(
        s.job(&job).await.unwrap().unwrap().status,
        JobStatus::Failed
    );
    let (_, stop) = s
        .heartbeat(&b.token, b.attempt, (1, 10), None, None)
        .await
        .unwrap();
    assert!(stop, "a segment of a failed job must stop computing");
    let tasks = s.tasks(&job).await.unwrap();
    assert!(
        tasks
            .iter()
            .all(|t| t.state != oga_api::wire::TaskState::Leased),
        "{tasks:?}"
    );
    assert!(matches!(
        s.complete(&b.token, b.attempt, &segment_done(b.segment.unwrap()))
            .await,
        Err(StoreError::StaleLease)
    ));
}

#[tokio::test]
async fn a_worker_holds_no_task_after_its_lease_failed_was_released_or_expired() {
    let (s, clock, _, a, b) = two_leased_segments("current-task").await;
    let holding = |s: Store, name: &'static str| async move {
        s.workers(0)
            .await
            .unwrap()
            .into_iter()
            .find(|w| w.name == name)
            .unwrap()
            .current_task
    };
    assert!(holding(s.clone(), "w1").await.is_some());
    s.fail(&a.token, a.attempt, "transient", true)
        .await
        .unwrap();
    assert_eq!(holding(s.clone(), "w1").await, None, "after fail");
    s.release(&b.token, b.attempt, None).await.unwrap();
    assert_eq!(holding(s.clone(), "w2").await, None, "after release");
    let c = s.claim("w3", "h").await.unwrap().unwrap();
    assert!(holding(s.clone(), "w3").await.is_some());
    clock.advance(s.policy.lease_ms + 1);
    assert!(s.reap().await.unwrap() >= 1);
    assert_eq!(holding(s.clone(), "w3").await, None, "after expiry");
    let _ = c;
}

#[tokio::test]
async fn a_server_that_starts_again_charges_its_absence_to_no_lease() {
    let (s, clock, job, a, b) = two_leased_segments("restart-grace").await;
    let lease = s.policy.lease_ms;
    // Both leases were last renewed at the claim; the server went away and starts again just
    // before they would expire. Neither worker could reach it meanwhile.
    clock.advance(lease - 100);
    let restarted = s.clone();
    assert_eq!(restarted.renew_every_lease().await.unwrap(), 2);
    // The worker of `a` delivers 2 s after the start, past the expiry the claim gave it.
    clock.advance(2_000);
    assert_eq!(restarted.reap().await.unwrap(), 0, "the absence counted");
    restarted
        .complete(&a.token, a.attempt, &segment_done(a.segment.unwrap()))
        .await
        .unwrap();
    // The worker of `b` died during the outage: its lease expires one lease after the start.
    clock.advance(lease - 2_000 + 1);
    assert_eq!(restarted.reap().await.unwrap(), 1);
    let tasks = restarted.tasks(&job).await.unwrap();
    let failures: Vec<i64> = [a.task_id, b.task_id]
        .iter()
        .map(|id| tasks.iter().find(|t| t.id == *id).unwrap().failures)
        .collect();
    assert_eq!(failures, vec![0, 1]);
}

#[tokio::test]
async fn a_claim_sent_again_under_its_key_gets_the_lease_it_was_granted() {
    let (s, clock) = clocked_store("claim-key", Policy::default()).await;
    let (j, _) = s.submit(job(None, "h")).await.unwrap();
    let p = s.claim("w0", "h").await.unwrap().unwrap();
    s.complete(&p.token, p.attempt, &prepared(3)).await.unwrap();
    let a = s.claim_keyed("w1", "h", Some("k1")).await.unwrap().unwrap();
    // The answer was lost; the worker sends the claim again a while later.
    clock.advance(s.policy.lease_ms - 1_000);
    let again = s.claim_keyed("w1", "h", Some("k1")).await.unwrap().unwrap();
    assert_eq!(
        (again.task_id, again.attempt, &again.token),
        (a.task_id, a.attempt, &a.token)
    );
    assert!(again.expires_ms > a.expires_ms, "the lease is extended");
    clock.advance(2_000);
    assert_eq!(s.reap().await.unwrap(), 0, "past the first expiry");
    // Another worker's claim under the same key, or a new key, is a new claim.
    let b = s.claim_keyed("w2", "h", Some("k1")).await.unwrap().unwrap();
    let c = s.claim_keyed("w1", "h", Some("k2")).await.unwrap().unwrap();
    let ids = [a.task_id, b.task_id, c.task_id];
    assert!(
        ids[0] != ids[1] && ids[1] != ids[2] && ids[0] != ids[2],
        "{ids:?}"
    );
    // Once the lease ended, its key grants nothing again.
    s.complete(&a.token, a.attempt, &segment_done(a.segment.unwrap()))
        .await
        .unwrap();
    let after = s.claim_keyed("w1", "h", Some("k1")).await.unwrap();
    assert!(after.is_none_or(|l| l.task_id != a.task_id));
    let leases = s.leases(&j.id).await.unwrap();
    assert_eq!(
        leases.iter().filter(|l| l.task_id == a.task_id).count(),
        1,
        "one lease row for the claim sent twice"
    );
}

#[tokio::test]
async fn results_that_do_not_fit_their_task_are_refused_and_change_nothing() {
    let (s, _, job, a, _) = two_leased_segments("checked-results").await;
    let segment = a.segment.unwrap();
    let mut short: SegmentResult = serde_json::from_str(&segment_done(segment)).unwrap();
    short.offsets.pop();
    let mut other: SegmentResult = serde_json::from_str(&segment_done(segment)).unwrap();
    other.segment.end += 1;
    other.offsets.push(PerAxis::default());
    let mut inverted: SegmentResult = serde_json::from_str(&segment_done(segment)).unwrap();
    inverted.segment.start = inverted.segment.end + 5;
    let cases = [
        ("result.offsets", serde_json::to_string(&short).unwrap()),
        ("result.segment", serde_json::to_string(&other).unwrap()),
        ("result.segment", serde_json::to_string(&inverted).unwrap()),
        ("result", "{}".to_string()),
        (
            "result.extra",
            segment_done(segment).replacen('{', "{\"extra\":1,", 1),
        ),
    ];
    for (field, body) in cases {
        match s.complete(&a.token, a.attempt, &body).await {
            Err(StoreError::InvalidResult { field: f, .. }) => assert_eq!(f, field, "{body:.80}"),
            other => panic!("{field}: {other:?}"),
        }
    }
    let tasks = s.tasks(&job).await.unwrap();
    let t = tasks.iter().find(|t| t.id == a.task_id).unwrap();
    assert_eq!(t.state, oga_api::wire::TaskState::Leased, "the lease stays");
    s.complete(&a.token, a.attempt, &segment_done(segment))
        .await
        .unwrap();
}

#[tokio::test]
async fn a_prepared_job_whose_segments_are_not_the_plan_is_refused() {
    let (s, _) = clocked_store("checked-plan", Policy::default()).await;
    let (j, _) = s.submit(job(None, "h")).await.unwrap();
    let p = s.claim("w0", "h").await.unwrap().unwrap();
    let mut wrong: PreparedArtifact = serde_json::from_str(&prepared(2)).unwrap();
    wrong.segments[1].warmup = wrong.segments[1].start + 1;
    match s
        .complete(&p.token, p.attempt, &serde_json::to_string(&wrong).unwrap())
        .await
    {
        Err(StoreError::InvalidResult { field, .. }) => assert_eq!(field, "result.segments"),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        state_of(&s, &j.id).await,
        vec![("prepare".into(), "leased".into(), 1)],
        "no segment task was made"
    );
}

#[tokio::test]
async fn a_database_of_the_schema_before_prepass_tasks_keeps_its_tasks_and_leases() {
    // Build the schema of migrations 1–2 alone, as a server before prepass tasks left it.
    let path = db_path("migrate-prepass");
    let earlier = path.parent().unwrap().join("migrations");
    std::fs::create_dir_all(&earlier).unwrap();
    for (name, sql) in [
        (
            "0001_init.sql",
            include_str!("../../migrations/sqlite/0001_init.sql"),
        ),
        (
            "0002_figures.sql",
            include_str!("../../migrations/sqlite/0002_figures.sql"),
        ),
    ] {
        std::fs::write(earlier.join(name), sql).unwrap();
    }
    let options = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(&path)
        .create_if_missing(true)
        .foreign_keys(true);
    let pool = sqlx::SqlitePool::connect_with(options).await.unwrap();
    sqlx::migrate::Migrator::new(earlier.as_path())
        .await
        .unwrap()
        .run(&pool)
        .await
        .unwrap();
    for sql in [
        "INSERT INTO artifacts VALUES ('s', 'application/json', 2, x'7b7d', 1)",
        "INSERT INTO jobs (id, status, phase, search_case, spec_hash, body_hash, created_ms, updated_ms) \
         VALUES ('j', 'running', 'search', 'kf', 's', 'b', 1, 1)",
        "INSERT INTO tasks (id, job_id, kind, state, segment_json, attempt, max_failures, lease_token, steps_done, steps_total) \
         VALUES (7, 'j', 'segment', 'leased', '{}', 2, 3, 'tok', 5, 10)",
        "INSERT INTO leases VALUES ('tok', 7, 2, 'w', 'active', 1, NULL)",
    ] {
        sqlx::query(sql).execute(&pool).await.unwrap();
    }
    pool.close().await;

    let s = Store::open(&path, Policy::default()).await.unwrap();
    let tasks = s.tasks("j").await.unwrap();
    assert_eq!(tasks.len(), 1);
    let t = &tasks[0];
    assert_eq!((t.id, t.kind, t.attempt), (7, TaskKind::Segment, 2));
    assert_eq!((t.steps_done, t.steps_total), (5, 10));
    assert_eq!(
        s.lease_kind("tok", 2).await.unwrap(),
        Some(TaskKind::Segment),
        "the lease holds"
    );
    // New tasks take ids after the old ones.
    let (j, _) = s.submit(job(None, "h")).await.unwrap();
    let ids: Vec<i64> = s.tasks(&j.id).await.unwrap().iter().map(|t| t.id).collect();
    assert!(ids.iter().all(|&id| id > 7), "{ids:?}");
}

#[tokio::test]
async fn pre_passes_that_finish_after_their_job_was_cancelled_make_no_tasks() {
    let s = store("prepass-cancelled", Policy::default()).await;
    let (j, _) = s
        .submit(NewJob {
            spec_json: prepass_spec_json(),
            ..job(None, "h")
        })
        .await
        .unwrap();
    let p = s.claim("w1", "h").await.unwrap().unwrap();
    s.complete(
        &p.token,
        p.attempt,
        &prepared_for(prepass_spec_json(), 2, 4),
    )
    .await
    .unwrap();
    let a = s.claim("w1", "h").await.unwrap().unwrap();
    let b = s.claim("w2", "h").await.unwrap().unwrap();
    assert!(s.cancel(&j.id).await.unwrap());
    s.complete(
        &a.token,
        a.attempt,
        &prepass_done(a.member, vec![2.0], 0, 0),
    )
    .await
    .unwrap();
    s.complete(
        &b.token,
        b.attempt,
        &prepass_done(b.member, vec![3.0, 0.5], 1, 7),
    )
    .await
    .unwrap();
    let kinds: Vec<String> = state_of(&s, &j.id)
        .await
        .into_iter()
        .map(|(k, _, _)| k)
        .collect();
    assert!(
        !kinds.iter().any(|k| k == "segment" || k == "verify"),
        "{kinds:?}"
    );
    let row = s.job(&j.id).await.unwrap().unwrap();
    assert_eq!(
        (row.status.as_str(), row.phase.as_str()),
        ("cancelled", "prepare")
    );
}

/// Runs a one-segment job (every boundary independent, so it has a robustness task) to the point
/// where its verify and robustness tasks are leased, and checks what each lease names.
async fn verify_and_robustness_leased(
    s: &Store,
    key: &str,
) -> (
    String,
    oga_server::store::Claimed,
    oga_server::store::Claimed,
) {
    let (j, _) = s.submit(job(Some(key), key)).await.unwrap();
    let c = s.claim("w1", "h").await.unwrap().unwrap();
    s.complete(&c.token, c.attempt, &prepared(1)).await.unwrap();
    let mut counts = state_of(s, &j.id).await;
    counts.sort();
    assert_eq!(
        counts,
        vec![
            ("prepare".into(), "done".into(), 1),
            ("reference".into(), "queued".into(), 1),
            ("robustness".into(), "blocked".into(), 1),
            ("segment".into(), "queued".into(), 1),
            ("verify".into(), "blocked".into(), 1)
        ]
    );
    let models = oga_engine::robustness::cases().len();
    for _ in 0..2 {
        let t = s.claim("w1", "h").await.unwrap().unwrap();
        let body = match t.kind {
            TaskKind::Segment => segment_done(t.segment.unwrap()),
            TaskKind::Reference => reference_done(vec![1.0; models]),
            other => panic!("{other:?} before the segments and the reference are done"),
        };
        s.complete(&t.token, t.attempt, &body).await.unwrap();
    }
    let v = s.claim("w1", "h").await.unwrap().unwrap();
    let r = s.claim("w2", "h").await.unwrap().unwrap();
    assert_eq!((v.kind, r.kind), (TaskKind::Verify, TaskKind::Robustness));
    assert!(
        v.robustness_task,
        "the verify lease says the robustness task replays the rest"
    );
    assert_eq!((v.segment_results.len(), r.segment_results.len()), (1, 1));
    assert_eq!(r.reference_result, None);
    assert!(!r.robustness_task);
    (j.id, v, r)
}

#[tokio::test]
async fn the_robustness_task_replays_beside_the_verify_and_the_later_of_the_two_finishes_the_job() {
    let s = store("robustness", Policy::default()).await;
    let models = oga_engine::robustness::cases().len();
    let reference = oga_engine::robustness::ReferenceOnModels {
        mean_abs_um: vec![1.0; models],
        held_out_um: sample_held_out_ref(),
    };
    let (first, own) = (on_models(0, TASK_MODELS), on_models(TASK_MODELS, models));
    for verify_first in [true, false] {
        let key = if verify_first { "v-first" } else { "r-first" };
        let (job_id, v, r) = verify_and_robustness_leased(&s, key).await;
        let refused = |field: &'static str| {
            move |e: std::result::Result<(), StoreError>| match e {
                Err(StoreError::InvalidResult { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        };
        // What does not fit is refused and changes nothing.
        refused("result.on_models")(s.complete(&v.token, v.attempt, &verified(1)).await);
        let mut whole: VerifyArtifact = serde_json::from_str(&verified(1)).unwrap();
        whole.on_models = Some(own.clone());
        refused("result.report.robustness")(
            s.complete(&v.token, v.attempt, &serde_json::to_string(&whole).unwrap())
                .await,
        );
        refused("result.on_models.from")(
            s.complete(&v.token, v.attempt, &verified_share(1, &first))
                .await,
        );
        let schedule = serde_json::from_str::<VerifyArtifact>(&verified(1))
            .unwrap()
            .schedule
            .content_hash();
        let rest = held_out_split().1;
        let share_with =
            |schedule: &str, on_models: &ScheduleOnModels, held_out: &ScheduleOnModels| {
                serde_json::to_string(&RobustnessShare {
                    schedule: schedule.to_string(),
                    on_models: on_models.clone(),
                    held_out: Some(held_out.clone()),
                })
                .unwrap()
            };
        let share =
            |schedule: &str, on_models: &ScheduleOnModels| share_with(schedule, on_models, &rest);
        let json = |m: &ScheduleOnModels| share(&schedule, m);
        refused("result.on_models.from")(s.complete(&r.token, r.attempt, &json(&own)).await);
        // The held-out replays too: from the first model the verify leaves, one mean each.
        let mut early = rest.clone();
        early.from -= 1;
        refused("result.held_out.from")(
            s.complete(&r.token, r.attempt, &share_with(&schedule, &first, &early))
                .await,
        );
        let mut none: serde_json::Value =
            serde_json::from_str(&share_with(&schedule, &first, &rest)).unwrap();
        none.as_object_mut().unwrap().remove("held_out");
        refused("result.held_out")(s.complete(&r.token, r.attempt, &none.to_string()).await);
        let mut short = rest.clone();
        short.mean_abs_um.pop();
        refused("result.held_out.mean_abs_um")(
            s.complete(&r.token, r.attempt, &share_with(&schedule, &first, &short))
                .await,
        );
        // A verify beside a robustness task leaves the held-out summary to the server.
        let mut summarised: VerifyArtifact =
            serde_json::from_str(&verified_share(1, &own)).unwrap();
        summarised.report.held_out = sample_report().held_out;
        refused("result.report.held_out")(
            s.complete(
                &v.token,
                v.attempt,
                &serde_json::to_string(&summarised).unwrap(),
            )
            .await,
        );
        summarised.report.held_out = None;
        summarised.held_out_part = None;
        refused("result.held_out_part")(
            s.complete(
                &v.token,
                v.attempt,
                &serde_json::to_string(&summarised).unwrap(),
            )
            .await,
        );
        let mut part_short: VerifyArtifact =
            serde_json::from_str(&verified_share(1, &own)).unwrap();
        part_short.held_out_part.as_mut().unwrap().cases.pop();
        refused("result.held_out_part.cases")(
            s.complete(
                &v.token,
                v.attempt,
                &serde_json::to_string(&part_short).unwrap(),
            )
            .await,
        );
        let mut floors_short: VerifyArtifact =
            serde_json::from_str(&verified_share(1, &own)).unwrap();
        floors_short.held_out_part.as_mut().unwrap().floors_um.pop();
        refused("result.held_out_part.floors_um")(
            s.complete(
                &v.token,
                v.attempt,
                &serde_json::to_string(&floors_short).unwrap(),
            )
            .await,
        );
        refused("result.on_models.mean_abs_um")(
            s.complete(&r.token, r.attempt, &json(&on_models(0, TASK_MODELS - 1)))
                .await,
        );
        let mut negative = first.clone();
        negative.mean_abs_um[1] = -0.5;
        refused("result.on_models.mean_abs_um[1]")(
            s.complete(&r.token, r.attempt, &json(&negative)).await,
        );
        // Both must have replayed the same schedule: the later completion is refused otherwise.
        let mut other: VerifyArtifact = serde_json::from_str(&verified_share(1, &own)).unwrap();
        other.schedule.rows[3].gains[1][0] = 1.25;
        let running = || async { s.job(&job_id).await.unwrap().unwrap().status };
        if verify_first {
            s.complete(&v.token, v.attempt, &verified_share(1, &own))
                .await
                .unwrap();
            assert_eq!(
                running().await,
                JobStatus::Running,
                "waits for the robustness task"
            );
            let elsewhere = other.schedule.content_hash();
            refused("result.schedule")(
                s.complete(&r.token, r.attempt, &share(&elsewhere, &first))
                    .await,
            );
            s.complete(&r.token, r.attempt, &json(&first))
                .await
                .unwrap();
        } else {
            s.complete(&r.token, r.attempt, &json(&first))
                .await
                .unwrap();
            assert_eq!(
                running().await,
                JobStatus::Running,
                "waits for the verify task"
            );
            refused("result.schedule")(
                s.complete(&v.token, v.attempt, &serde_json::to_string(&other).unwrap())
                    .await,
            );
            s.complete(&v.token, v.attempt, &verified_share(1, &own))
                .await
                .unwrap();
        }
        assert_eq!(running().await, JobStatus::Done);
        let hashes = s.result_hashes(&job_id).await.unwrap().unwrap();
        let (_, body) = s.artifact(&hashes.report).await.unwrap().unwrap();
        let report: oga_api::report::Report = serde_json::from_slice(&body).unwrap();
        let nominal = report.oga.improvement_pct;
        assert_eq!(
            report.robustness,
            oga_engine::robustness::summarize(&reference, &[first.clone(), own.clone()], nominal),
            "the report's robustness is joined from REF and both shares of the replays"
        );
        assert_eq!(report.robustness.unwrap().cases.len(), models);
        assert_eq!(
            report.held_out,
            sample_report().held_out,
            "the report's held-out figures are joined from the verify's part and the robustness \
             task's replays, as one process computes them"
        );
    }
}
