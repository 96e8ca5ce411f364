//! APT / CL data: the common subset CAM systems write.
//!
//! | statement | meaning |
//! |---|---|
//! | `GOTO/x,y,z` or `GOTO/x,y,z,i,j,k` | move to the tool tip (and tool axis; with 3 values the last axis, `(0,0,1)` at first) |
//! | `FROM/x,y,z[,i,j,k]` | the start position |
//! | `FEDRAT/f[,MMPM\|IPM]` or `FEDRAT/MMPM\|IPM,f` | tool-tip feed of the following moves |
//! | `RAPID` | the next move is a non-cutting rapid |
//! | `MULTAX[/ON\|/OFF]` | five-axis `GOTO`s (with `OFF`, only 3 values) |
//! | `UNITS/MM\|INCHES` | units of the following values |
//! | `CUTTER/d[,r]` (or the 7-value form with `e = f = a = b = 0`) | tool diameter and corner radius |
//! | `PARTNO` `PPRINT` `REMARK` | text, ignored |
//! | `SPINDL` `COOLNT` `LOADTL` `SELCTL` `MACHIN` | no effect on the motion, ignored |
//! | `END` `FINI` | end of the program |
//!
//! `$$` starts a comment; a line ending in `$` continues on the next. Any other statement is an
//! error naming its line and column.

use super::{number, Blocks, Motion, Program, ProgramError, Word};
use crate::plan::Toolpath;
use crate::profile::MachineProfile;
use crate::tool::Tool;

const MM_PER_INCH: f64 = 25.4;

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

/// Splits the text into statements: `$$` comments removed, `$` continuations joined.
fn statements(text: &str) -> Vec<Statement> {
    let mut out = Vec::new();
    let mut current: Option<Statement> = None;
    for (n, raw) in text.lines().enumerate() {
        let line = raw.split("$$").next().unwrap_or("");
        let trimmed = line.trim_end();
        let (body, continues) = match trimmed.strip_suffix('$') {
            Some(b) => (b, true),
            None => (trimmed, false),
        };
        let st = current.get_or_insert_with(|| Statement {
            text: String::new(),
            places: Vec::new(),
        });
        for (col, ch) in body.chars().enumerate() {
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

/// The state of the reader between statements.
struct Reader {
    scale: f64,
    multax: Option<bool>,
    feed: Option<f64>,
    rapid_next: bool,
    axis: [f64; 3],
    tool: Option<Tool>,
    blocks: Blocks,
    moves: usize,
}

/// Parses APT / CL text.
pub fn parse(text: &str, profile: &MachineProfile) -> Result<Program, ProgramError> {
    let mut r = Reader {
        scale: 1.0,
        multax: None,
        feed: None,
        rapid_next: false,
        axis: [0.0, 0.0, 1.0],
        tool: None,
        blocks: Blocks::new(profile),
        moves: 0,
    };
    let mut ended: Option<usize> = None;
    for st in statements(text) {
        let lead = st.text.len() - st.text.trim_start().len();
        // The major word is the leading alphanumeric run; text statements
        // (PARTNO, PPRINT, REMARK) take the rest of the line as free text.
        let major_end = lead
            + st.text[lead..]
                .find(|c: char| !c.is_ascii_alphanumeric())
                .unwrap_or(st.text.len() - lead);
        let major = st.text[lead..major_end].to_ascii_uppercase();
        let word = Word {
            text: &st.text[lead..major_end],
            at: lead,
        };
        let is_text = matches!(major.as_str(), "PARTNO" | "PPRINT" | "REMARK");
        let rest = &st.text[major_end..];
        let slash = match rest.trim_start() {
            _ if is_text => None,
            "" => None,
            r if r.starts_with('/') => Some(st.text.len() - r.len()),
            r => {
                let at = st.text.len() - r.len();
                return Err(st.error(at, r.trim_end(), "expected `/` after the major word"));
            }
        };
        if let Some(line) = ended {
            return Err(st.error(
                word.at,
                word.text,
                format!("statement after the end of the program (line {line})"),
            ));
        }
        let args = || slash.map_or_else(Vec::new, |s| arguments(&st, s));
        match major.as_str() {
            "PARTNO" | "PPRINT" | "REMARK" => {}
            "SPINDL" | "COOLNT" | "LOADTL" | "SELCTL" | "MACHIN" => {}
            "END" | "FINI" => ended = Some(st.place(word.at).0),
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
            "UNITS" => match args().as_slice() {
                [(_, w)] if w.eq_ignore_ascii_case("MM") => r.scale = 1.0,
                [(_, w)] if w.eq_ignore_ascii_case("INCHES") => r.scale = MM_PER_INCH,
                [(at, w), ..] => return Err(st.error(*at, w, "UNITS takes MM or INCHES")),
                [] => return Err(st.error(word.at, word.text, "UNITS needs MM or INCHES")),
            },
            "FEDRAT" => r.feed = Some(feed(&st, &word, &args(), r.scale)?),
            "CUTTER" => r.tool = Some(cutter(&st, &word, &args(), r.scale)?),
            "GOTO" | "FROM" => {
                let values = numbers(&st, &args())?;
                let pose = r.pose(&st, &word, &values)?;
                let motion = if major == "FROM" {
                    if r.moves > 0 {
                        return Err(st.error(
                            word.at,
                            word.text,
                            "FROM gives the start position and must come before every GOTO",
                        ));
                    }
                    Motion::Rapid
                } else if std::mem::take(&mut r.rapid_next) {
                    Motion::Rapid
                } else {
                    Motion::Feed(r.feed.ok_or_else(|| {
                        st.error(
                            word.at,
                            word.text,
                            "a cutting GOTO needs a feed: give FEDRAT/ first (or RAPID)",
                        )
                    })?)
                };
                r.blocks.push(motion, pose, None);
                r.moves += 1;
            }
            "" => return Err(st.error(lead, &st.text, "a statement needs a major word")),
            _ => {
                return Err(st.error(
                    word.at,
                    word.text,
                    "unsupported statement (the APT subset is GOTO, FROM, FEDRAT, RAPID, \
                     MULTAX, UNITS, CUTTER, PARTNO, PPRINT, REMARK, SPINDL, COOLNT, LOADTL, \
                     SELCTL, MACHIN, END, FINI)",
                ))
            }
        }
    }
    Ok(Program {
        toolpath: r.blocks.finish(),
        tool: r.tool,
    })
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

/// `FEDRAT/f`, `FEDRAT/f,MMPM`, `FEDRAT/MMPM,f` (and `IPM`): the feed in mm/min.
fn feed(
    st: &Statement,
    word: &Word,
    args: &[(usize, &str)],
    scale: f64,
) -> Result<f64, ProgramError> {
    let mut value = None;
    let mut unit = scale;
    for &(at, w) in args {
        if let Some(v) = number(w) {
            if value.is_some() {
                return Err(st.error(at, w, "FEDRAT takes one feed value"));
            }
            value = Some((at, w, v));
        } else {
            match w.to_ascii_uppercase().as_str() {
                "MMPM" => unit = 1.0,
                "IPM" => unit = MM_PER_INCH,
                "MMPR" | "IPR" => {
                    return Err(st.error(at, w, "feed per revolution is not supported"))
                }
                _ => return Err(st.error(at, w, "expected a feed or MMPM / IPM")),
            }
        }
    }
    let (at, w, v) =
        value.ok_or_else(|| st.error(word.at, word.text, "FEDRAT needs a feed value"))?;
    if v <= 0.0 {
        return Err(st.error(at, w, "the feed must be positive"));
    }
    Ok(v * unit)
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
    let mut feed = None;
    for b in 0..toolpath.blocks.len() {
        let motion = Blocks::kind(toolpath, b, profile)?;
        if let Motion::Feed(f) = motion {
            if feed != Some(f) {
                let _ = writeln!(out, "FEDRAT/{f},MMPM");
                feed = Some(f);
            }
        }
        for p in Blocks::poses_to_write(toolpath, b) {
            if motion == Motion::Rapid {
                let _ = writeln!(out, "RAPID");
            }
            let _ = writeln!(
                out,
                "GOTO/{},{},{},{},{},{}",
                p[0], p[1], p[2], p[3], p[4], p[5]
            );
        }
    }
    let _ = writeln!(out, "FINI");
    Ok(out)
}
