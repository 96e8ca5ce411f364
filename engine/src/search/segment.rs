//! Segments of the search and their checkpoints (DESIGN §12).
//!
//! A segment searches the steps `[start, end)`: it starts from the state of the whole prefix
//! simulated with `K*` up to `start − W`, searches the `W` warm-up steps, and keeps what it
//! decides for the samples `start+1 … end`. [`SegmentRun`] is a stepper the caller drives and may
//! stop after any step; [`Checkpoint`] is its whole state, serialisable bit-exactly, and
//! [`SegmentRun::resume`] continues from it exactly.

use super::candidates::{Offsets, Problem};
use super::evaluate::{shifted, Evaluator, SearchState, StepOutcome};
use crate::axis::{Axis, PerAxis};
use crate::profile::FieldError;
use crate::trajectory::Machine;
use serde::{Deserialize, Serialize};

/// One segment of the search: steps `[start, end)`, decided gains for samples `start+1 … end`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SegmentSpec {
    pub index: usize,
    pub start: usize,
    pub end: usize,
    /// Warm-up steps searched before `start` (fewer at the beginning of the trajectory).
    pub warmup: usize,
}

impl SegmentSpec {
    /// The first searched step.
    pub fn origin(&self) -> usize {
        self.start - self.warmup
    }
}

/// Splits the steps `0 … samples−2` (one per IPO sample after the first) into segments.
pub fn plan_segments(samples: usize, segment_steps: usize, warmup: usize) -> Vec<SegmentSpec> {
    let steps = samples.saturating_sub(1);
    let size = segment_steps.max(1);
    (0..steps.div_ceil(size))
        .map(|i| {
            let start = i * size;
            SegmentSpec {
                index: i,
                start,
                end: (start + size).min(steps),
                warmup: warmup.min(start),
            }
        })
        .collect()
}

/// The whole state of a segment between two steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub segment: SegmentSpec,
    /// State after the last simulated sample.
    pub state: SearchState,
    /// The state at `start` as this segment reached it (after its warm-up), once reached.
    pub start_state: Option<SearchState>,
    /// Gain offsets decided so far for the samples `origin+1 …= state.k`.
    pub schedule: Vec<PerAxis<Offsets>>,
    /// Every step so far, warm-up included.
    pub log: Vec<StepOutcome>,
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
pub struct SegmentResult {
    pub segment: SegmentSpec,
    /// Gain offsets from `K*` for the samples `start+1 …= end`.
    pub offsets: Vec<PerAxis<Offsets>>,
    /// The steps `[start, end)`.
    pub log: Vec<StepOutcome>,
    /// The state at `start` the segment searched from.
    pub start_state: SearchState,
}

/// A segment being searched.
pub struct SegmentRun<'a> {
    machine: &'a Machine,
    problem: &'a Problem,
    cp: Checkpoint,
}

impl<'a> SegmentRun<'a> {
    /// Starts a segment from the prefix simulated with `K*` up to its origin.
    pub fn start(machine: &'a Machine, problem: &'a Problem, segment: SegmentSpec) -> Self {
        let reference = problem.reference;
        let mut drives = machine.initial_states();
        let setpoints = &machine.trajectory.setpoints;
        for q in &setpoints[1..=segment.origin()] {
            for axis in Axis::ALL {
                machine.drives[axis].step(&mut drives[axis], q[axis.index()], reference[axis]);
            }
        }
        let state = SearchState {
            k: segment.origin(),
            drives,
            offsets: PerAxis::from_fn(|_| [0, 0]),
        };
        Self::from_state(machine, problem, segment, state)
    }

    /// Starts a segment from a given state at its origin (used by `reconcile`).
    pub fn from_state(
        machine: &'a Machine,
        problem: &'a Problem,
        segment: SegmentSpec,
        state: SearchState,
    ) -> Self {
        let start_state = (state.k == segment.start).then_some(state);
        let steps = segment.end - segment.origin();
        SegmentRun {
            machine,
            problem,
            cp: Checkpoint {
                segment,
                state,
                start_state,
                schedule: Vec::with_capacity(steps),
                log: Vec::with_capacity(steps),
            },
        }
    }

    /// Continues from a checkpoint.
    pub fn resume(
        machine: &'a Machine,
        problem: &'a Problem,
        checkpoint: Checkpoint,
    ) -> Result<Self, FieldError> {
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
        Ok(SegmentRun {
            machine,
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

    /// Searches one step and applies its choice for the receding step; `None` once done.
    pub fn step(&mut self, evaluator: &mut dyn Evaluator) -> Option<StepOutcome> {
        if self.is_done() {
            return None;
        }
        let outcome = evaluator.evaluate(self.machine, self.problem, &self.cp.state);
        let state = &mut self.cp.state;
        for axis in Axis::ALL {
            state.offsets[axis] = shifted(state.offsets[axis], outcome.levels[axis]);
        }
        let gains = self.problem.gains(&state.offsets);
        let until = (state.k + self.problem.options.receding_step).min(self.cp.segment.end);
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
        self.cp.log.push(outcome);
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
            log: self.cp.log.into_iter().filter(|o| o.k >= s.start).collect(),
            start_state: self
                .cp
                .start_state
                .expect("the start is reached before the end"),
        }
    }
}
