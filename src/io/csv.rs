//! Small strict CSV helpers shared by the readers: a header matched case-insensitively in any
//! column order, and fields parsed with errors that name the file, line and column.
//!
//! The formats are plain comma-separated numbers without quoting, so a line split is all that
//! is needed; the `csv` crate would add quoting rules none of these files use.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// A longer line is not a line of these formats (likely a binary file): refused, not buffered.
pub const MAX_LINE: u64 = 1 << 16;

/// Reads a CSV file line by line; blank lines and lines starting with `#` are skipped. Lines
/// are at most [`MAX_LINE`] bytes of UTF-8; a byte-order mark before the header is dropped.
pub struct CsvLines {
    path: PathBuf,
    reader: BufReader<File>,
    bytes: Vec<u8>,
    line_number: u64,
}

impl CsvLines {
    /// Opens a regular file (a pipe or a directory is refused, [`super::input::open_regular`]).
    pub fn open(path: &Path) -> Result<CsvLines> {
        let (file, _) = super::input::open_regular(path, "a CSV file")?;
        Ok(CsvLines {
            path: path.to_path_buf(),
            reader: BufReader::with_capacity(1 << 20, file),
            bytes: Vec::new(),
            line_number: 0,
        })
    }

    /// Opens the file and matches its first line against the `required` and `optional`
    /// columns ([`Columns::parse`]); an empty file is an error that names the header wanted.
    pub fn with_header(
        path: &Path,
        required: &[&str],
        optional: &[&str],
    ) -> Result<(CsvLines, Columns)> {
        let mut lines = CsvLines::open(path)?;
        let Some((_, header)) = lines.next_line()? else {
            return Err(Error::file(
                path,
                format!("empty: expected a header {}", required.join(",")),
            ));
        };
        let cols = Columns::parse(path, header, required, optional)?;
        Ok((lines, cols))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next non-empty, non-comment line, trimmed, with its 1-based number; None at the end.
    pub fn next_line(&mut self) -> Result<Option<(u64, &str)>> {
        loop {
            self.bytes.clear();
            let n = (&mut self.reader)
                .take(MAX_LINE + 1)
                .read_until(b'\n', &mut self.bytes)
                .map_err(|e| Error::io(&self.path, e))?;
            if n == 0 {
                return Ok(None);
            }
            self.line_number += 1;
            if n as u64 > MAX_LINE {
                return Err(Error::record(
                    &self.path,
                    self.line_number,
                    "line",
                    format!("is longer than {MAX_LINE} bytes: this is not a CSV file"),
                ));
            }
            let line = super::input::utf8(&self.path, &self.bytes, self.line_number)?;
            let line = if self.line_number == 1 {
                line.strip_prefix('\u{feff}').unwrap_or(line)
            } else {
                line
            };
            let t = line.trim();
            if !t.is_empty() && !t.starts_with('#') {
                // Borrow again, from self.bytes, past the checks.
                let start = t.as_ptr() as usize - self.bytes.as_ptr() as usize;
                let t = std::str::from_utf8(&self.bytes[start..start + t.len()])
                    .expect("checked above");
                return Ok(Some((self.line_number, t)));
            }
        }
    }
}

/// Where each wanted column sits in the header.
#[derive(Debug, Clone)]
pub struct Columns {
    /// Column index per wanted name (None for an absent optional column).
    pub index: Vec<Option<usize>>,
    /// Number of columns in the header.
    pub width: usize,
}

impl Columns {
    /// Matches `header` against `required` then `optional` names (case-insensitive, trimmed).
    /// `index` lists required names first, then optional ones, in the order given.
    pub fn parse(
        path: &Path,
        header: &str,
        required: &[&str],
        optional: &[&str],
    ) -> Result<Columns> {
        let names: Vec<String> = header
            .split(',')
            .map(|s| s.trim().to_ascii_lowercase())
            .collect();
        let find = |want: &str| names.iter().position(|n| n == want);
        let missing: Vec<&str> = required
            .iter()
            .copied()
            .filter(|r| find(r).is_none())
            .collect();
        if !missing.is_empty() {
            return Err(Error::file(
                path,
                format!(
                    "line 1: missing column(s) {} (found: {}; required: {}; optional: {})",
                    missing.join(", "),
                    names.join(", "),
                    required.join(", "),
                    optional.join(", ")
                ),
            ));
        }
        Ok(Columns {
            index: required.iter().chain(optional).map(|w| find(w)).collect(),
            width: names.len(),
        })
    }
}

/// Splits a data line into exactly `width` trimmed fields, or says how many it holds.
pub fn split_fields<'a>(
    path: &Path,
    line_number: u64,
    line: &'a str,
    width: usize,
) -> Result<Vec<&'a str>> {
    let out: Vec<&str> = line.split(',').map(str::trim).collect();
    if out.len() != width {
        return Err(Error::record(
            path,
            line_number,
            "(row)",
            format!(
                "holds {} fields but the header has {width} columns",
                out.len()
            ),
        ));
    }
    Ok(out)
}

/// Parses one numeric field.
pub fn parse_f64(path: &Path, line_number: u64, field: &str, s: &str) -> Result<f64> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(Error::record(
            path,
            line_number,
            field,
            format!("'{s}' is not a finite number"),
        )),
    }
}

/// Parses one unsigned integer field that must fit `max`.
pub fn parse_uint(path: &Path, line_number: u64, field: &str, s: &str, max: u64) -> Result<u64> {
    match s.parse::<u64>() {
        Ok(v) if v <= max => Ok(v),
        _ => Err(Error::record(
            path,
            line_number,
            field,
            format!("'{s}' is not a whole number from 0 to {max}"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines_of(bytes: &[u8]) -> Result<Vec<(u64, String)>> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.csv");
        std::fs::write(&p, bytes).unwrap();
        let mut lines = CsvLines::open(&p)?;
        let mut out = Vec::new();
        while let Some((n, l)) = lines.next_line()? {
            out.push((n, l.to_string()));
        }
        Ok(out)
    }

    #[test]
    fn a_bom_is_dropped_from_the_first_line_only() {
        let got = lines_of("\u{feff}a,b\r\n# c\n\n1,2\n\u{feff}3\n".as_bytes()).unwrap();
        assert_eq!(
            got,
            [
                (1, "a,b".into()),
                (4, "1,2".into()),
                (5, "\u{feff}3".into())
            ]
        );
    }

    #[test]
    fn bad_text_is_named_by_line_once() {
        match lines_of(b"a,b\n1,2\n3,\xff\n").unwrap_err() {
            Error::Record {
                record, message, ..
            } => {
                assert_eq!(record, 3);
                assert_eq!(message.matches("UTF-8").count(), 1, "{message}");
            }
            e => panic!("{e}"),
        }
        let long = vec![b'1'; MAX_LINE as usize + 10];
        let msg = lines_of(&long).unwrap_err().to_string();
        assert!(
            msg.contains("line 1") && msg.contains("longer than"),
            "{msg}"
        );
    }
}
