//! CSV trajectory: `time,latitude,longitude,height,roll,pitch,heading` (s, degrees, m, degrees;
//! heading true, any range), optionally `sigma_north,sigma_east,sigma_down` (m) with
//! `sigma_roll,sigma_pitch,sigma_heading` (degrees). Column names are matched
//! case-insensitively in any order and unknown columns are ignored; empty lines and lines
//! starting with `#` are skipped. Hand-written: the format is too small for a CSV crate to earn
//! its place, and the errors here name line and column in the project's own terms.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;

use super::stream::WindowFilter;
use super::{Checker, Columns, Epoch, TimeWindow, Trajectory, finite};
use crate::{Error, Result};

/// The required columns, in the order they are written.
const REQUIRED: [&str; 7] = [
    "time",
    "latitude",
    "longitude",
    "height",
    "roll",
    "pitch",
    "heading",
];
/// The optional sigma columns: position (m), then attitude (degrees). All six or none.
const SIGMA: [&str; 6] = [
    "sigma_north",
    "sigma_east",
    "sigma_down",
    "sigma_roll",
    "sigma_pitch",
    "sigma_heading",
];
/// A longer line is not a trajectory line (likely a binary file): refuse it rather than buffer it.
const MAX_LINE: u64 = 1 << 16;

/// Reads a CSV trajectory, keeping only `window` (plus one epoch either side) when given. Sigma
/// columns become the trajectory's [`Accuracy`](super::Accuracy) on its own time base.
pub fn read(path: &Path, window: Option<TimeWindow>) -> Result<Trajectory> {
    let (file, _) = crate::io::input::open_regular(path, "the CSV trajectory")?;
    let mut lines = Lines {
        reader: BufReader::with_capacity(1 << 16, file),
        path,
        buf: Vec::new(),
        number: 0,
    };
    let header = loop {
        match lines.next_line()? {
            Some((_, line)) if is_data(line) => break line.to_string(),
            Some(_) => {}
            None => {
                return Err(Error::file(
                    path,
                    format!(
                        "holds no header line; a CSV trajectory starts with `{}`",
                        REQUIRED.join(",")
                    ),
                ));
            }
        }
    };
    let layout = Layout::parse(path, &header)?;

    let mut filter = WindowFilter::new(window)?;
    let mut check = Checker::new(path);
    let mut columns = Columns::default();
    while let Some((n, line)) = lines.next_line()? {
        if !is_data(line) {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != layout.width {
            let field = layout
                .names
                .get(fields.len())
                .map_or("line", String::as_str);
            return Err(Error::record(
                path,
                n,
                field,
                format!(
                    "the line has {} values but the header has {} columns",
                    fields.len(),
                    layout.width
                ),
            ));
        }
        let value = |k: usize| {
            let name = REQUIRED_OR_SIGMA[k];
            let text = fields[layout.index[k]].trim();
            match text.parse::<f64>() {
                Ok(v) => finite(path, n, name, v),
                Err(_) if text.is_empty() => Err(Error::record(path, n, name, "is empty")),
                Err(_) => Err(Error::record(
                    path,
                    n,
                    name,
                    format!("'{text}' is not a number"),
                )),
            }
        };
        let time = check.time(n, value(0)?)?;
        let lat = value(1)?;
        check.latitude(n, lat.to_radians(), &format!("{lat}°"))?;
        let mut rest = [0.0; 5];
        for (x, k) in rest.iter_mut().zip(2..) {
            *x = value(k)?;
        }
        let [lon, height, roll, pitch, heading] = rest;
        let sigma = if layout.has_sigma {
            let mut v = [0.0; 6];
            for (k, x) in v.iter_mut().enumerate() {
                *x = check.sigma(n, SIGMA[k], value(7 + k)?)?;
            }
            Some((
                [v[0], v[1], v[2]],
                [v[3].to_radians(), v[4].to_radians(), v[5].to_radians()],
            ))
        } else {
            None
        };
        let epoch = Epoch {
            time,
            lat: lat.to_radians(),
            lon: lon.to_radians(),
            height,
            roll: roll.to_radians(),
            pitch: pitch.to_radians(),
            heading: heading.to_radians(),
            sigma,
        };
        if !filter.offer(time, epoch, |e| columns.push(e)) {
            break;
        }
    }
    filter.finish(|e| columns.push(e));
    columns.finish(path, window)
}

/// All the column names a value can be looked up by, required then sigma.
const REQUIRED_OR_SIGMA: [&str; 13] = [
    REQUIRED[0],
    REQUIRED[1],
    REQUIRED[2],
    REQUIRED[3],
    REQUIRED[4],
    REQUIRED[5],
    REQUIRED[6],
    SIGMA[0],
    SIGMA[1],
    SIGMA[2],
    SIGMA[3],
    SIGMA[4],
    SIGMA[5],
];

fn is_data(line: &str) -> bool {
    let t = line.trim();
    !t.is_empty() && !t.starts_with('#')
}

/// Where each known column sits in a line.
struct Layout {
    /// Field index of each of [`REQUIRED_OR_SIGMA`] (sigma entries meaningful when `has_sigma`).
    index: [usize; 13],
    has_sigma: bool,
    /// Fields per line.
    width: usize,
    /// The header's names as given (trimmed), for messages.
    names: Vec<String>,
}

impl Layout {
    fn parse(path: &Path, header: &str) -> Result<Layout> {
        let names: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        let mut index = [None; 13];
        for (i, name) in names.iter().enumerate() {
            let lower = name.to_ascii_lowercase();
            if let Some(k) = REQUIRED_OR_SIGMA.iter().position(|&c| c == lower) {
                if index[k].is_some() {
                    return Err(Error::file(
                        path,
                        format!("column '{lower}' appears twice in the header; keep one"),
                    ));
                }
                index[k] = Some(i);
            }
        }
        let found = names.join(",");
        let missing: Vec<&str> = REQUIRED
            .iter()
            .zip(&index)
            .filter(|(_, i)| i.is_none())
            .map(|(c, _)| *c)
            .collect();
        if !missing.is_empty() {
            return Err(Error::file(
                path,
                format!(
                    "the header lacks column(s) {}: it has `{found}`, a CSV trajectory needs \
                     `{}` (s, degrees, m, degrees; heading true) and may add `{}` (m, m, m, \
                     degrees, degrees, degrees)",
                    missing.join(","),
                    REQUIRED.join(","),
                    SIGMA.join(",")
                ),
            ));
        }
        let sigma_present = index[7..].iter().filter(|i| i.is_some()).count();
        if sigma_present != 0 && sigma_present != SIGMA.len() {
            let lacking: Vec<&str> = SIGMA
                .iter()
                .zip(&index[7..])
                .filter(|(_, i)| i.is_none())
                .map(|(c, _)| *c)
                .collect();
            return Err(Error::file(
                path,
                format!(
                    "the header has some sigma columns but lacks {}: give all six of `{}` or \
                     none (then the sensor file's defaults apply)",
                    lacking.join(","),
                    SIGMA.join(",")
                ),
            ));
        }
        Ok(Layout {
            index: index.map(|i| i.unwrap_or(0)),
            has_sigma: sigma_present == SIGMA.len(),
            width: names.len(),
            names,
        })
    }
}

/// Lines of bounded length, numbered from 1, as UTF-8.
struct Lines<'p> {
    reader: BufReader<File>,
    path: &'p Path,
    buf: Vec<u8>,
    number: u64,
}

impl Lines<'_> {
    /// The next line and its number.
    fn next_line(&mut self) -> Result<Option<(u64, &str)>> {
        self.buf.clear();
        let read = (&mut self.reader)
            .take(MAX_LINE + 1)
            .read_until(b'\n', &mut self.buf)
            .map_err(|e| Error::io(self.path, e))?;
        if read == 0 {
            return Ok(None);
        }
        self.number += 1;
        if self.buf.len() as u64 > MAX_LINE {
            return Err(Error::record(
                self.path,
                self.number,
                "line",
                format!(
                    "is longer than {MAX_LINE} bytes: this is not a CSV trajectory (an SBET \
                     should not be named .csv)"
                ),
            ));
        }
        let number = self.number;
        std::str::from_utf8(&self.buf)
            .map(|l| {
                // A byte-order mark, as some spreadsheet exports write, is not part of the header.
                let l = if number == 1 {
                    l.trim_start_matches('\u{feff}')
                } else {
                    l
                };
                Some((number, l))
            })
            .map_err(|_| {
                Error::record(
                    self.path,
                    self.number,
                    "line",
                    "is not UTF-8 text: this is not a CSV trajectory (an SBET should not be \
                 named .csv)",
                )
            })
    }
}

/// Writes `trajectory` as CSV, atomically (temporary file, then rename): angles in degrees,
/// heading in [0°, 360°), values in the shortest form that reads back to the same f64. The
/// sigma columns are written when the accuracy is on the trajectory's own time base.
pub fn write(path: &Path, trajectory: &Trajectory) -> Result<()> {
    let t = trajectory;
    let n = t.len();
    let columns = [&t.lat, &t.lon, &t.height, &t.roll, &t.pitch, &t.heading];
    if columns.iter().any(|c| c.len() != n) {
        return Err(Error::Internal(format!(
            "cannot write {}: the trajectory's columns differ in length",
            path.display()
        )));
    }
    let sigma = t
        .accuracy
        .as_ref()
        .filter(|a| a.time == t.time && a.position.len() == n && a.attitude.len() == n);
    crate::io::atomic::write_with(path, |w| {
        write!(w, "{}", REQUIRED.join(","))?;
        if sigma.is_some() {
            write!(w, ",{}", SIGMA.join(","))?;
        }
        writeln!(w)?;
        for i in 0..n {
            write!(
                w,
                "{},{},{},{},{},{},{}",
                t.time[i],
                t.lat[i].to_degrees(),
                t.lon[i].to_degrees(),
                t.height[i],
                t.roll[i].to_degrees(),
                t.pitch[i].to_degrees(),
                t.heading[i].to_degrees().rem_euclid(360.0)
            )?;
            if let Some(a) = sigma {
                let [n, e, d] = a.position[i];
                let [r, p, h] = a.attitude[i].map(f64::to_degrees);
                write!(w, ",{n},{e},{d},{r},{p},{h}")?;
            }
            writeln!(w)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::super::Accuracy;
    use super::*;
    use std::fs;

    fn read_str(text: &str) -> Result<Trajectory> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        fs::write(&p, text).unwrap();
        read(&p, None)
    }

    fn record_error(text: &str) -> (u64, String, String) {
        match read_str(text).unwrap_err() {
            Error::Record {
                record,
                field,
                message,
                ..
            } => (record, field, message),
            e => panic!("{e}"),
        }
    }

    #[test]
    fn columns_in_any_order_and_case_with_comments_blanks_and_extras() {
        let text = "\u{feff}# exported by hand\n\
                    \n\
                    Heading , PITCH,roll,height,longitude,latitude,TIME,quality\r\n\
                    359.9, 1, -2, 1000, 9, 45, 10.0, good\r\n\
                    # a comment between epochs\n\
                    \n\
                    0.1, 1, -2, 1002, 9.001, 45.001, 11.0, good\r\n\
                    -0.5, 1, -2, 1002, 9.001, 45.001, 12.0, ok\n";
        let t = read_str(text).unwrap();
        assert_eq!(t.time, [10.0, 11.0, 12.0]);
        assert_eq!(t.lat[1], 45.001f64.to_radians());
        assert_eq!(t.height, [1000.0, 1002.0, 1002.0]);
        assert_eq!(t.roll[0], (-2f64).to_radians());
        // 359.9°, 0.1°, −0.5° → 359.9°, 360.1°, 359.5°: unwrapped, continuous.
        let deg: Vec<f64> = t.heading.iter().map(|h| h.to_degrees()).collect();
        assert!((deg[0] - 359.9).abs() < 1e-9 && (deg[1] - 360.1).abs() < 1e-9);
        assert!((deg[2] - 359.5).abs() < 1e-9, "{deg:?}");
        assert!(t.accuracy.is_none());
    }

    #[test]
    fn sigma_columns_become_the_accuracy_and_round_trip() {
        let text = "time,latitude,longitude,height,roll,pitch,heading,\
                    sigma_down,sigma_east,sigma_north,sigma_roll,sigma_pitch,sigma_heading\n\
                    1,45,9,100,0,0,90,0.08,0.05,0.04,0.005,0.006,0.02\n\
                    2,45,9,100,0,0,90,0.09,0.05,0.04,0.005,0.006,0.03\n";
        let t = read_str(text).unwrap();
        let a = t.accuracy.as_ref().unwrap();
        assert_eq!(a.time, t.time);
        assert_eq!(a.position[1], [0.04, 0.05, 0.09]);
        assert_eq!(a.attitude[0][1], 0.006f64.to_radians());

        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.csv");
        write(&p, &t).unwrap();
        let back = read(&p, None).unwrap();
        assert_eq!(back.time, t.time);
        let b = back.accuracy.as_ref().unwrap();
        assert_eq!(b.position, a.position);
        for (x, y) in b.attitude.iter().flatten().zip(a.attitude.iter().flatten()) {
            assert!((x - y).abs() < 1e-18);
        }
        for (x, y) in back.lat.iter().zip(&t.lat) {
            assert!((x - y).abs() < 1e-15);
        }

        // Accuracy on another time base is not written as columns.
        let mut other = t.clone();
        other.accuracy = Some(Accuracy {
            time: vec![1.5],
            position: vec![[0.0; 3]],
            attitude: vec![[0.0; 3]],
        });
        write(&p, &other).unwrap();
        assert!(read(&p, None).unwrap().accuracy.is_none());
    }

    proptest::proptest! {
        /// A trajectory written as CSV reads back as the same trajectory (to rounding of the
        /// degree conversion), whatever the heading range.
        #[test]
        fn written_trajectories_read_back(
            steps in proptest::collection::vec(
                (1e-3f64..10.0, -89.0f64..89.0, -180.0f64..180.0, -500.0f64..9000.0,
                 -60.0f64..60.0, -30.0f64..30.0, -720.0f64..720.0), 2..30),
            with_sigma in proptest::bool::ANY,
        ) {
            let mut text = String::from("time,latitude,longitude,height,roll,pitch,heading");
            if with_sigma {
                text += ",sigma_north,sigma_east,sigma_down,sigma_roll,sigma_pitch,sigma_heading";
            }
            text += "\n";
            let mut time = 1e5;
            for (dt, lat, lon, h, r, p, hd) in &steps {
                time += dt;
                text += &format!("{time},{lat},{lon},{h},{r},{p},{hd}");
                if with_sigma {
                    text += &format!(",{},0.1,0.2,{},0.01,0.02", dt / 10.0, lat.abs() / 100.0);
                }
                text += "\n";
            }
            let first = read_str(&text).unwrap();
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("back.csv");
            write(&path, &first).unwrap();
            let back = read(&path, None).unwrap();
            proptest::prop_assert_eq!(&back.time, &first.time);
            proptest::prop_assert_eq!(back.accuracy.is_some(), with_sigma);
            let columns = |t: &Trajectory| {
                [t.lat.clone(), t.lon.clone(), t.height.clone(), t.roll.clone(),
                 t.pitch.clone(), t.heading.clone()]
            };
            for (a, b) in columns(&back).iter().zip(columns(&first)) {
                for (x, y) in a.iter().zip(&b) {
                    proptest::prop_assert!((x - y).abs() <= 1e-12 * y.abs().max(1.0), "{x} {y}");
                }
            }
        }
    }

    #[test]
    fn errors_name_line_and_column() {
        let h = "time,latitude,longitude,height,roll,pitch,heading\n";
        let (line, field, msg) =
            record_error(&format!("{h}1,45,9,100,0,0,0\n2,45,abc,100,0,0,0\n"));
        assert_eq!(
            (line, field.as_str(), msg.as_str()),
            (3, "longitude", "'abc' is not a number")
        );
        let (line, field, msg) =
            record_error(&format!("# c\n{h}1,45,9,100,0,0,0\n1,45,9,100,0,0,0\n"));
        assert_eq!((line, field.as_str()), (4, "time"));
        assert!(msg.contains("strictly increasing"));
        let (line, field, _) = record_error(&format!("{h}1,95,9,100,0,0,0\n2,45,9,100,0,0,0\n"));
        assert_eq!((line, field.as_str()), (2, "latitude"));
        let (line, field, _) = record_error(&format!("{h}1,45,9,100,0,0,nan\n"));
        assert_eq!((line, field.as_str()), (2, "heading"));
        let (line, field, msg) = record_error(&format!("{h}1,45,9,100,0\n"));
        assert_eq!((line, field.as_str()), (2, "pitch"));
        assert!(msg.contains("5 values"), "{msg}");
        let (_, field, msg) = record_error(&format!("{h}1,45,9,,0,0,0\n"));
        assert_eq!((field.as_str(), msg.as_str()), ("height", "is empty"));

        let err = read_str("time,lat,lon,height,roll,pitch,heading\n").unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::File { .. }));
        assert!(
            msg.contains("latitude,longitude") && msg.contains("time,lat,lon"),
            "{msg}"
        );
        let msg = read_str(&h.replace('\n', ",sigma_north\n"))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("sigma_east"), "{msg}");
        assert!(
            read_str("time,time,latitude")
                .unwrap_err()
                .to_string()
                .contains("twice")
        );
        assert!(
            read_str("# only a comment\n")
                .unwrap_err()
                .to_string()
                .contains("header")
        );
        assert!(
            read_str(&format!("{h}1,45,9,100,0,0,0\n"))
                .unwrap_err()
                .to_string()
                .contains("at least 2")
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("binary.csv");
        fs::write(&p, [h.as_bytes(), &[0x80, 0xff, b'\n']].concat()).unwrap();
        let (line, msg) = match read(&p, None) {
            Err(Error::Record {
                record, message, ..
            }) => (record, message),
            other => panic!("{other:?}"),
        };
        assert_eq!(line, 2);
        assert!(msg.contains("UTF-8"), "{msg}");
        fs::write(&p, vec![b'1'; 100_000]).unwrap();
        assert!(
            read(&p, None)
                .unwrap_err()
                .to_string()
                .contains("longer than")
        );
    }
}
