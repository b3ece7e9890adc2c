//! Streams one strip from its observation file to a LAS/LAZ file in bounded memory.
//!
//! Three stages on their own threads, linked by bounded channels: a reader decodes fixed-size
//! chunks of pulses, the compute stage georeferences and projects each chunk on all cores
//! (rayon; georeferencing on the GPU instead with `device`), and a writer encodes the points. At most a few chunks are alive at once, whatever
//! the strip's size; the output appears under its name only when complete.

use std::cell::RefCell;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::time::Instant;

use rayon::prelude::*;

use super::cpu::{GeorefPoint, SigmaModel, georeference};
use super::output::OutputFrame;
use super::precision_map::{MapPlane, PrecisionMap};
use super::representable::{self, Files, Grid};
use super::twin::Host;
use crate::crs::{Crs, Horizontal};
use crate::frames::Vec3;
use crate::gpu::{DeviceChoice, Gpu, GpuGeoreferencer};
use crate::io::las::{
    ExtraDim, LasOptions, LasPoint, LasSummary, LasWriter, RecordEncoder, Records,
};
use crate::limits::Limits;
use crate::observations::{
    ObservationReader, ObservationSummary, Pulse, PulseCheck, SensorBounds, csd, summarize,
};
use crate::sensor::{Sensor, SensorModel};
use crate::trajectory::plausible::{self, Gaps};
use crate::trajectory::{Interpolator, TimeWindow, Trajectory};
use crate::uncertainty::ParameterCovariance;
use crate::{Error, Result};

/// Pulses per chunk: about 10 MB of pulses, so a handful of chunks in flight stay far below
/// the memory budget while each is large enough to keep both the cores and the writer busy.
pub const CHUNK: usize = 1 << 16;

/// Pulses per projection block ([`OutputFrame::for_block`]): a UTM fit costs about 60 exact
/// projections, under 5 % of a block this long (41 ms of a 400 kHz scanner, a few metres of
/// strip), and four blocks per chunk keep both cores busy.
pub(crate) const BLOCK: usize = 1 << 14;

/// What to georeference and where to write it.
#[derive(Debug, Clone)]
pub struct GeorefJob {
    /// Required, except for an Optech CSD (its own trajectory), where it must be `None`.
    pub trajectory: Option<PathBuf>,
    /// smrmsg accuracy file, when given (not with a CSD).
    pub accuracy: Option<PathBuf>,
    pub observations: PathBuf,
    /// Required, except for an Optech CSD, whose header holds the calibration: then it may
    /// give the `[stochastic]` σ, and nothing else.
    pub sensor: Option<PathBuf>,
    pub crs: Crs,
    /// `.las` or `.laz`.
    pub output: PathBuf,
    /// Written as each point's point source ID.
    pub strip_id: u16,
    /// Propagate each point's covariance and write σ, THU and TVU as extra bytes.
    pub uncertainty: bool,
    /// Draw mean THU and TVU per ground cell into this PNG (needs `uncertainty`).
    pub precision_map: Option<PathBuf>,
    /// Where the compute stage runs: the f64 CPU reference or the GPU kernel.
    pub device: DeviceChoice,
    /// The block adjustment's corrections for this strip, when writing adjusted strips.
    pub adjustment: Option<std::sync::Arc<StripAdjustment>>,
    /// LAS coordinate scale per axis (x, y, z) in the output CRS's units; `None`: 1 mm (0.001
    /// of the CRS's unit), and for geographic output 1e-9° in longitude and latitude, 0.1 mm in
    /// height ([`OutputFrame::default_scale`]).
    pub scale: Option<[f64; 3]>,
}

impl GeorefJob {
    /// `observations` to `output` in `crs`, as `rigor georef` runs by default: strip 1, σ
    /// propagated, on the CPU, the default scale; no trajectory, accuracy or sensor file yet
    /// (set those that the observations need).
    pub fn new(observations: PathBuf, crs: Crs, output: PathBuf) -> GeorefJob {
        GeorefJob {
            trajectory: None,
            accuracy: None,
            observations,
            sensor: None,
            crs,
            output,
            strip_id: 1,
            uncertainty: true,
            precision_map: None,
            device: DeviceChoice::Cpu,
            adjustment: None,
            scale: None,
        }
    }
}

/// What the block adjustment changes in one strip's georeferencing (the sensor file it
/// writes carries the calibration).
#[derive(Debug, Clone, Default)]
pub struct StripAdjustment {
    /// Added to every trajectory epoch: ΔN, ΔE, ΔD (m), Δroll, Δpitch, Δheading (rad).
    pub trajectory_correction: TrajectoryCorrection,
    /// Replaces the sensor file's parameter σ in the propagation (with `uncertainty`).
    /// [`ParameterCovariance::WithStrip`] is computed on the CPU.
    pub parameter_covariance: Option<ParameterCovariance>,
    /// (LAS point index, tie plane id, residual m), sorted by index: written as the
    /// `plane_id` and `residual` extra bytes (−1 and 0 elsewhere).
    pub tags: Vec<(u64, i32, f32)>,
}

/// A strip's trajectory corrections in time: values at knots (GPS time, ascending),
/// interpolated linearly between them and held at the end values beyond; one knot is a
/// constant correction.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryCorrection {
    pub times: Vec<f64>,
    pub values: Vec<[f64; 6]>,
}

impl Default for TrajectoryCorrection {
    fn default() -> Self {
        TrajectoryCorrection::constant([0.0; 6])
    }
}

impl TrajectoryCorrection {
    pub fn constant(c: [f64; 6]) -> TrajectoryCorrection {
        TrajectoryCorrection {
            times: vec![0.0],
            values: vec![c],
        }
    }

    /// The correction at time `t`.
    pub fn at(&self, t: f64) -> [f64; 6] {
        use crate::adjust::timeline::{blend, locate};
        blend(&self.values, locate(&self.times, t))
    }

    /// Adds the corrections to a trajectory's epochs.
    pub fn apply(&self, t: &mut Trajectory) {
        t.apply_corrections(&|time| self.at(time));
    }
}

/// The extra bytes of an adjusted strip, after the σ ones.
pub const ADJUSTMENT_DIMS: [(&str, &str); 2] = [
    ("plane_id", "tie plane (-1 none, -2 blunder)"),
    ("residual", "distance to adjusted plane (m)"),
];

/// The extra bytes written with uncertainty on (FORMATS.md), float32 metres.
pub const SIGMA_DIMS: [(&str, &str); 5] = [
    ("sigma_x", "1 sigma along the CRS x axis (m)"),
    ("sigma_y", "1 sigma along the CRS y axis (m)"),
    ("sigma_z", "1 sigma along the CRS z axis (m)"),
    ("total_thu", "95% horizontal uncertainty (m)"),
    ("total_tvu", "95% vertical uncertainty (m)"),
];

/// What a georeferencing run did.
#[derive(Debug, Clone)]
pub struct GeorefReport {
    pub pulses: u64,
    pub points_written: u64,
    /// Pulses outside the trajectory's time span (no point written).
    pub outside_trajectory: u64,
    /// 1-based record number of the first such pulse.
    pub first_outside_record: Option<u64>,
    /// Pulses inside a trajectory gap, dropped (with `[limits] skip_trajectory_gaps`).
    pub in_trajectory_gaps: u64,
    /// Gaps in the loaded trajectory (longer than the limit), with or without pulses.
    pub trajectory_gaps: usize,
    pub crs: Crs,
    pub las: LasSummary,
    pub seconds: f64,
}

/// One block of a chunk, computed on one core ([`Compute::block`]).
#[derive(Default)]
struct Block {
    /// The block's records, when encoded as it was computed.
    records: Option<Records>,
    /// Otherwise its LAS points, and `dims` extra values per point, point after point.
    points: Vec<LasPoint>,
    extras: Vec<f32>,
    dims: usize,
    /// Pulses outside the trajectory, and the block index of the first.
    outside: u64,
    first_outside: Option<usize>,
    /// The first point the output's grid cannot hold: its pulse's block index, the point, the
    /// axis.
    misfit: Option<(usize, LasPoint, usize)>,
    /// An encoding failure after the grid check (a bug).
    error: Option<Error>,
}

/// Runs the job; `progress` is called with (pulses done, pulses in all) after each chunk.
pub fn run(job: &GeorefJob, progress: &(dyn Fn(u64, u64) + Sync)) -> Result<GeorefReport> {
    let start = Instant::now();
    // First, so that `--device gpu` without an adapter fails before any work.
    let gpu = Gpu::for_choice(job.device)?;
    let (sensor, summary, mut trajectory, gaps) = if csd::is_csd(&job.observations)? {
        csd_sources(job)?
    } else {
        file_sources(job)?
    };
    if let Some(a) = &job.adjustment {
        a.trajectory_correction.apply(&mut trajectory);
    }
    let frame = OutputFrame::new(resolve_crs(job.crs.clone(), &trajectory, summary.span))?;
    if job.precision_map.is_some() && !job.uncertainty {
        return Err(Error::Usage(
            "a precision map needs the uncertainty: drop --no-uncertainty or --precision-map"
                .into(),
        ));
    }
    let mut options = las_options(&frame, &trajectory, summary.span, job.scale)?;
    let map = job.precision_map.as_ref().map(|_| {
        // Geographic and geocentric points go onto a tangent plane (ECEF's at the offset).
        let plane = match frame.horizontal() {
            Horizontal::Projected => MapPlane::Grid,
            _ if frame == OutputFrame::Ecef => MapPlane::tangent_at(options.offset.into()),
            _ => MapPlane::tangent_at(strip_middle(&trajectory, summary.span).into()),
        };
        Mutex::new(PrecisionMap::new(
            plane,
            strip_length(&trajectory, summary.span),
        ))
    });
    let model = sensor.model();
    let mut sigma = job.uncertainty.then(|| SigmaModel::from_sensor(&sensor));
    if let (Some(s), Some(Some(c))) = (
        &mut sigma,
        job.adjustment
            .as_ref()
            .map(|a| a.parameter_covariance.clone()),
    ) {
        s.params = c;
    }
    let tags = job.adjustment.as_ref().map(|a| a.tags.as_slice());
    let dims = job
        .uncertainty
        .then_some(&SIGMA_DIMS[..])
        .into_iter()
        .flatten()
        .chain(
            tags.is_some()
                .then_some(&ADJUSTMENT_DIMS[..])
                .into_iter()
                .flatten(),
        );
    let units = sigma_units(&frame);
    options.extra_dims = dims
        .enumerate()
        .map(|(i, (n, d))| ExtraDim {
            name: n.to_string(),
            description: match units.get(i) {
                Some(u) if job.uncertainty => u.clone(),
                _ => d.to_string(),
            },
        })
        .collect();
    // The GPU kernel carries calibration covariances only.
    let gpu = gpu.filter(|_| {
        !matches!(
            sigma.as_ref().map(|s| &s.params),
            Some(ParameterCovariance::WithStrip(_) | ParameterCovariance::WithKnots(_))
        )
    });

    let gpu = match gpu {
        Some(g) => Some((
            // Four device chunks per pipeline chunk, so the driver's two slots overlap.
            GpuGeoreferencer::new(g, CHUNK / 4)?,
            Host::new(&model, sigma.as_ref(), &trajectory),
        )),
        None => None,
    };

    let (pulse_tx, pulse_rx) = sync_channel::<Result<Chunk>>(2);
    let (batch_tx, batch_rx) = sync_channel::<Vec<Records>>(2);
    let grid = Grid {
        offset: options.offset,
        scale: options.scale,
    };
    let writer = LasWriter::create(&job.output, options)?;
    let encoder = writer.encoder();
    let observations = job.observations.clone();
    let check = PulseCheck::with_sensor(&sensor);

    let (computed, writer) = std::thread::scope(|s| {
        let limits = sensor.limits;
        s.spawn(move || read_chunks(&observations, check, limits, pulse_tx));
        let writing = s.spawn(move || write_batches(writer, batch_rx));
        let report = |done| progress(done, summary.count);
        let mut stage = Compute {
            gpu,
            model: &model,
            sigma: sigma.as_ref(),
            trajectory: &trajectory,
            frame: &frame,
            strip_id: job.strip_id,
            map: map.as_ref(),
            tags,
            written: 0,
            tag_cursor: 0,
            gaps: &gaps,
            limits: sensor.limits,
            in_gaps: 0,
            max_beam_deg: 0.0,
            bounds: SensorBounds::of(&sensor),
            grid,
            encoder,
            files: Files {
                observations: &job.observations,
                trajectory: job.trajectory.as_deref().unwrap_or(&job.observations),
                output: &job.output,
            },
        };
        let computed = stage
            .run(pulse_rx, batch_tx, &report)
            .map(|c| (c, stage.in_gaps, stage.max_beam_deg));
        let writer = writing
            .join()
            .map_err(|_| Error::Internal("the LAS writer thread panicked".into()))
            .and_then(|r| r);
        (computed, writer)
    });
    let ((pulses, outside, first_outside), in_gaps, max_beam_deg) = computed?;
    let writer = writer?;
    check_strip(
        job,
        &sensor,
        pulses,
        outside,
        in_gaps,
        max_beam_deg,
        &trajectory,
    )?;
    let points_written = writer.points_written();
    let las = writer.finish()?;
    if let (Some(path), Some(map)) = (&job.precision_map, map) {
        let title = format!(
            "{}: predicted 95 % uncertainty ({})",
            job.output.file_name().unwrap_or_default().to_string_lossy(),
            frame.crs().name()
        );
        map.into_inner()
            .map_err(|_| Error::Internal("precision map lock poisoned".into()))?
            .draw(path, &title)?;
        // Listed with the point cloud it shows, so the report knows it is this strip's.
        crate::report::pictures::register(path, &job.output)?;
    }
    Ok(GeorefReport {
        pulses,
        points_written,
        outside_trajectory: outside - in_gaps,
        first_outside_record: first_outside,
        in_trajectory_gaps: in_gaps,
        trajectory_gaps: gaps.spans.len(),
        crs: frame.crs(),
        las,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// What can only be judged once every record is read: an empty file, a strip entirely
/// outside its trajectory (the binary header's times are not trusted), a swath so narrow
/// that the scan angles must be radians.
fn check_strip(
    job: &GeorefJob,
    sensor: &Sensor,
    pulses: u64,
    outside: u64,
    in_gaps: u64,
    max_beam_deg: f64,
    trajectory: &Trajectory,
) -> Result<()> {
    let obs = &job.observations;
    if pulses == 0 {
        return Err(Error::file(
            obs,
            "holds no observations (a header without records?): there is nothing to georeference",
        ));
    }
    if in_gaps == pulses {
        return Err(Error::file(
            obs,
            format!("all {pulses} records fall in trajectory gaps: no point can be computed"),
        ));
    }
    if outside == pulses {
        return Err(all_outside(
            obs,
            &format!("every one of its {pulses} records"),
            job.trajectory.as_deref().unwrap_or(obs),
            trajectory.span(),
        ));
    }
    check_swath(obs, sensor, pulses, max_beam_deg)
}

/// A strip of `pulses` whose widest beam angle is `max_beam_deg` must reach the sensor's
/// minimum swath, or its scan angles are radians read as degrees.
pub(crate) fn check_swath(
    obs: &std::path::Path,
    sensor: &Sensor,
    pulses: u64,
    max_beam_deg: f64,
) -> Result<()> {
    let min = sensor.limits.min_swath_half_angle_deg;
    if pulses >= Limits::SWATH_MIN_RETURNS && max_beam_deg < min {
        return Err(Error::file(
            obs,
            format!(
                "field 'scan_angle': the widest beam angle of all {pulses} records is {max_beam_deg:.4}° (k = {}), a swath narrower than ±{min}°: recorded scan angles are degrees, and these look like radians. A profiling sensor sets `[limits] min_swath_half_angle_deg = 0` in the sensor file",
                sensor.angle_factor
            ),
        ));
    }
    Ok(())
}

/// The observations `obs` (`which` of them) lie outside the trajectory's span (s).
pub(crate) fn all_outside(
    obs: &std::path::Path,
    which: &str,
    trajectory: &std::path::Path,
    (t0, t1): (f64, f64),
) -> Error {
    Error::record(
        obs,
        1,
        "time",
        format!(
            "{which} lies outside the trajectory {} ({t0:.3} s to {t1:.3} s): check that both use the same time base (GPS seconds of week vs. adjusted standard time) and that the files belong to the same flight line",
            trajectory.display()
        ),
    )
}

/// Record `record` of `obs`, at time `t`, falls in the trajectory's gap from `a` to `b`.
pub(crate) fn gap_error(
    obs: &std::path::Path,
    record: u64,
    t: f64,
    (a, b): (f64, f64),
    trajectory: &std::path::Path,
    max_gap_s: f64,
) -> Error {
    Error::record(
        obs,
        record,
        "time",
        format!(
            "{t} s falls in a {:.3} s gap of the trajectory {} (no epoch from {a} s to {b} s; at most {max_gap_s:.3} s is interpolated across): its pose would be guessed, so no point is computed. Fill the gap (reprocess the trajectory), cut the strip there, or set `[limits] skip_trajectory_gaps = true` in the sensor file to drop these pulses (counted and reported), or `max_trajectory_gap_s` to interpolate across",
            b - a,
            trajectory.display(),
        ),
    )
}

/// The sensor, the observations' summary and the trajectory from the job's files.
fn file_sources(job: &GeorefJob) -> Result<(Sensor, ObservationSummary, Trajectory, Gaps)> {
    let required = |path: &Option<PathBuf>, flag: &str| {
        path.clone().ok_or_else(|| {
            Error::Usage(format!(
                "{flag} is required for rigor binary or CSV observations ({}); only an Optech CSD carries its own trajectory and calibration",
                job.observations.display()
            ))
        })
    };
    let (trajectory_path, sensor_path) = (
        required(&job.trajectory, "--trajectory")?,
        required(&job.sensor, "--sensor")?,
    );
    let sensor = Sensor::load(&sensor_path)?;
    let summary = summarize(&job.observations)?;
    let window = summary.span.map(|(a, b)| TimeWindow { start: a, end: b });
    let (t0, t1) = Trajectory::span_of(&trajectory_path)?;
    if let Some((a, b)) = summary.span
        && (b < t0 || a > t1)
    {
        return Err(all_outside(
            &job.observations,
            &format!("every pulse ({a:.3} s to {b:.3} s)"),
            &trajectory_path,
            (t0, t1),
        ));
    }
    let (trajectory, gaps) = plausible::load_checked(
        &trajectory_path,
        job.accuracy.as_deref(),
        window,
        &sensor.limits,
    )?;
    Ok((sensor, summary, trajectory, gaps))
}

/// The same from an Optech CSD: the trajectory and the calibration are the file's, the σ the
/// sensor file's `[stochastic]` (or the defaults).
fn csd_sources(job: &GeorefJob) -> Result<(Sensor, ObservationSummary, Trajectory, Gaps)> {
    for (given, flag, what) in [
        (
            &job.trajectory,
            "--trajectory",
            "its own trajectory (the pose of every pulse)",
        ),
        (
            &job.accuracy,
            "--accuracy",
            "no accuracy; its σ come from the sensor file's [stochastic]",
        ),
    ] {
        if given.is_some() {
            return Err(Error::Usage(format!(
                "{} is an Optech CSD, which carries {what}: drop {flag} (a project strip cannot hold a CSD yet)",
                job.observations.display()
            )));
        }
    }
    let header = csd::CsdReader::open(&job.observations)?.header().clone();
    let sensor = csd::sensor(&header, job.sensor.as_deref())?;
    let summary = summarize(&job.observations)?;
    let trajectory = csd::overview(&job.observations, OVERVIEW_STEP_S)?;
    let gaps = plausible::check(&job.observations, &trajectory, &sensor.limits, false)?;
    Ok((sensor, summary, trajectory, gaps))
}

/// One chunk of pulses from the reader, and for an Optech CSD the poses of its records (the
/// strip's trajectory is then only an [`OVERVIEW_STEP_S`] overview).
struct Chunk {
    pulses: Vec<Pulse>,
    poses: Option<Trajectory>,
}

/// Epoch spacing of a CSD's overview trajectory (s): an SBET's 200 Hz, so that rates, gaps
/// and the strip's span are judged as for one, in memory of the flight's duration.
const OVERVIEW_STEP_S: f64 = 0.005;

/// Reads the chunks; a CSD's poses are checked per chunk as a trajectory's epochs are
/// (`limits`), every one of them.
fn read_chunks(
    path: &std::path::Path,
    check: PulseCheck,
    limits: Limits,
    tx: SyncSender<Result<Chunk>>,
) {
    let mut reader = match ObservationReader::open(path) {
        Ok(r) => r,
        Err(e) => {
            let _ = tx.send(Err(e));
            return;
        }
    };
    reader.set_check(check);
    reader.track_poses();
    let mut first = true;
    loop {
        // A short first chunk starts the compute stage, and after it the writer, sooner.
        let size = if first { CHUNK / 8 } else { CHUNK };
        first = false;
        let mut pulses = Vec::with_capacity(size);
        let chunk = match reader.read_chunk(&mut pulses, size) {
            Ok(0) => return,
            Ok(_) => reader.take_poses().and_then(|poses| {
                if let Some(p) = &poses {
                    plausible::check(path, p, &limits, false)?;
                }
                Ok(Chunk { pulses, poses })
            }),
            Err(e) => Err(e),
        };
        let failed = chunk.is_err();
        if tx.send(chunk).is_err() || failed {
            return;
        }
    }
}

/// Appends the records the compute stage encoded: the writer's thread only copies bytes (and
/// compresses them, for LAZ).
fn write_batches(mut writer: LasWriter, rx: Receiver<Vec<Records>>) -> Result<LasWriter> {
    for batch in rx {
        for records in &batch {
            writer.write_records(records)?;
        }
    }
    Ok(writer)
}

/// The compute stage: georeferences, propagates and projects every chunk.
struct Compute<'a> {
    /// The GPU kernel and its host tables, when the job runs on a GPU.
    gpu: Option<(GpuGeoreferencer, Host)>,
    model: &'a SensorModel,
    sigma: Option<&'a SigmaModel>,
    trajectory: &'a Trajectory,
    frame: &'a OutputFrame,
    strip_id: u16,
    map: Option<&'a Mutex<PrecisionMap>>,
    /// The adjustment's per-point tags, when writing an adjusted strip.
    tags: Option<&'a [(u64, i32, f32)]>,
    /// Points passed to the writer so far, and the next tag.
    written: u64,
    tag_cursor: usize,
    /// The trajectory's gaps: a pulse inside one is refused, or dropped with
    /// `limits.skip_trajectory_gaps`.
    gaps: &'a Gaps,
    /// The sensor's plausibility limits.
    limits: Limits,
    /// Pulses dropped inside gaps; the largest |beam angle| seen (°).
    in_gaps: u64,
    max_beam_deg: f64,
    bounds: SensorBounds,
    /// The output's coordinate grid: a point outside it is blamed on its input here, where
    /// its observation record is known.
    grid: Grid,
    /// Encodes the output's records on the rayon pool.
    encoder: RecordEncoder,
    files: Files<'a>,
}

impl Compute<'_> {
    /// Returns (pulses, outside, first outside record).
    fn run(
        &mut self,
        rx: Receiver<Result<Chunk>>,
        tx: SyncSender<Vec<Records>>,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<(u64, u64, Option<u64>)> {
        let interp = self.trajectory.interpolator();
        let (mut pulses, mut outside, mut first_outside) = (0u64, 0u64, None);
        let mut gpu_geo = Vec::new();
        // Without tags or a precision map, which need the points in order, each block is
        // encoded where it is projected.
        let encode = self.tags.is_none() && self.map.is_none();
        for chunk in rx {
            crate::cancel::check()?;
            let Chunk {
                pulses: mut chunk,
                poses,
            } = chunk?;
            self.screen(&mut chunk, pulses)?;
            // A CSD's chunk carries the pose of each of its pulses.
            let own = poses.as_ref().map(Trajectory::interpolator);
            let interp = own.as_ref().unwrap_or(&interp);
            // The GPU kernel models line scanners (ψ = 0) on the strip's trajectory; chunks
            // with an along-track angle (recovered observations) or their own poses run on
            // the f64 CPU path.
            let on_gpu = match &mut self.gpu {
                Some((g, host))
                    if own.is_none() && chunk.iter().all(|p| p.along_track_deg == 0.0) =>
                {
                    gpu_geo.clear();
                    gpu_geo.resize(chunk.len(), GeorefPoint::default());
                    g.run(host, &chunk, &mut gpu_geo)?;
                    true
                }
                _ => false,
            };
            let this = &*self;
            let mut blocks: Vec<Block> = chunk
                .par_chunks(BLOCK)
                .enumerate()
                .map(|(b, pulses)| {
                    let geo = on_gpu.then(|| &gpu_geo[b * BLOCK..b * BLOCK + pulses.len()]);
                    this.block(pulses, geo, interp, encode)
                })
                .collect();
            let before = pulses;
            pulses += chunk.len() as u64;
            for (b, block) in blocks.iter_mut().enumerate() {
                if let Some(e) = block.error.take() {
                    return Err(e);
                }
                outside += block.outside;
                if first_outside.is_none()
                    && let Some(i) = block.first_outside
                {
                    first_outside = Some(before + (b * BLOCK + i) as u64 + 1);
                }
                if let Some((i, point, axis)) = &block.misfit {
                    let i = b * BLOCK + i;
                    return Err(representable::error(
                        &self.files,
                        &self.grid,
                        before + i as u64 + 1,
                        &chunk[i],
                        point,
                        *axis,
                    ));
                }
            }
            let records = if encode {
                blocks.into_iter().filter_map(|b| b.records).collect()
            } else {
                for block in &mut blocks {
                    self.add_tags(block);
                    self.add_to_map(block);
                }
                blocks
                    .par_iter()
                    .map(|b| self.encode(b))
                    .collect::<Result<Vec<_>>>()?
            };
            if tx.send(records).is_err() {
                break; // the writer failed; its error is reported by the caller
            }
            progress(pulses);
        }
        Ok((pulses, outside, first_outside))
    }

    /// Notes the swath's width, and refuses (or, with `skip_trajectory_gaps`, drops: a NaN time is
    /// outside every trajectory) the pulses inside trajectory gaps. `before`: pulses of the
    /// earlier chunks.
    fn screen(&mut self, chunk: &mut [Pulse], before: u64) -> Result<()> {
        for p in chunk.iter() {
            self.max_beam_deg = self
                .max_beam_deg
                .max(self.bounds.beam_angle_deg(p.scan_angle_deg).abs());
        }
        if self.gaps.spans.is_empty() {
            return Ok(());
        }
        for (i, p) in chunk.iter_mut().enumerate() {
            let Some((a, b)) = self.gaps.containing(p.time) else {
                continue;
            };
            if !self.limits.skip_trajectory_gaps {
                return Err(gap_error(
                    self.files.observations,
                    before + i as u64 + 1,
                    p.time,
                    (a, b),
                    self.files.trajectory,
                    self.gaps.max_gap_s,
                ));
            }
            p.time = f64::NAN;
            self.in_gaps += 1;
        }
        Ok(())
    }

    /// One block of [`BLOCK`] pulses, from the pulses to LAS records in one pass on one core:
    /// georeferenced (unless the GPU gave `geo`), projected with the block's own projection
    /// ([`OutputFrame::for_block`]), checked against the output's grid (the first point it
    /// cannot hold stops the block, to be blamed on its input), and with `encode` encoded;
    /// otherwise the points are kept for the steps that need them in order.
    fn block(
        &self,
        pulses: &[Pulse],
        geo: Option<&[GeorefPoint]>,
        interp: &Interpolator<'_>,
        encode: bool,
    ) -> Block {
        thread_local! {
            /// Each worker's georeferenced block, kept between blocks.
            static GEO: RefCell<Vec<GeorefPoint>> = const { RefCell::new(Vec::new()) };
        }
        GEO.with_borrow_mut(|buffer| {
            let geo = match geo {
                Some(g) => g,
                None => {
                    buffer.clear();
                    buffer.resize(pulses.len(), GeorefPoint::default());
                    georeference(self.model, self.sigma, &mut interp.clone(), pulses, buffer);
                    &buffer[..]
                }
            };
            let mut block = Block {
                dims: if self.sigma.is_some() {
                    SIGMA_DIMS.len()
                } else {
                    0
                },
                ..Block::default()
            };
            if encode {
                block.records = Some(self.encoder.records(pulses.len()));
            } else {
                block.points.reserve(pulses.len());
                block.extras.reserve(pulses.len() * block.dims);
            }
            let valid = || geo.iter().enumerate().filter(|(_, g)| g.valid);
            block.outside = (pulses.len() - valid().count()) as u64;
            block.first_outside = geo.iter().position(|g| !g.valid);
            let projection = self.frame.for_block(valid().map(|(_, g)| g.ecef));
            for (i, g) in valid() {
                let (point, sigma) = if block.dims == 0 {
                    (
                        self.las_point(&pulses[i], g, projection.project(g.ecef)),
                        [0.0; 5],
                    )
                } else {
                    let (xyz, s) = projection.project_covariance(g.ecef, &g.covariance());
                    let sigma = [s.sigma[0], s.sigma[1], s.sigma[2], s.total_thu, s.total_tvu];
                    (self.las_point(&pulses[i], g, xyz), sigma.map(|v| v as f32))
                };
                if let Some(axis) = self.grid.misfit(&point) {
                    block.misfit = Some((i, point, axis));
                    break;
                }
                let extras = &sigma[..block.dims];
                let pushed = match &mut block.records {
                    Some(records) => self.encoder.push(records, &point, extras).is_ok(),
                    None => {
                        block.points.push(point);
                        block.extras.extend_from_slice(extras);
                        true
                    }
                };
                if !pushed {
                    block.error = Some(Error::Internal(
                        "a point does not fit the LAS grid after the grid check".into(),
                    ));
                    break;
                }
            }
            block
        })
    }

    /// A kept block's LAS records. Every point fits the grid: [`Compute::block`] has seen them
    /// all.
    fn encode(&self, block: &Block) -> Result<Records> {
        let d = block.dims;
        let mut records = self.encoder.records(block.points.len());
        for (i, p) in block.points.iter().enumerate() {
            // `push` refuses extras of the wrong length, so a short slice cannot pass.
            let extras = block.extras.get(i * d..(i + 1) * d).unwrap_or(&[]);
            self.encoder.push(&mut records, p, extras).map_err(|axis| {
                Error::Internal(format!(
                    "point {i} of a block does not fit the LAS grid (axis {axis}) after the grid check"
                ))
            })?;
        }
        Ok(records)
    }

    /// Appends `plane_id` and `residual` to every point of the block (blocks in order).
    fn add_tags(&mut self, block: &mut Block) {
        let Some(tags) = self.tags else { return };
        let dims = block.dims + 2;
        let mut extras = Vec::with_capacity(block.points.len() * dims);
        for k in 0..block.points.len() {
            extras.extend_from_slice(&block.extras[k * block.dims..(k + 1) * block.dims]);
            let index = self.written + k as u64;
            while self.tag_cursor < tags.len() && tags[self.tag_cursor].0 < index {
                self.tag_cursor += 1;
            }
            match tags.get(self.tag_cursor) {
                Some(&(i, plane, residual)) if i == index => {
                    extras.extend_from_slice(&[plane as f32, residual]);
                }
                _ => extras.extend_from_slice(&[-1.0, 0.0]),
            }
        }
        self.written += block.points.len() as u64;
        block.extras = extras;
        block.dims = dims;
    }

    /// Adds the block's THU and TVU to the precision map, when one is drawn.
    fn add_to_map(&self, block: &Block) {
        let Some(map) = self.map else { return };
        let mut map = map.lock().expect("precision map lock");
        let grid = self.frame.horizontal() == Horizontal::Projected;
        for (p, e) in block
            .points
            .iter()
            .zip(block.extras.chunks_exact(block.dims))
        {
            let xyz = [p.x, p.y, p.z];
            let xyz = if grid {
                xyz
            } else {
                self.frame.to_ecef(xyz).unwrap_or(xyz)
            };
            map.add(xyz, e[3] as f64, e[4] as f64);
        }
    }

    #[inline]
    fn las_point(&self, p: &Pulse, g: &GeorefPoint, [x, y, z]: [f64; 3]) -> LasPoint {
        LasPoint {
            x,
            y,
            z,
            gps_time: p.time,
            intensity: p.intensity,
            return_number: p.return_number,
            number_of_returns: p.number_of_returns,
            scan_angle_deg: crate::io::las::las_scan_angle_deg(g.beam_angle),
            point_source_id: self.strip_id,
            classification: 0,
        }
    }
}

/// The output CRS with an automatic UTM zone chosen from the mean trajectory longitude over
/// the observations' time span (MODEL.md §5).
pub fn resolve_crs(crs: Crs, trajectory: &Trajectory, span: Option<(f64, f64)>) -> Crs {
    let (a, b) = span.unwrap_or_else(|| trajectory.span());
    let (mut sum_lat, mut sx, mut sy, mut n) = (0.0, 0.0, 0.0, 0usize);
    for i in 0..trajectory.len() {
        let t = trajectory.time[i];
        if t >= a && t <= b || n == 0 && i + 1 == trajectory.len() {
            sum_lat += trajectory.lat[i];
            sx += trajectory.lon[i].cos();
            sy += trajectory.lon[i].sin();
            n += 1;
        }
    }
    // Mean of unit vectors, so strips crossing ±180° get the right mean longitude.
    crs.resolve(sum_lat / n.max(1) as f64, sy.atan2(sx))
}

/// Length of the flown path over the observations' time span (m), at least 100 m.
fn strip_length(trajectory: &Trajectory, span: Option<(f64, f64)>) -> f64 {
    let (a, b) = span.unwrap_or_else(|| trajectory.span());
    let mut interp = trajectory.interpolator();
    let steps = 200;
    let mut length = 0.0;
    let mut last: Option<Vec3> = None;
    for i in 0..=steps {
        let t = a + (b - a) * i as f64 / steps as f64;
        if let Some(p) = interp.pose(t) {
            let x = Vec3::from(p.ecef);
            length += last.map_or(0.0, |l| (x - l).norm());
            last = Some(x);
        }
    }
    length.max(100.0)
}

/// The trajectory's position (ECEF) in the middle of the observations' time span.
fn strip_middle(trajectory: &Trajectory, span: Option<(f64, f64)>) -> [f64; 3] {
    let (a, b) = span.unwrap_or_else(|| trajectory.span());
    let mid = 0.5 * (a + b);
    trajectory
        .interpolator()
        .pose(mid.clamp(trajectory.span().0, trajectory.span().1))
        .map_or([0.0; 3], |p| p.ecef)
}

/// The σ extra bytes' descriptions in the frame's units (metres east, north, up for
/// geographic output; the CRS's unit for a PROJ CRS in feet).
fn sigma_units(frame: &OutputFrame) -> Vec<String> {
    let crs = frame.crs();
    let (h, v) = match &crs {
        Crs::Proj(p) => (
            unit_label(p.unit.metres, &p.unit.name),
            p.vertical
                .as_ref()
                .map_or("m".to_string(), |u| unit_label(u.metres, &u.name)),
        ),
        _ => ("m".to_string(), "m".to_string()),
    };
    if frame.horizontal() == Horizontal::Geographic {
        return vec![
            "1 sigma east (m)".into(),
            "1 sigma north (m)".into(),
            format!("1 sigma up ({v})"),
            "95% horizontal uncertainty (m)".into(),
            format!("95% vertical uncertainty ({v})"),
        ];
    }
    SIGMA_DIMS
        .iter()
        .enumerate()
        .map(|(i, (_, d))| {
            let u = if i == 2 || i == 4 { &v } else { &h };
            if u == "m" {
                return d.to_string();
            }
            let d = d
                .replace(" along the", ",")
                .replace("(m)", &format!("({u})"));
            if d.len() > 32 {
                d.replace("uncertainty", "uncert.")
            } else {
                d
            }
        })
        .collect()
}

/// A short label for a unit of length.
fn unit_label(metres: f64, name: &str) -> String {
    if metres == 1.0 {
        "m".into()
    } else if (metres - 1200.0 / 3937.0).abs() < 1e-12 {
        "US ft".into()
    } else if metres == 0.3048 {
        "ft".into()
    } else {
        name.to_string()
    }
}

/// LAS scale 1 mm (or `scale`, [`OutputFrame::default_scale`] for geographic output); offsets
/// rounded to 1 km (1000 units; 0.01° for geographic output) near the trajectory's middle so
/// that every point of the strip fits the i32 range (±2 147 km about the offset at 1 mm,
/// ±2.1° at 1e-9°).
fn las_options(
    frame: &OutputFrame,
    trajectory: &Trajectory,
    span: Option<(f64, f64)>,
    scale: Option<[f64; 3]>,
) -> Result<LasOptions> {
    let centre = frame.project(strip_middle(trajectory, span));
    let round = match frame.horizontal() {
        Horizontal::Geographic => 0.01,
        _ => 1000.0,
    };
    let offset = centre.map(|c| {
        if c.is_finite() {
            (c / round).round() * round
        } else {
            0.0
        }
    });
    let scale = scale.unwrap_or_else(|| frame.default_scale());
    if let Some(s) = scale.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
        return Err(Error::Usage(format!(
            "LAS scale {s}: expected a positive number (the CRS's units per stored integer)"
        )));
    }
    let crs = frame.crs();
    Ok(LasOptions {
        crs_wkt: crs.wkt()?,
        offset: [
            offset[0],
            offset[1],
            if frame.horizontal() == Horizontal::Geocentric {
                offset[2]
            } else {
                0.0
            },
        ],
        scale,
        extra_dims: Vec::new(),
        system_identifier: "rigor georef".into(),
        generating_software: format!("rigor {}", env!("CARGO_PKG_VERSION")),
    })
}
