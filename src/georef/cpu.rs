//! The CPU georeference kernel in f64: per pulse, interpolate the trajectory, apply the sensor
//! model, rotate into ECEF, and (optionally) propagate the covariance (MODEL.md §6). Rayon
//! splits a chunk into blocks, each with its own trajectory cursor, so time-sorted pulses walk
//! the trajectory forward without searching.

use rayon::prelude::*;

use crate::frames::{Mat3, Vec3};
use crate::observations::Pulse;
use crate::sensor::{Sensor, SensorModel, body_to_ecef};
use crate::trajectory::{Interpolator, Pose};
use crate::uncertainty::{ObservationSigmas, ParameterCovariance, covariance_ned, jacobian};

/// One georeferenced pulse.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GeorefPoint {
    /// X_P^ECEF (m).
    pub ecef: [f64; 3],
    /// The corrected beam angle θ (rad).
    pub beam_angle: f64,
    /// Covariance in ECEF axes (m²): xx, xy, xz, yy, yz, zz; zero when not propagated.
    pub cov: [f64; 6],
    /// False when the pulse lies outside the trajectory's time span (no point computed).
    pub valid: bool,
}

impl GeorefPoint {
    /// The ECEF covariance as a symmetric matrix.
    pub fn covariance(&self) -> Mat3 {
        let [xx, xy, xz, yy, yz, zz] = self.cov;
        Mat3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
    }
}

/// The stochastic model's inputs that do not change per pulse.
#[derive(Debug, Clone, PartialEq)]
pub struct SigmaModel {
    /// Trajectory σ used when the trajectory carries no accuracy: N, E, D (m), roll, pitch,
    /// heading (rad).
    pub default_trajectory: [f64; 6],
    /// σ of the recorded scan angle (rad).
    pub scan_angle: f64,
    /// σ_r = range_m + range_ppm·1e-6·r.
    pub range_m: f64,
    pub range_ppm: f64,
    pub params: ParameterCovariance,
}

impl SigmaModel {
    /// The sensor file's σ values; parameter σ as independent values.
    pub fn from_sensor(sensor: &Sensor) -> SigmaModel {
        let s = &sensor.stochastic;
        SigmaModel {
            default_trajectory: [
                s.position[0],
                s.position[1],
                s.position[2],
                s.attitude[0],
                s.attitude[1],
                s.attitude[2],
            ],
            scan_angle: s.scan_angle,
            range_m: s.range,
            range_ppm: s.range_ppm,
            params: ParameterCovariance::from_sigmas([
                s.range_offset,
                s.scan_angle_offset,
                s.scan_angle_scale,
                s.boresight[0],
                s.boresight[1],
                s.boresight[2],
                s.lever_arm[0],
                s.lever_arm[1],
                s.lever_arm[2],
            ]),
        }
    }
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
        cov: [0.0; 6],
        valid: true,
    }
}

/// R_LGF^ECEF from the pose's sines and cosines of latitude and longitude.
#[inline]
fn lgf_to_ecef(pose: &Pose) -> Mat3 {
    let (sp, cp, sl, cl) = (pose.sin[0], pose.cos[0], pose.sin[1], pose.cos[1]);
    Mat3::new(-sp * cl, -sl, -cp * cl, -sp * sl, cl, -cp * sl, cp, 0.0, -sp)
}

/// The laser point and its ECEF covariance: the point from the Jacobian's own offset vector,
/// so the model is evaluated once.
#[inline]
pub fn georeference_pulse_with_covariance(
    model: &SensorModel,
    sigma: &SigmaModel,
    pose: &Pose,
    trajectory_sigma: &[f64; 6],
    pulse: &Pulse,
) -> GeorefPoint {
    let scan = pulse.scan_angle_deg.to_radians();
    let j = jacobian(
        model,
        [pose.sin[2], pose.sin[3], pose.sin[4]],
        [pose.cos[2], pose.cos[3], pose.cos[4]],
        pulse.range,
        scan,
    );
    let s = ObservationSigmas {
        position: [trajectory_sigma[0], trajectory_sigma[1], trajectory_sigma[2]],
        attitude: [trajectory_sigma[3], trajectory_sigma[4], trajectory_sigma[5]],
        scan_angle: sigma.scan_angle,
        range: sigma.range_m + sigma.range_ppm * 1e-6 * pulse.range,
    };
    let r_l = lgf_to_ecef(pose);
    let c = r_l * covariance_ned(&j, &s, &sigma.params) * r_l.transpose();
    GeorefPoint {
        ecef: (Vec3::from(pose.ecef) + r_l * j.offset).into(),
        beam_angle: model.beam_angle(scan),
        cov: [c.m11, c.m12, c.m13, c.m22, c.m23, c.m33],
        valid: true,
    }
}

/// Georeferences `pulses` into `out` (same length) on the current thread; with `sigma`, also
/// propagates each point's covariance.
pub fn georeference(
    model: &SensorModel,
    sigma: Option<&SigmaModel>,
    interp: &mut Interpolator<'_>,
    pulses: &[Pulse],
    out: &mut [GeorefPoint],
) {
    assert_eq!(pulses.len(), out.len(), "one output per pulse");
    for (p, o) in pulses.iter().zip(out.iter_mut()) {
        let Some(pose) = interp.pose(p.time) else {
            *o = GeorefPoint::default();
            continue;
        };
        *o = match sigma {
            None => georeference_pulse(model, &pose, p),
            Some(sm) => {
                let ts = interp.sigma(p.time).unwrap_or(sm.default_trajectory);
                georeference_pulse_with_covariance(model, sm, &pose, &ts, p)
            }
        };
    }
}

/// [`georeference`] on all cores; returns the count of pulses outside the trajectory.
pub fn georeference_par(
    model: &SensorModel,
    sigma: Option<&SigmaModel>,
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
            georeference(model, sigma, &mut cursor, p, o);
            o.iter().filter(|g| !g.valid).count() as u64
        })
        .sum()
}
