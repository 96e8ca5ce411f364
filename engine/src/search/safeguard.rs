//! The safeguard of a searched piece (docs/model.md §12): never worse than `K*` on a whole piece.
//!
//! The receding-horizon search is greedy. On a long five-axis run it can let the axes lag apart
//! while the contact point stays on the path (contour error does not see lag along it), until a
//! change of feed turns the lag into contour error of micrometres (docs/design/long-parts.md):
//! the piece then ends worse than the fixed gains it was meant to improve on. A *whole piece*
//! starts from the restart prefix (the first segment, or one after an independent or anchored
//! boundary) and ends with the gains back at the restart point (before an independent or
//! anchored boundary, or at the trajectory's end), so any schedule of it that does the same is
//! interchangeable with the search's, as a portfolio member's is
//! ([`super::portfolio`]). The segment task therefore also runs the piece *holding `K*`*: the
//! gains move to `K*` as fast as the rule of docs/model.md §7 admits (the return step's rule,
//! towards `K*` instead of the restart point), stay there while cutting, and return to the
//! restart point where the search returns. It keeps the schedule with the lower mean |ε_C| on
//! the piece's cutting samples ([`piece_error_um`]: the portfolio's measure, on the piece
//! alone); on a tie the search. A segment after an inner seam is not whole (its start is the warm-up's,
//! repaired by the hand-over), so it is not safeguarded.

use super::candidates::Problem;
use super::evaluate::{Evaluator, SearchState, StepOutcome};
use super::portfolio::with_member_error;
use super::restart::step_towards;
use super::segment::{independent_boundaries, Boundary, SegmentResult, SegmentRun, SegmentSpec};
use crate::axis::{Axis, PerAxis};
use crate::contour::contour_error_sum;
use crate::kinematics::fkt_joints;
use crate::trajectory::Machine;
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

/// Whether `segment` is a whole piece of the plan of `machine`'s trajectory (module docs).
pub fn is_whole_piece(machine: &Machine, problem: &Problem, segment: &SegmentSpec) -> bool {
    let options = problem.options();
    if segment.boundary == Boundary::Inner || !problem.returns() {
        return false;
    }
    let last_step = machine.trajectory.len().saturating_sub(1);
    segment.anchor > 0
        || segment.end == last_step
        || independent_boundaries(&machine.trajectory, options).contains(&segment.end)
}

/// The evaluator of the piece holding `K*`: every searched step moves the gains towards `K*`.
struct TowardsReference;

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
/// the measure of [`super::segment_error_um`] (the whole trajectory, the restart gains around
/// the piece), computed on the piece alone. Before a whole piece the drives follow the restart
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
    let (sum, count) = contour_error_sum(
        &machine.reference,
        &machine.tool,
        machine.window,
        &poses,
        s.start,
        s.start + 1..s.end + 1,
        &machine.trajectory.cutting,
    );
    if count == 0 {
        0.0
    } else {
        1000.0 * sum / count as f64
    }
}

/// `result` safeguarded when it is a whole piece with a cutting sample: replaced by the piece
/// holding `K*` where that is lower, with [`SegmentResult::safeguard`] saying what was measured.
/// The work counted stays the search's.
pub fn safeguarded(machine: &Machine, problem: &Problem, result: SegmentResult) -> SegmentResult {
    let s = result.segment;
    let cuts = machine.trajectory.cutting[s.start + 1..=s.end]
        .iter()
        .any(|&c| c);
    if !cuts || !is_whole_piece(machine, problem, &s) {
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
