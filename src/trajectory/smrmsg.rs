//! Applanix smrmsg accuracy file: records of 10 little-endian f64 (80 bytes), no header.

use std::io::Write;
use std::path::Path;

use super::stream::{Records, WindowFilter};
use super::{Accuracy, Checker, TimeWindow};
use crate::{Error, Result};

/// Bytes in one smrmsg record.
pub const RECORD_SIZE: usize = 80;

/// One smrmsg record as stored: RMS (1σ) values.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SmrmsgRecord {
    /// GPS time (s), the trajectory's time base.
    pub time: f64,
    /// Position RMS north, east, down (m).
    pub north: f64,
    pub east: f64,
    pub down: f64,
    /// Velocity RMS north, east, down (m/s).
    pub velocity_north: f64,
    pub velocity_east: f64,
    pub velocity_down: f64,
    /// Attitude RMS (arc-minutes).
    pub roll: f64,
    pub pitch: f64,
    pub heading: f64,
}

impl SmrmsgRecord {
    /// The 10 values in file order.
    pub fn from_values(v: [f64; 10]) -> Self {
        let [
            time,
            north,
            east,
            down,
            velocity_north,
            velocity_east,
            velocity_down,
            roll,
            pitch,
            heading,
        ] = v;
        SmrmsgRecord {
            time,
            north,
            east,
            down,
            velocity_north,
            velocity_east,
            velocity_down,
            roll,
            pitch,
            heading,
        }
    }

    /// The 10 values in file order.
    pub fn values(&self) -> [f64; 10] {
        [
            self.time,
            self.north,
            self.east,
            self.down,
            self.velocity_north,
            self.velocity_east,
            self.velocity_down,
            self.roll,
            self.pitch,
            self.heading,
        ]
    }
}

/// Reads an smrmsg file into an [`Accuracy`] (attitude converted to radians), keeping only
/// `window` (plus one epoch either side) when given. Needs at least one epoch: beyond its ends
/// the accuracy is taken from the nearest epoch.
pub fn read(path: &Path, window: Option<TimeWindow>) -> Result<Accuracy> {
    let mut records = Records::<10>::open(path, "smrmsg", window)?;
    let mut filter = WindowFilter::new(window)?;
    let mut check = Checker::new(path);
    let mut acc = Accuracy::default();
    let mut keep = |(time, position, attitude)| {
        acc.time.push(time);
        acc.position.push(position);
        acc.attitude.push(attitude);
    };
    while let Some((n, values)) = records.next_record()? {
        let r = SmrmsgRecord::from_values(values);
        let time = check.time(n, r.time)?;
        let position = [
            check.sigma(n, "north", r.north)?,
            check.sigma(n, "east", r.east)?,
            check.sigma(n, "down", r.down)?,
        ];
        let attitude = [
            arcmin_to_rad(check.sigma(n, "roll", r.roll)?),
            arcmin_to_rad(check.sigma(n, "pitch", r.pitch)?),
            arcmin_to_rad(check.sigma(n, "heading", r.heading)?),
        ];
        if !filter.offer(time, (time, position, attitude), &mut keep) {
            break;
        }
    }
    filter.finish(keep);
    if acc.time.is_empty() {
        return Err(Error::file(
            path,
            "holds no epochs: an smrmsg accuracy file needs at least one 80-byte record",
        ));
    }
    Ok(acc)
}

fn arcmin_to_rad(v: f64) -> f64 {
    (v / 60.0).to_radians()
}

/// Writes `records` as an smrmsg file, atomically (temporary file, then rename).
pub fn write(path: &Path, records: impl IntoIterator<Item = SmrmsgRecord>) -> Result<()> {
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
    use super::*;
    use std::fs;

    fn sample(n: usize) -> Vec<SmrmsgRecord> {
        (0..n)
            .map(|i| SmrmsgRecord::from_values(std::array::from_fn(|k| (i * 10 + k) as f64)))
            .collect()
    }

    #[test]
    fn reads_what_it_wrote_with_attitude_in_radians() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.smrmsg");
        let records = sample(50);
        write(&p, records.clone()).unwrap();
        assert_eq!(fs::metadata(&p).unwrap().len(), 50 * RECORD_SIZE as u64);
        let acc = read(&p, None).unwrap();
        assert_eq!(acc.time.len(), 50);
        let r = records[7];
        assert_eq!(acc.time[7], r.time);
        assert_eq!(acc.position[7], [r.north, r.east, r.down]);
        assert!((acc.attitude[7][2] - (r.heading / 60.0).to_radians()).abs() < 1e-18);

        let w = TimeWindow {
            start: 105.0,
            end: 200.0,
        };
        let part = read(&p, Some(w)).unwrap();
        assert_eq!(
            part.time,
            [
                100.0, 110.0, 120.0, 130.0, 140.0, 150.0, 160.0, 170.0, 180.0, 190.0, 200.0, 210.0
            ]
        );
        // A window past the end keeps the last epoch: the nearest one.
        let late = TimeWindow {
            start: 1e4,
            end: 2e4,
        };
        assert_eq!(read(&p, Some(late)).unwrap().time, [490.0]);
    }

    #[test]
    fn bad_records_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.smrmsg");
        let mut records = sample(4);
        records[2].pitch = -1.0;
        write(&p, records).unwrap();
        let err = read(&p, None).unwrap_err();
        assert!(
            matches!(&err, Error::Record { record: 3, field, .. } if field == "pitch"),
            "{err}"
        );
        fs::write(&p, [0u8; 81]).unwrap();
        assert!(read(&p, None).unwrap_err().to_string().contains("80-byte"));
        fs::write(&p, []).unwrap();
        assert!(
            read(&p, None)
                .unwrap_err()
                .to_string()
                .contains("no epochs")
        );
    }
}
