//! The CPU georeference kernel in f64: per pulse, interpolate the trajectory, apply the sensor
//! model, rotate into ECEF. Rayon splits a chunk into blocks, each with its own trajectory
//! cursor, so time-sorted pulses walk the trajectory forward without searching.

use rayon::prelude::*;

use crate::frames::Vec3;
use crate::observations::Pulse;
use crate::sensor::{SensorModel, body_to_ecef};
use crate::trajectory::{Interpolator, Pose};

/// One georeferenced pulse.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GeorefPoint {
    /// X_P^ECEF (m).
    pub ecef: [f64; 3],
    /// The corrected beam angle θ (rad).
    pub beam_angle: f64,
    /// False when the pulse lies outside the trajectory's time span (no point computed).
    pub valid: bool,
}

/// Pulses per rayon block: large enough to amortise the split, small enough to balance.
const BLOCK: usize = 16 * 1024;

/// The laser point of one pulse at a known pose (MODEL.md §3).
#[inline]
pub fn georeference_pulse(model: &SensorModel, pose: &Pose, pulse: &Pulse) -> GeorefPoint {
    let scan = pulse.scan_angle_deg.to_radians();
    let v = model.body_vector(pulse.range, scan);
    let d = body_to_ecef(v, &pose.sin, &pose.cos);
    GeorefPoint {
        ecef: (Vec3::from(pose.ecef) + d).into(),
        beam_angle: model.beam_angle(scan),
        valid: true,
    }
}

/// Georeferences `pulses` into `out` (same length) on the current thread.
pub fn georeference(
    model: &SensorModel,
    interp: &mut Interpolator<'_>,
    pulses: &[Pulse],
    out: &mut [GeorefPoint],
) {
    assert_eq!(pulses.len(), out.len(), "one output per pulse");
    for (p, o) in pulses.iter().zip(out.iter_mut()) {
        *o = match interp.pose(p.time) {
            Some(pose) => georeference_pulse(model, &pose, p),
            None => GeorefPoint::default(),
        };
    }
}

/// Georeferences `pulses` into `out` on all cores; returns the count outside the trajectory.
pub fn georeference_par(
    model: &SensorModel,
    interp: &Interpolator<'_>,
    pulses: &[Pulse],
    out: &mut [GeorefPoint],
) -> u64 {
    assert_eq!(pulses.len(), out.len(), "one output per pulse");
    pulses
        .par_chunks(BLOCK)
        .zip(out.par_chunks_mut(BLOCK))
        .map(|(p, o)| {
            let mut cursor = interp.clone();
            georeference(model, &mut cursor, p, o);
            o.iter().filter(|g| !g.valid).count() as u64
        })
        .sum()
}
