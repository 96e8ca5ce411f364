//! Five-axis ISO G-code as a post-processor writes it for this machine (LinuxCNC, Fanuc and
//! Siemens ISO dialects; Mastercam- and Fusion-style posts), read in three layers: a lexer
//! ([`words`](lexer::words)), a statement of one line ([`Line`](statement::Line): each word's
//! letter and value, checked once, its G and M codes looked up) and the modal state
//! ([`Reader`](modal::Reader)) that applies a statement. Every G and M code is one entry of
//! `G_CODES` or `M_CODES` (in [`statement`]).
//!
//! | kind | words |
//! |---|---|
//! | motion | `G0` `G1` (modal), `X Y Z` (mm, inch after `G20`), `A C` (degrees), `F` tool-tip feed, `G90` `G91` |
//! | TCP | `G43.4` (and the job's TCP words, `M428` by default) switch tool-tip control on: `X Y Z` are the tool tip in workpiece coordinates and `A C` give the tool axis; `G43.5` the same with the tool axis as `I J K`; `G49` (and `M429`) switch it off, and `X Y Z A C` are machine axes again |
//! | applied | `G2` `G3` arcs and helices in `G17` `G18` `G19` with `I J K` (incremental, or absolute after `G90.1`) or `R`, as chords within 1e-4 mm; `G4 P` dwell in s; `G93` inverse-time feed (`F` = 1/min of each move), `G94`, `G95` feed per revolution with `S`; `G20` `G21`; `G54`–`G59`, `G59.1`–`G59.3` work offsets (the job's, zero by default); `G61` exact stop (modal), `G9` (one move), `G64` blending, `G64 P` its tolerance; `M0` stop (a rest of [`STOP_REST_S`](super::STOP_REST_S)), `M1` optional stop (a rest); `T n M6` the job's one tool |
//! | accepted, listed | `N`, an `O` program number, `G17` `G40` `G49` `G69` `G80` `G90.1` `G91.1` `G94` `G15` `G61.1`, `S` `H` `D`, `M3`–`M9` `M2` `M30`, comments `( )` `;`, `%` lines |
//! | refused | `G41` `G42` (cutter compensation), `G68` `G68.2` `G68.3` (tilted planes), canned cycles `G73`–`G89`, `G28` `G30` `G53` `G10` `G92` (homing and offsets set by the program), `#` parameters, `O` subroutines and control words, `M98` `M99`, a change to another tool, every other word |
//!
//! Every move becomes a CL pose: by the FKT of the machine axes without TCP, through the IKT
//! of its tool-tip pose with TCP (docs/model.md §5), the rotary words choosing the branch. A first move
//! that leaves axes out takes them from the job's start position (the profile's home by
//! default), listed in the notes. Errors name line, column and word.

mod lexer;
mod modal;
mod statement;
mod write;

pub use write::write;

use super::{Program, ProgramError, ReadOptions};
use crate::profile::MachineProfile;
use modal::Reader;
use statement::Line;

/// Parses G-code text for `profile`'s kinematics with what the job gives beyond the program.
pub fn parse(
    text: &str,
    profile: &MachineProfile,
    options: &ReadOptions,
) -> Result<Program, ProgramError> {
    let mut r = Reader::new(profile, options);
    for (index, text) in text.lines().enumerate() {
        let n = index + 1;
        if text.trim() == "%" {
            continue;
        }
        let ws = lexer::words(text, n, &mut r.notes)?;
        if ws.is_empty() {
            continue;
        }
        let line = Line::parse(text, n, &ws, &mut r.notes)?;
        r.apply(&line)?;
    }
    Ok(r.finish())
}
