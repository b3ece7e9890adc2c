//! A delivered strip as a source of observations (MODEL.md §8, FORMATS.md "Delivered points"):
//! every record of a LAS/LAZ, with the trajectory and the sensor calibration it was made with,
//! turned back into the raw record it stands for, so that whatever reads raw observations (the
//! tie-set gathering of the block adjustment, georeferencing) reads a delivered strip alike.
//!
//! [`Recovery`] holds what a strip's recovery needs (its CRS, time match, sensor model, the
//! along-track limit) and recovers one point; `rigor tpu` and the block's rewrites
//! ([`super::tpu`]) and the [`DeliveredReader`] all go through it.
//!
//! **Index alignment.** A delivered strip's points are named by their record order (0-based
//! LAS index) in planes.json, and every file rigor writes from a delivered strip keeps every
//! record in its place. So the reader yields exactly one pulse per record, in record order, and
//! refuses the strip (bad input, exit code 2, naming file, record and reason) at the first
//! record it cannot turn into observations: a time outside the trajectory (no pose to recover
//! from: the trajectory is not the one the points were made with, or was cut), a recovered range
//! r_obs ≤ 0, or an along-track angle |ψ| beyond the limit (the calibration is not the points'
//! one). No record is ever skipped, so point index k is record k + 1 everywhere.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::recover::{pulse_of, recover};
use super::timebase::{TimeBase, TimeMatch};
use crate::crs::Crs;
use crate::georef::output::{BlockLocation, Located, OutputFrame};
use crate::io::las::las_read_err;
use crate::observations::{ObservationReader, Pulse};
use crate::sensor::{RecoveredBeam, Sensor, SensorModel};
use crate::trajectory::plausible::{Gaps, gaps_of};
use crate::trajectory::{Interpolator, Pose, Trajectory};
use crate::{Error, Result};

/// The along-track limit's floor for a line scanner (rad): 0.05°, 0.9 m at 1 km. Smaller
/// systematic ψ are reported, not refused.
const ALONG_TRACK_FLOOR: f64 = 0.05 * std::f64::consts::PI / 180.0;
/// Points per rayon block (each with its own trajectory cursor).
const BLOCK: usize = 8 * 1024;

/// Largest |ψ| a point may show: the user's, or max(5 σ_ψ, 0.05°); plus the share of the
/// coordinates' quantisation (√3/2 quanta, plus 1 mm for the producer's interpolation) at the
/// point's range.
#[derive(Debug, Clone, Copy)]
struct AlongTrackLimit {
    base: f64,
    slack_m: f64,
}

impl AlongTrackLimit {
    fn new(given: Option<f64>, sensor: &Sensor, frame: &OutputFrame, quantum: [f64; 3]) -> Self {
        // Geographic quanta are degrees of longitude and latitude (≤ 111.32 km each), heights
        // metres; ECEF, grids and other CRSs are taken in their units (metres or feet: the
        // millimetre of slack dominates either way).
        let quantum_m = match frame {
            OutputFrame::Geographic => (quantum[0].max(quantum[1]) * 111_320.0).max(quantum[2]),
            _ => quantum[0].max(quantum[1]).max(quantum[2]),
        };
        AlongTrackLimit {
            base: given
                .unwrap_or_else(|| (5.0 * sensor.stochastic.along_track).max(ALONG_TRACK_FLOOR)),
            slack_m: 0.5 * 3f64.sqrt() * quantum_m + 1e-3,
        }
    }

    #[inline]
    fn at(&self, range: f64) -> f64 {
        self.base + self.slack_m / range.max(1.0)
    }
}

/// One point's recovery.
#[derive(Debug, Clone, Copy)]
#[allow(
    clippy::large_enum_variant,
    reason = "one value per point, on the stack or in a reused buffer: boxing would allocate per point"
)]
pub enum Recovered {
    Done {
        /// The point's time in the trajectory's base (s).
        time: f64,
        pose: Pose,
        /// The point, ECEF (m), and what its σ in the strip's CRS need.
        at: Located,
        beam: RecoveredBeam,
    },
    /// Its time lies outside the trajectory (or its coordinates do not convert).
    Outside,
    /// Its time lies in a gap of the trajectory (start, end; s): never interpolated.
    InGap(f64, f64),
    /// The recovered range r_obs (m), not > 0.
    BadRange(f64),
    /// ψ (rad) and the limit it passed.
    BadAlong(f64, f64),
}

/// Where a delivered strip's CRS comes from.
#[derive(Debug, Clone, Copy)]
pub enum CrsOf<'a> {
    /// `rigor tpu`: the file's WKT, else this one (`--crs`); both must agree.
    Given(Option<&'a Crs>),
    /// A strip of a block: the file's WKT, which must be the project's `crs` (any UTM zone for
    /// `crs = "utm"`), else the project's when it names one.
    Block {
        strip: &'a str,
        project: &'a Crs,
        project_file: &'a Path,
    },
}

/// What the recovery of one delivered strip needs, read once from its header, the sensor file
/// and the trajectory.
#[derive(Debug, Clone)]
pub struct Recovery {
    pub path: PathBuf,
    pub header: las::Header,
    /// The point format as stored.
    pub format: u8,
    /// The points' CRS (the file's WKT, else the one given).
    pub crs: Crs,
    pub frame: OutputFrame,
    /// The calibration the points were made with.
    pub model: SensorModel,
    pub strip_base: TimeBase,
    pub times: TimeMatch,
    /// The trajectory's first and last epoch (its own time base).
    pub trajectory_span: (f64, f64),
    limits: AlongTrackLimit,
    /// The trajectory's gaps (`[limits]` of the sensor file), and whether points in them are
    /// let through as without a pose (`skip_trajectory_gaps`) instead of refused.
    gaps: Gaps,
    pub skip_gaps: bool,
}

impl Recovery {
    /// Reads `points`' header and checks it: GPS time present, a CRS known (see [`CrsOf`]).
    /// `max_along_track` (rad) overrides the default limit.
    pub fn open(
        points: &Path,
        sensor: &Sensor,
        trajectory: &Trajectory,
        gps_week: Option<u32>,
        crs: CrsOf<'_>,
        max_along_track: Option<f64>,
    ) -> Result<Recovery> {
        let header = crate::io::las::open_reader(points)?.header().clone();
        let format = header
            .point_format()
            .to_u8()
            .map_err(|e| las_read_err(points, e))?;
        if !header.point_format().has_gps_time {
            return Err(Error::file(
                points,
                format!(
                    "point format {format} has no GPS time: the pose of a delivered point is found by its time; give the strip in a point format with GPS time (1, 3, 4, 5 or 6–10)"
                ),
            ));
        }
        let crs = match crs {
            CrsOf::Given(given) => input_crs(points, &header, given.cloned())?,
            CrsOf::Block {
                strip,
                project,
                project_file,
            } => block_crs(points, &header, strip, project, project_file)?,
        };
        let frame = OutputFrame::new(crs.clone())?;
        let span = trajectory.span();
        let strip_base = TimeBase::of_las(header.gps_time_type() == las::GpsTimeType::Standard);
        let times = TimeMatch::new(
            strip_base,
            TimeBase::of_trajectory(span.0, span.1),
            span,
            gps_week,
        );
        let t = header.transforms();
        let quantum = [t.x.scale.abs(), t.y.scale.abs(), t.z.scale.abs()];
        let limits = AlongTrackLimit::new(max_along_track, sensor, &frame, quantum);
        Ok(Recovery {
            path: points.to_path_buf(),
            header,
            format,
            crs,
            frame,
            model: sensor.model(),
            strip_base,
            times,
            trajectory_span: span,
            limits,
            gaps: gaps_of(trajectory, &sensor.limits),
            skip_gaps: sensor.limits.skip_trajectory_gaps,
        })
    }

    /// Recovers the observations of the point (x, y, z in the strip's CRS) recorded at strip
    /// time `t_strip`, with the checks every use of them shares; `block` places it in ECEF
    /// (from [`OutputFrame::for_block_inverse`] of `self.frame` over the point's block).
    #[inline]
    pub fn point(
        &self,
        interp: &mut Interpolator<'_>,
        block: &BlockLocation<'_>,
        [x, y, z, t_strip]: [f64; 4],
    ) -> Recovered {
        let time = self.times.to_trajectory(t_strip);
        if let Some((a, b)) = self.gaps.containing(time) {
            return Recovered::InGap(a, b);
        }
        let Some(pose) = interp.pose(time) else {
            return Recovered::Outside;
        };
        let Ok(at) = block.locate([x, y, z]) else {
            return Recovered::Outside;
        };
        let beam = recover(&self.model, &pose, at.ecef);
        if beam.range_obs.is_nan() || beam.range_obs <= 0.0 {
            return Recovered::BadRange(beam.range_obs);
        }
        let limit = self.limits.at(beam.range_obs);
        if beam.along_track.abs() > limit {
            return Recovered::BadAlong(beam.along_track, limit);
        }
        Recovered::Done {
            time,
            pose,
            at,
            beam,
        }
    }

    /// The bad input a refused recovery shows at `record` (1-based), strip time `t` (s);
    /// `None` for a done one. Points outside the trajectory are refused too unless the caller
    /// handles them (`rigor tpu` writes them with NaN σ).
    pub fn refusal(
        &self,
        record: u64,
        t: f64,
        outcome: &Recovered,
        trajectory: &Path,
    ) -> Option<Error> {
        let path = &self.path;
        match *outcome {
            Recovered::Done { .. } => None,
            Recovered::Outside => Some(Error::record(
                path,
                record,
                "gps_time",
                format!(
                    "the point's time {t:.6} s ({}) is {:.6} s in the trajectory's time base ({}), outside the trajectory {} ({:.3} to {:.3} s): a delivered strip of a block must lie within the trajectory it was made with (a point without a pose has no observations, and every record keeps its place in the files rigor writes); give the whole trajectory, or cut those points from the strip{}",
                    self.strip_base,
                    self.times.to_trajectory(t),
                    self.times.trajectory,
                    trajectory.display(),
                    self.trajectory_span.0,
                    self.trajectory_span.1,
                    if self.times.week_inferred() {
                        " (the GPS week was matched by overlap)"
                    } else {
                        "; check the GPS week given"
                    }
                ),
            )),
            Recovered::InGap(a, b) => Some(Error::record(
                path,
                record,
                "gps_time",
                format!(
                    "the point's time {t:.6} s ({}) is {:.6} s in the trajectory's time base, inside a {:.3} s gap of the trajectory {} (no epoch from {a} s to {b} s; at most {:.3} s is interpolated across): its pose would be guessed. Fill the gap, or set `[limits] skip_trajectory_gaps = true` in the sensor file to write such points without σ (counted and reported), or `max_trajectory_gap_s` to interpolate across",
                    self.strip_base,
                    self.times.to_trajectory(t),
                    b - a,
                    trajectory.display(),
                    self.gaps.max_gap_s
                ),
            )),
            Recovered::BadRange(r) => Some(Error::record(
                path,
                record,
                "x, y, z",
                format!(
                    "the point lies {:.3} m from the scanner at its GPS time {t:.6} s, against the beam (recovered range r_obs = {r:.3} m ≤ 0): the trajectory, the time base or the sensor's lever arm does not belong to these points",
                    (r + self.model.range_offset).abs()
                ),
            )),
            Recovered::BadAlong(psi, limit) => Some(Error::record(
                path,
                record,
                "x, y, z",
                format!(
                    "the point lies {:.4}° along track off the scan plane (ψ; the limit is {:.4}°): the sensor calibration (usually the boresight) or the trajectory is not the one these points were made with; if the scanner deflects the beam along track by design, give its σ as [stochastic] along_track_angle_deg or raise the limit with --max-along-track",
                    psi.to_degrees(),
                    limit.to_degrees()
                ),
            )),
        }
    }

    /// The inverse projection of a block of points (x, y, z, t).
    pub fn block_of(&self, points: &[[f64; 4]]) -> BlockLocation<'_> {
        self.frame
            .for_block_inverse(points.iter().map(|p| [p[0], p[1], p[2]]))
    }

    /// Recovers every point of `xyzt` on all cores into `out` (one per point, same order).
    pub fn points_par(
        &self,
        interp: &Interpolator<'_>,
        xyzt: &[[f64; 4]],
        out: &mut Vec<Recovered>,
    ) {
        out.clear();
        out.resize(xyzt.len(), Recovered::Outside);
        xyzt.par_chunks(BLOCK)
            .zip(out.par_chunks_mut(BLOCK))
            .for_each(|(points, out)| {
                let mut cursor = interp.clone();
                let block = self.block_of(points);
                for (p, o) in points.iter().zip(out.iter_mut()) {
                    *o = self.point(&mut cursor, &block, *p);
                }
            });
    }
}

/// Streams the recovered observations of a delivered strip: one [`Pulse`] per record, in
/// record order (time in the trajectory's base, r_obs, Θ_obs, ψ, returns, intensity), refusing
/// the strip at the first record without observations (see the module doc).
pub struct DeliveredReader<'a> {
    recovery: &'a Recovery,
    interp: Interpolator<'a>,
    trajectory: PathBuf,
    reader: las::Reader,
    /// Records read so far.
    records: u64,
    xyzt: Vec<[f64; 4]>,
    outcomes: Vec<Recovered>,
}

impl<'a> DeliveredReader<'a> {
    /// `interp` interpolates the trajectory `recovery` was opened with (its file `trajectory`,
    /// for messages).
    pub fn open(
        recovery: &'a Recovery,
        interp: Interpolator<'a>,
        trajectory: &Path,
    ) -> Result<DeliveredReader<'a>> {
        let reader = crate::io::las::open_reader(&recovery.path)?;
        Ok(DeliveredReader {
            recovery,
            interp,
            trajectory: trajectory.to_path_buf(),
            reader,
            records: 0,
            xyzt: Vec::new(),
            outcomes: Vec::new(),
        })
    }

    /// Appends the pulses of up to `max` records to `out`; returns how many (0 at the end).
    pub fn read_chunk(&mut self, out: &mut Vec<Pulse>, max: usize) -> Result<usize> {
        let path = &self.recovery.path;
        let data = crate::io::las::read_points_from(&mut self.reader, path, max as u64)?;
        if data.is_empty() {
            return Ok(0);
        }
        let Some(times) = data.gps_time() else {
            return Err(Error::Internal("GPS time vanished".into()));
        };
        self.xyzt.clear();
        self.xyzt.extend(
            data.x()
                .zip(data.y())
                .zip(data.z())
                .zip(times)
                .map(|(((x, y), z), t)| [x, y, z, t]),
        );
        self.recovery
            .points_par(&self.interp, &self.xyzt, &mut self.outcomes);
        out.reserve(data.len());
        for (k, ((o, p), (returns, intensity))) in self
            .outcomes
            .iter()
            .zip(&self.xyzt)
            .zip(
                data.return_number()
                    .zip(data.number_of_returns())
                    .zip(data.intensity()),
            )
            .enumerate()
        {
            let record = self.records + k as u64 + 1;
            match o {
                Recovered::Done { time, beam, .. } => {
                    out.push(pulse_of(beam, *time, returns, intensity));
                }
                other => {
                    return Err(self
                        .recovery
                        .refusal(record, p[3], other, &self.trajectory)
                        .expect("a refused outcome"));
                }
            }
        }
        self.records += data.len() as u64;
        Ok(data.len())
    }

    /// Records in the file (its header's count).
    pub fn count(&self) -> u64 {
        self.recovery.header.number_of_points()
    }
}

/// A strip's observations, raw or recovered from delivered points: the one reader the
/// consumers of observations stream.
pub enum StripReader<'a> {
    Raw(Box<ObservationReader>),
    Delivered(DeliveredReader<'a>),
}

impl StripReader<'_> {
    /// Appends up to `max` records to `out`; returns how many (0 at the end).
    pub fn read_chunk(&mut self, out: &mut Vec<Pulse>, max: usize) -> Result<usize> {
        match self {
            StripReader::Raw(r) => r.read_chunk(out, max),
            StripReader::Delivered(r) => r.read_chunk(out, max),
        }
    }
}

/// The CRS of a block's delivered strip `points` from its header alone (see [`CrsOf::Block`]):
/// bad input when it is not the project's.
pub fn block_crs_of(points: &Path, strip: &str, project: &Crs, project_file: &Path) -> Result<Crs> {
    let reader = crate::io::las::open_reader(points)?;
    block_crs(points, reader.header(), strip, project, project_file)
}

/// How `points`' GPS times map onto `trajectory`'s (FORMATS.md "Delivered points").
pub fn time_match(
    points: &Path,
    trajectory: &Trajectory,
    gps_week: Option<u32>,
) -> Result<TimeMatch> {
    let reader = crate::io::las::open_reader(points)?;
    let span = trajectory.span();
    Ok(TimeMatch::new(
        TimeBase::of_las(reader.header().gps_time_type() == las::GpsTimeType::Standard),
        TimeBase::of_trajectory(span.0, span.1),
        span,
        gps_week,
    ))
}

/// The CRS the file declares (its WKT record or GeoTIFF keys, [`crate::io::las::crs_of`]).
fn file_crs(header: &las::Header) -> Option<std::result::Result<Crs, String>> {
    crate::io::las::crs_of(header).transpose()
}

/// The CRS of a block's delivered strip: the file's, which must be the project's `crs` (any
/// UTM zone for `crs = "utm"`: the zone then comes from the strips), else the project's when
/// it names one. Bad input naming the strip and both CRSs otherwise.
fn block_crs(
    path: &Path,
    header: &las::Header,
    strip: &str,
    project: &Crs,
    project_file: &Path,
) -> Result<Crs> {
    match file_crs(header) {
        Some(Ok(own)) => {
            let fits = match project {
                Crs::UtmAuto => matches!(own, Crs::Utm(_)),
                p => *p == own,
            };
            if fits {
                Ok(own)
            } else {
                Err(Error::file(
                    project_file,
                    format!(
                        "strip {strip}: its delivered points {} are in {} but the project's crs is {}: rigor keeps a delivered strip's coordinates in its own CRS, so every strip of a block must be in the project's; set crs = \"{own}\" or reproject the strip",
                        path.display(),
                        own.name(),
                        project.name(),
                    ),
                ))
            }
        }
        Some(Err(e)) => Err(Error::file(
            path,
            format!("strip {strip}: its CRS is not supported: {e}"),
        )),
        None => match project {
            Crs::UtmAuto => Err(Error::file(
                project_file,
                format!(
                    "strip {strip}: its delivered points {} carry no CRS (no WKT VLR) and the project's crs = \"utm\" names no zone: give the zone of the points (crs = \"utm:32N\")",
                    path.display()
                ),
            )),
            p => Ok(p.clone()),
        },
    }
}

/// The CRS of the points: the file's own (its WKT), else `given`; both must agree.
fn input_crs(path: &Path, header: &las::Header, given: Option<Crs>) -> Result<Crs> {
    let own = file_crs(header);
    match (own, given) {
        (Some(Ok(c)), None) => Ok(c),
        (Some(Ok(c)), Some(g)) if c == g => Ok(c),
        (Some(Ok(c)), Some(g)) => Err(Error::file(
            path,
            format!(
                "its CRS is {} but --crs says {}: drop --crs, or give the strip that belongs to it",
                c.name(),
                g.name()
            ),
        )),
        (Some(Err(e)), None) => Err(Error::file(path, format!("its CRS is not supported: {e}"))),
        (Some(Err(_)) | None, Some(g)) => Ok(g),
        (None, None) => Err(Error::file(
            path,
            "carries no CRS (no WKT record, no GeoTIFF keys): give the CRS of its coordinates with --crs",
        )),
    }
}
