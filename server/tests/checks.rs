//! The result checks as pure functions: no database, no HTTP. An honest run passes every check,
//! and each defect a worker could deliver is refused with its field named.

use oga_api::wire::{PreparedArtifact, ScheduleDoc};
use oga_engine::axis::Axis;
use oga_engine::search::Case;
use oga_server::checks::{check_figures, check_gains, check_plan, check_schedule};
use std::sync::OnceLock;

struct Honest {
    spec: oga_api::spec::JobSpec,
    prepared: PreparedArtifact,
    schedule: ScheduleDoc,
    report: oga_api::report::Report,
}

/// One short job (`wave --passes 1`, case `kf`, given gains) run offline, as a worker runs it.
fn honest() -> &'static Honest {
    static RUN: OnceLock<Honest> = OnceLock::new();
    RUN.get_or_init(|| {
        let mut spec = oga_api::spec::JobSpec::wave_example(1);
        spec.search.case = Case::Kf;
        spec.search.segment_steps = 500;
        let profile = spec.validate().unwrap();
        spec.reference_gains = Some(oga_api::spec::PartialAxes::from_all(
            &profile.axes.map(|_, p| p.default_gains),
        ));
        let out = oga_worker::job::run_job(&spec, profile, &mut |_, _| {}).unwrap();
        Honest {
            schedule: oga_worker::job::schedule_doc(&out.prepared.machine, &out.schedule),
            prepared: out.prepared.artifact(),
            report: out.report,
            spec,
        }
    })
}

/// A change to an honest schedule.
type Tamper = fn(&mut ScheduleDoc);

fn field_of(e: oga_engine::error::FieldError) -> String {
    e.field
}

#[test]
fn an_honest_run_passes_every_check() {
    let h = honest();
    let profile = h.spec.validate().unwrap();
    check_schedule(&h.schedule, &profile, &h.prepared.trajectory).unwrap();
    check_plan(&h.spec, &h.prepared.trajectory).unwrap();
    check_figures(&h.spec, &h.prepared, &h.schedule, &h.report).unwrap();
}

#[test]
fn a_gain_outside_the_profiles_range_or_not_finite_is_refused_naming_axis_and_gain() {
    let h = honest();
    let profile = h.spec.validate().unwrap();
    for (axis, gain, value, field) in [
        (1, 0, 1e6, "schedule.rows[7].gains.y.kp"),
        (2, 1, -5.0, "schedule.rows[7].gains.z.kf"),
        (4, 0, f64::NAN, "schedule.rows[7].gains.c.kp"),
    ] {
        let mut s = h.schedule.clone();
        s.rows[7].gains[axis][gain] = value;
        assert_eq!(field_of(check_gains(&s, &profile).unwrap_err()), field);
    }
}

#[test]
fn a_schedule_with_other_axes_units_period_times_or_length_is_refused() {
    let h = honest();
    let profile = h.spec.validate().unwrap();
    let t = &h.prepared.trajectory;
    let cases: [(Tamper, &str); 6] = [
        (|s| s.axes = vec![Axis::Y; 5], "schedule.axes"),
        (
            |s| s.kp_unit = "x\n=cmd|' /C calc'!A0".into(),
            "schedule.kp_unit",
        ),
        (|s| s.ipo_period_s = 2.0, "schedule.ipo_period_s"),
        (
            |s| s.rows.iter_mut().for_each(|r| r.t_s = 0.0),
            "schedule.rows[1].t_s",
        ),
        (|s| s.rows[5].s_mm = -1.0, "schedule.rows[5].s_mm"),
        (|s| drop(s.rows.pop()), "schedule.rows"),
    ];
    for (tamper, field) in cases {
        let mut s = h.schedule.clone();
        tamper(&mut s);
        assert_eq!(
            field_of(check_schedule(&s, &profile, t).unwrap_err()),
            field
        );
    }
}

#[test]
fn a_trajectory_that_is_not_the_servers_plan_is_refused_at_its_first_differing_sample() {
    let h = honest();
    let mut shifted = h.prepared.trajectory.clone();
    for q in &mut shifted.setpoints[40..] {
        q[1] += 10.0;
    }
    let e = check_plan(&h.spec, &shifted).unwrap_err();
    assert_eq!(e.field, "result.trajectory.setpoints[40]");
    let mut short = h.prepared.trajectory.clone();
    short.setpoints.pop();
    short.cutting.pop();
    short.programmed_feed_mm_s.pop();
    let e = check_plan(&h.spec, &short).unwrap_err();
    assert_eq!(e.field, "result.trajectory.setpoints");
}

#[test]
fn report_figures_that_the_schedule_does_not_give_are_refused() {
    let h = honest();
    let mut report = h.report.clone();
    report.oga.mean_abs_um = -1.0;
    let e = check_figures(&h.spec, &h.prepared, &h.schedule, &report).unwrap_err();
    assert_eq!(e.field, "report.oga.mean_abs_um");
    let mut report = h.report.clone();
    report.oga.improvement_pct = 1000.0;
    let e = check_figures(&h.spec, &h.prepared, &h.schedule, &report).unwrap_err();
    assert_eq!(e.field, "report.oga.improvement_pct");
    let mut report = h.report.clone();
    let held_out = report
        .held_out
        .as_mut()
        .expect("a verify report has held-out figures");
    held_out.worst_pct = held_out.nominal_pct;
    let e = check_figures(&h.spec, &h.prepared, &h.schedule, &report).unwrap_err();
    assert_eq!(e.field, "report.held_out.worst_pct");
    let mut report = h.report.clone();
    assert!(
        !report.gain_activity.is_empty(),
        "the tuned axes' gain activity"
    );
    report
        .gain_activity
        .values_mut()
        .for_each(|a| a.kf.reversals_per_s = 0.0);
    let e = check_figures(&h.spec, &h.prepared, &h.schedule, &report).unwrap_err();
    assert_eq!(e.field, "report.gain_activity");
    // The independent simulator's case is replayed again; another case must agree with itself.
    let mut report = h.report.clone();
    report.held_out.as_mut().unwrap().cases[0].oga_mean_abs_um *= 0.5;
    let e = check_figures(&h.spec, &h.prepared, &h.schedule, &report).unwrap_err();
    assert_eq!(e.field, "report.held_out.cases[0].oga_mean_abs_um");
    let mut report = h.report.clone();
    report.held_out.as_mut().unwrap().cases[3].improvement_pct += 1.0;
    let e = check_figures(&h.spec, &h.prepared, &h.schedule, &report).unwrap_err();
    assert_eq!(e.field, "report.held_out.cases[3].improvement_pct");
    let mut report = h.report.clone();
    report.held_out.as_mut().unwrap().cases[1].variant = "a kinder model".into();
    let e = check_figures(&h.spec, &h.prepared, &h.schedule, &report).unwrap_err();
    assert_eq!(e.field, "report.held_out.cases");
    let mut report = h.report.clone();
    report.held_out = None;
    let e = check_figures(&h.spec, &h.prepared, &h.schedule, &report).unwrap_err();
    assert_eq!(e.field, "report.held_out");
    // A schedule other than the one the report measured: the figures no longer match.
    let mut other = h.schedule.clone();
    let g = h.prepared.reference_gains;
    for r in &mut other.rows {
        r.gains = Axis::ALL.iter().map(|&a| [g[a].kp, g[a].kf]).collect();
    }
    assert!(check_figures(&h.spec, &h.prepared, &other, &h.report).is_err());
}
