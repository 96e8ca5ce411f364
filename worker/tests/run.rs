//! A whole job in one process: prepare → segments → verify.

use oga_api::report::GainsSource;
use oga_api::spec::{JobSpec, PartialAxes};
use oga_engine::search::{Case, Objective, Preset};
use oga_worker::job::{run_job, JobOutcome};
use oga_worker::offline::example_wave;
use std::sync::OnceLock;

fn run(spec: &JobSpec) -> JobOutcome {
    let profile = spec.validate().unwrap();
    run_job(spec, profile, &mut |_, _| {}).unwrap()
}

/// `wave --passes 1`, case `kf`, with `K*` calibrated once and then given as reference gains.
fn calibrated() -> &'static (JobSpec, JobOutcome) {
    static CALIBRATED: OnceLock<(JobSpec, JobOutcome)> = OnceLock::new();
    CALIBRATED.get_or_init(|| {
        let mut spec = example_wave(1);
        spec.search.case = Case::Kf;
        let outcome = run(&spec);
        (spec, outcome)
    })
}

fn with_k_star(case: Case) -> JobSpec {
    let (spec, outcome) = calibrated();
    let mut spec = spec.clone();
    spec.search.case = case;
    spec.reference_gains = Some(PartialAxes::from_all(&outcome.prepared.reference_gains));
    spec
}

/// [`with_k_star`] with one search per segment (`preset: paper`), for the tests of the segment
/// mechanics.
fn one_search(case: Case) -> JobSpec {
    let mut spec = with_k_star(case);
    spec.search.preset = Preset::Paper;
    spec
}

#[test]
fn oga_is_never_worse_than_ref_and_breaks_no_constraint_for_each_case() {
    let (_, kf) = calibrated();
    assert_eq!(kf.report.reference_gains_source, GainsSource::Calibrated);
    let kp = run(&with_k_star(Case::Kp));
    let both = run(&with_k_star(Case::Both));
    for (name, o) in [("kp", &kp), ("kf", kf), ("both", &both)] {
        let r = &o.report;
        assert!(
            r.oga.mean_abs_um < r.reference.mean_abs_um,
            "{name}: OGA {} vs REF {}",
            r.oga.mean_abs_um,
            r.reference.mean_abs_um
        );
        assert!(r.oga.improvement_pct > 0.0, "{name}");
        assert_eq!(r.oga.violations, 0, "{name}: {:?}", r.oga.violation_samples);
        assert_eq!(r.search.case.name(), name);
        assert_eq!(
            r.segments.per_segment.len(),
            1,
            "{name}: one pass is one independent run, shorter than the default segment size"
        );
        assert_eq!(
            r.segments.count, r.search.searches_per_segment,
            "{name}: each search of the piece is one segment task (five for both, two for kp and kf)"
        );
        // The same K* on every case.
        assert_eq!(
            r.reference.mean_abs_um.to_bits(),
            kf.report.reference.mean_abs_um.to_bits()
        );
    }
    assert_eq!(
        kp.report.reference_gains_source,
        GainsSource::Job,
        "given gains skip the calibration"
    );
    assert!(kp.report.calibration.is_none());
}

#[test]
fn four_segments_stay_within_the_documented_gap_of_one() {
    // Measured on `wave --passes 1`, case kf, calibrated K*: 0.31291 µm with one segment and
    // the same with four (two seams searched again to their end, one merged); a merged seam keeps
    // the segment's own later choices, so the tolerance below allows 0.01 µm (3 %).
    let mut one = one_search(Case::Kf);
    one.search.segment_steps = 100_000;
    let mut four = one.clone();
    four.search.segment_steps = 184;
    let (one, four) = (run(&one), run(&four));
    assert_eq!(one.report.segments.count, 1);
    assert_eq!(four.report.segments.count, 4);
    assert_eq!(
        four.report.segments.inner_seams, 3,
        "a run longer than the segment size is split at inner seams"
    );
    let gap = (four.report.oga.mean_abs_um - one.report.oga.mean_abs_um).abs();
    assert!(
        gap < 0.01,
        "1 segment {} µm vs 4 segments {} µm",
        one.report.oga.mean_abs_um,
        four.report.oga.mean_abs_um
    );
    // Where a seam search merges, the segment's own later choices were made from another drive
    // state; the hand-over checks each against docs/model.md §7 from the true state and searches again
    // where one breaks it (here one did: the Y jerk at sample 340, before that check existed).
    assert_eq!(
        four.report.oga.violations, 0,
        "{:?}",
        four.report.oga.violation_samples
    );
}

#[test]
fn reconcile_makes_segments_equal_to_a_single_segment() {
    let mut one = one_search(Case::Kf);
    one.search.segment_steps = 100_000;
    let mut many = one.clone();
    many.search.segment_steps = 250;
    many.search.reconcile = true;
    let (one, many) = (run(&one), run(&many));
    assert_eq!(
        serde_json::to_string(&one.schedule).unwrap(),
        serde_json::to_string(&many.schedule).unwrap()
    );
}

#[test]
fn run_prints_the_report_keys_and_writes_one_schedule_row_per_sample() {
    let spec = with_k_star(Case::Kf);
    let dir = std::env::temp_dir().join(format!("oga-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let job = dir.join("job.json");
    std::fs::write(&job, serde_json::to_string(&spec).unwrap()).unwrap();
    let csv = dir.join("schedule.csv");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_oga-worker"))
        .arg("run")
        .arg(&job)
        .args(["--json", "--threads", "2", "--schedule"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["mean_abs_um", "rms_um", "max_abs_um"] {
        assert!(r["ref"][key].is_f64() && r["oga"][key].is_f64(), "{key}");
    }
    assert!(r["oga"]["improvement_pct"].as_f64().unwrap() > 0.0);
    assert_eq!(r["oga"]["violations"], 0);
    assert_eq!(r["search"]["case"], "kf");
    assert_eq!(r["search"]["evaluator"], "separable");
    assert_eq!(r["search"]["combinations_per_step"], 125);
    assert!(r["search"]["steps"].as_u64().unwrap() > 0 && r["search"]["elapsed_s"].is_f64());
    assert!(r["segments"]["count"].as_u64().unwrap() >= 1);
    assert_eq!(
        r["reference_gains"]["y"]["kp"],
        spec.reference_gains.unwrap().y.unwrap().kp
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    assert_eq!(
        lines.next().unwrap().split(',').take(4).collect::<Vec<_>>(),
        ["t_s", "s_mm", "KP_X", "KF_X"]
    );
    assert_eq!(
        lines.count() as u64,
        r["trajectory"]["samples"].as_u64().unwrap()
    );
}

#[test]
fn the_report_replays_the_schedule_on_perturbed_models() {
    let (_, kf) = calibrated();
    let r = kf
        .report
        .robustness
        .as_ref()
        .expect("every report assesses robustness");
    assert_eq!(r.cases.len(), 12);
    assert_eq!(r.nominal_pct, kf.report.oga.improvement_pct);
    assert!(r.worst_pct <= r.median_pct, "{r:?}");
    assert!(r
        .cases
        .iter()
        .any(|c| c.improvement_pct == r.worst_pct && c.label == r.worst_case));
    assert!((r.worst_share - r.worst_pct / r.nominal_pct).abs() < 1e-12);
    // Every case is a different model: REF itself changes.
    for c in &r.cases {
        assert_ne!(
            c.ref_mean_abs_um, kf.report.reference.mean_abs_um,
            "{}",
            c.label
        );
        assert!(c.oga_mean_abs_um.is_finite() && c.oga_mean_abs_um > 0.0);
    }
    assert!(kf.report.to_string().contains("robustness"));
}

#[test]
fn the_report_measures_the_contour_error_against_the_planned_path_as_well() {
    let (_, kf) = calibrated();
    let r = &kf.report;
    let d = r
        .dense
        .as_ref()
        .expect("a planned tool path has a path between its samples");
    assert_eq!(
        d.points_per_sample,
        oga_worker::job::DENSE_POINTS_PER_SAMPLE
    );
    // `wave` curves: the polyline sags, by less than a µm at 50 mm/s.
    assert!(
        d.chord_sag.max_abs_um > 0.05 && d.chord_sag.max_abs_um < 1.0,
        "{:?}",
        d.chord_sag
    );
    // Against the path, a sample's error differs from the polyline's by at most the sag there
    // (the default objective is the path, so the polyline's figures are the secondary line).
    let chords = d.chords.expect("objective path reports the chords' figure");
    for (path, polyline) in [
        (d.reference.mean_abs_um, chords.ref_mean_abs_um),
        (d.oga.mean_abs_um, chords.oga_mean_abs_um),
    ] {
        assert!(
            (path - polyline).abs() <= d.chord_sag.max_abs_um,
            "{path} vs {polyline}"
        );
    }
    assert_eq!(
        d.improvement_pct,
        oga_engine::contour::improvement_pct(d.reference.mean_abs_um, d.oga.mean_abs_um)
    );
    assert!(r.to_string().contains("on the path"), "{r}");

    // Setpoints given directly have no path between their samples: no such figure.
    let mut given = with_k_star(Case::Kf);
    let trajectory = &kf.prepared.machine.trajectory;
    given.trajectory = oga_api::spec::TrajectorySpec::Setpoints(oga_api::spec::SetpointSpec {
        samples: trajectory.setpoints.clone(),
        cutting: Some(trajectory.cutting.clone()),
    });
    assert!(run(&given).report.dense.is_none());
}

#[test]
fn the_default_objective_searches_and_reports_against_the_planned_path() {
    let spec = with_k_star(Case::Kf);
    assert_eq!(spec.search.objective, Objective::Path);
    let outcome = run(&spec);
    let r = &outcome.report;
    assert!(outcome
        .prepared
        .machine
        .reference
        .is_measured_against_path());
    let d = r.dense.as_ref().expect("wave has a planned path");
    // The headline is the figure against the path: the same arithmetic, so the same numbers.
    for (headline, path) in [
        (r.reference.mean_abs_um, d.reference.mean_abs_um),
        (r.oga.mean_abs_um, d.oga.mean_abs_um),
    ] {
        assert!((headline - path).abs() <= 1e-9, "{headline} vs {path}");
    }
    // The same K* searched against the chords: REF against the path is the same run measured
    // the same way.
    let mut spec = with_k_star(Case::Kf);
    spec.search.objective = Objective::Chords;
    let chords = run(&spec);
    assert!(!chords.prepared.machine.reference.is_measured_against_path());
    let chords_ref = chords.report.dense.as_ref().unwrap().reference.mean_abs_um;
    assert!((r.reference.mean_abs_um - chords_ref).abs() <= 1e-9);
    assert!(r.oga.mean_abs_um < r.reference.mean_abs_um, "{r}");
    assert_eq!(r.oga.violations, 0);
    // The polyline's figure follows as a secondary line: with the same K*, REF against the
    // chords is the chords job's headline REF; the chords job has no such line.
    let secondary = d.chords.expect("objective path reports the chords' figure");
    assert!((secondary.ref_mean_abs_um - chords.report.reference.mean_abs_um).abs() <= 1e-9);
    assert!(secondary.ref_mean_abs_um != r.reference.mean_abs_um);
    assert!(chords.report.dense.as_ref().unwrap().chords.is_none());
    assert!(r.to_string().contains("against the 6 ms polyline"), "{r}");
}

#[test]
fn a_stored_report_without_an_objective_reads_as_measured_against_the_chords() {
    let (_, outcome) = calibrated();
    assert_eq!(outcome.report.search.objective, Objective::Path);
    let mut json = serde_json::to_value(&outcome.report).unwrap();
    let search = json["search"].as_object_mut().unwrap();
    assert!(search.remove("objective").is_some());
    let old: oga_api::report::Report = serde_json::from_value(json).unwrap();
    assert_eq!(old.search.objective, Objective::Chords);
}

/// `spec` prepared, and each of its segments searched as a segment task searches it.
fn prepared_and_searched(
    spec: &oga_api::spec::JobSpec,
) -> (
    std::sync::Arc<oga_worker::job::Prepared>,
    Vec<oga_engine::search::SegmentResult>,
) {
    use oga_worker::job::{prepare_base, run_segment, segments};
    let profile = spec.validate().unwrap();
    let prepared = std::sync::Arc::new(prepare_base(spec, profile, None).unwrap());
    let results = segments(&prepared)
        .into_iter()
        .map(|s| run_segment(&prepared, s, &mut || {}))
        .collect();
    (prepared, results)
}

#[test]
fn the_verify_task_hears_the_end_of_every_stage_it_plans_but_the_last() {
    use oga_engine::robustness::reference_on_models;
    use oga_worker::eta::Event;
    use oga_worker::job::{
        conclude, hand_over, hand_over_stage, verify_stages, Concluded, Replays, Timing,
    };
    let spec = one_search(Case::Kf);
    let (prepared, results) = prepared_and_searched(&spec);
    let reference = reference_on_models(&prepared.machine, prepared.reference_gains);
    for replays in [Replays::All(&reference), Replays::VerifyShare(&reference)] {
        let stages = verify_stages(hand_over_stage(&prepared, &results), replays);
        let (mut h, portfolio) = hand_over(&prepared, results.clone(), None).unwrap();
        while h.step().is_some() {}
        let (results, seams) = h.finish();
        let parts = Concluded {
            results,
            seams,
            portfolio,
            approximation: None,
            approximation_s: 0.0,
        };
        let mut ends = 0;
        conclude(
            &spec,
            prepared.clone(),
            parts,
            replays,
            Timing::default(),
            &mut |e| ends += usize::from(e == Event::StageDone),
        )
        .unwrap();
        // The task itself ends the approximation check and the hand-over; the delivery is last.
        assert_eq!(ends, stages.len() - 3, "{replays:?}");
    }
}

#[test]
fn the_robustness_task_hears_the_end_of_every_stage_it_plans_but_the_last() {
    use oga_worker::eta::Event;
    use oga_worker::job::{hand_over_stage, robustness_share, robustness_stages};
    let spec = one_search(Case::Kf);
    let (prepared, results) = prepared_and_searched(&spec);
    let stages = robustness_stages(hand_over_stage(&prepared, &results));
    let mut ends = 0;
    let share = robustness_share(&prepared, results, &mut |e| {
        ends += usize::from(e == Event::StageDone)
    })
    .unwrap();
    assert_eq!(ends, stages.len() - 1);
    let held_out = share
        .held_out
        .expect("a robustness task replays held-out models");
    assert_eq!(held_out.from, oga_engine::heldout::TASK_HELD_OUT_FROM);
    assert_eq!(
        held_out.from + held_out.mean_abs_um.len(),
        oga_engine::heldout::variants().len()
    );
}
