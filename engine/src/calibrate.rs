//! Calibration before the search (DESIGN §9): stable-admissible KP bounds, admissible ranges, and
//! the best fixed gains `K*` on the paper's grid (0.1 for KP, 0.01 for KF) minimising mean
//! `|ε_C|` over the whole trajectory.
//!
//! Each axis's full-trajectory response is simulated once per grid value and kept; the joint
//! search over axes is coordinate descent — for each tuned axis in turn, every grid value with the
//! other axes fixed — repeated until no axis moves.

use crate::axis::{Axis, PerAxis};
use crate::contour::mean_abs_contour_error;
use crate::drive::Gains;
use crate::kinematics::{fkt, Pose, RotaryTrig};
use crate::profile::FieldError;
use crate::search::options::Case;
use crate::stability::check_ranges;
use crate::trajectory::Machine;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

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
    /// Whole-trajectory simulations (one per axis per grid value).
    pub simulations: usize,
    /// Whole-trajectory contour evaluations.
    pub evaluations: usize,
    /// Mean |ε_C| with `K*`, µm.
    pub mean_abs_um: f64,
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
pub fn gain_grid(kp_range: [f64; 2], kf_range: [f64; 2]) -> Vec<Gains> {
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
) -> Result<Calibration, FieldError> {
    calibrate_gains(machine, tuned, start, Case::Both)
}

/// As [`calibrate`], but only the gains `case` tunes move on their grid; the other gain of each
/// tuned axis stays at `start` (the best fixed KF with the given KP for `kf`, and so on).
pub fn calibrate_gains(
    machine: &Machine,
    tuned: &[Axis],
    start: PerAxis<Gains>,
    case: Case,
) -> Result<Calibration, FieldError> {
    check_ranges(&machine.profile, tuned)?;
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
    let mut current = PerAxis::from_fn(nearest);
    let mut evaluations = 0;
    let mut sweeps = 0;
    let mut best_mean = f64::NAN;
    let mut tuned_sorted = tuned.to_vec();
    tuned_sorted.sort();
    while sweeps < MAX_SWEEPS {
        sweeps += 1;
        let mut moved = false;
        for &axis in &tuned_sorted {
            let scores: Vec<f64> = (0..grids[axis].len())
                .into_par_iter()
                .map_init(Vec::new, |poses, i| {
                    let mut pick = current;
                    pick[axis] = i;
                    let positions = Axis::ALL.map(|a| responses[a][pick[a]].as_slice());
                    mean_abs_um(machine, positions, poses)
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
            best_mean = scores[current[axis]];
        }
        if !moved {
            break;
        }
    }
    if tuned_sorted.is_empty() {
        let positions = Axis::ALL.map(|a| responses[a][current[a]].as_slice());
        best_mean = mean_abs_um(machine, positions, &mut Vec::new());
        evaluations += 1;
    }
    Ok(Calibration {
        gains: PerAxis::from_fn(|a| grids[a][current[a]]),
        method: match case {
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
        },
        sweeps,
        simulations,
        evaluations,
        mean_abs_um: best_mean,
    })
}
