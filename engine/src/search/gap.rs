//! An approximate evaluator measured against the exact one (issue 11): never substituted
//! silently, so a job whose search is approximate reports how far its choices lie from the exact
//! arg-min on a window of steps.
//!
//! The window lies in the middle of the trajectory's first cutting run. The approximate search
//! runs from the run's start (its own warm-up) to the window, so the compared states are states
//! the approximate search really reaches; at each step of the window both evaluators score the
//! same state, and the approximate choice is applied.

use super::candidates::Problem;
use super::evaluate::{Evaluator, SearchState, Separable, StepOutcome};
use super::options::EvaluatorKind;
use super::segment::{Boundary, SegmentRun, SegmentSpec};
use super::{evaluator_for, evaluator_kind};
use crate::trajectory::Machine;
use serde::{Deserialize, Serialize};

/// Where and how far the approximate search lies from the exact one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApproximationCheck {
    /// The approximate evaluator measured.
    pub evaluator: EvaluatorKind,
    /// The exact evaluator it is measured against.
    pub exact: EvaluatorKind,
    /// First sample `k` of the window.
    pub from_step: usize,
    /// Steps compared (steps that search; return steps score nothing and are left out).
    pub steps: usize,
    /// Steps where the two choose different changes.
    pub differing_choices: usize,
    /// Mean of `J_approximate − J_exact` over the compared steps (Eq. 15), mm²; ≥ 0.
    pub mean_gap_mm2: f64,
    /// Largest `J_approximate − J_exact`, mm².
    pub max_gap_mm2: f64,
    /// `Σ (J_approximate − J_exact) / Σ (J_hold − J_exact)`, %: the share of the exact search's
    /// cost reduction over holding that the approximate one misses (0 = as good as exact).
    pub missed_reduction_pct: f64,
    /// Mean combinations scored per step by the approximate and by the exact evaluator.
    pub scored_per_step: [f64; 2],
}

/// One compared step.
#[derive(Clone, Copy, Debug)]
struct Gap {
    approximate: StepOutcome,
    exact: StepOutcome,
}

/// Runs the approximate evaluator, and from step `from` on the exact one beside it.
struct Compared {
    approximate: Box<dyn Evaluator>,
    exact: Separable,
    from: usize,
    gaps: Vec<Gap>,
}

impl Evaluator for Compared {
    fn evaluate(
        &mut self,
        machine: &Machine,
        problem: &Problem,
        state: &SearchState,
    ) -> StepOutcome {
        let approximate = self.approximate.evaluate(machine, problem, state);
        if state.k >= self.from {
            let exact = self.exact.evaluate(machine, problem, state);
            self.gaps.push(Gap { approximate, exact });
        }
        approximate
    }
}

/// The window of `steps` steps the check compares: the middle of the first cutting run, and the
/// origin its warm-up starts from: `warmup_steps` before it, as a segment at an inner seam starts
/// (from the restart point's run there), but never before one horizon ahead of the run. So the
/// warm-up costs at most `warmup_steps` approximate steps however long the run
/// (docs/design/evaluators.md). `None` without cutting.
pub fn approximation_window(
    machine: &Machine,
    problem: &Problem,
    steps: usize,
) -> Option<SegmentSpec> {
    let run = machine.trajectory.first_cutting_run()?;
    let (first, last) = (run.start, run.end - 1);
    let end_max = machine.trajectory.len() - 1;
    let options = problem.options();
    let run_origin = first.saturating_sub(options.horizon + 1);
    let start = ((first + last) / 2).max(run_origin);
    let origin = start.saturating_sub(options.warmup_steps).max(run_origin);
    let end = (start + steps).min(end_max);
    (end > start).then_some(SegmentSpec {
        index: 0,
        start,
        end,
        warmup: start - origin,
        boundary: if origin > run_origin {
            Boundary::Inner
        } else {
            Boundary::Independent
        },
        member: None,
        anchor: 0,
    })
}

/// Measures the problem's evaluator against the exact separable one on `window`. `None` when the
/// problem's evaluator is exact (nothing to measure) or the window is empty.
pub fn measure_approximation(
    machine: &Machine,
    problem: &Problem,
    window: SegmentSpec,
) -> Option<ApproximationCheck> {
    let kind = evaluator_kind(problem);
    if kind.is_exact() {
        return None;
    }
    let mut compared = Compared {
        approximate: evaluator_for(problem),
        exact: Separable::new(problem),
        from: window.start,
        gaps: Vec::with_capacity(window.end - window.start),
    };
    let mut run = SegmentRun::start(machine, problem, window);
    while run.step(&mut compared).is_some() {}
    let gaps = &compared.gaps;
    if gaps.is_empty() {
        return None;
    }
    let n = gaps.len() as f64;
    let gap = |g: &Gap| g.approximate.cost - g.exact.cost;
    let missed: f64 = gaps.iter().map(gap).sum();
    let reduction: f64 = gaps.iter().map(|g| g.exact.hold_cost - g.exact.cost).sum();
    Some(ApproximationCheck {
        evaluator: kind,
        exact: EvaluatorKind::Separable,
        from_step: window.start,
        steps: gaps.len(),
        differing_choices: gaps
            .iter()
            .filter(|g| g.approximate.levels != g.exact.levels)
            .count(),
        mean_gap_mm2: missed / n,
        max_gap_mm2: gaps.iter().map(gap).fold(0.0, f64::max),
        missed_reduction_pct: if reduction > 0.0 {
            100.0 * missed / reduction
        } else {
            0.0
        },
        scored_per_step: [
            gaps.iter()
                .map(|g| g.approximate.scored as f64)
                .sum::<f64>()
                / n,
            gaps.iter().map(|g| g.exact.scored as f64).sum::<f64>() / n,
        ],
    })
}
