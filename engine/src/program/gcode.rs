//! Five-axis ISO G-code as a post-processor writes it for this machine (LinuxCNC, Fanuc and
//! Siemens ISO dialects; Mastercam- and Fusion-style posts), read in three layers: a lexer
//! ([`words`]), a statement of one line ([`Line`]: each word's letter and value, checked once)
//! and the modal state ([`Reader`]) that applies a statement. Every G and M code is one entry of
//! [`G_CODES`] or [`M_CODES`].
//!
//! | kind | words |
//! |---|---|
//! | motion | `G0` `G1` (modal), `X Y Z` (mm, inch after `G20`), `A C` (degrees), `F` tool-tip feed, `G90` `G91` |
//! | TCP | `G43.4` (and the job's TCP words, `M428` by default) switch tool-tip control on: `X Y Z` are the tool tip in workpiece coordinates and `A C` give the tool axis; `G43.5` the same with the tool axis as `I J K`; `G49` (and `M429`) switch it off, and `X Y Z A C` are machine axes again |
//! | applied | `G2` `G3` arcs and helices in `G17` `G18` `G19` with `I J K` (incremental, or absolute after `G90.1`) or `R`, as chords within 1e-4 mm; `G4 P` dwell in s; `G93` inverse-time feed (`F` = 1/min of each move), `G94`, `G95` feed per revolution with `S`; `G20` `G21`; `G54`–`G59`, `G59.1`–`G59.3` work offsets (the job's, zero by default); `G61` exact stop (modal), `G9` (one move), `G64` blending, `G64 P` its tolerance; `M0` stop (a rest of [`STOP_REST_S`]), `M1` optional stop (a rest); `T n M6` the job's one tool |
//! | accepted, listed | `N`, an `O` program number, `G17` `G40` `G49` `G69` `G80` `G90.1` `G91.1` `G94` `G15` `G61.1`, `S` `H` `D`, `M3`–`M9` `M2` `M30`, comments `( )` `;`, `%` lines |
//! | refused | `G41` `G42` (cutter compensation), `G68` `G68.2` `G68.3` (tilted planes), canned cycles `G73`–`G89`, `G28` `G30` `G53` `G10` `G92` (homing and offsets set by the program), `#` parameters, `O` subroutines and control words, `M98` `M99`, a change to another tool, every other word |
//!
//! Every move becomes a CL pose: by the FKT of the machine axes without TCP, through the IKT
//! of its tool-tip pose with TCP (docs/model.md §5), the rotary words choosing the branch. A first move
//! that leaves axes out takes them from the job's start position (the profile's home by
//! default), listed in the notes. Errors name line, column and word.

use super::arc::{Arc, DEFAULT_TOLERANCE_MM};
use super::{
    number, AxisPosition, Blocks, Motion, Notes, Program, ProgramError, ReadOptions, StartTaken,
    Word, STOP_REST_S,
};
use crate::kinematics::{fkt_joints, ikt, Joints, Pose};
use crate::plan::{move_length, pose_of, StopCause, Toolpath, MAX_DWELL_S};
use crate::profile::MachineProfile;
use nalgebra::Vector3;

const MM_PER_INCH: f64 = 25.4;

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

/// Tool-tip control (TCP, RTCP, TCPM).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Tcp {
    /// `G43.4`: the rotary words give the tool axis.
    RotaryWords,
    /// `G43.5`: `I J K` give the tool axis.
    Vector,
}

/// What a G code does.
#[derive(Clone, Copy, Debug, PartialEq)]
enum G {
    Motion(Mode),
    Dwell,
    /// The arc plane's axes as indices of `[X, Y, Z]`: the two in-plane axes and the normal.
    Plane([usize; 3]),
    Incremental(bool),
    /// mm per program unit.
    Units(f64),
    Feed(FeedMode),
    ArcCentreAbsolute(bool),
    TcpOn(Tcp),
    TcpOff,
    /// `G54` … `G59.3`: the code names the job's offset.
    WorkOffset,
    /// `G61` (on) and `G64` (off, with `P` the blending tolerance).
    ExactStopMode(bool),
    /// `G9`: exact stop after this line's move.
    ExactStopHere,
    /// Accepted without effect on the path.
    Ignored,
    Refused(&'static str),
}

const CUTTER_COMPENSATION: &str =
    "cutter compensation is not modelled: post the tool centre path (G40)";
const CANNED_CYCLE: &str = "canned cycles are not modelled: post the cycle as G0/G1 moves";
const ROTATED: &str = "rotated coordinate systems are not modelled: post in machine axes";
const TILTED: &str = "tilted working planes are not modelled: post in machine axes";
const HOMING: &str = "a return to the reference position is a motion the controller makes up";
const MACHINE_COORDINATES: &str =
    "machine-coordinate moves are not modelled: the program's axes are used as given";
const OFFSETS_SET: &str = "offsets set by the program are not modelled: give them in the job \
                           (trajectory.program.work_offsets)";

/// How a G code shows in the notes.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Note {
    Applied,
    Ignored,
    /// Plain motion and distance modes are not listed.
    Unlisted,
}

/// Every G code this reader knows, by its number as written without leading zeros.
const G_CODES: &[(&str, G, Note)] = &[
    ("0", G::Motion(Mode::Rapid), Note::Unlisted),
    ("1", G::Motion(Mode::Linear), Note::Unlisted),
    ("2", G::Motion(Mode::Arc { clockwise: true }), Note::Applied),
    (
        "3",
        G::Motion(Mode::Arc { clockwise: false }),
        Note::Applied,
    ),
    ("4", G::Dwell, Note::Applied),
    ("9", G::ExactStopHere, Note::Applied),
    ("15", G::Ignored, Note::Ignored),
    ("17", G::Plane([0, 1, 2]), Note::Ignored),
    ("18", G::Plane([2, 0, 1]), Note::Applied),
    ("19", G::Plane([1, 2, 0]), Note::Applied),
    ("20", G::Units(MM_PER_INCH), Note::Applied),
    ("21", G::Units(1.0), Note::Applied),
    ("40", G::Ignored, Note::Ignored),
    ("43.4", G::TcpOn(Tcp::RotaryWords), Note::Applied),
    ("43.5", G::TcpOn(Tcp::Vector), Note::Applied),
    ("49", G::TcpOff, Note::Applied),
    ("54", G::WorkOffset, Note::Applied),
    ("55", G::WorkOffset, Note::Applied),
    ("56", G::WorkOffset, Note::Applied),
    ("57", G::WorkOffset, Note::Applied),
    ("58", G::WorkOffset, Note::Applied),
    ("59", G::WorkOffset, Note::Applied),
    ("59.1", G::WorkOffset, Note::Applied),
    ("59.2", G::WorkOffset, Note::Applied),
    ("59.3", G::WorkOffset, Note::Applied),
    ("61", G::ExactStopMode(true), Note::Applied),
    ("61.1", G::Ignored, Note::Ignored),
    ("64", G::ExactStopMode(false), Note::Applied),
    ("69", G::Ignored, Note::Ignored),
    ("80", G::Ignored, Note::Ignored),
    ("90", G::Incremental(false), Note::Unlisted),
    ("91", G::Incremental(true), Note::Unlisted),
    ("90.1", G::ArcCentreAbsolute(true), Note::Applied),
    ("91.1", G::ArcCentreAbsolute(false), Note::Applied),
    ("93", G::Feed(FeedMode::InverseTime), Note::Applied),
    ("94", G::Feed(FeedMode::PerMinute), Note::Ignored),
    ("95", G::Feed(FeedMode::PerRevolution), Note::Applied),
    ("41", G::Refused(CUTTER_COMPENSATION), Note::Unlisted),
    ("42", G::Refused(CUTTER_COMPENSATION), Note::Unlisted),
    ("68", G::Refused(ROTATED), Note::Unlisted),
    ("68.2", G::Refused(TILTED), Note::Unlisted),
    ("68.3", G::Refused(TILTED), Note::Unlisted),
    ("28", G::Refused(HOMING), Note::Unlisted),
    ("30", G::Refused(HOMING), Note::Unlisted),
    ("53", G::Refused(MACHINE_COORDINATES), Note::Unlisted),
    ("10", G::Refused(OFFSETS_SET), Note::Unlisted),
    ("92", G::Refused(OFFSETS_SET), Note::Unlisted),
    ("73", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("74", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("76", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("81", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("82", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("83", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("84", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("85", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("86", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("87", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("88", G::Refused(CANNED_CYCLE), Note::Unlisted),
    ("89", G::Refused(CANNED_CYCLE), Note::Unlisted),
];

/// What an M code does.
#[derive(Clone, Copy, Debug, PartialEq)]
enum M {
    /// `M0`: a program stop.
    Stop,
    /// `M1`: an optional stop.
    OptionalStop,
    /// `M2`, `M30`.
    End,
    /// `M6`: loads the tool `T` selected.
    ToolChange,
    Ignored,
    Refused(&'static str),
}

/// Every M code this reader knows (besides the job's TCP words).
const M_CODES: &[(&str, M)] = &[
    ("0", M::Stop),
    ("1", M::OptionalStop),
    ("2", M::End),
    ("30", M::End),
    ("3", M::Ignored),
    ("4", M::Ignored),
    ("5", M::Ignored),
    ("6", M::ToolChange),
    ("7", M::Ignored),
    ("8", M::Ignored),
    ("9", M::Ignored),
    (
        "98",
        M::Refused("subroutines are not modelled: post the program flat"),
    ),
    (
        "99",
        M::Refused("subroutines are not modelled: post the program flat"),
    ),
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

/// A G or M code's number as a table key: `01` → `1`, `0` → `0`, `.5` → `0.5`.
fn code_of(text: &str) -> String {
    let code = text.trim_start_matches('0');
    if code.is_empty() || code.starts_with('.') {
        format!("0{code}")
    } else {
        code.to_owned()
    }
}

/// One line as a statement: its words by letter, each value read once.
struct Line<'a> {
    n: usize,
    text: &'a str,
    first: Word<'a>,
    g: Vec<(Word<'a>, String)>,
    m: Vec<(Word<'a>, String)>,
    /// `X Y Z A C` as written (program units, degrees), with the word.
    axes: [Option<(f64, Word<'a>)>; 5],
    ijk: [Option<(f64, Word<'a>)>; 3],
    r: Option<(f64, Word<'a>)>,
    p: Option<(f64, Word<'a>)>,
    f: Option<(f64, Word<'a>)>,
    s: Option<f64>,
    t: Option<(f64, Word<'a>)>,
}

impl<'a> Line<'a> {
    fn error(&self, w: &Word, message: &str) -> ProgramError {
        let col = self.text[..w.at].chars().count() + 1;
        ProgramError::new(self.n, col, w.text, message)
    }

    /// The statement of a line's words.
    fn parse(
        text: &'a str,
        n: usize,
        ws: &[Word<'a>],
        notes: &mut Notes,
    ) -> Result<Self, ProgramError> {
        let mut line = Line {
            n,
            text,
            first: ws[0],
            g: Vec::new(),
            m: Vec::new(),
            axes: [None; 5],
            ijk: [None; 3],
            r: None,
            p: None,
            f: None,
            s: None,
            t: None,
        };
        if ws[0].text.as_bytes()[0].eq_ignore_ascii_case(&b'O') && ws.len() > 1 {
            return Err(line.error(
                &ws[0],
                "O-word subroutines and control flow are not modelled: post the program flat",
            ));
        }
        for (i, w) in ws.iter().enumerate() {
            let letter = w.text.as_bytes()[0].to_ascii_uppercase();
            let text = value_text(w);
            let value =
                number(text).ok_or_else(|| line.error(w, "expected a number after the letter"))?;
            let once = |slot: &mut Option<(f64, Word<'a>)>, what: &str| {
                if slot.is_some() {
                    return Err(line.error(w, what));
                }
                *slot = Some((value, *w));
                Ok(())
            };
            match letter {
                b'N' if i == 0 => notes.ignored("N"),
                b'O' if i == 0 => notes.ignored("O (program number)"),
                b'G' => line.g.push((*w, code_of(text))),
                b'M' => line.m.push((*w, code_of(text))),
                b'S' => {
                    line.s = Some(value);
                    notes.ignored("S");
                }
                b'T' => {
                    let mut t = line.t;
                    once(&mut t, "T given twice on one line")?;
                    line.t = t;
                }
                b'H' | b'D' => notes.ignored(&(letter as char).to_string()),
                b'P' => {
                    let mut p = line.p;
                    once(&mut p, "P given twice on one line")?;
                    line.p = p;
                }
                b'F' => {
                    if value <= 0.0 {
                        return Err(line.error(w, "the feed must be positive"));
                    }
                    line.f = Some((value, *w));
                }
                b'R' => line.r = Some((value, *w)),
                b'I' | b'J' | b'K' => {
                    let mut slot = line.ijk[usize::from(letter - b'I')];
                    once(&mut slot, "I, J or K given twice on one line")?;
                    line.ijk[usize::from(letter - b'I')] = slot;
                }
                b'X' | b'Y' | b'Z' | b'A' | b'C' => {
                    let axis = b"XYZAC".iter().position(|&l| l == letter).expect("matched");
                    let mut slot = line.axes[axis];
                    once(&mut slot, "axis given twice on one line")?;
                    line.axes[axis] = slot;
                }
                _ => return Err(line.error(w, "unsupported word")),
            }
        }
        Ok(line)
    }

    fn first_axis(&self) -> Option<Word<'a>> {
        self.axes.iter().flatten().next().map(|(_, w)| *w)
    }
}

/// The modal state of the reader.
struct Reader<'o> {
    options: &'o ReadOptions,
    table: f64,
    incremental: bool,
    scale: f64,
    mode: Option<Mode>,
    feed_mode: FeedMode,
    /// The last `F`, as written (scaled to mm for per-minute and per-revolution feeds).
    feed: Option<f64>,
    /// Spindle speed, rev/min.
    rpm: Option<f64>,
    plane: [usize; 3],
    arc_centre_absolute: bool,
    tcp: Option<Tcp>,
    /// The work offset in effect: its code and `[X, Y, Z, A, C]` (mm, rad).
    offset: Option<(String, Joints)>,
    exact_stop: bool,
    /// Machine position, once every axis is known.
    machine: Option<Joints>,
    /// The program's coordinates of that position in the current mode and offset: `X Y Z` and
    /// `A C` (mm, rad), and with `G43.5` the tool axis `I J K`.
    program: Option<Joints>,
    vector: Vector3<f64>,
    /// The tool `T` selected and the one loaded by `M6`.
    selected_tool: Option<(u32, usize)>,
    loaded_tool: Option<u32>,
    notes: Notes,
    blocks: Blocks,
}

/// Parses G-code text for `profile`'s kinematics with what the job gives beyond the program.
pub fn parse(
    text: &str,
    profile: &MachineProfile,
    options: &ReadOptions,
) -> Result<Program, ProgramError> {
    let mut r = Reader {
        options,
        table: profile.table_height_mm,
        incremental: false,
        scale: 1.0,
        mode: None,
        feed_mode: FeedMode::PerMinute,
        feed: None,
        rpm: None,
        plane: [0, 1, 2],
        arc_centre_absolute: false,
        tcp: None,
        offset: None,
        exact_stop: false,
        machine: None,
        program: None,
        vector: Vector3::z(),
        selected_tool: None,
        loaded_tool: None,
        notes: Notes::default(),
        blocks: Blocks::new(profile),
    };
    let mut ended: Option<usize> = None;
    for (index, text) in text.lines().enumerate() {
        let n = index + 1;
        if text.trim() == "%" {
            continue;
        }
        let ws = words(text, n, &mut r.notes)?;
        if ws.is_empty() {
            continue;
        }
        let line = Line::parse(text, n, &ws, &mut r.notes)?;
        if let Some(end) = ended {
            return Err(line.error(
                &line.first,
                &format!("word after the end of the program (line {end})"),
            ));
        }
        if r.line(&line)? {
            ended = Some(n);
        }
    }
    r.notes.tool_number = r.loaded_tool;
    Ok(Program {
        toolpath: r.blocks.finish(),
        tool: None,
        notes: r.notes,
    })
}

impl Reader<'_> {
    /// Applies one line: its modal codes, then its move, then its stops. `true` when the line
    /// ends the program.
    fn line(&mut self, line: &Line) -> Result<bool, ProgramError> {
        let mut dwell: Option<Word> = None;
        let mut stop: Option<StopCause> = None;
        let mut ends = false;
        let mut tool_change: Option<Word> = None;
        let mut blending: Option<Word> = None;
        let mut frame_changed = false;
        for (w, code) in &line.m {
            let word = format!("M{code}");
            if self
                .options
                .tcp_on
                .iter()
                .any(|t| t.eq_ignore_ascii_case(&word))
            {
                frame_changed |= self.set_tcp(Some(Tcp::RotaryWords));
                self.notes.applied(&format!("{word} (TCP on)"));
                continue;
            }
            if self
                .options
                .tcp_off
                .iter()
                .any(|t| t.eq_ignore_ascii_case(&word))
            {
                frame_changed |= self.set_tcp(None);
                self.notes.applied(&format!("{word} (TCP off)"));
                continue;
            }
            let Some((_, m)) = M_CODES.iter().find(|(c, _)| c == code) else {
                return Err(line.error(w, "unsupported M code"));
            };
            match m {
                M::Stop => {
                    stop = Some(StopCause::ProgramStop);
                    self.notes.applied("M0");
                }
                M::OptionalStop => {
                    stop.get_or_insert(StopCause::OptionalStop);
                    self.notes.applied("M1");
                }
                M::End => {
                    ends = true;
                    self.notes.ignored(&word);
                }
                M::ToolChange => tool_change = Some(*w),
                M::Ignored => self.notes.ignored(&word),
                M::Refused(why) => return Err(line.error(w, why)),
            }
        }
        if let Some((t, w)) = line.t {
            if t < 0.0 || t.fract() != 0.0 || t > u32::MAX as f64 {
                return Err(line.error(&w, "a tool number is a whole number ≥ 0"));
            }
            self.selected_tool = Some((t as u32, line.n));
            self.notes.ignored("T");
        }
        if let Some(w) = tool_change {
            self.change_tool(line, &w)?;
        }
        for (w, code) in &line.g {
            let Some(&(_, g, note)) = G_CODES.iter().find(|(c, _, _)| c == code) else {
                return Err(line.error(w, "unsupported G code"));
            };
            let name = format!("G{code}");
            match g {
                G::Motion(mode) => self.mode = Some(mode),
                G::Dwell => dwell = Some(*w),
                G::Plane(p) => self.plane = p,
                G::Incremental(on) => self.incremental = on,
                G::Units(scale) => self.scale = scale,
                G::Feed(mode) => self.feed_mode = mode,
                G::ArcCentreAbsolute(on) => self.arc_centre_absolute = on,
                G::TcpOn(kind) => frame_changed |= self.set_tcp(Some(kind)),
                G::TcpOff => frame_changed |= self.set_tcp(None),
                G::WorkOffset => {
                    let offset = self.options.work_offset(&name);
                    self.notes.work_offsets.insert(name.clone(), offset);
                    self.offset = Some((name.clone(), offset.joints()));
                    frame_changed = true;
                }
                G::ExactStopMode(on) => {
                    self.exact_stop = on;
                    if !on {
                        blending = Some(*w);
                    }
                }
                G::ExactStopHere => {
                    stop.get_or_insert(StopCause::ExactStop);
                }
                G::Ignored => {}
                G::Refused(why) => return Err(line.error(w, why)),
            }
            match note {
                Note::Applied => self.notes.applied(&name),
                Note::Ignored => self.notes.ignored(&name),
                Note::Unlisted => {}
            }
        }
        if frame_changed {
            // The same machine position in the new coordinates.
            self.program = self.machine.map(|q| self.program_of(&q));
        }
        if let Some((f, _)) = line.f {
            self.feed = Some(match self.feed_mode {
                FeedMode::InverseTime => f,
                _ => f * self.scale,
            });
        }
        if let Some(s) = line.s {
            self.rpm = (s > 0.0).then_some(s);
        }
        let first_axis = line.first_axis();
        // P: a dwell's seconds, or the blending tolerance of G64.
        if let Some(g4) = dwell {
            if let Some(w) = first_axis {
                return Err(line.error(&w, "a dwell (G4) line must not move"));
            }
            let (seconds, pw) = line
                .p
                .ok_or_else(|| line.error(&g4, "G4 needs the dwell as P, in s"))?;
            if !(seconds > 0.0 && seconds <= MAX_DWELL_S) {
                return Err(line.error(
                    &pw,
                    &format!("a dwell lasts more than 0 and at most {MAX_DWELL_S} s"),
                ));
            }
            if !self.blocks.dwell(seconds) {
                self.notes.ignored("G4 (before the first move)");
            }
            return Ok(ends);
        }
        if let Some((p, w)) = line.p {
            if blending.is_none() {
                return Err(line.error(
                    &w,
                    "P is only read as the dwell of G4 or the tolerance of G64",
                ));
            }
            if !(p >= 0.0 && p.is_finite()) {
                return Err(line.error(&w, "a blending tolerance must not be negative"));
            }
            // `G64 P0` asks for no tolerance bound: the job's tolerance applies.
            if p > 0.0 {
                self.notes.tolerance_mm = Some(p * self.scale);
            }
        }
        let Some(first_axis) = first_axis else {
            if self.vector_given(line) {
                return Err(line.error(&line.first, "a tool axis (I, J, K) without a move"));
            }
            if line.ijk.iter().any(Option::is_some) || line.r.is_some() {
                return Err(line.error(&line.first, "an arc centre or radius without an end point"));
            }
            if let Some(cause) = stop {
                self.rest_after_move(cause);
            }
            return Ok(ends);
        };
        let Some(mode) = self.mode else {
            return Err(line.error(
                &first_axis,
                "a move needs a motion mode: G0, G1, G2 or G3 first",
            ));
        };
        let from = self.machine;
        let path = self.move_path(line, mode, &first_axis)?;
        let motion = match mode {
            Mode::Rapid => Motion::Rapid,
            _ => Motion::Feed(
                self.feed_mm_min(from, &path, line.f.map(|(_, w)| w))
                    .map_err(|m| line.error(&line.f.map_or(first_axis, |(_, w)| w), &m))?,
            ),
        };
        for q in &path {
            let Pose { cl, u } = fkt_joints(self.table, q);
            self.blocks
                .push(motion, [cl.x, cl.y, cl.z, u.x, u.y, u.z], Some(*q), line.n);
        }
        let cause = stop.or(self.exact_stop.then_some(StopCause::ExactStop));
        if let Some(cause) = cause {
            self.rest_after_move(cause);
        }
        Ok(ends)
    }

    /// The rest a stop word asks for after the line's move (or where the machine stands).
    fn rest_after_move(&mut self, cause: StopCause) {
        let seconds = if cause == StopCause::ProgramStop {
            STOP_REST_S
        } else {
            0.0
        };
        if !self.blocks.rest(cause, seconds) {
            let name = match cause {
                StopCause::ProgramStop => "M0",
                StopCause::OptionalStop => "M1",
                _ => "G9",
            };
            self.notes
                .ignored(&format!("{name} (before the first move)"));
        }
    }

    /// `M6`: loads the selected tool; the job has one tool, so a change to another is refused.
    fn change_tool(&mut self, line: &Line, w: &Word) -> Result<(), ProgramError> {
        let Some((tool, _)) = self.selected_tool else {
            return Err(line.error(w, "M6 needs a tool selected with T first"));
        };
        match self.loaded_tool {
            Some(loaded) if loaded != tool => {
                return Err(line.error(
                    w,
                    &format!(
                        "a change from tool {loaded} to tool {tool}: a job optimises one tool's \
                         path; split the program at its tool changes"
                    ),
                ))
            }
            _ => self.loaded_tool = Some(tool),
        }
        self.notes.ignored("M6");
        Ok(())
    }

    /// Switches TCP; `true` when the meaning of the coordinates changed.
    fn set_tcp(&mut self, tcp: Option<Tcp>) -> bool {
        if tcp == Some(Tcp::Vector) {
            // The tool axis `I J K` left out is the machine's current one.
            if let Some(q) = &self.machine {
                self.vector = fkt_joints(self.table, q).u;
            }
        }
        std::mem::replace(&mut self.tcp, tcp) != tcp
    }

    fn vector_given(&self, line: &Line) -> bool {
        self.tcp == Some(Tcp::Vector)
            && matches!(self.mode, Some(Mode::Linear | Mode::Rapid))
            && line.ijk.iter().any(Option::is_some)
    }

    fn offset(&self) -> Joints {
        self.offset.as_ref().map_or([0.0; 5], |(_, o)| *o)
    }

    /// The program's coordinates of a machine position in the current mode and offset.
    fn program_of(&self, q: &Joints) -> Joints {
        let o = self.offset();
        match self.tcp {
            None => std::array::from_fn(|i| q[i] - o[i]),
            Some(_) => {
                let cl = fkt_joints(self.table, q).cl;
                [
                    cl.x - o[0],
                    cl.y - o[1],
                    cl.z - o[2],
                    q[3] - o[3],
                    q[4] - o[4],
                ]
            }
        }
    }

    /// The machine position of program coordinates `p` (and, with `G43.5`, the tool axis),
    /// continuous with `previous` where the IKT has two branches.
    fn machine_of(&self, p: &Joints, previous: Option<&Joints>) -> Joints {
        let o = self.offset();
        match self.tcp {
            None => std::array::from_fn(|i| p[i] + o[i]),
            Some(kind) => {
                let cl = Vector3::new(p[0] + o[0], p[1] + o[1], p[2] + o[2]);
                let (u, hint) = match kind {
                    Tcp::RotaryWords => {
                        let (a, c) = (p[3] + o[3], p[4] + o[4]);
                        let u = Vector3::new(c.sin() * a.sin(), c.cos() * a.sin(), a.cos());
                        (u, (a, c))
                    }
                    Tcp::Vector => {
                        let hint = previous.map_or((0.0, 0.0), |q| (q[3], q[4]));
                        (self.vector, hint)
                    }
                };
                ikt(self.table, &Pose { cl, u }, hint)
            }
        }
    }

    /// The machine positions of a move after its start: one, or an arc's chords.
    fn move_path(
        &mut self,
        line: &Line,
        mode: Mode,
        first_axis: &Word,
    ) -> Result<Vec<Joints>, ProgramError> {
        let err = |m: &str| line.error(first_axis, m);
        let start_program = match self.program {
            Some(p) => p,
            None => {
                if self.incremental {
                    return Err(err("the first move must be absolute (G90)"));
                }
                if matches!(mode, Mode::Arc { .. }) {
                    return Err(err("the first move cannot be an arc"));
                }
                // Axes the first move leaves out start where the machine stands.
                let start = self.options.start;
                let missing: Vec<String> = (0..5)
                    .filter(|&i| line.axes[i].is_none())
                    .map(|i| ["x", "y", "z", "a", "c"][i].to_string())
                    .collect();
                if !missing.is_empty() {
                    self.notes.start = Some(StartTaken {
                        position: AxisPosition::of_joints(&start),
                        axes: missing,
                    });
                }
                self.vector = fkt_joints(self.table, &start).u;
                self.program_of(&start)
            }
        };
        let mut target = start_program;
        for (i, a) in line.axes.iter().enumerate() {
            if let Some((v, w)) = a {
                let v = if i < 3 {
                    v * self.scale
                } else {
                    super::degrees::radians_of(value_text(w)).unwrap_or(v.to_radians())
                };
                target[i] = if self.incremental && self.program.is_some() {
                    target[i] + v
                } else {
                    v
                };
            }
        }
        let arc = matches!(mode, Mode::Arc { .. });
        if self.tcp == Some(Tcp::Vector) && !arc {
            if let Some(v) = self.tool_vector(line)? {
                self.vector = v;
            }
        }
        let from = self.machine;
        let path: Vec<Joints> = match (mode, from) {
            (Mode::Arc { clockwise }, Some(_)) => {
                if target[3] != start_program[3] || target[4] != start_program[4] {
                    return Err(err(
                        "an arc must not move A or C (post five-axis arcs as G1 moves)",
                    ));
                }
                let chords = self
                    .arc(start_program, target, clockwise, line)
                    .map_err(|m| err(&m))?;
                let mut previous = from;
                chords
                    .into_iter()
                    .map(|p| {
                        let q = self.machine_of(&p, previous.as_ref());
                        previous = Some(q);
                        q
                    })
                    .collect()
            }
            _ => {
                if line.ijk.iter().any(Option::is_some) && self.tcp != Some(Tcp::Vector)
                    || line.r.is_some()
                {
                    return Err(err("I, J, K and R belong to arcs (G2, G3)"));
                }
                vec![self.machine_of(&target, from.as_ref())]
            }
        };
        self.program = Some(target);
        self.machine = path.last().copied();
        Ok(path)
    }

    /// `G43.5`'s tool axis `I J K` of a line, normalised; `None` when the line gives none.
    fn tool_vector(&self, line: &Line) -> Result<Option<Vector3<f64>>, ProgramError> {
        if line.ijk.iter().all(Option::is_none) {
            return Ok(None);
        }
        let mut v = self.vector;
        for (i, c) in line.ijk.iter().enumerate() {
            if let Some((x, _)) = c {
                v[i] = *x;
            }
        }
        let norm = v.norm();
        if norm.is_nan() || norm <= 1e-9 {
            let w = line.ijk.iter().flatten().next().expect("given").1;
            return Err(line.error(&w, "the tool axis (I, J, K) must not be zero"));
        }
        Ok(Some(v / norm))
    }

    /// The chords of an arc from `start` to `end` in the program's linear coordinates, the
    /// rotary ones held.
    fn arc(
        &self,
        start: Joints,
        end: Joints,
        clockwise: bool,
        line: &Line,
    ) -> Result<Vec<Joints>, String> {
        let p = |q: &Joints| Vector3::new(q[0], q[1], q[2]);
        let (p0, p1) = (p(&start), p(&end));
        let [u, v, w] = self.plane;
        let mut normal = Vector3::zeros();
        normal[w] = 1.0;
        let offsets: [Option<f64>; 3] = line.ijk.map(|c| c.map(|(x, _)| x * self.scale));
        let centre = match line.r {
            Some((r, _)) => {
                if offsets.iter().any(Option::is_some) {
                    return Err("an arc takes a centre (I, J, K) or a radius (R), not both".into());
                }
                centre_of_radius(p0, p1, r * self.scale, [u, v], clockwise)?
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
                // The move's length as the planner measures it (tool tip, or degrees of a
                // rotary-only move), so that it runs in 1/F min.
                let mut length = 0.0;
                let mut last = from;
                for q in path {
                    if let Some(l) = last {
                        length += move_length(self.table, &l, q);
                    }
                    last = Some(*q);
                }
                if length < 1e-9 {
                    return Err("an inverse-time move must move the tool".into());
                }
                Ok(length * per_min)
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
/// continuity of the planner, so that the planner reads back the same axis positions; a
/// change of feed inside a block as a new `F`, a tolerance as `G64 P`.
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
    if let Some(t) = &toolpath.tolerance {
        let _ = writeln!(out, "G64 P{}", t.position_mm);
    }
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
        let block = &toolpath.blocks[b];
        let all = block.poses.len();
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
                Motion::Feed(_) if feed != Some(block.feed_into(i)) => {
                    let f = block.feed_into(i);
                    feed = Some(f);
                    let _ = writeln!(out, "G1 X{x} Y{y} Z{z} A{a} C{c} F{f}");
                }
                Motion::Feed(_) => {
                    let _ = writeln!(out, "G1 X{x} Y{y} Z{z} A{a} C{c}");
                }
            }
        }
        let dwell = block.dwell_s;
        if dwell > 0.0 {
            let _ = writeln!(out, "G4 P{dwell}");
        }
    }
    let _ = writeln!(out, "M30");
    let _ = writeln!(out, "%");
    Ok(out)
}
