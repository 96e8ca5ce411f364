//! The trust boundary (ARCHITECTURE.md, "Trust boundary"): a worker holds a token, not the
//! truth. A worker that computes every task honestly, then first delivers a tampered version of
//! it, gets each tampered one refused with the field named, its lease still current, and the job
//! ends with the schedule of the offline run.

use oga_api::wire::{ClaimRequest, Complete, TaskKind, WORKER_PROTOCOL};
use oga_e2e::*;
use oga_engine::search::Case;
use serde_json::Value;
use std::time::{Duration, Instant};

/// A tampering of a task's honest result, and the field the refusal must name.
type Tamper = (&'static str, fn(&mut Value, &str), &'static str);

fn shift_y_10_mm(v: &mut Value, _: &str) {
    for q in v["trajectory"]["setpoints"].as_array_mut().unwrap() {
        q[1] = (q[1].as_f64().unwrap() + 10.0).into();
    }
}

fn restart_far_off(v: &mut Value, axis: &str) {
    v["restart"][axis] = serde_json::json!([0, 1_000_000]);
}

fn offsets_far_off(v: &mut Value, axis: &str) {
    v["offsets"][0][axis] = serde_json::json!([0, 1_000_000]);
}

/// A safeguard that keeps `K*` held where its own measures say the search was lower: refused
/// as `result.safeguard.fell_back` on a whole piece, as `result.safeguard` after an inner seam.
fn fell_back_where_the_search_won(v: &mut Value, _: &str) {
    v["safeguard"] = serde_json::json!({
        "searched_um": 0.1,
        "holding_reference_um": 0.4,
        "fell_back": true,
    });
}

/// A safeguard dropped where the segment is a whole piece, added where it is not: refused as
/// `result.safeguard` either way.
fn safeguard_toggled(v: &mut Value, _: &str) {
    let o = v.as_object_mut().unwrap();
    if o.remove("safeguard").is_none() {
        o.insert(
            "safeguard".into(),
            serde_json::json!({"searched_um": 0.4, "holding_reference_um": 0.1, "fell_back": true}),
        );
    }
}

fn kp_1e6(v: &mut Value, _: &str) {
    v["schedule"]["rows"][3]["gains"][1][0] = 1e6.into();
}

fn kf_negative(v: &mut Value, _: &str) {
    v["schedule"]["rows"][3]["gains"][2][1] = (-5.0).into();
}

fn unit_with_a_formula(v: &mut Value, _: &str) {
    v["schedule"]["kp_unit"] = "x\n=cmd|' /C calc'!A0".into();
}

fn axes_all_y(v: &mut Value, _: &str) {
    v["schedule"]["axes"] = serde_json::json!(["y", "y", "y", "y", "y"]);
}

fn every_time_zero(v: &mut Value, _: &str) {
    for r in v["schedule"]["rows"].as_array_mut().unwrap() {
        r["t_s"] = 0.0.into();
    }
}

fn ipo_period_2_s(v: &mut Value, _: &str) {
    v["schedule"]["ipo_period_s"] = 2.0.into();
}

fn oga_mean_negative(v: &mut Value, _: &str) {
    v["report"]["oga"]["mean_abs_um"] = (-1.0).into();
}

fn improvement_1000_pct(v: &mut Value, _: &str) {
    v["report"]["oga"]["improvement_pct"] = 1000.0.into();
}

// The job has a robustness task, so the verify delivers its part of the held-out replays
// (`held_out_part`) and the server joins the summary.
fn held_out_flattered(v: &mut Value, _: &str) {
    v["held_out_part"]["cases"][0]["oga_mean_abs_um"] = 1e-6.into();
}

/// The floor raised on the lost-motion model (the last, replayed by the robustness task), which
/// would excuse any held-out loss there.
fn held_out_floor_raised(v: &mut Value, _: &str) {
    let floors = v["held_out_part"]["floors_um"].as_array_mut().unwrap();
    *floors.last_mut().unwrap() = 10.0.into();
}

/// A held-out summary of the worker's own beside its part: the server's to join.
fn held_out_summary_of_its_own(v: &mut Value, _: &str) {
    v["report"]["held_out"] = serde_json::json!({
        "nominal_pct": 50.0, "worst_pct": 50.0, "worst_variant": "none", "median_pct": 50.0,
        "worst_share": 1.0, "cases": [],
    });
}

fn held_out_dropped(v: &mut Value, _: &str) {
    v.as_object_mut().unwrap().remove("held_out_part");
}

/// The robustness task's held-out replays said to start at the first model, which the verify
/// replays.
fn held_out_replays_from_the_first_model(v: &mut Value, _: &str) {
    v["held_out"]["from"] = 0.into();
}

fn plots_of_its_own(v: &mut Value, _: &str) {
    v["plots"] = serde_json::json!([{
        "name": "contour-error",
        "title": "OGA wins everywhere",
        "svg": "<svg xmlns=\"http://www.w3.org/2000/svg\"></svg>"
    }]);
}

fn tuned_x_c(v: &mut Value, _: &str) {
    v["report"]["search"]["tuned_axes"] = serde_json::json!(["x", "c"]);
}

fn descent_kp_1e6(v: &mut Value, _: &str) {
    v["gains"]["y"]["kp"] = 1e6.into();
}

fn descent_of_another_start(v: &mut Value, _: &str) {
    v["start"] = 7.into();
}

fn descent_mean_negative(v: &mut Value, _: &str) {
    v["windows_mean_abs_um"] = (-1.0).into();
}

/// `K*` moved one KF step on Y, in the reference gains and the calibration alike.
fn k_star_not_the_best_descent(v: &mut Value, _: &str) {
    for path in ["/reference_gains/y/kf", "/calibration/gains/y/kf"] {
        let kf = v.pointer_mut(path).unwrap();
        *kf = (kf.as_f64().unwrap() + 0.01).into();
    }
}

fn tampers(kind: TaskKind) -> &'static [Tamper] {
    match kind {
        TaskKind::Calibrate => &[
            (
                "a descent ending at KP_Y = 1e6",
                descent_kp_1e6,
                "result.gains.y.kp",
            ),
            (
                "a descent from another start",
                descent_of_another_start,
                "result.start",
            ),
            (
                "a descent's mean −1 µm",
                descent_mean_negative,
                "result.windows_mean_abs_um",
            ),
        ],
        TaskKind::Prepare => &[
            (
                "K* that is not the best descent's",
                k_star_not_the_best_descent,
                "result.calibration.gains",
            ),
            (
                "a trajectory shifted 10 mm in Y",
                shift_y_10_mm,
                "result.trajectory.setpoints[0]",
            ),
            (
                "restart offsets of 1e6 steps",
                restart_far_off,
                "result.restart.",
            ),
        ],
        TaskKind::Prepass => &[(
            "restart offsets of 1e6 steps",
            restart_far_off,
            "result.restart.",
        )],
        TaskKind::Segment => &[
            (
                "offsets of 1e6 steps",
                offsets_far_off,
                "result.offsets[0].",
            ),
            (
                "K* held kept where the search was lower",
                fell_back_where_the_search_won,
                "result.safeguard",
            ),
            (
                "a safeguard dropped from a whole piece or added to another",
                safeguard_toggled,
                "result.safeguard",
            ),
        ],
        TaskKind::Verify => &[
            ("KP_Y = 1e6", kp_1e6, "result.schedule.rows[3].gains.y.kp"),
            (
                "KF_Z = -5",
                kf_negative,
                "result.schedule.rows[3].gains.z.kf",
            ),
            (
                "a kp_unit holding a formula",
                unit_with_a_formula,
                "result.schedule.kp_unit",
            ),
            ("axes [y,y,y,y,y]", axes_all_y, "result.schedule.axes"),
            (
                "every t_s 0",
                every_time_zero,
                "result.schedule.rows[1].t_s",
            ),
            (
                "ipo_period_s 2.0",
                ipo_period_2_s,
                "result.schedule.ipo_period_s",
            ),
            (
                "OGA mean −1 µm",
                oga_mean_negative,
                "result.report.oga.mean_abs_um",
            ),
            (
                "1000 %",
                improvement_1000_pct,
                "result.report.oga.improvement_pct",
            ),
            (
                "held-out OGA 1e-6 µm",
                held_out_flattered,
                "result.held_out_part.cases[0].oga_mean_abs_um",
            ),
            (
                "held-out floor raised on the lost-motion model",
                held_out_floor_raised,
                "result.held_out_part.floors_um[8]",
            ),
            (
                "a held-out summary of the worker's own",
                held_out_summary_of_its_own,
                "result.report.held_out",
            ),
            (
                "held-out figures left out",
                held_out_dropped,
                "result.held_out_part",
            ),
            (
                "tuned axes [x,c]",
                tuned_x_c,
                "result.report.search.tuned_axes",
            ),
            (
                "plots drawn by the worker",
                plots_of_its_own,
                "result.plots",
            ),
        ],
        TaskKind::Robustness => &[(
            "held-out replays from the first model",
            held_out_replays_from_the_first_model,
            "result.held_out.from",
        )],
        TaskKind::Reference => &[],
    }
}

#[test]
fn tampered_results_are_refused_naming_the_field_and_the_job_ends_with_the_offline_schedule() {
    let dir = temp_dir("trust");
    // This worker never heartbeats: a lease long enough for every tampered delivery of a task,
    // each of which the server checks (the verify's by simulating the schedule again, on the
    // nominal model and on the independent simulator).
    let options = ServerOptions {
        lease_secs: 60.0,
        ..ServerOptions::default()
    };
    let server = TestServer::start(&dir.join("oga.db"), options);
    // `K*` calibrated, in two calibrate tasks (one checking start).
    let mut spec = wave_job(Case::Kf, 500);
    spec.reference_gains = None;
    spec.search.calibration_starts = 1;
    let job = server
        .client()
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    let worker = server.worker_client();
    let mut cache = oga_worker::join::Cache::default();
    let mut tuned_axis = String::new();
    let mut refused = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(600);
    for _ in 0..200 {
        assert!(Instant::now() < deadline, "the job did not end in time");
        let request = ClaimRequest {
            worker: "tamperer".into(),
            host: "h".into(),
            protocol: WORKER_PROTOCOL,
            claim_key: None,
        };
        let Some(lease) = worker.claim(&request).unwrap() else {
            if is_done(&server.client().job(&job.id).unwrap()) {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
            continue;
        };
        let honest = oga_worker::join::compute_result(&worker, &lease, &mut cache).unwrap();
        let honest_value: Value = serde_json::from_str(&honest).unwrap();
        if lease.kind == TaskKind::Prepare {
            tuned_axis = honest_value["tuned"][0].as_str().unwrap().to_string();
        }
        // Any kind: a result with characters after its JSON would be stored unreadable.
        let trailing = Complete {
            attempt: lease.attempt,
            result: format!("{honest} x"),
        };
        let e = worker.complete(&lease.token, &trailing).unwrap_err();
        assert_eq!(e.status(), Some(422), "trailing characters: {e}");
        for (what, tamper, field) in tampers(lease.kind) {
            let mut v = honest_value.clone();
            tamper(&mut v, &tuned_axis);
            let body = Complete {
                attempt: lease.attempt,
                result: v.to_string(),
            };
            let e = worker
                .complete(&lease.token, &body)
                .expect_err(&format!("{what} was accepted"));
            let problem = e.problem().unwrap_or_else(|| panic!("{what}: {e}"));
            assert_eq!(problem.status, 422, "{what}: {problem:?}");
            let named = problem.field.clone().unwrap_or_default();
            assert!(
                named.starts_with(field),
                "{what}: named {named}, not {field}"
            );
            refused.push(*what);
        }
        // The lease is still current: the honest result is accepted on it.
        let body = Complete {
            attempt: lease.attempt,
            result: honest,
        };
        worker.complete(&lease.token, &body).unwrap();
    }
    let done = server.client().job(&job.id).unwrap();
    assert!(is_done(&done), "{done:?}");
    for kind in [
        TaskKind::Calibrate,
        TaskKind::Prepare,
        TaskKind::Segment,
        TaskKind::Robustness,
        TaskKind::Verify,
    ] {
        for (what, ..) in tampers(kind) {
            assert!(refused.contains(what), "never tried: {what}");
        }
    }
    let offline = offline_schedule(&spec, &dir);
    assert!(same_bits(&served_schedule(&server, &job.id), &offline));
}
