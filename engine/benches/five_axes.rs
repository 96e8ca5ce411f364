//! Cost per step of `both` against the number of tuned axes on the `cone` (docs/model.md §11), and the
//! approximate evaluators measured against the exact one, in one run on the same windows.
//!
//! For 2 … 5 tuned axes (Y A, Y A C, X Y A C, X Y Z A C) on the same window of `cone --passes 1`
//! (the middle of the contour, from the profile's default gains): ms per step of the exact
//! separable search (where it stays below a minute), of the surrogate and of the coordinate
//! descent; the surrogate's branch-and-bound pruning (model leaves evaluated per feasible
//! combination); and each approximate evaluator's gap to the exact one on that window
//! (`search::gap`).
//!
//! `cargo bench -p oga-engine --bench five_axes` (STEPS=n changes the window, default 5).

use oga_engine::axis::Axis;
use oga_engine::cone::{self, ConeOptions};
use oga_engine::contour::Window;
use oga_engine::plan::plan;
use oga_engine::profile::MachineProfile;
use oga_engine::search::Coordinate;
use oga_engine::search::{approximation_window, measure_approximation};
use oga_engine::search::{
    Case, Evaluator, EvaluatorKind, Preset, Problem, SearchOptions, SegmentRun, SegmentSpec,
    Separable, Surrogate,
};
use oga_engine::trajectory::{Machine, Trajectory};
use std::time::Instant;

fn main() {
    let steps: usize = std::env::var("STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let profile = MachineProfile::mikron_ucp710();
    let options = ConeOptions::default();
    let trajectory = Trajectory::from_plan(plan(&profile, &cone::toolpath(&options)).unwrap());
    let machine = Machine::new(
        profile.clone(),
        cone::tool(&options),
        Window {
            behind: 50,
            ahead: 25,
        },
        trajectory,
    );
    let gains = profile.axes.map(|_, p| p.default_gains);
    let axis_sets: [&[Axis]; 4] = [
        &[Axis::Y, Axis::A],
        &[Axis::Y, Axis::A, Axis::C],
        &[Axis::X, Axis::Y, Axis::A, Axis::C],
        &Axis::ALL,
    ];
    println!(
        "five_axes: cone --passes 1, case both, {steps} steps from the middle of the contour, {} threads",
        rayon::current_num_threads()
    );
    println!("| tuned axes | combinations/step | exact ms/step | surrogate ms/step | model leaves per feasible combination | surrogate: choices differing, missed reduction | coordinate ms/step | coordinate: choices differing, missed reduction |");
    println!("|---|---|---|---|---|---|---|---|");
    for axes in axis_sets {
        let search = |evaluator| SearchOptions {
            case: Case::Both,
            preset: Preset::Paper,
            evaluator,
            ..SearchOptions::default()
        };
        let problem = |evaluator| Problem::new(&profile, &search(evaluator), axes, gains);
        let p = problem(EvaluatorKind::Surrogate);
        let w = approximation_window(&machine, &p, steps).unwrap();
        // Timed from the K* prefix at the window's start, no warm-up.
        let window = SegmentSpec { warmup: 0, ..w };
        let ms_per_step = |ev: &mut dyn Evaluator| {
            let t = Instant::now();
            SegmentRun::start(&machine, &p, window).run_to_end(ev);
            1000.0 * t.elapsed().as_secs_f64() / steps as f64
        };
        let exact = ms_per_step(&mut Separable::new(&p));
        let mut surrogate = Surrogate::new(&p);
        let surrogate_ms = ms_per_step(&mut surrogate);
        let coordinate_ms = ms_per_step(&mut Coordinate::new(&p));
        let gap = |kind| {
            let p = problem(kind);
            let c = measure_approximation(&machine, &p, window).unwrap();
            format!(
                "{} of {}, {:.2} %",
                c.differing_choices, c.steps, c.missed_reduction_pct
            )
        };
        println!(
            "| {} | {} | {:.1} | {:.1} | {:.4} | {} | {:.1} | {} |",
            axes.iter()
                .map(|a| a.name().to_uppercase())
                .collect::<Vec<_>>()
                .join(" "),
            p.combinations(),
            exact,
            surrogate_ms,
            surrogate.leaves as f64 / surrogate.feasible.max(1) as f64,
            gap(EvaluatorKind::Surrogate),
            coordinate_ms,
            gap(EvaluatorKind::Coordinate),
        );
    }
}
