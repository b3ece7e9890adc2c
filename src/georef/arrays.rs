//! Georeferencing pulses held in memory (the Python package's arrays): the same checks,
//! kernel and projection as a strip's pipeline ([`super::pipeline`]), with coordinates and σ
//! returned in f64 instead of written to LAS.
//!
//! The pulses go through in the pipeline's chunks and projection blocks, so each block's
//! local UTM fit ([`OutputFrame::for_block`]) is the one `rigor georef` makes for the same
//! pulses: the coordinates equal the CLI's LAS to its quantisation.

use std::path::PathBuf;

use rayon::prelude::*;

use super::cpu::{GeorefPoint, georeference_par};
use super::output::OutputFrame;
use super::pipeline::{BLOCK, CHUNK, all_outside, check_swath, gap_error, resolve_crs};
use crate::crs::Crs;
use crate::observations::Pulse;
use crate::observations::{PulseCheck, SensorBounds};
use crate::sensor::Sensor;
use crate::trajectory::Trajectory;
use crate::trajectory::plausible;
use crate::uncertainty::SigmaModel;
use crate::{Error, Result};

/// What to georeference: pulses, the trajectory they were flown on, the sensor.
pub struct InMemoryJob<'a> {
    pub trajectory: &'a Trajectory,
    /// Names the trajectory in messages (its file, or what the arrays were).
    pub trajectory_name: PathBuf,
    pub sensor: &'a Sensor,
    pub pulses: &'a [Pulse],
    /// Names the pulses in messages; a record number is the pulse's 1-based index.
    pub pulses_name: PathBuf,
    /// The output CRS (`utm`: the zone of the trajectory's mean longitude over the pulses).
    pub crs: Crs,
    /// Propagate each point's covariance.
    pub uncertainty: bool,
}

/// The points of the pulses inside the trajectory, in pulse order.
#[derive(Debug, Clone, Default)]
pub struct InMemoryPoints {
    /// The CRS the coordinates are in (a resolved UTM zone).
    pub crs: Option<Crs>,
    /// Each point's pulse (0-based index into the job's pulses).
    pub pulse: Vec<u32>,
    /// x, y, z in the output CRS.
    pub xyz: Vec<[f64; 3]>,
    /// σ along x, y, z, THU and TVU (95 %), all in metres; empty without uncertainty.
    pub sigma: Vec<[f64; 5]>,
    /// The corrected beam angle θ (°).
    pub beam_angle_deg: Vec<f64>,
}

/// Georeferences the job's pulses. Refuses a pulse that fails the observation checks or lies
/// in a trajectory gap (the pipeline's rules), and a trajectory that fails its plausibility
/// checks, naming the pulse's index or the epoch.
pub fn georeference_pulses(job: &InMemoryJob<'_>) -> Result<InMemoryPoints> {
    let limits = &job.sensor.limits;
    if job.pulses.is_empty() {
        return Err(Error::file(
            &job.pulses_name,
            "holds no pulses: there is nothing to georeference",
        ));
    }
    let gaps = plausible::check(&job.trajectory_name, job.trajectory, limits, false)?;
    let mut check = PulseCheck::with_sensor(job.sensor);
    for (i, p) in job.pulses.iter().enumerate() {
        check.pulse(&job.pulses_name, i as u64 + 1, p)?;
        if let Some(gap) = gaps.containing(p.time)
            && !limits.skip_trajectory_gaps
        {
            let record = i as u64 + 1;
            let name = &job.trajectory_name;
            return Err(gap_error(
                &job.pulses_name,
                record,
                p.time,
                gap,
                name,
                gaps.max_gap_s,
            ));
        }
    }
    let len = u32::try_from(job.pulses.len())
        .map_err(|_| Error::Usage("more than 4 294 967 295 pulses in one call".into()))?;
    let span = span_of(job.pulses);
    let frame = OutputFrame::new(resolve_crs(job.crs.clone(), job.trajectory, span))?;
    let model = job.sensor.model();
    let sigma = job.uncertainty.then(|| SigmaModel::from_sensor(job.sensor));
    let interp = job.trajectory.interpolator();
    let mut out = InMemoryPoints {
        crs: Some(frame.crs()),
        ..InMemoryPoints::default()
    };
    let mut start = 0usize;
    let mut geo = Vec::new();
    while start < len as usize {
        crate::cancel::check()?;
        // The pipeline's chunks: a short first one, then CHUNK.
        let size = if start == 0 { CHUNK / 8 } else { CHUNK };
        let end = (start + size).min(len as usize);
        let mut chunk = std::borrow::Cow::Borrowed(&job.pulses[start..end]);
        if !gaps.spans.is_empty() {
            for p in chunk.to_mut() {
                if gaps.containing(p.time).is_some() {
                    p.time = f64::NAN; // dropped, as the pipeline does with skip_trajectory_gaps
                }
            }
        }
        geo.clear();
        geo.resize(chunk.len(), GeorefPoint::default());
        georeference_par(&model, sigma.as_ref(), &interp, &chunk, &mut geo);
        project_chunk(&frame, &geo, start as u32, sigma.is_some(), &mut out);
        start = end;
    }
    if out.xyz.is_empty() {
        return Err(all_outside(
            &job.pulses_name,
            &format!("every one of its {len} pulses"),
            &job.trajectory_name,
            job.trajectory.span(),
        ));
    }
    let bounds = SensorBounds::of(job.sensor);
    let widest = job.pulses.iter().fold(0.0f64, |m, p| {
        m.max(bounds.beam_angle_deg(p.scan_angle_deg).abs())
    });
    check_swath(&job.pulses_name, job.sensor, u64::from(len), widest)?;
    Ok(out)
}

/// Appends the valid points of one chunk (its first pulse `first`), block by block.
fn project_chunk(
    frame: &OutputFrame,
    geo: &[GeorefPoint],
    first: u32,
    with_sigma: bool,
    out: &mut InMemoryPoints,
) {
    type Block = (Vec<u32>, Vec<[f64; 3]>, Vec<[f64; 5]>, Vec<f64>);
    let blocks: Vec<Block> = geo
        .par_chunks(BLOCK)
        .enumerate()
        .map(|(b, geo)| {
            let valid = || geo.iter().enumerate().filter(|(_, g)| g.valid);
            let projection = frame.for_block(valid().map(|(_, g)| g.ecef));
            let mut block: Block = Default::default();
            for (k, g) in valid() {
                block.0.push(first + (b * BLOCK + k) as u32);
                block.3.push(g.beam_angle.to_degrees());
                if with_sigma {
                    let (xyz, s) = projection.project_covariance(g.ecef, &g.covariance());
                    block.1.push(xyz);
                    block
                        .2
                        .push([s.sigma[0], s.sigma[1], s.sigma[2], s.total_thu, s.total_tvu]);
                } else {
                    block.1.push(projection.project(g.ecef));
                }
            }
            block
        })
        .collect();
    for (pulse, xyz, sigma, beam) in blocks {
        out.pulse.extend(pulse);
        out.xyz.extend(xyz);
        out.sigma.extend(sigma);
        out.beam_angle_deg.extend(beam);
    }
}

/// The first and last pulse time (finite ones), as the observation summary gives it.
fn span_of(pulses: &[Pulse]) -> Option<(f64, f64)> {
    let times = pulses.iter().map(|p| p.time).filter(|t| t.is_finite());
    let (a, b) = times.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
        (a.min(t), b.max(t))
    });
    (a <= b).then_some((a, b))
}
