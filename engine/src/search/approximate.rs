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
/// fixed so far plus its tail, the least its pairs with the later open axes can add); its
/// [`RESCORED`] best combinations and holding are scored exactly, and the exact ranking picks
/// among them. Never worse than holding.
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
    /// `T_s(c) = Σ_{t>s} min_{c'} P_st(c, c')` at `s·n + c`, the minimum over `t`'s feasible
    /// candidates: the least the pairs of slot `s` with every later slot can add once `s`
    /// takes `c`, whatever those take.
    tail: Vec<f64>,
    /// `U_s(c) + T_s(c)` at `s·n + c`.
    unary_tail: Vec<f64>,
}

impl Model {
    /// The [`RESCORED`]-th smallest model cost among holding and the combinations that change
    /// one slot (`hold`: the holding candidate), +∞ when there are fewer. Those are leaves
    /// whose cost is their unary term alone (every other term is a product with a zero
    /// change), so the [`RESCORED`] best leaves of all cost no more: every subtree may prune
    /// against it from its first node on, and the best list comes out the same. The relative
    /// margin covers a sum that rounds otherwise.
    fn ceiling(&self, hold: usize) -> f64 {
        let mut costs: Vec<f64> = std::iter::once(0.0)
            .chain(
                (0..self.m * self.n)
                    .filter(|sc| sc % self.n != hold)
                    .map(|sc| self.unary[sc]),
            )
            .filter(|u| u.is_finite())
            .collect();
        if costs.len() < RESCORED {
            return f64::INFINITY;
        }
        costs.sort_by(f64::total_cmp);
        let c = costs[RESCORED - 1];
        c + 1e-9 * c.abs()
    }

    /// The [`RESCORED`] least model costs of all feasible combinations (`hold`: the holding
    /// candidate, for [`Model::ceiling`]), and the leaves evaluated: the first slot's
    /// candidates in parallel, each with its own best list, each a [`branch`] below it.
    fn least(&self, hold: usize) -> (Best, u64) {
        let (m, n) = (self.m, self.n);
        let ceiling = self.ceiling(hold);
        (0..n)
            .into_par_iter()
            .map(|c| {
                let (mut best, mut leaves) = (Best::under(ceiling), 0u64);
                let u = self.unary[c];
                if u.is_finite() {
                    if m == 1 {
                        leaves += 1;
                        best.push(u, c);
                    } else {
                        // One block of open pair terms per depth (`branch`); depth 1's from here.
                        let mut stack = vec![0.0; m * m * n];
                        let open = &mut stack[m * n..2 * m * n];
                        for t in 1..m {
                            let p = self.pair(0, t);
                            open[t * n..(t + 1) * n]
                                .copy_from_slice(&self.pairs[(p * n + c) * n..(p * n + c + 1) * n]);
                        }
                        branch(self, 1, c, u, &mut stack, &mut best, &mut leaves);
                    }
                }
                (best, leaves)
            })
            .reduce(
                || (Best::default(), 0),
                |(a, la), (b, lb)| (a.merged(b), la + lb),
            )
    }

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
            tail: vec![0.0; m * n],
            unary_tail: Vec::new(),
        };
        for s in 0..m {
            for t in s + 1..m {
                let p = model.pair(s, t);
                for c in 0..n {
                    let mut row_min = f64::INFINITY;
                    for c2 in 0..n {
                        // An infeasible candidate's unary term is +∞ already.
                        if let (Some(a), Some(b)) = (&d[s * n + c], &d[t * n + c2]) {
                            let v = 2.0 * dot(&a[..h], &b[..h]);
                            row_min = row_min.min(v);
                            model.pairs[(p * n + c) * n + c2] = v;
                        }
                    }
                    if row_min.is_finite() {
                        model.tail[s * n + c] += row_min;
                    }
                }
            }
        }
        model.unary_tail = model
            .unary
            .iter()
            .zip(&model.tail)
            .map(|(u, t)| u + t)
            .collect();
        model
    }
}

/// The smallest model costs found so far, ascending (cost, then index), at most [`RESCORED`],
/// none above `ceiling`.
struct Best {
    items: Vec<(f64, usize)>,
    /// A cost at least the [`RESCORED`]-th smallest of all leaves ([`Model::ceiling`]), or +∞.
    ceiling: f64,
}

impl Default for Best {
    fn default() -> Self {
        Best::under(f64::INFINITY)
    }
}

impl Best {
    fn under(ceiling: f64) -> Best {
        Best {
            items: Vec::with_capacity(RESCORED + 1),
            ceiling,
        }
    }

    fn threshold(&self) -> f64 {
        if self.items.len() < RESCORED {
            self.ceiling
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

/// The least of `base[i] + add[i]`, +∞ for none: four running minima, so the loop compiles to
/// vector instructions. With no NaN among the terms (+∞ marks an infeasible candidate) the value
/// is the minimum in any order.
#[inline(always)]
fn least_sum(base: &[f64], add: &[f64]) -> f64 {
    let mut lanes = [f64::INFINITY; 4];
    let (b4, a4) = (base.chunks_exact(4), add.chunks_exact(4));
    let (b_rest, a_rest) = (b4.remainder(), a4.remainder());
    for (b, a) in b4.zip(a4) {
        for j in 0..4 {
            let x = b[j] + a[j];
            lanes[j] = if x < lanes[j] { x } else { lanes[j] };
        }
    }
    let mut min = lanes[0].min(lanes[1]).min(lanes[2].min(lanes[3]));
    for (b, a) in b_rest.iter().zip(a_rest) {
        let x = b + a;
        min = if x < min { x } else { min };
    }
    min
}

/// Depth-first branch and bound over slots `depth … m`: `acc` is the model cost of the slots
/// fixed so far; `stack[depth·m·n ..][t·n + c]` holds the pair terms of the open slot `t`'s
/// candidate `c` against them, and the deeper blocks of `stack` are the children's.
fn branch(
    model: &Model,
    depth: usize,
    index: usize,
    acc: f64,
    stack: &mut [f64],
    best: &mut Best,
    leaves: &mut u64,
) {
    let (m, n) = (model.m, model.n);
    let block = m * n;
    if depth + 1 == m {
        // Only with two slots: the root's child is the last slot.
        let open = &stack[depth * block..][..block];
        for c in 0..n {
            let u = model.unary[depth * n + c];
            if u.is_finite() {
                *leaves += 1;
                best.push(acc + u + open[depth * n + c], index * n + c);
            }
        }
        return;
    }
    if depth + 2 == m {
        // The last open slot `t`: its least leaf is the bound, then the leaves that pass it,
        // `acc + u + open` and then `+ u_t + v_t`, summed in that order as at depth `t`.
        let t = depth + 1;
        let p = model.pair(depth, t);
        let (open, deeper) = stack[depth * block..].split_at_mut(block);
        let next = &mut deeper[t * n..(t + 1) * n];
        let (open_t, unary_t) = (&open[t * n..(t + 1) * n], &model.unary[t * n..(t + 1) * n]);
        for c in 0..n {
            let u = model.unary[depth * n + c];
            if !u.is_finite() {
                continue;
            }
            let here = acc + u + open[depth * n + c];
            let row = &model.pairs[(p * n + c) * n..][..n];
            for ((v, o), r) in next.iter_mut().zip(open_t).zip(row) {
                *v = o + r;
            }
            if beyond(here + least_sum(unary_t, next), best.threshold()) {
                continue;
            }
            for (c2, (&u2, &v)) in unary_t.iter().zip(next.iter()).enumerate() {
                if u2.is_finite() {
                    *leaves += 1;
                    best.push(here + u2 + v, (index * n + c) * n + c2);
                }
            }
        }
        return;
    }
    for c in 0..n {
        let u = model.unary[depth * n + c];
        if !u.is_finite() {
            continue;
        }
        let (open, deeper) = stack[depth * block..].split_at_mut(block);
        let next = &mut deeper[..block];
        let here = acc + u + open[depth * n + c];
        // Each open slot's least unary, pairs with the fixed slots, and tail: every pair term
        // of the subtree is counted once, at its lower slot, by its row's minimum or exactly.
        let mut bound = here;
        for t in depth + 1..m {
            let p = model.pair(depth, t);
            let row = &model.pairs[(p * n + c) * n..][..n];
            let slot = t * n..(t + 1) * n;
            for ((v, o), r) in next[slot.clone()]
                .iter_mut()
                .zip(&open[slot.clone()])
                .zip(row)
            {
                *v = o + r;
            }
            bound += least_sum(&model.unary_tail[slot.clone()], &next[slot]);
        }
        if beyond(bound, best.threshold()) {
            continue;
        }
        branch(model, depth + 1, index * n + c, here, stack, best, leaves);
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
        let (best, leaves) = model.least(hold);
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Every feasible leaf's model cost, summed in the order [`branch`] sums it (slot by slot,
    /// each slot's pair terms with the slots before it in their order), ascending with the index.
    fn all_leaves(model: &Model) -> Vec<(f64, usize)> {
        let (m, n) = (model.m, model.n);
        let mut out = Vec::new();
        for index in 0..n.pow(m as u32) {
            let picks: Vec<usize> = (0..m).rev().map(|s| index / n.pow(s as u32) % n).collect();
            if picks
                .iter()
                .enumerate()
                .any(|(s, &c)| !model.unary[s * n + c].is_finite())
            {
                continue;
            }
            let mut acc = model.unary[picks[0]];
            for d in 1..m {
                let term = |s: usize| model.pairs[(model.pair(s, d) * n + picks[s]) * n + picks[d]];
                let open = (1..d).fold(term(0), |o, s| o + term(s));
                acc = acc + model.unary[d * n + picks[d]] + open;
            }
            out.push((acc, index));
        }
        out.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The pruned search returns exactly the model's least leaves, whatever the bound and
        /// the ceiling cut: the surrogate's choice cannot depend on how well they prune.
        #[test]
        fn the_branch_and_bound_keeps_exactly_the_least_leaves(
            m in 1usize..=5,
            n in 2usize..=5,
            hold_at in 0usize..5,
            values in proptest::collection::vec(-1.0f64..1.0, 2 * 5 * 5 + 2),
            infeasible in proptest::collection::vec(0usize..25, 0..4),
            twins in proptest::collection::vec(1usize..25, 0..4),
        ) {
            let hold = hold_at % n;
            let h = 2;
            let r0: Vec<f64> = values[..h].to_vec();
            let d: Vec<Option<Offsets>> = (0..m * n)
                .map(|sc| {
                    if sc % n != hold && infeasible.contains(&sc) {
                        return None;
                    }
                    let mut o = [0.0; OFFSET_DIMS * MAX_HORIZON];
                    // A twin moves the axis as the candidate before it does: the model ties.
                    let own = if twins.contains(&sc) && (sc - 1) % n != hold && sc % n != 0 {
                        sc - 1
                    } else {
                        sc
                    };
                    if sc % n != hold {
                        o[..h].copy_from_slice(&values[h + own * h..h + (own + 1) * h]);
                    }
                    Some(o)
                })
                .collect();
            let model = Model::new(m, n, &r0, &d);
            let (best, _) = model.least(hold);
            let want: Vec<(f64, usize)> = all_leaves(&model).into_iter().take(RESCORED).collect();
            prop_assert_eq!(best.items, want);
        }
    }
}
