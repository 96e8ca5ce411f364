//! `K*` (docs/model.md §9): the windowed coarse-to-fine calibration of long parts against the whole
//! grid over the whole trajectory.

mod common;

use oga_engine::axis::{Axis, PerAxis};
use oga_engine::calibrate::{calibrate_with, Method};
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
