//! The line scanner shared by the text readers (OBJ, ascii PLY): a cursor over a byte buffer that
//! tracks the line number, splits whitespace-separated tokens and parses numbers without allocating.
//!
//! It owns no format knowledge; the readers decide what a token means and build their own errors.

/// A position in a byte buffer, with the 1-based number of the line it is on.
pub(crate) struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: usize,
}

/// Why a number token did not parse (the reader turns it into a message).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum NumberProblem {
    /// The line ended where a number was expected.
    Missing,
    /// The token is not a number.
    NotNumeric,
    /// The number parsed but is NaN or infinite (or overflows).
    NotFinite,
}

#[inline(always)]
fn is_blank(b: u8) -> bool {
    b == b' ' || b == b'\t' || b == b'\r' || b == b'\x0b' || b == b'\x0c'
}

#[inline(always)]
fn is_space(b: u8) -> bool {
    is_blank(b) || b == b'\n'
}

impl<'a> Cursor<'a> {
    /// A cursor at the start of `bytes`, on line `first_line`.
    pub(crate) fn new(bytes: &'a [u8], first_line: usize) -> Self {
        Self { bytes, pos: 0, line: first_line }
    }

    /// How many bytes are left after the cursor.
    #[inline(always)]
    pub(crate) fn remaining_len(&self) -> usize {
        self.bytes.len().saturating_sub(self.pos)
    }

    /// The current line number.
    #[inline(always)]
    pub(crate) fn line(&self) -> usize {
        self.line
    }

    /// Whether the whole buffer has been consumed.
    #[inline(always)]
    pub(crate) fn at_end(&self) -> bool {
        self.pos >= self.bytes.len()
    }

    /// Skips spaces and tabs (not newlines).
    #[inline(always)]
    pub(crate) fn skip_blanks(&mut self) {
        while let Some(&b) = self.bytes.get(self.pos) {
            if !is_blank(b) {
                break;
            }
            self.pos += 1;
        }
    }

    /// Whether the cursor is at the end of a line (after skipping blanks).
    #[inline(always)]
    pub(crate) fn at_eol(&mut self) -> bool {
        self.skip_blanks();
        matches!(self.bytes.get(self.pos), None | Some(b'\n'))
    }

    /// Moves past the end of the current line.
    #[inline]
    pub(crate) fn next_line(&mut self) {
        match self.bytes[self.pos.min(self.bytes.len())..].iter().position(|&b| b == b'\n') {
            Some(i) => {
                self.pos += i + 1;
                self.line += 1;
            }
            None => self.pos = self.bytes.len(),
        }
    }

    /// The next whitespace-separated token on this line (empty at the end of the line).
    #[inline]
    pub(crate) fn token(&mut self) -> &'a [u8] {
        self.skip_blanks();
        let start = self.pos;
        while let Some(&b) = self.bytes.get(self.pos) {
            if is_space(b) {
                break;
            }
            self.pos += 1;
        }
        &self.bytes[start..self.pos]
    }

    /// The next token as a finite `f64`.
    #[inline]
    pub(crate) fn float(&mut self) -> Result<f64, (NumberProblem, &'a [u8])> {
        self.skip_blanks();
        let rest = &self.bytes[self.pos..];
        if let Ok((x, n)) = fast_float2::parse_partial::<f64, _>(rest)
            && rest.get(n).is_none_or(|&b| is_space(b))
        {
            self.pos += n;
            return if x.is_finite() { Ok(x) } else { Err((NumberProblem::NotFinite, &rest[..n])) };
        }
        let tok = self.token();
        Err((if tok.is_empty() { NumberProblem::Missing } else { NumberProblem::NotNumeric }, tok))
    }
}

/// Parses an optionally signed decimal integer filling the whole of `tok`; `None` if it is not one or
/// does not fit an `i64`.
#[inline]
pub(crate) fn parse_int(tok: &[u8]) -> Option<i64> {
    let (neg, digits) = match tok.first() {
        Some(b'-') => (true, &tok[1..]),
        Some(b'+') => (false, &tok[1..]),
        _ => (false, tok),
    };
    if digits.is_empty() {
        return None;
    }
    let mut v: i64 = 0;
    for &d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        v = v.checked_mul(10)?.checked_add(i64::from(d - b'0'))?;
    }
    Some(if neg { -v } else { v })
}

/// A token for an error message: at most 40 bytes, lossily decoded.
pub(crate) fn show(tok: &[u8]) -> String {
    let cut = &tok[..tok.len().min(40)];
    let s = String::from_utf8_lossy(cut);
    if tok.len() > 40 { format!("{s}...") } else { s.into_owned() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_numbers_and_lines() {
        let mut c = Cursor::new(b"  1.5 -2e3\tx\r\n  \n7", 1);
        assert_eq!(c.float(), Ok(1.5));
        assert_eq!(c.float(), Ok(-2000.0));
        assert_eq!(c.float(), Err((NumberProblem::NotNumeric, &b"x"[..])));
        assert!(c.at_eol());
        assert_eq!(c.float(), Err((NumberProblem::Missing, &b""[..])));
        c.next_line();
        assert_eq!(c.line(), 2);
        assert!(c.at_eol());
        c.next_line();
        assert_eq!(c.token(), b"7");
        assert!(c.at_eol());
        c.next_line();
        assert!(c.at_end());
        assert_eq!(parse_int(b"-12"), Some(-12));
        assert_eq!(parse_int(b"1.5"), None);
        assert_eq!(parse_int(b"99999999999999999999"), None);
        let mut c = Cursor::new(b"nan 1e999 1.0x", 1);
        assert_eq!(c.float().unwrap_err().0, NumberProblem::NotFinite);
        assert_eq!(c.float().unwrap_err().0, NumberProblem::NotFinite);
        assert_eq!(c.float().unwrap_err().0, NumberProblem::NotNumeric);
    }
}
