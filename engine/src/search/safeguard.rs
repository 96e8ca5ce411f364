//! The safeguard of a searched piece (docs/model.md §12): never worse than `K*` on a whole piece.
//!
//! The receding-horizon search is greedy. On a long five-axis run it can let the axes lag apart
//! while the contact point stays on the path (contour error does not see lag along it), until a
//! change of feed turns the lag into contour error of micrometres (docs/design/long-parts.md):
//! the piece then ends worse than the fixed gains it was meant to improve on.
//!
//! A *whole piece* starts from the restart prefix (the first segment, or one after an
//! independent or anchored boundary) and either ends the trajectory or ends with the gains back
//! at the restart point before an independent or anchored boundary. Any schedule of it that does
//! the same is interchangeable with the search's, as a portfolio member's is
//! ([`super::portfolio`]). The segment task therefore also runs the piece *holding `K*`*: wherever
//! the search would search, the gains move to `K*` as fast as the rule of docs/model.md §7 admits
//! (the return step's rule, towards `K*` instead of the restart point); wherever the search
//! returns (non-cutting motion, the anchor steps before an anchored seam) they return to the
//! restart point. It keeps the schedule with the lower mean |ε_C| on the piece's cutting samples
//! ([`piece_error_um`], the portfolio's measure computed on the piece alone), the search on a
//! tie. A segment after an inner seam is not whole (its start is the warm-up's, repaired by the
//! hand-over), so it is not safeguarded.

use super::candidates::Problem;
use super::evaluate::{Evaluator, SearchState, StepOutcome};
use super::portfolio::with_member_error;
use super::restart::step_towards;
use super::segment::{independent_boundaries, Boundary, SegmentResult, SegmentRun, SegmentSpec};
use crate::axis::{Axis, PerAxis};
use crate::contour::{contour_error_at, ErrorSummary};
use crate::kinematics::fkt_joints;
use crate::trajectory::{Machine, Trajectory};
use serde::{Deserialize, Serialize};

/// What the safeguard of a whole piece measured and kept.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Safeguard {
    /// Mean |ε_C| of the search over the piece's cutting samples, µm.
    pub searched_um: f64,
    /// The same with `K*` held, µm.
    pub holding_reference_um: f64,
    /// Whether the piece keeps `K*` held: the search lost on it.
    pub fell_back: bool,
}

impl Safeguard {
    /// The decision its two measures make: `K*` held where it is strictly lower.
    pub fn decides_fallback(searched_um: f64, holding_reference_um: f64) -> bool {
        holding_reference_um < searched_um
    }
}

/// Whether `segment` is a whole piece of the plan of `trajectory` (module docs).
pub fn is_whole_piece(trajectory: &Trajectory, problem: &Problem, segment: &SegmentSpec) -> bool {
    if segment.boundary == Boundary::Inner || !problem.returns() {
        return false;
    }
    segment.anchor > 0
        || segment.end + 1 == trajectory.len()
        || independent_boundaries(trajectory, problem.options()).contains(&segment.end)
}

/// Whether a segment task's result for `segment` carries a [`Safeguard`]: a whole piece with a
/// cutting sample (false for a segment that does not fit the trajectory).
pub fn is_safeguarded(trajectory: &Trajectory, problem: &Problem, segment: &SegmentSpec) -> bool {
    let cuts = trajectory
        .cutting
        .get(segment.start + 1..=segment.end)
        .is_some_and(|c| c.iter().any(|&c| c));
    cuts && is_whole_piece(trajectory, problem, segment)
}

/// The evaluator of the piece holding `K*`: every searched step moves the gains towards `K*`
/// (also the hand-over's, where it searches a piece that keeps `K*` held again from the true
/// state).
pub(super) struct TowardsReference;

impl Evaluator for TowardsReference {
    fn evaluate(
        &mut self,
        machine: &Machine,
        problem: &Problem,
        state: &SearchState,
    ) -> StepOutcome {
        step_towards(machine, problem, state, PerAxis::from_fn(|_| [0, 0]))
    }
}

/// The piece of `start` (its segment with the search's start state) with `K*` held wherever
/// the search would search (module docs), with `problem`'s rule and candidate sizes.
pub fn holding_reference(
    machine: &Machine,
    problem: &Problem,
    start: &SegmentResult,
) -> SegmentResult {
    SegmentRun::from_state(machine, problem, start.segment, start.start_state)
        .run_to_end(&mut TowardsReference)
}

/// Mean |ε_C| (µm) over the cutting samples `start+1 …= end` of a whole piece with its gains:
/// bit for bit [`super::segment_error_um`] (the whole trajectory, the restart gains around the
/// piece), computed on the piece alone. Before a whole piece the drives follow the restart
/// prefix, so the piece is simulated from its start state, and one sample after it with the
/// restart gains gives its last contact point its neighbour; the cost is the piece's, not the
/// trajectory's.
pub fn piece_error_um(machine: &Machine, problem: &Problem, result: &SegmentResult) -> f64 {
    let s = result.segment;
    let last = (s.end + 1).min(machine.trajectory.len() - 1);
    let restart = problem.gains(&problem.restart());
    let table_height = machine.profile.table_height_mm;
    let mut drives = result.start_state.drives;
    let mut poses = Vec::with_capacity(last - s.start + 1);
    poses.push(fkt_joints(
        table_height,
        &Axis::ALL.map(|a| drives[a].prev_position),
    ));
    for k in s.start + 1..=last {
        let gains = if k <= s.end {
            problem.gains(&result.offsets[k - s.start - 1])
        } else {
            restart
        };
        let q = machine.trajectory.setpoints[k];
        let joints = Axis::ALL.map(|a| {
            machine.drives[a]
                .step(&mut drives[a], q[a.index()], gains[a])
                .position
        });
        poses.push(fkt_joints(table_height, &joints));
    }
    let eps_c: Vec<f64> = (s.start + 1..=s.end)
        .map(|k| {
            let i = k - s.start;
            contour_error_at(
                &machine.reference,
                &machine.tool,
                machine.window,
                &poses,
                s.start,
                i,
            )
        })
        .collect();
    ErrorSummary::of(&eps_c, &machine.trajectory.cutting[s.start + 1..=s.end]).mean_abs_um
}

/// `result` safeguarded when it is a whole piece with a cutting sample: replaced by the piece
/// holding `K*` where that is lower, with [`SegmentResult::safeguard`] saying what was measured.
/// The work counted stays the search's.
pub fn safeguarded(machine: &Machine, problem: &Problem, result: SegmentResult) -> SegmentResult {
    let s = result.segment;
    if !is_safeguarded(&machine.trajectory, problem, &s) {
        return result;
    }
    let member = problem.member(s.member);
    let held = holding_reference(machine, &member, &result);
    let searched_um = piece_error_um(machine, problem, &result);
    let holding_reference_um = piece_error_um(machine, problem, &held);
    let fell_back = Safeguard::decides_fallback(searched_um, holding_reference_um);
    let safeguard = Some(Safeguard {
        searched_um,
        holding_reference_um,
        fell_back,
    });
    if fell_back {
        SegmentResult {
            tally: result.tally,
            safeguard,
            ..held
        }
    } else {
        SegmentResult {
            safeguard,
            ..result
        }
    }
}

/// What a segment task returns for its finished search: safeguarded, then with its
/// portfolio member's error measured.
pub fn segment_task_result(
    machine: &Machine,
    problem: &Problem,
    result: SegmentResult,
) -> SegmentResult {
    with_member_error(machine, problem, safeguarded(machine, problem, result))
}
