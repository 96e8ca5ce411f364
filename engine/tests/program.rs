//! APT / CL and G-code programs: each construct, line-numbered errors, and round trips.

use oga_engine::plan::{plan, StopCause, Toolpath, ToolpathBlock};
use oga_engine::profile::MachineProfile;
use oga_engine::program::{self, ProgramError, ProgramFormat};
use oga_engine::tool::Tool;
use oga_engine::wave::{self, WaveOptions};
use proptest::prelude::*;

fn mikron() -> MachineProfile {
    MachineProfile::mikron_ucp710()
}

fn apt(text: &str) -> Result<program::Program, ProgramError> {
    program::parse(ProgramFormat::Apt, text, &mikron())
}

fn gcode(text: &str) -> Result<program::Program, ProgramError> {
    program::parse(ProgramFormat::Gcode, text, &mikron())
}

fn rapid() -> f64 {
    mikron().rapid_feed_mm_min()
}

#[test]
fn apt_goto_with_six_values_carries_the_tool_axis_and_three_values_keep_it() {
    let p = apt("MULTAX\nFEDRAT/600,MMPM\nGOTO/1,2,3,0,0.6,0.8\nGOTO/4,5,6\n").unwrap();
    let mut want = ToolpathBlock::new(
        true,
        600.0,
        vec![
            [1.0, 2.0, 3.0, 0.0, 0.6, 0.8],
            [4.0, 5.0, 6.0, 0.0, 0.6, 0.8],
        ],
    );
    want.lines = Some(vec![3, 4]);
    assert_eq!(p.toolpath.blocks, vec![want]);
}

#[test]
fn apt_rapid_applies_to_the_next_goto_only_and_feed_changes_blend() {
    let p = apt(
        "FEDRAT/MMPM,500\nRAPID\nGOTO/0,0,10\nGOTO/0,0,0\nGOTO/1,0,0\nFEDRAT/250\nGOTO/2,0,0\n",
    )
    .unwrap();
    let shape: Vec<(bool, f64, usize)> = p
        .toolpath
        .blocks
        .iter()
        .map(|b| (b.cutting, b.feed_mm_min, b.poses.len()))
        .collect();
    assert_eq!(shape, vec![(false, rapid(), 1), (true, 500.0, 3)]);
    assert_eq!(
        p.toolpath.blocks[1].feeds_mm_min,
        Some(vec![500.0, 500.0, 250.0])
    );
    assert_eq!(p.toolpath.blocks[0].stop, Some(StopCause::MotionKind));
}

#[test]
fn apt_comments_continuations_and_text_statements_are_read() {
    let p = apt(
        "PARTNO/ WAVE, FINISHING\n$$ a comment line\nPPRINT anything, at all\nMULTAX/ON\n\
         FEDRAT/100 $$ trailing comment\nGOTO/1.5,-2.,$\n  .25,0,0,1\nSPINDL/8000\nFINI\n",
    )
    .unwrap();
    assert_eq!(
        p.toolpath.blocks[0].poses,
        vec![[1.5, -2.0, 0.25, 0.0, 0.0, 1.0]]
    );
}

#[test]
fn apt_inches_convert_positions_and_feeds_to_mm() {
    let p = apt("UNITS/INCHES\nFEDRAT/10\nGOTO/1,2,0.5\nFEDRAT/20,MMPM\nGOTO/1,1,1\n").unwrap();
    let b = &p.toolpath.blocks;
    assert_eq!(b[0].feed_mm_min, 254.0);
    assert_eq!(b[0].poses[0][..3], [25.4, 50.8, 12.7]);
    assert_eq!(b[0].feeds_mm_min, Some(vec![254.0, 20.0]));
}

#[test]
fn apt_cutter_gives_the_tool() {
    let ball = apt("CUTTER/10,5\nFEDRAT/1\nGOTO/0,0,0\n").unwrap().tool;
    assert_eq!(ball, Some(Tool::ball(5.0)));
    let toric = apt("CUTTER/10.0000,1.0000,0,0,0,0,50\nFEDRAT/1\nGOTO/0,0,0\n").unwrap();
    assert_eq!(
        toric.tool,
        Some(Tool {
            torus_radius_mm: 4.0,
            tube_radius_mm: 1.0
        })
    );
    let flat = apt("CUTTER/8\nFEDRAT/1\nGOTO/0,0,0\n")
        .unwrap()
        .tool
        .unwrap();
    assert_eq!((flat.torus_radius_mm, flat.tube_radius_mm), (4.0, 0.0));
}

#[test]
fn apt_from_gives_the_start_position() {
    let p = apt("FROM/0,0,50\nFEDRAT/100\nGOTO/0,0,0\n").unwrap();
    assert!(!p.toolpath.blocks[0].cutting);
    assert_eq!(
        p.toolpath.blocks[0].poses,
        vec![[0.0, 0.0, 50.0, 0.0, 0.0, 1.0]]
    );
}

#[test]
fn gcode_moves_map_through_the_fkt_with_rotary_axes_in_degrees() {
    let m = mikron();
    let p = gcode(
        "%\nN10 G90 G21 G94 (absolute, mm)\nN20 G0 X1 Y2 Z130 A0 C0\nN30 G1 A90 F1200 ; tilt\n%\n",
    )
    .unwrap();
    let b = &p.toolpath.blocks;
    assert_eq!((b[0].cutting, b[0].feed_mm_min), (false, rapid()));
    assert_eq!((b[1].cutting, b[1].feed_mm_min), (true, 1200.0));
    // A = 0: the tool tip is (X, Y, Z − h_A) in the workpiece frame, the axis +Z.
    let h = m.table_height_mm;
    let p0 = b[0].poses[0];
    assert_eq!(p0, [1.0, 2.0, 130.0 - h, 0.0, 0.0, 1.0]);
    // A = 90°: u = (0, sin A, cos A) with C = 0.
    let p1 = b[1].poses[0];
    assert!((p1[4] - 1.0).abs() < 1e-15 && p1[5].abs() < 1e-15, "{p1:?}");
}

#[test]
fn gcode_incremental_and_inch_moves_accumulate_in_mm() {
    let p = gcode("G20 G0 X1 Y0 Z5 A0 C0\nG91 G1 X1 F10\nX1\n").unwrap();
    let b = &p.toolpath.blocks[1];
    assert_eq!(b.feed_mm_min, 254.0);
    assert!((b.poses[0][0] - 50.8).abs() < 1e-12);
    assert!((b.poses[1][0] - 76.2).abs() < 1e-12);
}

/// Each malformed program and where its error must point: (text, line, column, word).
const MALFORMED_APT: &[(&str, usize, usize, &str)] = &[
    ("FEDRAT/100\nGOTO/1,2\n", 2, 1, "GOTO"),
    ("FEDRAT/100\nGOTO/1,x,3\n", 2, 8, "x"),
    ("GOTO/1,2,3\n", 1, 1, "GOTO"),
    ("FEDRAT/100\nCIRCLE/0,0,0,5\n", 2, 1, "CIRCLE"),
    ("FEDRAT/10,MMPR\nGOTO/0,0,0\n", 2, 1, "GOTO"),
    ("FEDRAT/-5\n", 1, 8, "-5"),
    ("MULTAX/OFF\nFEDRAT/1\nGOTO/1,2,3,0,0,1\n", 3, 1, "GOTO"),
    ("FEDRAT/1\nGOTO/1,2,3,0,0,0\n", 2, 1, "GOTO"),
    ("UNITS/FEET\n", 1, 7, "FEET"),
    ("CUTTER/10,6\n", 1, 11, "6"),
    ("FEDRAT/1\nGOTO/0,0,0\nFINI\nGOTO/1,1,1\n", 4, 1, "GOTO"),
    ("FEDRAT/1\nGOTO/1,$\n  2\n", 2, 1, "GOTO"),
    ("FEDRAT/1\nGOTO/1,2,$\n  nan\n", 3, 3, "nan"),
];

const MALFORMED_GCODE: &[(&str, usize, usize, &str)] = &[
    ("G0 X0 Y0 Z0 A0 C0\nG1 X1\n", 2, 4, "X1"),
    ("G0 X0 Y0 Z0 A0 C0\nG2 X1 Y1 I1 J0\n", 2, 4, "X1"),
    ("G0 X0 Y0 Z0 A0 C0\nG1 X1 B10 F100\n", 2, 7, "B10"),
    ("G0 X0 Y0 Z0 A0 C0\nG1 X1 F-1\n", 2, 7, "F-1"),
    ("G0 X0 Y0 Z0 A0 C0 (open\n", 1, 19, "("),
    ("X0 Y0 Z0 A0 C0\n", 1, 1, "X0"),
    ("G0 X0 Y0 Z0 A0 C0\nG1 X1. X2 F1\n", 2, 8, "X2"),
    ("G0 X0 Y0 Z0 A0 C0\nG1 Xabc F1\n", 2, 4, "Xabc"),
    ("G0 X0 Y0 Z0 A0 C0\nM30\nG1 X1 F1\n", 3, 1, "G1"),
    ("G91 G0 X0 Y0 Z0 A0 C0\n", 1, 8, "X0"),
    ("G0 X0 Y0 Z0 A0 C0\nT1 M6\nT2 M6\n", 3, 4, "M6"),
    ("G0 X0 Y0 Z0 A0 C0\nM6\n", 2, 1, "M6"),
    ("G0 X0 Y0 Z0 A0 C0\n#1=5\n", 2, 1, "#1=5"),
];

#[test]
fn every_malformed_program_names_its_line_column_and_word() {
    for (format, table) in [
        (ProgramFormat::Apt, MALFORMED_APT),
        (ProgramFormat::Gcode, MALFORMED_GCODE),
    ] {
        for &(text, line, column, word) in table {
            let e = program::parse(format, text, &mikron())
                .expect_err(&format!("{format:?} accepted {text:?}"));
            assert_eq!(
                (e.line, e.column, e.word.as_str()),
                (line, column, word),
                "{format:?} {text:?}: {e}"
            );
            assert!(e
                .to_string()
                .starts_with(&format!("line {line}, column {column}")));
        }
    }
}

#[test]
fn an_empty_program_is_an_error() {
    for format in [ProgramFormat::Apt, ProgramFormat::Gcode] {
        let e = program::parse(format, "\n\n", &mikron()).unwrap_err();
        assert!(e.message.contains("no motion"), "{e}");
    }
}

#[test]
fn formats_are_named_by_extension() {
    assert_eq!(
        ProgramFormat::from_path("part.APT"),
        Some(ProgramFormat::Apt)
    );
    assert_eq!(ProgramFormat::from_path("a/b.cl"), Some(ProgramFormat::Apt));
    assert_eq!(ProgramFormat::from_path("x.nc"), Some(ProgramFormat::Gcode));
    assert_eq!(
        ProgramFormat::from_path("x.gcode"),
        Some(ProgramFormat::Gcode)
    );
    assert_eq!(ProgramFormat::from_path("x.txt"), None);
}

fn wave_options(passes: usize) -> WaveOptions {
    WaveOptions {
        passes,
        ..WaveOptions::default()
    }
}

#[test]
fn the_three_forms_of_wave_give_the_same_setpoints() {
    let m = mikron();
    let options = wave_options(2);
    let json = wave::toolpath(&options);
    let reference = plan(&m, &json).unwrap().setpoints;
    for format in [ProgramFormat::Apt, ProgramFormat::Gcode] {
        let text = program::write(format, &json, Some(&wave::tool(&options)), &m).unwrap();
        let parsed = program::parse(format, &text, &m).unwrap();
        if format == ProgramFormat::Apt {
            assert_eq!(parsed.tool, Some(wave::tool(&options)));
        }
        let setpoints = plan(&m, &parsed.toolpath).unwrap().setpoints;
        assert_eq!(setpoints.len(), reference.len(), "{format:?}");
        let worst = setpoints
            .iter()
            .zip(&reference)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .fold(0.0, f64::max);
        // APT carries the CL poses as written; G-code the machine axes, which the planner uses
        // as given (degrees are written so that they read back to the same radians): both plan
        // bit-identically, well within the 1e-9 mm asked.
        assert_eq!(worst, 0.0, "{format:?}: setpoints differ by {worst:e}");
    }
}

/// A random tool path: alternating cutting and rapid blocks of unit-axis poses, with A within
/// ±60° and feeds on a 0.5 mm/min grid.
fn toolpaths() -> impl Strategy<Value = Toolpath> {
    let pose = (
        -100.0..100.0f64,
        -100.0..100.0f64,
        -50.0..50.0f64,
        0.05..1.0f64,
        0.0..std::f64::consts::TAU,
    )
        .prop_map(|(x, y, z, sin_a, c)| {
            let cos_a = (1.0 - sin_a * sin_a).sqrt();
            [x, y, z, c.sin() * sin_a, c.cos() * sin_a, cos_a]
        });
    let block = (prop::collection::vec(pose, 1..6), 1u32..20_000);
    prop::collection::vec(block, 1..6).prop_map(|blocks| {
        Toolpath::new(
            blocks
                .into_iter()
                .enumerate()
                .map(|(b, (poses, feed))| {
                    let cutting = b % 2 == 0;
                    let feed = if cutting {
                        f64::from(feed) / 2.0
                    } else {
                        MachineProfile::mikron_ucp710().rapid_feed_mm_min()
                    };
                    ToolpathBlock::new(cutting, feed, poses)
                })
                .collect(),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn writing_a_tool_path_as_apt_and_reading_it_back_gives_the_same_poses(tp in toolpaths()) {
        let m = mikron();
        let text = program::write(ProgramFormat::Apt, &tp, None, &m).unwrap();
        let mut back = program::parse(ProgramFormat::Apt, &text, &m).unwrap().toolpath;
        // What the reader adds from the text: the lines, why blocks end.
        for b in &mut back.blocks {
            b.lines = None;
            b.stop = None;
        }
        prop_assert_eq!(back, tp);
    }

    #[test]
    fn writing_a_tool_path_as_gcode_and_reading_it_back_gives_the_same_poses(tp in toolpaths()) {
        let m = mikron();
        let text = program::write(ProgramFormat::Gcode, &tp, None, &m).unwrap();
        let back = program::parse(ProgramFormat::Gcode, &text, &m).unwrap().toolpath;
        prop_assert_eq!(back.blocks.len(), tp.blocks.len());
        for (b, (got, want)) in back.blocks.iter().zip(&tp.blocks).enumerate() {
            prop_assert_eq!((got.cutting, got.feed_mm_min), (want.cutting, want.feed_mm_min));
            prop_assert_eq!(got.poses.len(), want.poses.len(), "block {}", b);
            for (p, q) in got.poses.iter().zip(&want.poses) {
                for i in 0..6 {
                    prop_assert!((p[i] - q[i]).abs() < 1e-9, "block {}: {:?} vs {:?}", b, p, q);
                }
            }
        }
    }
}

proptest! {
    #[test]
    fn degrees_written_for_a_radian_value_read_back_to_it_exactly(rad in -70.0..70.0f64) {
        let text = program::degrees::write(rad);
        prop_assert_eq!(program::degrees::radians_of(&text), Some(rad), "{}", text);
    }
}
