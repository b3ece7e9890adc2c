//! A point that no LAS coordinate can hold, blamed on what caused it. Out of range with any
//! sensible scale means an input value is implausible (a trajectory height of 10¹² m, a range
//! of 10¹² m): the message names that input, its record and time. Only when the inputs are
//! plausible is the output's scale too fine for the strip's extent.

use std::path::Path;

use crate::Error;
use crate::io::las::{LasPoint, representable};
use crate::observations::Pulse;
use crate::trajectory::interpolate::Pose;

/// Longest range any airborne laser measures (m); the longest-range ones reach about 10 km.
pub const MAX_PLAUSIBLE_RANGE_M: f64 = 100_000.0;

/// Ellipsoidal heights an aircraft can fly at (m): below the Dead Sea's shore to far above
/// any aircraft's ceiling (about 20 km).
pub const PLAUSIBLE_HEIGHT_M: [f64; 2] = [-1_000.0, 100_000.0];

/// The output's LAS coordinate grid.
#[derive(Debug, Clone, Copy)]
pub struct Grid {
    pub offset: [f64; 3],
    pub scale: [f64; 3],
}

impl Grid {
    /// The first axis (0 x, 1 y, 2 z) of `p` that does not fit, if any.
    pub fn misfit(&self, p: &LasPoint) -> Option<usize> {
        [p.x, p.y, p.z]
            .iter()
            .enumerate()
            .position(|(k, v)| !representable(*v, self.scale[k], self.offset[k]))
    }
}

/// The files a point came from and goes to.
pub struct Files<'a> {
    pub observations: &'a Path,
    /// The trajectory file (for an Optech CSD, the CSD itself).
    pub trajectory: &'a Path,
    pub output: &'a Path,
}

/// The error for the point of observation `record` (1-based) that `grid` cannot hold on
/// `axis`; `pose` is the trajectory at the pulse's time.
pub fn error(
    files: &Files,
    grid: &Grid,
    record: u64,
    pulse: &Pulse,
    pose: Option<&Pose>,
    point: &LasPoint,
    axis: usize,
) -> Error {
    let t = pulse.time;
    if let Some(pose) = pose
        && !(pose.height >= PLAUSIBLE_HEIGHT_M[0] && pose.height <= PLAUSIBLE_HEIGHT_M[1])
    {
        return Error::file(
            files.trajectory,
            format!(
                "at time {t} s (observation record {record} of {}): ellipsoidal height {} m is implausible for an aircraft (expected {} to {} m); its point cannot be written",
                files.observations.display(),
                pose.height,
                PLAUSIBLE_HEIGHT_M[0],
                PLAUSIBLE_HEIGHT_M[1]
            ),
        );
    }
    if pulse.range.is_nan() || pulse.range.abs() > MAX_PLAUSIBLE_RANGE_M {
        return Error::record(
            files.observations,
            record,
            "range",
            format!(
                "{} m at time {t} s is implausible: no airborne laser measures beyond {MAX_PLAUSIBLE_RANGE_M} m; its point cannot be written",
                pulse.range
            ),
        );
    }
    let (axis_name, v) = (["x", "y", "z"][axis], [point.x, point.y, point.z][axis]);
    let (s, o) = (grid.scale[axis], grid.offset[axis]);
    if !v.is_finite() {
        return Error::record(
            files.observations,
            record,
            "time",
            format!(
                "the point at time {t} s has no coordinate {axis_name} in the output CRS (PROJ could not transform it, e.g. outside the projection's domain)"
            ),
        );
    }
    Error::file(
        files.output,
        format!(
            "the point of observation record {record} of {} (time {t} s) has {axis_name} = {v}, outside what a LAS coordinate of scale {s} and offset {o} holds ({:.3} to {:.3}); the inputs look plausible, so the strip spans more than the scale allows: give a coarser --scale",
            files.observations.display(),
            o + s * f64::from(i32::MIN),
            o + s * f64::from(i32::MAX)
        ),
    )
}
