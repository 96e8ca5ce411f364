//! The pre-pass of `restart: prepass` (docs/model.md §12): the restart point chosen by searching
//! the first cutting run, on a bounded window, once per start and search member. Its outcome is
//! what every independent segment starts from.

use super::candidates::{Offsets, Problem};
use super::evaluate::Evaluator;
use super::evaluator_for;
use super::options::{Member, Restart, SearchOptions};
use super::segment::{plan_segments, Boundary, SegmentRun, SegmentSpec};
use crate::axis::PerAxis;
use crate::contour::ErrorSummary;
use crate::trajectory::Machine;
use serde::{Deserialize, Serialize};

/// Most steps of the first cutting run a pre-pass run searches: the restart point is chosen on a
/// bounded window, whatever the length of the run (a finishing pass of `wave` or a `cone`
/// contour is shorter; a 20-minute run of a real part is not).
pub const PREPASS_WINDOW_STEPS: usize = 2000;

/// One pre-pass run: the first cutting run, up to [`PREPASS_WINDOW_STEPS`] of it, searched with
/// `problem` from its restart point.
/// Returns the offsets at its last cutting sample and the mean |ε_C| of the run as searched
/// (µm, over its cutting samples); `None` when nothing cuts. `on_step` is called after each step.
pub fn prepass(
    machine: &Machine,
    problem: &Problem,
    evaluator: &mut dyn Evaluator,
    on_step: &mut dyn FnMut(),
) -> Option<(PerAxis<Offsets>, f64)> {
    let cutting = &machine.trajectory.cutting;
    let segment = prepass_segment(machine)?;
    let mut run = SegmentRun::start(machine, problem, segment);
    loop {
        let searching = run.searches_next();
        if run.step(evaluator).is_none() {
            break;
        }
        if searching {
            on_step();
        }
    }
    let end = run.checkpoint().state.offsets;
    let result = run.finish();
    let mut offsets = vec![result.start_state.offsets];
    offsets.extend_from_slice(&result.offsets);
    let searched = machine.simulate(|k| problem.gains(&offsets[k.min(offsets.len() - 1)]));
    let n = offsets.len().min(cutting.len());
    let error = ErrorSummary::of(&searched.errors.eps_c[..n], &cutting[..n]).mean_abs_um;
    Some((end, error))
}

/// What one pre-pass run searches: from the start to the end of the first cutting run, or
/// [`PREPASS_WINDOW_STEPS`] into it. `None` when nothing cuts.
fn prepass_segment(machine: &Machine) -> Option<SegmentSpec> {
    let run = machine.trajectory.first_cutting_run()?;
    let last = run.start + run.len().min(PREPASS_WINDOW_STEPS) - 1;
    Some(SegmentSpec {
        index: 0,
        start: 0,
        end: last.max(1),
        warmup: 0,
        boundary: Boundary::Start,
        member: None,
        anchor: 0,
    })
}

/// The most search steps [`member_prepass`] of `member` makes (the calls of its `on_step`): its
/// runs of [`prepass_segment`], each a step per receding step of samples that searches
/// ([`super::segment::searches_at`]; it stops early when a run ends where it started). The
/// return steps of the approach before the first cut are left out: they cost next to nothing,
/// so counted they would make a pre-pass's first rate (a worker's ETA, worker::eta) too fast.
pub fn prepass_steps(machine: &Machine, problem: &Problem, member: Option<Member>) -> usize {
    let p = problem.member(member);
    let options = p.options();
    prepass_segment(machine).map_or(0, |s| {
        let searched = (s.origin()..s.end)
            .step_by(options.receding_step.max(1))
            .filter(|&k| super::segment::searches_at(machine, &p, &s, k))
            .count();
        options.prepass_runs() * searched
    })
}

/// What the pre-pass of `Restart::Prepass` found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrepassOutcome {
    /// The restart offsets chosen.
    pub restart: PerAxis<Offsets>,
    /// Mean |ε_C| of the first cutting run as searched from each start, µm: entry 0 from `K*`,
    /// entry `i` from where run `i` ended.
    pub first_run_um: Vec<f64>,
    /// Where the plan has anchored seams: mean |ε_C| of the whole part with each start's gains
    /// held, µm (entry 0: `K*`, REF itself); empty elsewhere. See [`chosen_start`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub held_um: Vec<f64>,
    /// The start chosen as the restart point ([`chosen_start`]; 0: `K*`).
    pub chosen: usize,
    /// With a portfolio (`preset: extended`): the search whose pre-pass gave the restart point;
    /// `first_run_um` and `chosen` are then that search's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub member: Option<Member>,
    /// With a portfolio: the pre-pass of every search, in member order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub members: Vec<MemberPrepass>,
}

/// The pre-pass of one search of a portfolio.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MemberPrepass {
    pub member: Member,
    /// As [`PrepassOutcome::first_run_um`], for this search.
    pub first_run_um: Vec<f64>,
    /// As [`PrepassOutcome::held_um`], for this search.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub held_um: Vec<f64>,
    /// As [`PrepassOutcome::chosen`], for this search.
    pub chosen: usize,
}

/// Whether the schedule of a plan rests at the restart point inside cutting: at an anchored
/// seam the gains stand there over the last `anchor_steps` of the piece before it, and a
/// whole piece's safeguard ([`super::safeguard`]) holds `K*` only between the ramps from and
/// to it. Elsewhere the schedule rests there only in non-cutting motion, where it costs nothing.
pub fn rests_inside_cutting(plan: &[SegmentSpec]) -> bool {
    plan.iter().any(|s| s.boundary == Boundary::Anchored)
}

/// The start a pre-pass restarts at: the first with the lowest error of the first run as
/// searched (`first_run_um`), among the starts eligible as a restart point. Where the plan rests
/// at the restart point inside cutting ([`rests_inside_cutting`], `held_um` given) a start is
/// eligible only if its gains held on the whole part are no worse than `K*` held (entry 0):
/// resting at worse gains costs in every anchor window, and a piece whose search lost would fall
/// back to worse than REF (measured on the first 10 minutes of the LinuxCNC impeller: a restart
/// point 218 % worse than `K*` held cost the part 12 points, docs/design/long-parts.md). `K*`
/// is always eligible. One rule for the pre-pass and the server's check of it.
pub fn chosen_start(first_run_um: &[f64], held_um: &[f64]) -> usize {
    let eligible = |i: usize| held_um.is_empty() || held_um[i] <= held_um[0];
    (0..first_run_um.len())
        .filter(|&i| eligible(i))
        .fold(0, |b, i| {
            if first_run_um[i] < first_run_um[b] {
                i
            } else {
                b
            }
        })
}

/// The pre-pass: `runs` searches of the first cutting run, run `i + 1` starting where run `i`
/// ended, stopping early once a run ends where it started. Each start is scored by how well
/// the search does from it on the first run, and the best eligible start ([`chosen_start`]) is
/// the restart point: every later run then starts there. The end of the last run is not scored
/// and so not chosen; with one run the restart point is `K*`. Scoring by the searched run, not
/// by the gains held, matters: held fixed, end gains of `kp` and `kf` searches are often worse
/// than `K*` although searches from them do better (measured on `wave`:
/// docs/design/segments.md); held gains only bar a start where the schedule rests at them
/// inside cutting.
pub fn prepass_restart(
    machine: &Machine,
    problem: &Problem,
    runs: usize,
    evaluator: &mut dyn Evaluator,
    on_step: &mut dyn FnMut(),
) -> PrepassOutcome {
    let plan = plan_segments(&machine.trajectory, problem.options());
    let score_held = rests_inside_cutting(&plan);
    let held = |start: &PerAxis<Offsets>| {
        machine
            .simulate_constant(problem.gains(start))
            .contour_summary(&machine.trajectory.cutting)
            .mean_abs_um
    };
    let (mut starts, mut first_run_um, mut held_um) = (Vec::new(), Vec::new(), Vec::new());
    let mut current = problem.clone();
    for _ in 0..runs {
        let Some((end, error)) = prepass(machine, &current, evaluator, on_step) else {
            break;
        };
        let start = current.restart();
        starts.push(start);
        first_run_um.push(error);
        if score_held {
            held_um.push(held(&start));
        }
        current = current.with_restart(end);
        if current.restart() == start {
            break;
        }
    }
    let chosen = chosen_start(&first_run_um, &held_um);
    PrepassOutcome {
        restart: starts.get(chosen).copied().unwrap_or(problem.restart()),
        first_run_um,
        held_um,
        chosen,
        member: None,
        members: Vec::new(),
    }
}

/// The pre-pass of one search of a portfolio (`member`), or of the job's own search (`None`):
/// [`prepass_restart`] from `K*` with the search's own default number of runs unless the job sets
/// `prepass_runs`. The searches' pre-passes are independent of each other, so a server runs each
/// as a task of its own and [`combine_prepasses`] joins them.
pub fn member_prepass(
    machine: &Machine,
    problem: &Problem,
    member: Option<Member>,
    on_step: &mut dyn FnMut(),
) -> PrepassOutcome {
    let p = problem.member(member);
    let mut evaluator = evaluator_for(&p);
    let runs = p.options().prepass_runs();
    let mut outcome = prepass_restart(machine, &p, runs, evaluator.as_mut(), on_step);
    outcome.member = member;
    outcome
}

/// The pre-pass of a portfolio from the [`member_prepass`] of each of its searches, in member
/// order. The restart point is the start from which one of the searches did best on the first
/// cutting run (the first member on a tie), so that search's pre-pass is the one a job of its own
/// case would run. Without a portfolio (one outcome of the job's own search) it is that outcome.
pub fn combine_prepasses(outcomes: Vec<PrepassOutcome>) -> Option<PrepassOutcome> {
    if let [own] = outcomes.as_slice() {
        if own.member.is_none() {
            return outcomes.into_iter().next();
        }
    }
    // The error from the chosen start; a search that cuts nothing never wins over one that does.
    let error = |o: &PrepassOutcome| {
        o.first_run_um
            .get(o.chosen)
            .copied()
            .unwrap_or(f64::INFINITY)
    };
    let members: Vec<MemberPrepass> = outcomes
        .iter()
        .filter_map(|o| {
            Some(MemberPrepass {
                member: o.member?,
                first_run_um: o.first_run_um.clone(),
                held_um: o.held_um.clone(),
                chosen: o.chosen,
            })
        })
        .collect();
    let mut best: Option<PrepassOutcome> = None;
    for outcome in outcomes.into_iter().filter(|o| o.member.is_some()) {
        if best.as_ref().is_none_or(|b| error(&outcome) < error(b)) {
            best = Some(outcome);
        }
    }
    let mut outcome = best?;
    outcome.members = members;
    Some(outcome)
}

/// The searches whose pre-pass chooses the restart point of a job (docs/model.md §12): with `restart:
/// prepass`, every search of the portfolio, or the job's own search (`None`) without one; with any
/// other restart point, none.
pub fn prepass_searches(options: &SearchOptions) -> Vec<Option<Member>> {
    if options.restart != Restart::Prepass {
        return Vec::new();
    }
    let searches: Vec<Option<Member>> = options
        .members()
        .into_iter()
        .filter(Option::is_some)
        .collect();
    if searches.is_empty() {
        vec![None]
    } else {
        searches
    }
}
