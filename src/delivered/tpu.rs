//! `rigor tpu`: the total propagated uncertainty of a delivered strip. Every point of a LAS/LAZ
//! file, with the trajectory and sensor calibration it was made with, is turned back into its
//! observations (MODEL.md §8), its covariance propagated (§6) and written, in the file's own
//! CRS, as σ extra bytes and cBLUE's `total_thu`/`total_tvu`. Everything else of the input is
//! kept: coordinates (the same integers), every field, every VLR and EVLR.
//!
//! [`run_rewrite`] does the same for a delivered strip of a block (`rigor planes`), with the
//! block's checks (its CRS the project's, no point outside the trajectory), and writes a
//! block's adjusted delivered strip (`rigor adjust`): x, y, z re-computed from the recovered
//! observations with the adjusted sensor and the strip's corrections, every other byte kept.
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
use super::recover::pulse_of;
use super::source::{CrsOf, Recovered, Recovery};
use crate::crs::Crs;
use crate::georef::cpu::{georeference_pulse, georeference_pulse_with_covariance};
use crate::georef::output::{BlockLocation, OutputFrame};
use crate::georef::pipeline::{ADJUSTMENT_DIMS, SIGMA_DIMS, StripAdjustment};
use crate::io::atomic::TempPath;
use crate::io::las::las_write_err;
use crate::io::laz_records::LazRecordWriter;
use crate::io::writeback::Writeback;
use crate::sensor::{Sensor, SensorModel};
use crate::trajectory::Interpolator;
use crate::trajectory::plausible;
use crate::uncertainty::SigmaModel;
use crate::{Error, Result};

/// Points per chunk: the reads' size, whole LAZ chunks decompressed in parallel.
const CHUNK: u64 = crate::io::las::READ_POINTS;
/// Points per rayon block (each with its own trajectory cursor).
const BLOCK: usize = 8 * 1024;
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

/// A delivered strip of a block (FORMATS.md "Project file", `points = `), for
/// [`run_rewrite`]: `rigor planes` writes it with σ, `rigor adjust` writes it adjusted.
#[derive(Debug, Clone, Copy)]
pub struct BlockStrip<'a> {
    pub name: &'a str,
    /// The project file and its `crs`: the strip's CRS must be that one (`job.crs` is then
    /// not used).
    pub project_file: &'a Path,
    pub project_crs: &'a Crs,
}

/// How [`run_rewrite`] differs from `rigor tpu`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Rewrite<'a> {
    /// A strip of a block: its CRS checked against the project's, and a point outside the
    /// trajectory refused (bad input) rather than written with NaN σ, so that every record
    /// has observations (source.rs, "Index alignment").
    pub block: Option<BlockStrip<'a>>,
    /// Write the adjusted strip (MODEL.md §8: the points re-computed from their recovered
    /// observations with the adjusted sensor and the strip's corrections): the sensor file of
    /// the adjustment and the strip's corrections, post-adjustment covariance and per-point
    /// tags. Each record keeps every field but x, y, z (re-quantised with the file's scale and
    /// offset) and gets σ, `plane_id` and `residual` as extra bytes. Needs `block`.
    pub adjusted: Option<(&'a Path, &'a StripAdjustment)>,
}

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct TpuReport {
    pub points: u64,
    /// Points whose time lies outside the trajectory: written with NaN σ.
    pub outside_trajectory: u64,
    pub first_outside_record: Option<u64>,
    /// Points in trajectory gaps (`[limits] skip_trajectory_gaps`): written with NaN σ.
    pub in_trajectory_gaps: u64,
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
#[allow(
    clippy::large_enum_variant,
    reason = "one value per point, on the stack or in a reused buffer: boxing would allocate per point"
)]
enum Outcome {
    Done {
        sigma: [f32; 5],
        /// The adjusted point in the strip's CRS (adjusted rewrites only).
        xyz: Option<[f64; 3]>,
        along: f64,
        theta: f64,
        range: f64,
        round_trip: f64,
    },
    Refused(Recovered),
}

/// A chunk of input records on its way through the stages.
struct Chunk {
    first_record: u64,
    data: las::PointData,
}

/// Runs the job; `progress` gets (points done, points in all).
pub fn run(job: &TpuJob, progress: &(dyn Fn(u64, u64) + Sync)) -> Result<TpuReport> {
    run_rewrite(job, &Rewrite::default(), progress)
}

/// [`run`], for a strip of a block and optionally adjusted (see [`Rewrite`]).
pub fn run_rewrite(
    job: &TpuJob,
    rewrite: &Rewrite<'_>,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<TpuReport> {
    let start = Instant::now();
    let path = &job.points;
    if rewrite.adjusted.is_some() && rewrite.block.is_none() {
        return Err(Error::Internal(
            "an adjusted rewrite is one of a block's strips".into(),
        ));
    }
    let sensor = Sensor::load(&job.sensor)?;
    let (trajectory, _) = plausible::load_checked(
        &job.trajectory,
        job.accuracy.as_deref(),
        None,
        &sensor.limits,
    )?;
    let crs = match &rewrite.block {
        None => CrsOf::Given(job.crs.as_ref()),
        Some(b) => CrsOf::Block {
            strip: b.name,
            project: b.project_crs,
            project_file: b.project_file,
        },
    };
    let recovery = Recovery::open(
        path,
        &sensor,
        &trajectory,
        job.gps_week,
        crs,
        job.max_along_track,
    )?;
    let header = &recovery.header;
    let span = recovery.trajectory_span;
    let times = recovery.times;
    let strip_base = recovery.strip_base;

    // The adjusted strip: the adjusted sensor, its σ with the adjustment's covariance, and the
    // trajectory with the strip's corrections.
    let adjusted = match rewrite.adjusted {
        None => None,
        Some((sensor_file, a)) => {
            let s = Sensor::load(sensor_file)?;
            let mut sigma = SigmaModel::from_sensor(&s);
            if let Some(c) = &a.parameter_covariance {
                sigma.params = c.clone();
            }
            let mut t = trajectory.clone();
            a.trajectory_correction.apply(&mut t);
            Some((s.model(), sigma, t, a.tags.as_slice()))
        }
    };
    let sigma = match &adjusted {
        Some((_, s, _, _)) => s.clone(),
        None => SigmaModel::from_sensor(&sensor),
    };
    let added: Vec<(&str, &str)> = SIGMA_DIMS
        .iter()
        .chain(
            adjusted
                .is_some()
                .then_some(&ADJUSTMENT_DIMS[..])
                .into_iter()
                .flatten(),
        )
        .copied()
        .collect();
    let layout = ExtraLayout::new(
        header
            .all_vlrs()
            .find(|v| v.user_id == "LASF_Spec" && v.record_id == 4)
            .map(|v| v.data.as_slice()),
        usize::from(header.point_format().extra_bytes),
        &added,
    )
    .map_err(|m| Error::file(path, m))?;
    let software = match (&rewrite.block, &adjusted) {
        (None, _) => "tpu",
        (Some(_), None) => "planes",
        (Some(_), Some(_)) => "adjust",
    };
    let out_header = output_header(
        path,
        header,
        &layout,
        &recovery.frame,
        &job.output,
        software,
    )?;
    let out_header_copy = out_header.clone();
    let format_out = out_header
        .point_format()
        .to_u8()
        .map_err(|e| Error::Internal(e.to_string()))?;

    let mut temp = TempPath::new(&job.output)?;
    let file = BufWriter::with_capacity(1 << 20, Writeback::new(temp.create()?));
    let writer = if out_header.point_format().is_compressed {
        Output::Laz(Box::new(LazRecordWriter::new(
            file,
            out_header,
            &job.output,
        )?))
    } else {
        Output::Las(las::Writer::new(file, out_header).map_err(|e| las_write_err(&job.output, e))?)
    };

    let total = header.number_of_points();
    let (chunk_tx, chunk_rx) = sync_channel::<Result<Chunk>>(2);
    let (out_tx, out_rx) = sync_channel::<las::PointData>(2);
    let interp = trajectory.interpolator();
    let stage = Compute {
        out_records: las::PointDataBuilder::new().for_header(&out_header_copy),
        transforms: *out_header_copy.transforms(),
        recovery: &recovery,
        sigma: &sigma,
        frame: &recovery.frame,
        layout: &layout,
        path,
        output: &job.output,
        trajectory: &job.trajectory,
        refuse_outside: rewrite.block.is_some(),
        adjusted: adjusted.as_ref().map(|(m, _, t, tags)| Adjusted {
            model: m,
            interp: t.interpolator(),
            tags,
        }),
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
        in_trajectory_gaps: tally.in_gaps,
        strip_time_base: strip_base.to_string(),
        trajectory_time_base: times.trajectory.to_string(),
        week_inferred: times.week_inferred(),
        crs: recovery.frame.crs().name(),
        point_format_in: recovery.format,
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

/// The output header: the input's (`points` names it in messages), as LAS 1.4 with an
/// extended point format (6–10) when the input's is older, the extra bytes of `layout`, and a
/// WKT VLR when the input had none.
pub fn output_header(
    points: &Path,
    input: &las::Header,
    layout: &ExtraLayout,
    frame: &OutputFrame,
    output: &Path,
    software: &str,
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
    // Every other (E)VLR goes to the output as it is; the `las` crate reads a user id or
    // description that is not UTF-8 with replacement characters, which may no longer fit the
    // record's 16 or 32 bytes.
    for (k, v) in b.vlrs.iter().chain(b.evlrs.iter()).enumerate() {
        if v.user_id.len() > 16 || v.description.len() > 32 {
            return Err(Error::file(
                points,
                format!(
                    "(E)VLR {} (record id {}) has a user id or description that is not text \
                     ({:?}): rigor tpu copies every record to its output and cannot write this \
                     one; the file is damaged",
                    k + 1,
                    v.record_id,
                    v.user_id
                ),
            ));
        }
    }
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
    b.generating_software = format!("rigor {} {software}", env!("CARGO_PKG_VERSION"));
    b.into_header().map_err(|e| las_write_err(output, e))
}

/// What the compute stage counts.
struct Tally {
    points: u64,
    outside: u64,
    first_outside: Option<u64>,
    /// Points in trajectory gaps, written without σ (`skip_trajectory_gaps`).
    in_gaps: u64,
    max_round_trip: f64,
    range: (f64, f64),
    time_span: (f64, f64),
    along: AlongTrackStats,
}

/// The adjusted forward model of an adjusted rewrite.
struct Adjusted<'a> {
    model: &'a SensorModel,
    /// Over the trajectory with the strip's corrections applied.
    interp: Interpolator<'a>,
    /// (0-based record index, tie plane id, residual), sorted by index.
    tags: &'a [(u64, i32, f32)],
}

struct Compute<'a> {
    /// Builds the output slabs in the output's format and transforms.
    out_records: las::PointDataBuilder,
    transforms: las::Vector<las::Transform>,
    recovery: &'a Recovery,
    /// σ of the observations and parameters the written σ are propagated with.
    sigma: &'a SigmaModel,
    frame: &'a OutputFrame,
    layout: &'a ExtraLayout,
    path: &'a Path,
    output: &'a Path,
    trajectory: &'a Path,
    refuse_outside: bool,
    adjusted: Option<Adjusted<'a>>,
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
            in_gaps: 0,
            max_round_trip: 0.0,
            range: (f64::INFINITY, f64::NEG_INFINITY),
            time_span: (f64::INFINITY, f64::NEG_INFINITY),
            along: AlongTrackStats::default(),
        };
        let dims = self.layout_values();
        let mut outcomes = Vec::new();
        let mut values = Vec::new();
        let mut xyz = Vec::new();
        let mut tag_cursor = 0usize;
        for chunk in rx {
            crate::cancel::check()?;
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
            outcomes.resize(xyzt.len(), Outcome::Refused(Recovered::Outside));
            xyzt.par_chunks(BLOCK)
                .zip(outcomes.par_chunks_mut(BLOCK))
                .for_each(|(points, out)| {
                    let mut cursor = interp.clone();
                    let mut adjusted = self.adjusted.as_ref().map(|a| a.interp.clone());
                    let block = self.recovery.block_of(points);
                    for (p, o) in points.iter().zip(out.iter_mut()) {
                        *o = self.point(&mut cursor, &block, adjusted.as_mut(), p);
                    }
                });
            values.clear();
            xyz.clear();
            for (k, (p, o)) in xyzt.iter().zip(&outcomes).enumerate() {
                let record = chunk.first_record + k as u64;
                tally.time_span = (tally.time_span.0.min(p[3]), tally.time_span.1.max(p[3]));
                let (sigma, moved) = self.tally(&mut tally, record, p[3], o)?;
                values.extend_from_slice(&sigma);
                if let Some(a) = &self.adjusted {
                    let index = record - 1;
                    while tag_cursor < a.tags.len() && a.tags[tag_cursor].0 < index {
                        tag_cursor += 1;
                    }
                    match a.tags.get(tag_cursor) {
                        Some(&(i, plane, residual)) if i == index => {
                            values.extend_from_slice(&[plane as f32, residual]);
                        }
                        _ => values.extend_from_slice(&[-1.0, 0.0]),
                    }
                    xyz.push(self.quantise(record, moved.unwrap_or([p[0], p[1], p[2]]))?);
                }
            }
            tally.points += xyzt.len() as u64;
            if tx
                .send(self.output_records(data, &values, dims, &xyz)?)
                .is_err()
            {
                break; // the writer failed; its error is reported by the caller
            }
            progress(tally.points);
        }
        Ok(tally)
    }

    /// Values written per point after the kept extra bytes.
    fn layout_values(&self) -> usize {
        SIGMA_DIMS.len() + if self.adjusted.is_some() { 2 } else { 0 }
    }

    /// Counts one point's outcome; the five σ values to write and the adjusted point, or the
    /// bad input it shows.
    fn tally(
        &self,
        tally: &mut Tally,
        record: u64,
        t: f64,
        o: &Outcome,
    ) -> Result<([f32; 5], Option<[f64; 3]>)> {
        match *o {
            Outcome::Done {
                sigma,
                xyz,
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
                Ok((sigma, xyz))
            }
            Outcome::Refused(Recovered::Outside) if !self.refuse_outside => {
                tally.outside += 1;
                tally.first_outside.get_or_insert(record);
                Ok(([f32::NAN; 5], None))
            }
            Outcome::Refused(Recovered::InGap(..))
                if !self.refuse_outside && self.recovery.skip_gaps =>
            {
                tally.in_gaps += 1;
                Ok(([f32::NAN; 5], None))
            }
            Outcome::Refused(r) => Err(self
                .recovery
                .refusal(record, t, &r, self.trajectory)
                .unwrap_or_else(|| Error::Internal("a refusal without reason".into()))),
        }
    }

    /// The integer coordinates of an adjusted point in the file's scale and offset.
    fn quantise(&self, record: u64, p: [f64; 3]) -> Result<[i32; 3]> {
        let t = &self.transforms;
        let q = [t.x.inverse(p[0]), t.y.inverse(p[1]), t.z.inverse(p[2])];
        match q {
            [Ok(x), Ok(y), Ok(z)] => Ok([x, y, z]),
            _ => Err(Error::file(
                self.output,
                format!(
                    "record {record} of {}: the adjusted point ({:.3}, {:.3}, {:.3}) does not fit the delivered file's coordinates (scale {}, offset {} in 32-bit integers): the adjustment moved it by kilometres; check the adjustment",
                    self.path.display(),
                    p[0],
                    p[1],
                    p[2],
                    t.x.scale,
                    t.x.offset
                ),
            )),
        }
    }

    /// The output records: each input record with its extra bytes rewritten (and, adjusted,
    /// its x, y, z replaced by `xyz`). Records of an extended format (6–10) are copied byte for
    /// byte; older formats go through `las::Point`, which turns them into the extended format
    /// (the scan angle rank into 0.006° units).
    fn output_records(
        &self,
        data: &las::PointData,
        values: &[f32],
        dims: usize,
        xyz: &[[i32; 3]],
    ) -> Result<las::PointData> {
        let internal = |e: las::Error| Error::Internal(format!("encoding points: {e}"));
        let extra_in = usize::from(data.format().extra_bytes);
        let mut extra = Vec::with_capacity(self.layout.len);
        let values = values.chunks_exact(dims);
        if data.format().is_extended {
            let len = data.record_len();
            let base = len - extra_in;
            let mut bytes = Vec::with_capacity(data.len() * (base + self.layout.len));
            for (k, (rec, v)) in data.raw_bytes().chunks_exact(len).zip(values).enumerate() {
                let at = bytes.len();
                bytes.extend_from_slice(&rec[..base]);
                if let Some(q) = xyz.get(k) {
                    for (i, c) in q.iter().enumerate() {
                        bytes[at + 4 * i..at + 4 * i + 4].copy_from_slice(&c.to_le_bytes());
                    }
                }
                self.layout.rewrite(&rec[base..], v, &mut extra);
                bytes.extend_from_slice(&extra);
            }
            return self
                .out_records
                .clone()
                .build_from_bytes(bytes)
                .map_err(internal);
        }
        let t = &self.transforms;
        let mut points = Vec::with_capacity(data.len());
        for (k, (p, v)) in data.points().zip(values).enumerate() {
            let mut p = p.map_err(internal)?;
            if let Some(q) = xyz.get(k) {
                p.x = t.x.direct(q[0]);
                p.y = t.y.direct(q[1]);
                p.z = t.z.direct(q[2]);
            }
            self.layout.rewrite(&p.extra_bytes, v, &mut extra);
            p.extra_bytes.clone_from(&extra);
            points.push(p);
        }
        self.out_records
            .clone()
            .build_from_points(points)
            .map_err(internal)
    }

    /// Recovery, checks and propagation for one point; with an adjustment, the point again
    /// from its recovered observations under the adjusted sensor and corrected trajectory.
    #[inline]
    fn point(
        &self,
        interp: &mut Interpolator<'_>,
        block: &BlockLocation<'_>,
        adjusted: Option<&mut Interpolator<'_>>,
        p: &[f64; 4],
    ) -> Outcome {
        let r = self.recovery.point(interp, block, *p);
        let Recovered::Done {
            time,
            pose,
            at,
            beam,
        } = r
        else {
            return Outcome::Refused(r);
        };
        let model = &self.recovery.model;
        let pulse = pulse_of(&beam, time, (1, 1), 0);
        let sigma = |s: &crate::uncertainty::PointSigma| {
            [
                s.sigma[0] as f32,
                s.sigma[1] as f32,
                s.sigma[2] as f32,
                s.total_thu as f32,
                s.total_tvu as f32,
            ]
        };
        let distance =
            |a: [f64; 3]| (nalgebra::Vector3::from(a) - nalgebra::Vector3::from(at.ecef)).norm();
        let (sigma, xyz, round_trip) = match (&self.adjusted, adjusted) {
            (Some(a), Some(cursor)) => {
                let round_trip = distance(georeference_pulse(model, &pose, &pulse).ecef);
                // The corrected trajectory has the same epochs: a pose wherever the original has.
                let Some(pose1) = cursor.pose(time) else {
                    return Outcome::Refused(Recovered::Outside);
                };
                let ts = cursor.sigma(time).unwrap_or(self.sigma.default_trajectory);
                let g =
                    georeference_pulse_with_covariance(a.model, self.sigma, &pose1, &ts, &pulse);
                let (xyz, s) = self.frame.project_with_sigma(&g);
                (sigma(&s), Some(xyz), round_trip)
            }
            _ => {
                let ts = interp.sigma(time).unwrap_or(self.sigma.default_trajectory);
                let g = georeference_pulse_with_covariance(model, self.sigma, &pose, &ts, &pulse);
                let round_trip = distance(g.ecef);
                let s = self.frame.sigma_at(&at, &g.covariance());
                (sigma(&s), None, round_trip)
            }
        };
        Outcome::Done {
            sigma,
            xyz,
            along: beam.along_track,
            theta: beam.beam_angle,
            range: beam.range_obs,
            round_trip,
        }
    }
}

fn read_chunks(path: &Path, tx: SyncSender<Result<Chunk>>) {
    // The reader is not `Send`: it is opened on this thread.
    let mut reader = match crate::io::las::open_reader(path) {
        Ok(r) => r,
        Err(e) => {
            let _ = tx.send(Err(e));
            return;
        }
    };
    let mut record = 1u64;
    loop {
        let data = match crate::io::las::read_points_from(&mut reader, path, CHUNK) {
            Ok(d) => d,
            Err(e) => {
                let _ = tx.send(Err(e));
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

/// The output file's writer: the `las` crate's for LAS; for LAZ laz-rs's parallel compressor,
/// which `las::Writer` drives on one thread ([`LazRecordWriter`]).
enum Output {
    Las(las::Writer<BufWriter<Writeback>>),
    Laz(Box<LazRecordWriter<BufWriter<Writeback>>>),
}

fn write_chunks(writer: Output, path: &Path, rx: Receiver<las::PointData>) -> Result<File> {
    let file = match writer {
        Output::Las(mut writer) => {
            for data in rx {
                writer
                    .write_points(&data)
                    .map_err(|e| las_write_err(path, e))?;
            }
            writer.close().map_err(|e| las_write_err(path, e))?;
            writer.into_inner().map_err(|e| las_write_err(path, e))?
        }
        Output::Laz(mut writer) => {
            for data in rx {
                writer.write(data.raw_bytes())?;
            }
            writer.finish()?
        }
    };
    file.into_inner()
        .map_err(|e| Error::io(path, e.into_error()))?
        .finish()
        .map_err(|e| Error::io(path, e))
}
