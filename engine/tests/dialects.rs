//! Programs in the dialects real CAM posts write: each plans `wave --passes 1` to the setpoints
//! of its JSON tool path; arcs, frames, dwells and feeds per revolution or inverse time against
//! closed forms; every unmodelled construct refused with its line and column.
//!
//! The fixtures below are written by hand in each dialect's style (header, modes, tool and
//! spindle words, lead-ins, line ends); only the wave's own moves are formatted from its poses,
//! at full precision, because a post's 4 decimals would move the path by up to 5e-5 mm.

use nalgebra::{Rotation3, Vector3};
use oga_engine::kinematics::fkt_joints;
use oga_engine::plan::{plan, StopCause, Toolpath, ToolpathBlock};
use oga_engine::profile::MachineProfile;
use oga_engine::program::arc::{Arc, DEFAULT_TOLERANCE_MM};
use oga_engine::program::{self, Program, ProgramFormat};
use oga_engine::wave::{self, WaveOptions};
use proptest::prelude::*;

fn mikron() -> MachineProfile {
    MachineProfile::mikron_ucp710()
}

fn apt(text: &str) -> Program {
    program::parse(ProgramFormat::Apt, text, &mikron()).unwrap_or_else(|e| panic!("{e}"))
}

fn gcode(text: &str) -> Program {
    program::parse(ProgramFormat::Gcode, text, &mikron()).unwrap_or_else(|e| panic!("{e}"))
}

fn wave1() -> Toolpath {
    wave::toolpath(&WaveOptions::default())
}

/// The largest difference, mm or rad, between the last samples of `program`'s plan and the
/// whole plan of `reference` (a program may add a lead-in before the part, ending at rest).
fn tail_difference(program: &Toolpath, reference: &Toolpath) -> f64 {
    let m = mikron();
    let want = plan(&m, reference).unwrap().setpoints;
    let got = plan(&m, program).unwrap().setpoints;
    assert!(
        got.len() >= want.len(),
        "{} < {} samples",
        got.len(),
        want.len()
    );
    got[got.len() - want.len()..]
        .iter()
        .zip(&want)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max)
}

fn count(p: &Program, list: &str, word: &str) -> usize {
    let map = if list == "applied" {
        &p.notes.applied
    } else {
        &p.notes.ignored
    };
    map.get(word).copied().unwrap_or(0)
}

/// The program frame of the commercial-post fixture: turned 90° about Z, moved (50, −20, 5) mm.
fn mcs() -> (Rotation3<f64>, Vector3<f64>) {
    (
        Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        Vector3::new(50.0, -20.0, 5.0),
    )
}

/// `wave --passes 1` as a commercial APT post writes it: `MACHIN`, `MODE/MILL`, `PARTNO`,
/// `PPRINT`, `CSI_TOOL_PATH`, an `MCS/` as a `$`-continued 4×3 matrix, the 7-value `CUTTER`, the
/// 4-value `LOADTL`, `SPINDL/RPM`, `COOLNT/FLOOD`, `FEDRAT/f, MMPM`, `GOTO/x, y, z, i, j, k` with
/// spaces, in the MCS frame; CRLF line ends, a byte-order mark, some lower case.
fn commercial_post(tp: &Toolpath) -> String {
    let (r, t) = mcs();
    let m = r.matrix();
    let mut out = String::from("\u{feff}");
    out += "PARTNO / WAVE_1_PASS\n";
    out += "MACHIN/ MILL, 1\n";
    out += "MODE/ MILL\n";
    out += "PPRINT OPERATION : FINISH_WAVE\n";
    out += "$$ -> TOOL : BALL_MILL_D10\n";
    out += "CSI_TOOL_PATH/ START, FINISH_WAVE, MILL\n";
    out += "UNITS/ MM\n";
    out += "MULTAX/ ON\n";
    out += &format!(
        "MCS/ {}, {}, {}, $\n     {}, {}, {}, $\n     {}, {}, {}, $\n     {}, {}, {}\n",
        m[(0, 0)],
        m[(1, 0)],
        m[(2, 0)],
        m[(0, 1)],
        m[(1, 1)],
        m[(2, 1)],
        m[(0, 2)],
        m[(1, 2)],
        m[(2, 2)],
        t.x,
        t.y,
        t.z
    );
    out += "CUTTER/ 10.0000, 5.0000, 0.0000, 0.0000, 0.0000, 0.0000, 50.0000\n";
    out += "LOADTL/ 1, 1, 1, 0\n";
    out += "SEQNO/ ON\n";
    out += "spindl/ rpm, 12000, clw\n";
    out += "COOLNT/ FLOOD\n";
    out += "TLAXIS/ 0.0, 0.0, 1.0\n";
    out += "INSERT (MSG, FINISHING)\n";
    let block = &tp.blocks[0];
    out += &format!("FEDRAT/ {}, MMPM\n", block.feed_mm_min);
    for p in &block.poses {
        let cl = r.inverse() * (Vector3::new(p[0], p[1], p[2]) - t);
        let u = r.inverse() * Vector3::new(p[3], p[4], p[5]);
        out += &format!(
            "GOTO/ {}, {}, {}, {}, {}, {}\n",
            cl.x, cl.y, cl.z, u.x, u.y, u.z
        );
    }
    out += "OPSTOP\n";
    out += "CSI_TOOL_PATH/ END\n";
    out += "COOLNT/ OFF\n";
    out += "SPINDL/ OFF\n";
    out += "END\n";
    out.replace('\n', "\r\n")
}

#[test]
fn a_commercial_post_apt_of_wave_plans_to_the_json_setpoints() {
    let tp = wave1();
    let p = apt(&commercial_post(&tp));
    assert_eq!(p.tool, Some(wave::tool(&WaveOptions::default())));
    let worst = tail_difference(&p.toolpath, &tp);
    // The MCS frame moves every pose by round-off only (~1e-14 mm); the planner amplifies it.
    assert!(worst < 1e-6, "setpoints differ by {worst:e}");
    for word in [
        "PARTNO", "MACHIN", "MODE", "PPRINT", "LOADTL", "SEQNO", "SPINDL", "TLAXIS", "INSERT", "$$",
    ] {
        assert!(count(&p, "ignored", word) >= 1, "{word}: {:?}", p.notes);
    }
    // `OPSTOP` and `END` rest the machine after the last move; `LOADTL/1` loads the one tool.
    assert_eq!(count(&p, "applied", "OPSTOP"), 1);
    assert_eq!(count(&p, "applied", "END"), 1);
    assert_eq!(p.notes.tool_number, Some(1));
    assert_eq!(
        p.toolpath.blocks.last().unwrap().stop,
        Some(StopCause::OptionalStop)
    );
    assert_eq!(count(&p, "ignored", "CSI_TOOL_PATH"), 2);
    assert_eq!(count(&p, "ignored", "COOLNT"), 2);
    assert_eq!(count(&p, "applied", "MCS"), 1);
    assert_eq!(count(&p, "applied", "UNITS"), 1);
}

/// The lead-in of the NX fixture: a rapid above the start, a plunge at 500 mm/min and a
/// quarter-circle arc of radius 10 mm in the plane z = z0 that ends at the wave's first pose.
fn nx_lead_in(first: &[f64; 6]) -> String {
    let [x0, y0, z0, i, j, k] = *first;
    format!(
        "RAPID\nGOTO/{x1},{y1},{z5},{i},{j},{k}\nPAINT/COLOR,211\nFEDRAT/MMPM,500.0000\n\
         GOTO/{x1},{y1},{z0},{i},{j},{k}\nCIRCLE/{x0},{y1},{z0},0.0000000,0.0000000,1.0000000,\
         10.0000,0.0100,10.0000,5.0000\nGOTO/{x0},{y0},{z0},{i},{j},{k}\n",
        x1 = x0 + 10.0,
        y1 = y0 - 10.0,
        z5 = z0 + 5.0,
    )
}

/// `wave --passes 1` as an NX CL print (CLSF) writes it: `TOOL PATH/`, `TLDATA/MILL`, `MSYS/`,
/// `PAINT/`, `LOAD/TOOL`, a `CIRCLE/` lead-in, `END-OF-PATH`; `$$` comments.
fn nx_cl_print(tp: &Toolpath) -> String {
    let block = &tp.blocks[0];
    let mut out = String::new();
    out += "TOOL PATH/FINISH_WAVE,TOOL,BALL_MILL_10\n";
    out += "TLDATA/MILL,10.0000,5.0000,75.0000,0.0000,0.0000\n";
    out +=
        "MSYS/0.0000,0.0000,0.0000,1.0000000,0.0000000,0.0000000,0.0000000,1.0000000,0.0000000\n";
    out += "$$ centerline data\n";
    out += "PAINT/PATH\n";
    out += "PAINT/SPEED,10\n";
    out += "LOAD/TOOL,1,ADJUST,1\n";
    out += "SPINDL/RPM,12000,CLW\n";
    out += "INTOL/0.0001\nOUTTOL/0.0001\n";
    out += &nx_lead_in(&block.poses[0]);
    out += &format!("FEDRAT/MMPM,{:.4}\n", block.feed_mm_min);
    for p in &block.poses[1..] {
        out += &format!(
            "GOTO/{},{},{},{},{},{}\n",
            p[0], p[1], p[2], p[3], p[4], p[5]
        );
    }
    out += "PAINT/SPEED,10\nEND-OF-PATH\n";
    out
}

#[test]
fn an_nx_cl_print_of_wave_with_an_arc_lead_in_blends_the_lead_in_into_the_wave() {
    let tp = wave1();
    let p = apt(&nx_cl_print(&tp));
    assert_eq!(p.tool, Some(wave::tool(&WaveOptions::default())));
    // The rapid, then one block the machine runs without a stop: the plunge and the arc at
    // 500 mm/min blend into the wave at 3000 mm/min, each move at its own feed.
    assert_eq!(p.toolpath.blocks.len(), 2);
    let cut = &p.toolpath.blocks[1];
    let wave = &tp.blocks[0].poses;
    assert_eq!(&cut.poses[cut.poses.len() - wave.len() + 1..], &wave[1..]);
    let feeds = cut.feeds_mm_min.as_ref().expect("two feeds");
    assert_eq!(feeds.first(), Some(&500.0));
    assert_eq!(feeds.last(), Some(&3000.0));
    assert_eq!(p.notes.tolerance_mm, Some(1e-4));
    // No rest between the lead-in and the wave: the program's end is the only one.
    let planned = plan(&mikron(), &p.toolpath).unwrap();
    assert_eq!(
        planned.summary.stops,
        [(StopCause::ProgramEnd, 1)].into(),
        "{:?}",
        planned.summary
    );
    assert_eq!(count(&p, "applied", "CIRCLE"), 1);
    assert_eq!(count(&p, "applied", "MSYS"), 1);
    assert_eq!(count(&p, "applied", "TLDATA"), 1);
    assert_eq!(count(&p, "ignored", "TOOL PATH"), 1);
    assert_eq!(count(&p, "ignored", "END-OF-PATH"), 1);
    assert_eq!(count(&p, "ignored", "PAINT"), 4);
    // The plunge and the arc at 500 mm/min: radius 10 mm, a quarter turn counter-clockwise
    // about +Z, chords within 1e-4 mm.
    let arc_end = feeds.iter().position(|&f| f == 3000.0).unwrap();
    let arc = ToolpathBlock::new(true, 500.0, cut.poses[1..arc_end].to_vec());
    let [x0, y0, ..] = tp.blocks[0].poses[0];
    let centre = (x0, y0 - 10.0);
    assert!(arc.poses.len() > 10, "{} chords", arc.poses.len());
    for q in &arc.poses {
        let r = ((q[0] - centre.0).powi(2) + (q[1] - centre.1).powi(2)).sqrt();
        assert!((r - 10.0).abs() < 1e-9, "a chord point at radius {r}");
        assert!(
            q[0] <= x0 + 10.0 + 1e-9 && q[1] >= y0 - 10.0 - 1e-9,
            "{q:?}"
        );
    }
    let sagitta = max_sagitta(&arc.poses, (centre.0, centre.1, 10.0));
    assert!(sagitta <= 1e-4 + 1e-12, "chordal error {sagitta:e} mm");
}

/// The largest distance from a chord's midpoint to the circle `(cx, cy, r)`, mm.
fn max_sagitta(points: &[[f64; 6]], (cx, cy, r): (f64, f64, f64)) -> f64 {
    points
        .windows(2)
        .map(|w| {
            let (mx, my) = ((w[0][0] + w[1][0]) / 2.0, (w[0][1] + w[1][1]) / 2.0);
            (r - ((mx - cx).powi(2) + (my - cy).powi(2)).sqrt()).abs()
        })
        .fold(0.0, f64::max)
}

/// The machine axes of the wave's moves as this project's G-code writer gives them, one `G1`
/// line per pose.
fn wave_gcode_moves(tp: &Toolpath) -> Vec<String> {
    let text = program::write(ProgramFormat::Gcode, tp, None, &mikron()).unwrap();
    text.lines()
        .filter(|l| l.starts_with("G1 "))
        .map(str::to_owned)
        .collect()
}

/// `wave --passes 1` as a Mastercam-style five-axis post writes it with tool-tip control: `%`,
/// an `O` number, comments, safe-start modes, tool change, `G43.4 H` (TCP on: `X Y Z` the tool
/// tip in workpiece coordinates, `A C` the tool axis), a 3+2 lead-in at the wave's first tilt in
/// inverse time (`G93`) with an `R`-form `G3` and a helical `G2` by `I J`, then `G94` and the
/// part with `N` numbers, `M5 M9`, `G49` (TCP off), `M30`.
fn mastercam(tp: &Toolpath) -> String {
    let moves = wave_gcode_moves(tp);
    let poses = &tp.blocks[0].poses;
    // The rotary words of each move, as this project's writer gives them.
    let rotary: Vec<(String, String)> = moves
        .iter()
        .map(|line| {
            let w: Vec<&str> = line.split_whitespace().collect();
            (w[4].to_string(), w[5].to_string())
        })
        .collect();
    let (a, c) = &rotary[0];
    let [x0, y0, z0, ..] = poses[0];
    let mut out = String::from("%\nO1001 (WAVE 1 PASS)\n(DATE=16-12-26 TIME=13:30)\n");
    out += "(T1 | BALL 10 | H1)\n";
    out += "N100 G90 G21 G17 G40 G49 G80 G94\n";
    out += "N110 T1 M6\n";
    out += "N120 S12000 M3\n";
    out += "N125 G43.4 H1\n";
    out += &format!(
        "N130 G0 X{} Y{} Z{} {a} {c}\n",
        x0 - 20.0,
        y0 - 20.0,
        z0 + 50.0
    );
    out += &format!("N140 Z{} M8\n", z0 + 20.0);
    out += &format!("N150 G93 G1 Z{} F200.\n", z0 + 1.0);
    out += &format!("N160 G3 X{} Y{} R10. F381.97\n", x0 - 10.0, y0 - 10.0);
    out += &format!("N170 G2 X{x0} Y{y0} Z{z0} I10. J0. F95.493\n");
    out += "N180 G94\n";
    let mut n = 190;
    for (i, (p, (a, c))) in poses.iter().zip(&rotary).enumerate() {
        let (mode, feed) = if i == 0 { ("G1 ", " F3000") } else { ("", "") };
        out += &format!("N{n} {mode}X{} Y{} Z{} {a} {c}{feed}\n", p[0], p[1], p[2]);
        n += 10;
    }
    out += &format!(
        "N{n} M5\nN{} M9\nN{} G49\nN{} M30\n%\n",
        n + 10,
        n + 20,
        n + 30
    );
    out
}

#[test]
fn a_mastercam_style_tcp_gcode_of_wave_reads_to_the_wave_through_the_ikt() {
    let tp = wave1();
    let text = mastercam(&tp);
    let p = gcode(&text);
    // The rapid, then one block without a stop: the lead-in blends into the wave.
    assert_eq!(p.toolpath.blocks.len(), 2);
    let cut = &p.toolpath.blocks[1];
    let wave = &tp.blocks[0].poses;
    let tail = cut.poses.len() - wave.len();
    // With TCP the tool tips are the program's, and the IKT of each pose with the program's
    // rotary words as its branch gives the machine axes the machine-axis program has.
    let machine = gcode(&program::write(ProgramFormat::Gcode, &tp, None, &mikron()).unwrap());
    let want = machine.toolpath.blocks[0].joints.clone().unwrap();
    let got = &cut.joints.as_ref().unwrap()[tail..];
    let worst = got
        .iter()
        .zip(&want)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "the wave's axes differ by {worst:e}");
    for (got, want) in cut.poses[tail..].iter().zip(wave) {
        for i in 0..3 {
            assert!((got[i] - want[i]).abs() < 1e-9, "{got:?} vs {want:?}");
        }
    }
    assert_eq!(count(&p, "applied", "G93"), 1);
    assert_eq!(count(&p, "applied", "G2"), 1);
    assert_eq!(count(&p, "applied", "G3"), 1);
    assert_eq!(count(&p, "applied", "G43.4"), 1);
    assert_eq!(count(&p, "applied", "G49"), 2);
    for word in ["G17", "G40", "G80", "G94", "T", "M6", "S", "M3", "N"] {
        assert!(count(&p, "ignored", word) >= 1, "{word}: {:?}", p.notes);
    }
    assert_eq!(p.notes.tool_number, Some(1));
    assert!(count(&p, "ignored", "comment") >= 3);
    // Inverse time: the plunge of 19 mm with F200 (0.3 s) runs at 19·200 = 3 800 mm/min; the
    // quarter circle of radius 10 mm with F381.97 at π·5·381.97 ≈ 6 000 mm/min, both from the
    // tool tip's path length.
    let feeds = cut.feeds_mm_min.as_ref().unwrap();
    assert!((feeds[0] - 3800.0).abs() < 1e-6, "{feeds:?}");
    // The chords are shorter than the arc by about φ²/24 per chord (8e-6 here); the feed keeps
    // the move's programmed duration over the chords the machine runs.
    let quarter = 10.0 * std::f64::consts::FRAC_PI_2;
    assert!(
        (feeds[1] / (quarter * 381.97) - 1.0).abs() < 1e-4,
        "{feeds:?}"
    );
    assert!(feeds[1] < quarter * 381.97, "{feeds:?}");
    assert_eq!(feeds[tail], 3000.0);
}

#[test]
fn a_g2_and_g3_by_centre_and_by_radius_give_the_same_chords() {
    let head = "G90 G21 G17\nG0 X10 Y0 Z0 A0 C0\nG1 F600\n";
    let by_centre = gcode(&format!("{head}G3 X0 Y10 I-10 J0\n"));
    let by_radius = gcode(&format!("{head}G3 X0 Y10 R10\n"));
    let absolute = gcode(&format!("{head}G90.1 G3 X0 Y10 I0 J0\n"));
    let a = &by_centre.toolpath.blocks[1].poses;
    for other in [&by_radius, &absolute] {
        let b = &other.toolpath.blocks[1].poses;
        assert_eq!(a.len(), b.len());
        for (p, q) in a.iter().zip(b) {
            assert!(
                (0..3).all(|i| (p[i] - q[i]).abs() < 1e-12),
                "{p:?} vs {q:?}"
            );
        }
    }
    // Counter-clockwise about +Z from (10, 0) to (0, 10): every point in the first quadrant.
    assert!(a.iter().all(|p| p[0] >= -1e-12 && p[1] >= -1e-12));
    // The table-table FKT maps the machine's X Y Z at A = C = 0 to the tool tip one to one, up to
    // the table's offset; the chords deviate from the circle by at most 1e-4 mm.
    let cl0 = fkt_joints(mikron().table_height_mm, &[0.0, 0.0, 0.0, 0.0, 0.0]).cl;
    let sag = max_sagitta(a, (cl0.x, cl0.y, 10.0));
    assert!(sag <= DEFAULT_TOLERANCE_MM + 1e-12, "{sag:e}");
    // R < 0: the longer way round (three quarters), through the third quadrant.
    let long = gcode(&format!("{head}G3 X0 Y10 R-10\n"));
    let poses = &long.toolpath.blocks[1].poses;
    assert!(poses.len() > 2 * a.len());
    assert!(
        poses.iter().any(|p| p[0] - cl0.x > 19.9),
        "the far side of the circle at x = 20"
    );
}

#[test]
fn arcs_in_g18_and_g19_turn_the_right_way_and_helices_rise_linearly() {
    // G18: the ZX plane, counter-clockwise about +Y takes Z towards X.
    let p = gcode("G18 G0 X0 Y0 Z10 A0 C0\nG3 X10 Z0 I0 K-10 F600\n");
    let mid = p.toolpath.blocks[1].poses[p.toolpath.blocks[1].poses.len() / 2];
    let cl0 = fkt_joints(mikron().table_height_mm, &[0.0, 0.0, 0.0, 0.0, 0.0]).cl;
    assert!(mid[0] - cl0.x > 7.0 && mid[2] - cl0.z > 7.0, "{mid:?}");
    // G19: the YZ plane, counter-clockwise about +X takes Y towards Z.
    let p = gcode("G19 G0 X0 Y10 Z0 A0 C0\nG3 Y0 Z10 J-10 K0 F600\n");
    let mid = p.toolpath.blocks[1].poses[p.toolpath.blocks[1].poses.len() / 2];
    assert!(mid[1] - cl0.y > 7.0 && mid[2] - cl0.z > 7.0, "{mid:?}");
    // A full helical turn in G17: back over the start, 2 mm lower, Z linear in the angle.
    let p = gcode("G17 G0 X10 Y0 Z0 A0 C0\nG2 X10 Y0 Z-2 I-10 J0 F600\n");
    let poses = &p.toolpath.blocks[1].poses;
    let n = poses.len();
    for (i, q) in poses.iter().enumerate() {
        let want = -2.0 * (i + 1) as f64 / n as f64;
        assert!((q[2] - cl0.z - want).abs() < 1e-9, "{i}: {}", q[2] - cl0.z);
    }
}

#[test]
fn mcs_tracut_and_msys_move_every_pose_by_their_closed_form() {
    // MCS/ rows: X axis, Y axis, Z axis, origin. Turned 90° about Z and moved (1, 2, 3):
    // a program point (1, 0, 0) is at (1, 3, 3) in the workpiece frame, axis (1, 0, 0) at (0, 1, 0).
    let mcs = "MCS/0,1,0, -1,0,0, 0,0,1, 1,2,3\nFEDRAT/100\nGOTO/0,0,0,0,0,1\nGOTO/1,0,0,1,0,0\n";
    let p = apt(mcs);
    let poses = &p.toolpath.blocks[0].poses;
    let close = |a: &[f64; 6], b: [f64; 6]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
    assert!(
        close(&poses[0], [1.0, 2.0, 3.0, 0.0, 0.0, 1.0]),
        "{:?}",
        poses[0]
    );
    assert!(
        close(&poses[1], [1.0, 3.0, 3.0, 0.0, 1.0, 0.0]),
        "{:?}",
        poses[1]
    );
    // TRACUT/ is the APT canonical matrix, three rows of [R | t]: the same transform.
    let tracut =
        "TRACUT/0,-1,0,1, 1,0,0,2, 0,0,1,3\nFEDRAT/100\nGOTO/0,0,0,0,0,1\nGOTO/1,0,0,1,0,0\n";
    assert_eq!(apt(tracut).toolpath, p.toolpath);
    // NX MSYS/: origin, X axis, Y axis.
    let msys = "MSYS/1,2,3, 0,1,0, -1,0,0\nFEDRAT/100\nGOTO/0,0,0,0,0,1\nGOTO/1,0,0,1,0,0\n";
    assert_eq!(apt(msys).toolpath, p.toolpath);
    // TRACUT/NOMORE ends the transform; MCS then TRACUT compose as MCS ∘ TRACUT.
    let p = apt(
        "TRACUT/1,0,0,5, 0,1,0,0, 0,0,1,0\nFEDRAT/100\nGOTO/0,0,0\nTRACUT/NOMORE\nGOTO/0,0,0\n",
    );
    assert_eq!(p.toolpath.blocks[0].poses[0][0], 5.0);
    assert_eq!(p.toolpath.blocks[0].poses[1][0], 0.0);
    let p = apt("MCS/0,1,0, -1,0,0, 0,0,1, 0,0,0\nTRACUT/1,0,0,5, 0,1,0,0, 0,0,1,0\nFEDRAT/100\nGOTO/0,0,0\n");
    assert!(close(
        &p.toolpath.blocks[0].poses[0],
        [0.0, 5.0, 0.0, 0.0, 0.0, 1.0]
    ));
}

#[test]
fn dwells_and_stops_are_standstills_that_do_not_cut() {
    let m = mikron();
    let ts = m.ipo_period_s;
    let p =
        apt("FEDRAT/600\nGOTO/0,0,0\nGOTO/10,0,0\nDELAY/2\nGOTO/20,0,0\nSTOP\nGOTO/30,0,0\nFINI\n");
    let blocks = &p.toolpath.blocks;
    assert_eq!(
        blocks.len(),
        3,
        "a dwell ends the block even at the same feed"
    );
    assert_eq!(blocks[0].dwell_s, 2.0);
    assert_eq!(blocks[1].dwell_s, program::STOP_REST_S);
    let planned = plan(&m, &p.toolpath).unwrap();
    // The longest run of samples at one position that do not cut is the 2 s dwell (plus the
    // rest-to-rest ends around it, which repeat the position to round-off only).
    let mut runs = Vec::new();
    let mut run = 0;
    for k in 1..planned.setpoints.len() {
        if !planned.cutting[k] && planned.setpoints[k] == planned.setpoints[k - 1] {
            run += 1;
        } else if run > 0 {
            runs.push(run);
            run = 0;
        }
    }
    assert_eq!(
        runs,
        vec![(2.0 / ts).ceil() as usize, (1.0 / ts).ceil() as usize]
    );
    let g = gcode("G0 X0 Y0 Z0 A0 C0\nG1 X10 F600\nG4 P2\nX20\nM0\nX30\nM30\n");
    let dwells: Vec<f64> = g.toolpath.blocks.iter().map(|b| b.dwell_s).collect();
    assert_eq!(dwells, vec![0.0, 2.0, program::STOP_REST_S, 0.0]);
}

#[test]
fn feeds_per_revolution_use_the_spindle_speed() {
    let p = apt("SPINDL/RPM,8000,CLW\nFEDRAT/0.125,MMPR\nGOTO/0,0,0\nGOTO/10,0,0\n");
    assert_eq!(p.toolpath.blocks[0].feed_mm_min, 1000.0);
    let p = apt("SPINDL/4000\nFEDRAT/IPR,0.01\nGOTO/0,0,0\nGOTO/10,0,0\n");
    assert!((p.toolpath.blocks[0].feed_mm_min - 0.01 * 25.4 * 4000.0).abs() < 1e-9);
    let g = gcode("G95 S5000 M3\nG0 X0 Y0 Z0 A0 C0\nG1 X10 F0.2\n");
    assert_eq!(g.toolpath.blocks[1].feed_mm_min, 1000.0);
}

#[test]
fn lexical_forms_of_real_files_are_read() {
    let plain = apt("FEDRAT/600,MMPM\nGOTO/1,2,3,0,0,1\nGOTO/4,5,6\nFINI\n");
    for text in [
        "\u{feff}fedrat / 600 , mmpm\r\ngoto/ 1, 2, 3, 0, 0, 1\r\nGOTO/4,5,6\r\nfini\r\n",
        "FEDRAT/600,MMPM $$ feed\nGOTO/1,$ rest of the line ignored\n 2,3,0,0,$\n1\nGOTO/4,5,6\nFINI\n",
        // A text statement's `$` is text: the move after it is not swallowed.
        "PPRINT COST $5 $$ not a comment either\nFEDRAT/600,MMPM\nGOTO/1,2,3,0,0,1\nGOTO/4,5,6\nFINI\n",
    ] {
        let mut p = apt(text);
        // Lines differ where a statement continues: the poses do not.
        p.toolpath.blocks[0].lines = plain.toolpath.blocks[0].lines.clone();
        assert_eq!(p.toolpath, plain.toolpath, "{text:?}");
    }
    let g = gcode("\u{feff}%\r\ng0 x0 y0 z0 a0 c0\r\nG 1 X 10. F 600\r\n%\r\n");
    assert_eq!(g.toolpath.blocks[1].feed_mm_min, 600.0);
}

/// Unmodelled or malformed statements of real dialects, and where the error must point: (format,
/// text, line, column, word).
const REFUSED: &[(ProgramFormat, &str, usize, usize, &str)] = &[
    (
        ProgramFormat::Apt,
        "FEDRAT/100\nCUTCOM/LEFT\n",
        2,
        1,
        "CUTCOM",
    ),
    (ProgramFormat::Apt, "CYCLE/DRILL,5,100\n", 1, 1, "CYCLE"),
    (
        ProgramFormat::Apt,
        "FEDRAT/100\nGOTO/0,0,0\nRETRCT\n",
        3,
        1,
        "RETRCT",
    ),
    (
        ProgramFormat::Apt,
        "FEDRAT/1\nGOTO/5,0,0\nCIRCLE/0,0,0,0,0,1,5\nGOTO/0,7,0\n",
        3,
        1,
        "CIRCLE",
    ),
    (
        ProgramFormat::Apt,
        "FEDRAT/1\nGOTO/5,0,0\nCIRCLE/0,0,0,0,0,1,6\nGOTO/0,5,0\n",
        3,
        1,
        "CIRCLE",
    ),
    (
        ProgramFormat::Apt,
        "FEDRAT/1\nGOTO/5,0,0\nCIRCLE/0,0,0,0,0,1,5\nFINI\n",
        3,
        1,
        "CIRCLE",
    ),
    (
        ProgramFormat::Apt,
        "FEDRAT/1\nGOTO/5,0,0\nCIRCLE/0,0,0,0,0,1\n",
        3,
        1,
        "CIRCLE",
    ),
    (
        ProgramFormat::Apt,
        "FEDRAT/1,MMPR\nGOTO/0,0,0\n",
        2,
        1,
        "GOTO",
    ),
    (
        ProgramFormat::Apt,
        "MCS/2,0,0, 0,1,0, 0,0,1, 0,0,0\n",
        1,
        1,
        "MCS",
    ),
    (
        ProgramFormat::Apt,
        "FEDRAT/1\nGOTO/0,0,0\nDELAY/-1\n",
        3,
        1,
        "DELAY",
    ),
    (
        ProgramFormat::Apt,
        "FEDRAT/1\nGOTO/0,0,0\nDELAY/REV,10\n",
        3,
        7,
        "REV",
    ),
    (ProgramFormat::Apt, "TLDATA/DRILL,5,118\n", 1, 1, "TLDATA"),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nG68.2 X0 Y0 Z0 I0 J30 K0\n",
        2,
        1,
        "G68.2",
    ),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nG41 D1 G1 X5 F100\n",
        2,
        1,
        "G41",
    ),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nG81 Z-5 R2 F100\n",
        2,
        1,
        "G81",
    ),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nG1 X#1 F100\n",
        2,
        5,
        "#1",
    ),
    (ProgramFormat::Gcode, "O100 sub\n", 1, 1, "O100"),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nM98 P1000\n",
        2,
        1,
        "M98",
    ),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nG3 X1 Y1 I5 J0 F100\n",
        2,
        4,
        "X1",
    ),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nG2 X1 Y1 A10 I1 J0 F100\n",
        2,
        4,
        "X1",
    ),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nG93 G1 X10\n",
        2,
        8,
        "X10",
    ),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nG93 G1 X0 F10\n",
        2,
        11,
        "F10",
    ),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nG95 G1 X10 F0.1\n",
        2,
        12,
        "F0.1",
    ),
    (ProgramFormat::Gcode, "G0 X0 Y0 Z0 A0 C0\nG4\n", 2, 1, "G4"),
    (
        ProgramFormat::Gcode,
        "G0 X0 Y0 Z0 A0 C0\nG4 P1 X5\n",
        2,
        7,
        "X5",
    ),
];

#[test]
fn every_unmodelled_construct_is_refused_with_its_line_and_column() {
    for &(format, text, line, column, word) in REFUSED {
        let e = program::parse(format, text, &mikron())
            .expect_err(&format!("{format:?} accepted {text:?}"));
        assert_eq!(
            (e.line, e.column, e.word.as_str()),
            (line, column, word),
            "{format:?} {text:?}: {e}"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Every chord of a linearised arc deviates from the circle by at most the tolerance, every
    /// point lies on it, and the last point is the end.
    #[test]
    fn arc_chords_stay_within_the_tolerance(
        radius in 0.5..200.0f64,
        from in 0.0..std::f64::consts::TAU,
        sweep in 0.01..6.2f64,
        clockwise in any::<bool>(),
        tolerance in 1e-6..1e-2f64,
        axis in (-1.0..1.0f64, -1.0..1.0f64, 0.2..1.0f64),
    ) {
        let n = Vector3::new(axis.0, axis.1, axis.2).normalize();
        let u = n.cross(&Vector3::x()).normalize();
        let w = n.cross(&u);
        let at = |a: f64| Vector3::new(3.0, -2.0, 1.0) + (u * a.cos() + w * a.sin()) * radius;
        let to = if clockwise { from - sweep } else { from + sweep };
        let arc = Arc { start: at(from), end: at(to), centre: Vector3::new(3.0, -2.0, 1.0), axis: n, clockwise };
        let chords = arc.chords(tolerance).unwrap();
        prop_assert_eq!(*chords.last().unwrap(), arc.end);
        prop_assert!((arc.sweep().abs() - sweep).abs() < 1e-6, "{} vs {}", arc.sweep(), sweep);
        let mut last = arc.start;
        for p in &chords {
            let d = p - arc.centre;
            prop_assert!(((d - n * d.dot(&n)).norm() - radius).abs() < 1e-9 * radius.max(1.0));
            let mid = (last + p) / 2.0 - arc.centre;
            let sag = radius - (mid - n * mid.dot(&n)).norm();
            prop_assert!(sag <= tolerance * (1.0 + 1e-9), "sagitta {} > {}", sag, tolerance);
            last = *p;
        }
    }

    /// A tool path written in a program frame (`MCS/` of any rotation and origin) reads back to
    /// the workpiece poses.
    #[test]
    fn mcs_frames_give_back_the_workpiece_poses(
        axis in (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64),
        angle in -3.1..3.1f64,
        origin in (-100.0..100.0f64, -100.0..100.0f64, -100.0..100.0f64),
        poses in prop::collection::vec((-50.0..50.0f64, -50.0..50.0f64, -50.0..50.0f64), 1..8),
    ) {
        let a = Vector3::new(axis.0, axis.1, axis.2);
        prop_assume!(a.norm() > 0.1);
        let r = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(a), angle);
        let t = Vector3::new(origin.0, origin.1, origin.2);
        let m = r.matrix();
        let mut text = format!(
            "MCS/{},{},{}, {},{},{}, {},{},{}, {},{},{}\nFEDRAT/100\n",
            m[(0, 0)], m[(1, 0)], m[(2, 0)], m[(0, 1)], m[(1, 1)], m[(2, 1)],
            m[(0, 2)], m[(1, 2)], m[(2, 2)], t.x, t.y, t.z
        );
        for (x, y, z) in &poses {
            let p = r.inverse() * (Vector3::new(*x, *y, *z) - t);
            let u = r.inverse() * Vector3::new(0.0, 0.6, 0.8);
            text += &format!("GOTO/{},{},{},{},{},{}\n", p.x, p.y, p.z, u.x, u.y, u.z);
        }
        let read = apt(&text);
        let got: Vec<[f64; 6]> = read.toolpath.blocks.iter().flat_map(|b| b.poses.clone()).collect();
        prop_assert_eq!(got.len(), poses.len());
        for (g, (x, y, z)) in got.iter().zip(&poses) {
            let want = [*x, *y, *z, 0.0, 0.6, 0.8];
            for i in 0..6 {
                prop_assert!((g[i] - want[i]).abs() < 1e-9, "{:?} vs {:?}", g, want);
            }
        }
    }
}
