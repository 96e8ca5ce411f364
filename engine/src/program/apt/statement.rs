//! The APT statement: a record's major word with its [`Kind`] from the table [`WORDS`] and its
//! arguments, and the readers of arguments that need no reader state beyond the units (numbers,
//! feeds, tools). A new word is one entry of [`WORDS`] and, for a new [`Kind`], one arm of
//! [`Reader::apply`](super::modal::Reader::apply); docs/reference.md ("Programs") lists them.

use super::lexer::{arguments, major, Major, Record, TEXT_WORDS};
use super::MM_PER_INCH;
use crate::program::{number, ProgramError, Word};
use crate::tool::Tool;

/// What a major word does: the kind of its statement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Kind {
    /// `GOTO/x,y,z[,i,j,k]`: a move.
    Goto,
    /// `FROM/`: the start position, before every `GOTO`.
    From,
    /// `RAPID`: the next move is a rapid.
    Rapid,
    /// `FEDRAT/`: the feed of the following moves.
    Feed,
    /// `MULTAX[/ON|OFF]`.
    Multax,
    /// `UNITS/MM|INCHES`.
    Units,
    /// `CIRCLE/`: an arc to the next `GOTO`.
    Circle,
    /// `INTOL`, `OUTTOL`, `TOLER`.
    Tolerance(Band),
    /// `MCS/`, `MSYS/`, `TRACUT/`.
    Frame(FrameWord),
    /// `DELAY/`: a dwell.
    Delay,
    /// `STOP`: a rest of [`STOP_REST_S`](crate::program::STOP_REST_S).
    Stop,
    /// `OPSTOP`: a rest.
    OptionalStop,
    /// `END`: a rest at the end of a section.
    End,
    /// `FINI`: the end of the program.
    Fini,
    /// `CUTTER/`: the tool.
    Cutter,
    /// NX `TLDATA/MILL,…`: the tool unless `CUTTER/` gives it.
    ToolData,
    /// `LOADTL/n`: the job's one tool.
    LoadTool,
    /// Accepted as `WORD/OFF` (listed so), else refused for the reason.
    OffOnly(&'static str),
    /// `SPINDL/`: accepted and listed; its speed is kept for feeds per revolution.
    Spindle,
    /// Accepted without effect on the path, listed in
    /// [`Notes::ignored`](crate::program::Notes::ignored).
    Ignored,
    /// Changes the path in a way this reader does not model, for the reason.
    Refused(&'static str),
    /// Every other word.
    Unsupported,
}

/// Which tolerance a tolerance statement sets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Band {
    /// `INTOL`.
    Inner,
    /// `OUTTOL`.
    Outer,
    /// `TOLER`: both.
    Both,
}

/// Which frame a frame statement sets, and how it is written.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum FrameWord {
    /// `MCS/`: 4 rows of 3 (X, Y, Z axes and origin).
    Mcs,
    /// NX `MSYS/`: origin, X and Y axes.
    Msys,
    /// `TRACUT/`: 3 rows of 4.
    Tracut,
}

/// Every major word this reader knows besides the text words of [`TEXT_WORDS`] (accepted and
/// listed) and NX's `CSI_*` words (the same).
const WORDS: &[(&str, Kind)] = &[
    ("GOTO", Kind::Goto),
    ("FROM", Kind::From),
    ("RAPID", Kind::Rapid),
    ("FEDRAT", Kind::Feed),
    ("MULTAX", Kind::Multax),
    ("UNITS", Kind::Units),
    ("CIRCLE", Kind::Circle),
    ("INTOL", Kind::Tolerance(Band::Inner)),
    ("OUTTOL", Kind::Tolerance(Band::Outer)),
    ("TOLER", Kind::Tolerance(Band::Both)),
    ("MCS", Kind::Frame(FrameWord::Mcs)),
    ("MSYS", Kind::Frame(FrameWord::Msys)),
    ("TRACUT", Kind::Frame(FrameWord::Tracut)),
    ("DELAY", Kind::Delay),
    ("STOP", Kind::Stop),
    ("OPSTOP", Kind::OptionalStop),
    ("END", Kind::End),
    ("FINI", Kind::Fini),
    ("CUTTER", Kind::Cutter),
    ("TLDATA", Kind::ToolData),
    ("LOADTL", Kind::LoadTool),
    ("CUTCOM", Kind::OffOnly(CUTTER_COMPENSATION)),
    ("CYCLE", Kind::OffOnly(CANNED_CYCLE)),
    ("SPINDL", Kind::Spindle),
    // Statements without effect on the path.
    ("MODE", Kind::Ignored),
    ("SEQNO", Kind::Ignored),
    ("TLAXIS", Kind::Ignored),
    ("COOLNT", Kind::Ignored),
    ("LOAD", Kind::Ignored),
    ("SELCTL", Kind::Ignored),
    ("MACHIN", Kind::Ignored),
    ("TOOL PATH", Kind::Ignored),
    ("TOOLNO", Kind::Ignored),
    ("PAINT", Kind::Ignored),
    ("END-OF-PATH", Kind::Ignored),
    ("CLRSRF", Kind::Ignored),
    ("CLEARP", Kind::Ignored),
    ("DISPLY", Kind::Ignored),
    // Statements that change the path in a way this reader does not model.
    ("RETRCT", Kind::Refused(RETRACT)),
    ("GOHOME", Kind::Refused(HOME)),
    ("ROTABL", Kind::Refused(ROTARY_TABLE)),
    ("ROTHED", Kind::Refused(ROTARY_HEAD)),
    ("ROTATE", Kind::Refused(ROTARY)),
    ("PREFUN", Kind::Refused(PREPARATORY)),
    ("AUXFUN", Kind::Refused(AUXILIARY)),
];

const CUTTER_COMPENSATION: &str =
    "cutter compensation moves the path by the controller's radius offsets, which is not \
     modelled: post the tool centre path (CUTCOM/OFF)";
const CANNED_CYCLE: &str = "canned cycles are not modelled: post the cycle as GOTO/ moves";
const RETRACT: &str = "a retract to the clearance plane is a motion the controller makes up";
const HOME: &str = "a return to the home position is a motion the controller makes up";
const ROTARY_TABLE: &str =
    "rotary table commands are not modelled: post the move as GOTO/ with a tool axis";
const ROTARY_HEAD: &str =
    "rotary head commands are not modelled: post the move as GOTO/ with a tool axis";
const ROTARY: &str = "rotary commands are not modelled: post the move as GOTO/ with a tool axis";
const PREPARATORY: &str = "preparatory functions are machine-specific and not modelled";
const AUXILIARY: &str = "auxiliary functions are machine-specific and not modelled";

/// The kind of a major word: a text word's, its entry of [`WORDS`], an NX `CSI_*` word's, else
/// unsupported.
fn kind_of(name: &str) -> Kind {
    if TEXT_WORDS.contains(&name) {
        return Kind::Ignored;
    }
    match WORDS.iter().find(|(w, _)| *w == name) {
        Some(&(_, kind)) => kind,
        None if name.starts_with("CSI_") => Kind::Ignored,
        None => Kind::Unsupported,
    }
}

/// One statement: its major word, what the word does and its arguments, each with its byte
/// offset in the record.
pub(super) struct Statement<'a> {
    record: &'a Record,
    /// The major word's name: upper case, inner spaces as one.
    pub(super) name: String,
    /// The major word as written.
    pub(super) word: Word<'a>,
    /// The offset of the `/`, if the statement has arguments.
    pub(super) slash: Option<usize>,
    pub(super) args: Vec<(usize, &'a str)>,
    pub(super) kind: Kind,
}

impl<'a> Statement<'a> {
    /// The statement of a record.
    pub(super) fn parse(record: &'a Record) -> Result<Self, ProgramError> {
        let Major { name, word, slash } = major(record)?;
        let args = slash.map_or_else(Vec::new, |s| arguments(record, s));
        let kind = kind_of(&name);
        Ok(Statement {
            record,
            name,
            word,
            slash,
            args,
            kind,
        })
    }

    /// An error at byte `at` of the record, quoting `word`.
    pub(super) fn error(&self, at: usize, word: &str, message: impl Into<String>) -> ProgramError {
        self.record.error(at, word, message)
    }

    /// An error at the major word.
    pub(super) fn word_error(&self, message: impl Into<String>) -> ProgramError {
        self.record.error(self.word.at, self.word.text, message)
    }

    /// Line and column of the major word.
    pub(super) fn place(&self) -> (usize, usize) {
        self.record.place(self.word.at)
    }

    /// Line of the major word.
    pub(super) fn line(&self) -> usize {
        self.place().0
    }

    /// The first argument in upper case, empty without arguments.
    pub(super) fn first_arg(&self) -> String {
        self.args
            .first()
            .map(|(_, w)| w.to_ascii_uppercase())
            .unwrap_or_default()
    }
}

/// How the feed of the following moves is programmed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Feed {
    /// mm/min.
    PerMinute(f64),
    /// mm per spindle revolution.
    PerRevolution(f64),
}

/// The first positive number of a `SPINDL/` statement that is not a `MAXRPM` limit.
pub(super) fn spindle_speed(words: &[String]) -> Option<f64> {
    let mut after_max = false;
    for w in words {
        let skip = std::mem::replace(&mut after_max, w == "MAXRPM");
        if let Some(n) = number(w).filter(|_| !skip) {
            return (n > 0.0).then_some(n);
        }
    }
    None
}

pub(super) fn no_arguments(st: &Statement) -> Result<(), ProgramError> {
    match st.slash {
        Some(at) => Err(st.error(at, st.word.text, "takes no arguments")),
        None => Ok(()),
    }
}

/// Every argument as a number.
pub(super) fn numbers(st: &Statement, args: &[(usize, &str)]) -> Result<Vec<f64>, ProgramError> {
    args.iter()
        .map(|&(at, w)| number(w).ok_or_else(|| st.error(at, w, "expected a finite number")))
        .collect()
}

/// `FEDRAT/f`, `FEDRAT/f,MMPM`, `FEDRAT/MMPM,f` (and `IPM`, and per revolution `MMPR`, `IPR`).
pub(super) fn feed(st: &Statement, scale: f64) -> Result<Feed, ProgramError> {
    let mut value = None;
    let mut unit = scale;
    let mut per_revolution = false;
    for &(at, w) in &st.args {
        if let Some(v) = number(w) {
            if value.is_some() {
                return Err(st.error(at, w, "FEDRAT takes one feed value"));
            }
            value = Some((at, w, v));
        } else {
            (unit, per_revolution) = match w.to_ascii_uppercase().as_str() {
                "MMPM" => (1.0, false),
                "IPM" => (MM_PER_INCH, false),
                "MMPR" => (1.0, true),
                "IPR" => (MM_PER_INCH, true),
                _ => return Err(st.error(at, w, "expected a feed or MMPM, IPM, MMPR, IPR")),
            };
        }
    }
    let (at, w, v) = value.ok_or_else(|| st.word_error("FEDRAT needs a feed value"))?;
    if v <= 0.0 {
        return Err(st.error(at, w, "the feed must be positive"));
    }
    Ok(if per_revolution {
        Feed::PerRevolution(v * unit)
    } else {
        Feed::PerMinute(v * unit)
    })
}

/// NX's `TLDATA/MILL,d,r[,l[,taper[,tip]]]`: a milling tool of diameter `d` and corner radius
/// `r`, read as `CUTTER/d,r` (taper and tip angle must be 0).
pub(super) fn tool_data(st: &Statement, scale: f64) -> Result<Tool, ProgramError> {
    match st.args.split_first() {
        Some(((_, kind), rest)) if kind.eq_ignore_ascii_case("MILL") && rest.len() >= 2 => {
            let v = numbers(st, rest)?;
            if let Some(i) = (3..v.len().min(5)).find(|&i| v[i] != 0.0) {
                let (at, w) = rest[i];
                return Err(st.error(
                    at,
                    w,
                    "only tools without taper and tip angle are supported",
                ));
            }
            cutter(st, &rest[..2], scale)
        }
        _ => Err(st.word_error(
            "takes MILL, the diameter and the corner radius (other tool kinds are not modelled)",
        )),
    }
}

/// `CUTTER/d`, `CUTTER/d,r` or `CUTTER/d,r,e,f,a,b,h` with `e = f = a = b = 0`: a toric tool
/// with torus radius `d/2 − r` and tube radius `r`.
pub(super) fn cutter(
    st: &Statement,
    args: &[(usize, &str)],
    scale: f64,
) -> Result<Tool, ProgramError> {
    let v = numbers(st, args)?;
    if !matches!(v.len(), 1 | 2 | 7) {
        let message = format!("takes 1 (d), 2 (d, r) or 7 values, got {}", v.len());
        return Err(st.word_error(message));
    }
    if v.len() == 7 {
        if let Some(i) = (2..6).find(|&i| v[i] != 0.0) {
            let (at, w) = args[i];
            return Err(st.error(at, w, "only tools with e = f = a = b = 0 are supported"));
        }
    }
    let d = v[0] * scale;
    let r = v.get(1).copied().unwrap_or(0.0) * scale;
    if d <= 0.0 {
        return Err(st.error(args[0].0, args[0].1, "the diameter must be positive"));
    }
    if r < 0.0 || r > d / 2.0 {
        let (at, w) = args[1];
        return Err(st.error(at, w, "the corner radius must lie in [0, d/2]"));
    }
    Ok(Tool {
        torus_radius_mm: d / 2.0 - r,
        tube_radius_mm: r,
    })
}
