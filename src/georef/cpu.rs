//! The CPU georeference kernel in f64: per pulse, interpolate the trajectory, apply the sensor
//! model, rotate into ECEF, and (optionally) propagate the covariance (MODEL.md §6). Rayon
//! splits a chunk into blocks, each with its own trajectory cursor, so time-sorted pulses walk
//! the trajectory forward without searching.

use rayon::prelude::*;

use crate::frames::{Mat3, Vec3, lgf_to_ecef_from_trig};
use crate::observations::Pulse;
use crate::sensor::{SensorModel, body_to_ecef};
use crate::trajectory::{Interpolator, Pose};
pub use crate::uncertainty::SigmaModel;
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

/// Pulses per rayon block: large enough to amortise the split, small enough to balance.
const BLOCK: usize = 16 * 1024;

/// The laser point of one pulse at a known pose (MODEL.md §3).
#[inline]
pub fn georeference_pulse(model: &SensorModel, pose: &Pose, pulse: &Pulse) -> GeorefPoint {
    let scan = pulse.scan_angle_deg.to_radians();
    let v = model.body_vector_along(pulse.range, scan, pulse.along_track_deg.to_radians());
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
    lgf_to_ecef_from_trig(pose.sin[0], pose.cos[0], pose.sin[1], pose.cos[1])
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
        pulse.along_track_deg.to_radians(),
        sigma.params != ParameterCovariance::None,
    );
    let s = ObservationSigmas {
        position: [
            trajectory_sigma[0],
            trajectory_sigma[1],
            trajectory_sigma[2],
        ],
        attitude: [
            trajectory_sigma[3],
            trajectory_sigma[4],
            trajectory_sigma[5],
        ],
        scan_angle: sigma.scan_angle,
        range: sigma.range_m + sigma.range_ppm * 1e-6 * pulse.range,
        along_track: sigma.along_track,
    };
    let r_l = lgf_to_ecef(pose);
    let c = r_l * covariance_ned(&j, &s, &sigma.params, pulse.time) * r_l.transpose();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::Sensor;
    use crate::trajectory::{Accuracy, Trajectory};

    /// A trajectory's own accuracy replaces the sensor defaults, interpolated in time.
    #[test]
    fn per_epoch_accuracy_is_interpolated_and_used() {
        let sensor = Sensor::from_toml("[scanner]\nangle_factor = 2.0\n").unwrap();
        let sigma = SigmaModel::from_sensor(&sensor);
        let mut t = Trajectory {
            time: vec![0.0, 1.0],
            lat: vec![0.8; 2],
            lon: vec![0.2; 2],
            height: vec![1000.0; 2],
            roll: vec![0.01; 2],
            pitch: vec![-0.02; 2],
            heading: vec![1.0; 2],
            accuracy: None,
        };
        let pulse = Pulse {
            time: 0.25,
            range: 1100.0,
            scan_angle_deg: 5.0,
            along_track_deg: 0.0,
            ..Pulse::default()
        };
        let model = sensor.model();
        let pose = t.interpolator().pose(0.25).unwrap();
        // Defaults without accuracy.
        let mut out = [GeorefPoint::default()];
        georeference(
            &model,
            Some(&sigma),
            &mut t.interpolator(),
            &[pulse],
            &mut out,
        );
        let want = georeference_pulse_with_covariance(
            &model,
            &sigma,
            &pose,
            &sigma.default_trajectory,
            &pulse,
        );
        assert_eq!(out[0], want);
        // With accuracy: σ at t = 0.25 is 3/4 of the first epoch's plus 1/4 of the second's.
        t.accuracy = Some(Accuracy {
            time: vec![0.0, 1.0],
            position: vec![[0.02, 0.03, 0.04], [0.06, 0.07, 0.08]],
            attitude: vec![[1e-4, 2e-4, 3e-4], [5e-4, 6e-4, 7e-4]],
        });
        let mid = [0.03, 0.04, 0.05, 2e-4, 3e-4, 4e-4];
        georeference(
            &model,
            Some(&sigma),
            &mut t.interpolator(),
            &[pulse],
            &mut out,
        );
        let want = georeference_pulse_with_covariance(&model, &sigma, &pose, &mid, &pulse);
        for (a, b) in out[0].cov.iter().zip(want.cov) {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1e-12), "{a} vs {b}");
        }
        assert!(
            out[0].cov[5] > 1e-4,
            "a σ of several cm, not the 8 cm default"
        );
    }
}
