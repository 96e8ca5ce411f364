//! Receding-horizon gain search (docs/model.md §8, Eqs. 7–21).
//!
//! - [`options`]: the search options and their limits.
//! - [`candidates`]: the fixed problem — tuned axes, candidate changes, constraint limits.
//! - [`evaluate`]: the evaluators of one step: separable and per-combination (exact, bit-identical)
//!   and coordinate (approximate, for problems too large to score exhaustively).
//! - [`approximation`]: an approximate evaluator measured against the exact one on a window.
//! - [`portfolio`]: several searches of one segment (`preset: extended`), the best kept.
//! - [`restart`]: the return of the gains to the restart point in non-cutting motion.
//! - [`segment`]: a segment of steps as a resumable stepper, and its checkpoint.
//! - [`verify`]: stitching segment schedules, repairing seams, checking the true stitched run.

pub mod approximate;
pub mod approximation;
pub mod candidates;
pub mod evaluate;
pub mod options;
pub mod portfolio;
pub mod restart;
pub mod segment;
pub mod verify;

pub use approximate::{Coordinate, Surrogate};
pub use candidates::Problem;
pub use evaluate::{
    evaluator_for, evaluator_kind, Evaluator, PerCombination, SearchState, Separable, StepOutcome,
    Tally,
};
pub use options::{Case, EvaluatorKind, Member, Preset, Restart, SearchOptions};
pub use segment::{plan_segments, Boundary, Checkpoint, SegmentResult, SegmentRun, SegmentSpec};
pub use verify::{
    repair_seams, stitch, verify, HandOver, HandOverCheckpoint, Schedule, SeamRepair, Verification,
};
