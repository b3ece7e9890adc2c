//! Applanix SBET: records of 17 little-endian f64 (136 bytes), no header.

use std::io::Write;
use std::path::Path;

use super::stream::{Records, WindowFilter};
use super::{Checker, Columns, Epoch, TimeWindow, Trajectory};
use crate::Result;

/// Bytes in one SBET record.
pub const RECORD_SIZE: usize = 136;

/// One SBET record as stored: SI units, angles in radians, vectors in the wander frame/body axes.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SbetRecord {
    /// GPS time (s).
    pub time: f64,
    pub latitude: f64,
    pub longitude: f64,
    /// Ellipsoidal height (m).
    pub height: f64,
    /// Velocity (m/s).
    pub velocity_x: f64,
    pub velocity_y: f64,
    pub velocity_z: f64,
    pub roll: f64,
    pub pitch: f64,
    /// Heading in the wander-azimuth frame; true heading = platform heading − wander.
    pub platform_heading: f64,
    pub wander: f64,
    /// Body acceleration (m/s²).
    pub acceleration_x: f64,
    pub acceleration_y: f64,
    pub acceleration_z: f64,
    /// Body angular rate (rad/s).
    pub angular_rate_x: f64,
    pub angular_rate_y: f64,
    pub angular_rate_z: f64,
}

impl SbetRecord {
    /// The 17 values in file order.
    pub fn from_values(v: [f64; 17]) -> Self {
        let [
            time,
            latitude,
            longitude,
            height,
            velocity_x,
            velocity_y,
            velocity_z,
            roll,
            pitch,
            platform_heading,
            wander,
            acceleration_x,
            acceleration_y,
            acceleration_z,
            angular_rate_x,
            angular_rate_y,
            angular_rate_z,
        ] = v;
        SbetRecord {
            time,
            latitude,
            longitude,
            height,
            velocity_x,
            velocity_y,
            velocity_z,
            roll,
            pitch,
            platform_heading,
            wander,
            acceleration_x,
            acceleration_y,
            acceleration_z,
            angular_rate_x,
            angular_rate_y,
            angular_rate_z,
        }
    }

    /// The 17 values in file order.
    pub fn values(&self) -> [f64; 17] {
        [
            self.time,
            self.latitude,
            self.longitude,
            self.height,
            self.velocity_x,
            self.velocity_y,
            self.velocity_z,
            self.roll,
            self.pitch,
            self.platform_heading,
            self.wander,
            self.acceleration_x,
            self.acceleration_y,
            self.acceleration_z,
            self.angular_rate_x,
            self.angular_rate_y,
            self.angular_rate_z,
        ]
    }

    /// True heading (MODEL.md §4): platform heading − wander angle.
    pub fn true_heading(&self) -> f64 {
        self.platform_heading - self.wander
    }
}

/// Reads an SBET into a [`Trajectory`] (no accuracy), keeping only `window` (plus one epoch
/// either side) when given. Checks the fields it uses: finite, latitude within ±π/2, time
/// strictly increasing.
pub fn read(path: &Path, window: Option<TimeWindow>) -> Result<Trajectory> {
    let mut records = Records::<17>::open(path, "SBET", window)?;
    let mut filter = WindowFilter::new(window)?;
    let mut check = Checker::new(path);
    let mut columns = Columns::default();
    while let Some((n, values)) = records.next_record()? {
        let r = SbetRecord::from_values(values);
        let time = check.time(n, r.time)?;
        let lat = check.finite(n, "latitude", r.latitude)?;
        check.latitude(n, lat, &format!("{lat} rad"))?;
        let epoch = Epoch {
            time,
            lat,
            lon: check.finite(n, "longitude", r.longitude)?,
            height: check.finite(n, "height", r.height)?,
            roll: check.finite(n, "roll", r.roll)?,
            pitch: check.finite(n, "pitch", r.pitch)?,
            heading: check.finite(n, "platform_heading", r.platform_heading)?
                - check.finite(n, "wander", r.wander)?,
            sigma: None,
        };
        if !filter.offer(time, epoch, |e| columns.push(e)) {
            break;
        }
    }
    filter.finish(|e| columns.push(e));
    columns.finish(path, window)
}

/// The first and last record times, from two reads whatever the file's size.
pub fn span(path: &Path) -> Result<(f64, f64)> {
    use std::io::{Read, Seek, SeekFrom};
    let (mut f, len) = crate::io::input::open_regular(path, "the SBET file")?;
    let size = RECORD_SIZE as u64;
    if len < size || len % size != 0 {
        // The checked reader words the error.
        Records::<17>::open(path, "SBET", None)?;
        return Err(crate::Error::file(path, "holds no complete SBET record"));
    }
    let mut time_at = |offset: u64| -> std::io::Result<f64> {
        let mut b = [0u8; 8];
        f.seek(SeekFrom::Start(offset))?;
        f.read_exact(&mut b)?;
        Ok(f64::from_le_bytes(b))
    };
    let first = time_at(0).map_err(|e| crate::Error::io(path, e))?;
    let last = time_at(len - size).map_err(|e| crate::Error::io(path, e))?;
    Ok((first, last))
}

/// All records as stored, unchecked (for inspection and tests; [`read`] is the checked path).
pub fn read_records(path: &Path) -> Result<Vec<SbetRecord>> {
    let mut records = Records::<17>::open(path, "SBET", None)?;
    let mut out = Vec::new();
    while let Some((_, values)) = records.next_record()? {
        out.push(SbetRecord::from_values(values));
    }
    Ok(out)
}

/// Writes `records` as an SBET, atomically (temporary file, then rename).
pub fn write(path: &Path, records: impl IntoIterator<Item = SbetRecord>) -> Result<()> {
    crate::io::atomic::write_with(path, |w| {
        for r in records {
            for v in r.values() {
                w.write_all(&v.to_le_bytes())?;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::sample_sbet;
    use super::*;
    use crate::Error;
    use std::f64::consts::TAU;
    use std::fs;

    #[test]
    fn records_round_trip_bit_exactly_and_headings_come_out_true_and_unwrapped() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.out");
        let records = sample_sbet(30);
        sbet_write(&p, &records);
        assert_eq!(fs::metadata(&p).unwrap().len(), 30 * RECORD_SIZE as u64);
        assert_eq!(read_records(&p).unwrap(), records);

        let t = read(&p, None).unwrap();
        assert_eq!(t.len(), 30);
        assert_eq!(t.time[3], records[3].time);
        assert_eq!(t.lat[3], records[3].latitude);
        // First heading 350° in [0, 2π); then continuous through 360° up to 408°.
        assert!((t.heading[0] - 350f64.to_radians()).abs() < 1e-12);
        assert!((t.heading[29] - 408f64.to_radians()).abs() < 1e-12);
        for w in t.heading.windows(2) {
            assert!((w[1] - w[0] - 2f64.to_radians()).abs() < 1e-12);
        }
        for (h, r) in t.heading.iter().zip(&records) {
            let d = h - r.true_heading();
            assert!((d - TAU * (d / TAU).round()).abs() < 1e-12);
        }
    }

    fn sbet_write(p: &Path, records: &[SbetRecord]) {
        write(p, records.iter().copied()).unwrap();
    }

    proptest::proptest! {
        /// Any 17 values, NaN payloads included, come back bit for bit.
        #[test]
        fn any_records_round_trip_bit_exactly(
            values in proptest::collection::vec(
                proptest::array::uniform17(proptest::num::f64::ANY),
                0..20,
            ),
        ) {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("any.out");
            write(&p, values.iter().map(|&v| SbetRecord::from_values(v))).unwrap();
            let back: Vec<[u64; 17]> =
                read_records(&p).unwrap().iter().map(|r| r.values().map(f64::to_bits)).collect();
            let want: Vec<[u64; 17]> = values.iter().map(|v| v.map(f64::to_bits)).collect();
            proptest::prop_assert_eq!(back, want);
        }
    }

    #[test]
    fn a_window_reads_only_the_part_it_needs() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.out");
        let mut records = sample_sbet(1000);
        // Garbage far before the window is never read: the window start is found by seeking.
        records[100].latitude = f64::NAN;
        sbet_write(&p, &records);
        let w = TimeWindow {
            start: 1500.0,
            end: 1600.0,
        };
        let t = read(&p, Some(w)).unwrap();
        assert_eq!(t.span(), (1499.0, 1601.0));
        assert_eq!(t.len(), 103);
        assert!(read(&p, None).is_err());
    }

    #[test]
    fn bad_files_give_errors_that_say_where_and_what_to_do() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.out");
        let records = sample_sbet(5);

        let mut bytes: Vec<u8> = records
            .iter()
            .flat_map(|r| r.values())
            .flat_map(f64::to_le_bytes)
            .collect();
        bytes.truncate(bytes.len() - 10);
        fs::write(&p, &bytes).unwrap();
        let err = read(&p, None).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::File { .. }), "{msg}");
        assert!(
            msg.contains("670 bytes") && msg.contains("136-byte"),
            "{msg}"
        );
        assert!(msg.contains("truncated"), "{msg}");

        let expect = |records: &[SbetRecord], record: u64, field: &str| {
            sbet_write(&p, records);
            match read(&p, None).unwrap_err() {
                Error::Record {
                    record: r,
                    field: f,
                    message,
                    ..
                } => {
                    assert_eq!((r, f.as_str()), (record, field), "{message}");
                    message
                }
                e => panic!("{e}"),
            }
        };
        let mut r = records.clone();
        r[2].time = r[1].time;
        assert!(expect(&r, 3, "time").contains("strictly increasing"));
        let mut r = records.clone();
        r[3].height = f64::INFINITY;
        assert!(expect(&r, 4, "height").contains("not a finite number"));
        let mut r = records.clone();
        r[0].latitude = 45.0;
        assert!(expect(&r, 1, "latitude").contains("units"));
        let mut r = records.clone();
        r[4].wander = f64::NAN;
        expect(&r, 5, "wander");

        sbet_write(&p, &records[..1]);
        assert!(
            read(&p, None)
                .unwrap_err()
                .to_string()
                .contains("at least 2")
        );
        let err = read(&dir.path().join("missing.out"), None).unwrap_err();
        assert!(matches!(err, Error::Io { .. }));
    }
}
