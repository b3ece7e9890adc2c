//! `rigor tpu`: the total propagated uncertainty of a delivered strip. Every point of a LAS/LAZ
//! file, with the trajectory and sensor calibration it was made with, is turned back into its
//! observations (MODEL.md §8), its covariance propagated (§6) and written, in the file's own
//! CRS, as σ extra bytes and cBLUE's `total_thu`/`total_tvu`. Everything else of the input is
//! kept: coordinates (the same integers), every field, every VLR and EVLR.
//!
//! Three stages on their own threads, as in georeferencing: a reader decodes chunks of points,
//! the compute stage recovers and propagates on all cores, a writer encodes. Memory is bounded
//! by the chunks in flight; the output appears under its name only when complete.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use super::along_track::{AlongTrackStats, AlongTrackSummary};
use super::extra_bytes::ExtraLayout;
use super::recover::{pulse_of, recover};
use super::timebase::{TimeBase, TimeMatch};
use crate::crs::Crs;
use crate::georef::cpu::{GeorefPoint, georeference_pulse_with_covariance};
use crate::georef::output::OutputFrame;
use crate::georef::pipeline::SIGMA_DIMS;
use crate::io::atomic::TempPath;
use crate::sensor::{Sensor, SensorModel};
use crate::trajectory::{Interpolator, Trajectory};
use crate::uncertainty::SigmaModel;
use crate::{Error, Result};

/// Points per chunk.
const CHUNK: u64 = 1 << 17;
/// Points per rayon block (each with its own trajectory cursor).
const BLOCK: usize = 8 * 1024;
/// The along-track limit's floor for a line scanner (rad): 0.05°, 0.9 m at 1 km. Smaller
/// systematic ψ are reported, not refused.
const ALONG_TRACK_FLOOR: f64 = 0.05 * std::f64::consts::PI / 180.0;
/// Agreement of the forward model with the input point beyond which the run is an internal
/// failure (m): the inverse is exact to rounding (~1e-9 m).
const ROUND_TRIP_LIMIT: f64 = 1e-4;

/// What to compute and where to write it.
#[derive(Debug, Clone)]
pub struct TpuJob {
    /// The delivered strip (LAS/LAZ 1.2–1.4 with GPS time).
    pub points: PathBuf,
    /// The trajectory the points were made with: SBET or CSV.
    pub trajectory: PathBuf,
    /// smrmsg accuracy file, when given.
    pub accuracy: Option<PathBuf>,
    /// The sensor calibration the points were made with, and the σ of the observations.
    pub sensor: PathBuf,
    /// GPS week of whichever side counts week seconds, when the data cannot tell it.
    pub gps_week: Option<u32>,
    /// The CRS of the points when the file carries none.
    pub crs: Option<Crs>,
    /// Largest |ψ| accepted (rad); `None`: max(5 σ_ψ, 0.05°) plus the quantisation's share.
    pub max_along_track: Option<f64>,
    /// `.las` or `.laz`.
    pub output: PathBuf,
}

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct TpuReport {
    pub points: u64,
    /// Points whose time lies outside the trajectory: written with NaN σ.
    pub outside_trajectory: u64,
    pub first_outside_record: Option<u64>,
    pub strip_time_base: String,
    pub trajectory_time_base: String,
    pub week_inferred: bool,
    pub crs: String,
    pub point_format_in: u8,
    pub point_format_out: u8,
    /// Input extra-bytes fields replaced by rigor's of the same name.
    pub replaced_fields: Vec<String>,
    /// Largest distance between an input point and the forward model of its recovered
    /// observations (m).
    pub max_round_trip_m: f64,
    /// Recovered r_obs range (m).
    pub range_m: [f64; 2],
    pub along_track: AlongTrackSummary,
    pub seconds: f64,
}

/// One point's result from the compute stage.
#[derive(Debug, Clone, Copy)]
enum Outcome {
    Done {
        sigma: [f32; 5],
        along: f64,
        theta: f64,
        range: f64,
        round_trip: f64,
    },
    Outside,
    /// The recovered range r_obs (m), not > 0.
    BadRange(f64),
    /// ψ (rad) and the limit it passed.
    BadAlong(f64, f64),
}

/// A chunk of input records on its way through the stages.
struct Chunk {
    first_record: u64,
    data: las::PointData,
}

/// Runs the job; `progress` gets (points done, points in all).
pub fn run(job: &TpuJob, progress: &(dyn Fn(u64, u64) + Sync)) -> Result<TpuReport> {
    let start = Instant::now();
    let path = &job.points;
    let header = las::Reader::from_path(path)
        .map_err(|e| las_err(path, e))?
        .header()
        .clone();
    let format_in = header
        .point_format()
        .to_u8()
        .map_err(|e| las_err(path, e))?;
    if !header.point_format().has_gps_time {
        return Err(Error::file(
            path,
            format!(
                "point format {format_in} has no GPS time: the pose of a delivered point is found by its time; give the strip in a point format with GPS time (1, 3, 4, 5 or 6–10)"
            ),
        ));
    }
    let crs = input_crs(path, &header, job.crs.clone())?;
    let frame = OutputFrame::new(crs)?;
    let sensor = Sensor::load(&job.sensor)?;
    let model = sensor.model();
    let sigma = SigmaModel::from_sensor(&sensor);
    let trajectory = Trajectory::load(&job.trajectory, job.accuracy.as_deref(), None)?;
    let span = trajectory.span();
    let strip_base = TimeBase::of_las(header.gps_time_type() == las::GpsTimeType::Standard);
    let times = TimeMatch::new(
        strip_base,
        TimeBase::of_trajectory(span.0, span.1),
        span,
        job.gps_week,
    );
    let quantum = {
        let t = header.transforms();
        t.x.scale.abs().max(t.y.scale.abs()).max(t.z.scale.abs())
    };
    let limits = AlongTrackLimit::new(job.max_along_track, &sensor, &frame, quantum);

    let layout = ExtraLayout::new(
        header
            .all_vlrs()
            .find(|v| v.user_id == "LASF_Spec" && v.record_id == 4)
            .map(|v| v.data.as_slice()),
        usize::from(header.point_format().extra_bytes),
        &SIGMA_DIMS,
    )
    .map_err(|m| Error::file(path, m))?;
    let out_header = output_header(&header, &layout, &frame, &job.output)?;
    let out_header_copy = out_header.clone();
    let format_out = out_header
        .point_format()
        .to_u8()
        .map_err(|e| Error::Internal(e.to_string()))?;

    let temp = TempPath::new(&job.output)?;
    let file = BufWriter::with_capacity(1 << 20, temp.create()?);
    let writer = las::Writer::new(file, out_header).map_err(|e| las_write_err(&job.output, e))?;

    let total = header.number_of_points();
    let (chunk_tx, chunk_rx) = sync_channel::<Result<Chunk>>(2);
    let (out_tx, out_rx) = sync_channel::<las::PointData>(2);
    let interp = trajectory.interpolator();
    let stage = Compute {
        out_records: las::PointDataBuilder::new().for_header(&out_header_copy),
        model: &model,
        sigma: &sigma,
        frame: &frame,
        times: &times,
        limits: &limits,
        layout: &layout,
        path,
    };
    let output = job.output.clone();
    let (computed, written) = std::thread::scope(|s| {
        s.spawn(move || read_chunks(path, chunk_tx));
        let writing = s.spawn(move || write_chunks(writer, &output, out_rx));
        let computed = stage.run(&interp, chunk_rx, out_tx, &|done| progress(done, total));
        let written = writing
            .join()
            .map_err(|_| Error::Internal("the LAS writer thread panicked".into()))
            .and_then(|r| r);
        (computed, written)
    });
    let tally = computed?;
    let file = written?;
    if tally.points > 0 && tally.outside == tally.points {
        let (a, b) = tally.time_span;
        return Err(Error::record(
            path,
            1,
            "gps_time",
            format!(
                "no point lies within the trajectory {}: the points span {a:.3} to {b:.3} s ({strip_base}), the trajectory {:.3} to {:.3} s ({}); check that both belong to the same flight{}",
                job.trajectory.display(),
                span.0,
                span.1,
                times.trajectory,
                if times.week_inferred() {
                    " (the GPS week was matched by overlap)".to_string()
                } else {
                    format!(
                        " and that --gps-week {} is the week of the week-seconds times",
                        job.gps_week.map_or("N".into(), |w| w.to_string())
                    )
                }
            ),
        ));
    }
    file.sync_all().map_err(|e| Error::io(&job.output, e))?;
    drop(file);
    temp.commit()?;
    Ok(TpuReport {
        points: tally.points,
        outside_trajectory: tally.outside,
        first_outside_record: tally.first_outside,
        strip_time_base: strip_base.to_string(),
        trajectory_time_base: times.trajectory.to_string(),
        week_inferred: times.week_inferred(),
        crs: frame.crs().name(),
        point_format_in: format_in,
        point_format_out: format_out,
        replaced_fields: layout.replaced.clone(),
        max_round_trip_m: tally.max_round_trip,
        range_m: if tally.range.0.is_finite() {
            [tally.range.0, tally.range.1]
        } else {
            [0.0, 0.0]
        },
        along_track: tally.along.summary(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The CRS of the points: the file's own (its WKT), else `--crs`; both must agree.
fn input_crs(path: &Path, header: &las::Header, given: Option<Crs>) -> Result<Crs> {
    let own = header
        .get_wkt_crs_bytes()
        .map(|b| {
            let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
            String::from_utf8_lossy(&b[..end]).into_owned()
        })
        .and_then(|wkt| epsg_of_wkt(&wkt))
        .map(|code| format!("EPSG:{code}").parse::<Crs>());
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
            "carries no CRS (no WKT VLR): give the CRS of its coordinates with --crs",
        )),
    }
}

/// The EPSG code of a WKT's outermost object (its last AUTHORITY / ID node).
fn epsg_of_wkt(wkt: &str) -> Option<u32> {
    let upper = wkt.to_ascii_uppercase();
    let at = upper
        .rfind("AUTHORITY[\"EPSG\",")
        .map(|i| i + "AUTHORITY[\"EPSG\",".len())
        .or_else(|| {
            upper
                .rfind("ID[\"EPSG\",")
                .map(|i| i + "ID[\"EPSG\",".len())
        })?;
    let digits: String = upper[at..]
        .trim_start_matches('"')
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.parse().ok()
}

/// The output header: the input's, as LAS 1.4 with an extended point format (6–10) when the
/// input's is older, the extra bytes of `layout`, and a WKT VLR when the input had none.
fn output_header(
    input: &las::Header,
    layout: &ExtraLayout,
    frame: &OutputFrame,
    output: &Path,
) -> Result<las::Header> {
    let mut b = las::Builder::from(input.clone());
    b.version = las::Version::new(1, 4);
    let mut format = *input.point_format();
    if !format.is_extended {
        format.extend();
    }
    format.extra_bytes =
        u16::try_from(layout.len).map_err(|_| Error::file(output, "too many extra bytes"))?;
    format.is_compressed = output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("laz"));
    b.point_format = format;
    let is_ours = |v: &las::Vlr| {
        v.user_id == "LASF_Spec" && v.record_id == 4
            || v.user_id == "laszip encoded" && v.record_id == 22204
    };
    b.vlrs.retain(|v| !is_ours(v));
    b.evlrs.retain(|v| !is_ours(v));
    b.vlrs.push(layout.vlr.clone());
    let has_wkt = b
        .vlrs
        .iter()
        .chain(b.evlrs.iter())
        .any(|v| v.user_id == "LASF_Projection" && v.record_id == 2112);
    if !has_wkt {
        let mut wkt = frame.crs().wkt()?.into_bytes();
        wkt.push(0);
        b.vlrs.push(las::Vlr {
            user_id: "LASF_Projection".into(),
            record_id: 2112,
            description: "OGC WKT coordinate system".into(),
            data: wkt,
        });
    }
    b.has_wkt_crs = true;
    b.generating_software = format!("rigor {} tpu", env!("CARGO_PKG_VERSION"));
    b.into_header().map_err(|e| las_write_err(output, e))
}

/// Largest |ψ| a point may show: the user's, or max(5 σ_ψ, 0.05°); plus the share of the
/// coordinates' quantisation (√3/2 quanta, plus 1 mm for the producer's interpolation) at the
/// point's range.
#[derive(Debug, Clone, Copy)]
struct AlongTrackLimit {
    base: f64,
    slack_m: f64,
}

impl AlongTrackLimit {
    fn new(given: Option<f64>, sensor: &Sensor, frame: &OutputFrame, quantum: f64) -> Self {
        // Geographic quanta are degrees; ECEF and grids metres.
        let quantum_m = match frame {
            OutputFrame::Ecef | OutputFrame::Utm(_) => quantum,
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

/// What the compute stage counts.
struct Tally {
    points: u64,
    outside: u64,
    first_outside: Option<u64>,
    max_round_trip: f64,
    range: (f64, f64),
    time_span: (f64, f64),
    along: AlongTrackStats,
}

struct Compute<'a> {
    /// Builds the output slabs in the output's format and transforms.
    out_records: las::PointDataBuilder,
    model: &'a SensorModel,
    sigma: &'a SigmaModel,
    frame: &'a OutputFrame,
    times: &'a TimeMatch,
    limits: &'a AlongTrackLimit,
    layout: &'a ExtraLayout,
    path: &'a Path,
}

impl Compute<'_> {
    fn run(
        &self,
        interp: &Interpolator<'_>,
        rx: Receiver<Result<Chunk>>,
        tx: SyncSender<las::PointData>,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<Tally> {
        let mut tally = Tally {
            points: 0,
            outside: 0,
            first_outside: None,
            max_round_trip: 0.0,
            range: (f64::INFINITY, f64::NEG_INFINITY),
            time_span: (f64::INFINITY, f64::NEG_INFINITY),
            along: AlongTrackStats::default(),
        };
        let mut outcomes = Vec::new();
        let mut values = Vec::new();
        for chunk in rx {
            let chunk = chunk?;
            let data = &chunk.data;
            let xyzt: Vec<[f64; 4]> = match data.gps_time() {
                Some(times) => data
                    .x()
                    .zip(data.y())
                    .zip(data.z())
                    .zip(times)
                    .map(|(((x, y), z), t)| [x, y, z, t])
                    .collect(),
                None => return Err(Error::Internal("GPS time vanished".into())),
            };
            outcomes.clear();
            outcomes.resize(xyzt.len(), Outcome::Outside);
            xyzt.par_chunks(BLOCK)
                .zip(outcomes.par_chunks_mut(BLOCK))
                .for_each(|(points, out)| {
                    let mut cursor = interp.clone();
                    for (p, o) in points.iter().zip(out.iter_mut()) {
                        *o = self.point(&mut cursor, p);
                    }
                });
            values.clear();
            for (k, (p, o)) in xyzt.iter().zip(&outcomes).enumerate() {
                let record = chunk.first_record + k as u64;
                tally.time_span = (tally.time_span.0.min(p[3]), tally.time_span.1.max(p[3]));
                values.push(self.tally(&mut tally, record, p[3], o)?);
            }
            tally.points += xyzt.len() as u64;
            if tx.send(self.output_records(data, &values)?).is_err() {
                break; // the writer failed; its error is reported by the caller
            }
            progress(tally.points);
        }
        Ok(tally)
    }

    /// Counts one point's outcome; the five σ values to write, or the bad input it shows.
    fn tally(&self, tally: &mut Tally, record: u64, t: f64, o: &Outcome) -> Result<[f32; 5]> {
        match *o {
            Outcome::Done {
                sigma,
                along,
                theta,
                range,
                round_trip,
            } => {
                tally.along.add(along, theta);
                tally.range = (tally.range.0.min(range), tally.range.1.max(range));
                if round_trip > ROUND_TRIP_LIMIT {
                    return Err(Error::Internal(format!(
                        "record {record} of {}: the forward model misses the input point by {round_trip:.3e} m after the inverse",
                        self.path.display(),
                    )));
                }
                tally.max_round_trip = tally.max_round_trip.max(round_trip);
                Ok(sigma)
            }
            Outcome::Outside => {
                tally.outside += 1;
                tally.first_outside.get_or_insert(record);
                Ok([f32::NAN; 5])
            }
            Outcome::BadRange(r) => Err(Error::record(
                self.path,
                record,
                "x, y, z",
                format!(
                    "the point lies {:.3} m from the scanner at its GPS time {t:.6} s, against the beam (recovered range r_obs = {r:.3} m ≤ 0): the trajectory, the time base or the sensor's lever arm does not belong to these points",
                    (r + self.model.range_offset).abs()
                ),
            )),
            Outcome::BadAlong(psi, limit) => Err(Error::record(
                self.path,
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

    /// The output records: each input record with its extra bytes rewritten. Records of an
    /// extended format (6–10) are copied byte for byte; older formats go through `las::Point`,
    /// which turns them into the extended format (the scan angle rank into 0.006° units).
    fn output_records(&self, data: &las::PointData, values: &[[f32; 5]]) -> Result<las::PointData> {
        let internal = |e: las::Error| Error::Internal(format!("encoding points: {e}"));
        let extra_in = usize::from(data.format().extra_bytes);
        let mut extra = Vec::with_capacity(self.layout.len);
        if data.format().is_extended {
            let len = data.record_len();
            let base = len - extra_in;
            let mut bytes = Vec::with_capacity(values.len() * (base + self.layout.len));
            for (rec, v) in data.raw_bytes().chunks_exact(len).zip(values) {
                bytes.extend_from_slice(&rec[..base]);
                self.layout.rewrite(&rec[base..], v, &mut extra);
                bytes.extend_from_slice(&extra);
            }
            return self
                .out_records
                .clone()
                .build_from_bytes(bytes)
                .map_err(internal);
        }
        let mut points = Vec::with_capacity(values.len());
        for (p, v) in data.points().zip(values) {
            let mut p = p.map_err(internal)?;
            self.layout.rewrite(&p.extra_bytes, v, &mut extra);
            p.extra_bytes.clone_from(&extra);
            points.push(p);
        }
        self.out_records
            .clone()
            .build_from_points(points)
            .map_err(internal)
    }

    /// Recovery, checks and propagation for one point.
    #[inline]
    fn point(&self, interp: &mut Interpolator<'_>, &[x, y, z, t_strip]: &[f64; 4]) -> Outcome {
        let t = self.times.to_trajectory(t_strip);
        let Some(pose) = interp.pose(t) else {
            return Outcome::Outside;
        };
        let Ok(ecef) = self.frame.to_ecef([x, y, z]) else {
            return Outcome::Outside;
        };
        let beam = recover(self.model, &pose, ecef);
        if !(beam.range_obs > 0.0) {
            return Outcome::BadRange(beam.range_obs);
        }
        let limit = self.limits.at(beam.range_obs);
        if beam.along_track.abs() > limit {
            return Outcome::BadAlong(beam.along_track, limit);
        }
        let pulse = pulse_of(&beam, t, (1, 1), 0);
        let ts = interp.sigma(t).unwrap_or(self.sigma.default_trajectory);
        let g = georeference_pulse_with_covariance(self.model, self.sigma, &pose, &ts, &pulse);
        let round_trip = (nalgebra::Vector3::from(g.ecef) - nalgebra::Vector3::from(ecef)).norm();
        let at_input = GeorefPoint { ecef, ..g };
        let (_, s) = self.frame.project_with_sigma(&at_input);
        Outcome::Done {
            sigma: [
                s.sigma[0] as f32,
                s.sigma[1] as f32,
                s.sigma[2] as f32,
                s.total_thu as f32,
                s.total_tvu as f32,
            ],
            along: beam.along_track,
            theta: beam.beam_angle,
            range: beam.range_obs,
            round_trip,
        }
    }
}

fn read_chunks(path: &Path, tx: SyncSender<Result<Chunk>>) {
    // The reader is not `Send`: it is opened on this thread.
    let mut reader = match las::Reader::from_path(path) {
        Ok(r) => r,
        Err(e) => {
            let _ = tx.send(Err(las_err(path, e)));
            return;
        }
    };
    let mut record = 1u64;
    loop {
        let data = match reader.read_points(CHUNK) {
            Ok(d) => d,
            Err(e) => {
                let _ = tx.send(Err(las_err(path, e)));
                return;
            }
        };
        if data.is_empty() {
            return;
        }
        let n = data.len() as u64;
        if tx
            .send(Ok(Chunk {
                first_record: record,
                data,
            }))
            .is_err()
        {
            return;
        }
        record += n;
    }
}

fn write_chunks(
    mut writer: las::Writer<BufWriter<File>>,
    path: &Path,
    rx: Receiver<las::PointData>,
) -> Result<File> {
    for data in rx {
        writer
            .write_points(&data)
            .map_err(|e| las_write_err(path, e))?;
    }
    writer.close().map_err(|e| las_write_err(path, e))?;
    writer
        .into_inner()
        .map_err(|e| las_write_err(path, e))?
        .into_inner()
        .map_err(|e| Error::io(path, e.into_error()))
}

fn las_err(path: &Path, e: las::Error) -> Error {
    match e {
        las::Error::Io(io) => Error::io(path, io),
        other => Error::file(path, format!("not a readable LAS/LAZ file: {other}")),
    }
}

fn las_write_err(path: &Path, e: las::Error) -> Error {
    match e {
        las::Error::Io(io) => Error::io(path, io),
        other => Error::Internal(format!("writing {}: {other}", path.display())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epsg_code_of_the_outermost_wkt_object() {
        let utm = Crs::Utm(crate::frames::utm::UtmZone::new(32, true).unwrap());
        assert_eq!(epsg_of_wkt(&utm.wkt().unwrap()), Some(32632));
        assert_eq!(epsg_of_wkt(&Crs::Ecef.wkt().unwrap()), Some(4978));
        assert_eq!(
            epsg_of_wkt("PROJCRS[\"x\",BASEGEOGCRS[\"y\",ID[\"EPSG\",4326]],ID[\"EPSG\",2154]]"),
            Some(2154)
        );
        assert_eq!(epsg_of_wkt("LOCAL_CS[\"nothing\"]"), None);
    }
}
