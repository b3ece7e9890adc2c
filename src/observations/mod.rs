//! Raw laser observations (FORMATS.md "Raw laser observations"): one record per return, read in
//! bounded chunks so a strip of any size streams through.
//!
//! Two forms hold the same records and round-trip exactly: CSV for people and other tools, and
//! the project's binary form for speed (layout in [`binary`] and the README). Optech CSD files
//! ([`csd`]) are read too: they carry their own trajectory and boresight.

pub mod binary;
mod check;
pub mod convert;
pub mod csd;
pub mod csv;

pub use check::{PulseCheck, SensorBounds};

use std::path::Path;

use crate::Result;

/// One laser return as the scanner recorded it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pulse {
    /// GPS time (s), the trajectory's time base.
    pub time: f64,
    /// Measured range r_obs (m).
    pub range: f64,
    /// Recorded scan angle Θ_obs in degrees, as the encoder reports it (before k).
    pub scan_angle_deg: f64,
    /// Along-track deflection ψ in degrees (MODEL.md §3): 0 for a line scanner's raw records;
    /// recovered from delivered points by the inverse model (§8).
    pub along_track_deg: f64,
    /// Return number (1-based) and number of returns of the pulse.
    pub return_number: u8,
    pub number_of_returns: u8,
    pub intensity: u16,
}

/// A streaming reader of any form, chosen by the file's first bytes.
pub enum ObservationReader {
    Csv(csv::CsvReader),
    Binary(binary::BinaryReader),
    /// An Optech CSD: one observation per return.
    Csd(csd::CsdReader),
}

impl ObservationReader {
    /// Opens `path`: the binary form when it starts with the binary magic, CSD when it starts
    /// with the CSD signature or is named `*.csd`, CSV otherwise.
    pub fn open(path: &Path) -> Result<ObservationReader> {
        // Each form is read from the start after a look at the first bytes: a file, not a pipe.
        crate::io::input::open_regular(path, "an observation file")?;
        if binary::has_magic(path)? {
            Ok(ObservationReader::Binary(binary::BinaryReader::open(path)?))
        } else if csd::is_csd(path)? {
            Ok(ObservationReader::Csd(csd::CsdReader::open(path)?))
        } else {
            Ok(ObservationReader::Csv(csv::CsvReader::open(path)?))
        }
    }

    /// Checks every record against the sensor's limits as well as the fields every form must
    /// satisfy (see [`PulseCheck`]).
    pub fn set_check(&mut self, check: PulseCheck) {
        match self {
            ObservationReader::Csv(r) => r.check = check,
            ObservationReader::Binary(r) => r.check = check,
            ObservationReader::Csd(r) => r.check = check,
        }
    }

    /// Appends up to `max` records to `out`; returns how many (0 at the end).
    pub fn read_chunk(&mut self, out: &mut Vec<Pulse>, max: usize) -> Result<usize> {
        match self {
            ObservationReader::Csv(r) => r.read_chunk(out, max),
            ObservationReader::Binary(r) => r.read_chunk(out, max),
            ObservationReader::Csd(r) => r.read_chunk(out, max),
        }
    }

    /// A CSD keeps the pose of every record from now on ([`csd::CsdReader::track_poses`]);
    /// the other forms have none.
    pub fn track_poses(&mut self) {
        if let ObservationReader::Csd(r) = self {
            r.track_poses();
        }
    }

    /// A CSD's poses of the records read since the last call
    /// ([`csd::CsdReader::take_poses`]); `None` for the other forms.
    pub fn take_poses(&mut self) -> Result<Option<crate::trajectory::Trajectory>> {
        match self {
            ObservationReader::Csd(r) => r.take_poses(),
            _ => Ok(None),
        }
    }

    /// The record count when the file says it without being read (binary form; a CSD's header
    /// counts pulses, not returns).
    pub fn count_hint(&self) -> Option<u64> {
        match self {
            ObservationReader::Csv(_) | ObservationReader::Csd(_) => None,
            ObservationReader::Binary(r) => Some(r.header().count),
        }
    }
}

/// What a whole observation file holds: count and time span. Free for the binary form (its
/// header), a streaming pass for CSV and CSD (which counts returns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObservationSummary {
    pub count: u64,
    /// (first, last) time; None for an empty file.
    pub span: Option<(f64, f64)>,
    /// The project's binary form (false for CSV and CSD).
    pub binary: bool,
}

/// The record count of a rigor binary observation file from its header; `None` for any other
/// file (or one that cannot be read: the run itself reports why).
pub fn summarize_binary(path: &Path) -> Option<u64> {
    if !binary::has_magic(path).ok()? {
        return None;
    }
    Some(binary::BinaryReader::open(path).ok()?.header().count)
}

/// Summarises an observation file (see [`ObservationSummary`]).
pub fn summarize(path: &Path) -> Result<ObservationSummary> {
    let mut reader = ObservationReader::open(path)?;
    if let ObservationReader::Binary(r) = &reader {
        let h = r.header();
        return Ok(ObservationSummary {
            count: h.count,
            span: (h.count > 0).then_some((h.time_min, h.time_max)),
            binary: true,
        });
    }
    let mut buf = Vec::with_capacity(1 << 16);
    let (mut count, mut lo, mut hi) = (0u64, f64::INFINITY, f64::NEG_INFINITY);
    loop {
        buf.clear();
        if reader.read_chunk(&mut buf, 1 << 16)? == 0 {
            break;
        }
        count += buf.len() as u64;
        for p in &buf {
            lo = lo.min(p.time);
            hi = hi.max(p.time);
        }
    }
    Ok(ObservationSummary {
        count,
        span: (count > 0).then_some((lo, hi)),
        binary: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample(n: usize) -> Vec<Pulse> {
        (0..n)
            .map(|i| Pulse {
                time: 1000.0 + i as f64 * 2.5e-6 + 1e-9 / 3.0,
                range: 1500.0 + (i as f64 * 0.37).sin() * 100.0,
                scan_angle_deg: (i as f64 * 0.013).sin() * 15.0,
                along_track_deg: 0.0,
                return_number: 1 + (i % 3) as u8,
                number_of_returns: 3,
                intensity: (i * 7 % 65536) as u16,
            })
            .collect()
    }

    #[test]
    fn csv_and_binary_round_trip_exactly_through_each_other() {
        let dir = tempfile::tempdir().unwrap();
        let pulses = sample(10_007);
        let c = dir.path().join("a.csv");
        let b = dir.path().join("a.obs");
        csv::write(&c, &pulses).unwrap();
        let mut from_csv = Vec::new();
        let mut r = ObservationReader::open(&c).unwrap();
        while r.read_chunk(&mut from_csv, 4096).unwrap() > 0 {}
        assert_eq!(from_csv, pulses);
        let mut w = binary::BinaryWriter::create(&b).unwrap();
        w.write(&from_csv).unwrap();
        w.finish().unwrap();
        let s = summarize(&b).unwrap();
        assert_eq!(s.count, 10_007);
        assert_eq!(s.span, Some((pulses[0].time, pulses[10_006].time)));
        let mut from_bin = Vec::new();
        let mut r = ObservationReader::open(&b).unwrap();
        assert_eq!(r.count_hint(), Some(10_007));
        while r.read_chunk(&mut from_bin, 1000).unwrap() > 0 {}
        assert_eq!(from_bin, pulses);
        assert_eq!(
            summarize(&c).unwrap(),
            ObservationSummary { binary: false, ..s }
        );
    }
}
