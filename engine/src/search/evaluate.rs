//! Scoring the candidate combinations of one step (Eqs. 14–16), with two evaluators that share
//! one contract and one scoring function:
//!
//! - [`Separable`]: axes are dynamically independent (docs/model.md §3), so each axis is simulated once
//!   per *own* candidate over the horizon, and every combination is scored from those per-axis
//!   responses — FKT, contact point, distance — in parallel, in preallocated buffers.
//! - [`PerCombination`]: simulates every axis for every combination, as the paper does. It
//!   exists to prove the separable evaluator exact: both return bit-identical outcomes.

use super::candidates::{AxisLimits, Offsets, Problem};
use super::options::MAX_HORIZON;
use crate::axis::Gains;
use crate::axis::{Axis, PerAxis};
use crate::drive::{DriveParams, DriveSample, DriveState};
use crate::kinematics::{fkt, RotaryTrig};
use crate::trajectory::Machine;
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;

/// Simulated samples per response: the current sample `k`, the horizon `k+1 … k+N`, and `k+N+1`
/// for the central-difference feed direction at `k+N`.
const SLOTS: usize = MAX_HORIZON + 2;

/// The search state at step `k`: every drive's state after sample `k` and the gains in force, as
/// lattice offsets from `K*`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchState {
    /// Index of the last simulated sample.
    pub k: usize,
    pub drives: PerAxis<DriveState>,
    pub offsets: PerAxis<Offsets>,
}

/// What one step decided.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepOutcome {
    /// The step's sample `k`; the change applies from `k+1`.
    pub k: usize,
    /// Chosen change per axis, in steps of `δ0` (zero for untuned axes).
    pub levels: PerAxis<Offsets>,
    /// Cost `J = Σ ε_C²` of the choice over the horizon (Eq. 15), mm².
    pub cost: f64,
    /// Cost of holding the gains, mm².
    pub hold_cost: f64,
    /// Combinations scored.
    pub scored: u64,
    /// Combinations discarded by a constraint or a gain range.
    pub discarded: u64,
    /// A return step (docs/model.md §12): no cutting sample in the horizon, so the gains moved towards
    /// the restart point instead of being searched; `scored` and `discarded` are then 0.
    #[serde(default)]
    pub returning: bool,
}

/// What the steps of a search did, summed. Checkpoints and results carry it instead of a log of
/// every step, so their size does not grow with the segment.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tally {
    /// Steps taken, return steps included.
    pub steps: u64,
    /// Return steps (no cutting sample in the horizon, nothing scored).
    pub returning: u64,
    /// Combinations scored, over the searched steps.
    pub scored: u64,
    /// Combinations discarded by a constraint or a gain range, over the searched steps.
    pub discarded: u64,
}

impl Tally {
    pub fn add(&mut self, o: &StepOutcome) {
        self.steps += 1;
        self.returning += u64::from(o.returning);
        self.scored += o.scored;
        self.discarded += o.discarded;
    }

    /// The work of both.
    pub fn merged(self, other: Tally) -> Tally {
        Tally {
            steps: self.steps + other.steps,
            returning: self.returning + other.returning,
            scored: self.scored + other.scored,
            discarded: self.discarded + other.discarded,
        }
    }

    /// Steps that searched combinations.
    pub fn searched(&self) -> u64 {
        self.steps - self.returning
    }
}

/// One axis's response to one candidate over the horizon.
#[derive(Clone, Debug)]
pub(super) struct Response {
    gains: Gains,
    /// Inside the gain ranges and not worse than holding on any constraint (docs/model.md §7).
    pub(super) feasible: bool,
    /// Positions at `k, k+1, …, k+N+1`.
    position: [f64; SLOTS],
    /// Sine and cosine of the position (rotary axes only).
    sin: [f64; SLOTS],
    cos: [f64; SLOTS],
    /// `[|v|, |a|, |j|, |i|, |Δi|]` at `k+1 … k+N+1` (the last only for [`Response::advance`]).
    quantity: [[f64; 5]; MAX_HORIZON + 1],
    /// The sample `k` and the drive state this response was simulated from, and the state after
    /// its last sample `k+N+1`; `None` when it was not simulated (gains outside their range).
    from: Option<Simulated>,
}

/// Where a [`Response`] was simulated from, and where it left the drive.
#[derive(Clone, Copy, Debug)]
struct Simulated {
    k: usize,
    start: DriveState,
    end: DriveState,
}

impl Response {
    pub(super) fn new() -> Self {
        Response {
            gains: Gains { kp: 0.0, kf: 0.0 },
            feasible: false,
            position: [0.0; SLOTS],
            sin: [0.0; SLOTS],
            cos: [0.0; SLOTS],
            quantity: [[0.0; 5]; MAX_HORIZON + 1],
            from: None,
        }
    }

    /// `[|v|, |a|, |j|, |i|, |Δi|]` of a sample.
    fn quantities(sample: &DriveSample) -> [f64; 5] {
        [
            sample.velocity.abs(),
            sample.acceleration.abs(),
            sample.jerk.abs(),
            sample.current.abs(),
            sample.current_change.abs(),
        ]
    }

    /// Simulates `axis` on `drive` from `state` with `gains` held over the horizon after
    /// sample `k`.
    #[allow(clippy::too_many_arguments)]
    fn simulate(
        &mut self,
        machine: &Machine,
        drive: &DriveParams,
        axis: Axis,
        state: &DriveState,
        gains: Gains,
        k: usize,
        horizon: usize,
    ) {
        let setpoints = &machine.trajectory.setpoints;
        let last = setpoints.len() - 1;
        let i = axis.index();
        let mut s = *state;
        self.gains = gains;
        self.position[0] = s.prev_position;
        for j in 1..=horizon + 1 {
            let sample = drive.step(&mut s, setpoints[(k + j).min(last)][i], gains);
            self.position[j] = sample.position;
            self.quantity[j - 1] = Self::quantities(&sample);
        }
        self.from = Some(Simulated {
            k,
            start: *state,
            end: s,
        });
        if axis.is_rotary() {
            for j in 0..=horizon + 1 {
                let (sin, cos) = self.position[j].sin_cos();
                self.sin[j] = sin;
                self.cos[j] = cos;
            }
        }
    }

    /// This response, simulated from sample `k − 1`, made the response from `state` at `k` with
    /// the same gains: shifted by one sample, and one more sample simulated at its end. That is
    /// what [`Response::simulate`] from `state` gives, bit for bit, when `state` is where its
    /// first sample left the drive, which this checks (one drive step); otherwise it changes
    /// nothing and returns `false`. The receding horizon makes this the common case: the gains
    /// chosen at one step are the next step's holding candidate.
    fn advance(
        &mut self,
        machine: &Machine,
        drive: &DriveParams,
        axis: Axis,
        state: &DriveState,
        k: usize,
        horizon: usize,
    ) -> bool {
        let Some(from) = self.from.filter(|from| from.k + 1 == k) else {
            return false;
        };
        let setpoints = &machine.trajectory.setpoints;
        let last = setpoints.len() - 1;
        let i = axis.index();
        let mut first = from.start;
        drive.step(&mut first, setpoints[k.min(last)][i], self.gains);
        if !first.same_bits(state) {
            return false;
        }
        self.position.copy_within(1..=horizon + 1, 0);
        self.quantity.copy_within(1..=horizon, 0);
        let mut s = from.end;
        let sample = drive.step(
            &mut s,
            setpoints[(k + horizon + 1).min(last)][i],
            self.gains,
        );
        self.position[horizon + 1] = sample.position;
        self.quantity[horizon] = Self::quantities(&sample);
        if axis.is_rotary() {
            self.sin.copy_within(1..=horizon + 1, 0);
            self.cos.copy_within(1..=horizon + 1, 0);
            let (sin, cos) = self.position[horizon + 1].sin_cos();
            self.sin[horizon + 1] = sin;
            self.cos[horizon + 1] = cos;
        }
        self.from = Some(Simulated {
            k,
            start: *state,
            end: s,
        });
        true
    }

    /// Simulates the candidate `levels` of `axis` on `drive` from `state` when its gains lie
    /// in the admissible ranges (Eq. 20); otherwise only records the gains, and
    /// [`Response::check_against`] will discard it.
    pub(super) fn candidate(
        &mut self,
        machine: &Machine,
        drive: &DriveParams,
        problem: &Problem,
        axis: Axis,
        state: &SearchState,
        levels: Offsets,
    ) {
        let gains = problem.gains_at(axis, shifted(state.offsets[axis], levels));
        if problem.limits()[axis].admits(gains) {
            self.simulate(
                machine,
                drive,
                axis,
                &state.drives[axis],
                gains,
                state.k,
                problem.options().horizon,
            );
        } else {
            self.gains = gains;
            self.from = None;
        }
    }

    /// docs/model.md §7: discarded if some quantity exceeds its limit *and* what holding gives there.
    pub(super) fn check_against(&mut self, hold: &Response, limits: &AxisLimits, horizon: usize) {
        self.feasible = limits.admits(self.gains)
            && (0..horizon).all(|j| {
                (0..5).all(|q| {
                    let v = self.quantity[j][q];
                    !(v > limits.quantity[q] && v > hold.quantity[j][q])
                })
            });
    }
}

/// Walks the simulated contact points of one combination over the cutting samples `k+1 … k+N`,
/// from one response per axis: `visit(j, sample, C_C)` for each, in order, until it returns
/// `false`. Every evaluator's costs come from this one walk.
#[inline]
fn walk_contacts(
    machine: &Machine,
    k: usize,
    horizon: usize,
    picks: [&Response; 5],
    mut visit: impl FnMut(usize, usize, &Vector3<f64>) -> bool,
) {
    let table = machine.profile.table_height_mm;
    let [x, y, z, a, c] = picks;
    let pose = |j: usize| {
        let trig = RotaryTrig {
            sin_a: a.sin[j],
            cos_a: a.cos[j],
            sin_c: c.sin[j],
            cos_c: c.cos[j],
        };
        fkt(table, [x.position[j], y.position[j], z.position[j]], trig)
    };
    let reference = &machine.reference;
    let cutting = &machine.trajectory.cutting;
    let (mut before, mut here) = (pose(0), pose(1));
    for j in 1..=horizon {
        let after = pose(j + 1);
        let sample = k + j;
        if sample < cutting.len() && cutting[sample] {
            let cc = reference.simulated_contact(
                &machine.tool,
                sample,
                &before.cl,
                &here.cl,
                &after.cl,
                &here.u,
            );
            if !visit(j, sample, &cc) {
                return;
            }
        }
        before = here;
        here = after;
    }
}

/// Cost of one combination (Eq. 15): `Σ ε_C²` over the cutting samples `k+1 … k+N`. Every
/// evaluator calls this, so their costs are bit-identical. The sum stops as soon as it exceeds
/// `bound` (a cost already beaten), returning that partial sum: such a combination cannot be the
/// arg-min, so the choice and its cost are unchanged.
#[inline]
pub(super) fn score(
    machine: &Machine,
    k: usize,
    horizon: usize,
    picks: [&Response; 5],
    bound: f64,
) -> f64 {
    let mut cost = 0.0;
    walk_contacts(machine, k, horizon, picks, |_, sample, cc| {
        let e = machine.reference.contour_error(cc, sample, machine.window);
        cost += e * e;
        cost <= bound
    });
    cost
}

/// Components per horizon slot of [`offsets`].
pub(super) const OFFSET_DIMS: usize = 3;

/// The contact-point offsets from the reference path of one combination (`|offset| = |ε_C|`),
/// `[x, y, z]` per horizon slot `1 … N` (zero where not cutting).
pub(super) fn offsets(
    machine: &Machine,
    k: usize,
    horizon: usize,
    picks: [&Response; 5],
) -> [f64; OFFSET_DIMS * MAX_HORIZON] {
    let mut out = [0.0; OFFSET_DIMS * MAX_HORIZON];
    walk_contacts(machine, k, horizon, picks, |j, sample, cc| {
        let r = machine.reference.contour_offset(cc, sample, machine.window);
        out[OFFSET_DIMS * (j - 1)..OFFSET_DIMS * j].copy_from_slice(r.as_slice());
        true
    });
    out
}

/// Ranking of a scored combination: cost, then smallest `Σ|δ|`, then lexicographic order.
#[derive(Clone, Copy, Debug)]
pub(super) struct Ranked {
    pub(super) cost: f64,
    pub(super) level_sum: u32,
    pub(super) index: usize,
}

pub(super) fn rank(a: &Ranked, b: &Ranked) -> Ordering {
    a.cost
        .total_cmp(&b.cost)
        .then(a.level_sum.cmp(&b.level_sum))
        .then(a.index.cmp(&b.index))
}

/// The outcome of a step from the winning combination.
pub(super) fn outcome(
    problem: &Problem,
    k: usize,
    best: Option<Ranked>,
    hold_cost: f64,
    scored: u64,
    discarded: u64,
) -> StepOutcome {
    let mut levels = PerAxis::from_fn(|_| [0, 0]);
    let best = best.expect("holding is always feasible");
    let mut picks = [0; 5];
    problem.decode(best.index, &mut picks);
    for (slot, &axis) in problem.tuned().iter().enumerate() {
        levels[axis] = problem.candidates().levels[picks[slot]];
    }
    StepOutcome {
        k,
        levels,
        cost: best.cost,
        hold_cost,
        scored,
        discarded,
        returning: false,
    }
}

/// The contract of an evaluator: the best change at a state.
pub trait Evaluator {
    fn evaluate(
        &mut self,
        machine: &Machine,
        problem: &Problem,
        state: &SearchState,
    ) -> StepOutcome;
}

/// Lattice point of a candidate: the current offsets plus the candidate's levels.
#[inline]
pub fn shifted(current: Offsets, levels: Offsets) -> Offsets {
    [current[0] + levels[0], current[1] + levels[1]]
}

/// The fast, exact evaluator (docs/model.md §8).
pub struct Separable {
    /// Per model (the machine's own first, then the problem's training models), per axis: one
    /// response per own candidate (tuned) or the hold response only (untuned).
    banks: Vec<PerAxis<Vec<Response>>>,
    level_sums: Vec<u32>,
}

impl Separable {
    pub fn new(problem: &Problem) -> Self {
        let n = problem.candidates().len();
        let bank = || {
            PerAxis::from_fn(|a| {
                let count = if problem.is_tuned(a) { n } else { 1 };
                (0..count).map(|_| Response::new()).collect()
            })
        };
        Separable {
            banks: (0..=problem.training().len()).map(|_| bank()).collect(),
            level_sums: problem.candidates().level_sum.clone(),
        }
    }
}

impl Separable {
    /// Simulates every tuned axis's own candidates (and every untuned axis's hold) over the
    /// horizon on every model, each from the nominal state, and marks the candidates feasible
    /// on the machine's own model (docs/model.md §7).
    pub(super) fn simulate_banks(
        &mut self,
        machine: &Machine,
        problem: &Problem,
        state: &SearchState,
    ) {
        let horizon = problem.options().horizon;
        let hold_index = problem.candidates().hold;
        for (model, banks) in self.banks.iter_mut().enumerate() {
            let drives = match model {
                0 => &machine.drives,
                m => &problem.training()[m - 1],
            };
            for axis in Axis::ALL {
                let tuned = problem.is_tuned(axis);
                let bank = &mut banks[axis];
                let hold = if tuned { hold_index } else { 0 };
                // Holding now is keeping what the last step chose: its response, advanced.
                let hold_gains = problem.gains_at(axis, state.offsets[axis]);
                let advanced = bank
                    .iter()
                    .find(|r| r.from.is_some() && r.gains == hold_gains)
                    .cloned()
                    .filter(|_| problem.limits()[axis].admits(hold_gains))
                    .and_then(|mut r| {
                        r.advance(
                            machine,
                            &drives[axis],
                            axis,
                            &state.drives[axis],
                            state.k,
                            horizon,
                        )
                        .then_some(r)
                    });
                bank.par_iter_mut().enumerate().for_each(|(c, r)| {
                    if c == hold && advanced.is_some() {
                        return;
                    }
                    let levels = if tuned {
                        problem.candidates().levels[c]
                    } else {
                        [0, 0]
                    };
                    r.candidate(machine, &drives[axis], problem, axis, state, levels);
                });
                if let Some(r) = advanced {
                    bank[hold] = r;
                }
                if model == 0 {
                    let hold_response = bank[hold].clone();
                    for r in bank.iter_mut() {
                        r.check_against(&hold_response, &problem.limits()[axis], horizon);
                    }
                }
            }
        }
    }

    /// The response of every axis on the machine's own model for candidate `picks[slot]` of
    /// each tuned axis (in slot order), the hold response for every untuned one.
    pub(super) fn picked(&self, problem: &Problem, picks: &[usize; 5]) -> [&Response; 5] {
        self.picked_on(0, problem, picks)
    }

    /// [`Separable::picked`] on model `model` (0: the machine's own).
    fn picked_on(&self, model: usize, problem: &Problem, picks: &[usize; 5]) -> [&Response; 5] {
        let banks = &self.banks[model];
        let mut slot = 0;
        Axis::ALL.map(|axis| {
            if problem.is_tuned(axis) {
                let r = &banks[axis][picks[slot]];
                slot += 1;
                r
            } else {
                &banks[axis][0]
            }
        })
    }

    /// The cost of combination `picks`: [`score`] on the machine's own model or, with training
    /// models, its mean over all models (`preset: robust`). The sum stops once the mean is
    /// above `bound`, as [`score`]'s does: the cost is then infinite, never the arg-min nor a
    /// tie of it (the whole mean is at least the partial one). A mean equal to `bound` is summed
    /// whole, so a tie is broken by the ranking, not by where the sum was cut.
    pub(super) fn cost(
        &self,
        machine: &Machine,
        problem: &Problem,
        k: usize,
        picks: &[usize; 5],
        bound: f64,
    ) -> f64 {
        let horizon = problem.options().horizon;
        let models = self.banks.len();
        if models == 1 {
            return score(machine, k, horizon, self.picked(problem, picks), bound);
        }
        let n = models as f64;
        let mut total = 0.0;
        for model in 0..models {
            let picked = self.picked_on(model, problem, picks);
            let budget = bound * n - total;
            let mut part = score(machine, k, horizon, picked, budget);
            if part > budget && (total + part) / n <= bound {
                // Cut where the product `bound · n` rounded below the sum: the whole sum decides.
                part = score(machine, k, horizon, picked, f64::INFINITY);
            }
            total += part;
            if total / n > bound {
                return f64::INFINITY;
            }
        }
        total / n
    }

    /// Combinations whose every response is feasible (the exact search scores exactly these).
    pub(super) fn feasible_combinations(&self, problem: &Problem) -> u64 {
        problem
            .tuned()
            .iter()
            .map(|&a| self.banks[0][a].iter().filter(|r| r.feasible).count() as u64)
            .product()
    }

    /// `Σ|δ|` of the combination `picks`.
    pub(super) fn level_sum(&self, problem: &Problem, picks: &[usize; 5]) -> u32 {
        picks[..problem.tuned().len()]
            .iter()
            .map(|&c| self.level_sums[c])
            .sum()
    }

    /// Holding every gain, scored and ranked: the combination every step can fall back on.
    pub(super) fn hold(&self, machine: &Machine, problem: &Problem, k: usize) -> Ranked {
        let picks = [problem.candidates().hold; 5];
        Ranked {
            cost: self.cost(machine, problem, k, &picks, f64::INFINITY),
            level_sum: self.level_sum(problem, &picks),
            index: problem.encode(&picks),
        }
    }

    /// The best of `seed` and the combinations `indices` yields (each a combination index and
    /// its picks), and how many of those were feasible and scored. Each rayon chunk starts from
    /// `seed` (a combination already scored, e.g. holding) and keeps its best so far as the bound
    /// of its next scores: a score cut at the bound exceeds a cost already found, so the choice
    /// and its cost are those of scoring every combination whole, only sooner.
    pub(super) fn best_of<I>(
        &self,
        machine: &Machine,
        problem: &Problem,
        k: usize,
        seed: Ranked,
        indices: I,
    ) -> (Ranked, u64)
    where
        I: IndexedParallelIterator<Item = (usize, [usize; 5])>,
    {
        indices
            .with_min_len(64)
            .fold(
                || (seed, 0u64),
                |(best, n), (index, picks)| {
                    let chosen = self.picked(problem, &picks);
                    if !chosen.iter().all(|r| r.feasible) {
                        return (best, n);
                    }
                    let bound = best.cost;
                    let r = Ranked {
                        cost: self.cost(machine, problem, k, &picks, bound),
                        level_sum: self.level_sum(problem, &picks),
                        index,
                    };
                    (better(best, r), n + 1)
                },
            )
            .reduce(|| (seed, 0), |(a, na), (b, nb)| (better(a, b), na + nb))
    }
}

/// The better of a best so far and a new ranking (the earlier one on a tie).
fn better(best: Ranked, r: Ranked) -> Ranked {
    if rank(&r, &best).is_lt() {
        r
    } else {
        best
    }
}

impl Evaluator for Separable {
    fn evaluate(
        &mut self,
        machine: &Machine,
        problem: &Problem,
        state: &SearchState,
    ) -> StepOutcome {
        let k = state.k;
        self.simulate_banks(machine, problem, state);
        let combos = problem.combinations();
        let hold = self.hold(machine, problem, k);
        let (best, scored) = self.best_of(
            machine,
            problem,
            k,
            hold,
            (0..combos).into_par_iter().map(|index| {
                let mut picks = [0; 5];
                problem.decode(index, &mut picks);
                (index, picks)
            }),
        );
        outcome(
            problem,
            k,
            Some(best),
            hold.cost,
            scored,
            combos as u64 - scored,
        )
    }
}

/// The paper's evaluator: every combination simulates every axis.
pub struct PerCombination;

impl Evaluator for PerCombination {
    fn evaluate(
        &mut self,
        machine: &Machine,
        problem: &Problem,
        state: &SearchState,
    ) -> StepOutcome {
        let (k, horizon) = (state.k, problem.options().horizon);
        // The hold responses are the reference of the constraint rule (docs/model.md §7).
        let holds: Vec<Response> = Axis::ALL
            .iter()
            .map(|&a| {
                let mut r = Response::new();
                r.simulate(
                    machine,
                    &machine.drives[a],
                    a,
                    &state.drives[a],
                    problem.gains_at(a, state.offsets[a]),
                    k,
                    horizon,
                );
                r
            })
            .collect();
        let level_sums = &problem.candidates().level_sum;
        let combos = problem.combinations();
        let results: Vec<Option<Ranked>> = (0..combos)
            .into_par_iter()
            .map_init(
                || {
                    Box::new([
                        Response::new(),
                        Response::new(),
                        Response::new(),
                        Response::new(),
                        Response::new(),
                    ])
                },
                |scratch, index| {
                    let mut picks = [0; 5];
                    problem.decode(index, &mut picks);
                    let mut slot = 0;
                    let mut level_sum = 0;
                    for (i, &axis) in Axis::ALL.iter().enumerate() {
                        let levels = if problem.is_tuned(axis) {
                            let c = picks[slot];
                            slot += 1;
                            level_sum += level_sums[c];
                            problem.candidates().levels[c]
                        } else {
                            [0, 0]
                        };
                        let r = &mut scratch[i];
                        r.candidate(machine, &machine.drives[axis], problem, axis, state, levels);
                        r.check_against(&holds[i], &problem.limits()[axis], horizon);
                        if !r.feasible {
                            return None;
                        }
                    }
                    let picks = [
                        &scratch[0],
                        &scratch[1],
                        &scratch[2],
                        &scratch[3],
                        &scratch[4],
                    ];
                    Some(Ranked {
                        cost: score(machine, k, horizon, picks, f64::INFINITY),
                        level_sum,
                        index,
                    })
                },
            )
            .collect();
        let scored = results.iter().flatten().count() as u64;
        let best = results.into_iter().flatten().min_by(rank);
        let discarded = combos as u64 - scored;
        let hold_cost = score(
            machine,
            k,
            horizon,
            [&holds[0], &holds[1], &holds[2], &holds[3], &holds[4]],
            f64::INFINITY,
        );
        outcome(problem, k, best, hold_cost, scored, discarded)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contour::Window;
    use crate::plan::plan;
    use crate::profile::MachineProfile;
    use crate::trajectory::Trajectory;
    use crate::wave::{self, WaveOptions};

    fn wave_machine() -> Machine {
        let options = WaveOptions::default();
        let profile = MachineProfile::mikron_ucp710();
        let trajectory = Trajectory::from_plan(plan(&profile, &wave::toolpath(&options)).unwrap());
        Machine::new(
            profile,
            wave::tool(&options),
            Window {
                behind: 50,
                ahead: 25,
            },
            trajectory,
        )
    }

    fn same_bits(a: &Response, b: &Response, horizon: usize) -> bool {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        bits(&a.position[..=horizon + 1]) == bits(&b.position[..=horizon + 1])
            && bits(&a.sin[..=horizon + 1]) == bits(&b.sin[..=horizon + 1])
            && bits(&a.cos[..=horizon + 1]) == bits(&b.cos[..=horizon + 1])
            && (0..=horizon).all(|j| bits(&a.quantity[j]) == bits(&b.quantity[j]))
    }

    /// The receding horizon's shortcut: the response chosen at `k`, advanced, is the hold
    /// response simulated afresh at `k + 1`, bit for bit; from any other state it refuses.
    #[test]
    fn an_advanced_response_is_the_one_simulated_a_sample_later() {
        let machine = wave_machine();
        let horizon = 25;
        let gains = Gains { kp: 3.1, kf: 0.83 };
        for axis in [Axis::Y, Axis::A] {
            let drive = &machine.drives[axis];
            let setpoints = &machine.trajectory.setpoints;
            let mut state = drive.at_rest(setpoints[0][axis.index()]);
            for q in &setpoints[1..=400] {
                drive.step(&mut state, q[axis.index()], gains);
            }
            let k = 400;
            let mut chosen = Response::new();
            chosen.simulate(&machine, drive, axis, &state, gains, k, horizon);
            let mut next = state;
            drive.step(&mut next, setpoints[k + 1][axis.index()], gains);
            let mut fresh = Response::new();
            fresh.simulate(&machine, drive, axis, &next, gains, k + 1, horizon);

            let mut advanced = chosen.clone();
            assert!(advanced.advance(&machine, drive, axis, &next, k + 1, horizon));
            assert!(same_bits(&advanced, &fresh, horizon), "{axis:?}");

            let mut elsewhere = chosen.clone();
            assert!(!elsewhere.advance(&machine, drive, axis, &state, k + 1, horizon));
            assert!(!elsewhere.advance(&machine, drive, axis, &next, k + 2, horizon));
            assert!(
                same_bits(&elsewhere, &chosen, horizon),
                "a refused advance changes nothing"
            );
        }
    }
}
