//! Segments of the search and their checkpoints (docs/model.md §12).
//!
//! A segment searches the steps `[start, end)`: it starts from the state of the whole prefix
//! simulated with `K*` up to `start − W`, searches the `W` warm-up steps, and keeps what it
//! decides for the samples `start+1 … end`. [`SegmentRun`] is a stepper the caller drives and may
//! stop after any step; [`Checkpoint`] is its whole state, serialisable bit-exactly, and
//! [`SegmentRun::resume`] continues from it exactly.

use super::candidates::{Offsets, Problem};
use super::evaluate::{shifted, Evaluator, SearchState, StepOutcome, Tally};
use super::options::{Member, Restart, SearchOptions};
use super::restart::{horizon_cuts, return_step};
use super::safeguard::Safeguard;
use crate::axis::{Axis, PerAxis};
use crate::error::FieldError;
use crate::trajectory::{Machine, Trajectory};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// How a segment's first step relates to what comes before it (docs/model.md §12).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Boundary {
    /// The first segment, from sample 0.
    Start,
    /// Inside a long enough non-cutting stretch: the gains are back at the restart point and the
    /// drives have converged to the restart prefix, so the segment starts from that prefix with
    /// no warm-up and its schedule is kept as it is.
    Independent,
    /// Inside a cutting run (or every boundary with `restart: carry`): a warm-up before it and
    /// the seam search at verify.
    #[default]
    Inner,
    /// Inside a long cutting run, where the previous piece returned the gains to the restart
    /// point over its last `anchor` steps: like [`Boundary::Independent`], the piece starts from
    /// the restart prefix with no warm-up and its schedule is kept.
    Anchored,
}

impl Boundary {
    pub fn name(self) -> &'static str {
        match self {
            Boundary::Start => "start",
            Boundary::Independent => "independent",
            Boundary::Inner => "inner",
            Boundary::Anchored => "anchored",
        }
    }
}

/// One segment of the search: steps `[start, end)`, decided gains for samples `start+1 … end`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentSpec {
    pub index: usize,
    pub start: usize,
    pub end: usize,
    /// Warm-up steps searched before `start` (fewer at the beginning of the trajectory).
    pub warmup: usize,
    /// What the segment's start is.
    #[serde(default)]
    pub boundary: Boundary,
    /// With `preset: extended`, which of the searches of the same steps this is; `None`: the
    /// job's own case, the only search of these steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub member: Option<Member>,
    /// Steps before `end` in which the gains return to the restart point (an anchored seam
    /// follows the segment); 0 otherwise.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub anchor: usize,
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

/// Whether the step of `segment` at sample `k` searches (evaluates the candidates), or is a
/// return step towards the restart point: over an anchored seam's last `anchor` steps, and
/// where the search returns (`restart` other than `carry`) and no sample of the horizon cuts.
/// A return step costs a few drive steps per axis; a search step, the horizon over every
/// combination.
pub fn searches_at(machine: &Machine, problem: &Problem, segment: &SegmentSpec, k: usize) -> bool {
    let anchoring = segment.anchor > 0 && k + segment.anchor >= segment.end;
    !(anchoring || problem.returns() && !horizon_cuts(machine, problem, k))
}

impl SegmentSpec {
    /// The first searched step.
    pub fn origin(&self) -> usize {
        self.start - self.warmup
    }

    /// Search steps of the segment, warm-up included.
    pub fn steps(&self) -> usize {
        self.end - self.origin()
    }
}

/// Independent boundaries of a trajectory (docs/model.md §12): one per non-cutting stretch that follows a
/// cutting sample and is long enough, at the step `b − N − 1` before its next cutting sample `b`
/// (so the next segment may still pre-adjust its gains in the stretch's last `N` samples), and at
/// least `settle_steps` after the stretch's first sample (for the return and the convergence).
pub fn independent_boundaries(trajectory: &Trajectory, options: &SearchOptions) -> Vec<usize> {
    let runs: Vec<_> = trajectory.cutting_runs().collect();
    runs.windows(2)
        .filter_map(|pair| {
            let (stretch_start, next_cut) = (pair[0].end, pair[1].start);
            let t = next_cut.checked_sub(options.horizon + 1)?;
            (t >= stretch_start + options.settle_steps && t > 0).then_some(t)
        })
        .collect()
}

/// Splits the steps `0 … samples−2` (one per IPO sample after the first) into segments
/// (docs/model.md §12). With a restart point, at the independent boundaries: runs between them shorter
/// than `segment_steps` are merged up to it; a run longer than `anchor_every` is split at
/// anchored seams into pieces of at most that length, one segment each; and a run longer than
/// `segment_steps` only is split into nearly equal inner segments with a warm-up of at most
/// `warmup_steps` (inside the run). With
/// `restart: carry`, every `segment_steps` steps with a warm-up, as before independent segments.
/// With several searches per segment ([`SearchOptions::members`]), each piece is listed
/// once per search, in member order, with consecutive indices.
pub fn plan_segments(trajectory: &Trajectory, options: &SearchOptions) -> Vec<SegmentSpec> {
    let steps = trajectory.len().saturating_sub(1);
    let size = options.segment_steps.max(1);
    // (start, end, boundary, room for a warm-up, anchor steps at the end)
    let mut pieces: Vec<(usize, usize, Boundary, usize, usize)> = Vec::new();
    if options.restart == Restart::Carry {
        for start in (0..steps).step_by(size) {
            pieces.push((start, (start + size).min(steps), Boundary::Inner, 0, 0));
        }
    } else {
        let mut starts = vec![0];
        starts.extend(independent_boundaries(trajectory, options));
        starts.push(steps);
        // Merge runs up to the target size.
        let mut merged: Vec<(usize, usize)> = Vec::new();
        for w in starts.windows(2) {
            match merged.last_mut() {
                Some(last) if w[1] - last.0 <= size => last.1 = w[1],
                _ => merged.push((w[0], w[1])),
            }
        }
        for (block_start, block_end) in merged {
            let anchored = anchored_pieces(block_start, block_end, options);
            if anchored.len() > 1 {
                // A long run: pieces between anchored seams, each one segment.
                for (i, (a, b, anchor)) in anchored.into_iter().enumerate() {
                    let kind = if i == 0 {
                        Boundary::Independent
                    } else {
                        Boundary::Anchored
                    };
                    pieces.push((a, b, kind, 0, anchor));
                }
                continue;
            }
            // A run longer than the segment size is split at inner seams.
            let len = block_end - block_start;
            let n = len.div_ceil(size).max(1);
            for i in 0..n {
                let (a, b) = (block_start + i * len / n, block_start + (i + 1) * len / n);
                let kind = if i == 0 {
                    Boundary::Independent
                } else {
                    Boundary::Inner
                };
                pieces.push((a, b, kind, a - block_start, 0));
            }
        }
    }
    let members = options.members();
    pieces
        .into_iter()
        .filter(|p| p.1 > p.0)
        .flat_map(|p| members.iter().map(move |&m| (p, m)))
        .enumerate()
        .map(|(index, ((start, end, boundary, room, anchor), member))| {
            let (boundary, warmup) = match boundary {
                _ if start == 0 => (Boundary::Start, 0),
                Boundary::Independent | Boundary::Anchored => (boundary, 0),
                _ if options.restart == Restart::Carry => {
                    (Boundary::Inner, options.warmup_steps.min(start))
                }
                _ => (Boundary::Inner, options.warmup_steps.min(room)),
            };
            SegmentSpec {
                index,
                start,
                end,
                warmup,
                boundary,
                member,
                anchor,
            }
        })
        .collect()
}

/// The pieces of the independent run `[start, end)` between anchored seams, with the anchor
/// steps at the end of each but the last: a run longer than `anchor_every` is cut into the
/// fewest nearly equal pieces of at most that length; a shorter one is one piece.
fn anchored_pieces(
    start: usize,
    end: usize,
    options: &SearchOptions,
) -> Vec<(usize, usize, usize)> {
    let every = options.anchor_every;
    let len = end - start;
    if every == 0 || len <= every {
        return vec![(start, end, 0)];
    }
    let n = len.div_ceil(every);
    (0..n)
        .map(|i| {
            let (a, b) = (start + i * len / n, start + (i + 1) * len / n);
            let anchor = if i + 1 < n { options.anchor_steps } else { 0 };
            (a, b, anchor)
        })
        .collect()
}

/// The whole state of a segment between two steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    pub segment: SegmentSpec,
    /// State after the last simulated sample.
    pub state: SearchState,
    /// The state at `start` as this segment reached it (after its warm-up), once reached.
    pub start_state: Option<SearchState>,
    /// Gain offsets decided so far for the samples `origin+1 …= state.k`.
    pub schedule: Vec<PerAxis<Offsets>>,
    /// What the steps so far did, warm-up included.
    pub tally: Tally,
}

impl Checkpoint {
    /// JSON text with every f64 bit-exact (serde_json `float_roundtrip`).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("checkpoints serialise")
    }

    pub fn from_json(text: &str) -> Result<Self, FieldError> {
        serde_json::from_str(text).map_err(|e| FieldError::new("checkpoint", e.to_string()))
    }
}

/// What a finished segment contributes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentResult {
    pub segment: SegmentSpec,
    /// Gain offsets from `K*` for the samples `start+1 …= end`.
    pub offsets: Vec<PerAxis<Offsets>>,
    /// What every step of the segment did, warm-up included (the work done, not only the part
    /// kept).
    pub tally: Tally,
    /// The state at `start` the segment searched from.
    pub start_state: SearchState,
    /// A portfolio member's search only: [`segment_error_um`](super::portfolio::segment_error_um)
    /// of this result, µm, which the portfolio chooses by. The segment task measures it, beside
    /// the other segments, so the verify task does not repeat one simulation per search.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_um: Option<f64>,
    /// A whole piece with a cutting sample: what its safeguard measured and kept
    /// ([`super::safeguard`]); `None` elsewhere.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safeguard: Option<Safeguard>,
}

impl SegmentResult {
    /// Whether the piece keeps `K*` held: its safeguard found the search lost on it.
    pub fn holds_reference(&self) -> bool {
        self.safeguard.is_some_and(|g| g.fell_back)
    }
}

/// A segment being searched, on the machine its problem's objective measures against
/// ([`Machine::measuring`]): a portfolio's `…_chords` member searches against the chords
/// (at a seam of the hand-over too); what is measured after a search (its error, the
/// safeguard, the choice, the hand-over's true run and rule check) is measured against the
/// job's objective.
pub struct SegmentRun<'a> {
    machine: &'a Machine,
    /// Borrowed from the caller, or owned where the hand-over searches a portfolio member's
    /// segment again (the member's problem exists only for that search).
    problem: Cow<'a, Problem>,
    cp: Checkpoint,
}

impl<'a> SegmentRun<'a> {
    /// Starts a segment from the prefix simulated with the restart gains (`K*` unless the job
    /// restarts elsewhere) up to its origin.
    pub fn start(machine: &'a Machine, problem: &'a Problem, segment: SegmentSpec) -> Self {
        let state = restart_prefix(machine, problem, segment.origin());
        Self::from_state(machine, problem, segment, state)
    }

    /// Starts a segment from a given state at its origin (used by the hand-over's seam search).
    pub fn from_state(
        machine: &'a Machine,
        problem: impl Into<Cow<'a, Problem>>,
        segment: SegmentSpec,
        state: SearchState,
    ) -> Self {
        let problem = problem.into();
        let start_state = (state.k == segment.start).then_some(state);
        let steps = segment.end - segment.origin();
        SegmentRun {
            machine: machine.measuring(problem.options().objective),
            problem,
            cp: Checkpoint {
                segment,
                state,
                start_state,
                schedule: Vec::with_capacity(steps),
                tally: Tally::default(),
            },
        }
    }

    /// Continues from a checkpoint.
    pub fn resume(
        machine: &'a Machine,
        problem: impl Into<Cow<'a, Problem>>,
        checkpoint: Checkpoint,
    ) -> Result<Self, FieldError> {
        let problem = problem.into();
        let s = &checkpoint.segment;
        let k = checkpoint.state.k;
        if k < s.origin() || k > s.end || s.end >= machine.trajectory.len() {
            return Err(FieldError::new(
                "checkpoint.state.k",
                format!("step {k} lies outside segment {}…{}", s.origin(), s.end),
            ));
        }
        if checkpoint.schedule.len() != k - s.origin() {
            return Err(FieldError::new(
                "checkpoint.schedule",
                format!(
                    "has {} entries for {} decided samples",
                    checkpoint.schedule.len(),
                    k - s.origin()
                ),
            ));
        }
        // Every step holds the current offsets as one candidate, so they must be admissible:
        // that is what makes "holding is always feasible" an invariant of the search.
        let decided = checkpoint
            .schedule
            .iter()
            .enumerate()
            .map(|(i, o)| (format!("checkpoint.schedule[{i}]"), o))
            .chain(std::iter::once((
                "checkpoint.state.offsets".to_string(),
                &checkpoint.state.offsets,
            )));
        for (field, offsets) in decided {
            for axis in Axis::ALL {
                let o = offsets[axis];
                let admissible = if problem.is_tuned(axis) {
                    problem.limits()[axis].admits(problem.gains_at(axis, o))
                } else {
                    o == [0, 0]
                };
                if !admissible {
                    return Err(FieldError::new(
                        format!("{field}.{}", axis.name()),
                        format!("offsets {o:?} are not admissible gains of this job's axis {axis}"),
                    ));
                }
            }
        }
        Ok(SegmentRun {
            machine: machine.measuring(problem.options().objective),
            problem,
            cp: checkpoint,
        })
    }

    pub fn is_done(&self) -> bool {
        self.cp.state.k >= self.cp.segment.end
    }

    /// Steps done and total, warm-up included.
    pub fn progress(&self) -> (usize, usize) {
        let s = &self.cp.segment;
        (self.cp.state.k - s.origin(), s.end - s.origin())
    }

    pub fn checkpoint(&self) -> &Checkpoint {
        &self.cp
    }

    /// The problem searched.
    pub fn problem(&self) -> &Problem {
        &self.problem
    }

    /// Whether the next step searches ([`searches_at`]), or returns towards the restart point.
    pub fn searches_next(&self) -> bool {
        searches_at(
            self.machine,
            &self.problem,
            &self.cp.segment,
            self.cp.state.k,
        )
    }

    /// Searches one step and applies its choice for the receding step; `None` once done.
    pub fn step(&mut self, evaluator: &mut dyn Evaluator) -> Option<StepOutcome> {
        if self.is_done() {
            return None;
        }
        let outcome = if self.searches_next() {
            evaluator.evaluate(self.machine, &self.problem, &self.cp.state)
        } else {
            return_step(self.machine, &self.problem, &self.cp.state)
        };
        let state = &mut self.cp.state;
        for axis in Axis::ALL {
            state.offsets[axis] = shifted(state.offsets[axis], outcome.levels[axis]);
        }
        let gains = self.problem.gains(&state.offsets);
        let until = (state.k + self.problem.options().receding_step).min(self.cp.segment.end);
        let setpoints = &self.machine.trajectory.setpoints;
        while state.k < until {
            state.k += 1;
            let q = setpoints[state.k];
            for axis in Axis::ALL {
                self.machine.drives[axis].step(
                    &mut state.drives[axis],
                    q[axis.index()],
                    gains[axis],
                );
            }
            self.cp.schedule.push(state.offsets);
            if state.k == self.cp.segment.start {
                self.cp.start_state = Some(*state);
            }
        }
        self.cp.tally.add(&outcome);
        Some(outcome)
    }

    /// Runs to the end of the segment.
    pub fn run_to_end(mut self, evaluator: &mut dyn Evaluator) -> SegmentResult {
        while self.step(evaluator).is_some() {}
        self.finish()
    }

    /// The kept part of a finished segment.
    pub fn finish(self) -> SegmentResult {
        let s = self.cp.segment;
        assert!(
            self.is_done(),
            "segment {} finished before its end",
            s.index
        );
        SegmentResult {
            segment: s,
            offsets: self.cp.schedule[s.start - s.origin()..].to_vec(),
            tally: self.cp.tally,
            start_state: self
                .cp
                .start_state
                .expect("the start is reached before the end"),
            error_um: None,
            safeguard: None,
        }
    }
}

/// The state at sample `k` of the whole prefix simulated with the restart gains held.
fn restart_prefix(machine: &Machine, problem: &Problem, k: usize) -> SearchState {
    let gains = problem.gains(&problem.restart());
    let mut drives = machine.initial_states();
    for q in &machine.trajectory.setpoints[1..=k] {
        for axis in Axis::ALL {
            machine.drives[axis].step(&mut drives[axis], q[axis.index()], gains[axis]);
        }
    }
    SearchState {
        k,
        drives,
        offsets: problem.restart(),
    }
}
