//! APT / CL data as CAM post-processors write it (ISO 3592 / CAM-I CL words; the dialects of
//! NX CL prints, CATIA, Fusion/CAMplete and commercial APT posts).
//!
//! Every statement falls in one of three kinds (docs/reference.md, "Programs"):
//!
//! | kind | statements |
//! |---|---|
//! | motion | `GOTO/x,y,z[,i,j,k]`, `FROM/`, `RAPID`, `FEDRAT/f[,MMPM\|IPM\|MMPR\|IPR]`, `MULTAX[/ON\|OFF]` |
//! | applied | `UNITS/MM\|INCHES`; `CIRCLE/xc,yc,zc,i,j,k,r[,…]` + its end `GOTO` (chords within `INTOL`/`OUTTOL`/`TOLER`, else 1e-4 mm); `INTOL`/`OUTTOL`/`TOLER` (also the path tolerance, the larger of the two); `MCS/` (4 rows of 3: X, Y, Z axes and origin), NX `MSYS/` (origin, X, Y axes), `TRACUT/` (3 rows of 4) and `/NOMORE`; `DELAY/t` or `DELAY/REV,n` (a dwell); `STOP` (a rest of [`STOP_REST_S`]), `OPSTOP` and `END` (rests); `FINI` (the end); `CUTTER/`, NX `TLDATA/MILL,…` (the tool); `LOADTL/n` (the job's one tool) |
//! | accepted, listed | `PARTNO` `PPRINT` `REMARK` `INSERT` (text), `MODE` `CSI_*` `SEQNO` `TLAXIS` `SPINDL` `COOLNT` `LOAD` `SELCTL` `MACHIN` `TOOL PATH` `TOOLNO` `PAINT` `END-OF-PATH` `CLRSRF` `CLEARP` `DISPLY`, `CUTCOM/OFF`, `CYCLE/OFF`, `$$` comments |
//! | refused | `CUTCOM/LEFT\|RIGHT\|…`, `CYCLE/…`, `RETRCT`, `GOHOME`, `ROTABL`, `ROTHED`, `ROTATE`, `PREFUN`, `AUXFUN`, every other word |
//!
//! Lexical forms: major words in any case, spaces around `/` and `,`, `$$` comments at a line's
//! end, `$` continuing a statement on the next line wherever it stands (the rest of the line is
//! ignored), CRLF line ends and a byte-order mark.

use super::arc::{
    Arc, DEFAULT_TOLERANCE_MM, MIN_TOLERANCE_MM, RADIUS_MISMATCH_MM, RADIUS_MISMATCH_RELATIVE,
};
use super::frame::Frame;
use super::{number, Blocks, Motion, Notes, Program, ProgramError, Word, STOP_REST_S};
use crate::plan::{StopCause, Toolpath, MAX_DWELL_S};
use crate::profile::MachineProfile;
use crate::tool::Tool;
use nalgebra::Vector3;

const MM_PER_INCH: f64 = 25.4;

/// Text statements: the rest of the line is free text.
const TEXT_WORDS: &[&str] = &["PARTNO", "PPRINT", "REMARK", "INSERT"];

/// Statements without effect on the path, accepted and listed in [`Notes::ignored`].
const IGNORED_WORDS: &[&str] = &[
    "MODE",
    "SEQNO",
    "TLAXIS",
    "SPINDL",
    "COOLNT",
    "LOAD",
    "SELCTL",
    "MACHIN",
    "TOOL PATH",
    "TOOLNO",
    "PAINT",
    "END-OF-PATH",
    "CLRSRF",
    "CLEARP",
    "DISPLY",
];

/// Statements that change the path in a way this reader does not model, with the reason.
const REFUSED_WORDS: &[(&str, &str)] = &[
    (
        "RETRCT",
        "a retract to the clearance plane is a motion the controller makes up",
    ),
    (
        "GOHOME",
        "a return to the home position is a motion the controller makes up",
    ),
    (
        "ROTABL",
        "rotary table commands are not modelled: post the move as GOTO/ with a tool axis",
    ),
    (
        "ROTHED",
        "rotary head commands are not modelled: post the move as GOTO/ with a tool axis",
    ),
    (
        "ROTATE",
        "rotary commands are not modelled: post the move as GOTO/ with a tool axis",
    ),
    (
        "PREFUN",
        "preparatory functions are machine-specific and not modelled",
    ),
    (
        "AUXFUN",
        "auxiliary functions are machine-specific and not modelled",
    ),
];

/// A statement joined from its lines, with the line and column of every character.
struct Statement {
    text: String,
    places: Vec<(usize, usize)>,
}

impl Statement {
    /// Line and column of the character at byte `at`.
    fn place(&self, at: usize) -> (usize, usize) {
        let i = self.text[..at.min(self.text.len())].chars().count();
        self.places
            .get(i)
            .or(self.places.last())
            .copied()
            .unwrap_or((1, 1))
    }

    fn error(&self, at: usize, word: &str, message: impl Into<String>) -> ProgramError {
        let (line, column) = self.place(at);
        ProgramError::new(line, column, word.trim(), message)
    }
}

/// Splits the text into statements: `$$` comments removed (and counted), `$` continuations
/// joined.
fn statements(text: &str, notes: &mut Notes) -> Vec<Statement> {
    let mut out = Vec::new();
    let mut current: Option<Statement> = None;
    for (n, raw) in text.lines().enumerate() {
        // `$$` ends the line as a comment; a single `$` continues the statement on the next
        // line and ends this one. A text statement's line is text to its end, `$` included.
        let starts_text = current.is_none() && {
            let t = raw.trim_start();
            let word = t
                .split(|c: char| !c.is_ascii_alphanumeric())
                .next()
                .unwrap_or("");
            TEXT_WORDS.iter().any(|w| w.eq_ignore_ascii_case(word))
        };
        let (body, continues) = match raw.find('$') {
            _ if starts_text => (raw, false),
            Some(at) if raw[at + 1..].starts_with('$') => {
                notes.ignored("$$");
                (&raw[..at], false)
            }
            Some(at) => (&raw[..at], true),
            None => (raw, false),
        };
        let st = current.get_or_insert_with(|| Statement {
            text: String::new(),
            places: Vec::new(),
        });
        for (col, ch) in body.trim_end().chars().enumerate() {
            st.text.push(ch);
            st.places.push((n + 1, col + 1));
        }
        if !continues {
            let st = current.take().expect("just inserted");
            if !st.text.trim().is_empty() {
                out.push(st);
            }
        }
    }
    if let Some(st) = current.filter(|s| !s.text.trim().is_empty()) {
        out.push(st);
    }
    out
}

/// The comma-separated arguments after the `/`, each with its byte offset in the statement.
fn arguments(st: &Statement, slash: usize) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut at = slash + 1;
    for part in st.text[slash + 1..].split(',') {
        let lead = part.len() - part.trim_start().len();
        out.push((at + lead, part.trim()));
        at += part.len() + 1;
    }
    out
}

/// The major word of a statement (upper case, inner spaces as one), where it starts, its text
/// as written, and the offset of its `/` if it has arguments.
struct Major<'a> {
    name: String,
    word: Word<'a>,
    slash: Option<usize>,
}

fn major(st: &Statement) -> Result<Major<'_>, ProgramError> {
    let lead = st.text.len() - st.text.trim_start().len();
    let body = &st.text[lead..];
    let is_word = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
    let first_end = body.find(|c: char| !is_word(c)).unwrap_or(body.len());
    let first = body[..first_end].to_ascii_uppercase();
    if first.is_empty() {
        return Err(st.error(lead, body, "a statement needs a major word"));
    }
    if TEXT_WORDS.contains(&first.as_str()) {
        let word = Word {
            text: &body[..first_end],
            at: lead,
        };
        return Ok(Major {
            name: first,
            word,
            slash: None,
        });
    }
    let slash = body.find('/');
    let head = &body[..slash.unwrap_or(body.len())];
    if head.contains(|c: char| !(is_word(c) || c == ' ' || c == '\t')) {
        let rest = &body[first_end..];
        let at = lead + first_end + (rest.len() - rest.trim_start().len());
        return Err(st.error(
            at,
            st.text[at..].trim_end(),
            "expected `/` after the major word",
        ));
    }
    let head = head.trim_end();
    let name = head
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .to_ascii_uppercase();
    Ok(Major {
        name,
        word: Word {
            text: head,
            at: lead,
        },
        slash: slash.map(|s| lead + s),
    })
}

/// How the feed of the following moves is programmed.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Feed {
    /// mm/min.
    PerMinute(f64),
    /// mm per spindle revolution.
    PerRevolution(f64),
}

/// An arc announced by `CIRCLE/`, waiting for the `GOTO` of its end, in the workpiece frame.
#[derive(Clone, Copy, Debug)]
struct PendingArc {
    centre: Vector3<f64>,
    axis: Vector3<f64>,
    /// The radius as written, mm.
    radius: f64,
    /// Where the `CIRCLE` statement stands (line, column) and its word, for errors.
    at: (usize, usize),
}

/// The state of the reader between statements.
struct Reader {
    scale: f64,
    multax: Option<bool>,
    feed: Option<Feed>,
    /// Spindle speed, rev/min, when known (`SPINDL/RPM,n`).
    rpm: Option<f64>,
    /// The last speed given, for `SPINDL/ON` after `SPINDL/OFF`.
    last_rpm: Option<f64>,
    rapid_next: bool,
    /// Tool axis of the last move, in the program's frame.
    axis: [f64; 3],
    tool: Option<Tool>,
    /// The tool of `CUTTER/`, which wins over `TLDATA/`.
    cutter_given: bool,
    blocks: Blocks,
    moves: usize,
    /// `MCS/` or `MSYS/`, and `TRACUT/`: poses go through `mcs ∘ tracut`.
    mcs: Frame,
    tracut: Frame,
    intol: f64,
    outtol: f64,
    arc: Option<PendingArc>,
    notes: Notes,
}

/// Parses APT / CL text.
pub fn parse(text: &str, profile: &MachineProfile) -> Result<Program, ProgramError> {
    let mut r = Reader {
        scale: 1.0,
        multax: None,
        feed: None,
        rpm: None,
        last_rpm: None,
        rapid_next: false,
        axis: [0.0, 0.0, 1.0],
        tool: None,
        cutter_given: false,
        blocks: Blocks::new(profile),
        moves: 0,
        mcs: Frame::IDENTITY,
        tracut: Frame::IDENTITY,
        intol: 0.0,
        outtol: 0.0,
        arc: None,
        notes: Notes::default(),
    };
    let mut ended: Option<usize> = None;
    for st in statements(text, &mut r.notes) {
        let Major {
            name: major,
            word,
            slash,
        } = major(&st)?;
        if let Some(line) = ended {
            return Err(st.error(
                word.at,
                word.text,
                format!("statement after the end of the program (line {line})"),
            ));
        }
        let args = || slash.map_or_else(Vec::new, |s| arguments(&st, s));
        let first_arg = || {
            args()
                .first()
                .map(|(_, w)| w.to_ascii_uppercase())
                .unwrap_or_default()
        };
        match major.as_str() {
            m if TEXT_WORDS.contains(&m) || IGNORED_WORDS.contains(&m) => {
                if m == "SPINDL" {
                    r.spindle(&args());
                }
                r.notes.ignored(m);
            }
            m if m.starts_with("CSI_") => r.notes.ignored(m),
            "END" | "FINI" => {
                if let Some(arc) = r.arc {
                    return Err(arc_without_end(arc));
                }
                if major == "FINI" {
                    ended = Some(st.place(word.at).0);
                } else if r.blocks.rest(StopCause::End, 0.0) {
                    // `END` stops the machine at the end of a section; `FINI` ends the program.
                    r.notes.applied("END");
                } else {
                    r.notes.ignored("END (before the first move)");
                }
            }
            "OPSTOP" => {
                if r.blocks.rest(StopCause::OptionalStop, 0.0) {
                    r.notes.applied("OPSTOP");
                } else {
                    r.notes.ignored("OPSTOP (before the first move)");
                }
            }
            "LOADTL" => {
                let a = args();
                let tool = match a.first().and_then(|(_, w)| number(w)) {
                    Some(n) if n >= 0.0 && n.fract() == 0.0 && n <= u32::MAX as f64 => n as u32,
                    _ => {
                        return Err(st.error(
                            word.at,
                            word.text,
                            "LOADTL takes the tool number first",
                        ))
                    }
                };
                match r.notes.tool_number {
                    Some(loaded) if loaded != tool => {
                        return Err(st.error(
                            word.at,
                            word.text,
                            format!(
                                "a change from tool {loaded} to tool {tool}: a job optimises one \
                                 tool's path; split the program at its tool changes"
                            ),
                        ))
                    }
                    _ => r.notes.tool_number = Some(tool),
                }
                r.notes.ignored("LOADTL");
            }
            "CUTCOM" if first_arg() == "OFF" => r.notes.ignored("CUTCOM/OFF"),
            "CUTCOM" => {
                return Err(st.error(
                    word.at,
                    word.text,
                    "cutter compensation moves the path by the controller's radius offsets, \
                     which is not modelled: post the tool centre path (CUTCOM/OFF)",
                ))
            }
            "CYCLE" if first_arg() == "OFF" => r.notes.ignored("CYCLE/OFF"),
            "CYCLE" => {
                return Err(st.error(
                    word.at,
                    word.text,
                    "canned cycles are not modelled: post the cycle as GOTO/ moves",
                ))
            }
            "RAPID" => {
                no_arguments(&st, &word, slash)?;
                r.rapid_next = true;
            }
            "MULTAX" => {
                let a = args();
                r.multax = Some(match a.as_slice() {
                    [] => true,
                    [(_, w)] if w.eq_ignore_ascii_case("ON") => true,
                    [(_, w)] if w.eq_ignore_ascii_case("OFF") => false,
                    [(at, w), ..] => {
                        return Err(st.error(*at, w, "MULTAX takes ON or OFF"));
                    }
                });
            }
            "UNITS" => {
                match args().as_slice() {
                    [(_, w)] if w.eq_ignore_ascii_case("MM") => r.scale = 1.0,
                    [(_, w)] if w.eq_ignore_ascii_case("INCHES") => r.scale = MM_PER_INCH,
                    [(at, w), ..] => return Err(st.error(*at, w, "UNITS takes MM or INCHES")),
                    [] => return Err(st.error(word.at, word.text, "UNITS needs MM or INCHES")),
                }
                r.notes.applied("UNITS");
            }
            "FEDRAT" => {
                let f = feed(&st, &word, &args(), r.scale)?;
                if let Feed::PerRevolution(_) = f {
                    r.notes.applied("FEDRAT/per revolution");
                }
                r.feed = Some(f);
            }
            "CUTTER" => {
                r.tool = Some(cutter(&st, &word, &args(), r.scale)?);
                r.cutter_given = true;
            }
            "TLDATA" => {
                let tool = tool_data(&st, &word, &args(), r.scale)?;
                if !r.cutter_given {
                    r.tool = Some(tool);
                }
                r.notes.applied("TLDATA");
            }
            "INTOL" | "OUTTOL" | "TOLER" => {
                let v = numbers(&st, &args())?;
                let [t] = v.as_slice() else {
                    return Err(st.error(word.at, word.text, "takes one tolerance value"));
                };
                if t.is_nan() || *t < 0.0 {
                    return Err(st.error(word.at, word.text, "a tolerance must not be negative"));
                }
                let t = t * r.scale;
                match major.as_str() {
                    "INTOL" => r.intol = t,
                    "OUTTOL" => r.outtol = t,
                    _ => (r.intol, r.outtol) = (t, t),
                }
                // The band the CAM system kept the points in: the path may lie as far from them.
                let band = r.intol.max(r.outtol);
                r.notes.tolerance_mm = (band > 0.0).then_some(band);
                r.notes.applied(&major);
            }
            "MCS" | "MSYS" | "TRACUT" => {
                let a = args();
                let frame = if matches!(first_arg().as_str(), "NOMORE" | "OFF") && a.len() == 1 {
                    Frame::IDENTITY
                } else {
                    r.frame(&st, &word, &major, &a)?
                };
                if major == "TRACUT" {
                    r.tracut = frame;
                } else {
                    r.mcs = frame;
                }
                r.notes.applied(&major);
            }
            "CIRCLE" => {
                if let Some(arc) = r.arc {
                    return Err(arc_without_end(arc));
                }
                let v = numbers(&st, &args())?;
                if !(7..=11).contains(&v.len()) {
                    return Err(st.error(
                        word.at,
                        word.text,
                        format!(
                            "takes the centre, the axis and the radius (7 values, then at most \
                             4 more), got {}",
                            v.len()
                        ),
                    ));
                }
                let frame = r.mcs.after(&r.tracut);
                let centre = frame.point(Vector3::new(v[0], v[1], v[2]) * r.scale);
                let axis = frame.rotation * Vector3::new(v[3], v[4], v[5]);
                if axis.norm() < 1e-9 || v[6].is_nan() || v[6] <= 0.0 {
                    return Err(st.error(
                        word.at,
                        word.text,
                        "the axis (i, j, k) must not be zero and the radius must be positive",
                    ));
                }
                r.arc = Some(PendingArc {
                    centre,
                    axis: axis.normalize(),
                    radius: v[6] * r.scale,
                    at: st.place(word.at),
                });
                r.notes.applied("CIRCLE");
            }
            "DELAY" => {
                let seconds = r.delay(&st, &word, &args())?;
                if r.blocks.dwell(seconds) {
                    r.notes.applied("DELAY");
                } else {
                    r.notes.ignored("DELAY (before the first move)");
                }
            }
            "STOP" => {
                if r.blocks.rest(StopCause::ProgramStop, STOP_REST_S) {
                    r.notes.applied("STOP");
                } else {
                    r.notes.ignored("STOP (before the first move)");
                }
            }
            "GOTO" | "FROM" => {
                let values = numbers(&st, &args())?;
                let raw = r.pose(&st, &word, &values)?;
                let pose = r.mcs.after(&r.tracut).pose(&raw);
                let rapid = std::mem::take(&mut r.rapid_next);
                let motion = if major == "FROM" {
                    if r.moves > 0 {
                        return Err(st.error(
                            word.at,
                            word.text,
                            "FROM gives the start position and must come before every GOTO",
                        ));
                    }
                    if let Some(arc) = r.arc {
                        return Err(arc_without_end(arc));
                    }
                    Motion::Rapid
                } else if rapid {
                    if r.arc.is_some() {
                        return Err(st.error(word.at, word.text, "an arc cannot be a rapid move"));
                    }
                    Motion::Rapid
                } else {
                    Motion::Feed(r.feed_mm_min(&st, &word)?)
                };
                match r.arc.take() {
                    Some(arc) => r.push_arc(&st, &word, arc, motion, pose)?,
                    None => r.blocks.push(motion, pose, None, st.place(word.at).0),
                }
                r.moves += 1;
            }
            m => {
                if let Some((_, why)) = REFUSED_WORDS.iter().find(|(w, _)| *w == m) {
                    return Err(st.error(word.at, word.text, *why));
                }
                return Err(st.error(
                    word.at,
                    word.text,
                    "unsupported statement (docs/reference.md, \"Programs\", lists the APT words OGA \
                     applies, accepts and refuses)",
                ));
            }
        }
    }
    if let Some(arc) = r.arc {
        return Err(arc_without_end(arc));
    }
    Ok(Program {
        toolpath: r.blocks.finish(),
        tool: r.tool,
        notes: r.notes,
    })
}

fn arc_without_end(arc: PendingArc) -> ProgramError {
    ProgramError::new(
        arc.at.0,
        arc.at.1,
        "CIRCLE",
        "a CIRCLE/ needs the GOTO/ of its end point next",
    )
}

impl Reader {
    /// The pose of a `GOTO`/`FROM` with 3 or 6 values.
    fn pose(&mut self, st: &Statement, word: &Word, v: &[f64]) -> Result<[f64; 6], ProgramError> {
        let s = self.scale;
        match v.len() {
            3 => {}
            6 => {
                if self.multax == Some(false) {
                    return Err(st.error(
                        word.at,
                        word.text,
                        "a tool axis (6 values) needs MULTAX; MULTAX/OFF is in effect",
                    ));
                }
                let norm = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5]).sqrt();
                if norm < 1e-9 {
                    return Err(st.error(
                        word.at,
                        word.text,
                        "the tool axis (i, j, k) must not be zero",
                    ));
                }
                self.axis = [v[3], v[4], v[5]];
            }
            n => {
                return Err(st.error(
                    word.at,
                    word.text,
                    format!("takes 3 values (x, y, z) or 6 (x, y, z, i, j, k), got {n}"),
                ))
            }
        }
        let [i, j, k] = self.axis;
        Ok([v[0] * s, v[1] * s, v[2] * s, i, j, k])
    }

    /// `SPINDL/RPM,n`, `SPINDL/n[,RPM]`, `/OFF`, `/ON`; a surface speed (`SFM`, `SMM`) leaves the
    /// speed unknown. Only feeds per revolution use it.
    fn spindle(&mut self, args: &[(usize, &str)]) {
        let words: Vec<String> = args.iter().map(|(_, w)| w.to_ascii_uppercase()).collect();
        if words.iter().any(|w| w == "OFF") {
            self.rpm = None;
        } else if words.iter().any(|w| w == "SFM" || w == "SMM") {
            self.rpm = None;
            self.last_rpm = None;
        } else if let Some(n) = spindle_speed(&words) {
            self.rpm = Some(n);
            self.last_rpm = Some(n);
        } else if words.iter().any(|w| w == "ON") {
            self.rpm = self.last_rpm;
        }
    }

    /// The feed of a cutting move, mm/min.
    fn feed_mm_min(&self, st: &Statement, word: &Word) -> Result<f64, ProgramError> {
        match self.feed {
            None => Err(st.error(
                word.at,
                word.text,
                "a cutting GOTO needs a feed: give FEDRAT/ first (or RAPID)",
            )),
            Some(Feed::PerMinute(f)) => Ok(f),
            Some(Feed::PerRevolution(f)) => self.rpm.map(|n| f * n).ok_or_else(|| {
                st.error(
                    word.at,
                    word.text,
                    "a feed per revolution needs the spindle speed: give SPINDL/RPM,n first",
                )
            }),
        }
    }

    /// The frame of `MCS/` (12 values), `MSYS/` (9) or `TRACUT/` (12).
    fn frame(
        &self,
        st: &Statement,
        word: &Word,
        major: &str,
        args: &[(usize, &str)],
    ) -> Result<Frame, ProgramError> {
        let v = numbers(st, args)?;
        let s = self.scale;
        let frame = match (major, v.len()) {
            ("MSYS", 9) => {
                let mut a: [f64; 9] = v.try_into().expect("9 values");
                a[..3].iter_mut().for_each(|x| *x *= s);
                Frame::from_origin_and_xy(&a)
            }
            ("MCS", 12) => {
                let mut a: [f64; 12] = v.try_into().expect("12 values");
                a[9..].iter_mut().for_each(|x| *x *= s);
                Frame::from_axes_and_origin(&a)
            }
            ("TRACUT", 12) => {
                let mut a: [f64; 12] = v.try_into().expect("12 values");
                for i in [3, 7, 11] {
                    a[i] *= s;
                }
                Frame::from_rows(&a)
            }
            (_, n) => {
                let want = if major == "MSYS" { 9 } else { 12 };
                return Err(st.error(
                    word.at,
                    word.text,
                    format!("takes {want} values (or NOMORE), got {n}"),
                ));
            }
        };
        frame.map_err(|m| st.error(word.at, word.text, m))
    }

    /// `DELAY/t` (s) or `DELAY/REV,n` (spindle revolutions): the dwell, s.
    fn delay(
        &self,
        st: &Statement,
        word: &Word,
        args: &[(usize, &str)],
    ) -> Result<f64, ProgramError> {
        let seconds = match args {
            [(at, w)] => number(w).ok_or_else(|| st.error(*at, w, "expected the dwell in s"))?,
            [(at, unit), (vat, v)] if unit.eq_ignore_ascii_case("REV") => {
                let n = number(v).ok_or_else(|| st.error(*vat, v, "expected a number"))?;
                let rpm = self.rpm.ok_or_else(|| {
                    st.error(*at, unit, "a dwell in revolutions needs the spindle speed")
                })?;
                60.0 * n / rpm
            }
            _ => {
                return Err(st.error(
                    word.at,
                    word.text,
                    "takes the dwell in s, or REV and a number of revolutions",
                ))
            }
        };
        if !(seconds > 0.0 && seconds <= MAX_DWELL_S) {
            return Err(st.error(
                word.at,
                word.text,
                format!("a dwell lasts more than 0 and at most {MAX_DWELL_S} s"),
            ));
        }
        Ok(seconds)
    }

    /// The chords of the arc from the last pose to `end`, the tool axis interpolated along it.
    fn push_arc(
        &mut self,
        st: &Statement,
        word: &Word,
        arc: PendingArc,
        motion: Motion,
        end: [f64; 6],
    ) -> Result<(), ProgramError> {
        let start = *self.blocks.last_pose().ok_or_else(|| {
            st.error(
                word.at,
                word.text,
                "an arc needs a start: a move before CIRCLE/",
            )
        })?;
        let v = |p: &[f64; 6], o: usize| Vector3::new(p[o], p[o + 1], p[o + 2]);
        let given = [self.intol, self.outtol]
            .into_iter()
            .filter(|t| *t > 0.0)
            .fold(f64::INFINITY, f64::min);
        let tolerance = if given.is_finite() {
            given.max(MIN_TOLERANCE_MM)
        } else {
            DEFAULT_TOLERANCE_MM
        };
        let circle = Arc {
            start: v(&start, 0),
            end: v(&end, 0),
            centre: arc.centre,
            axis: arc.axis,
            clockwise: false,
        };
        let mismatch = (circle.radius() - arc.radius).abs();
        if mismatch > RADIUS_MISMATCH_MM && mismatch > RADIUS_MISMATCH_RELATIVE * arc.radius {
            return Err(ProgramError::new(
                arc.at.0,
                arc.at.1,
                "CIRCLE",
                format!(
                    "the radius {} mm differs from the distance {:.6} mm of the start to the axis",
                    arc.radius,
                    circle.radius()
                ),
            ));
        }
        let chords = circle.chords(tolerance).map_err(|e| {
            let line = st.place(word.at).0;
            ProgramError::new(
                arc.at.0,
                arc.at.1,
                "CIRCLE",
                format!("{e} (end: line {line})"),
            )
        })?;
        let (u0, u1) = (v(&start, 3).normalize(), v(&end, 3).normalize());
        let count = chords.len();
        for (i, p) in chords.into_iter().enumerate() {
            let pose = if i + 1 == count {
                end
            } else {
                let f = (i + 1) as f64 / count as f64;
                let u = (u0 * (1.0 - f) + u1 * f).normalize();
                [p.x, p.y, p.z, u.x, u.y, u.z]
            };
            self.blocks.push(motion, pose, None, st.place(word.at).0);
        }
        Ok(())
    }
}

/// The first positive number of a `SPINDL/` statement that is not a `MAXRPM` limit.
fn spindle_speed(words: &[String]) -> Option<f64> {
    let mut after_max = false;
    for w in words {
        let skip = std::mem::replace(&mut after_max, w == "MAXRPM");
        if let Some(n) = number(w).filter(|_| !skip) {
            return (n > 0.0).then_some(n);
        }
    }
    None
}

fn no_arguments(st: &Statement, word: &Word, slash: Option<usize>) -> Result<(), ProgramError> {
    match slash {
        Some(at) => Err(st.error(at, word.text, "takes no arguments")),
        None => Ok(()),
    }
}

/// Every argument as a number.
fn numbers(st: &Statement, args: &[(usize, &str)]) -> Result<Vec<f64>, ProgramError> {
    args.iter()
        .map(|&(at, w)| number(w).ok_or_else(|| st.error(at, w, "expected a finite number")))
        .collect()
}

/// `FEDRAT/f`, `FEDRAT/f,MMPM`, `FEDRAT/MMPM,f` (and `IPM`, and per revolution `MMPR`, `IPR`).
fn feed(
    st: &Statement,
    word: &Word,
    args: &[(usize, &str)],
    scale: f64,
) -> Result<Feed, ProgramError> {
    let mut value = None;
    let mut unit = scale;
    let mut per_revolution = false;
    for &(at, w) in args {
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
    let (at, w, v) =
        value.ok_or_else(|| st.error(word.at, word.text, "FEDRAT needs a feed value"))?;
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
fn tool_data(
    st: &Statement,
    word: &Word,
    args: &[(usize, &str)],
    scale: f64,
) -> Result<Tool, ProgramError> {
    match args.split_first() {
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
            cutter(st, word, &rest[..2], scale)
        }
        _ => Err(st.error(
            word.at,
            word.text,
            "takes MILL, the diameter and the corner radius (other tool kinds are not modelled)",
        )),
    }
}

/// `CUTTER/d`, `CUTTER/d,r` or `CUTTER/d,r,e,f,a,b,h` with `e = f = a = b = 0`: a toric tool
/// with torus radius `d/2 − r` and tube radius `r`.
fn cutter(
    st: &Statement,
    word: &Word,
    args: &[(usize, &str)],
    scale: f64,
) -> Result<Tool, ProgramError> {
    let v = numbers(st, args)?;
    if !matches!(v.len(), 1 | 2 | 7) {
        return Err(st.error(
            word.at,
            word.text,
            format!("takes 1 (d), 2 (d, r) or 7 values, got {}", v.len()),
        ));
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

/// Writes a tool path as CL data that [`parse`] reads back to the same tool path.
pub fn write(
    toolpath: &Toolpath,
    tool: Option<&Tool>,
    profile: &MachineProfile,
) -> Result<String, String> {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "$$ CL data written by OGA: tool tip x,y,z in mm, unit tool axis i,j,k"
    );
    let _ = writeln!(out, "UNITS/MM");
    let _ = writeln!(out, "MULTAX");
    if let Some(t) = tool {
        let r = t.tube_radius_mm;
        let _ = writeln!(out, "CUTTER/{},{}", 2.0 * (t.torus_radius_mm + r), r);
    }
    if let Some(t) = &toolpath.tolerance {
        let _ = writeln!(out, "INTOL/{}", t.position_mm);
        let _ = writeln!(out, "OUTTOL/{}", t.position_mm);
    }
    let mut feed = None;
    for b in 0..toolpath.blocks.len() {
        let motion = Blocks::kind(toolpath, b, profile)?;
        let block = &toolpath.blocks[b];
        let poses = Blocks::poses_to_write(toolpath, b);
        let first = block.poses.len() - poses.len();
        for (i, p) in poses.iter().enumerate() {
            match motion {
                Motion::Rapid => {
                    let _ = writeln!(out, "RAPID");
                }
                Motion::Feed(_) => {
                    let f = block.feed_into(first + i);
                    if feed != Some(f) {
                        let _ = writeln!(out, "FEDRAT/{f},MMPM");
                        feed = Some(f);
                    }
                }
            }
            let _ = writeln!(
                out,
                "GOTO/{},{},{},{},{},{}",
                p[0], p[1], p[2], p[3], p[4], p[5]
            );
        }
        let dwell = block.dwell_s;
        if dwell > 0.0 {
            let _ = writeln!(out, "DELAY/{dwell}");
        }
    }
    let _ = writeln!(out, "FINI");
    Ok(out)
}
