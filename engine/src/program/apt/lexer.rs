//! The APT lexer: the text as statements joined from their lines (`$$` comments removed and
//! counted in [`Notes::ignored`], `$` continuations joined, the line and column of every
//! character kept for errors), each split into its major word and its comma-separated arguments.

use crate::program::{Notes, ProgramError, Word};

/// Text statements: the rest of the line is free text.
pub(super) const TEXT_WORDS: &[&str] = &["PARTNO", "PPRINT", "REMARK", "INSERT"];

/// A statement joined from its lines, with the line and column of every character.
pub(super) struct Record {
    text: String,
    places: Vec<(usize, usize)>,
}

impl Record {
    /// Line and column of the character at byte `at`.
    pub(super) fn place(&self, at: usize) -> (usize, usize) {
        let i = self.text[..at.min(self.text.len())].chars().count();
        self.places
            .get(i)
            .or(self.places.last())
            .copied()
            .unwrap_or((1, 1))
    }

    pub(super) fn error(&self, at: usize, word: &str, message: impl Into<String>) -> ProgramError {
        let (line, column) = self.place(at);
        ProgramError::new(line, column, word.trim(), message)
    }
}

/// Splits the text into statements: `$$` comments removed (and counted), `$` continuations
/// joined.
pub(super) fn statements(text: &str, notes: &mut Notes) -> Vec<Record> {
    let mut out = Vec::new();
    let mut current: Option<Record> = None;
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
        let st = current.get_or_insert_with(|| Record {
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
pub(super) fn arguments(st: &Record, slash: usize) -> Vec<(usize, &str)> {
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
pub(super) struct Major<'a> {
    pub(super) name: String,
    pub(super) word: Word<'a>,
    pub(super) slash: Option<usize>,
}

pub(super) fn major(st: &Record) -> Result<Major<'_>, ProgramError> {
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
