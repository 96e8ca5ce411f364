//! Stitching segment schedules, repairing their seams, and verifying the true stitched run
//! (DESIGN §12).
//!
//! Segments start from the `K*` prefix plus a warm-up, so at a seam the next segment's gains and
//! state differ from where the previous segment left the machine. [`repair_seams`] searches on
//! from the true stitched state at each seam, exactly as a single-segment search would, until its
//! gains stand on the segment's own lattice point of the same sample ("merged"); from there it
//! keeps the segment's choices. A segment whose search never meets is searched again in full from
//! the true state, so segmenting never changes the result where the searches disagree. With
//! `reconcile` it never merges: every differing segment is searched again in full.
//! [`verify`] then simulates the stitched schedule and checks the rule on that true run.

use super::candidates::{Offsets, Problem, QUANTITY_NAMES};
use super::evaluate::{Evaluator, SearchState};
use super::segment::{SegmentResult, SegmentRun, SegmentSpec};
use crate::axis::{Axis, PerAxis};
use crate::contour::ErrorSummary;
use crate::drive::Gains;
use crate::trajectory::{Machine, Run};
use serde::{Deserialize, Serialize};

/// A gain schedule: the gains of every axis for every IPO sample (sample 0 holds `K*`; sample
/// `k` the gains of the interval ending at `k`).
pub type Schedule = Vec<PerAxis<Gains>>;

/// Joins segment offsets behind sample 0 (at `K*`), checking that they cover every sample once.
pub fn stitch_offsets(
    samples: usize,
    segments: &[SegmentResult],
) -> Result<Vec<PerAxis<Offsets>>, String> {
    let mut out = Vec::with_capacity(samples);
    out.push(PerAxis::from_fn(|_| [0, 0]));
    let mut ordered: Vec<&SegmentResult> = segments.iter().collect();
    ordered.sort_by_key(|s| s.segment.start);
    for s in ordered {
        if s.segment.start + 1 != out.len() {
            return Err(format!(
                "segment {} starts at step {} but the schedule reaches sample {}",
                s.segment.index,
                s.segment.start,
                out.len() - 1
            ));
        }
        out.extend_from_slice(&s.offsets);
    }
    if out.len() != samples {
        return Err(format!(
            "the segments cover {} of {samples} samples",
            out.len()
        ));
    }
    Ok(out)
}

/// The gain schedule of stitched segments.
pub fn stitch(
    problem: &Problem,
    samples: usize,
    segments: &[SegmentResult],
) -> Result<Schedule, String> {
    Ok(stitch_offsets(samples, segments)?
        .iter()
        .map(|o| problem.gains(o))
        .collect())
}

/// Simulates the next sample with the gains at `state.offsets`.
fn step_all(machine: &Machine, problem: &Problem, state: &mut SearchState) {
    state.k += 1;
    let q = machine.trajectory.setpoints[state.k];
    let gains = problem.gains(&state.offsets);
    for axis in Axis::ALL {
        machine.drives[axis].step(&mut state.drives[axis], q[axis.index()], gains[axis]);
    }
}

/// Advances `state` through the samples `state.k+1 …= until` with the lattice `offsets[k]`.
fn advance(
    machine: &Machine,
    problem: &Problem,
    state: &mut SearchState,
    offsets: &[PerAxis<Offsets>],
    until: usize,
) {
    while state.k < until {
        state.offsets = offsets[state.k + 1];
        step_all(machine, problem, state);
    }
}

/// What the seam repair did at one seam.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeamRepair {
    pub segment: usize,
    pub start: usize,
    /// Largest position difference between the segment's own start and the true run, µm (µrad).
    pub position_gap_um: f64,
    /// Largest gain difference at the seam, in steps of `δ0`.
    pub gain_gap_steps: i32,
    /// Samples searched again from the true state.
    pub steps: usize,
    /// Whether that search met the segment's own gains (else it ran to the segment's end).
    pub merged: bool,
}

/// Repairs every seam in order (see the module documentation); afterwards each segment starts
/// from the true stitched state. With `merge` false (`reconcile`) every differing segment is
/// searched again in full, which makes the result equal to a single-segment search.
pub fn repair_seams(
    machine: &Machine,
    problem: &Problem,
    segments: &mut [SegmentResult],
    evaluator: &mut dyn Evaluator,
    merge: bool,
    on_step: &mut dyn FnMut(),
) -> Vec<SeamRepair> {
    segments.sort_by_key(|s| s.segment.start);
    let mut repairs = Vec::new();
    let Some(first) = segments.first() else {
        return repairs;
    };
    let mut truth = first.start_state;
    for (j, segment) in segments.iter_mut().enumerate() {
        let spec = segment.segment;
        if j > 0 {
            let own = segment.start_state;
            let mut position_gap_um: f64 = 0.0;
            let mut gain_gap_steps = 0;
            for axis in Axis::ALL {
                let d = (own.drives[axis].prev_position - truth.drives[axis].prev_position).abs();
                position_gap_um = position_gap_um.max(d * 1000.0);
                for g in 0..2 {
                    gain_gap_steps =
                        gain_gap_steps.max((own.offsets[axis][g] - truth.offsets[axis][g]).abs());
                }
            }
            let mut steps = 0;
            let mut merged = own == truth;
            if !merged {
                let mut run = SegmentRun::from_state(
                    machine,
                    problem,
                    SegmentSpec { warmup: 0, ..spec },
                    truth,
                );
                let met = search_from_truth(&mut run, segment, merge, evaluator, on_step);
                merged = met;
                let (offsets, log) = if met {
                    let cp = run.checkpoint().clone();
                    steps = cp.state.k - spec.start;
                    let mut offsets = cp.schedule;
                    offsets.extend_from_slice(&segment.offsets[steps..]);
                    let mut log = cp.log;
                    log.extend(segment.log.iter().filter(|o| o.k >= cp.state.k).copied());
                    (offsets, log)
                } else {
                    let done = run.finish();
                    steps = done.offsets.len();
                    (done.offsets, done.log)
                };
                *segment = SegmentResult {
                    segment: spec,
                    offsets,
                    log,
                    start_state: truth,
                };
            }
            repairs.push(SeamRepair {
                segment: spec.index,
                start: spec.start,
                position_gap_um,
                gain_gap_steps,
                steps,
                merged,
            });
        }
        // The true state at the end of this segment: simulate its (repaired) schedule.
        let mut whole = vec![PerAxis::from_fn(|_| [0, 0]); spec.start + 1];
        whole.extend_from_slice(&segment.offsets);
        advance(machine, problem, &mut truth, &whole, spec.end);
    }
    repairs
}

/// Searches `run` (which starts from the true state at `segment`'s seam) freely, step by step;
/// with `merge`, stops as soon as its gains stand on `segment`'s own lattice point of the same
/// sample, and returns whether they met (else the run is done).
fn search_from_truth(
    run: &mut SegmentRun,
    segment: &SegmentResult,
    merge: bool,
    evaluator: &mut dyn Evaluator,
    on_step: &mut dyn FnMut(),
) -> bool {
    let start = segment.segment.start;
    loop {
        let state = &run.checkpoint().state;
        let i = state.k - start;
        let own = if i == 0 {
            segment.start_state.offsets
        } else {
            segment.offsets[i - 1]
        };
        if merge && state.offsets == own {
            return true;
        }
        if run.step(evaluator).is_none() {
            return false;
        }
        on_step();
    }
}

/// A sample of the true run where a quantity exceeds its limit *and* what holding the previous
/// sample's gains from the true state would give there (the rule of DESIGN §7), or a gain
/// outside its range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Violation {
    pub sample: usize,
    pub axis: Axis,
    pub quantity: String,
    pub value: f64,
    pub limit: f64,
    /// The value holding the gains gives.
    pub holding: f64,
}

/// Samples of a run where a quantity exceeds its limit, per quantity name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Exceedances {
    pub velocity: usize,
    pub acceleration: usize,
    pub jerk: usize,
    pub current: usize,
    pub current_change: usize,
}

impl Exceedances {
    fn add(&mut self, q: usize) {
        match q {
            0 => self.velocity += 1,
            1 => self.acceleration += 1,
            2 => self.jerk += 1,
            3 => self.current += 1,
            _ => self.current_change += 1,
        }
    }
}

fn quantities(s: &crate::drive::DriveSample) -> [f64; 5] {
    [
        s.velocity.abs(),
        s.acceleration.abs(),
        s.jerk.abs(),
        s.current.abs(),
        s.current_change.abs(),
    ]
}

/// Checks the rule of the search on the true run of `schedule`: at every sample, every quantity
/// is within its limit or no worse than holding the previous gains from the true state.
pub fn check_constraints(
    machine: &Machine,
    problem: &Problem,
    schedule: &Schedule,
) -> (Vec<Violation>, Exceedances) {
    let mut out = Vec::new();
    let mut exceed = Exceedances::default();
    let mut drives = machine.initial_states();
    for (k, q) in machine.trajectory.setpoints.iter().enumerate().skip(1) {
        for axis in Axis::ALL {
            let lim = &problem.limits[axis];
            let drive = &machine.drives[axis];
            let mut held = drives[axis];
            let hold = quantities(&drive.step(&mut held, q[axis.index()], schedule[k - 1][axis]));
            let got =
                quantities(&drive.step(&mut drives[axis], q[axis.index()], schedule[k][axis]));
            for i in 0..5 {
                if got[i] > lim.quantity[i] {
                    exceed.add(i);
                    if got[i] > hold[i] {
                        out.push(Violation {
                            sample: k,
                            axis,
                            quantity: QUANTITY_NAMES[i].to_string(),
                            value: got[i],
                            limit: lim.quantity[i],
                            holding: hold[i],
                        });
                    }
                }
            }
            if !lim.admits(schedule[k][axis]) {
                out.push(Violation {
                    sample: k,
                    axis,
                    quantity: "gain_range".into(),
                    value: schedule[k][axis].kp,
                    limit: lim.kp_range[1],
                    holding: schedule[k - 1][axis].kp,
                });
            }
        }
    }
    (out, exceed)
}

/// Final metrics of the true stitched run against REF.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verification {
    pub reference: ErrorSummary,
    pub oga: ErrorSummary,
    /// `100·(REF − OGA)/REF` of mean |ε_C|.
    pub improvement_pct: f64,
    pub violations: Vec<Violation>,
    /// Samples over a limit, OGA run (allowed where holding is no better).
    pub oga_exceedances: Exceedances,
    /// Samples over a limit, REF run.
    pub reference_exceedances: Exceedances,
}

/// Simulates the stitched schedule and checks it.
pub fn verify(
    machine: &Machine,
    problem: &Problem,
    schedule: &Schedule,
    reference_run: &Run,
) -> (Run, Verification) {
    let run = machine.simulate(|k| schedule[k]);
    let cutting = &machine.trajectory.cutting;
    let reference = reference_run.contour_summary(cutting);
    let oga = run.contour_summary(cutting);
    let improvement_pct = if reference.mean_abs_um > 0.0 {
        100.0 * (reference.mean_abs_um - oga.mean_abs_um) / reference.mean_abs_um
    } else {
        0.0
    };
    let (violations, oga_exceedances) = check_constraints(machine, problem, schedule);
    let constant = vec![problem.reference; machine.trajectory.len()];
    let (_, reference_exceedances) = check_constraints(machine, problem, &constant);
    (
        run,
        Verification {
            reference,
            oga,
            improvement_pct,
            violations,
            oga_exceedances,
            reference_exceedances,
        },
    )
}
