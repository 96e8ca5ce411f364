//! Programs as CAM posts write them (docs/model.md §10, "Programs as posts write them"): rounded
//! coordinates, inverse-time moves in TCP mode, work offsets, a first move that leaves axes
//! out, tool words; planned within a tolerance, blended through block transitions.

use oga_engine::kinematics::{fkt_joints, ikt, Pose};
use oga_engine::plan::{plan, PathTolerance, StopCause, Toolpath};
use oga_engine::profile::MachineProfile;
use oga_engine::program::{self, AxisPosition, Program, ProgramFormat, ReadOptions};
use oga_engine::wave::{self, WaveOptions};
use oga_engine::Vector3;

fn mikron() -> MachineProfile {
    MachineProfile::mikron_ucp710()
}

fn gcode_with(text: &str, options: &ReadOptions) -> Program {
    program::parse_with(ProgramFormat::Gcode, text, &mikron(), options)
        .unwrap_or_else(|e| panic!("{e}"))
}

fn gcode(text: &str) -> Program {
    gcode_with(text, &ReadOptions::for_profile(&mikron()))
}

fn with_tolerance(mut tp: Toolpath) -> Toolpath {
    tp.tolerance = Some(PathTolerance::DEFAULT);
    tp
}

/// A five-axis finishing pass in the style of a LinuxCNC XYZAC post: `M428` (TCP on), `G93`,
/// `G54`, 3 decimals, a rapid approach, then `moves` inverse-time moves of about `step` mm
/// whose tool tip climbs a helix of radius 30 mm while A and C turn, at 300 mm/min; `M429`.
/// Returns the text and the sum of the moves' programmed durations, s.
fn tcp_program(moves: usize, step: f64) -> (String, f64) {
    let mut out = String::from("(five-axis pass, posted)\nG54\nM428 ;TCP on\nG93\nS8000 M3\n");
    let pose = |t: f64| {
        let angle = t / 30.0;
        let cl = Vector3::new(30.0 * angle.cos(), 30.0 * angle.sin(), 10.0 + 0.05 * t);
        let a = -40.0 + 8.0 * (t / 25.0).sin();
        let c = -30.0 + angle.to_degrees();
        (cl, a, c)
    };
    let (cl, a, c) = pose(0.0);
    out += &format!(
        "G0 X{:.3} Y{:.3} Z{:.3} A{a:.3} C{c:.3}\n",
        cl.x,
        cl.y,
        cl.z + 5.0
    );
    out += &format!("G0 Z{:.3}\n", cl.z + 1.0);
    let mut last = Vector3::new(cl.x, cl.y, cl.z + 1.0);
    let mut programmed = 0.0;
    for i in 0..=moves {
        let (cl, a, c) = pose(i as f64 * step);
        let cl = Vector3::new(
            (cl.x * 1e3).round() / 1e3,
            (cl.y * 1e3).round() / 1e3,
            (cl.z * 1e3).round() / 1e3,
        );
        let minutes = (cl - last).norm() / 300.0;
        programmed += 60.0 * minutes;
        out += &format!(
            "G1 X{:.3} Y{:.3} Z{:.3} A{a:.3} C{c:.3} F{:.0}\n",
            cl.x,
            cl.y,
            cl.z,
            1.0 / minutes
        );
        last = cl;
    }
    out += "G0 Z60\nM5\nM429 ;TCP off\nM30\n";
    (out, programmed)
}

#[test]
fn a_tcp_program_in_inverse_time_blends_its_moves_and_runs_them_in_their_programmed_time() {
    let (text, programmed_s) = tcp_program(400, 0.4);
    let p = gcode(&text);
    assert_eq!(p.notes.applied.get("M428 (TCP on)"), Some(&1));
    assert_eq!(p.notes.applied.get("M429 (TCP off)"), Some(&1));
    assert!(p.notes.work_offsets.contains_key("G54"), "{:?}", p.notes);
    let planned = plan(&mikron(), &with_tolerance(p.toolpath)).unwrap();
    let s = &planned.summary;
    // The F of each move is rounded to whole units: the programmed time is the F's own.
    let f_sum = s.programmed_cutting_s;
    assert!(
        (f_sum / programmed_s - 1.0).abs() < 0.01,
        "{f_sum} s by the F words, {programmed_s} s by the chords"
    );
    assert!(
        s.planned_cutting_s < 1.10 * s.programmed_cutting_s,
        "planned {} s for {} s programmed",
        s.planned_cutting_s,
        s.programmed_cutting_s
    );
    // Rests where the motion kind changes, at the corner from the plunge into the pass and at
    // the end: none inside the pass.
    assert_eq!(
        s.stops,
        [
            (StopCause::MotionKind, 2),
            (StopCause::Corner, 1),
            (StopCause::ProgramEnd, 1)
        ]
        .into(),
        "{s:?}"
    );
    assert_eq!(s.near_stops, 0, "{s:?}");
    assert!(s.deviation.max_um <= 1e3 * PathTolerance::DEFAULT.position_mm);
    assert!(s.deviation.max_orientation_deg <= PathTolerance::DEFAULT.orientation_deg);
}

#[test]
fn with_tcp_the_tool_tip_is_in_workpiece_coordinates_and_without_it_the_words_are_machine_axes() {
    let words = "G0 X10 Y-5 Z20 A-30 C45\n";
    let tcp = gcode(&format!("G43.4 H1\n{words}"));
    let machine = gcode(words);
    let [x, y, z, i, j, k] = tcp.toolpath.blocks[0].poses[0];
    assert!(
        (x - 10.0).abs() < 1e-12 && (y + 5.0).abs() < 1e-12 && (z - 20.0).abs() < 1e-12,
        "{x} {y} {z}"
    );
    let (a, c) = ((-30.0f64).to_radians(), 45.0f64.to_radians());
    let u = Vector3::new(c.sin() * a.sin(), c.cos() * a.sin(), a.cos());
    assert!((Vector3::new(i, j, k) - u).norm() < 1e-12);
    // The machine axes come from the IKT, on the branch of the program's rotary words.
    let q = tcp.toolpath.blocks[0].joints.as_ref().unwrap()[0];
    assert!(
        (q[3] - a).abs() < 1e-12 && (q[4] - c).abs() < 1e-12,
        "{q:?}"
    );
    let back = fkt_joints(mikron().table_height_mm, &q);
    assert!((back.cl - Vector3::new(10.0, -5.0, 20.0)).norm() < 1e-9);
    // Without TCP the same words are the machine's axes.
    let qm = machine.toolpath.blocks[0].joints.as_ref().unwrap()[0];
    assert_eq!(qm[..3], [10.0, -5.0, 20.0]);
    // G43.5 gives the tool axis as I J K.
    let vector = gcode("G43.5 H1\nG0 X10 Y-5 Z20 I0 J0.6 K0.8\n");
    let pose = vector.toolpath.blocks[0].poses[0];
    assert!(
        (pose[4] - 0.6).abs() < 1e-12 && (pose[5] - 0.8).abs() < 1e-12,
        "{pose:?}"
    );
}

#[test]
fn work_offsets_move_the_program_and_a_partial_first_move_starts_from_the_start_position() {
    let mut options = ReadOptions::for_profile(&mikron());
    options.work_offsets.insert(
        "G55".into(),
        AxisPosition {
            x_mm: 100.0,
            y_mm: -50.0,
            z_mm: 10.0,
            ..AxisPosition::default()
        },
    );
    options.start = [1.0, 2.0, 250.0, 0.0, 0.0];
    let p = gcode_with("G55\nG0 Z5\nG1 X10 Y10 F600\n", &options);
    let q = p.toolpath.blocks[0].joints.as_ref().unwrap()[0];
    // Z from the program plus the offset; X Y A C from the start (the offset was not on them).
    assert_eq!(q, [1.0, 2.0, 15.0, 0.0, 0.0]);
    let start = p.notes.start.as_ref().expect("a partial first move");
    assert_eq!(start.axes, ["x", "y", "a", "c"]);
    assert_eq!(start.position.z_mm, 250.0);
    let q = p.toolpath.blocks[1].joints.as_ref().unwrap()[0];
    assert_eq!(q[..3], [110.0, -40.0, 15.0]);
    assert_eq!(p.notes.work_offsets["G55"].x_mm, 100.0);
    // An offset the job does not give is zero, and listed as such.
    let zero = gcode("G54 G0 X1 Y2 Z3 A0 C0\n");
    assert_eq!(zero.notes.work_offsets["G54"], AxisPosition::default());
    assert_eq!(
        zero.toolpath.blocks[0].joints.as_ref().unwrap()[0],
        [1.0, 2.0, 3.0, 0.0, 0.0]
    );
}

#[test]
fn the_jobs_one_tool_is_accepted_and_a_change_to_another_is_refused_naming_its_line() {
    let ok = gcode("T3 M6\nG0 X0 Y0 Z10 A0 C0\nT3 M6\nG1 X5 F100\n");
    assert_eq!(ok.notes.tool_number, Some(3));
    let e = program::parse(
        ProgramFormat::Gcode,
        "T3 M6\nG0 X0 Y0 Z10 A0 C0\nT4\nM6\n",
        &mikron(),
    )
    .unwrap_err();
    assert_eq!((e.line, e.word.as_str()), (4, "M6"), "{e}");
    assert!(e.message.contains("tool 3 to tool 4"), "{e}");
    let e = program::parse(
        ProgramFormat::Apt,
        "LOADTL/1\nFEDRAT/100\nGOTO/0,0,0\nLOADTL/2\nGOTO/1,0,0\n",
        &mikron(),
    )
    .unwrap_err();
    assert_eq!((e.line, e.word.as_str()), (4, "LOADTL"), "{e}");
}

#[test]
fn apt_end_stops_the_machine_and_fini_ends_the_program() {
    let p = program::parse(
        ProgramFormat::Apt,
        "FEDRAT/600\nGOTO/0,0,0\nGOTO/10,0,0\nEND\nGOTO/20,0,0\nEND\nFINI\n",
        &mikron(),
    )
    .unwrap();
    let b = &p.toolpath.blocks;
    assert_eq!(b.len(), 2);
    assert_eq!(b[0].stop, Some(StopCause::End));
    assert_eq!(p.notes.applied.get("END"), Some(&2));
    let after = program::parse(
        ProgramFormat::Apt,
        "FEDRAT/600\nGOTO/0,0,0\nFINI\nGOTO/1,0,0\n",
        &mikron(),
    )
    .unwrap_err();
    assert_eq!(after.line, 4);
}

#[test]
fn exact_stops_optional_stops_and_blending_words_rest_where_they_say() {
    let p = gcode(
        "G0 X0 Y0 Z10 A0 C0\nG1 X5 F600\nG9 X10\nX15\nM1\nX20\nG61\nX25\nX30\nG64 P0.02\nX35\n",
    );
    let causes: Vec<Option<StopCause>> = p.toolpath.blocks.iter().map(|b| b.stop).collect();
    assert_eq!(
        causes,
        [
            Some(StopCause::MotionKind),
            Some(StopCause::ExactStop),
            Some(StopCause::OptionalStop),
            Some(StopCause::ExactStop),
            Some(StopCause::ExactStop),
            None
        ]
    );
    assert_eq!(p.notes.tolerance_mm, Some(0.02));
}

#[test]
fn a_sharp_corner_is_a_rest_and_a_gentle_one_is_blended() {
    let text = "G0 X0 Y0 Z130 A0 C0\nG1 X20 F3000\nX20.5 Y10\nX21 Y30\nX40 Y30.5\n";
    let p = gcode(text);
    let planned = plan(&mikron(), &with_tolerance(p.toolpath)).unwrap();
    let s = &planned.summary;
    // The turn of about 60° at (21, 30) rests; the turns of about 3° and 24° blend.
    assert_eq!(s.stops.get(&StopCause::Corner), Some(&2), "{s:?}");
    assert!(s.deviation.max_um <= 10.0, "{s:?}");
}

#[test]
fn a_rotary_only_move_in_inverse_time_takes_its_programmed_time() {
    let p = gcode("G0 X0 Y0 Z130 A0 C0\nG93 G1 C90 F60\nG1 X10 C90 F600\n");
    let feeds = p.toolpath.blocks[1].feeds_mm_min.as_ref().unwrap();
    // 90° in 1/60 min reads as 90 · 60 = 5 400 degrees per minute.
    assert!((feeds[0] - 5400.0).abs() < 1e-6, "{feeds:?}");
    let planned = plan(&mikron(), &with_tolerance(p.toolpath)).unwrap();
    assert!(
        planned.summary.programmed_s > 1.0 - 1e-9,
        "{:?}",
        planned.summary
    );
}

/// `wave --passes 1` as APT with every number rounded to `decimals`.
fn rounded_wave_apt(decimals: usize) -> String {
    let options = WaveOptions::default();
    let text = program::write(
        ProgramFormat::Apt,
        &wave::toolpath(&options),
        Some(&wave::tool(&options)),
        &mikron(),
    )
    .unwrap();
    text.lines()
        .map(|line| match line.strip_prefix("GOTO/") {
            Some(values) => {
                let v: Vec<String> = values
                    .split(',')
                    .map(|x| format!("{:.*}", decimals, x.parse::<f64>().unwrap()))
                    .collect();
                format!("GOTO/{}\n", v.join(","))
            }
            None => format!("{line}\n"),
        })
        .collect()
}

#[test]
fn a_program_rounded_to_three_decimals_plans_as_fast_as_the_exact_one_within_its_tolerance() {
    let plan_of = |text: &str| {
        let p = program::parse(ProgramFormat::Apt, text, &mikron()).unwrap();
        plan(&mikron(), &with_tolerance(p.toolpath)).unwrap()
    };
    let exact = plan_of(&rounded_wave_apt(12));
    for decimals in [3, 4] {
        let rounded = plan_of(&rounded_wave_apt(decimals));
        let ratio = rounded.setpoints.len() as f64 / exact.setpoints.len() as f64;
        assert!(
            (ratio - 1.0).abs() < 0.02,
            "{decimals} decimals: {} samples, exact {}",
            rounded.setpoints.len(),
            exact.setpoints.len()
        );
        let d = &rounded.summary.deviation;
        assert!(
            d.max_um <= 1e3 * PathTolerance::DEFAULT.position_mm,
            "{d:?}"
        );
        assert!(d.max_orientation_deg <= PathTolerance::DEFAULT.orientation_deg);
        assert_eq!(d.points, 805);
    }
}

#[test]
fn a_path_without_a_tolerance_goes_through_every_point() {
    let tp = wave::toolpath(&WaveOptions::default());
    let planned = plan(&mikron(), &tp).unwrap();
    assert_eq!(planned.summary.tolerance, None);
    assert_eq!(planned.summary.deviation.points, 0);
    // The planned setpoints pass the programmed poses: the first and last exactly.
    let table = mikron().table_height_mm;
    let last = tp.blocks[0].poses.last().unwrap();
    let q = ikt(
        table,
        &Pose {
            cl: Vector3::new(last[0], last[1], last[2]),
            u: Vector3::new(last[3], last[4], last[5]),
        },
        (0.0, 0.0),
    );
    assert!(planned
        .setpoints
        .iter()
        .any(|s| s.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-9)));
}
