//! Return of the gains to the restart point during non-cutting motion (DESIGN §12).
//!
//! When no sample of the horizon cuts, every candidate costs 0 and the tie-break of Eq. 21 would
//! hold the gains wherever the last cut left them, so they would drift from run to run. Instead
//! each tuned axis moves towards its restart offsets as fast as the constraints allow: the whole
//! way at once when the DESIGN §7 rule admits the jump (always where the drive is at rest), else
//! the largest admissible part of it (halving the remaining distance), else the candidate change
//! that comes closest. Axes are independent (DESIGN §3) and the cost is 0, so each axis is decided
//! alone: a few horizon simulations per axis, no combination scoring.

use super::candidates::{Offsets, Problem};
use super::evaluate::{shifted, Evaluator, Response, SearchState, StepOutcome};
use super::segment::{Boundary, SegmentRun, SegmentSpec};
use crate::axis::{Axis, PerAxis};
use crate::trajectory::Machine;
use serde::{Deserialize, Serialize};

/// Whether any sample `k+1 … k+N` of the horizon cuts.
pub fn horizon_cuts(machine: &Machine, problem: &Problem, k: usize) -> bool {
    let cutting = &machine.trajectory.cutting;
    let end = (k + problem.options.horizon).min(cutting.len() - 1);
    cutting[(k + 1).min(end + 1)..=end].iter().any(|&c| c)
}

/// The return step at `state`: per tuned axis, the admissible change nearest to the restart
/// offsets (see the module documentation).
pub fn return_step(machine: &Machine, problem: &Problem, state: &SearchState) -> StepOutcome {
    let horizon = problem.options.horizon;
    let mut levels = PerAxis::from_fn(|_| [0, 0]);
    let (mut hold, mut probe) = (Response::new(), Response::new());
    for &axis in &problem.tuned {
        let current = state.offsets[axis];
        let target = problem.restart[axis];
        if current == target {
            continue;
        }
        let limits = &problem.limits[axis];
        hold.candidate(machine, problem, axis, state, [0, 0]);
        let admissible = |probe: &mut Response, change: Offsets| {
            probe.candidate(machine, problem, axis, state, change);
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
        .candidates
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
        .candidates
        .levels
        .iter()
        .zip(&problem.candidates.level_sum)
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

/// Whether every axis stands at its restart offsets in `state`.
pub fn at_restart(problem: &Problem, state: &SearchState) -> bool {
    Axis::ALL
        .iter()
        .all(|&a| state.offsets[a] == problem.restart[a])
}

/// The restart offsets of `Restart::Prepass`: the gains at the last cutting sample of the first
/// cutting run, searched from `K*` with `problem` (whose restart is `K*`). `None` when nothing
/// cuts. `on_step` is called after each step.
pub fn prepass(
    machine: &Machine,
    problem: &Problem,
    evaluator: &mut dyn Evaluator,
    on_step: &mut dyn FnMut(),
) -> Option<PerAxis<Offsets>> {
    let cutting = &machine.trajectory.cutting;
    let first = cutting.iter().position(|&c| c)?;
    let last = first + cutting[first..].iter().take_while(|&&c| c).count() - 1;
    let segment = SegmentSpec {
        index: 0,
        start: 0,
        end: last.max(1),
        warmup: 0,
        boundary: Boundary::Start,
    };
    let mut run = SegmentRun::start(machine, problem, segment);
    while run.step(evaluator).is_some() {
        on_step();
    }
    Some(run.checkpoint().state.offsets)
}

/// What the pre-pass of `Restart::Prepass` found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrepassOutcome {
    /// The restart offsets chosen.
    pub restart: PerAxis<Offsets>,
    /// Mean |ε_C| over the cutting samples of the whole trajectory held at the end gains of each
    /// run, µm (the first entry: the first run).
    pub held_mean_abs_um: Vec<f64>,
    /// The run whose end gains are the restart point; 0 when none ended at better fixed gains
    /// than `K*` (REF), which then stays the restart point.
    pub kept_run: usize,
}

/// The pre-pass: `runs` searches of the first cutting run, each from where the previous one
/// ended, stopping early once a run ends where it started. The restart point is the end of the
/// run whose gains, held over the whole trajectory, give the lowest mean |ε_C| — and `K*` unless
/// one beats REF: a restart point worse than `K*` as fixed gains would make every run climb back
/// (measured on `wave --passes 1` with calibrated `K*`: kf 82.3 % instead of 86.4 %).
pub fn prepass_restart(
    machine: &Machine,
    problem: &Problem,
    runs: usize,
    evaluator: &mut dyn Evaluator,
    on_step: &mut dyn FnMut(),
) -> PrepassOutcome {
    let cutting = &machine.trajectory.cutting;
    let held = |offsets: &PerAxis<Offsets>| {
        machine
            .simulate_constant(problem.gains(offsets))
            .contour_summary(cutting)
            .mean_abs_um
    };
    let mut best = (held(&problem.restart), problem.restart, 0);
    let mut outcome = PrepassOutcome {
        restart: problem.restart,
        held_mean_abs_um: Vec::new(),
        kept_run: 0,
    };
    let mut current = problem.clone();
    for run in 1..=runs {
        let Some(end) = prepass(machine, &current, evaluator, on_step) else {
            break;
        };
        let start = current.restart;
        current = current.with_restart(end);
        if current.restart == start {
            break;
        }
        let h = held(&current.restart);
        outcome.held_mean_abs_um.push(h);
        if h < best.0 {
            best = (h, current.restart, run);
        }
    }
    outcome.restart = best.1;
    outcome.kept_run = best.2;
    outcome
}
