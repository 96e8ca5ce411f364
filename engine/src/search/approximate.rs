//! Approximate evaluators, for problems too large to score every combination (five tuned axes
//! with `both`: 25⁵ ≈ 9.8 M combinations per step). Both start from the exact separable
//! responses and score their final candidates with the exact cost (Eq. 15), so a step's reported
//! cost is always a true cost; what they give up is the guarantee of the arg-min. A job that
//! runs one measures its gap to the exact search (`super::approximation`).
//!
//! - [`Coordinate`]: pairwise block-coordinate descent from holding.
//! - [`Surrogate`]: a pairwise-quadratic model of the contact-point offsets, minimised exactly by
//!   branch and bound, its best few combinations rescored exactly.

use super::candidates::Problem;
use super::evaluate::{
    offsets, outcome, rank, Evaluator, Ranked, SearchState, Separable, StepOutcome, OFFSET_DIMS,
};
use super::options::MAX_HORIZON;
use crate::trajectory::Machine;
use rayon::prelude::*;

/// Sweeps of [`Coordinate`] at most; it stops earlier once a sweep moves no pair.
pub const MAX_SWEEPS: usize = 6;

/// Pairwise block-coordinate descent on the separable responses. From holding, each pair of
/// tuned axes in turn tries all its candidate pairs with the other axes fixed, and the best
/// combination so far (cost, then `Σ|δ|`, then lexicographic order, as the exact search ranks)
/// moves there; sweeps over all pairs repeat until one moves nothing, at most [`MAX_SWEEPS`].
/// Each step scores at most `MAX_SWEEPS · C(m, 2) · n²` combinations of `n^m` (five axes,
/// `both`: 37 500 of 9.8 M). Never worse than holding, never better than the exact arg-min.
pub struct Coordinate {
    banks: Separable,
}

impl Coordinate {
    pub fn new(problem: &Problem) -> Self {
        Coordinate {
            banks: Separable::new(problem),
        }
    }
}

impl Evaluator for Coordinate {
    fn evaluate(
        &mut self,
        machine: &Machine,
        problem: &Problem,
        state: &SearchState,
    ) -> StepOutcome {
        let k = state.k;
        let banks = &mut self.banks;
        banks.simulate_banks(machine, problem, state);
        let n = problem.candidates().len();
        let m = problem.tuned().len();
        let mut picks = [problem.candidates().hold; 5];
        let hold = banks.hold(machine, problem, k);
        let mut best = hold;
        // Each block is a pair of slots, or the one slot when a single axis is tuned.
        let blocks: Vec<(usize, usize)> = if m == 1 {
            vec![(0, 0)]
        } else {
            (0..m)
                .flat_map(|i| (i + 1..m).map(move |j| (i, j)))
                .collect()
        };
        let mut scored = 1u64;
        for _ in 0..MAX_SWEEPS {
            let mut moved = false;
            for &(i, j) in &blocks {
                let size = if i == j { n } else { n * n };
                let base = picks;
                let (found, feasible) = banks.best_of(
                    machine,
                    problem,
                    k,
                    best,
                    (0..size).into_par_iter().map(|c| {
                        let mut p = base;
                        p[i] = c / n % n;
                        p[j] = c % n;
                        (problem.encode(&p), p)
                    }),
                );
                scored += feasible;
                if rank(&found, &best).is_lt() {
                    best = found;
                    problem.decode(best.index, &mut picks);
                    moved = true;
                }
            }
            if !moved {
                break;
            }
        }
        let discarded = problem.combinations() as u64 - banks.feasible_combinations(problem);
        outcome(problem, k, Some(best), hold.cost, scored, discarded)
    }
}

/// Combinations of the model's minimum that [`Surrogate`] rescores with the exact cost.
pub const RESCORED: usize = 8;

/// The surrogate search. A candidate moves the axes by µm, so over the horizon (slots
/// `j = 1 … N`) the offset `r_j` of the simulated contact point from its nearest reference point
/// (a 3-vector, `|r_j| = |ε_C|`, `ReferencePath::contour_offset`) is additive in the axes to
/// first order: with `r⁰_j` the offset of holding and `d_{s,c,j}` its change when only tuned axis
/// `s` takes candidate `c`,
///
/// `J(c) ≈ Σ_j |r⁰_j + Σ_s d_{s,c_s,j}|² = Σ |r⁰|² + Σ_s U_s(c_s) + Σ_{s<t} P_st(c_s, c_t)`,
///
/// with `U_s(c) = 2 r⁰·d_{s,c} + d_{s,c}·d_{s,c}` and `P_st(c, c') = 2 d_{s,c}·d_{t,c'}` (dot
/// products over slots and components). The signed `ε_C` itself is not additive: a distance to a
/// curve in space has two perpendicular components. That needs `m·n + 1` horizon walks instead
/// of `n^m` scores. The model is minimised exactly over the feasible candidates by a depth-first
/// branch and bound (the bound adds, for every axis still open, its best `U + P` against the axes
/// fixed so far, and the smallest entry of each open pair's table); its [`RESCORED`] best
/// combinations and holding are scored exactly, and the exact ranking picks among them. Never
/// worse than holding.
pub struct Surrogate {
    banks: Separable,
    /// Model leaves (complete combinations) evaluated, over all steps: against the feasible
    /// combinations, what the branch and bound leaves to enumerate.
    pub leaves: u64,
    /// Feasible combinations, over all steps.
    pub feasible: u64,
}

impl Surrogate {
    pub fn new(problem: &Problem) -> Self {
        Surrogate {
            banks: Separable::new(problem),
            leaves: 0,
            feasible: 0,
        }
    }
}

/// Contact-point offsets over the horizon, `[x, y, z]` per slot.
type Offsets = [f64; OFFSET_DIMS * MAX_HORIZON];

/// The pairwise-quadratic model of one step: `m` tuned slots of `n` candidates.
struct Model {
    m: usize,
    n: usize,
    /// `U_s(c)` at `s·n + c`; `+∞` for an infeasible candidate.
    unary: Vec<f64>,
    /// `P_st(c, c')` at `(pair(s, t)·n + c)·n + c'`.
    pairs: Vec<f64>,
    /// The smallest feasible entry of each pair's table.
    pair_min: Vec<f64>,
}

impl Model {
    fn pair(&self, s: usize, t: usize) -> usize {
        // Pairs (s, t), s < t, in row order.
        s * (2 * self.m - s - 1) / 2 + (t - s - 1)
    }

    /// The model from the offsets of holding `r0` (its first `OFFSET_DIMS·N` values) and the
    /// change `d[s·n + c]` of each slot's each candidate (`None`: infeasible).
    fn new(m: usize, n: usize, r0: &[f64], d: &[Option<Offsets>]) -> Model {
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let h = r0.len();
        let unary = d
            .iter()
            .map(|d| {
                d.map_or(f64::INFINITY, |d| {
                    2.0 * dot(r0, &d[..h]) + dot(&d[..h], &d[..h])
                })
            })
            .collect();
        let mut model = Model {
            m,
            n,
            unary,
            pairs: vec![0.0; m * (m.saturating_sub(1)) / 2 * n * n],
            pair_min: vec![0.0; m * (m.saturating_sub(1)) / 2],
        };
        for s in 0..m {
            for t in s + 1..m {
                let p = model.pair(s, t);
                let mut min = f64::INFINITY;
                for c in 0..n {
                    for c2 in 0..n {
                        // An infeasible candidate's unary term is +∞ already.
                        if let (Some(a), Some(b)) = (&d[s * n + c], &d[t * n + c2]) {
                            let v = 2.0 * dot(&a[..h], &b[..h]);
                            min = min.min(v);
                            model.pairs[(p * n + c) * n + c2] = v;
                        }
                    }
                }
                model.pair_min[p] = if min.is_finite() { min } else { 0.0 };
            }
        }
        model
    }
}

/// The smallest model costs found so far, ascending (cost, then index), at most [`RESCORED`].
#[derive(Default)]
struct Best {
    items: Vec<(f64, usize)>,
}

impl Best {
    fn threshold(&self) -> f64 {
        if self.items.len() < RESCORED {
            f64::INFINITY
        } else {
            self.items[RESCORED - 1].0
        }
    }

    fn push(&mut self, cost: f64, index: usize) {
        if cost > self.threshold() {
            return;
        }
        let at = self
            .items
            .partition_point(|&(c, i)| c.total_cmp(&cost).then(i.cmp(&index)).is_lt());
        self.items.insert(at, (cost, index));
        self.items.truncate(RESCORED);
    }

    fn merged(mut self, other: Best) -> Best {
        for (c, i) in other.items {
            self.push(c, i);
        }
        self
    }
}

/// Whether a subtree whose bound is `bound` cannot hold a combination below `threshold`. The
/// bound sums the same terms in another order than a leaf does, so it may round above a leaf's
/// cost; the margin keeps such a leaf, so the best list, and the choice, do not depend on how
/// the first axis's candidates are split over the threads.
fn beyond(bound: f64, threshold: f64) -> bool {
    bound - threshold > 1e-9 * (bound.abs() + threshold.abs())
}

/// Depth-first branch and bound over slots `depth … m`: `acc` is the model cost of the slots
/// fixed so far, `open[t·n + c]` the pair terms of the open slot `t`'s candidate `c` against them.
fn branch(
    model: &Model,
    depth: usize,
    index: usize,
    acc: f64,
    open: &[f64],
    best: &mut Best,
    leaves: &mut u64,
) {
    let (m, n) = (model.m, model.n);
    if depth + 1 == m {
        for c in 0..n {
            let u = model.unary[depth * n + c];
            if u.is_finite() {
                *leaves += 1;
                best.push(acc + u + open[depth * n + c], index * n + c);
            }
        }
        return;
    }
    let mut next = open.to_vec();
    for c in 0..n {
        let u = model.unary[depth * n + c];
        if !u.is_finite() {
            continue;
        }
        let here = acc + u + open[depth * n + c];
        let mut bound = here;
        for t in depth + 1..m {
            let p = model.pair(depth, t);
            let mut min = f64::INFINITY;
            for c2 in 0..n {
                let v = open[t * n + c2] + model.pairs[(p * n + c) * n + c2];
                next[t * n + c2] = v;
                min = min.min(model.unary[t * n + c2] + v);
            }
            bound += min;
            for t2 in t + 1..m {
                bound += model.pair_min[model.pair(t, t2)];
            }
        }
        if beyond(bound, best.threshold()) {
            continue;
        }
        branch(model, depth + 1, index * n + c, here, &next, best, leaves);
    }
}

impl Evaluator for Surrogate {
    fn evaluate(
        &mut self,
        machine: &Machine,
        problem: &Problem,
        state: &SearchState,
    ) -> StepOutcome {
        let (k, horizon) = (state.k, problem.options().horizon);
        let banks = &mut self.banks;
        banks.simulate_banks(machine, problem, state);
        let banks = &*banks;
        let (n, m, hold) = (
            problem.candidates().len(),
            problem.tuned().len(),
            problem.candidates().hold,
        );
        let hold_picks = [hold; 5];
        let r0 = offsets(machine, k, horizon, banks.picked(problem, &hold_picks));
        // The offset change of each tuned slot's each candidate, the others holding.
        let d: Vec<Option<Offsets>> = (0..m * n)
            .into_par_iter()
            .map(|sc| {
                let mut p = hold_picks;
                p[sc / n] = sc % n;
                let picked = banks.picked(problem, &p);
                picked.iter().all(|r| r.feasible).then(|| {
                    let mut e = offsets(machine, k, horizon, picked);
                    for (e, r0) in e.iter_mut().zip(&r0) {
                        *e -= r0;
                    }
                    e
                })
            })
            .collect();
        let model = Model::new(m, n, &r0[..OFFSET_DIMS * horizon], &d);
        // The first slot's candidates in parallel, each with its own best list.
        let (best, leaves) = (0..n)
            .into_par_iter()
            .map(|c| {
                let (mut best, mut leaves) = (Best::default(), 0u64);
                let u = model.unary[c];
                if u.is_finite() {
                    let mut open = vec![0.0; m * n];
                    if m == 1 {
                        leaves += 1;
                        best.push(u, c);
                    } else {
                        for t in 1..m {
                            let p = model.pair(0, t);
                            open[t * n..(t + 1) * n].copy_from_slice(
                                &model.pairs[(p * n + c) * n..(p * n + c + 1) * n],
                            );
                        }
                        branch(&model, 1, c, u, &open, &mut best, &mut leaves);
                    }
                }
                (best, leaves)
            })
            .reduce(
                || (Best::default(), 0),
                |(a, la), (b, lb)| (a.merged(b), la + lb),
            );
        self.leaves += leaves;
        let feasible = banks.feasible_combinations(problem);
        self.feasible += feasible;
        // The exact ranking among the model's best and holding.
        let hold = banks.hold(machine, problem, k);
        let mut chosen = hold;
        for &(_, index) in best.items.iter().filter(|&&(_, i)| i != hold.index) {
            let mut picks = [0; 5];
            problem.decode(index, &mut picks);
            // Cut at the cost to beat, as `Separable::best_of` does: the choice is the same.
            let r = Ranked {
                cost: banks.cost(machine, problem, k, &picks, chosen.cost),
                level_sum: banks.level_sum(problem, &picks),
                index,
            };
            if rank(&r, &chosen).is_lt() {
                chosen = r;
            }
        }
        let scored = (m * n + 1 + best.items.len()) as u64;
        let discarded = problem.combinations() as u64 - feasible;
        outcome(problem, k, Some(chosen), hold.cost, scored, discarded)
    }
}
