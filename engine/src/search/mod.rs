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
//! - [`portfolio`]: several searches of one segment (`preset: extended`), the best kept.
//! - [`restart`]: the return of the gains to the restart point in non-cutting motion.
//! - [`prepass`]: the restart point chosen by searching the first cutting run (`restart: prepass`).
//! - [`segment`]: a segment of steps as a resumable stepper, and its checkpoint.
//! - [`verify`]: stitching segment schedules, repairing seams, checking the true stitched run.

pub mod approximate;
pub mod candidates;
pub mod evaluate;
pub mod gap;
pub mod options;
pub mod portfolio;
pub mod prepass;
pub mod restart;
pub mod segment;
pub mod verify;

pub use approximate::{Coordinate, Surrogate};
pub use candidates::Problem;
pub use evaluate::{Evaluator, PerCombination, SearchState, Separable, StepOutcome, Tally};
pub use options::{Case, EvaluatorKind, Member, Preset, Restart, SearchOptions};
pub use segment::{plan_segments, Boundary, Checkpoint, SegmentResult, SegmentRun, SegmentSpec};
pub use verify::{
    repair_seams, stitch, verify, HandOver, HandOverCheckpoint, Schedule, SeamRepair, Verification,
};

/// The evaluator that runs for a problem: its options' kind, `auto` resolved by the problem's
/// combinations per step.
pub fn evaluator_kind(problem: &Problem) -> EvaluatorKind {
    problem.options.evaluator.resolve(problem.combinations())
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
