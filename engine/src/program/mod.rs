//! Programs as CAM post-processors write them: APT/CL data ([`apt`]) and five-axis ISO G-code
//! in machine axes ([`gcode`]). Both parse into a [`Toolpath`] that goes through the planner like
//! any other, and both can be written from one (the benchmark in each format).
//!
//! Blocks: a program's moves are grouped into blocks of the same kind (feed or rapid) and feed;
//! the planner plans each block rest to rest, so a change of feed or of kind is a stop. Rapid
//! moves (`RAPID`, `G0`) do not cut and run at [`MachineProfile::rapid_feed_mm_min`], held to
//! every axis's limits by the planner.
//!
//! Errors name the line, the column (both from 1) and the word; a word this subset does not
//! support is always an error, never skipped.

pub mod apt;
pub mod arc;
pub mod degrees;
pub mod frame;
pub mod gcode;

use crate::error::FieldError;
use crate::kinematics::Joints;
use crate::plan::{StopCause, Toolpath, ToolpathBlock};
use crate::profile::MachineProfile;
use crate::tool::Tool;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The format of a program.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProgramFormat {
    /// APT-style cutter-location data (`GOTO/x,y,z,i,j,k`, `FEDRAT/`, `RAPID`, …).
    Apt,
    /// ISO G-code in machine axes (`G1 X… Y… Z… A… C… F…`).
    Gcode,
}

impl ProgramFormat {
    /// The format named by a file's extension: `.apt` `.cl` `.cls` or `.nc` `.gcode` `.ngc`.
    pub fn from_path(path: &str) -> Option<Self> {
        let ext = path.rsplit_once('.')?.1.to_ascii_lowercase();
        match ext.as_str() {
            "apt" | "cl" | "cls" => Some(ProgramFormat::Apt),
            "nc" | "gcode" | "ngc" => Some(ProgramFormat::Gcode),
            _ => None,
        }
    }

    /// The format by name: `apt` or `gcode`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "apt" => Some(ProgramFormat::Apt),
            "gcode" => Some(ProgramFormat::Gcode),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ProgramFormat::Apt => "apt",
            ProgramFormat::Gcode => "gcode",
        }
    }
}

/// A program error at a place in the text.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("line {line}, column {column}: `{word}`: {message}")]
pub struct ProgramError {
    /// Line of the offending word, from 1.
    pub line: usize,
    /// Column of the offending word, from 1 (in characters).
    pub column: usize,
    /// The offending word as written, cut to [`QUOTE_CHARS`] characters (a 30 MB line is not
    /// echoed back).
    pub word: String,
    pub message: String,
}

/// Most characters of a word an error quotes.
pub const QUOTE_CHARS: usize = 40;

/// `text` cut to [`QUOTE_CHARS`] characters (with `…` when cut): how errors quote what a user
/// wrote.
pub fn quoted(text: &str) -> String {
    let mut out: String = text.chars().take(QUOTE_CHARS).collect();
    if text.chars().nth(QUOTE_CHARS).is_some() {
        out.push('…');
    }
    out
}

impl ProgramError {
    pub fn new(line: usize, column: usize, word: &str, message: impl Into<String>) -> Self {
        ProgramError {
            line,
            column,
            word: quoted(word),
            message: message.into(),
        }
    }

    /// The error as a field error of `field` (the line and column stay in the message).
    pub fn in_field(&self, field: &str) -> FieldError {
        FieldError::new(field, self.to_string())
    }
}

/// What a program describes.
#[derive(Clone, Debug, PartialEq)]
pub struct Program {
    pub toolpath: Toolpath,
    /// The tool of the program's `CUTTER/` (or `TLDATA/`) statement, if it has one.
    pub tool: Option<Tool>,
    /// What the reader did with the words that are not plain moves.
    pub notes: Notes,
}

/// Every word a reader applied beyond plain moves and every word it accepted without effect on
/// the path, each once with its count, so that nothing a program says is silent; and what it
/// took from the job where the program left something open.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Notes {
    /// Words that changed the path or its timing: arcs, frames, dwells, stops, units, feeds per
    /// revolution or inverse time, tolerances, tool data, TCP, work offsets.
    pub applied: BTreeMap<String, usize>,
    /// Words accepted without effect on the path: text, modes, spindle, coolant, tool change,
    /// optional stops, comments.
    pub ignored: BTreeMap<String, usize>,
    /// The work offsets the program selected, as the job gives them (`G54` … `G59`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub work_offsets: BTreeMap<String, AxisPosition>,
    /// The start position, when the first move left axes out (they start there), with the axes
    /// taken from it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<StartTaken>,
    /// The tool the program loads (`T n M6`, `LOADTL/n`); a change to another is refused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool_number: Option<u32>,
    /// The tolerance the program states (`G64 P`, `INTOL`/`OUTTOL`/`TOLER`), mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance_mm: Option<f64>,
}

impl Notes {
    pub fn applied(&mut self, word: &str) {
        *self.applied.entry(word.to_owned()).or_default() += 1;
    }

    pub fn ignored(&mut self, word: &str) {
        *self.ignored.entry(word.to_owned()).or_default() += 1;
    }
}

/// Axis values as a job gives them: mm for X Y Z, degrees for A C.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisPosition {
    #[serde(default)]
    pub x_mm: f64,
    #[serde(default)]
    pub y_mm: f64,
    #[serde(default)]
    pub z_mm: f64,
    #[serde(default)]
    pub a_deg: f64,
    #[serde(default)]
    pub c_deg: f64,
}

impl AxisPosition {
    /// `[X, Y, Z, A, C]` in mm and rad.
    pub fn joints(&self) -> Joints {
        [
            self.x_mm,
            self.y_mm,
            self.z_mm,
            self.a_deg.to_radians(),
            self.c_deg.to_radians(),
        ]
    }

    /// From `[X, Y, Z, A, C]` in mm and rad.
    pub fn of_joints(q: &Joints) -> Self {
        AxisPosition {
            x_mm: q[0],
            y_mm: q[1],
            z_mm: q[2],
            a_deg: q[3].to_degrees(),
            c_deg: q[4].to_degrees(),
        }
    }

    /// Checks every value is finite and within the coordinate bound; errors name the field.
    pub fn validate(&self) -> Result<(), FieldError> {
        let fields = [
            ("x_mm", self.x_mm),
            ("y_mm", self.y_mm),
            ("z_mm", self.z_mm),
            ("a_deg", self.a_deg),
            ("c_deg", self.c_deg),
        ];
        for (name, v) in fields {
            if !v.is_finite() || v.abs() > crate::axis::MAX_COORDINATE_MM {
                return Err(FieldError::new(
                    name,
                    format!(
                        "must be a finite number within ±{}, got {v}",
                        crate::axis::MAX_COORDINATE_MM
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The start position a first move took its missing axes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartTaken {
    pub position: AxisPosition,
    /// The axes taken from it (`x` … `c`).
    pub axes: Vec<String>,
}

/// What a reader takes from the job where a program leaves something to the machine.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadOptions {
    /// Words that switch TCP on and off (`M428`, `M429` for LinuxCNC's XYZAC configurations)
    /// besides `G43.4`, `G43.5` and `G49`; upper case, as written after the letter (`M428`).
    pub tcp_on: Vec<String>,
    pub tcp_off: Vec<String>,
    /// Work offsets by code (`G54` … `G59`), added to the program's coordinates.
    pub work_offsets: BTreeMap<String, AxisPosition>,
    /// Where the machine stands before the program, in machine axes (mm, rad): a first move
    /// that leaves axes out starts from it.
    pub start: Joints,
}

/// LinuxCNC's XYZAC table-rotary-tilting configurations remap `M428` (TCP on) and `M429`
/// (TCP off).
pub const LINUXCNC_TCP_ON: &str = "M428";
pub const LINUXCNC_TCP_OFF: &str = "M429";

impl ReadOptions {
    /// The defaults: LinuxCNC's TCP words, no work offsets, the profile's home as the start.
    pub fn for_profile(profile: &MachineProfile) -> Self {
        ReadOptions {
            tcp_on: vec![LINUXCNC_TCP_ON.into()],
            tcp_off: vec![LINUXCNC_TCP_OFF.into()],
            work_offsets: BTreeMap::new(),
            start: profile.home(),
        }
    }

    /// The offset of `code`: the job's, else zero.
    pub fn work_offset(&self, code: &str) -> AxisPosition {
        self.work_offsets.get(code).copied().unwrap_or_default()
    }
}

/// A program stop (`STOP`, `M0`) waits for the operator; it is planned as a rest of this long,
/// s, enough for the drives to settle (docs/model.md §12 can start an independent segment there).
pub const STOP_REST_S: f64 = 1.0;

/// Largest program accepted, bytes.
pub const MAX_PROGRAM_BYTES: usize = 64 * 1024 * 1024;

/// Parses a program of either format for `profile` (G-code needs its kinematics) with the
/// default [`ReadOptions`].
pub fn parse(
    format: ProgramFormat,
    text: &str,
    profile: &MachineProfile,
) -> Result<Program, ProgramError> {
    parse_with(format, text, profile, &ReadOptions::for_profile(profile))
}

/// Parses a program of either format for `profile` with what the job gives beyond it.
pub fn parse_with(
    format: ProgramFormat,
    text: &str,
    profile: &MachineProfile,
    options: &ReadOptions,
) -> Result<Program, ProgramError> {
    if text.len() > MAX_PROGRAM_BYTES {
        return Err(ProgramError::new(
            1,
            1,
            "",
            format!("the program exceeds {MAX_PROGRAM_BYTES} bytes"),
        ));
    }
    // A byte-order mark is not part of the first statement.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let program = match format {
        ProgramFormat::Apt => apt::parse(text, profile)?,
        ProgramFormat::Gcode => gcode::parse(text, profile, options)?,
    };
    if program.toolpath.blocks.is_empty() {
        return Err(ProgramError::new(
            text.lines().count().max(1),
            1,
            "",
            "the program has no motion",
        ));
    }
    Ok(program)
}

/// Writes a tool path in `format`; the text parses back to the same tool path (see
/// [`Blocks::kind`] for what the formats can express).
pub fn write(
    format: ProgramFormat,
    toolpath: &Toolpath,
    tool: Option<&Tool>,
    profile: &MachineProfile,
) -> Result<String, String> {
    match format {
        ProgramFormat::Apt => apt::write(toolpath, tool, profile),
        ProgramFormat::Gcode => gcode::write(toolpath, profile),
    }
}

/// How a move is programmed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion {
    /// A cutting move at a programmed tool-tip feed, mm/min.
    Feed(f64),
    /// A non-cutting rapid move.
    Rapid,
}

/// Groups moves into tool-path blocks, each one the machine runs without stopping: a new block
/// starts after a rest (a stop, a dwell, an exact stop) and where rapid and feed motion change;
/// a change of feed inside a block is blended, with the feed of each move kept.
#[derive(Debug)]
pub struct Blocks {
    rapid_feed_mm_min: f64,
    blocks: Vec<ToolpathBlock>,
    /// The last block ended in a rest: the next move starts a new block.
    closed: bool,
}

impl Blocks {
    pub fn new(profile: &MachineProfile) -> Self {
        Blocks {
            rapid_feed_mm_min: profile.rapid_feed_mm_min(),
            blocks: Vec::new(),
            closed: false,
        }
    }

    /// Appends a move to the pose `[x, y, z, i, j, k]` (mm, unit tool axis), with its machine
    /// axes when the program gives them (every move of a program gives them, or none does),
    /// programmed on `line`.
    pub fn push(&mut self, motion: Motion, pose: [f64; 6], joints: Option<Joints>, line: usize) {
        let (cutting, feed) = match motion {
            Motion::Feed(f) => (true, f),
            Motion::Rapid => (false, self.rapid_feed_mm_min),
        };
        let line = u32::try_from(line).unwrap_or(u32::MAX);
        let closed = std::mem::take(&mut self.closed);
        match self.blocks.last_mut() {
            Some(b) if !closed && b.cutting == cutting => {
                if b.feeds_mm_min.is_none() && feed != b.feed_mm_min {
                    b.feeds_mm_min = Some(vec![b.feed_mm_min; b.poses.len()]);
                }
                if let Some(feeds) = &mut b.feeds_mm_min {
                    feeds.push(feed);
                }
                b.poses.push(pose);
                if let (Some(all), Some(q)) = (&mut b.joints, joints) {
                    all.push(q);
                }
                b.lines.get_or_insert_with(Vec::new).push(line);
            }
            last => {
                if let Some(b) = last {
                    b.stop.get_or_insert(StopCause::MotionKind);
                }
                self.blocks.push(ToolpathBlock {
                    cutting,
                    feed_mm_min: feed,
                    poses: vec![pose],
                    joints: joints.map(|q| vec![q]),
                    dwell_s: 0.0,
                    feeds_mm_min: None,
                    lines: Some(vec![line]),
                    stop: None,
                })
            }
        }
    }

    /// A rest of `seconds` after the last move (a dwell, a stop, an exact stop with 0 s) for
    /// `cause`; the next move starts a new block. `false` when no move came yet: the machine
    /// rests at the start anyway.
    pub fn rest(&mut self, cause: StopCause, seconds: f64) -> bool {
        match self.blocks.last_mut() {
            Some(b) => {
                b.dwell_s += seconds;
                // A dwell after a stop keeps the stop's cause, the more telling one.
                b.stop.get_or_insert(cause);
                self.closed = true;
                true
            }
            None => false,
        }
    }

    /// A dwell of `seconds` after the last move ([`Blocks::rest`] for a dwell).
    pub fn dwell(&mut self, seconds: f64) -> bool {
        self.rest(StopCause::Dwell, seconds)
    }

    /// The last pose pushed, if any.
    pub fn last_pose(&self) -> Option<&[f64; 6]> {
        self.blocks.last().and_then(|b| b.poses.last())
    }

    /// The tool path, through its points exactly (the job gives the tolerance, from what the
    /// program states in [`Notes::tolerance_mm`]).
    pub fn finish(mut self) -> Toolpath {
        if let Some(last) = self.blocks.last_mut() {
            if last.stop == Some(StopCause::MotionKind) {
                last.stop = None;
            }
        }
        Toolpath::new(self.blocks)
    }

    /// How a writer programs the moves of `block`: rapid if it does not cut (then its feed must
    /// be the rapid feed), else at its feed. Two neighbouring blocks of the same kind without a
    /// rest between them would be read back as one block, so they are refused.
    pub fn kind(toolpath: &Toolpath, b: usize, profile: &MachineProfile) -> Result<Motion, String> {
        let block = &toolpath.blocks[b];
        let motion = if block.cutting {
            Motion::Feed(block.feed_mm_min)
        } else if block.feed_mm_min == profile.rapid_feed_mm_min() && block.feeds_mm_min.is_none() {
            Motion::Rapid
        } else {
            return Err(format!(
                "block {b} does not cut at {} mm/min; a program can only express non-cutting \
                 moves as rapids ({} mm/min)",
                block.feed_mm_min,
                profile.rapid_feed_mm_min()
            ));
        };
        if b > 0 {
            let prev = &toolpath.blocks[b - 1];
            if prev.dwell_s == 0.0 && prev.cutting == block.cutting {
                return Err(format!(
                    "blocks {} and {b} are both {} without a rest between them; a program \
                     cannot keep them apart (a CNC blends them)",
                    b - 1,
                    if block.cutting {
                        "feed moves"
                    } else {
                        "rapids"
                    }
                ));
            }
        }
        Ok(motion)
    }

    /// The poses a writer programs for `block`: all of them but a first one that repeats the
    /// previous block's last pose (the machine is already there).
    pub fn poses_to_write(toolpath: &Toolpath, b: usize) -> &[[f64; 6]] {
        let poses = &toolpath.blocks[b].poses;
        let repeats = b > 0 && toolpath.blocks[b - 1].poses.last() == poses.first();
        &poses[usize::from(repeats)..]
    }
}

/// One word of a statement with its byte offset in the statement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Word<'a> {
    pub text: &'a str,
    pub at: usize,
}

/// Parses a decimal number as CNCs and CAM systems write it (`1`, `-.5`, `+2.`, `1.5E-3`).
pub(crate) fn number(text: &str) -> Option<f64> {
    let t = text.trim();
    let ok = !t.is_empty()
        && t.chars()
            .all(|c| c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E'))
        && t.chars().any(|c| c.is_ascii_digit());
    let v: f64 = if ok { t.parse().ok()? } else { return None };
    v.is_finite().then_some(v)
}
