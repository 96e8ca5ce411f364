//! The portfolio of `preset: extended` (issue 12): the same piece of the trajectory searched
//! with several candidate sets from the same restart point, and the best search kept.
//!
//! Every search of a piece starts from the same state (the restart prefix, or the same warm-up
//! origin at an inner seam) and, at an independent boundary, ends with the gains back at the
//! restart point, so a piece's searches are interchangeable: keeping one per piece still gives a
//! schedule that the hand-over and docs/model.md §7's check treat like any other. The choice is made on
//! the piece's own cutting samples, simulated with the restart gains before and after it; at an
//! independent boundary that is the true stitched run up to the residual reported there.

use super::candidates::Problem;
use super::evaluate::Tally;
use super::options::Member;
use super::segment::SegmentResult;
use crate::contour::ErrorSummary;
use crate::trajectory::Machine;
use serde::{Deserialize, Serialize};

/// One search of a piece and how it did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MemberError {
    pub member: Member,
    /// Mean |ε_C| over the piece's cutting samples, µm.
    pub mean_abs_um: f64,
}

/// What the portfolio kept for one piece `[start, end)` of the trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MemberChoice {
    pub start: usize,
    pub end: usize,
    /// The search kept: the lowest error, the first member on a tie.
    pub kept: Member,
    /// Every search of the piece, in member order.
    pub searches: Vec<MemberError>,
}

/// The kept segments and what the choice saw.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Portfolio {
    /// One entry per piece searched more than once; empty without a portfolio.
    pub choices: Vec<MemberChoice>,
    /// The work of the searches not kept.
    pub unkept: Tally,
}

/// Mean |ε_C| (µm) over the cutting samples `start+1 …= end` of a segment, with its gains on
/// those samples and the restart gains on every other.
pub fn segment_error_um(machine: &Machine, problem: &Problem, result: &SegmentResult) -> f64 {
    let s = result.segment;
    let restart = problem.gains(&problem.restart());
    let run = machine.simulate(|k| {
        if k > s.start && k <= s.end {
            problem.gains(&result.offsets[k - s.start - 1])
        } else {
            restart
        }
    });
    let cutting = &machine.trajectory.cutting;
    ErrorSummary::of(
        &run.errors.eps_c[s.start + 1..=s.end],
        &cutting[s.start + 1..=s.end],
    )
    .mean_abs_um
}

/// `result` with its [`SegmentResult::error_um`] measured when it is a portfolio member's search
/// (a segment task's last act).
pub fn with_member_error(
    machine: &Machine,
    problem: &Problem,
    mut result: SegmentResult,
) -> SegmentResult {
    if result.segment.member.is_some() {
        result.error_um = Some(segment_error_um(machine, problem, &result));
    }
    result
}

/// Keeps one search per piece: results whose specs name no member pass through; those that do
/// are grouped by `(start, end)` and the one with the lowest [`segment_error_um`] is kept (as
/// [`with_member_error`] gave it, else measured here).
pub fn keep_best(
    machine: &Machine,
    problem: &Problem,
    mut results: Vec<SegmentResult>,
) -> (Vec<SegmentResult>, Portfolio) {
    results.sort_by_key(|r| (r.segment.start, r.segment.index));
    let mut kept: Vec<SegmentResult> = Vec::new();
    let mut choices = Vec::new();
    let mut unkept = Tally::default();
    let mut rest = results.into_iter().peekable();
    while let Some(first) = rest.next() {
        let piece = (first.segment.start, first.segment.end);
        let mut group = vec![first];
        while let Some(next) = rest.next_if(|r| (r.segment.start, r.segment.end) == piece) {
            group.push(next);
        }
        if group.len() == 1 && group[0].segment.member.is_none() {
            kept.extend(group);
            continue;
        }
        let searches: Vec<MemberError> = group
            .iter()
            .map(|r| MemberError {
                member: r
                    .segment
                    .member
                    .expect("a group of searches names its members"),
                mean_abs_um: r
                    .error_um
                    .unwrap_or_else(|| segment_error_um(machine, problem, r)),
            })
            .collect();
        let best = (1..searches.len()).fold(0, |b, i| {
            if searches[i].mean_abs_um < searches[b].mean_abs_um {
                i
            } else {
                b
            }
        });
        choices.push(MemberChoice {
            start: piece.0,
            end: piece.1,
            kept: searches[best].member,
            searches,
        });
        kept.push(group.swap_remove(best));
        unkept = group.iter().fold(unkept, |t, r| t.merged(r.tally));
    }
    (kept, Portfolio { choices, unkept })
}
