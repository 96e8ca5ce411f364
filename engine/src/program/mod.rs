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

use crate::kinematics::Joints;
use crate::plan::{Toolpath, ToolpathBlock};
use crate::profile::{FieldError, MachineProfile};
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

impl ProgramError {
    pub fn new(line: usize, column: usize, word: &str, message: impl Into<String>) -> Self {
        let mut quoted: String = word.chars().take(QUOTE_CHARS).collect();
        if word.chars().nth(QUOTE_CHARS).is_some() {
            quoted.push('…');
        }
        ProgramError {
            line,
            column,
            word: quoted,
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
/// the path, each once with its count, so that nothing a program says is silent.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Notes {
    /// Words that changed the path or its timing: arcs, frames, dwells, stops, units, feeds per
    /// revolution or inverse time, tolerances, tool data.
    pub applied: BTreeMap<String, usize>,
    /// Words accepted without effect on the path: text, modes, spindle, coolant, tool change,
    /// optional stops, comments.
    pub ignored: BTreeMap<String, usize>,
}

impl Notes {
    pub fn applied(&mut self, word: &str) {
        *self.applied.entry(word.to_owned()).or_default() += 1;
    }

    pub fn ignored(&mut self, word: &str) {
        *self.ignored.entry(word.to_owned()).or_default() += 1;
    }
}

/// A program stop (`STOP`, `M0`) waits for the operator; it is planned as a rest of this long,
/// s, enough for the drives to settle (DESIGN §12 can start an independent segment there).
pub const STOP_REST_S: f64 = 1.0;

/// Largest program accepted, bytes.
pub const MAX_PROGRAM_BYTES: usize = 64 * 1024 * 1024;

/// Parses a program of either format for `profile` (G-code needs its kinematics).
pub fn parse(
    format: ProgramFormat,
    text: &str,
    profile: &MachineProfile,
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
        ProgramFormat::Gcode => gcode::parse(text, profile)?,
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

/// Groups moves into tool-path blocks: a new block starts whenever the kind or the feed changes.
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
    /// axes when the program gives them (every move of a program gives them, or none does).
    pub fn push(&mut self, motion: Motion, pose: [f64; 6], joints: Option<Joints>) {
        let (cutting, feed) = match motion {
            Motion::Feed(f) => (true, f),
            Motion::Rapid => (false, self.rapid_feed_mm_min),
        };
        let closed = std::mem::take(&mut self.closed);
        match self.blocks.last_mut() {
            Some(b) if !closed && b.cutting == cutting && b.feed_mm_min == feed => {
                b.poses.push(pose);
                if let (Some(all), Some(q)) = (&mut b.joints, joints) {
                    all.push(q);
                }
            }
            _ => self.blocks.push(ToolpathBlock {
                cutting,
                feed_mm_min: feed,
                poses: vec![pose],
                joints: joints.map(|q| vec![q]),
                dwell_s: 0.0,
            }),
        }
    }

    /// A rest of `seconds` after the last move (a dwell or a stop); the next move starts a new
    /// block. `false` when no move came yet: the machine rests at the start anyway.
    pub fn dwell(&mut self, seconds: f64) -> bool {
        match self.blocks.last_mut() {
            Some(b) => {
                b.dwell_s += seconds;
                self.closed = true;
                true
            }
            None => false,
        }
    }

    /// The last pose pushed, if any.
    pub fn last_pose(&self) -> Option<&[f64; 6]> {
        self.blocks.last().and_then(|b| b.poses.last())
    }

    pub fn finish(self) -> Toolpath {
        Toolpath {
            blocks: self.blocks,
        }
    }

    /// How a writer programs the moves of `block`: rapid if it does not cut (then its feed must
    /// be the rapid feed), else at its feed. Two neighbouring blocks of the same kind and feed
    /// would merge when read back, so they are refused.
    pub fn kind(toolpath: &Toolpath, b: usize, profile: &MachineProfile) -> Result<Motion, String> {
        let block = &toolpath.blocks[b];
        let motion = if block.cutting {
            Motion::Feed(block.feed_mm_min)
        } else if block.feed_mm_min == profile.rapid_feed_mm_min() {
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
            let merges = prev.dwell_s == 0.0;
            if merges && prev.cutting == block.cutting && prev.feed_mm_min == block.feed_mm_min {
                return Err(format!(
                    "blocks {} and {b} have the same kind and feed; a program cannot keep them \
                     apart",
                    b - 1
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
