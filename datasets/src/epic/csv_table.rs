//! The CSV plumbing shared by the EPIC annotation and class readers: columns are found by name in
//! the header (so extra columns and other orders are fine), and every error names the file, the
//! column and the line, as [`ReadError`] promises.

use std::io;
use std::path::Path;
use std::str::FromStr;

use csv::ByteRecord;

use crate::error::{ReadError, read_file};
use zm_core::atomic::write_atomically;

/// The field name used for problems that belong to a whole row rather than one column.
const ROW_FIELD: &str = "(row)";

/// One data row, with what is needed to report a problem in it.
pub(crate) struct Row<'a> {
    path: &'a Path,
    line: u64,
    record: &'a ByteRecord,
    columns: &'a [(&'static str, usize)],
}

impl Row<'_> {
    /// An error about `column` on this row.
    pub(crate) fn error(&self, column: &str, message: impl std::fmt::Display) -> ReadError {
        ReadError::field(self.path, column, format!("line {}: {message}", self.line))
    }

    /// The raw text of a column, exactly as in the file.
    pub(crate) fn text(&self, column: &str) -> Result<&str, ReadError> {
        let index = self
            .columns
            .iter()
            .find(|(name, _)| *name == column)
            .map(|&(_, index)| index)
            .ok_or_else(|| self.error(column, "column not among those the reader asked for"))?;
        let bytes = self
            .record
            .get(index)
            .ok_or_else(|| self.error(column, "the row has no value here"))?;
        std::str::from_utf8(bytes).map_err(|e| self.error(column, format!("not valid UTF-8: {e}")))
    }

    /// A column parsed with `FromStr`, surrounding spaces ignored; `what` describes the
    /// expected value for the error message.
    pub(crate) fn parse<T: FromStr>(&self, column: &str, what: &str) -> Result<T, ReadError> {
        let text = self.text(column)?;
        text.trim()
            .parse()
            .map_err(|_| self.error(column, format!("expected {what}, found {text:?}")))
    }

    /// A column converted by `convert`, whose error message is reported against the column.
    pub(crate) fn convert<T, E: std::fmt::Display>(
        &self,
        column: &str,
        convert: impl FnOnce(&str) -> Result<T, E>,
    ) -> Result<T, ReadError> {
        let text = self.text(column)?;
        convert(text).map_err(|e| self.error(column, e))
    }
}

/// Reads every data row of the CSV at `path` through `parse_row`, after checking that the header
/// holds all of `columns`.
pub(crate) fn read_rows<T>(
    path: &Path,
    columns: &[&'static str],
    mut parse_row: impl FnMut(&Row<'_>) -> Result<T, ReadError>,
) -> Result<Vec<T>, ReadError> {
    let bytes = read_file(path)?;
    let mut reader = csv::ReaderBuilder::new()
        .flexible(true)
        .from_reader(bytes.as_slice());
    let header = reader
        .byte_headers()
        .map_err(|e| ReadError::field(path, "header", e))?
        .clone();
    let located = locate_columns(path, &header, columns)?;
    let mut record = ByteRecord::new();
    let mut rows = Vec::new();
    loop {
        match reader.read_byte_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => return Err(ReadError::field(path, ROW_FIELD, e)),
        }
        let line = record.position().map_or(0, csv::Position::line);
        check_row_length(path, line, &header, &record)?;
        let row = Row {
            path,
            line,
            record: &record,
            columns: &located,
        };
        rows.push(parse_row(&row)?);
    }
    Ok(rows)
}

/// Where each wanted column sits in the file's header.
fn locate_columns(
    path: &Path,
    header: &ByteRecord,
    columns: &[&'static str],
) -> Result<Vec<(&'static str, usize)>, ReadError> {
    let names: Vec<String> = header
        .iter()
        .enumerate()
        .map(|(i, raw)| {
            let name = String::from_utf8_lossy(raw);
            // A byte-order mark may precede the first name in files saved on Windows.
            let name = if i == 0 {
                name.trim_start_matches('\u{feff}')
            } else {
                &name
            };
            name.trim().to_owned()
        })
        .collect();
    columns
        .iter()
        .map(|&wanted| {
            names
                .iter()
                .position(|name| name == wanted)
                .map(|index| (wanted, index))
                .ok_or_else(|| {
                    ReadError::field(
                        path,
                        wanted,
                        format!(
                            "line 1: column missing from the header (found: {:?}, expected: {})",
                            shortened(&names.join(",")),
                            columns.join(",")
                        ),
                    )
                })
        })
        .collect()
}

/// A header quoted in a message is cut short: a file that is not a CSV at all would otherwise
/// put its whole first line into the error.
fn shortened(text: &str) -> String {
    const MAX_CHARS: usize = 300;
    match text.char_indices().nth(MAX_CHARS) {
        Some((end, _)) => format!("{}…", &text[..end]),
        None => text.to_owned(),
    }
}

fn check_row_length(
    path: &Path,
    line: u64,
    header: &ByteRecord,
    record: &ByteRecord,
) -> Result<(), ReadError> {
    let (found, expected) = (record.len(), header.len());
    if found < expected {
        let missing = String::from_utf8_lossy(header.get(found).unwrap_or_default());
        return Err(ReadError::field(
            path,
            missing.trim(),
            format!("line {line}: the row ends after {found} of {expected} fields"),
        ));
    }
    if found > expected {
        return Err(ReadError::field(
            path,
            ROW_FIELD,
            format!("line {line}: the row has {found} fields but the header has {expected}"),
        ));
    }
    Ok(())
}

/// Writes `header` and `rows` to `path` atomically, quoting only where needed (as pandas does)
/// and ending lines with `\n`.
pub(crate) fn write_rows(
    path: &Path,
    header: &[&str],
    rows: impl IntoIterator<Item = Vec<String>>,
) -> io::Result<()> {
    write_atomically(path, |file| {
        let mut writer = csv::WriterBuilder::new()
            .terminator(csv::Terminator::Any(b'\n'))
            .quote_style(csv::QuoteStyle::Necessary)
            .from_writer(file);
        writer.write_record(header)?;
        for row in rows {
            writer.write_record(&row)?;
        }
        writer.flush()
    })
}
