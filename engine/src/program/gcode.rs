//! Five-axis ISO G-code in machine axes, as a post-processor writes it for this machine.
//!
//! Words: `N` (line number), `G0`/`G00` rapid, `G1`/`G01` feed move, `G90` absolute, `G91`
//! incremental, `G21` mm, `G20` inches, `G94` feed per minute, `G17`, `G40`, `G49`, `G80` (modes
//! without effect here), `G43.4`/`G43.5` with `H` (tool-centre-point control on), `X Y Z` in mm
//! (or inches), `A C` in degrees, `F` the tool-tip feed in mm/min (inches/min with `G20`) as with
//! tool-centre-point control, `S`, `T`, `M3 M4 M5 M6 M8 M9` (no effect on the motion), `M2`/`M30`
//! end of program. Comments `( … )` and `; …`, `%` lines and an `O` program number are allowed.
//! Every move is mapped to a CL pose by the FKT of the machine (DESIGN §5). The first move must
//! give all five axes; afterwards the words are modal. Any other word is an error naming its line
//! and column.

use super::{number, Blocks, Motion, Program, ProgramError, Word};
use crate::kinematics::{fkt_joints, ikt, Joints, Pose};
use crate::plan::{pose_of, Toolpath};
use crate::profile::MachineProfile;

const MM_PER_INCH: f64 = 25.4;

/// Splits a line into words (comments removed), each with its byte offset in the line.
fn words(line: &str, n: usize) -> Result<Vec<Word<'_>>, ProgramError> {
    let bytes = line.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    let col = |at: usize| line[..at].chars().count() + 1;
    while i < bytes.len() {
        let c = bytes[i];
        if c.is_ascii_whitespace() {
            i += 1;
        } else if c == b';' {
            break;
        } else if c == b'(' {
            match line[i..].find(')') {
                Some(end) => i += end + 1,
                None => {
                    return Err(ProgramError::new(n, col(i), "(", "unclosed comment"));
                }
            }
        } else if c.is_ascii_alphabetic() {
            let start = i;
            i += 1;
            while i < bytes.len() && matches!(bytes[i], b'0'..=b'9' | b'.' | b'-' | b'+') {
                i += 1;
            }
            if i == start + 1 {
                // A letter without a number: take the whole run so the error names it.
                while i < bytes.len() && !matches!(bytes[i], b' ' | b'\t' | b'(' | b';') {
                    i += 1;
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

/// The modal state of the reader.
struct Reader {
    incremental: bool,
    scale: f64,
    /// `G0` (false) or `G1` (true), once given.
    cutting: Option<bool>,
    feed: Option<f64>,
    /// Machine position `[X, Y, Z, A, C]` in mm and rad, once every axis is known.
    position: Option<Joints>,
}

/// Parses G-code text for `profile`'s kinematics.
pub fn parse(text: &str, profile: &MachineProfile) -> Result<Program, ProgramError> {
    let table = profile.table_height_mm;
    let mut r = Reader {
        incremental: false,
        scale: 1.0,
        cutting: None,
        feed: None,
        position: None,
    };
    let mut blocks = Blocks::new(profile);
    let mut ended: Option<usize> = None;
    for (index, line) in text.lines().enumerate() {
        let n = index + 1;
        let col = |at: usize| line[..at].chars().count() + 1;
        if line.trim() == "%" {
            continue;
        }
        let ws = words(line, n)?;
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
        let mut axes: [Option<(f64, Word)>; 5] = [None; 5];
        for (i, w) in ws.iter().enumerate() {
            let letter = w.text.as_bytes()[0].to_ascii_uppercase();
            let value =
                number(&w.text[1..]).ok_or_else(|| err(w, "expected a number after the letter"))?;
            match letter {
                b'N' | b'O' if i == 0 => {}
                b'G' => match w.text[1..].trim_start_matches('0') {
                    "" => r.cutting = Some(false),
                    "1" => r.cutting = Some(true),
                    "90" => r.incremental = false,
                    "91" => r.incremental = true,
                    "21" => r.scale = 1.0,
                    "20" => r.scale = MM_PER_INCH,
                    "94" | "17" | "40" | "49" | "80" | "43.4" | "43.5" => {}
                    "2" | "3" => return Err(err(
                        w,
                        "arcs (G2/G3) are not supported: post-process the path with linear moves",
                    )),
                    _ => return Err(err(w, "unsupported G code")),
                },
                b'M' => match value {
                    v if v == 2.0 || v == 30.0 => ended = Some(n),
                    v if [3.0, 4.0, 5.0, 6.0, 8.0, 9.0].contains(&v) => {}
                    _ => return Err(err(w, "unsupported M code")),
                },
                b'S' | b'T' | b'H' => {}
                b'F' => {
                    if value <= 0.0 {
                        return Err(err(w, "the feed must be positive"));
                    }
                    r.feed = Some(value * r.scale);
                }
                b'X' | b'Y' | b'Z' | b'A' | b'C' => {
                    let axis = b"XYZAC".iter().position(|&l| l == letter).expect("matched");
                    if axes[axis].is_some() {
                        return Err(err(w, "axis given twice on one line"));
                    }
                    let v = if axis < 3 {
                        value * r.scale
                    } else {
                        super::degrees::radians_of(&w.text[1..]).unwrap_or(value.to_radians())
                    };
                    axes[axis] = Some((v, *w));
                }
                _ => return Err(err(w, "unsupported word")),
            }
        }
        let Some(first_axis) = axes.iter().flatten().next().map(|(_, w)| *w) else {
            continue;
        };
        let Some(cutting) = r.cutting else {
            return Err(err(
                &first_axis,
                "a move needs a motion mode: G0 or G1 first",
            ));
        };
        let q = match r.position {
            None => {
                if r.incremental {
                    return Err(err(&first_axis, "the first move must be absolute (G90)"));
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
        let motion = if cutting {
            Motion::Feed(
                r.feed
                    .ok_or_else(|| err(&first_axis, "a G1 move needs a feed: give F first"))?,
            )
        } else {
            Motion::Rapid
        };
        let Pose { cl, u } = fkt_joints(table, &q);
        blocks.push(motion, [cl.x, cl.y, cl.z, u.x, u.y, u.z], Some(q));
    }
    Ok(Program {
        toolpath: blocks.finish(),
        tool: None,
    })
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
    }
    let _ = writeln!(out, "M30");
    let _ = writeln!(out, "%");
    Ok(out)
}
