//! The G-code lexer: a line as words, each a letter and its number with its byte offset in the
//! line; comments `( )` and `;` removed and counted in [`Notes::ignored`]; `#` parameters and
//! anything that is not a word refused.

use crate::program::{Notes, ProgramError, Word};

const PARAMETERS: &str = "parameters (#) are not modelled: post the program with their values";

/// Column (from 1, in characters) of byte `at` of `line`.
fn column(line: &str, at: usize) -> usize {
    line[..at].chars().count() + 1
}

/// Splits a line into words (comments removed and counted), each with its byte offset in the
/// line; spaces between a letter and its number are allowed (`G 1`, `X -5.0`).
pub(super) fn words<'a>(
    line: &'a str,
    n: usize,
    notes: &mut Notes,
) -> Result<Vec<Word<'a>>, ProgramError> {
    let bytes = line.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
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
                    return Err(ProgramError::new(
                        n,
                        column(line, i),
                        "(",
                        "unclosed comment",
                    ));
                }
            }
        } else if c == b'#' {
            let end = line[i..]
                .find(char::is_whitespace)
                .map_or(line.len(), |e| i + e);
            return Err(ProgramError::new(
                n,
                column(line, i),
                &line[i..end],
                PARAMETERS,
            ));
        } else if c.is_ascii_alphabetic() {
            let end = word_end(line, i, n)?;
            out.push(Word {
                text: &line[i..end],
                at: i,
            });
            i = end;
        } else {
            let end = line[i..]
                .find(|ch: char| ch.is_whitespace())
                .map_or(line.len(), |e| i + e);
            return Err(ProgramError::new(
                n,
                column(line, i),
                &line[i..end],
                "expected a word (a letter and a number)",
            ));
        }
    }
    Ok(out)
}

/// The end of the word whose letter stands at byte `start`: the letter, spaces, its number; a
/// letter without a number takes the whole run so that the error names it.
fn word_end(line: &str, start: usize, n: usize) -> Result<usize, ProgramError> {
    let bytes = line.as_bytes();
    let mut i = start + 1;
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
                column(line, start + hash),
                &line[start + hash..i],
                PARAMETERS,
            ));
        }
    }
    Ok(i)
}

/// The number of a word, without the spaces a program may put after the letter.
pub(super) fn value_text<'a>(w: &Word<'a>) -> &'a str {
    w.text[1..].trim_start()
}
