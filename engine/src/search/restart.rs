//! Return of the gains to the restart point during non-cutting motion (docs/model.md §12).
//!
//! When no sample of the horizon cuts, every candidate costs 0 and the tie-break of Eq. 21 would
//! hold the gains wherever the last cut left them, so they would drift from run to run. Instead
//! each tuned axis moves towards its restart offsets as fast as the constraints allow: the whole
//! way at once when the docs/model.md §7 rule admits the jump (always where the drive is at rest), else
//! the largest admissible part of it (halving the remaining distance), else the candidate change
//! that comes closest. Axes are independent (docs/model.md §3) and the cost is 0, so each axis is decided
//! alone: a few horizon simulations per axis, no combination scoring.

use super::candidates::{Offsets, Problem};
use super::evaluate::{shifted, Response, SearchState, StepOutcome};
use crate::axis::PerAxis;
use crate::trajectory::Machine;

/// Whether any sample `k+1 … k+N` of the horizon cuts.
pub fn horizon_cuts(machine: &Machine, problem: &Problem, k: usize) -> bool {
    let cutting = &machine.trajectory.cutting;
    let end = (k + problem.options().horizon).min(cutting.len() - 1);
    cutting[(k + 1).min(end + 1)..=end].iter().any(|&c| c)
}

/// The return step at `state`: per tuned axis, the admissible change nearest to the restart
/// offsets (see the module documentation).
pub fn return_step(machine: &Machine, problem: &Problem, state: &SearchState) -> StepOutcome {
    step_towards(machine, problem, state, problem.restart())
}

/// Per tuned axis, the admissible change nearest to `target` (lattice offsets from `K*`), as
/// the return step moves towards the restart point (see the module documentation).
pub fn step_towards(
    machine: &Machine,
    problem: &Problem,
    state: &SearchState,
    target: PerAxis<Offsets>,
) -> StepOutcome {
    let horizon = problem.options().horizon;
    let mut levels = PerAxis::from_fn(|_| [0, 0]);
    let (mut hold, mut probe) = (Response::new(), Response::new());
    for &axis in problem.tuned() {
        let (current, target) = (state.offsets[axis], target[axis]);
        if current == target {
            continue;
        }
        let limits = &problem.limits()[axis];
        hold.candidate(machine, &machine.drives[axis], problem, axis, state, [0, 0]);
        let admissible = |probe: &mut Response, change: Offsets| {
            probe.candidate(machine, &machine.drives[axis], problem, axis, state, change);
            probe.check_against(&hold, limits, horizon);
            probe.feasible
        };
        levels[axis] = jump_or_ramp(current, target, problem, |c| admissible(&mut probe, c));
    }
    StepOutcome {
        k: state.k,
        levels,
        cost: 0.0,
        hold_cost: 0.0,
        scored: 0,
        discarded: 0,
        returning: true,
    }
}

/// The change of one axis: the whole remaining distance, else halves of it down to the candidate
/// levels' size, else the admissible candidate change that ends nearest the target (ties: smaller
/// `Σ|level|`, then candidate order). Holding is always admissible, so this always answers.
fn jump_or_ramp(
    current: Offsets,
    target: Offsets,
    problem: &Problem,
    mut admissible: impl FnMut(Offsets) -> bool,
) -> Offsets {
    let gap = [target[0] - current[0], target[1] - current[1]];
    let largest_level = problem
        .candidates()
        .levels
        .iter()
        .map(|l| l[0].abs().max(l[1].abs()))
        .max()
        .unwrap_or(0);
    let mut change = gap;
    while change[0].abs().max(change[1].abs()) > largest_level {
        if admissible(change) {
            return change;
        }
        change = [change[0] / 2, change[1] / 2];
    }
    let distance = |c: Offsets| {
        let at = shifted(current, c);
        (at[0] - target[0]).unsigned_abs() + (at[1] - target[1]).unsigned_abs()
    };
    let mut best: Option<(u32, u32, Offsets)> = None;
    for (&c, &sum) in problem
        .candidates()
        .levels
        .iter()
        .zip(&problem.candidates().level_sum)
    {
        let key = (distance(c), sum);
        if best.is_some_and(|(d, s, _)| (d, s) <= key) {
            continue;
        }
        if c == [0, 0] || admissible(c) {
            best = Some((key.0, key.1, c));
        }
    }
    best.map_or([0, 0], |(_, _, c)| c)
}
