//! The G-code statement: one line's words by letter, each value read once, and its G and M
//! codes with their entries of [`G_CODES`] and [`M_CODES`]: the dialect's tables. A G code's
//! [`G`] is its modal group with the value it sets; a new code is one table entry and, for a
//! new kind, one arm of the modal state's `apply_g` or `apply_m`.

use super::lexer::value_text;
use crate::program::{number, Notes, ProgramError, Word};

const MM_PER_INCH: f64 = 25.4;

/// The modal motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Mode {
    Rapid,
    Linear,
    /// `G2` (clockwise) or `G3`.
    Arc {
        clockwise: bool,
    },
}

/// How `F` is read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum FeedMode {
    /// `G94`: mm/min (inch/min after `G20`).
    PerMinute,
    /// `G93`: the inverse of each move's duration, 1/min; `F` on every feed move.
    InverseTime,
    /// `G95`: mm (inch) per spindle revolution.
    PerRevolution,
}

/// Tool-tip control (TCP, RTCP, TCPM).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Tcp {
    /// `G43.4`: the rotary words give the tool axis.
    RotaryWords,
    /// `G43.5`: `I J K` give the tool axis.
    Vector,
}

/// What a G code does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum G {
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
pub(super) enum Note {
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
pub(super) enum M {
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

/// A G or M code's number as a table key: `01` → `1`, `0` → `0`, `.5` → `0.5`.
fn code_of(text: &str) -> String {
    let code = text.trim_start_matches('0');
    if code.is_empty() || code.starts_with('.') {
        format!("0{code}")
    } else {
        code.to_owned()
    }
}

/// A G or M word of a line: the word, its name as the notes list it (`G1`, `M30`) and what its
/// table says it does; `None` when the table does not know it, which the modal state refuses
/// in the order of the line's words.
pub(super) struct Code<'a, T> {
    pub(super) word: Word<'a>,
    pub(super) name: String,
    pub(super) entry: Option<T>,
}

/// A G word with its entry of [`G_CODES`].
fn g_code<'a>(word: Word<'a>, text: &str) -> Code<'a, (G, Note)> {
    let code = code_of(text);
    let entry = G_CODES
        .iter()
        .find(|(c, _, _)| *c == code.as_str())
        .map(|&(_, g, note)| (g, note));
    Code {
        word,
        name: format!("G{code}"),
        entry,
    }
}

/// An M word with its entry of [`M_CODES`].
fn m_code<'a>(word: Word<'a>, text: &str) -> Code<'a, M> {
    let code = code_of(text);
    let entry = M_CODES
        .iter()
        .find(|(c, _)| *c == code.as_str())
        .map(|&(_, m)| m);
    Code {
        word,
        name: format!("M{code}"),
        entry,
    }
}

/// One line as a statement: its words by letter, each value read once.
pub(super) struct Line<'a> {
    pub(super) n: usize,
    text: &'a str,
    pub(super) first: Word<'a>,
    pub(super) g: Vec<Code<'a, (G, Note)>>,
    pub(super) m: Vec<Code<'a, M>>,
    /// `X Y Z A C` as written (program units, degrees), with the word.
    pub(super) axes: [Option<(f64, Word<'a>)>; 5],
    pub(super) ijk: [Option<(f64, Word<'a>)>; 3],
    pub(super) r: Option<(f64, Word<'a>)>,
    pub(super) p: Option<(f64, Word<'a>)>,
    pub(super) f: Option<(f64, Word<'a>)>,
    pub(super) s: Option<f64>,
    pub(super) t: Option<(f64, Word<'a>)>,
}

impl<'a> Line<'a> {
    pub(super) fn error(&self, w: &Word, message: &str) -> ProgramError {
        let col = self.text[..w.at].chars().count() + 1;
        ProgramError::new(self.n, col, w.text, message)
    }

    /// The statement of a line's words.
    pub(super) fn parse(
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
            line.word(i, w, notes)?;
        }
        Ok(line)
    }

    /// Reads the `i`-th word of the line into its slot.
    fn word(&mut self, i: usize, w: &Word<'a>, notes: &mut Notes) -> Result<(), ProgramError> {
        let letter = w.text.as_bytes()[0].to_ascii_uppercase();
        let text = value_text(w);
        let value =
            number(text).ok_or_else(|| self.error(w, "expected a number after the letter"))?;
        let once = |slot: &mut Option<(f64, Word<'a>)>, what: &str| {
            if slot.is_some() {
                return Err(self.error(w, what));
            }
            *slot = Some((value, *w));
            Ok(())
        };
        match letter {
            b'N' if i == 0 => notes.ignored("N"),
            b'O' if i == 0 => notes.ignored("O (program number)"),
            b'G' => self.g.push(g_code(*w, text)),
            b'M' => self.m.push(m_code(*w, text)),
            b'S' => {
                self.s = Some(value);
                notes.ignored("S");
            }
            b'T' => {
                let mut t = self.t;
                once(&mut t, "T given twice on one line")?;
                self.t = t;
            }
            b'H' | b'D' => notes.ignored(&(letter as char).to_string()),
            b'P' => {
                let mut p = self.p;
                once(&mut p, "P given twice on one line")?;
                self.p = p;
            }
            b'F' => {
                if value <= 0.0 {
                    return Err(self.error(w, "the feed must be positive"));
                }
                self.f = Some((value, *w));
            }
            b'R' => self.r = Some((value, *w)),
            b'I' | b'J' | b'K' => {
                let mut slot = self.ijk[usize::from(letter - b'I')];
                once(&mut slot, "I, J or K given twice on one line")?;
                self.ijk[usize::from(letter - b'I')] = slot;
            }
            b'X' | b'Y' | b'Z' | b'A' | b'C' => {
                let axis = b"XYZAC".iter().position(|&l| l == letter).expect("matched");
                let mut slot = self.axes[axis];
                once(&mut slot, "axis given twice on one line")?;
                self.axes[axis] = slot;
            }
            _ => return Err(self.error(w, "unsupported word")),
        }
        Ok(())
    }

    pub(super) fn first_axis(&self) -> Option<Word<'a>> {
        self.axes.iter().flatten().next().map(|(_, w)| *w)
    }
}
