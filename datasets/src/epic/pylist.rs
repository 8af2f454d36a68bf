//! Python list literals as EPIC's CSVs store them (`all_nouns`, `instances`,
//! `all_noun_classes`): `['drawer', 'handle of drawer']`, `["chef's knife"]`, `[8, 12]`.
//!
//! The annotation files were written by pandas, so the cells hold Python `repr()` output: items are
//! single-quoted unless they contain an apostrophe and no double quote, and backslash escapes
//! appear for quotes and control characters. The writers here produce exactly that form, so a
//! value read back equals the value written.

use std::iter::Peekable;
use std::str::CharIndices;

/// Why a cell is not a Python list literal, with the byte offset inside the cell.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("not a Python list: {message} at character {position} of {text:?}")]
pub struct ListSyntaxError {
    pub text: String,
    pub position: usize,
    pub message: String,
}

/// Parses `['a', "b's"]` into its strings.
pub fn parse_str_list(text: &str) -> Result<Vec<String>, ListSyntaxError> {
    let mut cursor = Cursor::new(text);
    cursor.list(|c| c.quoted_string())
}

/// Parses `[8, 12]` into its integers.
pub fn parse_int_list(text: &str) -> Result<Vec<u32>, ListSyntaxError> {
    let mut cursor = Cursor::new(text);
    cursor.list(|c| c.unsigned_integer())
}

/// Writes strings as Python's `repr(list)` does: `['drawer', "chef's knife"]`.
pub fn format_str_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| python_repr(s)).collect();
    format!("[{}]", quoted.join(", "))
}

/// Writes integers as Python's `repr(list)` does: `[8, 12]`.
pub fn format_int_list(items: &[u32]) -> String {
    let numbers: Vec<String> = items.iter().map(u32::to_string).collect();
    format!("[{}]", numbers.join(", "))
}

/// Python's `repr(str)`: double quotes only when that avoids escaping an apostrophe.
fn python_repr(s: &str) -> String {
    let quote = if s.contains('\'') && !s.contains('"') {
        '"'
    } else {
        '\''
    };
    let mut out = String::with_capacity(s.len() + 2);
    out.push(quote);
    for ch in s.chars() {
        match ch {
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c == quote => {
                out.push('\\');
                out.push(c);
            }
            c if (c as u32) < 0x20 || c as u32 == 0x7f => {
                out.push_str(&format!("\\x{:02x}", c as u32));
            }
            c => out.push(c),
        }
    }
    out.push(quote);
    out
}

struct Cursor<'a> {
    text: &'a str,
    chars: Peekable<CharIndices<'a>>,
}

impl<'a> Cursor<'a> {
    fn new(text: &'a str) -> Self {
        Self {
            text,
            chars: text.char_indices().peekable(),
        }
    }

    fn position(&mut self) -> usize {
        self.chars.peek().map_or(self.text.len(), |&(i, _)| i)
    }

    fn error(&mut self, message: impl Into<String>) -> ListSyntaxError {
        ListSyntaxError {
            text: self.text.to_owned(),
            position: self.position(),
            message: message.into(),
        }
    }

    fn skip_whitespace(&mut self) {
        while self.chars.next_if(|&(_, c)| c.is_whitespace()).is_some() {}
    }

    fn expect(&mut self, wanted: char) -> Result<(), ListSyntaxError> {
        match self.chars.next_if(|&(_, c)| c == wanted) {
            Some(_) => Ok(()),
            None => Err(self.error(format!("expected '{wanted}'"))),
        }
    }

    /// `[ item (, item)* ,? ]` with free whitespace, and nothing after the closing bracket.
    fn list<T>(
        &mut self,
        mut item: impl FnMut(&mut Self) -> Result<T, ListSyntaxError>,
    ) -> Result<Vec<T>, ListSyntaxError> {
        let mut items = Vec::new();
        self.skip_whitespace();
        self.expect('[')?;
        loop {
            self.skip_whitespace();
            if self.chars.next_if(|&(_, c)| c == ']').is_some() {
                break;
            }
            items.push(item(self)?);
            self.skip_whitespace();
            match self.chars.next() {
                Some((_, ',')) => continue,
                Some((_, ']')) => break,
                Some((i, c)) => {
                    return Err(ListSyntaxError {
                        text: self.text.to_owned(),
                        position: i,
                        message: format!("expected ',' or ']', found {c:?}"),
                    });
                }
                None => return Err(self.error("the list is not closed with ']'")),
            }
        }
        self.skip_whitespace();
        if self.chars.peek().is_some() {
            return Err(self.error("unexpected text after the closing ']'"));
        }
        Ok(items)
    }

    fn unsigned_integer(&mut self) -> Result<u32, ListSyntaxError> {
        let start = self.position();
        while self.chars.next_if(|&(_, c)| c.is_ascii_digit()).is_some() {}
        let end = self.position();
        if start == end {
            return Err(self.error("expected a non-negative integer"));
        }
        self.text[start..end]
            .parse::<u32>()
            .map_err(|e| self.error(format!("integer {}: {e}", &self.text[start..end])))
    }

    fn quoted_string(&mut self) -> Result<String, ListSyntaxError> {
        let quote = match self.chars.next_if(|&(_, c)| c == '\'' || c == '"') {
            Some((_, q)) => q,
            None => return Err(self.error("expected a quoted string")),
        };
        let mut out = String::new();
        loop {
            match self.chars.next() {
                Some((_, c)) if c == quote => return Ok(out),
                Some((_, '\\')) => self.escape(&mut out)?,
                Some((_, c)) => out.push(c),
                None => return Err(self.error(format!("string not closed with {quote}"))),
            }
        }
    }

    /// The character after a backslash. As in Python, an unknown escape keeps its backslash.
    fn escape(&mut self, out: &mut String) -> Result<(), ListSyntaxError> {
        let Some((_, c)) = self.chars.next() else {
            return Err(self.error("a backslash ends the text"));
        };
        let simple = match c {
            '\\' => Some('\\'),
            '\'' => Some('\''),
            '"' => Some('"'),
            'n' => Some('\n'),
            'r' => Some('\r'),
            't' => Some('\t'),
            '0' => Some('\0'),
            _ => None,
        };
        if let Some(ch) = simple {
            out.push(ch);
            return Ok(());
        }
        let digits = match c {
            'x' => 2,
            'u' => 4,
            'U' => 8,
            _ => {
                out.push('\\');
                out.push(c);
                return Ok(());
            }
        };
        out.push(self.hex_char(digits)?);
        Ok(())
    }

    fn hex_char(&mut self, digits: usize) -> Result<char, ListSyntaxError> {
        let mut value: u32 = 0;
        for _ in 0..digits {
            let digit = self
                .chars
                .next_if(|&(_, c)| c.is_ascii_hexdigit())
                .and_then(|(_, c)| c.to_digit(16));
            match digit {
                Some(d) => value = value * 16 + d,
                None => return Err(self.error(format!("expected {digits} hex digits"))),
            }
        }
        char::from_u32(value).ok_or_else(|| self.error(format!("U+{value:X} is not a character")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strings(items: &[&str]) -> Vec<String> {
        items.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn parses_the_forms_pandas_writes() {
        assert_eq!(
            parse_str_list("['drawer', 'handle of drawer']").unwrap(),
            strings(&["drawer", "handle of drawer"])
        );
        assert_eq!(
            parse_str_list(r#"["chef's knife", 'pan']"#).unwrap(),
            strings(&["chef's knife", "pan"])
        );
        assert_eq!(
            parse_str_list(r#"['it\'s "x"', 'a\\b', 'tab\there']"#).unwrap(),
            strings(&["it's \"x\"", "a\\b", "tab\there"])
        );
        assert_eq!(parse_str_list(" [ ] ").unwrap(), Vec::<String>::new());
        assert_eq!(parse_str_list("['a',]").unwrap(), strings(&["a"]));
        assert_eq!(
            parse_str_list(r"['\x41\u00e9\q']").unwrap(),
            strings(&["Aé\\q"])
        );
        assert_eq!(parse_int_list("[8, 12]").unwrap(), vec![8, 12]);
        assert_eq!(parse_int_list("[3]").unwrap(), vec![3]);
        assert_eq!(parse_int_list("[]").unwrap(), Vec::<u32>::new());
    }

    #[test]
    fn rejects_broken_lists_with_a_position() {
        for bad in [
            "",
            "drawer",
            "['drawer'",
            "['drawer]",
            "['a' 'b']",
            "['a'] x",
            "[a]",
            r"['\x4']",
            r"['\ud800']",
        ] {
            assert!(parse_str_list(bad).is_err(), "{bad:?}");
        }
        for bad in ["[8, 12", "[-1]", "[1.5]", "[99999999999]", "[8,, 12]"] {
            assert!(parse_int_list(bad).is_err(), "{bad:?}");
        }
        let err = parse_int_list("[8; 12]").unwrap_err();
        assert_eq!(err.position, 2);
    }

    #[test]
    fn formats_like_python_repr() {
        assert_eq!(
            format_str_list(&strings(&["drawer", "handle of drawer"])),
            "['drawer', 'handle of drawer']"
        );
        assert_eq!(
            format_str_list(&strings(&["chef's knife"])),
            r#"["chef's knife"]"#
        );
        assert_eq!(
            format_str_list(&strings(&["it's \"x\""])),
            r#"['it\'s "x"']"#
        );
        assert_eq!(format_str_list(&[]), "[]");
        assert_eq!(format_int_list(&[8, 12]), "[8, 12]");
    }

    #[test]
    fn formatted_lists_parse_back() {
        let items = strings(&[
            "",
            "a'b",
            "a\"b",
            "a'\"b",
            "\\",
            "line\nbreak",
            "\u{1}",
            "é ü",
        ]);
        assert_eq!(parse_str_list(&format_str_list(&items)).unwrap(), items);
    }
}
