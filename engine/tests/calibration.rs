//! `K*` (docs/model.md §9): the windowed coarse-to-fine calibration of long parts against the whole
//! grid over the whole trajectory.

mod common;

use oga_engine::axis::{Axis, PerAxis};
use oga_engine::calibrate::{
    best_descent, calibrate_with, calibration, calibration_descent, check_descent, join_descents,
    Descent, Method,
};
use oga_engine::search::Case;
use oga_engine::trajectory::Machine;
use oga_engine::wave::WaveOptions;

fn wave_machine() -> Machine {
    common::wave_machine(&WaveOptions::default())
}

#[test]
fn the_windowed_calibration_finds_fixed_gains_as_good_as_the_whole_grid_for_a_tenth_of_the_work() {
    let m = wave_machine();
    let tuned = [Axis::Y, Axis::Z, Axis::A];
    let start: PerAxis<_> = m.profile.axes.map(|_, p| p.default_gains);
    let whole = calibrate_with(&m, &tuned, start, Case::Both, 2, Method::WholeGrid).unwrap();
    let windowed = calibrate_with(&m, &tuned, start, Case::Both, 2, Method::Windowed).unwrap();
    // Its figure is the whole trajectory's, not the windows'.
    let check = m
        .simulate_constant(windowed.gains)
        .contour_summary(&m.trajectory.cutting)
        .mean_abs_um;
    assert_eq!(windowed.mean_abs_um, check);
    assert!(
        windowed.mean_abs_um <= whole.mean_abs_um,
        "windowed {} µm, whole grid {} µm",
        windowed.mean_abs_um,
        whole.mean_abs_um
    );
    assert!(
        10 * windowed.evaluations < whole.evaluations,
        "{} evaluations against {}",
        windowed.evaluations,
        whole.evaluations
    );
    // Only the tuned axes move, on the grid.
    for axis in Axis::ALL {
        let g = windowed.gains[axis];
        if tuned.contains(&axis) {
            assert!(((g.kp * 10.0).round() - g.kp * 10.0).abs() < 1e-9, "{g:?}");
            assert!(
                ((g.kf * 100.0).round() - g.kf * 100.0).abs() < 1e-9,
                "{g:?}"
            );
        } else {
            assert_eq!(g, start[axis]);
        }
    }
}

#[test]
fn a_calibration_of_one_gain_keeps_the_other_as_given() {
    let m = wave_machine();
    let start: PerAxis<_> = m.profile.axes.map(|_, p| p.default_gains);
    let kf = calibrate_with(&m, &[Axis::Y], start, Case::Kf, 0, Method::Windowed).unwrap();
    assert_eq!(kf.gains.y.kp, start.y.kp);
    let kp = calibrate_with(&m, &[Axis::Y], start, Case::Kp, 0, Method::Windowed).unwrap();
    assert_eq!(kp.gains.y.kf, start.y.kf);
    assert!(kf.check.is_none());
}

#[test]
fn descents_computed_apart_and_in_any_order_join_into_the_calibration_of_one_process() {
    let m = wave_machine();
    let tuned = [Axis::Y, Axis::Z, Axis::A];
    let start: PerAxis<_> = m.profile.axes.map(|_, p| p.default_gains);
    let whole = calibrate_with(&m, &tuned, start, Case::Both, 2, Method::Windowed).unwrap();
    // As three calibrate tasks would run them: the last first, each on its own.
    let mut descents: Vec<_> = [2, 0, 1]
        .into_iter()
        .map(|i| calibration_descent(&m, &tuned, start, Case::Both, i).unwrap())
        .collect();
    descents.sort_by_key(|d| d.start);
    let joined = join_descents(&m, &descents).unwrap();
    assert_eq!(joined, whole);
    // K* and the work of the one-process calibration before it was split into descents
    // (docs/design/long-parts.md: Y 3.3/0.85, Z 2.2/0.90, A 2.2/0.90, 12 092 evaluations).
    let g = |kp, kf| oga_engine::axis::Gains { kp, kf };
    assert_eq!(
        [joined.gains.y, joined.gains.z, joined.gains.a],
        [g(3.3, 0.85), g(2.2, 0.9), g(2.2, 0.9)]
    );
    assert_eq!(joined.evaluations, 12_092);
    assert_eq!(
        joined.evaluations,
        descents.iter().map(|d| d.evaluations).sum::<usize>()
    );
    // K* is the first of the lowest on the windows, and the check's figures are the others'.
    let best = best_descent(&descents).unwrap();
    assert_eq!(joined.gains, best.gains);
    assert!(descents
        .iter()
        .all(|d| d.windows_mean_abs_um >= best.windows_mean_abs_um));
    let check = joined.check.unwrap();
    assert_eq!(check.descent_mean_abs_um, descents[0].windows_mean_abs_um);
    // The seeded starts are other points of the grid than the starting gains.
    assert!(descents[1..]
        .iter()
        .all(|d| d.evaluations > 0 && d.windows == descents[0].windows));
    for d in &descents {
        check_descent(&m.profile, d).unwrap();
    }
}

#[test]
fn descents_sharing_one_calibrations_responses_end_as_alone_and_simulate_each_response_once() {
    let m = wave_machine();
    let tuned = [Axis::Y, Axis::Z, Axis::A];
    let start: PerAxis<_> = m.profile.axes.map(|_, p| p.default_gains);
    let alone: Vec<_> = (0..3)
        .map(|i| calibration_descent(&m, &tuned, start, Case::Both, i).unwrap())
        .collect();
    // As one worker runs the calibrate tasks it is given, in the order they come.
    let shared = calibration(&m, &tuned, start, Case::Both).unwrap();
    assert_eq!(shared.simulated(), 0);
    let mut made = Vec::new();
    for i in [2, 0, 1] {
        let before = shared.simulated();
        let d = shared.descent(&m, i);
        assert_eq!(d, alone[i], "descent {i}");
        made.push(shared.simulated() - before);
    }
    // The first simulates all it scores on; the later ones find the coarse grids kept.
    assert_eq!(made[0], alone[2].simulations);
    for (k, i) in [(1, 0), (2, 1)] {
        assert!(
            made[k] < alone[i].simulations,
            "descent {i} simulated {} of {}",
            made[k],
            alone[i].simulations
        );
    }
    let sum: usize = alone.iter().map(|d| d.simulations).sum();
    assert!(
        shared.simulated() < sum,
        "{} shared, {sum} alone",
        shared.simulated()
    );
}

#[test]
fn descents_that_are_not_one_calibration_are_refused_naming_the_place() {
    let m = wave_machine();
    let tuned = [Axis::Y];
    let start: PerAxis<_> = m.profile.axes.map(|_, p| p.default_gains);
    let d0 = calibration_descent(&m, &tuned, start, Case::Both, 0).unwrap();
    let d1 = calibration_descent(&m, &tuned, start, Case::Both, 1).unwrap();
    let field = |descents: &[Descent]| join_descents(&m, descents).unwrap_err().field;
    assert_eq!(field(&[]), "calibration");
    assert_eq!(field(&[d1.clone(), d0.clone()]), "calibration[0].start");
    let other_axes = Descent {
        axes: vec![Axis::Z],
        ..d1.clone()
    };
    assert_eq!(field(&[d0.clone(), other_axes]), "calibration[1].axes");
    // A descent from outside: gains off the profile's range or off the grid are refused.
    let mut far = d0.clone();
    far.gains[Axis::Y].kp = 1e6;
    assert_eq!(
        check_descent(&m.profile, &far).unwrap_err().field,
        "result.gains.y.kp"
    );
    let mut between = d0;
    between.gains[Axis::Y].kf += 0.005;
    assert_eq!(
        check_descent(&m.profile, &between).unwrap_err().field,
        "result.gains.y.kf"
    );
}
