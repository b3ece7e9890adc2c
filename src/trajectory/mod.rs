//! Trajectories (FORMATS.md "Trajectory") and their interpolation in time (MODEL.md §4).
//!
//! Readers stream through the file (a 5-hour SBET is half a gigabyte) and can keep just a time
//! window of it. They check every record they read, and store roll, pitch and true heading
//! unwrapped (continuous in time), so that linear interpolation of an angle is right across
//! 0°/360°. Writers write a temporary file beside the target and rename it when complete.

pub mod csv;
pub mod interpolate;
pub mod plausible;
pub mod sbet;
pub mod smrmsg;
mod stream;

use std::f64::consts::{FRAC_PI_2, TAU};
use std::path::Path;

pub use interpolate::{Interpolator, Pose};

use crate::{Error, Result};

/// A trajectory in memory, columnar, time strictly increasing. Angles in radians; heading is the
/// true heading, unwrapped (continuous, may leave [0, 2π)) so that linear interpolation passes
/// through 0°/360° correctly; roll and pitch unwrapped the same way. The readers put the first
/// heading in [0, 2π) and the first roll and pitch in [−π, π].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    /// GPS time (s).
    pub time: Vec<f64>,
    /// Geodetic latitude (rad).
    pub lat: Vec<f64>,
    /// Longitude (rad).
    pub lon: Vec<f64>,
    /// Ellipsoidal height (m).
    pub height: Vec<f64>,
    pub roll: Vec<f64>,
    pub pitch: Vec<f64>,
    /// True heading, clockwise from north.
    pub heading: Vec<f64>,
    pub accuracy: Option<Accuracy>,
}

/// True for a CSV trajectory (angles in degrees), by its extension; anything else is read as
/// an SBET (angles in radians).
pub fn is_csv(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
}

/// Per-epoch 1σ: position north, east, down (m), attitude roll, pitch, heading (rad). It has
/// its own time base (an smrmsg file is often sampled more sparsely than its SBET).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Accuracy {
    pub time: Vec<f64>,
    pub position: Vec<[f64; 3]>,
    pub attitude: Vec<[f64; 3]>,
}

/// Time window [start, end] (s) to keep when loading, plus one epoch either side, so a 5-hour
/// SBET does not have to be held whole for a 3-minute strip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeWindow {
    pub start: f64,
    pub end: f64,
}

impl Trajectory {
    /// Appends an epoch, its angles moved by whole turns to within half a turn of the previous
    /// epoch's (the first epoch's roll and pitch within ±π, heading in [0, 2π)): the unwrapped
    /// form every reader stores.
    pub(crate) fn push_unwrapped(
        &mut self,
        time: f64,
        [lat, lon, height]: [f64; 3],
        [roll, pitch, heading]: [f64; 3],
    ) {
        let (roll, pitch, heading) =
            match (self.roll.last(), self.pitch.last(), self.heading.last()) {
                (Some(&r), Some(&p), Some(&h)) => (
                    unwrap_angle(r, roll),
                    unwrap_angle(p, pitch),
                    unwrap_angle(h, heading),
                ),
                _ => (
                    unwrap_angle(0.0, roll),
                    unwrap_angle(0.0, pitch),
                    heading.rem_euclid(TAU),
                ),
            };
        self.time.push(time);
        self.lat.push(lat);
        self.lon.push(lon);
        self.height.push(height);
        self.roll.push(roll);
        self.pitch.push(pitch);
        self.heading.push(heading);
    }

    /// Adds constant corrections to every epoch: position (ΔN, ΔE, ΔD m, in each epoch's local
    /// geodetic frame) and attitude (Δroll, Δpitch, Δheading rad): the per-strip corrections
    /// of the block adjustment (ADJUSTMENT.md §3).
    pub fn apply_offsets(&mut self, c: &[f64; 6]) {
        self.apply_corrections(&|_| *c);
    }

    /// Adds the corrections `at(time)` to each epoch, as [`Trajectory::apply_offsets`]: the
    /// time-dependent strip corrections of the block adjustment, interpolated at each epoch.
    pub fn apply_corrections(&mut self, at: &dyn Fn(f64) -> [f64; 6]) {
        use crate::frames::{Vec3, ecef_to_geodetic, geodetic_to_ecef, r_lgf_to_ecef};
        for i in 0..self.len() {
            let c = at(self.time[i]);
            let ned = Vec3::new(c[0], c[1], c[2]);
            if ned != Vec3::zeros() {
                let (lat, lon) = (self.lat[i], self.lon[i]);
                let x = geodetic_to_ecef(lat, lon, self.height[i]) + r_lgf_to_ecef(lat, lon) * ned;
                let (la, lo, h) = ecef_to_geodetic(&x);
                // Keep the longitude's unwrapped branch.
                let dlo = (lo - lon + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                self.lat[i] = la;
                self.lon[i] = lon + dlo;
                self.height[i] = h;
            }
            self.roll[i] += c[3];
            self.pitch[i] += c[4];
            self.heading[i] += c[5];
        }
    }

    /// Loads an SBET (any extension but `.csv`) or a CSV trajectory (`.csv`). An `accuracy`
    /// file (smrmsg) replaces the CSV's sigma columns; it must overlap the trajectory in time.
    pub fn load(
        path: &Path,
        accuracy: Option<&Path>,
        window: Option<TimeWindow>,
    ) -> Result<Trajectory> {
        let mut trajectory = if is_csv(path) {
            csv::read(path, window)?
        } else {
            sbet::read(path, window)?
        };
        if let Some(acc_path) = accuracy {
            let acc = smrmsg::read(acc_path, window)?;
            let (t0, t1) = trajectory.span();
            let (a0, a1) = (acc.time.first(), acc.time.last());
            if let (Some(&a0), Some(&a1)) = (a0, a1)
                && (a1 < t0 || a0 > t1)
            {
                return Err(Error::file(
                    acc_path,
                    format!(
                        "its epochs span {a0} to {a1} s but the trajectory {} spans {t0} to \
                         {t1} s: give the accuracy file that belongs to this trajectory",
                        path.display()
                    ),
                ));
            }
            trajectory.accuracy = Some(acc);
        }
        Ok(trajectory)
    }

    /// The first and last epoch times of a trajectory file without loading it (an SBET is
    /// read at its two ends; a CSV trajectory, small by nature, is read through).
    pub fn span_of(path: &Path) -> Result<(f64, f64)> {
        if is_csv(path) {
            Ok(csv::read(path, None)?.span())
        } else {
            sbet::span(path)
        }
    }

    /// Epochs that every column holds (a hand-built trajectory's columns may differ in
    /// length; interpolation uses only what they share).
    pub fn common_len(&self) -> usize {
        [
            self.time.len(),
            self.lat.len(),
            self.lon.len(),
            self.height.len(),
            self.roll.len(),
            self.pitch.len(),
            self.heading.len(),
        ]
        .into_iter()
        .min()
        .unwrap_or(0)
    }

    /// Number of epochs.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// Checks epochs that did not come through a reader (arrays from Python): the readers'
    /// rules, at least 2 epochs of equal-length columns, every value finite, time strictly
    /// increasing, latitude within ±90°. `name` stands for the source in messages, an
    /// epoch's record number is its 1-based index.
    pub fn check_epochs(&self, name: &Path) -> Result<()> {
        let n = self.time.len();
        let columns = [
            ("latitude", &self.lat),
            ("longitude", &self.lon),
            ("height", &self.height),
            ("roll", &self.roll),
            ("pitch", &self.pitch),
            ("heading", &self.heading),
        ];
        if let Some((field, c)) = columns.iter().find(|(_, c)| c.len() != n) {
            return Err(Error::file(
                name,
                format!("{} values of {field} for {n} times: one per epoch", c.len()),
            ));
        }
        if n < 2 {
            return Err(Error::file(
                name,
                format!("holds {n} epoch(s); a trajectory needs at least 2"),
            ));
        }
        let mut check = Checker::new(name);
        for i in 0..n {
            let record = i as u64 + 1;
            check.time(record, self.time[i])?;
            for (field, c) in &columns {
                check.finite(record, field, c[i])?;
            }
            check.latitude(
                record,
                self.lat[i],
                &format!("{:.6}°", self.lat[i].to_degrees()),
            )?;
        }
        Ok(())
    }

    /// First and last epoch time (s); NaN for an empty trajectory.
    pub fn span(&self) -> (f64, f64) {
        let first = self.time.first().copied().unwrap_or(f64::NAN);
        let last = self.time.last().copied().unwrap_or(f64::NAN);
        (first, last)
    }

    /// A pose interpolator over this trajectory; build it once per strip and clone it per
    /// worker (clones share the tables).
    pub fn interpolator(&self) -> Interpolator<'_> {
        Interpolator::new(self)
    }
}

/// One epoch as read, angles in radians, heading true but not yet unwrapped.
struct Epoch {
    time: f64,
    lat: f64,
    lon: f64,
    height: f64,
    roll: f64,
    pitch: f64,
    heading: f64,
    /// 1σ position (N, E, D; m) and attitude (roll, pitch, heading; rad), when the file has it.
    sigma: Option<([f64; 3], [f64; 3])>,
}

/// `raw` moved by whole turns to within half a turn of `prev`.
fn unwrap_angle(prev: f64, raw: f64) -> f64 {
    raw + TAU * ((prev - raw) / TAU).round()
}

/// Collects epochs (already checked and time-sorted) into a [`Trajectory`], unwrapping angles.
#[derive(Default)]
struct Columns {
    trajectory: Trajectory,
    accuracy: Accuracy,
}

impl Columns {
    fn push(&mut self, e: Epoch) {
        self.trajectory.push_unwrapped(
            e.time,
            [e.lat, e.lon, e.height],
            [e.roll, e.pitch, e.heading],
        );
        if let Some((position, attitude)) = e.sigma {
            self.accuracy.time.push(e.time);
            self.accuracy.position.push(position);
            self.accuracy.attitude.push(attitude);
        }
    }

    /// The trajectory, or an error when fewer than 2 epochs were kept.
    fn finish(self, path: &Path, window: Option<TimeWindow>) -> Result<Trajectory> {
        let mut trajectory = self.trajectory;
        let n = trajectory.len();
        if n < 2 {
            let message = match window {
                Some(w) => format!(
                    "only {n} epoch(s) lie in or next to the time window [{}, {}] s, and \
                     interpolation needs at least 2 around it: check the window, and that the \
                     trajectory and the observations share a time base (GPS seconds of week or \
                     adjusted standard GPS time)",
                    w.start, w.end
                ),
                None => format!("holds {n} epoch(s); a trajectory needs at least 2"),
            };
            return Err(Error::file(path, message));
        }
        if !self.accuracy.time.is_empty() {
            trajectory.accuracy = Some(self.accuracy);
        }
        Ok(trajectory)
    }
}

/// `value` unless it is NaN or infinite.
fn finite(path: &Path, record: u64, field: &str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::record(
            path,
            record,
            field,
            format!(
                "{value} is not a finite number: the record is corrupt; repair or cut it out of \
                 the file"
            ),
        ))
    }
}

/// Checks the values of one record as it is read.
struct Checker<'p> {
    path: &'p Path,
    prev_time: Option<f64>,
}

impl<'p> Checker<'p> {
    fn new(path: &'p Path) -> Self {
        Checker {
            path,
            prev_time: None,
        }
    }

    fn finite(&self, record: u64, field: &str, value: f64) -> Result<f64> {
        finite(self.path, record, field, value)
    }

    /// A finite 1σ value, not negative.
    fn sigma(&self, record: u64, field: &str, value: f64) -> Result<f64> {
        if self.finite(record, field, value)? < 0.0 {
            return Err(Error::record(
                self.path,
                record,
                field,
                format!("{value} is negative; a standard deviation is ≥ 0"),
            ));
        }
        Ok(value)
    }

    /// A finite time after the previous record's (which was finite).
    fn time(&mut self, record: u64, time: f64) -> Result<f64> {
        self.finite(record, "time", time)?;
        if let Some(prev) = self.prev_time
            && time <= prev
        {
            return Err(Error::record(
                self.path,
                record,
                "time",
                format!(
                    "{time} s is not after the previous record's {prev} s: epochs must be \
                     strictly increasing in time; sort the file and remove repeated epochs"
                ),
            ));
        }
        self.prev_time = Some(time);
        Ok(time)
    }

    /// A latitude in radians within ±π/2; `shown` is the value as the file holds it.
    fn latitude(&self, record: u64, lat: f64, shown: &str) -> Result<f64> {
        if lat.abs() > FRAC_PI_2 {
            return Err(Error::record(
                self.path,
                record,
                "latitude",
                format!("{shown} is outside ±90°: check the file's angle units"),
            ));
        }
        Ok(lat)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::fs;

    /// A short SBET: 1 Hz, heading through north, wander 0.25 rad.
    pub(super) fn sample_sbet(n: usize) -> Vec<sbet::SbetRecord> {
        (0..n)
            .map(|i| {
                let t = i as f64;
                sbet::SbetRecord {
                    time: 1000.0 + t,
                    latitude: 0.8 + 1e-6 * t,
                    longitude: 0.15 + 2e-6 * t,
                    height: 900.0 + 0.5 * t,
                    roll: 0.01 * (t * 0.3).sin(),
                    pitch: 0.02,
                    // True heading from 350° rising 2°/s, through 360°.
                    platform_heading: (350.0 + 2.0 * t).to_radians() + 0.25 - TAU,
                    wander: 0.25,
                    ..Default::default()
                }
            })
            .collect()
    }

    #[test]
    fn load_chooses_the_format_by_extension_and_takes_accuracy_from_smrmsg() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("L01.out");
        sbet::write(&out, sample_sbet(20)).unwrap();
        let from_sbet = Trajectory::load(&out, None, None).unwrap();
        assert_eq!(from_sbet.len(), 20);
        assert!(from_sbet.accuracy.is_none());

        let csv_path = dir.path().join("L01.CSV");
        csv::write(&csv_path, &from_sbet).unwrap();
        let from_csv = Trajectory::load(&csv_path, None, None).unwrap();
        assert_eq!(from_csv.time, from_sbet.time);
        for (a, b) in from_csv.heading.iter().zip(&from_sbet.heading) {
            assert!((a - b).abs() < 1e-14);
        }

        let acc = dir.path().join("L01.smrmsg");
        let records = (0..5).map(|i| smrmsg::SmrmsgRecord {
            time: 1000.0 + 5.0 * i as f64,
            north: 0.02,
            east: 0.03,
            down: 0.05,
            roll: 0.3,
            pitch: 0.3,
            heading: 1.2,
            ..Default::default()
        });
        smrmsg::write(&acc, records).unwrap();
        let with_acc = Trajectory::load(&out, Some(&acc), None).unwrap();
        let a = with_acc.accuracy.as_ref().unwrap();
        assert_eq!(a.time.len(), 5);
        assert!((a.attitude[0][2] - (1.2f64 / 60.0).to_radians()).abs() < 1e-18);

        // An accuracy file from another flight is caught.
        let far = dir.path().join("far.smrmsg");
        let record = |t| smrmsg::SmrmsgRecord {
            time: t,
            ..Default::default()
        };
        smrmsg::write(&far, [record(5000.0), record(5001.0)]).unwrap();
        let err = Trajectory::load(&out, Some(&far), None).unwrap_err();
        assert!(
            err.to_string().contains("belongs to this trajectory"),
            "{err}"
        );
    }

    #[test]
    fn windows_load_a_part_with_one_epoch_either_side() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("a.out");
        sbet::write(&out, sample_sbet(100)).unwrap();
        let whole = Trajectory::load(&out, None, None).unwrap();
        let w = TimeWindow {
            start: 1010.5,
            end: 1020.0,
        };
        let part = Trajectory::load(&out, None, Some(w)).unwrap();
        assert_eq!(part.span(), (1010.0, 1021.0));
        let i0 = 10;
        assert_eq!(part.lat, whole.lat[i0..=21]);
        for (a, b) in part.heading.iter().zip(&whole.heading[i0..]) {
            // Same angle, up to whole turns from where unwrapping started.
            let d = a - b;
            assert!((d - TAU * (d / TAU).round()).abs() < 1e-12);
        }
        let csv_path = dir.path().join("a.csv");
        csv::write(&csv_path, &whole).unwrap();
        let part_csv = Trajectory::load(&csv_path, None, Some(w)).unwrap();
        assert_eq!(part_csv.time, part.time);

        let outside = TimeWindow {
            start: 3000.0,
            end: 3100.0,
        };
        for p in [&out, &csv_path] {
            let err = Trajectory::load(p, None, Some(outside)).unwrap_err();
            assert!(err.to_string().contains("time base"), "{err}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// No input bytes make a reader (or the interpolator over what it read) panic.
        #[test]
        fn readers_never_panic_on_any_bytes(
            bytes in prop_oneof![
                proptest::collection::vec(any::<u8>(), 0..800),
                // Whole records of plausible and implausible values.
                proptest::collection::vec(
                    prop_oneof![Just(0.0f64), Just(f64::NAN), -4.0f64..4.0, any::<f64>()],
                    0..120,
                ).prop_map(|v| v.iter().flat_map(|x| x.to_le_bytes()).collect()),
                // CSV-shaped text.
                proptest::collection::vec(
                    prop_oneof![
                        Just("time,latitude,longitude,height,roll,pitch,heading\n".to_string()),
                        Just(",sigma_north,sigma_east,sigma_down,".to_string()),
                        Just("sigma_roll,sigma_pitch,sigma_heading".to_string()),
                        "[-0-9.,e# \n]{0,40}",
                        "\\PC{0,20}",
                    ],
                    0..12,
                ).prop_map(|v| v.concat().into_bytes()),
            ],
            start in -10.0f64..10.0,
            len in 0.0f64..10.0,
            windowed in any::<bool>(),
        ) {
            let dir = tempfile::tempdir().unwrap();
            let window = windowed.then_some(TimeWindow { start, end: start + len });
            for name in ["x.out", "x.csv"] {
                let p = dir.path().join(name);
                fs::write(&p, &bytes).unwrap();
                if let Ok(t) = Trajectory::load(&p, Some(&p), window) {
                    let mut ip = t.interpolator();
                    for q in [start, start + len, t.span().0, t.span().1, f64::NAN] {
                        let _ = ip.pose(q);
                        let _ = ip.sigma(q);
                    }
                }
                let _ = sbet::read_records(&p);
                let _ = smrmsg::read(&p, window);
                let _ = csv::read(&p, window);
            }
        }
    }

    /// Epochs from arrays: the readers' rules, each failure naming the epoch and field.
    #[test]
    fn check_epochs_names_the_epoch_and_field() {
        let good = || Trajectory {
            time: vec![0.0, 1.0, 2.0],
            lat: vec![0.8; 3],
            lon: vec![0.1; 3],
            height: vec![500.0; 3],
            roll: vec![0.0; 3],
            pitch: vec![0.0; 3],
            heading: vec![1.0; 3],
            accuracy: None,
        };
        let name = Path::new("<arrays>");
        assert!(good().check_epochs(name).is_ok());
        let err = |t: Trajectory| t.check_epochs(name).unwrap_err().to_string();
        let mut t = good();
        t.height[2] = f64::INFINITY;
        assert!(err(t).contains("record 3, field 'height'"));
        let mut t = good();
        t.time[1] = 0.0;
        assert!(err(t).contains("record 2, field 'time'"));
        let mut t = good();
        t.lat[0] = 2.0;
        assert!(err(t).contains("record 1, field 'latitude'"));
        let mut t = good();
        t.roll.pop();
        assert!(err(t).contains("2 values of roll for 3 times"));
        let mut t = good();
        t.time.truncate(1);
        t.lat.truncate(1);
        t.lon.truncate(1);
        t.height.truncate(1);
        t.roll.truncate(1);
        t.pitch.truncate(1);
        t.heading.truncate(1);
        assert!(err(t).contains("at least 2"));
    }
}
