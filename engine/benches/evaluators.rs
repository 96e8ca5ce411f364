//! Separable vs per-combination evaluator on the same 20 steps of `wave`, case `both`
//! (15 625 combinations per step): both are timed in one run and the ratio printed.

use oga_engine::axis::Axis;
use oga_engine::contour::Window;
use oga_engine::plan::plan;
use oga_engine::profile::MachineProfile;
use oga_engine::search::{
    Case, Evaluator, PerCombination, Problem, SearchOptions, SegmentRun, SegmentSpec, Separable,
};
use oga_engine::trajectory::{Machine, Trajectory};
use oga_engine::wave::{self, WaveOptions};
use std::time::Instant;

fn main() {
    let profile = MachineProfile::mikron_ucp710();
    let options = WaveOptions::default();
    let trajectory = Trajectory::from_plan(plan(&profile, &wave::toolpath(&options)).unwrap());
    let machine = Machine::new(
        profile.clone(),
        wave::tool(&options),
        Window {
            behind: 50,
            ahead: 25,
        },
        trajectory,
    );
    let gains = profile.axes.map(|_, p| p.default_gains);
    let search = SearchOptions {
        case: Case::Both,
        ..SearchOptions::default()
    };
    let problem = Problem::new(&profile, &search, &[Axis::Y, Axis::Z, Axis::A], gains);
    let segment = SegmentSpec {
        boundary: oga_engine::search::Boundary::Start,
        index: 0,
        start: 230,
        end: 250,
        warmup: 0,
        member: None,
        anchor: 0,
    };
    let time = |ev: &mut dyn Evaluator| {
        let t = Instant::now();
        let result = SegmentRun::start(&machine, &problem, segment).run_to_end(ev);
        (
            t.elapsed().as_secs_f64(),
            serde_json::to_string(&result).unwrap(),
        )
    };
    let (fast, a) = time(&mut Separable::new(&problem));
    let (slow, b) = time(&mut PerCombination);
    assert_eq!(a, b, "the evaluators disagree");
    println!(
        "evaluators/both/20 steps ({} combinations/step, {} threads): separable {:.3} s, per-combination {:.3} s, ratio {:.1}x (identical schedules)",
        problem.combinations(),
        rayon::current_num_threads(),
        fast,
        slow,
        slow / fast
    );
}
