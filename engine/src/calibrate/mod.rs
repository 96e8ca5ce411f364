//! Calibration before the search (docs/model.md §9): stable-admissible KP bounds, admissible ranges, and
//! the best fixed gains `K*` on the paper's grid (0.1 for KP, 0.01 for KF) minimising mean
//! `|ε_C|` over the whole trajectory.
//!
//! By default `K*` is searched on representative windows, each axis's grid coarse to fine, and
//! checked on the whole trajectory ([`windowed`], [`Method::Windowed`]). The method below
//! ([`Method::WholeGrid`]) is kept to measure it against.
//!
//! Each axis's full-trajectory response is simulated once per grid value and kept; the joint
//! search over axes is coordinate descent — for each tuned axis in turn, every grid value with the
//! other axes fixed — repeated until no axis moves. Coordinate descent can stop where no single
//! axis can improve but two together could, so a check follows ([`CalibrationCheck`]): with one
//! tuned axis the descent is exhaustive; with two, every combination of their grids is scored
//! when there are at most [`MAX_EXHAUSTIVE`]; otherwise the descent runs again from
//! `starts` seeded random grid points. `K*` is the best point found, and the gap says
//! how far the descent alone was from it.

use crate::axis::Gains;
use crate::axis::{Axis, PerAxis};
use crate::contour::mean_abs_contour_error;
use crate::error::FieldError;
use crate::kinematics::{fkt, Pose, RotaryTrig};
use crate::profile::MachineProfile;
use crate::search::Case;
use crate::stability::check_ranges;
use crate::trajectory::Machine;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

mod windowed;

pub use windowed::{best as best_descent, Descent, Descents, WindowsSummary};

/// Grid step of KP, (m/min)/mm (Table 3).
pub const KP_STEP: f64 = 0.1;
/// Grid step of KF (Table 3).
pub const KF_STEP: f64 = 0.01;
/// Most coordinate-descent sweeps.
const MAX_SWEEPS: usize = 20;

/// The outcome of the calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// `K*` for every axis (tuned axes calibrated, others as given).
    pub gains: PerAxis<Gains>,
    /// How `K*` was found.
    pub method: String,
    /// Coordinate-descent sweeps over the tuned axes.
    pub sweeps: usize,
    /// Axis responses simulated (windowed: over the windows, summed over the descents as each
    /// would alone; whole grid: over the whole trajectory, one per grid value).
    pub simulations: usize,
    /// Contour evaluations (windowed: on the windows; whole grid: on the whole trajectory).
    pub evaluations: usize,
    /// Mean |ε_C| with `K*`, µm.
    pub mean_abs_um: f64,
    /// Whether the descent found the grid's best: an exhaustive search or a multi-start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub check: Option<CalibrationCheck>,
}

/// Values `lo, lo+step, …` up to `hi`, rounded to the grid.
fn grid(range: [f64; 2], step: f64) -> Vec<f64> {
    let n = ((range[1] - range[0]) / step + 1e-9).floor() as usize;
    (0..=n)
        .map(|i| ((range[0] + step * i as f64) / step).round() * step)
        .map(|v| (v * 1e9).round() / 1e9)
        .filter(|v| *v >= range[0] - 1e-9 && *v <= range[1] + 1e-9)
        .collect()
}

/// The KP × KF grid of an axis, KP major.
fn gain_grid(kp_range: [f64; 2], kf_range: [f64; 2]) -> Vec<Gains> {
    let kf = grid(kf_range, KF_STEP);
    grid(kp_range, KP_STEP)
        .into_iter()
        .flat_map(|kp| kf.iter().map(move |&kf| Gains { kp, kf }))
        .collect()
}

/// Positions of one axis over the whole trajectory with constant gains.
fn response(machine: &Machine, axis: Axis, gains: Gains) -> Vec<f64> {
    let drive = &machine.drives[axis];
    let setpoints = &machine.trajectory.setpoints;
    let mut state = drive.at_rest(setpoints[0][axis.index()]);
    let mut out = Vec::with_capacity(setpoints.len());
    out.push(setpoints[0][axis.index()]);
    for q in &setpoints[1..] {
        out.push(drive.step(&mut state, q[axis.index()], gains).position);
    }
    out
}

fn mean_abs_um(machine: &Machine, positions: [&[f64]; 5], poses: &mut Vec<Pose>) -> f64 {
    let table = machine.profile.table_height_mm;
    poses.clear();
    poses.extend((0..positions[0].len()).map(|k| {
        let trig = RotaryTrig::new(positions[3][k], positions[4][k]);
        fkt(
            table,
            [positions[0][k], positions[1][k], positions[2][k]],
            trig,
        )
    }));
    1000.0
        * mean_abs_contour_error(
            &machine.reference,
            &machine.tool,
            machine.window,
            poses,
            &machine.trajectory.cutting,
        )
}

/// Finds `K*` for the `tuned` axes, starting from `start` (which also gives the untuned axes).
/// Refuses a KP range beyond the stability bound.
pub fn calibrate(
    machine: &Machine,
    tuned: &[Axis],
    start: PerAxis<Gains>,
    starts: usize,
) -> Result<Calibration, FieldError> {
    calibrate_gains(machine, tuned, start, Case::Both, starts)
}

/// As [`calibrate`], but only the gains `case` tunes move on their grid; the other gain of each
/// tuned axis stays at `start` (the best fixed KF with the given KP for `kf`, and so on).
/// `starts`: further starts of the multi-start check ([`CalibrationCheck`]); 0 = no check.
pub fn calibrate_gains(
    machine: &Machine,
    tuned: &[Axis],
    start: PerAxis<Gains>,
    case: Case,
    starts: usize,
) -> Result<Calibration, FieldError> {
    calibrate_with(machine, tuned, start, case, starts, Method::Windowed)
}

/// Descent `index` of the windowed calibration of `tuned` (0: from `start`; 1 ..= starts: the
/// check's seeded starts), one `calibrate` task: [`join_descents`] makes `K*` of them.
pub fn calibration_descent(
    machine: &Machine,
    tuned: &[Axis],
    start: PerAxis<Gains>,
    case: Case,
    index: usize,
) -> Result<Descent, FieldError> {
    Ok(calibration(machine, tuned, start, case)?.descent(machine, index))
}

/// The descents `indices` of the windowed calibration of `tuned`, in one process: the same
/// descents as [`calibration_descent`] gives one by one, cheaper, as they share the windows and
/// the responses simulated on them.
pub fn calibration_descents(
    machine: &Machine,
    tuned: &[Axis],
    start: PerAxis<Gains>,
    case: Case,
    indices: impl IntoIterator<Item = usize>,
) -> Result<Vec<Descent>, FieldError> {
    let calibration = calibration(machine, tuned, start, case)?;
    Ok(indices
        .into_iter()
        .map(|i| calibration.descent(machine, i))
        .collect())
}

/// The windowed calibration of `tuned` on `machine`, ready for its descents, which share its
/// responses ([`Descents`]). Refuses a KP range beyond the stability bound.
pub fn calibration(
    machine: &Machine,
    tuned: &[Axis],
    start: PerAxis<Gains>,
    case: Case,
) -> Result<Descents, FieldError> {
    check_ranges(&machine.profile, tuned)?;
    let mut tuned = tuned.to_vec();
    tuned.sort();
    tuned.dedup();
    Ok(Descents::new(machine, &tuned, start, case))
}

/// `K*` from every descent of one windowed calibration, in start order (0, 1, …), checked on the
/// whole trajectory. Refuses descents that are not one calibration's: a missing or repeated
/// start, or another set of axes or windows than the first's.
pub fn join_descents(machine: &Machine, descents: &[Descent]) -> Result<Calibration, FieldError> {
    let Some(first) = descents.first() else {
        return Err(FieldError::new("calibration", "has no descent"));
    };
    for (k, d) in descents.iter().enumerate() {
        let field = |name: &str| format!("calibration[{k}].{name}");
        if d.start != k {
            return Err(FieldError::new(
                field("start"),
                format!(
                    "is {}, the descent in place {k} starts from start {k}",
                    d.start
                ),
            ));
        }
        if d.axes != first.axes {
            return Err(FieldError::new(
                field("axes"),
                "differ from the first descent's",
            ));
        }
        if d.windows != first.windows || d.windows.trajectory_samples != machine.trajectory.len() {
            return Err(FieldError::new(
                field("windows"),
                "are not the windows of this trajectory the first descent scored",
            ));
        }
    }
    Ok(windowed::join(machine, descents))
}

/// What a descent delivered from outside must be, whatever it claims to have found: every
/// axis's gains finite, inside the profile's ranges and on the grid (KP step [`KP_STEP`], KF
/// step [`KF_STEP`]), the calibrated axes sorted without repeats, and finite, non-negative means
/// over windows that fit the trajectory. Errors name the field under `result`.
pub fn check_descent(profile: &MachineProfile, d: &Descent) -> Result<(), FieldError> {
    if d.axes.windows(2).any(|w| w[0] >= w[1]) {
        return Err(FieldError::new(
            "result.axes",
            "must be sorted, each axis once",
        ));
    }
    for (axis, g) in d.gains.iter() {
        let p = &profile.axes[axis];
        for (name, value, range, step) in [
            ("kp", g.kp, p.kp_range, KP_STEP),
            ("kf", g.kf, p.kf_range, KF_STEP),
        ] {
            let field = format!("result.gains.{}.{name}", axis.name());
            if !value.is_finite() || value < range[0] - 1e-9 || value > range[1] + 1e-9 {
                return Err(FieldError::new(
                    field,
                    format!("must lie in the profile's range {range:?}, got {value}"),
                ));
            }
            let on_grid = (value / step - (value / step).round()).abs() < 1e-6;
            if d.axes.contains(&axis) && !on_grid {
                return Err(FieldError::new(
                    field,
                    format!("must lie on the calibration grid (step {step}), got {value}"),
                ));
            }
        }
    }
    for (name, value) in [
        ("windows_mean_abs_um", d.windows_mean_abs_um),
        ("windows.start_mean_abs_um", d.windows.start_mean_abs_um),
    ] {
        if !value.is_finite() || value < 0.0 {
            return Err(FieldError::new(
                format!("result.{name}"),
                format!("must be a finite mean, got {value}"),
            ));
        }
    }
    if d.windows.samples > d.windows.trajectory_samples
        || d.windows.count * windowed::WINDOW_SAMPLES < d.windows.samples
    {
        return Err(FieldError::new(
            "result.windows",
            "hold more samples than the trajectory or their windows",
        ));
    }
    Ok(())
}

/// How `K*` is searched.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Every grid value of every axis over the whole trajectory, each coordinate-descent sweep
    /// scanning an axis's whole grid (docs/model.md §9 as first built). Kept to measure the other
    /// against: its descent stops in local optima (on `wave --passes 1` at 2.297 µm, where fixed
    /// gains of 0.853 µm exist), and its cost grows with samples × grid values.
    WholeGrid,
    /// Representative windows, each axis's grid coarse to fine, `K*` checked on the whole
    /// ([`windowed`]): the default.
    Windowed,
}

/// [`calibrate_gains`] by the given method (a benchmark compares the two on one part).
pub fn calibrate_with(
    machine: &Machine,
    tuned: &[Axis],
    start: PerAxis<Gains>,
    case: Case,
    starts: usize,
    method: Method,
) -> Result<Calibration, FieldError> {
    check_ranges(&machine.profile, tuned)?;
    if method == Method::Windowed {
        let descents = calibration_descents(machine, tuned, start, case, 0..=starts)?;
        return join_descents(machine, &descents);
    }
    let grids: PerAxis<Vec<Gains>> = PerAxis::from_fn(|a| {
        let p = &machine.profile.axes[a];
        let s = start[a];
        match case {
            _ if !tuned.contains(&a) => vec![s],
            Case::Both => gain_grid(p.kp_range, p.kf_range),
            Case::Kp => grid(p.kp_range, KP_STEP)
                .into_iter()
                .map(|kp| Gains { kp, kf: s.kf })
                .collect(),
            Case::Kf => grid(p.kf_range, KF_STEP)
                .into_iter()
                .map(|kf| Gains { kp: s.kp, kf })
                .collect(),
        }
    });
    // Every axis response on its grid, computed once and reused by every sweep.
    let responses: PerAxis<Vec<Vec<f64>>> = PerAxis::from_fn(|a| {
        grids[a]
            .par_iter()
            .map(|&g| response(machine, a, g))
            .collect()
    });
    let simulations = Axis::ALL.iter().map(|&a| grids[a].len()).sum();
    let evaluate = |pick: &PerAxis<usize>, poses: &mut Vec<Pose>| {
        let positions = Axis::ALL.map(|a| responses[a][pick[a]].as_slice());
        mean_abs_um(machine, positions, poses)
    };
    // Start on the grid point nearest `start`.
    let nearest = |a: Axis| {
        let g = start[a];
        (0..grids[a].len())
            .min_by(|&i, &j| {
                let d = |x: Gains| (x.kp - g.kp).abs() / KP_STEP + (x.kf - g.kf).abs() / KF_STEP;
                d(grids[a][i]).total_cmp(&d(grids[a][j]))
            })
            .expect("grids are not empty")
    };
    let mut tuned_sorted = tuned.to_vec();
    tuned_sorted.sort();
    tuned_sorted.dedup();
    let lengths = PerAxis::from_fn(|a| grids[a].len());
    let descent = descend(
        &evaluate,
        &tuned_sorted,
        PerAxis::from_fn(nearest),
        &lengths,
    );
    let check = (starts > 0).then(|| check(&evaluate, &tuned_sorted, &lengths, &descent, starts));
    let best = check
        .as_ref()
        .and_then(|c| c.best.as_ref())
        .unwrap_or(&descent);
    let current = best.pick;
    Ok(Calibration {
        gains: PerAxis::from_fn(|a| grids[a][current[a]]),
        method: format!(
            "{}; checked: {}",
            method_of(case),
            check
                .as_ref()
                .map_or("no (calibration_starts 0)", |c| c.report.method.as_str())
        ),
        sweeps: descent.sweeps,
        simulations,
        evaluations: descent.evaluations + check.as_ref().map_or(0, |c| c.report.evaluations),
        mean_abs_um: best.mean,
        check: check.map(|c| c.report),
    })
}

fn method_of(case: Case) -> String {
    match case {
            Case::Both => format!(
                "grid KP step {KP_STEP}, KF step {KF_STEP} over the admissible ranges; coordinate descent over the \
                 tuned axes (each axis's whole KP×KF grid with the others fixed) until no axis moves"
            ),
            Case::Kp => format!(
                "grid KP step {KP_STEP} over the admissible range, KF as given; coordinate descent over the \
                 tuned axes until no axis moves"
            ),
            Case::Kf => format!(
                "grid KF step {KF_STEP} over the admissible range, KP as given; coordinate descent over the \
                 tuned axes until no axis moves"
            ),
    }
}

/// A grid point of every axis and its mean |ε_C|, µm.
#[derive(Clone, Copy)]
struct GridBest {
    pick: PerAxis<usize>,
    mean: f64,
    sweeps: usize,
    evaluations: usize,
}

type Evaluate<'a> = dyn Fn(&PerAxis<usize>, &mut Vec<Pose>) -> f64 + Sync + 'a;

/// Coordinate descent from `from`: for each tuned axis in turn, every grid value with the others
/// fixed, until no axis moves (at most [`MAX_SWEEPS`]).
fn descend(
    evaluate: &Evaluate,
    tuned: &[Axis],
    from: PerAxis<usize>,
    lengths: &PerAxis<usize>,
) -> GridBest {
    let mut current = from;
    let mut evaluations = 0;
    let mut sweeps = 0;
    let mut mean = f64::NAN;
    while sweeps < MAX_SWEEPS {
        sweeps += 1;
        let mut moved = false;
        for &axis in tuned {
            let scores: Vec<f64> = (0..lengths[axis])
                .into_par_iter()
                .map_init(Vec::new, |poses, i| {
                    let mut pick = current;
                    pick[axis] = i;
                    evaluate(&pick, poses)
                })
                .collect();
            evaluations += scores.len();
            // Lowest mean; ties keep the earlier grid value (deterministic).
            let best = (0..scores.len())
                .min_by(|&i, &j| scores[i].total_cmp(&scores[j]).then(i.cmp(&j)))
                .expect("grid is not empty");
            if scores[best] < scores[current[axis]] {
                current[axis] = best;
                moved = true;
            }
            mean = scores[current[axis]];
        }
        if !moved {
            break;
        }
    }
    if tuned.is_empty() {
        mean = evaluate(&current, &mut Vec::new());
        evaluations += 1;
    }
    GridBest {
        pick: current,
        mean,
        sweeps,
        evaluations,
    }
}

/// Largest product of two tuned axes' grids that the check searches exhaustively.
pub const MAX_EXHAUSTIVE: usize = 50_000;

/// Whether coordinate descent found the grid's best fixed gains (issue 12 item 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationCheck {
    /// `exhaustive` (every grid point: one tuned axis, where one descent sweep is exhaustive,
    /// or two whose grids multiply to at most [`MAX_EXHAUSTIVE`]) or `multi-start` (the descent
    /// again from `starts` seeded random grid points).
    pub method: String,
    /// Contour evaluations of the check.
    pub evaluations: usize,
    /// Mean |ε_C| where the descent from the start stopped, µm.
    pub descent_mean_abs_um: f64,
    /// The best the check found (`K*` is that point), µm.
    pub best_mean_abs_um: f64,
    /// `descent − best`, µm: 0 when the descent found the best the check knows; > 0 says the
    /// descent stopped in a local optimum and `K*` was moved.
    pub gap_um: f64,
}

struct Checked {
    report: CalibrationCheck,
    /// A better point than the descent's, if the check found one.
    best: Option<GridBest>,
}

fn check(
    evaluate: &Evaluate,
    tuned: &[Axis],
    lengths: &PerAxis<usize>,
    descent: &GridBest,
    starts: usize,
) -> Checked {
    let report = |method: &str, evaluations, best: f64| CalibrationCheck {
        method: method.to_string(),
        evaluations,
        descent_mean_abs_um: descent.mean,
        best_mean_abs_um: best.min(descent.mean),
        gap_um: (descent.mean - best).max(0.0),
    };
    match tuned {
        [] | [_] => Checked {
            report: report("exhaustive", 0, descent.mean),
            best: None,
        },
        &[a, b] if lengths[a] * lengths[b] <= MAX_EXHAUSTIVE => {
            let n = lengths[a] * lengths[b];
            let pick_of = |index: usize| {
                let mut pick = descent.pick;
                pick[a] = index / lengths[b];
                pick[b] = index % lengths[b];
                pick
            };
            let (index, mean) = (0..n)
                .into_par_iter()
                .map_init(Vec::new, |poses, index| {
                    (index, evaluate(&pick_of(index), poses))
                })
                .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)))
                .expect("grids are not empty");
            let pick = pick_of(index);
            Checked {
                report: report("exhaustive", n, mean),
                best: (mean < descent.mean).then_some(GridBest {
                    pick,
                    mean,
                    ..*descent
                }),
            }
        }
        _ => {
            let mut seed = 0x0CA1_1B4A_7E00_0001_u64;
            let mut evaluations = 0;
            let mut best: Option<GridBest> = None;
            for _ in 0..starts {
                let mut from = descent.pick;
                for &axis in tuned {
                    let u = crate::robustness::uniform(&mut seed);
                    from[axis] = ((u * lengths[axis] as f64) as usize).min(lengths[axis] - 1);
                }
                let found = descend(evaluate, tuned, from, lengths);
                evaluations += found.evaluations;
                if found.mean < best.map_or(descent.mean, |b| b.mean) {
                    best = Some(GridBest {
                        sweeps: descent.sweeps,
                        evaluations: descent.evaluations,
                        ..found
                    });
                }
            }
            Checked {
                report: report(
                    &format!("multi-start ({starts} seeded starts)"),
                    evaluations,
                    best.map_or(descent.mean, |b| b.mean),
                ),
                best,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two basins over the grid indices of the tuned axes: a shallow one at index 2 of every
    /// axis, where no single axis can improve, and the best at index 8 of every axis.
    fn two_basins(
        tuned: &'static [Axis],
    ) -> impl Fn(&PerAxis<usize>, &mut Vec<Pose>) -> f64 + Sync {
        move |pick, _| {
            let distance = |centre: usize| {
                tuned
                    .iter()
                    .map(|&a| pick[a].abs_diff(centre) as f64)
                    .sum::<f64>()
            };
            (1.0 + distance(2)).min(0.5 * distance(8))
        }
    }

    fn at(tuned: &[Axis], index: usize) -> PerAxis<usize> {
        PerAxis::from_fn(|a| if tuned.contains(&a) { index } else { 0 })
    }

    #[test]
    fn the_exhaustive_check_of_two_axes_finds_the_optimum_the_descent_misses() {
        const TUNED: &[Axis] = &[Axis::Y, Axis::Z];
        let evaluate = two_basins(TUNED);
        let lengths = PerAxis::from_fn(|_| 11);
        let descent = descend(&evaluate, TUNED, at(TUNED, 2), &lengths);
        assert_eq!((descent.pick, descent.mean), (at(TUNED, 2), 1.0));
        let checked = check(&evaluate, TUNED, &lengths, &descent, 2);
        assert_eq!(checked.report.method, "exhaustive");
        assert_eq!(checked.report.evaluations, 121);
        assert_eq!(checked.report.gap_um, 1.0);
        assert_eq!(checked.best.map(|b| b.pick), Some(at(TUNED, 8)));
    }

    #[test]
    fn the_multi_start_check_of_three_axes_finds_the_optimum_the_descent_misses() {
        const TUNED: &[Axis] = &[Axis::Y, Axis::Z, Axis::A];
        let evaluate = two_basins(TUNED);
        let lengths = PerAxis::from_fn(|_| 11);
        let descent = descend(&evaluate, TUNED, at(TUNED, 2), &lengths);
        assert_eq!(descent.mean, 1.0);
        let checked = check(&evaluate, TUNED, &lengths, &descent, 2);
        assert!(checked.report.method.starts_with("multi-start"));
        assert_eq!(checked.report.gap_um, 1.0);
        assert_eq!(checked.report.best_mean_abs_um, 0.0);
        assert_eq!(checked.best.map(|b| b.pick), Some(at(TUNED, 8)));
    }

    #[test]
    fn one_axis_is_exhaustive_by_construction_and_a_found_optimum_has_no_gap() {
        const TUNED: &[Axis] = &[Axis::Y];
        let evaluate = two_basins(TUNED);
        let lengths = PerAxis::from_fn(|_| 11);
        let descent = descend(&evaluate, TUNED, at(TUNED, 2), &lengths);
        assert_eq!((descent.pick, descent.mean), (at(TUNED, 8), 0.0));
        let checked = check(&evaluate, TUNED, &lengths, &descent, 2);
        assert_eq!(checked.report.method, "exhaustive");
        assert_eq!(checked.report.gap_um, 0.0);
        assert!(checked.best.is_none());
    }
}
