//! Independent segments (docs/model.md §12): the return of the gains in non-cutting motion, the segment
//! plan at standstills, and the resumable hand-over at inner seams.

mod common;

use oga_engine::axis::{Axis, PerAxis};
use oga_engine::search::independent_boundaries;
use oga_engine::search::{check_constraints, stitch_offsets};
use oga_engine::search::{
    chosen_start, combine_prepasses, member_prepass, prepass, prepass_restart, prepass_searches,
    prepass_steps, rests_inside_cutting, PrepassOutcome,
};
use oga_engine::search::{
    holding_reference, is_whole_piece, piece_error_um, safeguarded, segment_error_um,
};
use oga_engine::search::{
    plan_segments, repair_seams, stitch, Boundary, Case, HandOver, HandOverCheckpoint, Member,
    Preset, Problem, Restart, SearchOptions, SegmentResult, SegmentRun, Separable, StepOutcome,
};
use oga_engine::trajectory::{Machine, Trajectory};
use oga_engine::wave::{self, WaveOptions};
use std::sync::OnceLock;

const TUNED: [Axis; 3] = [Axis::Y, Axis::Z, Axis::A];

fn wave_machine(passes: usize) -> Machine {
    common::wave_machine(&WaveOptions {
        passes,
        ..WaveOptions::default()
    })
}

/// `wave --passes 2`.
fn two_passes() -> &'static Machine {
    static MACHINE: OnceLock<Machine> = OnceLock::new();
    MACHINE.get_or_init(|| wave_machine(2))
}

/// `wave --passes 3`.
fn three_passes() -> &'static Machine {
    static MACHINE: OnceLock<Machine> = OnceLock::new();
    MACHINE.get_or_init(|| wave_machine(3))
}

use common::paper_gains;

/// The default options with one search per segment (`preset: paper`), for the plan's pieces.
fn plan_options() -> SearchOptions {
    SearchOptions {
        preset: Preset::Paper,
        ..SearchOptions::default()
    }
}

/// One search per segment (`preset: paper`): these tests drive the segment mechanics, not the
/// portfolio.
fn options(case: Case, restart: Restart) -> SearchOptions {
    SearchOptions {
        case,
        restart,
        ..plan_options()
    }
}

fn problem(machine: &Machine, options: &SearchOptions) -> Problem {
    Problem::new(&machine.profile, options, &TUNED, paper_gains())
}

/// Starts of the cutting runs after the first: `(first non-cutting sample, next cutting sample)`.
fn stretches(t: &Trajectory) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut a = None;
    for k in 1..t.len() {
        match (t.cutting[k - 1], t.cutting[k]) {
            (true, false) => a = Some(k),
            (false, true) => out.push((a.take().unwrap(), k)),
            _ => {}
        }
    }
    out
}

fn run_all(machine: &Machine, problem: &Problem) -> Vec<SegmentResult> {
    let mut ev = Separable::new(problem);
    plan_segments(&machine.trajectory, problem.options())
        .into_iter()
        .map(|s| SegmentRun::start(machine, problem, s).run_to_end(&mut ev))
        .collect()
}

/// `options` with `wave`'s passes split at inner seams every 300 steps, each with a warm-up of 20:
/// the hand-over then searches again from the true state.
fn at_inner_seams(mut options: SearchOptions) -> SearchOptions {
    options.segment_steps = 300;
    options.warmup_steps = 20;
    options
}

/// The segments' results and what each step decided, in order.
fn run_all_logged(machine: &Machine, problem: &Problem) -> (Vec<SegmentResult>, Vec<StepOutcome>) {
    let mut ev = Separable::new(problem);
    let mut log = Vec::new();
    let results = plan_segments(&machine.trajectory, problem.options())
        .into_iter()
        .map(|s| {
            let mut run = SegmentRun::start(machine, problem, s);
            while let Some(o) = run.step(&mut ev) {
                log.push(o);
            }
            run.finish()
        })
        .collect();
    (results, log)
}

fn bits<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap()
}

#[test]
fn cutting_runs_are_the_maximal_stretches_of_cutting_samples() {
    let trajectory = |cutting: Vec<bool>| Trajectory {
        setpoints: vec![[0.0; 5]; cutting.len()],
        programmed_feed_mm_s: vec![0.0; cutting.len()],
        cutting,
    };
    let t = trajectory(vec![true, false, true, true, false, false, true]);
    assert_eq!(t.cutting_runs().collect::<Vec<_>>(), vec![0..1, 2..4, 6..7]);
    assert_eq!(t.first_cutting_run(), Some(0..1));
    let t = trajectory(vec![false, false, true, true]);
    assert_eq!(t.cutting_runs().collect::<Vec<_>>(), vec![2..4]);
    assert_eq!(trajectory(vec![false; 4]).first_cutting_run(), None);
}

#[test]
fn independent_boundaries_lie_one_horizon_before_each_pass_after_a_settled_link() {
    let m = three_passes();
    let o = plan_options();
    let links = stretches(&m.trajectory);
    assert_eq!(links.len(), 2, "three passes, two links");
    let boundaries = independent_boundaries(&m.trajectory, &o);
    assert_eq!(boundaries.len(), 2);
    for (&t, &(a, b)) in boundaries.iter().zip(&links) {
        assert_eq!(t, b - o.horizon - 1);
        assert!(
            t >= a + o.settle_steps,
            "{t} too close to the link's start {a}"
        );
        assert!(
            m.trajectory.cutting[t + 1..b].iter().all(|&c| !c),
            "the first step of the segment sees no cutting sample"
        );
    }
    let plan = plan_segments(&m.trajectory, &o);
    assert_eq!(
        plan.iter().map(|s| s.boundary).collect::<Vec<_>>(),
        [
            Boundary::Start,
            Boundary::Independent,
            Boundary::Independent
        ]
    );
    assert!(plan.iter().all(|s| s.warmup == 0));
    assert_eq!(plan[1].start, boundaries[0]);
    assert_eq!(plan.last().unwrap().end, m.trajectory.len() - 1);
}

#[test]
fn a_link_too_short_to_settle_gives_no_independent_boundary() {
    let m = three_passes();
    let (a, b) = stretches(&m.trajectory)[0];
    let mut o = SearchOptions {
        segment_steps: 100_000,
        ..plan_options()
    };
    o.settle_steps = b - o.horizon - 1 - a + 1;
    assert!(independent_boundaries(&m.trajectory, &o).is_empty());
    assert_eq!(plan_segments(&m.trajectory, &o).len(), 1);
    o.settle_steps -= 1;
    assert_eq!(independent_boundaries(&m.trajectory, &o).len(), 2);
}

#[test]
fn short_runs_merge_up_to_the_segment_size_and_long_runs_split_at_inner_seams() {
    let m = three_passes();
    let steps = m.trajectory.len() - 1;
    let merged = plan_segments(
        &m.trajectory,
        &SearchOptions {
            segment_steps: 2000,
            ..plan_options()
        },
    );
    assert_eq!(
        merged.iter().map(|s| s.boundary).collect::<Vec<_>>(),
        [Boundary::Start, Boundary::Independent],
        "the first two passes fit one segment of 2000 steps"
    );
    let o = SearchOptions {
        segment_steps: 400,
        warmup_steps: 100,
        ..plan_options()
    };
    let split = plan_segments(&m.trajectory, &o);
    let boundaries = independent_boundaries(&m.trajectory, &o);
    let mut covered = 0;
    for (i, s) in split.iter().enumerate() {
        assert_eq!(s.index, i);
        assert_eq!(s.start, covered, "segments cover every step once");
        covered = s.end;
        assert!(s.end - s.start <= 400);
        match s.boundary {
            Boundary::Start => assert_eq!(s.start, 0),
            Boundary::Independent => {
                assert!(boundaries.contains(&s.start));
                assert_eq!(s.warmup, 0);
            }
            Boundary::Inner => {
                let run_start = boundaries
                    .iter()
                    .copied()
                    .filter(|&b| b < s.start)
                    .max()
                    .unwrap_or(0);
                assert_eq!(
                    s.warmup,
                    100.min(s.start - run_start),
                    "warm-up inside the run"
                );
            }
            Boundary::Anchored => panic!("no run here is longer than anchor_every"),
        }
    }
    assert_eq!(covered, steps);
    assert_eq!(
        split
            .iter()
            .filter(|s| s.boundary == Boundary::Independent)
            .count(),
        2
    );
    assert!(
        split
            .iter()
            .filter(|s| s.boundary == Boundary::Inner)
            .count()
            >= 3
    );
}

#[test]
fn the_extended_preset_plans_each_piece_once_per_search_with_consecutive_indices() {
    let m = three_passes();
    let paper = plan_segments(&m.trajectory, &plan_options());
    let extended = plan_segments(&m.trajectory, &SearchOptions::default());
    assert_eq!(SearchOptions::default().preset, Preset::Extended);
    let n = Member::BOTH_PORTFOLIO.len();
    assert_eq!(extended.len(), n * paper.len());
    for (i, s) in extended.iter().enumerate() {
        let piece = paper[i / n];
        assert_eq!(s.index, i);
        assert_eq!(
            (s.start, s.end, s.warmup, s.boundary),
            (piece.start, piece.end, piece.warmup, piece.boundary)
        );
        assert_eq!(s.member, Some(Member::BOTH_PORTFOLIO[i % n]));
    }
    // kp and kf: the case with `levels` and with `coarse_levels`.
    for (case, members) in [
        (Case::Kp, [Member::Kp, Member::KpCoarse]),
        (Case::Kf, [Member::Kf, Member::KfCoarse]),
    ] {
        let o = SearchOptions {
            case,
            ..SearchOptions::default()
        };
        let plan = plan_segments(&m.trajectory, &o);
        assert_eq!(plan.len(), 2 * paper.len());
        for (i, s) in plan.iter().enumerate() {
            assert_eq!(s.member, Some(members[i % 2]), "{case:?}");
        }
    }
}

#[test]
fn carry_cuts_every_segment_size_with_a_warm_up_as_before() {
    let m = three_passes();
    let o = SearchOptions {
        restart: Restart::Carry,
        segment_steps: 500,
        ..plan_options()
    };
    let plan = plan_segments(&m.trajectory, &o);
    let steps = m.trajectory.len() - 1;
    assert_eq!(plan.len(), steps.div_ceil(500));
    for (i, s) in plan.iter().enumerate() {
        assert_eq!((s.start, s.end), (500 * i, (500 * (i + 1)).min(steps)));
        assert_eq!(s.warmup, if i == 0 { 0 } else { 100 });
        let kind = if i == 0 {
            Boundary::Start
        } else {
            Boundary::Inner
        };
        assert_eq!(s.boundary, kind);
    }
}

#[test]
fn the_gains_return_to_the_restart_point_in_a_link_and_hold_there_within_the_limits() {
    let m = two_passes();
    let mut o = options(Case::Kf, Restart::Reference);
    o.segment_steps = 100_000;
    let p = problem(m, &o);
    let (results, log) = run_all_logged(m, &p);
    assert_eq!(results.len(), 1, "one segment over both passes");
    let offsets = stitch_offsets(m.trajectory.len(), &results).unwrap();
    let (a, b) = stretches(&m.trajectory)[0];
    let zero = PerAxis::from_fn(|_| [0, 0]);
    assert_ne!(offsets[a - 1], zero, "the first pass moved the gains");
    // Back at K* early in the link, and held until the horizon sees the next pass.
    let back = (a..b)
        .find(|&k| offsets[k] == zero)
        .expect("the gains return");
    assert!(
        back < a + o.settle_steps,
        "returned at sample {back}, {} samples into the link",
        back - a
    );
    assert!(offsets[back..b - o.horizon].iter().all(|g| *g == zero));
    // Return steps are the link's steps whose horizon sees no cutting sample.
    let link: Vec<_> = log.iter().filter(|s| (a - 1..b).contains(&s.k)).collect();
    for s in &link {
        assert_eq!(s.returning, s.k + o.horizon < b, "step {}", s.k);
    }
    // The jump or ramp keeps the rule of docs/model.md §7 on the true run.
    let schedule = stitch(&p, m.trajectory.len(), &results).unwrap();
    let (violations, _) = check_constraints(m, &p, &schedule);
    assert!(violations.is_empty(), "{violations:?}");
}

#[test]
fn with_carry_the_gains_stay_where_the_pass_left_them() {
    let m = two_passes();
    let mut o = options(Case::Kf, Restart::Carry);
    o.segment_steps = 100_000;
    let p = problem(m, &o);
    let (results, log) = run_all_logged(m, &p);
    let offsets = stitch_offsets(m.trajectory.len(), &results).unwrap();
    let (a, b) = stretches(&m.trajectory)[0];
    assert!(offsets[a..b - o.horizon].iter().all(|g| *g == offsets[a]));
    assert!(log.iter().all(|s| !s.returning));
    assert_eq!(results[0].tally.returning, 0);
}

#[test]
fn independent_segments_give_the_single_segment_schedule_with_a_residual_below_a_picometre() {
    let m = two_passes();
    let o = options(Case::Kf, Restart::Reference);
    let single = problem(
        m,
        &SearchOptions {
            segment_steps: 100_000,
            ..o.clone()
        },
    );
    let p = problem(m, &o);
    let mut parts = run_all(m, &p);
    assert_eq!(parts.len(), 2);
    assert_eq!(parts[1].segment.boundary, Boundary::Independent);
    let whole = run_all(m, &single);
    let seams = repair_seams(m, &p, &mut parts, true, &mut || {
        panic!("nothing is searched again at an independent boundary")
    });
    assert_eq!(seams.len(), 1);
    assert_eq!((seams[0].steps, seams[0].gain_gap_steps), (0, 0));
    assert!(seams[0].merged);
    assert!(
        seams[0].residual_nm < 1e-3,
        "residual {} nm",
        seams[0].residual_nm
    );
    let n = m.trajectory.len();
    assert_eq!(
        bits(&stitch_offsets(n, &parts).unwrap()),
        bits(&stitch_offsets(n, &whole).unwrap()),
        "the restart prefix reproduces the true state closely enough to make the same choices"
    );
}

#[test]
fn a_restart_point_off_the_reference_starts_every_segment_and_ends_every_link() {
    let m = two_passes();
    let o = options(Case::Kf, Restart::Prepass);
    let p0 = problem(m, &o);
    let (restart, _) = prepass(m, &p0, &mut Separable::new(&p0), &mut || {}).unwrap();
    assert_ne!(restart, PerAxis::from_fn(|_| [0, 0]));
    assert!(
        restart.x == [0, 0] && TUNED.iter().all(|&a| restart[a][0] == 0),
        "case kf moves only KF of tuned axes: {restart:?}"
    );
    let p = p0.with_restart(restart);
    let parts = run_all(m, &p);
    for s in &parts {
        assert_eq!(s.start_state.offsets, restart);
    }
    let offsets = stitch_offsets(m.trajectory.len(), &parts).unwrap();
    assert_eq!(offsets[0], restart);
    assert_eq!(
        offsets[parts[1].segment.start], restart,
        "the link returned to it"
    );
}

#[test]
fn the_pre_pass_restarts_where_the_search_of_the_first_run_did_best() {
    let m = two_passes();
    let p = problem(m, &options(Case::Kf, Restart::Prepass));
    let outcome = prepass_restart(m, &p, 3, &mut Separable::new(&p), &mut || {});
    assert!(outcome.first_run_um.len() >= 2, "{outcome:?}");
    // Entry 0 is the search from K*, entry 1 the search from where it ended.
    let (end1, from_k_star) = prepass(m, &p, &mut Separable::new(&p), &mut || {}).unwrap();
    assert_eq!(outcome.first_run_um[0], from_k_star);
    let p1 = p.clone().with_restart(end1);
    let (_, from_end1) = prepass(m, &p1, &mut Separable::new(&p1), &mut || {}).unwrap();
    assert_eq!(outcome.first_run_um[1], from_end1);
    let best = outcome
        .first_run_um
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert_eq!(outcome.first_run_um[outcome.chosen], best, "{outcome:?}");
    assert!(
        outcome.held_um.is_empty(),
        "a plan that rests only between passes scores no start held: {outcome:?}"
    );
    if outcome.chosen == 0 {
        assert_eq!(outcome.restart, p.restart());
    } else {
        assert_ne!(outcome.restart, p.restart());
    }
    // Measured: with the paper's gains, the kf search does best from K* (2.044 µm against
    // 2.071 from where it ended), and the `both` search from where a first one ended.
    assert_eq!(outcome.chosen, 0, "{outcome:?}");
    let pb = problem(m, &options(Case::Both, Restart::Prepass));
    let both = prepass_restart(m, &pb, 2, &mut Separable::new(&pb), &mut || {});
    assert_eq!(both.chosen, 1, "{both:?}");
    assert!(both.first_run_um[1] < both.first_run_um[0], "{both:?}");
    // One run scores only K*, which is then the restart point.
    let one = prepass_restart(m, &p, 1, &mut Separable::new(&p), &mut || {});
    assert_eq!((one.chosen, one.restart), (0, p.restart()));
}

#[test]
fn a_pre_pass_makes_at_most_the_steps_it_announces_and_all_of_them_in_one_run() {
    // The bound a pre-pass task's remaining time is counted from (worker::eta).
    let m = two_passes();
    for receding_step in [1, 3] {
        let mut o = options(Case::Kf, Restart::Prepass);
        o.receding_step = receding_step;
        for runs in [1, 3] {
            o.prepass_runs = Some(runs);
            let p = problem(m, &o);
            let mut steps = 0;
            let outcome = member_prepass(m, &p, None, &mut || steps += 1);
            let bound = prepass_steps(m, &p, None);
            assert!(steps <= bound, "{steps} > {bound}");

            // Each run it made searched the whole window.
            assert_eq!(
                steps * runs,
                bound * outcome.first_run_um.len(),
                "receding step {receding_step}, {runs} runs"
            );
        }
    }
}

#[test]
fn a_pre_pass_does_not_announce_the_return_steps_of_its_approach_to_the_first_cut() {
    // They cost next to nothing: announced, they would make its first rate (the pre-pass task's
    // ETA, worker::eta) too fast. Here the first 300 samples of `wave` are taken as an approach.
    let mut m = two_passes().clone();
    m.trajectory.cutting[..300].fill(false);
    let mut o = options(Case::Kf, Restart::Prepass);
    o.prepass_runs = Some(1);
    let p = problem(&m, &o);
    let cut = m.trajectory.first_cutting_run().unwrap();
    assert_eq!(cut.start, 300);
    let window = cut.start + cut.len().min(oga_engine::search::PREPASS_WINDOW_STEPS) - 1;
    let bound = prepass_steps(&m, &p, None);
    // The approach's steps whose horizon reaches no cut return.
    assert_eq!(bound, window - (cut.start - o.horizon), "{window}");
    let mut steps = 0;
    member_prepass(&m, &p, None, &mut || steps += 1);
    assert_eq!(steps, bound);
}

#[test]
fn a_hand_over_resumed_from_its_checkpoint_is_bit_identical() {
    // One pass split at inner seams, so the hand-over searches again from the true state.
    let m = two_passes();
    let p = problem(m, &at_inner_seams(options(Case::Kf, Restart::Reference)));
    let parts = run_all(m, &p);
    assert!(parts.iter().any(|s| s.segment.boundary == Boundary::Inner));

    let mut straight = HandOver::new(m, &p, parts.clone(), true);
    let mut searched = 0;
    while let Some(s) = straight.step() {
        searched += s as usize;
    }
    assert!(
        searched > 20,
        "the inner seams were searched again ({searched} steps)"
    );
    let (straight, straight_seams) = straight.finish();

    let mut first = HandOver::new(m, &p, parts.clone(), true);
    let mut taken = 0;
    while taken < searched / 2 {
        taken += first.step().unwrap() as usize;
    }
    let text = first.checkpoint().to_json();
    assert!(
        first.checkpoint().search.is_some(),
        "stopped inside a seam search"
    );
    drop(first);
    let cp = HandOverCheckpoint::from_json(&text).unwrap();
    assert_eq!(cp.to_json(), text, "checkpoint JSON round-trips exactly");
    let mut resumed = HandOver::resume(m, &p, parts.clone(), true, cp).unwrap();
    while resumed.step().is_some() {}
    let (resumed, resumed_seams) = resumed.finish();
    assert_eq!(bits(&resumed), bits(&straight));
    assert_eq!(bits(&resumed_seams), bits(&straight_seams));

    // A checkpoint of another job's segments is refused.
    let mut other = HandOver::new(m, &p, parts.clone(), true);
    while other.checkpoint().search.is_none() {
        other.step().unwrap();
    }
    let mut cp = other.checkpoint();
    cp.search.as_mut().unwrap().segment.start += 1;
    assert!(HandOver::resume(m, &p, parts.clone(), true, cp).is_err());
    // So is a seam search that stands before where it began, or one with a warm-up: a seam
    // search starts from the true state.
    let mut cp = other.checkpoint();
    let search = cp.search.as_mut().unwrap();
    search.state.k = search.segment.start - 1;
    assert!(HandOver::resume(m, &p, parts.clone(), true, cp).is_err());
    let mut cp = other.checkpoint();
    cp.search.as_mut().unwrap().segment.warmup = 1;
    assert!(HandOver::resume(m, &p, parts, true, cp).is_err());
}

#[test]
fn a_hand_over_with_inner_seams_counts_its_progress_in_seam_search_steps_within_its_bound() {
    // Its seam searches are what a hand-over's time goes to, so its progress (a verify or
    // robustness task's ETA, worker::eta) counts them, of at most what the inner seams allow.
    let m = two_passes();
    let p = problem(m, &at_inner_seams(options(Case::Kf, Restart::Reference)));
    let parts = run_all(m, &p);
    let inner: usize = parts
        .iter()
        .filter(|s| s.segment.boundary == Boundary::Inner)
        .map(|s| s.segment.end - s.segment.start)
        .sum();
    assert!(inner > 0);
    let mut h = HandOver::new(m, &p, parts.clone(), true);
    assert_eq!(h.progress(), (0, inner), "the bound at the start");
    let mut searched = 0;
    let mut last = h.progress();
    while let Some(s) = h.step() {
        searched += s as usize;
        let (done, total) = h.progress();
        assert_eq!(done, searched, "one seam-search step a search step");
        assert!(done <= total, "{done}/{total}");
        // Only a search that starts where a kept change breaks §7 was not foreseen.
        assert!(
            total <= last.1 || h.checkpoint().after_violation,
            "{last:?} → {done}/{total}"
        );
        last = (done, total);
    }
    assert!(searched > 20, "{searched}");
    assert_eq!(last, (searched, searched), "done: nothing left");
    let (_, seams) = h.finish();
    assert_eq!(seams.iter().map(|r| r.steps).sum::<usize>(), searched);

    // Without inner seams the hand-over replays: its progress counts the samples handed over.
    let p = problem(m, &options(Case::Kf, Restart::Reference));
    let whole = run_all(m, &p);
    assert!(whole.iter().all(|s| s.segment.boundary != Boundary::Inner));
    let samples = whole.iter().map(|s| s.segment.end).max().unwrap();
    let mut h = HandOver::new(m, &p, whole, true);
    assert_eq!(h.progress(), (0, samples));
    while h.step().is_some() {}
    assert_eq!(h.progress(), (samples, samples));
}

#[test]
fn a_kept_portfolio_search_is_searched_again_at_an_inner_seam_with_its_own_candidates() {
    // Case both with the portfolio, one pass split at inner seams; keep the `kp_coarse` search
    // of every piece. Its seam searches must be `kp_coarse` searches too: KF never moves.
    let m = two_passes();
    let mut o = at_inner_seams(options(Case::Both, Restart::Reference));
    o.preset = Preset::Extended;
    let p = problem(m, &o);
    let mut parts: Vec<SegmentResult> = plan_segments(&m.trajectory, &o)
        .into_iter()
        .filter(|s| s.member == Some(Member::KpCoarse))
        .map(|s| {
            let member = p.member(s.member);
            let mut ev = Separable::new(&member);
            SegmentRun::start(m, &member, s).run_to_end(&mut ev)
        })
        .collect();
    assert!(parts.iter().any(|s| s.segment.boundary == Boundary::Inner));
    let seams = repair_seams(m, &p, &mut parts, true, &mut || {});
    let searched: usize = seams.iter().map(|s| s.steps).sum();
    assert!(searched > 0, "the inner seams were searched again");
    let offsets = stitch_offsets(m.trajectory.len(), &parts).unwrap();
    for (k, o) in offsets.iter().enumerate() {
        for a in TUNED {
            assert_eq!(
                o[a][1], 0,
                "sample {k}: KF of {a} moved in a kp_coarse search"
            );
        }
    }
    let coarse_moves = offsets
        .windows(2)
        .filter(|w| TUNED.iter().any(|&a| (w[1][a][0] - w[0][a][0]).abs() == 8))
        .count();
    assert!(coarse_moves > 0, "the coarse levels were used");
}

/// A pre-pass outcome of `member` whose first run scored `first_run_um`, restarting at Y's KF
/// `y_kf` steps.
fn outcome_of(
    member: Option<Member>,
    first_run_um: &[f64],
    chosen: usize,
    y_kf: i32,
) -> PrepassOutcome {
    let mut restart = PerAxis::default();
    restart[Axis::Y] = [0, y_kf];
    PrepassOutcome {
        restart,
        first_run_um: first_run_um.to_vec(),
        held_um: Vec::new(),
        chosen,
        member,
        members: Vec::new(),
    }
}

#[test]
fn the_joined_pre_pass_restarts_where_the_best_search_chose_the_first_member_on_a_tie() {
    let kf = outcome_of(Some(Member::Kf), &[2.0, 2.1], 0, 0);
    let coarse = outcome_of(Some(Member::KfCoarse), &[3.0, 0.5], 1, 7);
    let tie = outcome_of(Some(Member::Kp), &[0.5], 0, 9);
    let nothing = outcome_of(Some(Member::Both), &[], 0, 0);
    let joined = combine_prepasses(vec![nothing, kf.clone(), coarse.clone(), tie]).unwrap();
    assert_eq!(joined.restart[Axis::Y], [0, 7], "{joined:?}");
    assert_eq!((joined.member, joined.chosen), (Some(Member::KfCoarse), 1));
    assert_eq!(joined.first_run_um, coarse.first_run_um);
    let listed: Vec<(Member, usize)> = joined
        .members
        .iter()
        .map(|m| (m.member, m.chosen))
        .collect();
    assert_eq!(
        listed,
        [
            (Member::Both, 0),
            (Member::Kf, 0),
            (Member::KfCoarse, 1),
            (Member::Kp, 0)
        ],
        "every search, in member order, a search that cut nothing too"
    );
    // Without a portfolio the job's own pre-pass is the outcome.
    let own = outcome_of(None, &[2.0, 1.0], 1, 3);
    assert_eq!(combine_prepasses(vec![own.clone()]), Some(own));
    assert_eq!(combine_prepasses(Vec::new()), None);
}

#[test]
fn the_pre_pass_searches_are_the_portfolio_the_jobs_own_search_or_none() {
    let mut o = options(Case::Kf, Restart::Prepass);
    o.preset = Preset::Extended;
    assert_eq!(
        prepass_searches(&o),
        [Some(Member::Kf), Some(Member::KfCoarse)]
    );
    o.preset = Preset::Paper;
    assert_eq!(prepass_searches(&o), [None]);
    for restart in [Restart::Reference, Restart::Carry, Restart::Calibrated] {
        o.restart = restart;
        assert!(prepass_searches(&o).is_empty(), "{restart:?}");
    }
}

#[test]
fn a_pre_pass_joined_from_its_searches_is_the_pre_pass_of_each_in_one_process() {
    // The server runs each search's pre-pass as a task and joins them; the outcome must be what
    // the searches give one after the other.
    let m = two_passes();
    let mut o = options(Case::Kf, Restart::Prepass);
    o.preset = Preset::Extended;
    o.prepass_runs = Some(2);
    let p = problem(m, &o);
    let outcomes: Vec<PrepassOutcome> = prepass_searches(&o)
        .into_iter()
        .map(|member| member_prepass(m, &p, member, &mut || {}))
        .collect();
    for (outcome, member) in outcomes.iter().zip([Member::Kf, Member::KfCoarse]) {
        let pm = p.member(Some(member));
        let alone = prepass_restart(m, &pm, 2, &mut Separable::new(&pm), &mut || {});
        assert_eq!(outcome.first_run_um, alone.first_run_um, "{member:?}");
        assert_eq!(
            (outcome.restart, outcome.chosen),
            (alone.restart, alone.chosen)
        );
        assert_eq!(outcome.member, Some(member));
    }
    let joined = combine_prepasses(outcomes.clone()).unwrap();
    let best = outcomes
        .iter()
        .min_by(|a, b| a.first_run_um[a.chosen].total_cmp(&b.first_run_um[b.chosen]))
        .unwrap();
    assert_eq!(joined.restart, best.restart);
    assert_eq!(joined.members.len(), 2);
}

/// One cutting block over `wave`'s pass there and back, without a link: a long cutting run.
fn there_and_back() -> &'static Machine {
    static MACHINE: OnceLock<Machine> = OnceLock::new();
    MACHINE.get_or_init(|| {
        let options = WaveOptions::default();
        let mut poses = wave::toolpath(&options).blocks[0].poses.clone();
        let back: Vec<[f64; 6]> = poses.iter().rev().skip(1).copied().collect();
        poses.extend(back);
        let path = oga_engine::plan::Toolpath::new(vec![oga_engine::plan::ToolpathBlock::new(
            true,
            options.feed_mm_min,
            poses,
        )]);
        common::wave_machine_on(&options, &path)
    })
}

/// Case `kf` on [`there_and_back`]'s one long cutting run, cut at anchored seams every 1 000
/// steps with 60 anchor steps and no inner seam.
fn anchored_every_1000_steps(restart: Restart) -> SearchOptions {
    SearchOptions {
        segment_steps: 100_000,
        anchor_every: 1000,
        anchor_steps: 60,
        ..options(Case::Kf, restart)
    }
}

#[test]
fn a_long_cutting_run_splits_at_anchored_seams_that_nothing_is_searched_again_at() {
    let m = there_and_back();
    let o = anchored_every_1000_steps(Restart::Reference);
    let p = problem(m, &o);
    let plan = plan_segments(&m.trajectory, &o);
    let kinds: Vec<(Boundary, usize, usize)> = plan
        .iter()
        .map(|s| (s.boundary, s.warmup, s.anchor))
        .collect();
    assert_eq!(
        kinds,
        [(Boundary::Start, 0, 60), (Boundary::Anchored, 0, 0)],
        "{plan:?}"
    );
    assert!(
        m.trajectory.cutting[plan[1].start],
        "the seam lies inside cutting"
    );
    let mut parts = run_all(m, &p);
    // The first piece ends at the restart point: the next one starts from the restart prefix.
    assert_eq!(*parts[0].offsets.last().unwrap(), p.restart());
    let seams = repair_seams(m, &p, &mut parts, true, &mut || {
        panic!("nothing is searched again at an anchored seam")
    });
    assert_eq!(seams.len(), 1);
    assert_eq!(seams[0].boundary, Boundary::Anchored);
    assert_eq!((seams[0].steps, seams[0].gain_gap_steps), (0, 0));
    // 60 steps at K* in the middle of a pass at 50 mm/s leave the drives a few nanometres from
    // the restart prefix: far below the contour errors, and measured in the report.
    assert!(
        seams[0].residual_nm < 10.0,
        "residual {} nm",
        seams[0].residual_nm
    );
}

#[test]
fn anchor_options_outside_their_ranges_are_refused_by_name() {
    for (o, field) in [
        (
            SearchOptions {
                anchor_every: 500,
                ..SearchOptions::default()
            },
            "anchor_every",
        ),
        (
            SearchOptions {
                anchor_steps: 5,
                ..SearchOptions::default()
            },
            "anchor_steps",
        ),
        (
            SearchOptions {
                anchor_every: 1000,
                anchor_steps: 400,
                ..SearchOptions::default()
            },
            "anchor_steps",
        ),
    ] {
        assert_eq!(o.validate().unwrap_err().field, field);
    }
    let off = SearchOptions {
        anchor_every: 0,
        ..SearchOptions::default()
    };
    assert!(off.validate().is_ok());
}

/// `wave --passes 2` with the pre-pass's restart point (off `K*`), one search per segment: the
/// machine, the problem and its two whole pieces as searched.
fn two_searched_pieces() -> (&'static Machine, Problem, Vec<SegmentResult>) {
    let m = two_passes();
    let p0 = problem(m, &options(Case::Kf, Restart::Prepass));
    let (restart, _) = prepass(m, &p0, &mut Separable::new(&p0), &mut || {}).unwrap();
    let p = p0.with_restart(restart);
    let parts = run_all(m, &p);
    (m, p, parts)
}

#[test]
fn a_whole_piece_the_search_lost_keeps_k_star_held_and_still_ends_at_the_restart_point() {
    let (m, p, mut parts) = two_searched_pieces();
    assert!(is_whole_piece(&m.trajectory, &p, &parts[0].segment));
    // A search that went wrong: every KF of a tuned axis 8 steps of δ0 below the restart point.
    let mut lost = parts[0].clone();
    for o in &mut lost.offsets {
        for &a in &TUNED {
            o[a][1] = p.restart()[a][1] - 8;
        }
    }
    let kept = safeguarded(m, &p, lost.clone());
    let guard = kept.safeguard.expect("a whole piece is safeguarded");
    assert!(guard.fell_back, "{guard:?}");
    assert!(guard.holding_reference_um < guard.searched_um);
    let held = holding_reference(m, &p, &lost);
    assert_eq!(kept.offsets, held.offsets, "the piece keeps K* held");
    assert_eq!(kept.tally, lost.tally, "the work counted is the search's");
    assert_eq!(kept.start_state, lost.start_state);
    // K* while cutting, the restart point at the end: the next boundary stays independent.
    let cutting = &m.trajectory.cutting;
    let s = kept.segment;
    assert!((s.start + 1..=s.end).filter(|&k| cutting[k]).all(|k| TUNED
        .iter()
        .all(|&a| kept.offsets[k - s.start - 1][a] == [0, 0])));
    assert_eq!(*kept.offsets.last().unwrap(), p.restart());
    parts[0] = kept;
    let seams = repair_seams(m, &p, &mut parts, true, &mut || {
        panic!("nothing is searched again after a piece that fell back")
    });
    assert_eq!((seams[0].steps, seams[0].gain_gap_steps), (0, 0));
    assert!(seams[0].residual_nm < 1e-3, "{} nm", seams[0].residual_nm);
    let schedule = stitch(&p, m.trajectory.len(), &parts).unwrap();
    let (violations, _) = check_constraints(m, &p, &schedule);
    assert!(
        violations.is_empty(),
        "K* held keeps the rule: {violations:?}"
    );
}

#[test]
fn a_whole_piece_the_search_improves_keeps_its_search_bit_for_bit() {
    let (m, p, parts) = two_searched_pieces();
    for part in parts {
        let kept = safeguarded(m, &p, part.clone());
        let guard = kept.safeguard.expect("both pieces are whole");
        assert!(!guard.fell_back, "{guard:?}");
        assert!(guard.searched_um < guard.holding_reference_um, "{guard:?}");
        assert_eq!(bits(&kept.offsets), bits(&part.offsets));
    }
}

#[test]
fn segments_at_inner_seams_are_not_whole_pieces_and_are_not_safeguarded() {
    let m = three_passes();
    let o = SearchOptions {
        segment_steps: 400,
        warmup_steps: 100,
        ..options(Case::Kf, Restart::Reference)
    };
    let p = problem(m, &o);
    let plan = plan_segments(&m.trajectory, &o);
    let (inner, before_inner) = (1..plan.len())
        .find(|&i| plan[i].boundary == Boundary::Inner)
        .map(|i| (plan[i], plan[i - 1]))
        .expect("a run longer than 400 steps has an inner seam");
    assert!(!is_whole_piece(&m.trajectory, &p, &inner));
    assert!(
        !is_whole_piece(&m.trajectory, &p, &before_inner),
        "a segment that ends at an inner seam does not end at the restart point"
    );
    let result = SegmentRun::start(m, &p, inner).run_to_end(&mut Separable::new(&p));
    assert_eq!(safeguarded(m, &p, result.clone()), result);
}

#[test]
fn a_whole_piece_measured_alone_gives_the_error_of_the_whole_run_around_it() {
    let (m, p, parts) = two_searched_pieces();
    for part in &parts {
        let held = holding_reference(m, &p, part);
        for r in [part, &held] {
            let (alone, whole) = (piece_error_um(m, &p, r), segment_error_um(m, &p, r));
            assert_eq!(
                alone.to_bits(),
                whole.to_bits(),
                "segment {}: {alone} µm alone, {whole} µm in the whole run",
                r.segment.index
            );
        }
    }
}

#[test]
fn a_piece_that_keeps_k_star_held_is_handed_over_holding_k_star_when_searched_again() {
    let (m, p, mut parts) = two_searched_pieces();
    // The second piece lost (KP 0.8 and KF 0.6 below the restart point on every tuned axis;
    // K* held, the paper's gains, is itself far from the best here): it keeps K* held.
    let mut lost = parts[1].clone();
    for o in &mut lost.offsets {
        for &a in &TUNED {
            o[a] = [p.restart()[a][0] - 80, p.restart()[a][1] - 60];
        }
    }
    parts[1] = safeguarded(m, &p, lost);
    assert!(parts[1].holds_reference(), "{:?}", parts[1].safeguard);
    let held = parts[1].offsets.clone();
    // Without merging (`reconcile`), the hand-over searches the piece again from the true state,
    // which differs from its own start by the residual: holding K*, as its task did.
    let mut searched = 0;
    repair_seams(m, &p, &mut parts, false, &mut || searched += 1);
    assert!(searched > 0, "the piece was searched again");
    assert_eq!(
        parts[1].offsets, held,
        "the same K* held from the true state"
    );
    assert!(parts[1].holds_reference());
}

#[test]
fn a_start_held_worse_than_k_star_is_no_restart_point_where_the_plan_rests_inside_cutting() {
    // Without held errors the lowest first-run error wins, the first on a tie.
    assert_eq!(chosen_start(&[2.0, 1.0, 1.0], &[]), 1);
    // Held worse than K* (entry 0), the best searched start is not eligible; K* always is.
    assert_eq!(chosen_start(&[2.0, 1.0, 1.5], &[0.2, 0.6, 0.2]), 2);
    assert_eq!(chosen_start(&[2.0, 1.0], &[0.2, 0.6]), 0);
    assert_eq!(
        chosen_start(&[2.0, 1.0], &[0.2, 0.2]),
        1,
        "as good as K* held"
    );
}

#[test]
fn the_pre_pass_of_a_plan_with_anchored_seams_scores_each_start_held_on_the_whole_part() {
    let m = there_and_back();
    let o = anchored_every_1000_steps(Restart::Prepass);
    let p = problem(m, &o);
    assert!(rests_inside_cutting(&plan_segments(&m.trajectory, &o)));
    let outcome = prepass_restart(m, &p, 3, &mut Separable::new(&p), &mut || {});
    assert_eq!(
        outcome.held_um.len(),
        outcome.first_run_um.len(),
        "{outcome:?}"
    );
    let held = |offsets| {
        m.simulate_constant(p.gains(&offsets))
            .contour_summary(&m.trajectory.cutting)
            .mean_abs_um
    };
    assert_eq!(outcome.held_um[0], held(p.restart()), "entry 0 is REF");
    assert_eq!(outcome.held_um[outcome.chosen], held(outcome.restart));
    assert_eq!(
        outcome.chosen,
        chosen_start(&outcome.first_run_um, &outcome.held_um)
    );
    assert!(
        outcome.held_um[outcome.chosen] <= outcome.held_um[0],
        "the restart point held is no worse than K* held: {outcome:?}"
    );
}
