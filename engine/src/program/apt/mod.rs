//! APT / CL data as CAM post-processors write it (ISO 3592 / CAM-I CL words; the dialects of
//! NX CL prints, CATIA, Fusion/CAMplete and commercial APT posts).
//!
//! Every statement falls in one of three kinds (docs/reference.md, "Programs"):
//!
//! | kind | statements |
//! |---|---|
//! | motion | `GOTO/x,y,z[,i,j,k]`, `FROM/`, `RAPID`, `FEDRAT/f[,MMPM\|IPM\|MMPR\|IPR]`, `MULTAX[/ON\|OFF]` |
//! | applied | `UNITS/MM\|INCHES`; `CIRCLE/xc,yc,zc,i,j,k,r[,…]` + its end `GOTO` (chords within `INTOL`/`OUTTOL`/`TOLER`, else 1e-4 mm); `INTOL`/`OUTTOL`/`TOLER` (also the path tolerance, the larger of the two); `MCS/` (4 rows of 3: X, Y, Z axes and origin), NX `MSYS/` (origin, X, Y axes), `TRACUT/` (3 rows of 4) and `/NOMORE`; `DELAY/t` or `DELAY/REV,n` (a dwell); `STOP` (a rest of [`STOP_REST_S`](super::STOP_REST_S)), `OPSTOP` and `END` (rests); `FINI` (the end); `CUTTER/`, NX `TLDATA/MILL,…` (the tool); `LOADTL/n` (the job's one tool) |
//! | accepted, listed | `PARTNO` `PPRINT` `REMARK` `INSERT` (text), `MODE` `CSI_*` `SEQNO` `TLAXIS` `SPINDL` `COOLNT` `LOAD` `SELCTL` `MACHIN` `TOOL PATH` `TOOLNO` `PAINT` `END-OF-PATH` `CLRSRF` `CLEARP` `DISPLY`, `CUTCOM/OFF`, `CYCLE/OFF`, `$$` comments |
//! | refused | `CUTCOM/LEFT\|RIGHT\|…`, `CYCLE/…`, `RETRCT`, `GOHOME`, `ROTABL`, `ROTHED`, `ROTATE`, `PREFUN`, `AUXFUN`, every other word |
//!
//! Lexical forms: major words in any case, spaces around `/` and `,`, `$$` comments at a line's
//! end, `$` continuing a statement on the next line wherever it stands (the rest of the line is
//! ignored), CRLF line ends and a byte-order mark.
//!
//! The reader has three layers: the lexer ([`lexer`]: statements joined from their lines, each
//! split into its major word and arguments), the statement ([`statement`]: the major word's kind
//! from one table, `WORDS`) and the modal state ([`modal`]: `Reader::apply`, one arm per kind).
//! A new word is one table entry and, if it does something new, one arm.

mod lexer;
mod modal;
mod statement;
mod write;

pub use write::write;

use super::{Program, ProgramError};
use crate::profile::MachineProfile;

const MM_PER_INCH: f64 = 25.4;

/// Parses APT / CL text.
pub fn parse(text: &str, profile: &MachineProfile) -> Result<Program, ProgramError> {
    let mut r = modal::Reader::new(profile);
    for record in lexer::statements(text, &mut r.notes) {
        r.apply(&statement::Statement::parse(&record)?)?;
    }
    r.finish()
}
