//! The five-axis `cone` benchmark (docs/model.md §11, after NAS 979): its geometry against closed forms,
//! its three program forms, and the five-axis search on a short window, where the approximate
//! evaluators are measured against the exact one.

use oga_engine::axis::Axis;
use oga_engine::cone::{self, ConeOptions};
use oga_engine::contour::Window;
use oga_engine::plan::plan;
use oga_engine::profile::MachineProfile;
use oga_engine::program::{self, ProgramFormat};
use oga_engine::search::{approximation_window, measure_approximation, ApproximationCheck};
use oga_engine::search::{
    Case, Evaluator, EvaluatorKind, PerCombination, Preset, Problem, SearchOptions, SegmentRun,
    SegmentSpec, Separable,
};
use oga_engine::trajectory::{Machine, Trajectory};
use std::f64::consts::PI;
use std::sync::OnceLock;

fn contours(n: usize) -> ConeOptions {
    ConeOptions {
        contours: n,
        ..ConeOptions::default()
    }
}

/// `cone --passes 2` on the built-in machine.
fn machine() -> &'static Machine {
    static MACHINE: OnceLock<Machine> = OnceLock::new();
    MACHINE.get_or_init(|| {
        let profile = MachineProfile::mikron_ucp710();
        let options = contours(2);
        let trajectory = Trajectory::from_plan(plan(&profile, &cone::toolpath(&options)).unwrap());
        Machine::new(
            profile,
            cone::tool(&options),
            Window {
                behind: 50,
                ahead: 25,
            },
            trajectory,
        )
    })
}

#[test]
fn the_contact_points_lie_on_the_cone_at_their_contour_height() {
    let m = machine();
    let options = contours(2);
    let (rot, base) = options.placement();
    let runs: Vec<_> = m.trajectory.cutting_runs().collect();
    assert_eq!(runs.len(), 2, "one cutting run per contour");
    let mut worst: f64 = 0.0;
    for (i, run) in runs.iter().enumerate() {
        let h = options.height(i);
        for k in run.clone() {
            // Back into the cone's frame: the height along its axis, the distance from it.
            let p = rot.inverse() * (m.reference.cc.points()[k] - base);
            let w = (p.z - h)
                .abs()
                .max((p.xy().norm() - options.radius(h)).abs());
            worst = worst.max(w);
        }
    }
    // As on `wave`, Eq. 6 estimates the contact point's feed direction from the tool tip's,
    // whose circle the lead tilts against the contact circle: 1.50 µm measured.
    assert!(worst < 2e-3, "contact points lie {worst} mm off the cone");
}

#[test]
fn a_sweeps_its_closed_form_range_and_c_turns_once_per_contour_without_unwinding() {
    let m = machine();
    let options = contours(2);
    let [a_min, a_max] = cone::a_range(&options);
    assert!(
        (a_min.to_degrees() - 65.1).abs() < 0.1,
        "{}",
        a_min.to_degrees()
    );
    assert!(
        (a_max.to_degrees() - 85.0).abs() < 0.1,
        "{}",
        a_max.to_degrees()
    );
    let sp = &m.trajectory.setpoints;
    let mut c_at_start = vec![];
    for run in m.trajectory.cutting_runs() {
        let a: Vec<f64> = run.clone().map(|k| sp[k][Axis::A.index()]).collect();
        let lo = a.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!((lo - a_min).abs() < 1e-3, "A min {} vs {}", lo, a_min);
        assert!((hi - a_max).abs() < 1e-3, "A max {} vs {}", hi, a_max);
        // The planner starts and ends every block at rest on its first and last pose: the
        // sample before a later contour's run (the lead-in's end) and its run's last sample.
        let c = |k: usize| sp[k][Axis::C.index()];
        let start = run.start.saturating_sub(1);
        let turn = c(run.end - 1) - c(start);
        assert!((turn + 2.0 * PI).abs() < 1e-9, "C turned {turn} rad");
        c_at_start.push(c(start));
    }
    // The first pose takes the branch A > 0 from home; the link keeps C (no unwinding).
    assert!(sp[0][Axis::A.index()] > 0.0);
    assert!((c_at_start[0].to_degrees() + 5.51).abs() < 0.01);
    assert!((c_at_start[1] - c_at_start[0] + 2.0 * PI).abs() < 1e-9);
}

#[test]
fn all_five_axes_move_while_cutting() {
    let m = machine();
    assert_eq!(m.trajectory.moving_axes(), Axis::ALL.to_vec());
    let run = m.trajectory.first_cutting_run().unwrap();
    for axis in Axis::ALL {
        let v: Vec<f64> = run
            .clone()
            .map(|k| m.trajectory.setpoints[k][axis.index()])
            .collect();
        let span = v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - v.iter().copied().fold(f64::INFINITY, f64::min);
        // At least 1 mm on X, Y, Z and 0.1 rad on A and C over one contour.
        let least = if axis.is_rotary() { 0.1 } else { 1.0 };
        assert!(span > least, "axis {axis} spans only {span}");
    }
}

#[test]
fn the_three_forms_of_cone_give_the_same_setpoints() {
    let m = MachineProfile::mikron_ucp710();
    let options = contours(2);
    let json = cone::toolpath(&options);
    let reference = plan(&m, &json).unwrap().setpoints;
    for format in [ProgramFormat::Apt, ProgramFormat::Gcode] {
        let text = program::write(format, &json, Some(&cone::tool(&options)), &m).unwrap();
        let parsed = program::parse(format, &text, &m).unwrap();
        let setpoints = plan(&m, &parsed.toolpath).unwrap().setpoints;
        assert_eq!(setpoints, reference, "{format:?}");
    }
}

/// `both` on all five axes, from the profile's default gains.
fn problem(options: SearchOptions) -> Problem {
    let m = machine();
    let gains = m.profile.axes.map(|_, p| p.default_gains);
    Problem::new(&m.profile, &options, &Axis::ALL, gains)
}

fn five_axes(levels: Vec<i32>, evaluator: EvaluatorKind) -> SearchOptions {
    SearchOptions {
        case: Case::Both,
        preset: Preset::Paper,
        levels,
        evaluator,
        ..SearchOptions::default()
    }
}

fn check(evaluator: EvaluatorKind, levels: Vec<i32>, steps: usize) -> ApproximationCheck {
    let p = problem(five_axes(levels, evaluator));
    let window = approximation_window(machine(), &p, steps).unwrap();
    measure_approximation(machine(), &p, window).expect("an approximate evaluator is measured")
}

#[test]
fn auto_runs_the_exact_search_where_it_fits_and_the_surrogate_beyond() {
    let small = problem(five_axes(vec![-1, 0, 1], EvaluatorKind::Auto));
    assert_eq!(small.combinations(), 9usize.pow(5));
    assert_eq!(
        oga_engine::search::evaluator_kind(&small),
        EvaluatorKind::Separable
    );
    let full = problem(five_axes(vec![-2, -1, 0, 1, 2], EvaluatorKind::Auto));
    assert_eq!(full.combinations(), 25usize.pow(5));
    assert_eq!(
        oga_engine::search::evaluator_kind(&full),
        EvaluatorKind::Surrogate
    );
    // An exact evaluator asked for explicitly beyond the limit is refused, naming the way out.
    let mut options = five_axes(vec![-2, -1, 0, 1, 2], EvaluatorKind::Separable);
    options.axes = Some(Axis::ALL.to_vec());
    let e = options.validate().unwrap_err();
    assert_eq!(e.field, "levels");
    assert!(e.message.contains("surrogate"), "{}", e.message);
}

#[test]
fn the_approximation_check_warms_up_like_a_segment_not_over_half_the_run() {
    let p = problem(five_axes(vec![-1, 0, 1], EvaluatorKind::Surrogate));
    let run = machine().trajectory.first_cutting_run().unwrap();
    let (first, last) = (run.start, run.end - 1);
    let warmup = p.options().warmup_steps;
    assert!(
        (first + last) / 2 > first + warmup,
        "the cone's first run is long enough to tell"
    );
    let window = approximation_window(machine(), &p, 4).unwrap();
    assert_eq!(
        window.start,
        (first + last) / 2,
        "the middle of the first cutting run"
    );
    assert_eq!(window.end, window.start + 4);
    assert_eq!(
        window.warmup, warmup,
        "the segments' warm-up, not the run up to its middle"
    );
}

#[test]
fn the_surrogate_finds_the_exact_choices_on_a_five_axis_cone_window() {
    // 3 levels per gain keep the exact search at 9⁵ = 59 049 combinations per step.
    let c = check(EvaluatorKind::Surrogate, vec![-1, 0, 1], 12);
    assert_eq!(c.exact, EvaluatorKind::Separable);
    assert_eq!(c.steps, 12);
    assert_eq!(c.differing_choices, 0, "{c:?}");
    assert_eq!(c.max_gap_mm2, 0.0, "{c:?}");
    assert!(c.scored_per_step[0] < c.scored_per_step[1] / 100.0, "{c:?}");
}

#[test]
fn coordinate_descent_lies_between_holding_and_the_exact_search_on_the_cone() {
    let c = check(EvaluatorKind::Coordinate, vec![-1, 0, 1], 12);
    assert!(
        c.mean_gap_mm2 >= 0.0 && c.max_gap_mm2 >= c.mean_gap_mm2,
        "{c:?}"
    );
    assert!((0.0..=100.0).contains(&c.missed_reduction_pct), "{c:?}");
}

#[test]
fn separable_and_per_combination_agree_bit_for_bit_with_five_tuned_axes() {
    let p = problem(SearchOptions {
        case: Case::Kf,
        preset: Preset::Paper,
        ..SearchOptions::default()
    });
    assert_eq!(p.combinations(), 5usize.pow(5));
    // From the K* prefix at the window's start: no warm-up, so the slow evaluator stays short.
    let window = SegmentSpec {
        warmup: 0,
        ..approximation_window(machine(), &p, 4).unwrap()
    };
    let run = |ev: &mut dyn Evaluator| {
        let mut run = SegmentRun::start(machine(), &p, window);
        let mut log = vec![];
        while let Some(o) = run.step(ev) {
            log.push(o);
        }
        (log, run.finish().offsets)
    };
    let fast = run(&mut Separable::new(&p));
    let slow = run(&mut PerCombination);
    assert_eq!(fast.0, slow.0);
    assert_eq!(fast.1, slow.1);
}

#[test]
fn the_surrogate_search_does_not_depend_on_the_thread_count() {
    let p = problem(five_axes(vec![-2, -1, 0, 1, 2], EvaluatorKind::Surrogate));
    let window = SegmentSpec {
        warmup: 0,
        ..approximation_window(machine(), &p, 30).unwrap()
    };
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut run = SegmentRun::start(machine(), &p, window);
            let mut ev = oga_engine::search::Surrogate::new(&p);
            let mut log = vec![];
            while let Some(o) = run.step(&mut ev) {
                log.push(o);
            }
            (log, run.finish().offsets)
        })
    };
    let one = on(1);
    assert!(
        one.0.iter().any(|o| o.levels != one.0[0].levels),
        "the window moves the gains"
    );
    assert_eq!(one, on(3));
}
