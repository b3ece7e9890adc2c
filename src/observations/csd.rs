//! Optech CSD ("Corrected Sensor Data", `*.csd`, written by Optech's DASHMap), read only
//! (FORMATS.md "Optech CSD").
//!
//! Why it is here: a CSD is one of the few vendor files that still holds the raw observations
//! (ranges and scan angle) next to the pose of the beam origin for every pulse, so it can be
//! georeferenced rigorously, with per-point σ, with no other input. The file is its own
//! trajectory (one epoch per pulse time, [`trajectory`]) and, with the header's boresight, its
//! own sensor ([`sensor`]).
//!
//! Layout (little-endian, packed, as PDAL's `readers.optech` reads it). Header, 2048 bytes in
//! the files seen (its size is in the header):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | signature `CSD` + NUL |
//! | 4 | 64 | vendor (NUL-terminated) |
//! | 68 | 32 | software (NUL-terminated; bytes after the NUL are leftovers) |
//! | 100 | 4 | f32 format version (5.201) |
//! | 104 | 2 | u16 header size (bytes before the first record) |
//! | 106 | 2 | u16 GPS week |
//! | 108 | 16 | f64 earliest, latest pulse time (s of week) |
//! | 124 | 4 | u32 record count |
//! | 128 | 2 | u16 strip count |
//! | 130 | 1024 | 256 × u32 strip pointers (only the first `strip count` mean anything) |
//! | 1154 | 24 | 3 × f64 misalignment angles (rad) |
//! | 1178 | 24 | 3 × f64 IMU offsets (rad) |
//! | 1202 | 16 | f64 temperature (°C), f64 pressure (mbar) |
//!
//! Record, 69 bytes: time f64 @0, return count u8 @8, four ranges f32 @9 (m), four intensities
//! u16 @25, scan angle f32 @33, roll, pitch, heading f32 @37 (rad), latitude f64 @49, longitude
//! f64 @57 (rad), elevation f32 @65 (m, taken as the WGS84 ellipsoidal height, as PDAL does).
//!
//! Onto MODEL.md (checked against an independent computation in PDAL's conventions in
//! `tests/integration/csd.rs`): roll, pitch, heading unchanged; E = misalignment + IMU offset
//! per axis; lever arm 0 (the pose is the beam origin's); k = 1; Θ_obs = −s (Optech's scan
//! angle is positive toward the right wing). Longitudes are stored offset by whole turns (the
//! sample: −7.724 rad) and are normalised into [−π, π].
//!
//! Returns: a record holds `return count` returns, range and intensity slot i for return i
//! (1-based), as PDAL reads them; the other slots are not read. In PDAL's sample (1000 records,
//! every one with return count 1) the unread slots are not empty: slot 2 holds a range in 105
//! records (1.9 to 11.7 m beyond slot 1) and slot 3 in 30 (5.0 to 12.0 m beyond), with
//! intensities of their own, and slot 4 holds one in all 1000: in 998 it is the last filled slot
//! of 1–3 again, −0.001 to +0.113 m longer (median 0.035 m) with the same intensity, a
//! last-return channel repeating that echo; in 2 (records 17 and 843) an echo of its own, 3.8
//! and 4.7 m further. Empty slots hold 0. rigor follows the return count, so a CSD gives the
//! points PDAL gives (`sample_range_slots_beyond_the_return_count` checks these figures).
//!
//! Strict: the size must equal header size + count × 69, the signature and the return counts
//! (1 to 4) must be right, every value used must be finite, latitudes within ±π/2, times never
//! decreasing. Errors name the file, the record (1-based) and the field.

use std::collections::VecDeque;
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use super::{Pulse, PulseCheck};
use crate::sensor::Sensor;
use crate::trajectory::Trajectory;
use crate::{Error, Result};

/// The header's first four bytes.
pub const SIGNATURE: &[u8; 4] = b"CSD\0";
/// Bytes per pulse record.
pub const RECORD_SIZE: usize = 69;
/// Range and intensity slots per record.
pub const SLOTS: usize = 4;
/// The fixed part of the header; the header size field may only add to it.
pub const MIN_HEADER_SIZE: usize = 2048;
const MAX_STRIPS: usize = 256;

/// What the header says. Angles in radians.
#[derive(Debug, Clone, PartialEq)]
pub struct CsdHeader {
    pub vendor: String,
    pub software: String,
    pub format_version: f32,
    /// Bytes before the first record.
    pub header_size: u16,
    pub gps_week: u16,
    /// Earliest and latest pulse time (s of the GPS week), as the header states them.
    pub time_min: f64,
    pub time_max: f64,
    /// Pulse records (one per laser pulse, up to four returns each).
    pub records: u32,
    /// Strip pointers, `strip count` of them (their meaning is not documented; 0 for the one
    /// strip of the sample).
    pub strip_pointers: Vec<u32>,
    /// Boresight "misalignment angles" and "IMU offsets" (rad), X, Y, Z.
    pub misalignment: [f64; 3],
    pub imu_offset: [f64; 3],
    /// Air temperature (°C) and pressure (mbar).
    pub temperature: f64,
    pub pressure: f64,
}

impl CsdHeader {
    /// E_X, E_Y, E_Z of MODEL.md (rad): misalignment + IMU offset, axis by axis.
    pub fn boresight(&self) -> [f64; 3] {
        std::array::from_fn(|i| self.misalignment[i] + self.imu_offset[i])
    }
}

/// One pulse record, checked; longitude normalised into [−π, π]. Angles in radians.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CsdRecord {
    pub time: f64,
    /// 1 to 4.
    pub return_count: u8,
    pub range: [f32; SLOTS],
    pub intensity: [u16; SLOTS],
    /// Optech's scan angle s, positive toward the right wing.
    pub scan_angle: f32,
    pub roll: f32,
    pub pitch: f32,
    pub heading: f32,
    pub latitude: f64,
    pub longitude: f64,
    /// Ellipsoidal height of the beam origin (m).
    pub elevation: f32,
}

impl CsdRecord {
    /// The record's returns as observations (MODEL.md: k = 1, Θ_obs = −s).
    pub fn pulses(&self) -> impl DoubleEndedIterator<Item = Pulse> + '_ {
        let scan_angle_deg = -(self.scan_angle as f64).to_degrees();
        (0..self.return_count as usize).map(move |i| Pulse {
            time: self.time,
            range: self.range[i] as f64,
            scan_angle_deg,
            return_number: i as u8 + 1,
            number_of_returns: self.return_count,
            intensity: self.intensity[i],
            along_track_deg: 0.0,
        })
    }
}

/// True when the file is to be read as a CSD: it starts with the CSD signature or its name ends
/// in `.csd` (so that a damaged signature is reported as such).
pub fn is_csd(path: &Path) -> Result<bool> {
    let named = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csd"));
    Ok(named || has_signature(path)?)
}

/// True when the file starts with the CSD signature.
pub fn has_signature(path: &Path) -> Result<bool> {
    let (f, _) = crate::io::input::open_regular(path, "an observation file")?;
    let mut head = Vec::with_capacity(SIGNATURE.len());
    f.take(SIGNATURE.len() as u64)
        .read_to_end(&mut head)
        .map_err(|e| Error::io(path, e))?;
    Ok(head == SIGNATURE)
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

fn f64x3_at(b: &[u8], at: usize) -> [f64; 3] {
    std::array::from_fn(|i| f64_at(b, at + 8 * i))
}

/// A NUL-terminated text field.
fn text(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

/// Decodes and checks the header's first [`MIN_HEADER_SIZE`] bytes against the file's length.
fn decode_header(path: &Path, b: &[u8], file_len: u64) -> Result<CsdHeader> {
    let bad = |m: String| Error::file(path, m);
    if b.len() < SIGNATURE.len() || &b[..4] != SIGNATURE {
        return Err(bad(
            "not an Optech CSD file (signature \"CSD\" missing at its start)".into(),
        ));
    }
    if b.len() < MIN_HEADER_SIZE {
        return Err(bad(format!(
            "{file_len} bytes: shorter than the {MIN_HEADER_SIZE}-byte CSD header; the file is truncated"
        )));
    }
    let header_size = u16_at(b, 104);
    if (header_size as usize) < MIN_HEADER_SIZE {
        return Err(bad(format!(
            "header field 'header_size' is {header_size} bytes, less than the {MIN_HEADER_SIZE} bytes the header's fields take: the file is damaged or not a CSD"
        )));
    }
    let records = u32_at(b, 124);
    let expected = header_size as u64 + records as u64 * RECORD_SIZE as u64;
    if expected != file_len {
        let held = file_len.saturating_sub(header_size as u64) as f64 / RECORD_SIZE as f64;
        return Err(bad(format!(
            "header fields 'record_count' ({records} records of {RECORD_SIZE} bytes) and 'header_size' ({header_size} bytes) make {expected} bytes but the file has {file_len} ({held:.2} records after the header): it is truncated or damaged; copy it again"
        )));
    }
    let strips = u16_at(b, 128) as usize;
    if strips > MAX_STRIPS {
        return Err(bad(format!(
            "header field 'strip_count' is {strips}, more than the {MAX_STRIPS} strip pointers the header holds"
        )));
    }
    let header = CsdHeader {
        vendor: text(&b[4..68]),
        software: text(&b[68..100]),
        format_version: f32_at(b, 100),
        header_size,
        gps_week: u16_at(b, 106),
        time_min: f64_at(b, 108),
        time_max: f64_at(b, 116),
        records,
        strip_pointers: (0..strips).map(|i| u32_at(b, 130 + 4 * i)).collect(),
        misalignment: f64x3_at(b, 1154),
        imu_offset: f64x3_at(b, 1178),
        temperature: f64_at(b, 1202),
        pressure: f64_at(b, 1210),
    };
    for (field, v) in [
        ("misalignment_angles", header.misalignment),
        ("imu_offsets", header.imu_offset),
    ] {
        if v.iter().any(|a| !(a.is_finite() && a.abs() <= PI)) {
            return Err(bad(format!(
                "header field '{field}' holds {v:?}: expected three finite angles in radians within ±π"
            )));
        }
    }
    Ok(header)
}

/// Checks and decodes one 69-byte record; `record` is 1-based, for the messages.
fn decode_record(path: &Path, record: u64, r: &[u8]) -> Result<CsdRecord> {
    let field_err = |field: &str, m: String| Error::record(path, record, field, m);
    let finite32 = |field: &str, at: usize| {
        let v = f32_at(r, at);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(field_err(
                field,
                format!("{v} is not a finite number: the record is corrupt"),
            ))
        }
    };
    let time = f64_at(r, 0);
    if !time.is_finite() {
        return Err(field_err("time", format!("{time} is not a finite time")));
    }
    let return_count = r[8];
    if !(1..=SLOTS as u8).contains(&return_count) {
        return Err(field_err(
            "return_count",
            format!("{return_count} returns: a CSD record holds 1 to {SLOTS}"),
        ));
    }
    let mut range = [0f32; SLOTS];
    let mut intensity = [0u16; SLOTS];
    for i in 0..SLOTS {
        range[i] = f32_at(r, 9 + 4 * i);
        intensity[i] = u16_at(r, 25 + 2 * i);
    }
    for (i, &v) in range.iter().enumerate().take(return_count as usize) {
        if !(v.is_finite() && v >= 0.0) {
            return Err(field_err(
                &format!("range_{}", i + 1),
                format!("{v} is not a range: expected a finite number ≥ 0 (m)"),
            ));
        }
    }
    let latitude = f64_at(r, 49);
    if !(latitude.is_finite() && latitude.abs() <= FRAC_PI_2) {
        return Err(field_err(
            "latitude",
            format!("{latitude} rad is outside ±π/2: the record is corrupt"),
        ));
    }
    let longitude = f64_at(r, 57);
    if !(longitude.is_finite() && longitude.abs() <= 3.0 * PI) {
        return Err(field_err(
            "longitude",
            format!(
                "{longitude} rad is not a longitude (at most one turn off [−π, π] is accepted)"
            ),
        ));
    }
    Ok(CsdRecord {
        time,
        return_count,
        range,
        intensity,
        scan_angle: finite32("scan_angle", 33)?,
        roll: finite32("roll", 37)?,
        pitch: finite32("pitch", 41)?,
        heading: finite32("heading", 45)?,
        latitude,
        longitude: longitude - TAU * (longitude / TAU).round(),
        elevation: finite32("elevation", 65)?,
    })
}

/// Streams a CSD: its records ([`next_record`](Self::next_record)) or their returns as
/// observations ([`read_chunk`](Self::read_chunk)).
pub struct CsdReader {
    path: PathBuf,
    reader: BufReader<File>,
    header: CsdHeader,
    /// Records read so far.
    next_record: u64,
    prev_time: Option<f64>,
    /// Returns of the last record that did not fit the caller's chunk.
    pending: VecDeque<Pulse>,
    pub(super) check: PulseCheck,
    /// With [`track_poses`](Self::track_poses): the poses of the records read since the last
    /// [`take_poses`](Self::take_poses), after the two before them.
    poses: Option<Box<PoseTrack>>,
}

impl CsdReader {
    /// Opens and checks the header. The file must be a regular file: its size is checked
    /// against the header before anything is read or allocated from the record count.
    pub fn open(path: &Path) -> Result<CsdReader> {
        let (file, len) = crate::io::input::open_regular(path, "an Optech CSD")?;
        let mut reader = BufReader::with_capacity(1 << 20, file);
        let mut head = Vec::with_capacity(MIN_HEADER_SIZE);
        (&mut reader)
            .take(MIN_HEADER_SIZE as u64)
            .read_to_end(&mut head)
            .map_err(|e| Error::io(path, e))?;
        let header = decode_header(path, &head, len)?;
        // Skip the rest of a longer header.
        let extra = header.header_size as u64 - MIN_HEADER_SIZE as u64;
        let skipped = std::io::copy(&mut (&mut reader).take(extra), &mut std::io::sink())
            .map_err(|e| Error::io(path, e))?;
        if skipped != extra {
            return Err(Error::file(path, "the file ended inside its header"));
        }
        Ok(CsdReader {
            path: path.to_path_buf(),
            reader,
            header,
            next_record: 0,
            prev_time: None,
            pending: VecDeque::new(),
            check: PulseCheck::default(),
            poses: None,
        })
    }

    /// Keeps the pose of every record read from now on, for [`take_poses`](Self::take_poses).
    pub fn track_poses(&mut self) {
        self.poses = Some(Box::default());
    }

    /// The trajectory of the records read since the last call (the poses of every pulse
    /// [`read_chunk`](Self::read_chunk) gave since then, each at its own time), begun with the
    /// two distinct poses before them, so that it always has two epochs and holds the record
    /// whose returns a chunk boundary split; `None` without
    /// [`track_poses`](Self::track_poses). Its memory is that of one chunk. Only the first
    /// can fall short of two epochs, when all its records share one time: an error, as those
    /// pulses could not be placed.
    pub fn take_poses(&mut self) -> Result<Option<Trajectory>> {
        let Some(track) = self.poses.as_mut() else {
            return Ok(None);
        };
        if track.t.len() < 2 {
            return Err(Error::file(
                &self.path,
                format!(
                    "its first {} records all share one time, {} s: a CSD's pulses have times of their own",
                    self.next_record,
                    track.t.time.first().copied().unwrap_or(f64::NAN)
                ),
            ));
        }
        let keep = track.t.len() - 2;
        let mut next = PoseTrack::default();
        for i in keep..track.t.len() {
            next.push_epoch(&track.t, i);
        }
        Ok(Some(std::mem::replace(track.as_mut(), next).t))
    }

    pub fn header(&self) -> &CsdHeader {
        &self.header
    }

    /// The next record, checked (times may repeat, never decrease); `None` at the end.
    pub fn next_record(&mut self) -> Result<Option<CsdRecord>> {
        if self.next_record >= self.header.records as u64 {
            return Ok(None);
        }
        let mut bytes = [0u8; RECORD_SIZE];
        self.reader
            .read_exact(&mut bytes)
            .map_err(|e| Error::io(&self.path, e))?;
        self.next_record += 1;
        let record = decode_record(&self.path, self.next_record, &bytes)?;
        if let Some(prev) = self.prev_time
            && record.time < prev
        {
            return Err(Error::record(
                &self.path,
                self.next_record,
                "time",
                format!(
                    "{} s is before the previous record's {prev} s: a CSD's pulses are in time order, so the file is damaged",
                    record.time
                ),
            ));
        }
        self.prev_time = Some(record.time);
        if let Some(track) = &mut self.poses {
            track.push(&record);
        }
        Ok(Some(record))
    }

    /// Appends up to `max` returns to `out`, as observations; returns how many (0 at the end).
    pub fn read_chunk(&mut self, out: &mut Vec<Pulse>, max: usize) -> Result<usize> {
        let mut n = 0;
        while n < max {
            if self.pending.is_empty() {
                let Some(record) = self.next_record()? else {
                    break;
                };
                for p in record.pulses() {
                    self.check.pulse(&self.path, self.next_record, &p)?;
                    self.pending.push_back(p);
                }
            }
            out.extend(self.pending.pop_front());
            n += 1;
        }
        Ok(n)
    }
}

/// Poses of records collected into a [`Trajectory`]: a repeated time keeps its first record's
/// pose, angles unwrapped as [`Trajectory`] wants them, no accuracy.
#[derive(Default)]
struct PoseTrack {
    t: Trajectory,
}

impl PoseTrack {
    fn push(&mut self, r: &CsdRecord) {
        self.push_pose(
            r.time,
            [r.latitude, r.longitude, r.elevation as f64],
            [r.roll as f64, r.pitch as f64, r.heading as f64],
        );
    }

    /// Epoch `i` of `from`, already unwrapped there.
    fn push_epoch(&mut self, from: &Trajectory, i: usize) {
        self.push_pose(
            from.time[i],
            [from.lat[i], from.lon[i], from.height[i]],
            [from.roll[i], from.pitch[i], from.heading[i]],
        );
    }

    fn push_pose(&mut self, time: f64, position: [f64; 3], attitude: [f64; 3]) {
        if self.t.time.last() != Some(&time) {
            self.t.push_unwrapped(time, position, attitude);
        }
    }

    fn finish(self, path: &Path) -> Result<Trajectory> {
        if self.t.len() < 2 {
            return Err(Error::file(
                path,
                format!(
                    "holds {} distinct pulse time(s); rigor interpolates the pose between pulses and needs at least 2",
                    self.t.len()
                ),
            ));
        }
        Ok(self.t)
    }
}

/// The file as a trajectory: one epoch per pulse time, the beam origin's pose (a repeated time
/// keeps its first record's pose). Angles unwrapped as [`Trajectory`] wants them, no accuracy.
/// It holds every pulse time (about 56 bytes an epoch, plus some 250 for the interpolator):
/// `rigor georef` takes [`overview`] and each chunk's poses instead.
pub fn trajectory(path: &Path) -> Result<Trajectory> {
    overview(path, 0.0)
}

/// The file's trajectory thinned to epochs at least `step` seconds apart (and the last
/// record's): what the whole strip needs to be judged by (plausibility, gaps, its span and
/// place), in memory of its duration rather than its pulses. Every record is still read and
/// checked.
pub fn overview(path: &Path, step: f64) -> Result<Trajectory> {
    let mut reader = CsdReader::open(path)?;
    let mut track = PoseTrack::default();
    let mut last = None;
    while let Some(r) = reader.next_record()? {
        match track.t.time.last() {
            Some(&t0) if r.time < t0 + step => last = Some(r),
            _ => {
                track.push(&r);
                last = None;
            }
        }
    }
    if let Some(r) = last {
        track.push(&r);
    }
    track.finish(path)
}

/// The sensor a CSD implies: its header's boresight, k = 1, lever arm 0, no range or scan-angle
/// corrections. The σ come from `sensor_file`'s `[stochastic]` table, or the defaults without
/// one. That file may hold nothing else: a `[scanner]` or `[mounting]` table is refused, since
/// the header's calibration is the one DASHMap computed the file's poses with.
pub fn sensor(header: &CsdHeader, sensor_file: Option<&Path>) -> Result<Sensor> {
    let mut table = match sensor_file {
        None => toml::Table::new(),
        Some(p) => {
            let text = crate::io::input::read_text(p, crate::io::input::TEXT_CAP)?;
            let table: toml::Table = text.parse().map_err(|e| {
                Error::file(p, format!("{e}(keys: see FORMATS.md \"Sensor file\")"))
            })?;
            if let Some(key) = table.keys().find(|k| *k != "stochastic") {
                return Err(Error::file(
                    p,
                    format!(
                        "[{key}]: with an Optech CSD the sensor file may hold only [stochastic]; the calibration (boresight, k = 1, no lever arm) comes from the CSD's header: remove [{key}]"
                    ),
                ));
            }
            table
        }
    };
    let mut scanner = toml::Table::new();
    scanner.insert("angle_factor".into(), toml::Value::Float(1.0));
    table.insert("scanner".into(), toml::Value::Table(scanner));
    let mut sensor = Sensor::from_toml(&table.to_string()).map_err(|m| match sensor_file {
        Some(p) => Error::file(p, m),
        None => Error::Internal(format!("the default sensor does not parse: {m}")),
    })?;
    sensor.boresight = header.boresight();
    Ok(sensor)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/optech/sample.csd");

    fn sample_bytes() -> Vec<u8> {
        std::fs::read(SAMPLE).unwrap()
    }

    fn write(dir: &tempfile::TempDir, bytes: &[u8]) -> PathBuf {
        let p = dir.path().join("f.csd");
        std::fs::write(&p, bytes).unwrap();
        p
    }

    fn read_all(path: &Path) -> Result<Vec<Pulse>> {
        let mut r = CsdReader::open(path)?;
        let mut out = Vec::new();
        while r.read_chunk(&mut out, 3)? > 0 {}
        Ok(out)
    }

    #[test]
    fn sample_header_is_pdals() {
        let r = CsdReader::open(Path::new(SAMPLE)).unwrap();
        let h = r.header();
        assert_eq!(h.vendor, "Optech Incorporated");
        assert_eq!(h.software, "DASHMap");
        assert_eq!(h.format_version, 5.201_f32);
        assert_eq!((h.header_size, h.gps_week, h.records), (2048, 1660, 1000));
        assert_eq!(
            (h.time_min, h.time_max),
            (575_644.744_845_639, 575_644.758_831_877)
        );
        assert_eq!(h.strip_pointers, [0]);
        assert_eq!(h.misalignment, [0.028, 0.014, 0.002]);
        assert_eq!(
            h.imu_offset,
            [
                0.002250602070446688,
                -0.0021128955924643355,
                0.005_485_220_773_167_779
            ]
        );
        assert_eq!((h.temperature, h.pressure), (13.0, 1026.75));
    }

    #[test]
    fn sample_gives_one_return_per_record_and_a_trajectory_per_pulse() {
        let pulses = read_all(Path::new(SAMPLE)).unwrap();
        assert_eq!(pulses.len(), 1000);
        let p = pulses[0];
        assert_eq!(p.time, 575_644.744_845_639);
        assert_eq!((p.return_number, p.number_of_returns), (1, 1));
        assert_eq!(p.range, 827.356689453125);
        assert_eq!(p.intensity, 384);
        // PDAL's scan angle for point 0 is −14.555161°; Θ_obs is its negative.
        assert!((p.scan_angle_deg - 14.555161).abs() < 1e-5, "{p:?}");

        let t = trajectory(Path::new(SAMPLE)).unwrap();
        assert_eq!(t.len(), 1000);
        assert_eq!(t.time[0], p.time);
        assert!(t.time.windows(2).all(|w| w[1] > w[0]));
        // Stored as −7.724 rad, one turn below the true longitude −82.55°.
        assert!(
            (t.lon[0].to_degrees() + 82.554).abs() < 0.01,
            "{}",
            t.lon[0]
        );
        assert!((0.0..TAU).contains(&t.heading[0]));
        let mut ip = t.interpolator();
        let pose = ip.pose(t.time[500]).unwrap();
        assert_eq!((pose.lat, pose.height), (t.lat[500], t.height[500]));
    }

    #[test]
    fn sample_range_slots_beyond_the_return_count() {
        let mut r = CsdReader::open(Path::new(SAMPLE)).unwrap();
        let (mut filled, mut repeats) = ([0; SLOTS], 0);
        while let Some(rec) = r.next_record().unwrap() {
            assert_eq!(rec.return_count, 1);
            for (k, &v) in rec.range.iter().enumerate() {
                filled[k] += (v != 0.0) as usize;
                // An empty slot holds 0 in both range and intensity.
                assert_eq!(v == 0.0, rec.intensity[k] == 0 && k > 0, "{rec:?}");
            }
            let last = (0..3).rev().find(|&k| rec.range[k] != 0.0).unwrap();
            let d = rec.range[3] - rec.range[last];
            if (-0.001..0.115).contains(&d) && rec.intensity[3] == rec.intensity[last] {
                repeats += 1;
            }
        }
        assert_eq!(filled, [1000, 105, 30, 1000]);
        assert_eq!(repeats, 998);
    }

    #[test]
    fn repeated_times_keep_the_first_epoch_and_backward_times_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut b = sample_bytes();
        let rec = |i: usize| 2048 + RECORD_SIZE * i;
        let t4 = b[rec(4)..rec(4) + 8].to_vec();
        b[rec(5)..rec(5) + 8].copy_from_slice(&t4);
        let p = write(&dir, &b);
        let t = trajectory(&p).unwrap();
        assert_eq!(t.len(), 999);
        assert_eq!(read_all(&p).unwrap().len(), 1000);

        let t3 = b[rec(3)..rec(3) + 8].to_vec();
        b[rec(6)..rec(6) + 8].copy_from_slice(&t3);
        let p = write(&dir, &b);
        let err = trajectory(&p).unwrap_err().to_string();
        assert!(err.contains("record 7, field 'time'"), "{err}");
    }

    #[test]
    fn bad_records_name_record_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let rec = 2048 + RECORD_SIZE * 9; // record 10
        let cases: [(usize, &[u8], &str); 6] = [
            (8, &[0], "return_count"),
            (8, &[5], "return_count"),
            (9, &f32::NAN.to_le_bytes(), "range_1"),
            (49, &2.0f64.to_le_bytes(), "latitude"),
            (57, &f64::INFINITY.to_le_bytes(), "longitude"),
            (45, &f32::INFINITY.to_le_bytes(), "heading"),
        ];
        for (at, value, field) in cases {
            let mut b = sample_bytes();
            b[rec + at..rec + at + value.len()].copy_from_slice(value);
            let p = write(&dir, &b);
            let err = read_all(&p).unwrap_err();
            assert!(err.is_bad_input());
            let msg = err.to_string();
            assert!(
                msg.contains("f.csd, record 10, field '") && msg.contains(field),
                "{msg}"
            );
        }
        // A return count of 2 reads slot 2 (the sample holds a range there or 0).
        let mut b = sample_bytes();
        b[rec + 8] = 2;
        let pulses = read_all(&write(&dir, &b)).unwrap();
        assert_eq!(pulses.len(), 1001);
        assert_eq!(
            (pulses[10].return_number, pulses[10].number_of_returns),
            (2, 2)
        );
    }

    #[test]
    fn bad_files_are_refused_before_any_record_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let good = sample_bytes();
        let open = |b: &[u8]| CsdReader::open(&write(&dir, b)).err().unwrap().to_string();
        let err = open(&good[..good.len() - 1]);
        assert!(
            err.contains("record_count") && err.contains("truncated"),
            "{err}"
        );
        let err = open(&good[..100]);
        assert!(err.contains("truncated"), "{err}");
        let mut b = good.clone();
        b[0] = b'X';
        assert!(open(&b).contains("signature"));
        let mut b = good.clone();
        b[104..106].copy_from_slice(&1000u16.to_le_bytes());
        assert!(open(&b).contains("header_size"));
        let mut b = good.clone();
        b[124..128].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(open(&b).contains("4294967295 records"));
        let mut b = good;
        b[1154..1162].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(open(&b).contains("misalignment_angles"));
        #[cfg(unix)]
        {
            let err = CsdReader::open(Path::new("/dev/null")).err().unwrap();
            assert!(err.to_string().contains("regular file"), "{err}");
        }
    }

    #[test]
    fn a_longer_header_is_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let good = sample_bytes();
        let mut b = good[..2048].to_vec();
        b[104..106].copy_from_slice(&2100u16.to_le_bytes());
        b.extend_from_slice(&[0xAB; 52]);
        b.extend_from_slice(&good[2048..]);
        let pulses = read_all(&write(&dir, &b)).unwrap();
        assert_eq!(pulses, read_all(Path::new(SAMPLE)).unwrap());
    }

    #[test]
    fn sensor_takes_only_stochastic_from_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let h = CsdReader::open(Path::new(SAMPLE)).unwrap().header().clone();
        let s = sensor(&h, None).unwrap();
        assert_eq!((s.angle_factor, s.lever_arm), (1.0, [0.0; 3]));
        assert_eq!(s.boresight, h.boresight());
        assert_eq!(s.stochastic.position, [0.05, 0.05, 0.08]);
        let p = dir.path().join("s.toml");
        std::fs::write(&p, "[stochastic]\nrange_m = 0.02\n").unwrap();
        assert_eq!(sensor(&h, Some(&p)).unwrap().stochastic.range, 0.02);
        std::fs::write(&p, "[scanner]\nangle_factor = 2\n").unwrap();
        let err = sensor(&h, Some(&p)).unwrap_err().to_string();
        assert!(err.contains("s.toml") && err.contains("[scanner]"), "{err}");
        std::fs::write(&p, "[stochastic]\nrange_mm = 0.02\n").unwrap();
        let err = sensor(&h, Some(&p)).unwrap_err().to_string();
        assert!(err.contains("range_mm"), "{err}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// No bytes make the reader panic: random files, the sample's header over random
        /// records, and the sample cut short or with bytes overwritten.
        #[test]
        fn any_bytes_give_ok_or_err_never_a_panic(
            tail in proptest::collection::vec(any::<u8>(), 0..700),
            mode in 0u8..4,
            cut in 0usize..71_048,
            at in 0usize..71_048,
        ) {
            let dir = tempfile::tempdir().unwrap();
            let sample = sample_bytes();
            let bytes = match mode {
                0 => tail.clone(),
                1 => {
                    let n = tail.len() / RECORD_SIZE;
                    let mut b = sample[..2048].to_vec();
                    b[124..128].copy_from_slice(&(n as u32).to_le_bytes());
                    b.extend_from_slice(&tail[..n * RECORD_SIZE]);
                    b
                }
                2 => sample[..cut].to_vec(),
                _ => {
                    let mut b = sample.clone();
                    for (i, v) in tail.iter().take(16).enumerate() {
                        let k = (at + i) % b.len();
                        b[k] = *v;
                    }
                    b
                }
            };
            let p = write(&dir, &bytes);
            let _ = read_all(&p);
            if let Ok(t) = trajectory(&p) {
                let mut ip = t.interpolator();
                let _ = ip.pose(t.time[0]);
            }
            let _ = super::super::summarize(&p);
        }
    }
}
