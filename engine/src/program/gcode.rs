//! Five-axis ISO G-code in machine axes, as a post-processor writes it for this machine
//! (LinuxCNC, Fanuc and Siemens ISO dialects; Mastercam- and Fusion-style posts).
//!
//! | kind | words |
//! |---|---|
//! | motion | `G0` `G1` (modal), `X Y Z` (mm, inch after `G20`), `A C` (degrees), `F` tool-tip feed as in a TCP mode, `G90` `G91` |
//! | applied | `G2` `G3` arcs and helices in `G17` `G18` `G19` with `I J K` (incremental, or absolute after `G90.1`) or `R`, as chords within 1e-4 mm; `G4 P` dwell in s; `G93` inverse-time feed (`F` = 1/min of each move), `G94`, `G95` feed per revolution with `S`; `G20` `G21`; `M0` stop (a rest of [`STOP_REST_S`]) |
//! | accepted, listed | `N`, an `O` program number, `G17` `G40` `G49` `G43.4` `G43.5` `G61` `G64` `G69` `G80` `G90.1` `G91.1` `G94` `G15`, `S` `T` `H` `D`, `M1` `M3`–`M9` `M2` `M30`, comments `( )` `;`, `%` lines |
//! | refused | `G41` `G42` (cutter compensation), `G68` `G68.2` `G68.3` (tilted planes), `G81`–`G89` (canned cycles), `G28` `G30` `G53` `G54`–`G59` `G10` `G92` (offsets and homing), `#` parameters, `O` subroutines and control words, `M98` `M99`, every other word |
//!
//! Every move is mapped to a CL pose by the FKT of the machine (DESIGN §5). The first move must
//! give all five axes; afterwards the words are modal. Errors name line, column and word.

use super::arc::{Arc, DEFAULT_TOLERANCE_MM};
use super::{number, Blocks, Motion, Notes, Program, ProgramError, Word, STOP_REST_S};
use crate::kinematics::{fkt_joints, ikt, Joints, Pose};
use crate::plan::{pose_of, Toolpath, MAX_DWELL_S};
use crate::profile::MachineProfile;
use nalgebra::Vector3;

const MM_PER_INCH: f64 = 25.4;

/// Two inverse-time feeds that differ by less than this share of each other are one feed: a post
/// rounds `F` to a few digits, and a new feed would end the block (a stop).
pub const INVERSE_TIME_SAME_FEED: f64 = 1e-3;

/// G codes without effect on the path, accepted and listed.
const IGNORED_G: &[&str] = &[
    "17", "40", "49", "43.4", "43.5", "61", "61.1", "64", "69", "80", "15", "90.1", "91.1",
];

/// G codes that change the path in a way this reader does not model, with the reason.
const REFUSED_G: &[(&str, &str)] = &[
    (
        "41",
        "cutter compensation is not modelled: post the tool centre path (G40)",
    ),
    (
        "42",
        "cutter compensation is not modelled: post the tool centre path (G40)",
    ),
    (
        "68",
        "rotated coordinate systems are not modelled: post in machine axes",
    ),
    (
        "68.2",
        "tilted working planes are not modelled: post in machine axes",
    ),
    (
        "68.3",
        "tilted working planes are not modelled: post in machine axes",
    ),
    (
        "28",
        "a return to the reference position is a motion the controller makes up",
    ),
    (
        "30",
        "a return to the reference position is a motion the controller makes up",
    ),
    (
        "53",
        "machine-coordinate moves are not modelled: the program's axes are used as given",
    ),
    ("10", "setting offsets is not modelled"),
    ("92", "coordinate-system offsets are not modelled"),
];

/// Splits a line into words (comments removed and counted), each with its byte offset in the
/// line; spaces between a letter and its number are allowed (`G 1`, `X -5.0`).
fn words<'a>(line: &'a str, n: usize, notes: &mut Notes) -> Result<Vec<Word<'a>>, ProgramError> {
    let bytes = line.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    let col = |at: usize| line[..at].chars().count() + 1;
    while i < bytes.len() {
        let c = bytes[i];
        if c.is_ascii_whitespace() {
            i += 1;
        } else if c == b';' {
            notes.ignored("comment");
            break;
        } else if c == b'(' {
            match line[i..].find(')') {
                Some(end) => {
                    notes.ignored("comment");
                    i += end + 1
                }
                None => {
                    return Err(ProgramError::new(n, col(i), "(", "unclosed comment"));
                }
            }
        } else if c == b'#' {
            let end = line[i..]
                .find(char::is_whitespace)
                .map_or(line.len(), |e| i + e);
            return Err(ProgramError::new(
                n,
                col(i),
                &line[i..end],
                "parameters (#) are not modelled: post the program with their values",
            ));
        } else if c.is_ascii_alphabetic() {
            let start = i;
            i += 1;
            let mut j = i;
            while j < bytes.len() && matches!(bytes[j], b' ' | b'\t') {
                j += 1;
            }
            if j < bytes.len() && matches!(bytes[j], b'0'..=b'9' | b'.' | b'-' | b'+') {
                i = j;
            }
            let digits = i;
            while i < bytes.len() && matches!(bytes[i], b'0'..=b'9' | b'.' | b'-' | b'+') {
                i += 1;
            }
            if i == digits {
                // A letter without a number: take the whole run so the error names it.
                i = start + 1;
                while i < bytes.len() && !matches!(bytes[i], b' ' | b'\t' | b'(' | b';') {
                    i += 1;
                }
                if let Some(hash) = line[start..i].find('#') {
                    return Err(ProgramError::new(
                        n,
                        col(start + hash),
                        &line[start + hash..i],
                        "parameters (#) are not modelled: post the program with their values",
                    ));
                }
            }
            out.push(Word {
                text: &line[start..i],
                at: start,
            });
        } else {
            let end = line[i..]
                .find(|ch: char| ch.is_whitespace())
                .map_or(line.len(), |e| i + e);
            return Err(ProgramError::new(
                n,
                col(i),
                &line[i..end],
                "expected a word (a letter and a number)",
            ));
        }
    }
    Ok(out)
}

/// The number of a word, without the spaces a program may put after the letter.
fn value_text<'a>(w: &Word<'a>) -> &'a str {
    w.text[1..].trim_start()
}

/// The modal motion.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    Rapid,
    Linear,
    /// `G2` (clockwise) or `G3`.
    Arc {
        clockwise: bool,
    },
}

/// How `F` is read.
#[derive(Clone, Copy, Debug, PartialEq)]
enum FeedMode {
    /// `G94`: mm/min (inch/min after `G20`).
    PerMinute,
    /// `G93`: the inverse of each move's duration, 1/min; `F` on every feed move.
    InverseTime,
    /// `G95`: mm (inch) per spindle revolution.
    PerRevolution,
}

/// The modal state of the reader.
struct Reader {
    incremental: bool,
    scale: f64,
    mode: Option<Mode>,
    feed_mode: FeedMode,
    /// The last `F`, as written (scaled to mm for per-minute and per-revolution feeds).
    feed: Option<f64>,
    /// Spindle speed, rev/min.
    rpm: Option<f64>,
    /// The arc plane's axes as indices of `[X, Y, Z]`: the two in-plane axes and the normal.
    plane: [usize; 3],
    arc_centre_absolute: bool,
    /// Machine position `[X, Y, Z, A, C]` in mm and rad, once every axis is known.
    position: Option<Joints>,
    /// The feed of the last inverse-time move, mm/min.
    inverse_time_feed: Option<f64>,
}

/// Parses G-code text for `profile`'s kinematics.
pub fn parse(text: &str, profile: &MachineProfile) -> Result<Program, ProgramError> {
    let table = profile.table_height_mm;
    let mut r = Reader {
        incremental: false,
        scale: 1.0,
        mode: None,
        feed_mode: FeedMode::PerMinute,
        feed: None,
        rpm: None,
        plane: [0, 1, 2],
        arc_centre_absolute: false,
        position: None,
        inverse_time_feed: None,
    };
    let mut notes = Notes::default();
    let mut blocks = Blocks::new(profile);
    let mut ended: Option<usize> = None;
    for (index, line) in text.lines().enumerate() {
        let n = index + 1;
        let col = |at: usize| line[..at].chars().count() + 1;
        if line.trim() == "%" {
            continue;
        }
        let ws = words(line, n, &mut notes)?;
        let Some(first) = ws.first() else { continue };
        if let Some(end) = ended {
            return Err(ProgramError::new(
                n,
                col(first.at),
                first.text,
                format!("word after the end of the program (line {end})"),
            ));
        }
        let err = |w: &Word, m: &str| ProgramError::new(n, col(w.at), w.text, m);
        if first.text.as_bytes()[0].eq_ignore_ascii_case(&b'O') && ws.len() > 1 {
            return Err(err(
                first,
                "O-word subroutines and control flow are not modelled: post the program flat",
            ));
        }
        let mut axes: [Option<(f64, Word)>; 5] = [None; 5];
        let mut centre: [Option<f64>; 3] = [None; 3];
        let mut radius: Option<(f64, Word)> = None;
        let mut dwell: Option<Word> = None;
        let mut p_word: Option<(f64, Word)> = None;
        let mut f_word: Option<Word> = None;
        let mut stop = false;
        for (i, w) in ws.iter().enumerate() {
            let letter = w.text.as_bytes()[0].to_ascii_uppercase();
            let text = value_text(w);
            let value = number(text).ok_or_else(|| err(w, "expected a number after the letter"))?;
            match letter {
                b'N' if i == 0 => notes.ignored("N"),
                b'O' if i == 0 => notes.ignored("O (program number)"),
                b'G' => {
                    let code = text.trim_start_matches('0');
                    let code = if code.is_empty() || code.starts_with('.') {
                        format!("0{code}")
                    } else {
                        code.to_owned()
                    };
                    match code.as_str() {
                        "0" => r.mode = Some(Mode::Rapid),
                        "1" => r.mode = Some(Mode::Linear),
                        "2" | "3" => {
                            r.mode = Some(Mode::Arc {
                                clockwise: code == "2",
                            });
                        }
                        "4" => dwell = Some(*w),
                        "90" => r.incremental = false,
                        "91" => r.incremental = true,
                        "21" => r.scale = 1.0,
                        "20" => r.scale = MM_PER_INCH,
                        "17" => r.plane = [0, 1, 2],
                        "18" => r.plane = [2, 0, 1],
                        "19" => r.plane = [1, 2, 0],
                        "93" => r.feed_mode = FeedMode::InverseTime,
                        "94" => r.feed_mode = FeedMode::PerMinute,
                        "95" => r.feed_mode = FeedMode::PerRevolution,
                        "90.1" => r.arc_centre_absolute = true,
                        "91.1" => r.arc_centre_absolute = false,
                        c if IGNORED_G.contains(&c) => {}
                        c => {
                            if let Some((_, why)) = REFUSED_G.iter().find(|(g, _)| *g == c) {
                                return Err(err(w, why));
                            }
                            let why = match c.parse::<f64>() {
                                Ok(v) if (54.0..=59.9).contains(&v) => {
                                    "work offsets are not modelled: post the program in the \
                                     machine axes the FKT expects"
                                }
                                Ok(v) if (73.0..=89.0).contains(&v) => {
                                    "canned cycles are not modelled: post the cycle as G0/G1 \
                                     moves"
                                }
                                _ => "unsupported G code",
                            };
                            return Err(err(w, why));
                        }
                    }
                    if matches!(code.as_str(), "2" | "3" | "4" | "20" | "21" | "18" | "19")
                        || matches!(code.as_str(), "93" | "95" | "90.1" | "91.1")
                    {
                        notes.applied(&format!("G{code}"));
                    } else if !matches!(code.as_str(), "0" | "1" | "90" | "91") {
                        notes.ignored(&format!("G{code}"));
                    }
                }
                b'M' => match value {
                    v if v == 2.0 || v == 30.0 => {
                        ended = Some(n);
                        notes.ignored(&format!("M{v}"));
                    }
                    0.0 => {
                        stop = true;
                        notes.applied("M0");
                    }
                    v if [1.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0].contains(&v) => {
                        notes.ignored(&format!("M{v}"))
                    }
                    v if v == 98.0 || v == 99.0 => {
                        return Err(err(
                            w,
                            "subroutines are not modelled: post the program flat",
                        ))
                    }
                    _ => return Err(err(w, "unsupported M code")),
                },
                b'S' => {
                    r.rpm = (value > 0.0).then_some(value);
                    notes.ignored("S");
                }
                b'T' | b'H' | b'D' => notes.ignored(&(letter as char).to_string()),
                b'P' => p_word = Some((value, *w)),
                b'F' => {
                    if value <= 0.0 {
                        return Err(err(w, "the feed must be positive"));
                    }
                    f_word = Some(*w);
                    r.feed = Some(match r.feed_mode {
                        FeedMode::InverseTime => value,
                        _ => value * r.scale,
                    });
                }
                b'I' | b'J' | b'K' => {
                    let axis = usize::from(letter - b'I');
                    if centre[axis].is_some() {
                        return Err(err(w, "arc centre given twice on one line"));
                    }
                    centre[axis] = Some(value * r.scale);
                }
                b'R' => radius = Some((value * r.scale, *w)),
                b'X' | b'Y' | b'Z' | b'A' | b'C' => {
                    let axis = b"XYZAC".iter().position(|&l| l == letter).expect("matched");
                    if axes[axis].is_some() {
                        return Err(err(w, "axis given twice on one line"));
                    }
                    let v = if axis < 3 {
                        value * r.scale
                    } else {
                        super::degrees::radians_of(text).unwrap_or(value.to_radians())
                    };
                    axes[axis] = Some((v, *w));
                }
                _ => return Err(err(w, "unsupported word")),
            }
        }
        let first_axis = axes.iter().flatten().next().map(|(_, w)| *w);
        if let Some(g4) = dwell {
            if let Some(w) = first_axis {
                return Err(err(&w, "a dwell (G4) line must not move"));
            }
            let (seconds, _) = p_word.ok_or_else(|| err(&g4, "G4 needs the dwell as P, in s"))?;
            if !(seconds > 0.0 && seconds <= MAX_DWELL_S) {
                return Err(err(
                    &p_word.expect("given").1,
                    &format!("a dwell lasts more than 0 and at most {MAX_DWELL_S} s"),
                ));
            }
            if !blocks.dwell(seconds) {
                notes.ignored("G4 (before the first move)");
            }
            continue;
        }
        if let Some((_, w)) = p_word {
            return Err(err(&w, "P is only read as the dwell of G4"));
        }
        let Some(first_axis) = first_axis else {
            if stop && !blocks.dwell(STOP_REST_S) {
                notes.ignored("M0 (before the first move)");
            }
            if centre.iter().any(Option::is_some) || radius.is_some() {
                return Err(err(first, "an arc centre or radius without an end point"));
            }
            continue;
        };
        let Some(mode) = r.mode else {
            return Err(err(
                &first_axis,
                "a move needs a motion mode: G0, G1, G2 or G3 first",
            ));
        };
        let from = r.position;
        let q = match from {
            None => {
                if r.incremental {
                    return Err(err(&first_axis, "the first move must be absolute (G90)"));
                }
                if matches!(mode, Mode::Arc { .. }) {
                    return Err(err(&first_axis, "the first move cannot be an arc"));
                }
                let mut q = [0.0; 5];
                for (i, a) in axes.iter().enumerate() {
                    q[i] = a
                        .as_ref()
                        .ok_or_else(|| {
                            err(
                                &first_axis,
                                "the first move must give X, Y, Z, A and C (the start position)",
                            )
                        })?
                        .0;
                }
                q
            }
            Some(mut q) => {
                for (i, a) in axes.iter().enumerate() {
                    if let Some((v, _)) = a {
                        q[i] = if r.incremental { q[i] + v } else { *v };
                    }
                }
                q
            }
        };
        r.position = Some(q);
        // The machine positions of the move after its start: one, or an arc's chords.
        let path: Vec<Joints> = match (mode, from) {
            (Mode::Arc { clockwise }, Some(start)) => r
                .arc(start, q, clockwise, &centre, radius)
                .map_err(|m| err(&first_axis, &m))?,
            _ => {
                if centre.iter().any(Option::is_some) || radius.is_some() {
                    return Err(err(&first_axis, "I, J, K and R belong to arcs (G2, G3)"));
                }
                vec![q]
            }
        };
        let motion = match mode {
            Mode::Rapid => Motion::Rapid,
            _ => Motion::Feed(
                r.feed_mm_min(table, from, &path, f_word)
                    .map_err(|m| err(f_word.as_ref().unwrap_or(&first_axis), &m))?,
            ),
        };
        for q in path {
            let Pose { cl, u } = fkt_joints(table, &q);
            blocks.push(motion, [cl.x, cl.y, cl.z, u.x, u.y, u.z], Some(q));
        }
        if stop {
            blocks.dwell(STOP_REST_S);
        }
    }
    Ok(Program {
        toolpath: blocks.finish(),
        tool: None,
        notes,
    })
}

impl Reader {
    /// The chords of an arc from `start` to `end` in the machine's linear axes, A and C held.
    fn arc(
        &self,
        start: Joints,
        end: Joints,
        clockwise: bool,
        offsets: &[Option<f64>; 3],
        radius: Option<(f64, Word)>,
    ) -> Result<Vec<Joints>, String> {
        if start[3] != end[3] || start[4] != end[4] {
            return Err("an arc must not move A or C (post five-axis arcs as G1 moves)".into());
        }
        let p = |q: &Joints| Vector3::new(q[0], q[1], q[2]);
        let (p0, p1) = (p(&start), p(&end));
        let [u, v, w] = self.plane;
        let mut normal = Vector3::zeros();
        normal[w] = 1.0;
        let centre = match radius {
            Some((r, _)) => {
                if offsets.iter().any(Option::is_some) {
                    return Err("an arc takes a centre (I, J, K) or a radius (R), not both".into());
                }
                centre_of_radius(p0, p1, r, [u, v], clockwise)?
            }
            None => {
                if offsets[w].is_some() {
                    return Err(format!("{} is not in the arc's plane", ['I', 'J', 'K'][w]));
                }
                let mut c = p0;
                for i in [u, v] {
                    let o = offsets[i].ok_or_else(|| {
                        format!(
                            "an arc in this plane needs {} and {} (or R)",
                            ['I', 'J', 'K'][u],
                            ['I', 'J', 'K'][v]
                        )
                    })?;
                    c[i] = if self.arc_centre_absolute {
                        o
                    } else {
                        p0[i] + o
                    };
                }
                c
            }
        };
        let chords = Arc {
            start: p0,
            end: p1,
            centre,
            axis: normal,
            clockwise,
        }
        .chords(DEFAULT_TOLERANCE_MM)
        .map_err(|e| e.to_string())?;
        Ok(chords
            .into_iter()
            .map(|c| [c.x, c.y, c.z, start[3], start[4]])
            .collect())
    }

    /// The tool-tip feed of a feed move along `path` from `from`, mm/min.
    fn feed_mm_min(
        &mut self,
        table: f64,
        from: Option<Joints>,
        path: &[Joints],
        f_word: Option<Word>,
    ) -> Result<f64, String> {
        match self.feed_mode {
            FeedMode::PerMinute => self
                .feed
                .ok_or_else(|| "a feed move needs a feed: give F first".into()),
            FeedMode::PerRevolution => {
                let f = self.feed.ok_or("a feed move needs a feed: give F first")?;
                let rpm = self
                    .rpm
                    .ok_or("a feed per revolution (G95) needs S first")?;
                Ok(f * rpm)
            }
            FeedMode::InverseTime => {
                if f_word.is_none() {
                    return Err("in inverse time (G93) every feed move needs its own F".into());
                }
                let per_min = self.feed.expect("F read");
                let mut length = 0.0;
                let mut last = from.map(|q| fkt_joints(table, &q).cl);
                for q in path {
                    let cl = fkt_joints(table, q).cl;
                    if let Some(l) = last {
                        length += (cl - l).norm();
                    }
                    last = Some(cl);
                }
                if length < 1e-9 {
                    return Err(
                        "an inverse-time move must move the tool tip (rotary-only moves \
                                in G93 are not modelled)"
                            .into(),
                    );
                }
                let mut feed = length * per_min;
                if let Some(prev) = self.inverse_time_feed {
                    if (feed - prev).abs() <= INVERSE_TIME_SAME_FEED * prev {
                        feed = prev;
                    }
                }
                self.inverse_time_feed = Some(feed);
                Ok(feed)
            }
        }
    }
}

/// The centre of the arc of radius `|r|` from `p0` to `p1` in the plane of axes `[u, v]`: the
/// shorter arc for `r > 0`, the longer for `r < 0` (ISO), on the side the direction asks.
fn centre_of_radius(
    p0: Vector3<f64>,
    p1: Vector3<f64>,
    r: f64,
    [u, v]: [usize; 2],
    clockwise: bool,
) -> Result<Vector3<f64>, String> {
    let (du, dv) = (p1[u] - p0[u], p1[v] - p0[v]);
    let d = (du * du + dv * dv).sqrt();
    if d < 1e-9 {
        return Err("an arc by radius (R) cannot be a full circle: give I, J, K".into());
    }
    let half = d / 2.0;
    let h2 = r * r - half * half;
    if h2 < -(1e-6 * r * r).max(1e-8) {
        return Err(format!(
            "the radius {} is less than half the chord {half}",
            r.abs()
        ));
    }
    let h = h2.max(0.0).sqrt();
    // The centre lies to the left of the chord (looking from p0 to p1) for a counter-clockwise
    // arc shorter than a half turn, to the right for a clockwise one; R < 0 swaps the sides.
    let left = !clockwise ^ (r < 0.0);
    let sign = if left { 1.0 } else { -1.0 };
    let mut c = (p0 + p1) / 2.0;
    c[u] += -dv / d * h * sign;
    c[v] += du / d * h * sign;
    Ok(c)
}

/// Writes a tool path as G-code in machine axes: every pose through the IKT with the branch
/// continuity of the planner, so that the planner reads back the same axis positions.
pub fn write(toolpath: &Toolpath, profile: &MachineProfile) -> Result<String, String> {
    use std::fmt::Write;
    let table = profile.table_height_mm;
    let mut out = String::new();
    let _ = writeln!(out, "%");
    let _ = writeln!(
        out,
        "(G-code written by OGA: machine axes X Y Z in mm, A C in degrees, F tool-tip feed in mm/min)"
    );
    let _ = writeln!(out, "G90 G21 G94");
    let mut prev_ac = (0.0, 0.0);
    let mut feed = None;
    // The machine axes of pose `i` of block `b`: as given, or by the IKT with branch continuity.
    let axes_of = |b: usize, i: usize, prev_ac: &mut (f64, f64)| -> Joints {
        let block = &toolpath.blocks[b];
        let q = match &block.joints {
            Some(j) => j[i],
            None => ikt(table, &pose_of(&block.poses[i]), *prev_ac),
        };
        *prev_ac = (q[3], q[4]);
        q
    };
    for b in 0..toolpath.blocks.len() {
        let motion = Blocks::kind(toolpath, b, profile)?;
        // The planner's IKT walks the previous block's last pose first, then this block's.
        if b > 0 {
            let last = toolpath.blocks[b - 1].poses.len() - 1;
            axes_of(b - 1, last, &mut prev_ac);
        }
        let all = toolpath.blocks[b].poses.len();
        let first_written = all - Blocks::poses_to_write(toolpath, b).len();
        for i in 0..all {
            let q = axes_of(b, i, &mut prev_ac);
            if i < first_written {
                continue;
            }
            let (x, y, z) = (q[0], q[1], q[2]);
            let (a, c) = (super::degrees::write(q[3]), super::degrees::write(q[4]));
            match motion {
                Motion::Rapid => {
                    let _ = writeln!(out, "G0 X{x} Y{y} Z{z} A{a} C{c}");
                }
                Motion::Feed(f) if feed != Some(f) => {
                    feed = Some(f);
                    let _ = writeln!(out, "G1 X{x} Y{y} Z{z} A{a} C{c} F{f}");
                }
                Motion::Feed(_) => {
                    let _ = writeln!(out, "G1 X{x} Y{y} Z{z} A{a} C{c}");
                }
            }
        }
        let dwell = toolpath.blocks[b].dwell_s;
        if dwell > 0.0 {
            let _ = writeln!(out, "G4 P{dwell}");
        }
    }
    let _ = writeln!(out, "M30");
    let _ = writeln!(out, "%");
    Ok(out)
}
