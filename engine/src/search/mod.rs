//! Receding-horizon gain search (docs/model.md §8, Eqs. 7–21).
//!
//! - [`options`]: the search options and their limits.
//! - [`candidates`]: the fixed problem — tuned axes, candidate changes, constraint limits.
//! - [`evaluate`]: the exact evaluators of one step, separable and per-combination
//!   (bit-identical), and the scoring they share.
//! - [`approximate`]: the approximate evaluators, coordinate and surrogate, for problems too large
//!   to score exhaustively.
//! - [`gap`]: an approximate evaluator's measured gap to the exact one, on a window.
//! - [`evaluator_for`] (here): the evaluator a problem's options name.
//! - [`training`]: the models a `robust` search scores every candidate on.
//! - [`portfolio`]: several searches of one segment (`preset: extended`), the best kept.
//! - [`restart`]: the return of the gains to the restart point in non-cutting motion.
//! - [`prepass`]: the restart point chosen by searching the first cutting run (`restart: prepass`).
//! - [`safeguard`]: a whole piece the search lost, given back to `K*`.
//! - [`segment`]: a segment of steps as a resumable stepper, and its checkpoint.
//! - [`verify`]: stitching segment schedules, repairing seams, checking the true stitched run.

mod approximate;
mod candidates;
mod evaluate;
mod gap;
mod options;
mod portfolio;
mod prepass;
mod restart;
mod safeguard;
mod segment;
mod training;
mod verify;

// The search's one public surface: every item outside the crate names is here, by one path
// (`oga_engine::search::…`); the submodules are private.
pub use approximate::{Coordinate, Surrogate};
pub use candidates::{AxisLimits, Candidates, Offsets, Problem, QUANTITY_NAMES};
pub use evaluate::{Evaluator, PerCombination, SearchState, Separable, StepOutcome, Tally};
pub use gap::{approximation_window, measure_approximation, ApproximationCheck};
pub use options::{
    combinations_over_limit, Case, EvaluatorKind, Member, Objective, Preset, Restart,
    SearchOptions, UnknownCase, MAX_COMBINATIONS, MAX_HORIZON, MAX_LEVELS,
};
pub use portfolio::{
    keep_best, segment_error_um, with_member_error, MemberChoice, MemberError, Portfolio,
};
pub use prepass::{
    chosen_start, combine_prepasses, member_prepass, prepass, prepass_restart, prepass_searches,
    prepass_steps, rests_inside_cutting, MemberPrepass, PrepassOutcome, PREPASS_WINDOW_STEPS,
};
pub use safeguard::{
    holding_reference, is_safeguarded, is_whole_piece, piece_error_um, safeguarded,
    segment_task_result, Safeguard,
};
pub use segment::{
    independent_boundaries, plan_segments, Boundary, Checkpoint, SegmentResult, SegmentRun,
    SegmentSpec,
};
pub use training::{training_drives, TrainingModel, TRAINING_MODELS};
pub use verify::{
    check_constraints, hand_over_searches, repair_seams, stitch, stitch_offsets, verify,
    Exceedances, HandOver, HandOverCheckpoint, Schedule, SeamRepair, Verification, Violation,
};

/// The evaluator that runs for a problem: its options' kind, `auto` resolved by the problem's
/// combinations per step.
pub fn evaluator_kind(problem: &Problem) -> EvaluatorKind {
    problem.options().evaluator.resolve(problem.combinations())
}

/// The evaluator a problem's options name.
pub fn evaluator_for(problem: &Problem) -> Box<dyn Evaluator> {
    match evaluator_kind(problem) {
        EvaluatorKind::Auto | EvaluatorKind::Separable => Box::new(Separable::new(problem)),
        EvaluatorKind::PerCombination => Box::new(PerCombination),
        EvaluatorKind::Coordinate => Box::new(Coordinate::new(problem)),
        EvaluatorKind::Surrogate => Box::new(Surrogate::new(problem)),
    }
}
