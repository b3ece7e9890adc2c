//! A point that no LAS coordinate can hold, blamed on what caused it. An implausible input (a
//! trajectory height or a range of 10¹² m) never gets here: the sensor's `[limits]` refuse it
//! where it is read, naming its record. So a point here has no coordinate in the output CRS
//! (PROJ's domain), or the output's scale is too fine for the strip's extent.

use std::path::Path;

use crate::Error;
use crate::io::las::{LasPoint, representable};
use crate::observations::Pulse;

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
/// `axis`. Its inputs passed the sensor's `[limits]` (the trajectory's heights when it was
/// loaded, the range when the record was read), so the output is at fault.
pub fn error(
    files: &Files,
    grid: &Grid,
    record: u64,
    pulse: &Pulse,
    point: &LasPoint,
    axis: usize,
) -> Error {
    let t = pulse.time;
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
