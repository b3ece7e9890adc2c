//! The CSV observation form: header `time,range,scan_angle` and optionally
//! `return_number,number_of_returns,intensity` (s, m, recorded degrees), any column order.

use std::io::Write;
use std::path::Path;

use super::{Pulse, PulseCheck};
use crate::io::atomic::AtomicFile;
use crate::io::csv::{Columns, CsvLines, parse_f64, parse_uint, split_fields};
use crate::{Error, Result};

const REQUIRED: [&str; 3] = ["time", "range", "scan_angle"];
const OPTIONAL: [&str; 3] = ["return_number", "number_of_returns", "intensity"];

/// Streams CSV records.
pub struct CsvReader {
    lines: CsvLines,
    columns: Columns,
    pub(super) check: PulseCheck,
}

impl CsvReader {
    pub fn open(path: &Path) -> Result<CsvReader> {
        let mut lines = CsvLines::open(path)?;
        let header = lines
            .next_line()?
            .map(|(_, h)| h)
            .ok_or_else(|| {
                Error::file(
                    path,
                    "empty file: expected a header line `time,range,scan_angle[,return_number,number_of_returns,intensity]`",
                )
            })?
            .to_string();
        let columns = Columns::parse(path, &header, &REQUIRED, &OPTIONAL)?;
        Ok(CsvReader {
            lines,
            columns,
            check: PulseCheck::default(),
        })
    }

    /// Appends up to `max` records to `out`; returns how many.
    pub fn read_chunk(&mut self, out: &mut Vec<Pulse>, max: usize) -> Result<usize> {
        let path = self.lines.path().to_path_buf();
        let idx = self.columns.index.clone();
        let width = self.columns.width;
        let mut n = 0;
        while n < max {
            let Some((ln, line)) = self.lines.next_line()? else {
                break;
            };
            let fields = split_fields(&path, ln, line, width)?;
            let num = |k: usize| parse_f64(&path, ln, REQUIRED[k], fields[idx[k].unwrap()]);
            let int = |k: usize, max: u64, default: u64| match idx[3 + k] {
                Some(i) => parse_uint(&path, ln, OPTIONAL[k], fields[i], max),
                None => Ok(default),
            };
            let p = Pulse {
                time: num(0)?,
                range: num(1)?,
                scan_angle_deg: num(2)?,
                along_track_deg: 0.0,
                return_number: int(0, 15, 1)? as u8,
                number_of_returns: int(1, 15, 1)? as u8,
                intensity: int(2, 65535, 0)? as u16,
            };
            self.check.pulse(&path, ln, &p)?;
            out.push(p);
            n += 1;
        }
        Ok(n)
    }
}

/// Writes records as CSV with all six columns; values print in Rust's shortest round-trip form.
pub fn write(path: &Path, pulses: &[Pulse]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    let io = |e| Error::io(path, e);
    writeln!(
        f,
        "time,range,scan_angle,return_number,number_of_returns,intensity"
    )
    .map_err(io)?;
    for p in pulses {
        writeln!(
            f,
            "{},{},{},{},{},{}",
            p.time, p.range, p.scan_angle_deg, p.return_number, p.number_of_returns, p.intensity
        )
        .map_err(io)?;
    }
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn read_all(path: &Path) -> Result<Vec<Pulse>> {
        let mut r = CsvReader::open(path)?;
        let mut out = Vec::new();
        while r.read_chunk(&mut out, 7)? > 0 {}
        Ok(out)
    }

    #[test]
    fn any_column_order_case_and_optional_columns() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("o.csv");
        std::fs::write(
            &p,
            "# comment\n Scan_Angle , TIME,range\n\n1.5, 10.0, 1200.25\n-2,10.5,1300\n",
        )
        .unwrap();
        let v = read_all(&p).unwrap();
        assert_eq!(v.len(), 2);
        assert_eq!(v[0].scan_angle_deg, 1.5);
        assert_eq!(v[1].time, 10.5);
        assert_eq!(
            (v[1].return_number, v[1].number_of_returns, v[1].intensity),
            (1, 1, 0)
        );
    }

    #[test]
    fn non_number_names_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("o.csv");
        std::fs::write(&p, "time,range,scan_angle\n1,2,3\n2,abc,3\n").unwrap();
        let err = read_all(&p).unwrap_err().to_string();
        assert!(
            err.contains("line 3") && err.contains("'range'") && err.contains("'abc'"),
            "{err}"
        );
        std::fs::write(&p, "time,scan_angle\n1,2\n").unwrap();
        let err = read_all(&p).unwrap_err().to_string();
        assert!(err.contains("missing column(s) range"), "{err}");
        std::fs::write(&p, "time,range,scan_angle,return_number\n1,2,3,16\n").unwrap();
        let err = read_all(&p).unwrap_err().to_string();
        assert!(err.contains("return_number"), "{err}");
    }

    proptest! {
        #[test]
        fn any_text_gives_ok_or_err_never_a_panic(body in "[0-9a-z,.\\-\n #e]{0,300}") {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("f.csv");
            std::fs::write(&p, format!("time,range,scan_angle,intensity\n{body}")).unwrap();
            let _ = read_all(&p);
            std::fs::write(&p, &body).unwrap();
            let _ = read_all(&p);
        }
    }
}
