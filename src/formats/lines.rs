//! Line-oriented reading shared by the text formats: non-blank lines with
//! their file and 1-based line number, so every error can say where.

use std::rc::Rc;
use std::str::FromStr;

use super::FormatError;

/// One non-blank line of input.
#[derive(Clone, Debug)]
pub(crate) struct Line {
    pub file: Rc<str>,
    pub number: usize,
    pub text: String,
}

impl Line {
    pub fn error(&self, message: impl Into<String>) -> FormatError {
        FormatError::new(&self.file, self.number, message)
    }

    /// Fields separated by whitespace and/or commas (Vega and TetGen accept both).
    pub fn fields(&self) -> Vec<&str> {
        self.text
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .collect()
    }

    /// Parses field `k` of `fields` as a `T`, naming `what` if it is missing or bad.
    pub fn num<T: FromStr>(&self, fields: &[&str], k: usize, what: &str) -> Result<T, FormatError> {
        let Some(tok) = fields.get(k) else {
            return Err(self.error(format!("missing {what} (field {} of the line)", k + 1)));
        };
        tok.parse()
            .map_err(|_| self.error(format!("bad number {tok:?} for {what}")))
    }

    /// Like `num` for a coordinate, refusing NaN and infinities.
    pub fn coord(&self, fields: &[&str], k: usize, what: &str) -> Result<f64, FormatError> {
        let x: f64 = self.num(fields, k, what)?;
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.error(format!("non-finite {what} {x}")))
        }
    }
}

/// A cursor over the non-blank lines of one or more files.
pub(crate) struct Cursor {
    lines: Vec<Line>,
    pos: usize,
    end_file: Rc<str>,
    end_line: usize,
}

/// How comments are marked.
#[derive(Clone, Copy)]
pub(crate) enum Comments {
    None,
    /// A line whose first non-blank character is `#` (Vega).
    LeadingHash,
    /// `#` to the end of the line, anywhere (TetGen).
    TrailingHash,
}

/// The non-blank, non-comment lines of `text`, numbered from 1.
pub(crate) fn split(file: &Rc<str>, text: &str, comments: Comments) -> Vec<Line> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let body = match comments {
            Comments::None => raw,
            Comments::LeadingHash if raw.trim_start().starts_with('#') => "",
            Comments::LeadingHash => raw,
            Comments::TrailingHash => raw.split('#').next().unwrap_or(""),
        };
        let body = body.trim();
        if !body.is_empty() {
            out.push(Line {
                file: file.clone(),
                number: i + 1,
                text: body.to_string(),
            });
        }
    }
    out
}

impl Cursor {
    pub fn new(lines: Vec<Line>, end_file: Rc<str>, end_line: usize) -> Self {
        Self {
            lines,
            pos: 0,
            end_file,
            end_line,
        }
    }

    pub fn of_text(file: &str, text: &str, comments: Comments) -> Self {
        let file: Rc<str> = Rc::from(file);
        let end = text.lines().count() + 1;
        Self::new(split(&file, text, comments), file, end)
    }

    pub fn peek(&self) -> Option<&Line> {
        self.lines.get(self.pos)
    }

    pub fn next_line(&mut self) -> Option<Line> {
        let l = self.lines.get(self.pos).cloned();
        self.pos += 1;
        l
    }

    /// The next line, or a "truncated" error saying what was expected.
    pub fn expect(&mut self, what: &str) -> Result<Line, FormatError> {
        self.next_line()
            .ok_or_else(|| self.eof(format!("file ends early: expected {what}")))
    }

    /// Lines not read yet.
    pub fn remaining(&self) -> usize {
        self.lines.len().saturating_sub(self.pos)
    }

    /// Room for `declared` records of at least one line each, capped by
    /// the lines left: a header's count is the input's claim, and a huge
    /// one must fail on the missing lines, not abort on the allocation.
    pub fn capacity_for(&self, declared: usize) -> usize {
        declared.min(self.remaining())
    }

    pub fn eof(&self, message: impl Into<String>) -> FormatError {
        FormatError::new(&self.end_file, self.end_line, message)
    }
}
