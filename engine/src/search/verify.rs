//! Stitching segment schedules, handing segments over to the true stitched run, and verifying
//! it (docs/model.md §12).
//!
//! A segment starts from the restart prefix (plus a warm-up at an inner seam), so at a boundary
//! the true stitched state may differ from the segment's own start. At an independent boundary
//! the previous segment has returned the gains to the restart point and the drives have
//! converged, so only a residual of nanometres is left and the schedule is kept ([`SeamRepair`]
//! reports it). At an inner seam [`HandOver`] searches on from the true state until the gains
//! meet the segment's own. [`verify`] then simulates the stitched schedule and checks the rule of
//! docs/model.md §7 on that true run.

use super::candidates::{AxisLimits, Offsets, Problem, QUANTITY_NAMES};
use super::evaluate::{Evaluator, SearchState};
use super::evaluator_for;
use super::safeguard::TowardsReference;
use super::segment::{Boundary, Checkpoint, SegmentResult, SegmentRun, SegmentSpec};
use crate::axis::Gains;
use crate::axis::{Axis, PerAxis};
use crate::contour::ErrorSummary;
use crate::error::FieldError;
use crate::trajectory::{Machine, Run};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// A gain schedule: the gains of every axis for every IPO sample (sample 0 holds the first
/// segment's start gains, which act nowhere; sample `k` the gains of the interval ending at `k`).
pub type Schedule = Vec<PerAxis<Gains>>;

/// Joins segment offsets behind sample 0 (at the first segment's start offsets), checking that
/// they cover every sample once.
pub fn stitch_offsets(
    samples: usize,
    segments: &[SegmentResult],
) -> Result<Vec<PerAxis<Offsets>>, String> {
    let mut out = Vec::with_capacity(samples);
    let mut ordered: Vec<&SegmentResult> = segments.iter().collect();
    ordered.sort_by_key(|s| s.segment.start);
    out.push(
        ordered
            .first()
            .map_or(PerAxis::from_fn(|_| [0, 0]), |s| s.start_state.offsets),
    );
    for s in ordered {
        if s.segment.start + 1 != out.len() {
            return Err(format!(
                "segment {} starts at step {} but the schedule reaches sample {}",
                s.segment.index,
                s.segment.start,
                out.len() - 1
            ));
        }
        out.extend_from_slice(&s.offsets);
    }
    if out.len() != samples {
        return Err(format!(
            "the segments cover {} of {samples} samples",
            out.len()
        ));
    }
    Ok(out)
}

/// The gain schedule of stitched segments.
pub fn stitch(
    problem: &Problem,
    samples: usize,
    segments: &[SegmentResult],
) -> Result<Schedule, String> {
    Ok(stitch_offsets(samples, segments)?
        .iter()
        .map(|o| problem.gains(o))
        .collect())
}

/// Simulates the next sample with the gains at `state.offsets`.
fn step_all(machine: &Machine, problem: &Problem, state: &mut SearchState) {
    state.k += 1;
    let q = machine.trajectory.setpoints[state.k];
    let gains = problem.gains(&state.offsets);
    for axis in Axis::ALL {
        machine.drives[axis].step(&mut state.drives[axis], q[axis.index()], gains[axis]);
    }
}

/// What the hand-over did at one segment boundary.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeamRepair {
    pub segment: usize,
    pub start: usize,
    /// What the boundary is (independent by construction, or an inner seam).
    pub boundary: Boundary,
    /// Largest position difference between the segment's own start state and the true stitched
    /// state, nm (nrad for rotary axes): for an independent boundary, how well the restart prefix
    /// reproduces the true run.
    pub residual_nm: f64,
    /// Largest gain difference at the boundary, in steps of `δ0`.
    pub gain_gap_steps: i32,
    /// Samples searched again from the true state.
    pub steps: usize,
    /// Whether that search met the segment's own gains (else it ran to the segment's end); true
    /// with 0 steps where the gains already stood on the segment's own.
    pub merged: bool,
}

/// The whole state of a hand-over between two of its steps, serialisable bit-exactly, so a
/// verify task that dies during a seam search resumes where it was.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandOverCheckpoint {
    /// Position (in start order) of the segment being handed over.
    pub next: usize,
    /// The true stitched state at that segment's start.
    pub truth: SearchState,
    /// What was done at the boundaries so far (the one of segment `next` included once its
    /// hand-over has started).
    pub repairs: Vec<SeamRepair>,
    /// Segments whose kept schedule the hand-over replaced.
    pub replaced: Vec<SegmentResult>,
    /// The seam search under way in segment `next`; its segment's `start` is where it began.
    pub search: Option<Checkpoint>,
    /// Whether that search began where a kept choice broke the rule of docs/model.md §7 (it may then
    /// merge only after its first step).
    #[serde(default)]
    pub after_violation: bool,
}

impl HandOverCheckpoint {
    /// JSON text with every f64 bit-exact (serde_json `float_roundtrip`).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("checkpoints serialise")
    }

    pub fn from_json(text: &str) -> Result<Self, FieldError> {
        serde_json::from_str(text).map_err(|e| FieldError::new("checkpoint", e.to_string()))
    }
}

/// The hand-over of every segment to the true stitched run, in start order, as a stepper the
/// caller drives (one seam-search step or one boundary per [`HandOver::step`]) and may stop and
/// checkpoint anywhere.
///
/// At each boundary the true state is compared with the segment's own start. Where the gains
/// stand on the segment's own lattice point (always at an independent boundary whose previous
/// segment returned to the restart point), the segment's schedule is kept. Elsewhere the search
/// continues freely from the true state, exactly as a single-segment search would, until its
/// gains meet the segment's own at the same sample ("merged"); from there the segment's choices
/// are kept. A search that never meets runs to the segment's end. With `merge` false
/// (`reconcile`) every differing segment is searched again in full.
///
/// A kept choice was made from the segment's own state, not the true one, so the true run is
/// simulated sample by sample as it is handed over and every kept gain change is checked against
/// the rule of docs/model.md §7 from the true state; where one breaks it, the search takes over again
/// from the sample before (and may merge again later). The stitched run therefore keeps the
/// rule everywhere, by construction.
pub struct HandOver<'a> {
    machine: &'a Machine,
    problem: &'a Problem,
    merge: bool,
    segments: Vec<SegmentResult>,
    next: usize,
    truth: SearchState,
    repairs: Vec<SeamRepair>,
    replaced: Vec<SegmentResult>,
    /// The seam search under way and its evaluator, made for the problem of the segment's own
    /// search (a portfolio member's where the segment kept one).
    search: Option<SegmentRun<'a>>,
    evaluator: Option<Box<dyn Evaluator>>,
    after_violation: bool,
    /// Whether some boundary may start a seam search: [`HandOver::progress`] then counts
    /// seam-search steps, else samples.
    searches: bool,
}

impl<'a> HandOver<'a> {
    /// A hand-over of `segments` (any order; they must cover the trajectory, see [`stitch`]).
    pub fn new(
        machine: &'a Machine,
        problem: &'a Problem,
        mut segments: Vec<SegmentResult>,
        merge: bool,
    ) -> Self {
        segments.sort_by_key(|s| s.segment.start);
        let truth = segments.first().map_or(
            SearchState {
                k: 0,
                drives: machine.initial_states(),
                offsets: problem.restart(),
            },
            |s| s.start_state,
        );
        let mut h = HandOver {
            machine,
            problem,
            merge,
            segments,
            next: 0,
            truth,
            repairs: Vec::new(),
            replaced: Vec::new(),
            search: None,
            evaluator: None,
            after_violation: false,
            searches: false,
        };
        h.searches = hand_over_searches(&h.segments, merge);
        h
    }

    /// The problem a segment was searched with: the job's, or its portfolio member's.
    fn problem_of(&self, segment: &SegmentSpec) -> Cow<'a, Problem> {
        match segment.member {
            None => Cow::Borrowed(self.problem),
            member => Cow::Owned(self.problem.member(member)),
        }
    }

    /// Starts (or resumes) a seam search in segment `next` with the evaluator of its problem,
    /// or, where the segment keeps `K*` held (its safeguard fell back), holding `K*` on from
    /// the true state as its segment task did from its own.
    fn begin_search(&mut self, run: SegmentRun<'a>, next: usize) {
        self.evaluator = Some(if self.segments[next].holds_reference() {
            Box::new(TowardsReference)
        } else {
            evaluator_for(run.problem())
        });
        self.search = Some(run);
    }

    /// Continues a hand-over of the same `segments` from its checkpoint.
    pub fn resume(
        machine: &'a Machine,
        problem: &'a Problem,
        segments: Vec<SegmentResult>,
        merge: bool,
        checkpoint: HandOverCheckpoint,
    ) -> Result<Self, FieldError> {
        let mut h = HandOver::new(machine, problem, segments, merge);
        let cp = checkpoint;
        if cp.next > h.segments.len() || cp.repairs.len() > cp.next + 1 {
            return Err(FieldError::new(
                "checkpoint.next",
                format!(
                    "segment {} with {} boundaries done does not fit {} segments",
                    cp.next,
                    cp.repairs.len(),
                    h.segments.len()
                ),
            ));
        }
        for r in &cp.replaced {
            let slot = h
                .segments
                .iter_mut()
                .find(|s| s.segment == r.segment)
                .ok_or_else(|| {
                    FieldError::new(
                        "checkpoint.replaced",
                        format!("segment {} is not one of the job's", r.segment.index),
                    )
                })?;
            *slot = r.clone();
        }
        if let Some(search) = cp.search {
            let own = h.segments.get(cp.next).map(|s| s.segment);
            let fits = own.is_some_and(|o| {
                search.segment.index == o.index
                    && search.segment.end == o.end
                    && (o.start..o.end).contains(&search.segment.start)
                    && search.segment.warmup == 0
                    && (search.segment.start..=o.end).contains(&search.state.k)
            });
            if !fits {
                return Err(FieldError::new(
                    "checkpoint.search",
                    "the seam search belongs to another segment",
                ));
            }
            let member_problem = h.problem_of(&search.segment);
            let run = SegmentRun::resume(machine, member_problem, search)?;
            h.begin_search(run, cp.next);
        }
        h.next = cp.next;
        h.truth = cp.truth;
        h.repairs = cp.repairs;
        h.replaced = cp.replaced;
        h.after_violation = cp.after_violation;
        Ok(h)
    }

    pub fn is_done(&self) -> bool {
        self.next >= self.segments.len()
    }

    /// The hand-over's progress, done and in all, counted in what its time goes to. Where a
    /// seam search may start at some boundary ([`HandOver::may_search`]): seam-search steps,
    /// of at most as many as [`HandOver::search_bound`] allows (a search that merges early ends
    /// the hand-over below it; one after a broken rule adds to it as it starts). A search step
    /// costs a whole receding-horizon search, hundreds of times a replayed sample: on the whole
    /// impeller the replay is about a second of a hand-over of 70 s, so counting samples made
    /// its early rate, over the replayed stretches before the first seams, 43 % short. Elsewhere
    /// (every boundary independent or anchored): samples handed over, a seam search counting
    /// as far as it got.
    pub fn progress(&self) -> (usize, usize) {
        if self.searches {
            let done = self.searched();
            return (done, done + self.search_bound());
        }
        let total = self.segments.last().map_or(0, |s| s.segment.end);
        let done = match &self.search {
            Some(run) => run.checkpoint().state.k,
            None if self.is_done() => total,
            None => self.truth.k,
        };
        (done, total)
    }

    /// Whether a seam search may start at the boundary of the segment at `index` (start order).
    fn may_search(&self, index: usize) -> bool {
        index > 0 && may_search_at(self.segments[index].segment.boundary, self.merge)
    }

    /// Seam-search steps made so far, those of an earlier attempt resumed from included.
    fn searched(&self) -> usize {
        let concluded: usize = self.repairs.iter().map(|r| r.steps).sum();
        let current = self.search.as_ref().map_or(0, |run| {
            let cp = run.checkpoint();
            cp.state.k - cp.segment.start
        });
        concluded + current
    }

    /// The most seam-search steps still to come at the boundaries known now: the search under
    /// way runs at most to its segment's end, and a search at a later boundary that may search
    /// at most over its whole segment.
    fn search_bound(&self) -> usize {
        if self.is_done() {
            return 0;
        }
        let (current, later) = match &self.search {
            // At an independent boundary a few nanometres from the true state the gains already
            // stand on the segment's own: the search ends at its next step with none made.
            Some(_) if self.merges_now() => (0, self.next + 1),
            Some(run) => {
                let k = run.checkpoint().state.k;
                (self.segments[self.next].segment.end - k, self.next + 1)
            }
            None => (0, self.next),
        };
        current
            + (later..self.segments.len())
                .filter(|&i| self.may_search(i))
                .map(|i| {
                    let s = &self.segments[i].segment;
                    s.end - s.start
                })
                .sum::<usize>()
    }

    pub fn checkpoint(&self) -> HandOverCheckpoint {
        HandOverCheckpoint {
            next: self.next,
            truth: self.truth,
            repairs: self.repairs.clone(),
            replaced: self.replaced.clone(),
            search: self.search.as_ref().map(|r| r.checkpoint().clone()),
            after_violation: self.after_violation,
        }
    }

    /// One step: a seam-search step (returns `Some(true)`), or the hand-over of one boundary
    /// without search (`Some(false)`); `None` once every segment is handed over.
    pub fn step(&mut self) -> Option<bool> {
        if self.is_done() {
            return None;
        }
        if self.search.is_some() {
            if self.merges_now() {
                self.conclude(true);
                return Some(false);
            }
            let (Some(run), Some(evaluator)) =
                (self.search.as_mut(), self.evaluator.as_deref_mut())
            else {
                unreachable!("a seam search has its evaluator");
            };
            if run.step(evaluator).is_none() {
                self.conclude(false);
                return Some(false);
            }
            return Some(true);
        }
        if self.next > 0 && !self.recorded() {
            let (own, spec) = {
                let s = &self.segments[self.next];
                (s.start_state, s.segment)
            };
            self.record(own);
            if own != self.truth {
                let run = SegmentRun::from_state(
                    self.machine,
                    self.problem_of(&spec),
                    SegmentSpec { warmup: 0, ..spec },
                    self.truth,
                );
                self.begin_search(run, self.next);
                self.after_violation = false;
                return Some(false);
            }
        }
        self.advance_truth();
        Some(false)
    }

    /// Whether the seam search under way stands on the segment's own gains at its sample, so it
    /// ends there, merged (not at the first sample of a search that began where a kept change
    /// broke the rule: it must make a step first).
    fn merges_now(&self) -> bool {
        let Some(run) = &self.search else {
            return false;
        };
        let segment = &self.segments[self.next];
        let cp = run.checkpoint();
        let (k, began) = (cp.state.k, cp.segment.start);
        let i = k - segment.segment.start;
        let own = if i == 0 {
            segment.start_state.offsets
        } else {
            segment.offsets[i - 1]
        };
        self.merge && !(self.after_violation && k == began) && cp.state.offsets == own
    }

    /// Whether the boundary of segment `next` is recorded.
    fn recorded(&self) -> bool {
        let index = self.segments[self.next].segment.index;
        self.repairs.last().is_some_and(|r| r.segment == index)
    }

    /// Records the boundary of segment `next`: the gap between its own start and the truth.
    fn record(&mut self, own: SearchState) {
        let mut residual_nm: f64 = 0.0;
        let mut gain_gap_steps = 0;
        for axis in Axis::ALL {
            let d = (own.drives[axis].prev_position - self.truth.drives[axis].prev_position).abs();
            residual_nm = residual_nm.max(d * 1e6);
            for g in 0..2 {
                gain_gap_steps =
                    gain_gap_steps.max((own.offsets[axis][g] - self.truth.offsets[axis][g]).abs());
            }
        }
        let spec = self.segments[self.next].segment;
        self.repairs.push(SeamRepair {
            segment: spec.index,
            start: spec.start,
            boundary: spec.boundary,
            residual_nm,
            gain_gap_steps,
            steps: 0,
            merged: true,
        });
    }

    /// Ends the search in segment `next`: keeps the segment's choices before the search began and,
    /// if it met them, from where it met them; then hands the segment over again from its start.
    fn conclude(&mut self, met: bool) {
        let run = self.search.take().expect("a seam search is under way");
        self.evaluator = None;
        let cp = run.checkpoint();
        let segment = &self.segments[self.next];
        let spec = segment.segment;
        let (began, reached) = (cp.segment.start, cp.state.k);
        let mut offsets = segment.offsets[..began - spec.start].to_vec();
        offsets.extend_from_slice(&cp.schedule);
        if met {
            offsets.extend_from_slice(&segment.offsets[reached - spec.start..]);
        }
        let tally = segment.tally.merged(cp.tally);
        let result = SegmentResult {
            error_um: None,
            safeguard: segment.safeguard,
            segment: spec,
            offsets,
            tally,
            start_state: self.truth,
        };
        let repair = self.repairs.last_mut().expect("the boundary was recorded");
        repair.steps += reached - began;
        repair.merged = met;
        self.replaced.retain(|r| r.segment != spec);
        self.replaced.push(result.clone());
        self.segments[self.next] = result;
        self.after_violation = false;
        self.advance_truth();
    }

    /// Simulates segment `next`'s kept schedule from the true state, checking each kept gain
    /// change against the rule of docs/model.md §7 from the true state; moves on at the segment's end,
    /// or starts a search where a kept change breaks the rule.
    fn advance_truth(&mut self) {
        let segment = &self.segments[self.next];
        let spec = segment.segment;
        let mut state = self.truth;
        let mut broken = false;
        while state.k < spec.end {
            let offsets = segment.offsets[state.k - spec.start];
            if offsets != state.offsets && breaks_rule(self.machine, self.problem, &state, &offsets)
            {
                broken = true;
                break;
            }
            state.offsets = offsets;
            step_all(self.machine, self.problem, &mut state);
        }
        if !broken {
            self.truth = state;
            self.next += 1;
            return;
        }
        if !self.recorded() {
            // The first segment starts from the true state: no gap to record.
            let own = self.truth;
            self.record(own);
        }
        let run = SegmentRun::from_state(
            self.machine,
            self.problem_of(&spec),
            SegmentSpec {
                start: state.k,
                warmup: 0,
                ..spec
            },
            state,
        );
        self.begin_search(run, self.next);
        self.after_violation = true;
    }

    /// The handed-over segments (in start order) and what was done at each boundary.
    pub fn finish(self) -> (Vec<SegmentResult>, Vec<SeamRepair>) {
        assert!(self.is_done(), "the hand-over finished before its end");
        (self.segments, self.repairs)
    }
}

/// Whether a seam search starts at a boundary of this kind, after the first segment, unless the
/// true state already equals the segment's own start: at an inner seam, whose own start was
/// warmed up from the restart prefix and so never is the true state; with `merge` false
/// (`reconcile`), at every boundary.
fn may_search_at(boundary: Boundary, merge: bool) -> bool {
    match boundary {
        Boundary::Inner => true,
        Boundary::Start => false,
        Boundary::Independent | Boundary::Anchored => !merge,
    }
}

/// Whether a [`HandOver`] of `segments` (any order) may search at some boundary: it then counts
/// its progress in seam-search steps ([`HandOver::progress`]), and its time is theirs.
pub fn hand_over_searches(segments: &[SegmentResult], merge: bool) -> bool {
    let first = segments.iter().map(|s| s.segment.start).min();
    segments
        .iter()
        .any(|s| Some(s.segment.start) != first && may_search_at(s.segment.boundary, merge))
}

/// Whether changing the gains to `offsets` for the sample after `state` breaks the rule of
/// docs/model.md §7 on some axis: a quantity over its limit and over what holding the gains gives, or a
/// gain outside its range.
fn breaks_rule(
    machine: &Machine,
    problem: &Problem,
    state: &SearchState,
    offsets: &PerAxis<Offsets>,
) -> bool {
    let q = machine.trajectory.setpoints[state.k + 1];
    Axis::ALL.iter().any(|&axis| {
        if offsets[axis] == state.offsets[axis] {
            return false;
        }
        let drive = &machine.drives[axis];
        let lim = &problem.limits()[axis];
        let gains = problem.gains_at(axis, offsets[axis]);
        let (mut held, mut moved) = (state.drives[axis], state.drives[axis]);
        let i = axis.index();
        let hold =
            quantities(&drive.step(&mut held, q[i], problem.gains_at(axis, state.offsets[axis])));
        let got = quantities(&drive.step(&mut moved, q[i], gains));
        !lim.admits(gains) || exceeds(lim, &got, &hold).next().is_some()
    })
}

/// The quantities (indices into [`QUANTITY_NAMES`]) over their limit *and* over holding.
fn exceeds<'x>(
    limits: &'x AxisLimits,
    got: &'x [f64; 5],
    hold: &'x [f64; 5],
) -> impl Iterator<Item = usize> + 'x {
    (0..5).filter(move |&q| got[q] > limits.quantity[q] && got[q] > hold[q])
}

/// Hands every segment over in one go (see [`HandOver`]); `on_step` is called after each
/// seam-search step. Afterwards each segment starts from the true stitched state.
pub fn repair_seams(
    machine: &Machine,
    problem: &Problem,
    segments: &mut Vec<SegmentResult>,
    merge: bool,
    on_step: &mut dyn FnMut(),
) -> Vec<SeamRepair> {
    let mut h = HandOver::new(machine, problem, std::mem::take(segments), merge);
    while let Some(searched) = h.step() {
        if searched {
            on_step();
        }
    }
    let (done, repairs) = h.finish();
    *segments = done;
    repairs
}

/// A sample of the true run where a quantity exceeds its limit *and* what holding the previous
/// sample's gains from the true state would give there (the rule of docs/model.md §7), or a gain
/// outside its range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Violation {
    pub sample: usize,
    pub axis: Axis,
    pub quantity: String,
    pub value: f64,
    pub limit: f64,
    /// The value holding the gains gives.
    pub holding: f64,
}

/// Samples of a run where a quantity exceeds its limit, per quantity name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exceedances {
    pub velocity: usize,
    pub acceleration: usize,
    pub jerk: usize,
    pub current: usize,
    pub current_change: usize,
}

impl Exceedances {
    fn add(&mut self, q: usize) {
        match q {
            0 => self.velocity += 1,
            1 => self.acceleration += 1,
            2 => self.jerk += 1,
            3 => self.current += 1,
            _ => self.current_change += 1,
        }
    }
}

fn quantities(s: &crate::drive::DriveSample) -> [f64; 5] {
    [
        s.velocity.abs(),
        s.acceleration.abs(),
        s.jerk.abs(),
        s.current.abs(),
        s.current_change.abs(),
    ]
}

/// Checks the rule of the search on the true run of `schedule`: at every sample, every quantity
/// is within its limit or no worse than holding the previous gains from the true state.
pub fn check_constraints(
    machine: &Machine,
    problem: &Problem,
    schedule: &Schedule,
) -> (Vec<Violation>, Exceedances) {
    let mut out = Vec::new();
    let mut exceed = Exceedances::default();
    let mut drives = machine.initial_states();
    for (k, q) in machine.trajectory.setpoints.iter().enumerate().skip(1) {
        for axis in Axis::ALL {
            let lim = &problem.limits()[axis];
            let drive = &machine.drives[axis];
            let mut held = drives[axis];
            let hold = quantities(&drive.step(&mut held, q[axis.index()], schedule[k - 1][axis]));
            let got =
                quantities(&drive.step(&mut drives[axis], q[axis.index()], schedule[k][axis]));
            for i in (0..5).filter(|&i| got[i] > lim.quantity[i]) {
                exceed.add(i);
            }
            for i in exceeds(lim, &got, &hold) {
                out.push(Violation {
                    sample: k,
                    axis,
                    quantity: QUANTITY_NAMES[i].to_string(),
                    value: got[i],
                    limit: lim.quantity[i],
                    holding: hold[i],
                });
            }
            if !lim.admits(schedule[k][axis]) {
                out.push(Violation {
                    sample: k,
                    axis,
                    quantity: "gain_range".into(),
                    value: schedule[k][axis].kp,
                    limit: lim.kp_range[1],
                    holding: schedule[k - 1][axis].kp,
                });
            }
        }
    }
    (out, exceed)
}

/// Final metrics of the true stitched run against REF.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Verification {
    pub reference: ErrorSummary,
    pub oga: ErrorSummary,
    /// `100·(REF − OGA)/REF` of mean |ε_C|.
    pub improvement_pct: f64,
    pub violations: Vec<Violation>,
    /// Samples over a limit, OGA run (allowed where holding is no better).
    pub oga_exceedances: Exceedances,
    /// Samples over a limit, REF run.
    pub reference_exceedances: Exceedances,
}

/// Simulates the stitched schedule and checks it.
pub fn verify(
    machine: &Machine,
    problem: &Problem,
    schedule: &Schedule,
    reference_run: &Run,
) -> (Run, Verification) {
    let run = machine.simulate(|k| schedule[k]);
    let cutting = &machine.trajectory.cutting;
    let reference = reference_run.contour_summary(cutting);
    let oga = run.contour_summary(cutting);
    let improvement_pct = crate::contour::improvement_pct(reference.mean_abs_um, oga.mean_abs_um);
    let (violations, oga_exceedances) = check_constraints(machine, problem, schedule);
    let constant = vec![problem.reference(); machine.trajectory.len()];
    let (_, reference_exceedances) = check_constraints(machine, problem, &constant);
    (
        run,
        Verification {
            reference,
            oga,
            improvement_pct,
            violations,
            oga_exceedances,
            reference_exceedances,
        },
    )
}
