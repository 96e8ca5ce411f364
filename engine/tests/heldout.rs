//! The held-out models: the independent simulator agrees with the nominal one, each structural
//! change does what it says, and the summary names the model that hurts most.

mod common;

use oga_engine::axis::{Axis, Gains, PerAxis};
use oga_engine::heldout::drive::{PerKind, StateSpaceDrive, Structure};
use oga_engine::heldout::{
    case, floor_um, floors_um, held_out, held_out_part, join, reference_means, replay,
    schedule_on_held_out, summarize, variants, Form, HeldOutCase, PossibleShare,
    TASK_HELD_OUT_FROM,
};
use oga_engine::profile::MachineProfile;
use oga_engine::trajectory::Machine;
use oga_engine::wave::WaveOptions;

fn wave_machine() -> Machine {
    common::wave_machine(&WaveOptions::default())
}

fn default_gains(machine: &Machine) -> PerAxis<Gains> {
    machine.profile.axes.map(|_, p| p.default_gains)
}

/// A "schedule" of `reference` with KF raised at every sample: not a search, just another gain
/// sequence.
fn raised_kf(machine: &Machine, reference: PerAxis<Gains>) -> Vec<PerAxis<Gains>> {
    let raised = reference.map(|_, g| Gains {
        kp: g.kp,
        kf: (g.kf + 0.05).min(1.0),
    });
    vec![raised; machine.trajectory.len()]
}

#[test]
fn the_independent_simulator_agrees_with_the_nominal_one_within_half_a_percent_on_wave() {
    let m = wave_machine();
    let gains = default_gains(&m);
    let cutting = &m.trajectory.cutting;
    let nominal = m.simulate_constant(gains);
    let independent = replay(&m, Form::StateSpace(Structure::SAME_MODEL), |_| gains);
    let (a, b) = (
        nominal.contour_summary(cutting).mean_abs_um,
        independent.contour_summary(cutting).mean_abs_um,
    );
    assert!((a - b).abs() < 0.005 * a, "mean |ε_C| {a} vs {b} µm");
    for axis in Axis::ALL {
        let worst = nominal.samples[axis]
            .iter()
            .zip(&independent.samples[axis])
            .map(|(x, y)| (x.position - y.position).abs())
            .fold(0.0, f64::max);
        // Both track to well under a µm; they differ by a small part of it.
        assert!(worst < 2e-4, "{axis}: positions differ by {worst}");
    }
}

#[test]
fn a_drive_at_rest_holds_its_position_against_gravity_in_the_state_space_form() {
    let profile = MachineProfile::mikron_ucp710();
    let z = StateSpaceDrive::new(&profile, Axis::Z, Structure::SAME_MODEL);
    let mut s = z.at_rest(-12.5);
    let gains = profile.axes[Axis::Z].default_gains;
    for _ in 0..200 {
        let sample = z.step(&mut s, -12.5, gains);
        assert!((sample.position + 12.5).abs() < 1e-9, "{}", sample.position);
    }
}

#[test]
fn lost_motion_leaves_the_axis_behind_the_motor_by_half_its_width_after_a_reversal() {
    let profile = MachineProfile::mikron_ucp710();
    let gains = profile.axes[Axis::Y].default_gains;
    let width = 0.002;
    let with = |lost: f64| {
        let structure = Structure {
            lost_motion: PerKind {
                linear: lost,
                rotary: 0.0,
            },
            ..Structure::SAME_MODEL
        };
        let y = StateSpaceDrive::new(&profile, Axis::Y, structure);
        let mut s = y.at_rest(0.0);
        // 1 mm out at 600 mm/min, back, then rest.
        let out: Vec<f64> = (0..=100).map(|k| 0.01 * k as f64).collect();
        let path = out.iter().chain(out.iter().rev()).chain([0.0; 300].iter());
        path.map(|&q| y.step(&mut s, q, gains).position)
            .last()
            .unwrap()
    };
    let (without, lost) = (with(0.0), with(width));
    assert!(without.abs() < 1e-6, "settles at 0: {without}");
    // Coming back towards 0 the axis trails the motor, which settles at 0, by half the band.
    assert!(
        (lost - 0.5 * width).abs() < 1e-6,
        "rests {lost} mm from the setpoint"
    );
}

#[test]
fn lost_motion_sets_a_floor_that_grows_with_its_width_and_the_other_models_have_the_setpoints_own()
{
    let m = wave_machine();
    let floors = floors_um(&m);
    let models = variants();
    assert_eq!(floors.len(), models.len());
    let none = Structure::SAME_MODEL.lost_motion;
    for (v, &floor) in models.iter().zip(&floors) {
        assert_eq!(
            floor,
            floor_um(&m, v.lost_motion()),
            "{}: one walk shared",
            v.name
        );
        if v.lost_motion() == none {
            assert!(
                floor < 1e-3,
                "{}: the setpoints lie on the path, {floor} µm",
                v.name
            );
        } else {
            assert!(
                floor > 0.1,
                "{}: a 2 µm lost motion leaves {floor} µm",
                v.name
            );
        }
    }
    let linear = |width: f64| {
        floor_um(
            &m,
            PerKind {
                linear: width,
                rotary: 0.0,
            },
        )
    };
    let (zero, one, two) = (linear(0.0), linear(0.001), linear(0.002));
    assert!(zero < one && one < two, "{zero} {one} {two} µm");
}

#[test]
fn the_share_of_what_a_model_allows_caps_the_nominal_by_the_floor_s_ceiling() {
    let model = |variant: &str, reference: f64, oga: f64, floor: Option<f64>| HeldOutCase {
        variant: variant.into(),
        ref_mean_abs_um: reference,
        oga_mean_abs_um: oga,
        improvement_pct: 100.0 * (reference - oga) / reference,
        floor_um: floor,
    };
    let timing = model("timing", 1.0, 0.2, Some(0.0)); // 80 % of a nominal 90 %
    let lost_motion = model("lost motion", 1.0, 0.55, Some(0.5)); // 45 % of a ceiling of 50 %
    let nothing_to_gain = model("floor above REF", 1.0, 1.2, Some(1.1));
    assert_eq!(lost_motion.ceiling_pct(), Some(50.0));
    assert_eq!(
        timing.ceiling_pct(),
        None,
        "a floor of 0 is not worth a line"
    );
    assert_eq!(
        nothing_to_gain.ceiling_pct(),
        None,
        "nothing to gain above REF"
    );
    let h = summarize(
        vec![timing.clone(), lost_motion.clone(), nothing_to_gain.clone()],
        90.0,
    );
    assert_eq!(
        h.worst_variant, "floor above REF",
        "the plain worst is unchanged"
    );
    let PossibleShare { share, variant } = h.worst_share_of_possible.expect("floors known");
    assert_eq!(
        variant, "timing",
        "80/90 is below 45/50; a model allowing nothing is left out"
    );
    assert!(
        (share - timing.improvement_pct / 90.0).abs() < 1e-12,
        "{share}"
    );
    let h = summarize(vec![timing.clone(), lost_motion.clone()], 85.0); // 80/85 above 45/50
    let p = h.worst_share_of_possible.unwrap();
    assert_eq!(p.variant, "lost motion");
    assert!((p.share - lost_motion.improvement_pct / 50.0).abs() < 1e-12);
    assert_eq!(
        summarize(vec![timing.clone(), model("old", 1.0, 0.5, None)], 90.0).worst_share_of_possible,
        None,
        "a report stored before floors"
    );
    assert_eq!(summarize(vec![timing], 0.0).worst_share_of_possible, None);
}

#[test]
fn the_held_out_summary_names_the_model_that_hurts_most_and_keeps_the_order_of_the_variants() {
    let m = wave_machine();
    let reference = default_gains(&m);
    let schedule = raised_kf(&m, reference);
    let h =
        held_out(&m, &reference_means(&m, reference), &schedule, 10.0).expect("a mean per model");
    assert_eq!(
        held_out(&m, &[1.0], &schedule, 10.0),
        None,
        "one REF mean for nine models"
    );
    assert_eq!(
        h.cases[0],
        case(&m, &variants()[0], reference, &schedule, floors_um(&m)[0]),
        "REF given or replayed alike"
    );
    let names: Vec<&str> = variants().iter().map(|v| v.name).collect();
    let got: Vec<&str> = h.cases.iter().map(|c| c.variant.as_str()).collect();
    assert_eq!(got, names);
    let worst = h
        .cases
        .iter()
        .min_by(|a, b| a.improvement_pct.total_cmp(&b.improvement_pct))
        .unwrap();
    assert_eq!(h.worst_variant, worst.variant);
    assert_eq!(h.worst_pct, worst.improvement_pct);
    assert!(h
        .cases
        .iter()
        .all(|c| c.ref_mean_abs_um > 0.0 && c.oga_mean_abs_um > 0.0));
    let mut sorted: Vec<f64> = h.cases.iter().map(|c| c.improvement_pct).collect();
    sorted.sort_by(f64::total_cmp);
    assert_eq!(
        sorted.len() % 2,
        1,
        "an odd count: the median is the middle case"
    );
    assert_eq!(h.median_pct, sorted[sorted.len() / 2]);
    assert_eq!(h.worst_share, h.worst_pct / 10.0);
}

#[test]
fn held_out_replays_split_between_two_tasks_join_to_the_one_process_summary_bit_for_bit() {
    let m = wave_machine();
    let reference = default_gains(&m);
    let schedule = raised_kf(&m, reference);
    let ref_um = reference_means(&m, reference);
    let whole = held_out(&m, &ref_um, &schedule, 10.0).expect("a mean per model");
    let n = variants().len();
    assert!(
        0 < TASK_HELD_OUT_FROM && TASK_HELD_OUT_FROM < n,
        "both tasks replay some"
    );
    let part = held_out_part(&m, &ref_um, &schedule, TASK_HELD_OUT_FROM).expect("a part");
    assert_eq!(part.cases[..], whole.cases[..TASK_HELD_OUT_FROM]);
    let rest = schedule_on_held_out(&m, &schedule, TASK_HELD_OUT_FROM..n);
    assert_eq!(
        join(part.clone(), &rest, &ref_um, 10.0).as_ref(),
        Some(&whole)
    );
    // Parts that leave a model out, or cover one twice, join to nothing.
    let short = schedule_on_held_out(&m, &schedule, TASK_HELD_OUT_FROM + 1..n);
    assert_eq!(join(part.clone(), &short, &ref_um, 10.0), None);
    let overlapping = schedule_on_held_out(&m, &schedule, TASK_HELD_OUT_FROM - 1..n);
    assert_eq!(join(part.clone(), &overlapping, &ref_um, 10.0), None);
    assert_eq!(
        join(part, &rest, &ref_um[1..], 10.0),
        None,
        "a REF mean short"
    );
}

#[test]
fn a_profile_whose_velocity_cycles_the_factor_does_not_divide_still_replays() {
    let mut m = wave_machine();
    // 2 ms / 133.3 µs: 15 velocity cycles per position cycle, which 2 does not divide.
    m.profile.velocity_period_s = 0.002 / 15.0;
    m.profile.validate().expect("a valid profile");
    let gains = default_gains(&m);
    for v in variants() {
        let run = replay(&m, v.form, |_| gains);
        let mean = run.contour_summary(&m.trajectory.cutting).mean_abs_um;
        assert!(mean.is_finite() && mean > 0.0, "{}: {mean}", v.name);
    }
}

#[test]
fn a_current_lag_much_shorter_than_a_velocity_cycle_stays_stable_on_every_model() {
    let mut m = wave_machine();
    m.profile.velocity_period_s = 250e-6;
    m.profile.current_lag_s = 100e-6;
    m.profile.validate().expect("a valid profile");
    let gains = default_gains(&m);
    for v in variants() {
        let run = replay(&m, v.form, |_| gains);
        let mean = run.contour_summary(&m.trajectory.cutting).mean_abs_um;
        assert!(mean.is_finite() && mean < 100.0, "{}: {mean} µm", v.name);
    }
}

#[test]
fn a_drive_at_rest_stays_at_rest_behind_a_quantising_encoder() {
    let profile = MachineProfile::mikron_ucp710();
    let structure = Structure {
        encoder_counts_per_rev: Some(65_536.0),
        ..Structure::SAME_MODEL
    };
    let y = StateSpaceDrive::new(&profile, Axis::Y, structure);
    let mut s = y.at_rest(3.217_301);
    for _ in 0..200 {
        let sample = y.step(&mut s, 3.217_301, profile.axes[Axis::Y].default_gains);
        assert!(
            (sample.position - 3.217_301).abs() < 1e-12,
            "{}",
            sample.position
        );
    }
}
