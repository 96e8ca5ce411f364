//! Receding-horizon search: evaluator exactness, holding, resume, determinism, calibration.

mod common;

use oga_engine::axis::Gains;
use oga_engine::axis::{Axis, PerAxis};
use oga_engine::calibrate::{calibrate, KF_STEP, KP_STEP};
use oga_engine::profile::MachineProfile;
use oga_engine::search::{
    training_drives, Boundary, Case, Checkpoint, Evaluator, PerCombination, Preset, Problem,
    SearchOptions, SearchState, SegmentResult, SegmentRun, SegmentSpec, Separable, StepOutcome,
};
use oga_engine::trajectory::Machine;
use oga_engine::wave::WaveOptions;
use std::sync::OnceLock;

const TUNED: [Axis; 3] = [Axis::Y, Axis::Z, Axis::A];

/// `wave --passes 1` on the built-in machine.
fn machine() -> &'static Machine {
    static MACHINE: OnceLock<Machine> = OnceLock::new();
    MACHINE.get_or_init(|| common::wave_machine(&WaveOptions::default()))
}

/// The paper's fixed gains as `K*`.
fn paper_gains() -> PerAxis<Gains> {
    let mut g = MachineProfile::mikron_ucp710()
        .axes
        .map(|_, p| p.default_gains);
    g.y = Gains { kp: 1.2, kf: 0.9 };
    g.z = Gains { kp: 1.8, kf: 0.8 };
    g.a = Gains { kp: 1.0, kf: 0.9 };
    g
}

fn problem(options: SearchOptions) -> Problem {
    Problem::new(&machine().profile, &options, &TUNED, paper_gains())
}

fn window(start: usize, steps: usize, warmup: usize) -> SegmentSpec {
    SegmentSpec {
        index: 0,
        start,
        end: start + steps,
        warmup,
        boundary: Boundary::Inner,
        member: None,
        anchor: 0,
    }
}

fn run(problem: &Problem, segment: SegmentSpec, evaluator: &mut dyn Evaluator) -> SegmentResult {
    SegmentRun::start(machine(), problem, segment).run_to_end(evaluator)
}

/// The segment's result and what each of its steps decided.
fn run_logged(
    problem: &Problem,
    segment: SegmentSpec,
    evaluator: &mut dyn Evaluator,
) -> (SegmentResult, Vec<StepOutcome>) {
    let mut run = SegmentRun::start(machine(), problem, segment);
    let mut log = Vec::new();
    while let Some(o) = run.step(evaluator) {
        log.push(o);
    }
    (run.finish(), log)
}

/// JSON text of a value: equal text means bit-identical floats (`float_roundtrip`).
fn bits<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap()
}

#[test]
fn separable_and_per_combination_evaluators_agree_bit_for_bit_on_30_steps_of_wave() {
    // `both` with three levels per gain (729 combinations) keeps the slow reference evaluator
    // within a few seconds; `kp` and `kf` use the default five levels.
    let cases = [
        (Case::Kp, vec![-2, -1, 0, 1, 2]),
        (Case::Kf, vec![-2, -1, 0, 1, 2]),
        (Case::Both, vec![-1, 0, 1]),
    ];
    let mut discarded = 0;
    for (case, levels) in cases {
        let p = problem(SearchOptions {
            case,
            levels,
            ..SearchOptions::default()
        });
        // A window in the tight zone of the pass, where the constraints bind.
        let segment = window(230, 30, 0);
        let (fast, fast_log) = run_logged(&p, segment, &mut Separable::new(&p));
        let (slow, slow_log) = run_logged(&p, segment, &mut PerCombination);
        assert_eq!(fast_log.len(), 30);
        for (a, b) in fast_log.iter().zip(&slow_log) {
            assert_eq!(
                a.levels, b.levels,
                "{case:?} step {}: different choice",
                a.k
            );
            assert_eq!(
                a.cost.to_bits(),
                b.cost.to_bits(),
                "{case:?} step {}: cost",
                a.k
            );
            assert_eq!(
                a.hold_cost.to_bits(),
                b.hold_cost.to_bits(),
                "{case:?} step {}",
                a.k
            );
            assert_eq!(
                (a.scored, a.discarded),
                (b.scored, b.discarded),
                "{case:?} step {}",
                a.k
            );
            assert!(
                a.cost <= a.hold_cost,
                "the choice is never worse than holding"
            );
        }
        assert_eq!(bits(&fast), bits(&slow), "{case:?}: schedules differ");
        assert!(
            fast_log
                .iter()
                .any(|o| o.levels != PerAxis::from_fn(|_| [0, 0])),
            "{case:?}: the search never moved"
        );
        discarded += fast_log.iter().map(|o| o.discarded).sum::<u64>();
        assert_eq!(
            fast.tally.discarded,
            fast_log.iter().map(|o| o.discarded).sum::<u64>()
        );
    }
    assert!(
        discarded > 0,
        "the window should exercise the constraint rule"
    );
}

#[test]
fn holding_is_always_feasible_when_every_change_breaks_the_current_change_limit() {
    for case in [Case::Kf, Case::Both] {
        let p = problem(SearchOptions {
            case,
            k0: 1e-12,
            levels: vec![-1, 0, 1],
            ..SearchOptions::default()
        });
        let (result, log) = run_logged(&p, window(200, 80, 0), &mut Separable::new(&p));
        for (i, o) in result.offsets.iter().enumerate() {
            assert_eq!(
                *o,
                PerAxis::from_fn(|_| [0, 0]),
                "{case:?}: sample {} left K*",
                201 + i
            );
        }
        assert!(log.iter().all(|o| o.scored >= 1 && o.cost == o.hold_cost));
    }
}

#[test]
fn resume_from_checkpoint_is_bit_identical() {
    let p = problem(SearchOptions {
        case: Case::Both,
        levels: vec![-1, 0, 1],
        ..SearchOptions::default()
    });
    let segment = window(150, 40, 20);
    let straight = run(&p, segment, &mut Separable::new(&p));

    let mut ev = Separable::new(&p);
    let mut first = SegmentRun::start(machine(), &p, segment);
    for _ in 0..27 {
        first.step(&mut ev).unwrap();
    }
    let text = first.checkpoint().to_json();
    drop(first);
    let checkpoint = Checkpoint::from_json(&text).unwrap();
    assert_eq!(
        checkpoint.to_json(),
        text,
        "checkpoint JSON round-trips exactly"
    );
    // A fresh evaluator, as a different worker would have.
    let resumed = SegmentRun::resume(machine(), &p, checkpoint)
        .unwrap()
        .run_to_end(&mut Separable::new(&p));
    assert_eq!(bits(&resumed), bits(&straight));
}

#[test]
fn a_checkpoint_from_another_segment_is_refused() {
    let p = problem(SearchOptions {
        case: Case::Kf,
        ..SearchOptions::default()
    });
    let mut ev = Separable::new(&p);
    let mut seg = SegmentRun::start(machine(), &p, window(100, 10, 0));
    seg.step(&mut ev);
    let mut cp = seg.checkpoint().clone();
    cp.schedule.clear();
    assert!(SegmentRun::resume(machine(), &p, cp).is_err());
}

#[test]
fn a_checkpoint_whose_offsets_leave_the_gain_ranges_is_refused_naming_them() {
    let p = problem(SearchOptions {
        case: Case::Kf,
        ..SearchOptions::default()
    });
    let mut ev = Separable::new(&p);
    let mut seg = SegmentRun::start(machine(), &p, window(100, 10, 0));
    for _ in 0..3 {
        seg.step(&mut ev);
    }
    let good = seg.checkpoint().clone();
    let axis = p.tuned()[0];
    // KF 10 000·δ0 = 10 above the reference: far outside every KF range.
    let mut state = good.clone();
    state.state.offsets[axis] = [0, 10_000];
    let err = SegmentRun::resume(machine(), &p, state)
        .err()
        .expect("refused");
    assert_eq!(
        err.field,
        format!("checkpoint.state.offsets.{}", axis.name())
    );
    let mut decided = good.clone();
    decided.schedule[1][axis] = [0, -10_000];
    let err = SegmentRun::resume(machine(), &p, decided)
        .err()
        .expect("refused");
    assert_eq!(err.field, format!("checkpoint.schedule[1].{}", axis.name()));
    let untuned = Axis::ALL
        .into_iter()
        .find(|a| !p.tuned().contains(a))
        .unwrap();
    let mut moved = good.clone();
    moved.state.offsets[untuned] = [1, 0];
    assert!(SegmentRun::resume(machine(), &p, moved).is_err());
    assert!(SegmentRun::resume(machine(), &p, good).is_ok());
}

#[test]
fn the_same_job_gives_the_same_schedule_with_one_and_two_threads() {
    let p = problem(SearchOptions {
        case: Case::Both,
        levels: vec![-1, 0, 1],
        ..SearchOptions::default()
    });
    let segment = window(300, 40, 10);
    let on = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| bits(&run(&p, segment, &mut Separable::new(&p))))
    };
    assert_eq!(on(1), on(2));
}

#[test]
fn a_segment_whose_warm_up_reaches_sample_zero_equals_the_single_run() {
    let p = problem(SearchOptions {
        case: Case::Kf,
        ..SearchOptions::default()
    });
    let whole = run(&p, window(0, 120, 0), &mut Separable::new(&p));
    let part = run(&p, window(60, 60, 60), &mut Separable::new(&p));
    assert_eq!(bits(&whole.offsets[60..]), bits(&part.offsets));
}

#[test]
fn calibration_finds_a_coordinate_wise_grid_minimum_in_the_ranges() {
    let m = machine();
    let start = paper_gains();
    let cal = calibrate(m, &TUNED, start, 2).unwrap();
    let mean = |g: PerAxis<Gains>| {
        m.simulate_constant(g)
            .contour_summary(&m.trajectory.cutting)
            .mean_abs_um
    };
    let best = mean(cal.gains);
    assert!(
        (best - cal.mean_abs_um).abs() < 1e-9,
        "reported {} vs simulated {best}",
        cal.mean_abs_um
    );
    assert!(best <= mean(start), "K* must beat the start");
    let check = cal.check.as_ref().expect("every calibration is checked");
    assert!(check.method.starts_with("multi-start"), "{}", check.method);
    assert!(check.gap_um >= 0.0);
    assert!((cal.mean_abs_um - check.best_mean_abs_um).abs() < 1e-12);
    assert!(cal.mean_abs_um <= check.descent_mean_abs_um);
    for axis in TUNED {
        let p = &m.profile.axes[axis];
        let g = cal.gains[axis];
        assert!(
            g.kp >= p.kp_range[0]
                && g.kp <= p.kp_range[1]
                && g.kf >= p.kf_range[0]
                && g.kf <= p.kf_range[1]
        );
        for (dkp, dkf) in [
            (KP_STEP, 0.0),
            (-KP_STEP, 0.0),
            (0.0, KF_STEP),
            (0.0, -KF_STEP),
        ] {
            let n = Gains {
                kp: g.kp + dkp,
                kf: g.kf + dkf,
            };
            if n.kp < p.kp_range[0] - 1e-9
                || n.kp > p.kp_range[1] + 1e-9
                || n.kf < p.kf_range[0] - 1e-9
                || n.kf > p.kf_range[1] + 1e-9
            {
                continue;
            }
            let mut probe = cal.gains;
            probe[axis] = n;
            assert!(mean(probe) >= best - 1e-9, "axis {axis}: {n:?} beats K*");
        }
    }
    // Untuned axes keep their gains.
    assert_eq!(cal.gains.x, start.x);
}

#[test]
fn calibration_refuses_a_kp_range_beyond_the_stability_bound() {
    let mut m = machine().clone();
    m.profile.axes.y.kp_range = [0.9, 3.6];
    let err = calibrate(&m, &TUNED, paper_gains(), 2).unwrap_err();
    assert_eq!(err.field, "axes.y.kp_range");
}

#[test]
fn a_robust_step_scores_the_mean_of_the_horizon_cost_over_its_training_models() {
    let m = machine();
    let options = |preset| SearchOptions {
        case: Case::Kf,
        preset,
        ..SearchOptions::default()
    };
    let robust = problem(options(Preset::Robust));
    let extended = problem(options(Preset::Extended));
    assert_eq!(robust.training().len(), 2);
    assert!(extended.training().is_empty());
    let k = 300;
    let setpoints = &m.trajectory.setpoints;
    let state = SearchState {
        k,
        drives: PerAxis::from_fn(|a| m.drives[a].at_rest(setpoints[k][a.index()])),
        offsets: PerAxis::from_fn(|_| [0, 0]),
    };
    let on = |drives: PerAxis<_>| {
        let mut machine = m.clone();
        machine.drives = drives;
        Separable::new(&extended).evaluate(&machine, &extended, &state)
    };
    let nominal = on(m.drives);
    let trained: Vec<StepOutcome> = training_drives(&m.profile).into_iter().map(on).collect();
    assert!(
        trained.iter().all(|o| o.hold_cost != nominal.hold_cost),
        "the training models must differ from the nominal one here"
    );
    let step = Separable::new(&robust).evaluate(m, &robust, &state);
    let mean = (nominal.hold_cost + trained[0].hold_cost + trained[1].hold_cost) / 3.0;
    assert_eq!(step.hold_cost.to_bits(), mean.to_bits());
    assert!(step.cost <= step.hold_cost);
}

#[test]
fn the_robust_preset_refuses_the_evaluator_that_scores_one_model() {
    let err = SearchOptions {
        preset: Preset::Robust,
        evaluator: oga_engine::search::EvaluatorKind::PerCombination,
        ..SearchOptions::default()
    }
    .validate()
    .unwrap_err();
    assert_eq!(err.field, "evaluator");
}
