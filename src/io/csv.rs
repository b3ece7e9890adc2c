//! Small strict CSV helpers shared by the readers: a header matched case-insensitively in any
//! column order, and fields parsed with errors that name the file, line and column.
//!
//! The formats are plain comma-separated numbers without quoting, so a line split is all that
//! is needed; the `csv` crate would add quoting rules none of these files use.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// Reads a CSV file line by line; blank lines and lines starting with `#` are skipped.
pub struct CsvLines {
    path: PathBuf,
    reader: BufReader<File>,
    line: String,
    line_number: u64,
}

impl CsvLines {
    pub fn open(path: &Path) -> Result<CsvLines> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        Ok(CsvLines {
            path: path.to_path_buf(),
            reader: BufReader::with_capacity(1 << 20, file),
            line: String::new(),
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
            self.line.clear();
            let n = self
                .reader
                .read_line(&mut self.line)
                .map_err(|e| Error::io(&self.path, e))?;
            if n == 0 {
                return Ok(None);
            }
            self.line_number += 1;
            let t = self.line.trim();
            if !t.is_empty() && !t.starts_with('#') {
                // Re-borrow the trimmed slice from self.line.
                let start = self.line.len() - self.line.trim_start().len();
                let end = start + t.len();
                return Ok(Some((self.line_number, &self.line[start..end])));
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
