//! Every object a process receives — requests, replies, artefacts, checkpoints, the report —
//! refuses a field it does not know (one table for all).

use oga_api::report::Report;
use oga_api::wire::{
    Accepted, ClaimRequest, Complete, Fail, Heartbeat, HeartbeatReply, JobList, JobView, Lease,
    PreparedArtifact, Problem, Release, ScheduleDoc, VerifyArtifact,
};
use oga_engine::search::{Checkpoint, HandOverCheckpoint, SegmentResult, SegmentSpec};
use serde::de::DeserializeOwned;
use serde_json::{json, Value};

/// Parses `value` as `T`, and again with an unknown field added at the top.
fn refuses_unknown<T: DeserializeOwned>(name: &str, value: Value) -> Result<(), String> {
    serde_json::from_value::<T>(value.clone())
        .map_err(|e| format!("{name}: the valid example does not parse: {e}"))?;
    let mut extra = value;
    extra
        .as_object_mut()
        .ok_or(format!("{name}: not an object"))?
        .insert("unexpected".into(), json!(1));
    match serde_json::from_value::<T>(extra) {
        Ok(_) => Err(format!("{name} accepts an unknown field")),
        Err(_) => Ok(()),
    }
}

fn example<T: serde::Serialize>(v: &T) -> Value {
    serde_json::to_value(v).unwrap()
}

#[test]
fn every_received_object_refuses_an_unknown_field() {
    let spec = oga_api::spec::JobSpec::wave_example(1);
    let mut small = spec.clone();
    small.search.case = oga_engine::search::Case::Kf;
    let profile = small.validate().unwrap();
    small.reference_gains = Some(oga_api::spec::PartialAxes::from_all(
        &profile.axes.map(|_, p| p.default_gains),
    ));
    let segment = SegmentSpec {
        index: 0,
        start: 0,
        end: 3,
        warmup: 0,
        boundary: oga_engine::search::Boundary::Start,
        member: None,
        anchor: 0,
    };
    let drives = oga_engine::axis::PerAxis::from_fn(|a| {
        oga_engine::drive::DriveParams::new(&profile, a).at_rest(0.0)
    });
    let state = oga_engine::search::SearchState {
        k: 0,
        drives,
        offsets: Default::default(),
    };
    let result = SegmentResult {
        segment,
        offsets: vec![Default::default(); 3],
        tally: Default::default(),
        start_state: state,
        error_um: Some(0.5),
        safeguard: Some(oga_engine::search::Safeguard {
            searched_um: 0.5,
            holding_reference_um: 0.6,
            fell_back: false,
        }),
    };
    let checkpoint = Checkpoint {
        segment,
        state,
        start_state: Some(state),
        schedule: vec![],
        tally: Default::default(),
    };
    let hand_over = HandOverCheckpoint {
        next: 0,
        truth: state,
        repairs: vec![],
        replaced: vec![result.clone()],
        search: Some(checkpoint.clone()),
        after_violation: false,
    };
    let doc = ScheduleDoc {
        ipo_period_s: 0.006,
        axes: vec![],
        kp_unit: "u".into(),
        rows: vec![],
    };
    let lease = json!({"token": "t", "attempt": 1, "expires_ms": 1, "heartbeat_ms": 1, "task_id": 1,
        "job_id": "j", "kind": "segment", "spec_hash": "s", "prepared_hash": null, "segment": null,
        "checkpoint_hash": null, "segment_results": [], "member": "kf", "reference_result": "r", "robustness_task": true});
    let view = json!({"id": "j", "name": null, "submitter": null, "status": "queued", "phase": "prepare",
        "case": "kf", "priority": 0, "progress": {"steps_done": 0, "steps_total": 0}, "eta_s": null,
        "ref_mean_abs_um": null, "oga_mean_abs_um": null, "error": null, "created_ms": 0, "updated_ms": 0,
        "links": {"self": "/v1/jobs/j", "schedule": "s", "report": "r", "page": "p"}});
    let prepared = json!({"trajectory": {"setpoints": [[0.0, 0.0, 0.0, 0.0, 0.0]], "cutting": [true],
        "programmed_feed_mm_s": [0.0]}, "tuned": ["y"], "reference_gains": example(&profile.axes.map(|_, p| p.default_gains)),
        "calibration": null, "restart": example(&oga_engine::axis::PerAxis::<[i32; 2]>::default()),
        "restart_calibration": null, "segments": [example(&segment)], "ref_mean_abs_um": 1.0});
    let report = {
        let spec_text = serde_json::to_string(&small).unwrap();
        let spec = oga_api::spec::JobSpec::from_json(&spec_text).unwrap();
        let profile = spec.validate().unwrap();
        // A short real report: the shape is what matters here.
        let mut spec = spec;
        spec.search.restart = oga_engine::search::Restart::Reference;
        let outcome = oga_worker::job::run_job(&spec, profile, &mut |_, _| {}).unwrap();
        example(&outcome.report)
    };
    let cases: Vec<(&str, Result<(), String>)> = vec![
        (
            "ClaimRequest",
            refuses_unknown::<ClaimRequest>(
                "ClaimRequest",
                json!({"worker": "w", "host": "h", "protocol": 2}),
            ),
        ),
        (
            "Heartbeat",
            refuses_unknown::<Heartbeat>(
                "Heartbeat",
                json!({"attempt": 1, "steps_done": 0, "steps_total": 1}),
            ),
        ),
        (
            "Complete",
            refuses_unknown::<Complete>("Complete", json!({"attempt": 1, "result": "{}"})),
        ),
        (
            "Fail",
            refuses_unknown::<Fail>("Fail", json!({"attempt": 1, "error": "e"})),
        ),
        (
            "Release",
            refuses_unknown::<Release>("Release", json!({"attempt": 1})),
        ),
        ("Lease", refuses_unknown::<Lease>("Lease", lease)),
        (
            "HeartbeatReply",
            refuses_unknown::<HeartbeatReply>(
                "HeartbeatReply",
                json!({"expires_ms": 1, "cancel": false}),
            ),
        ),
        (
            "Accepted",
            refuses_unknown::<Accepted>("Accepted", json!({"accepted": true})),
        ),
        (
            "Problem",
            refuses_unknown::<Problem>(
                "Problem",
                json!({"type": "t", "title": "t", "status": 400, "detail": "d"}),
            ),
        ),
        (
            "JobView",
            refuses_unknown::<JobView>("JobView", view.clone()),
        ),
        (
            "JobList",
            refuses_unknown::<JobList>("JobList", json!({"jobs": [view], "next_cursor": null})),
        ),
        (
            "ScheduleDoc",
            refuses_unknown::<ScheduleDoc>("ScheduleDoc", example(&doc)),
        ),
        (
            "PreparedArtifact",
            refuses_unknown::<PreparedArtifact>("PreparedArtifact", prepared),
        ),
        (
            "SegmentSpec",
            refuses_unknown::<SegmentSpec>("SegmentSpec", example(&segment)),
        ),
        (
            "SegmentResult",
            refuses_unknown::<SegmentResult>("SegmentResult", example(&result)),
        ),
        (
            "Checkpoint",
            refuses_unknown::<Checkpoint>("Checkpoint", example(&checkpoint)),
        ),
        (
            "HandOverCheckpoint",
            refuses_unknown::<HandOverCheckpoint>("HandOverCheckpoint", example(&hand_over)),
        ),
        (
            "Report",
            refuses_unknown::<Report>("Report", report.clone()),
        ),
        (
            "VerifyArtifact",
            refuses_unknown::<VerifyArtifact>(
                "VerifyArtifact",
                json!({"report": report, "schedule": example(&doc),
                    "on_models": {"from": 9, "mean_abs_um": [1.0, 2.0, 3.0]}}),
            ),
        ),
        (
            "RobustnessShare",
            refuses_unknown::<oga_api::wire::RobustnessShare>(
                "RobustnessShare",
                json!({"schedule": "ab", "on_models": {"from": 0, "mean_abs_um": [1.0]},
                    "held_out": {"from": 5, "mean_abs_um": [1.0]}}),
            ),
        ),
        (
            "ScheduleOnModels",
            refuses_unknown::<oga_engine::robustness::ScheduleOnModels>(
                "ScheduleOnModels",
                json!({"from": 0, "mean_abs_um": [1.0]}),
            ),
        ),
        (
            "JobSpec",
            refuses_unknown::<oga_api::spec::JobSpec>("JobSpec", example(&spec)),
        ),
        (
            "PrepassOutcome",
            refuses_unknown::<oga_engine::search::PrepassOutcome>(
                "PrepassOutcome",
                json!({"restart": example(&oga_engine::axis::PerAxis::<[i32; 2]>::default()),
                    "first_run_um": [1.0], "chosen": 0, "member": "kf"}),
            ),
        ),
        (
            "Descent",
            refuses_unknown::<oga_engine::calibrate::Descent>(
                "Descent",
                example(&oga_engine::calibrate::Descent {
                    start: 1,
                    axes: vec![oga_engine::axis::Axis::Y],
                    gains: oga_engine::profile::MachineProfile::mikron_ucp710()
                        .axes
                        .map(|_, p| p.default_gains),
                    windows_mean_abs_um: 0.5,
                    sweeps: 2,
                    evaluations: 100,
                    simulations: 10,
                    windows: oga_engine::calibrate::WindowsSummary {
                        count: 1,
                        samples: 1000,
                        trajectory_samples: 2000,
                        start_mean_abs_um: 1.0,
                    },
                }),
            ),
        ),
        (
            "ReferenceOnModels",
            refuses_unknown::<oga_engine::robustness::ReferenceOnModels>(
                "ReferenceOnModels",
                json!({"mean_abs_um": [1.0]}),
            ),
        ),
        (
            "MemberError",
            refuses_unknown::<oga_engine::search::MemberError>(
                "MemberError",
                json!({"member": "kf_coarse", "mean_abs_um": 0.1}),
            ),
        ),
        (
            "MemberPrepass",
            refuses_unknown::<oga_engine::search::MemberPrepass>(
                "MemberPrepass",
                json!({"member": "kp_coarse", "first_run_um": [0.2, 0.1], "chosen": 1}),
            ),
        ),
        (
            "HeldOut",
            refuses_unknown::<oga_engine::heldout::HeldOut>(
                "HeldOut",
                json!({"nominal_pct": 80.0, "worst_pct": 40.0, "worst_variant": "v",
                    "median_pct": 70.0, "worst_share": 0.5, "cases": [{"variant": "v",
                    "ref_mean_abs_um": 1.0, "oga_mean_abs_um": 0.6, "improvement_pct": 40.0}]}),
            ),
        ),
        (
            "HeldOutPart",
            refuses_unknown::<oga_engine::heldout::HeldOutPart>(
                "HeldOutPart",
                json!({"cases": [{"variant": "v", "ref_mean_abs_um": 1.0,
                    "oga_mean_abs_um": 0.6, "improvement_pct": 40.0}], "floors_um": [0.0]}),
            ),
        ),
        (
            "HeldOutCase",
            refuses_unknown::<oga_engine::heldout::HeldOutCase>(
                "HeldOutCase",
                json!({"variant": "v", "ref_mean_abs_um": 1.0, "oga_mean_abs_um": 0.6,
                    "improvement_pct": 40.0}),
            ),
        ),
    ];
    let failures: Vec<String> = cases.into_iter().filter_map(|(_, r)| r.err()).collect();
    assert!(failures.is_empty(), "{failures:#?}");
}
