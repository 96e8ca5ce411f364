//! A portfolio named by the job (`search.members`), and its `…_chords` members: on a job
//! measured against the planned path, they search against the 6 ms chords and are kept by their
//! error against the path.

mod common;

use oga_engine::axis::{Axis, PerAxis};
use oga_engine::contour::PATH_POINTS_PER_SAMPLE;
use oga_engine::plan::dense_path;
use oga_engine::search::{
    keep_best, plan_segments, segment_error_um, Case, Member, Objective, Preset, Problem, Restart,
    SearchOptions, SegmentRun, SegmentSpec, Separable,
};
use oga_engine::trajectory::Machine;
use oga_engine::wave::{self, WaveOptions};
use std::sync::OnceLock;

const TUNED: [Axis; 3] = [Axis::Y, Axis::Z, Axis::A];

/// `wave --passes 1`, measured against its planned path (the default objective).
fn on_the_path() -> &'static Machine {
    static MACHINE: OnceLock<Machine> = OnceLock::new();
    MACHINE.get_or_init(|| {
        let options = WaveOptions::default();
        let machine = common::wave_machine(&options);
        let toolpath = wave::toolpath(&options);
        let path = dense_path(&machine.profile, &toolpath, PATH_POINTS_PER_SAMPLE).unwrap();
        machine.measured_against(path)
    })
}

use common::paper_gains;

/// Case `kf` searched by `kf` and `kf_chords` from `K*`.
fn options() -> SearchOptions {
    SearchOptions {
        case: Case::Kf,
        preset: Preset::Extended,
        members: Some(vec![Member::Kf, Member::KfChords]),
        restart: Restart::Reference,
        ..SearchOptions::default()
    }
}

fn searched(machine: &Machine, problem: &Problem, segment: SegmentSpec) -> Vec<PerAxis<[i32; 2]>> {
    SegmentRun::start(machine, problem, segment)
        .run_to_end(&mut Separable::new(problem))
        .offsets
}

#[test]
fn the_plan_searches_every_piece_once_per_named_member_in_their_order() {
    let machine = on_the_path();
    let options = options();
    assert_eq!(
        options.members(),
        vec![Some(Member::Kf), Some(Member::KfChords)]
    );
    let plan = plan_segments(&machine.trajectory, &options);
    assert!(
        plan.len() >= 2 && plan.len().is_multiple_of(2),
        "{} segments",
        plan.len()
    );
    for pair in plan.chunks(2) {
        assert_eq!((pair[0].start, pair[0].end), (pair[1].start, pair[1].end));
        assert_eq!(
            [pair[0].member, pair[1].member],
            [Some(Member::Kf), Some(Member::KfChords)]
        );
    }
    // Without `members` the preset's portfolio runs, and `paper` refuses a portfolio.
    let preset = SearchOptions {
        members: None,
        ..options.clone()
    };
    assert_eq!(
        preset.members(),
        vec![Some(Member::Kf), Some(Member::KfCoarse)]
    );
    let paper = SearchOptions {
        preset: Preset::Paper,
        ..options
    };
    assert_eq!(paper.validate().unwrap_err().field, "members");
}

#[test]
fn a_chords_member_searches_as_a_chords_job_would_and_is_kept_by_its_error_against_the_path() {
    let machine = on_the_path();
    assert!(machine.reference.is_measured_against_path());
    let chords = machine.measuring(Objective::Chords);
    assert!(!chords.reference.is_measured_against_path());
    assert!(std::ptr::eq(machine.measuring(Objective::Path), machine));
    // Built once and kept: every chords search of the job shares one copy.
    assert!(std::ptr::eq(machine.measuring(Objective::Chords), chords));
    // A clone builds its own, from its own fields.
    let clone = machine.clone();
    assert!(!std::ptr::eq(clone.measuring(Objective::Chords), chords));
    // A machine without a path (this copy, or setpoints given directly) measures as itself.
    assert!(std::ptr::eq(chords.measuring(Objective::Chords), chords));

    let options = options();
    let problem = Problem::new(&machine.profile, &options, &TUNED, paper_gains());
    let plan = plan_segments(&machine.trajectory, &options);
    let (kf_spec, chords_spec) = (plan[0], plan[1]);
    let kf = problem.member(Some(Member::Kf));
    let kf_chords = problem.member(Some(Member::KfChords));
    assert_eq!(kf_chords.options().objective, Objective::Chords);
    assert_eq!(kf.options().objective, Objective::Path);

    // The chords member's schedule is, bit for bit, the `kf` search on the machine measured
    // against the chords; and not the `kf` search against the path.
    let member = searched(machine, &kf_chords, chords_spec);
    let on_chords = searched(chords, &kf, kf_spec);
    let on_path = searched(machine, &kf, kf_spec);
    assert_eq!(member, on_chords);
    assert_ne!(
        member, on_path,
        "the objective changes what the search chooses"
    );

    // The portfolio keeps by the error against the path, for both searches alike.
    let results: Vec<_> = [(kf_spec, &kf), (chords_spec, &kf_chords)]
        .into_iter()
        .map(|(s, p)| SegmentRun::start(machine, p, s).run_to_end(&mut Separable::new(p)))
        .collect();
    let on_path_um: Vec<f64> = results
        .iter()
        .map(|r| segment_error_um(machine, &problem, r))
        .collect();
    let on_chords_um = segment_error_um(chords, &problem, &results[1]);
    assert_ne!(
        on_path_um[1], on_chords_um,
        "the two measures differ on wave"
    );
    let (kept, portfolio) = keep_best(machine, &problem, results);
    let choice = &portfolio.choices[0];
    let seen: Vec<f64> = choice.searches.iter().map(|s| s.mean_abs_um).collect();
    assert_eq!(seen, on_path_um);
    let best = if on_path_um[1] < on_path_um[0] { 1 } else { 0 };
    assert_eq!(choice.kept, [Member::Kf, Member::KfChords][best]);
    assert_eq!(kept.len(), 1);
}
