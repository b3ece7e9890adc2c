//! Precision pre-analysis (MODEL.md §7): the accuracy a planned flight will give, before any
//! data exists. Straight, level flight at a height above flat ground (the ellipsoid at the
//! given place), beam angles equally spaced across the swath, the sensor file's σ values; per
//! beam angle the point's σ east, north and up from the full model of §6.

use serde::Serialize;

use super::jacobian::jacobian;
use super::propagate::{ObservationSigmas, ParameterCovariance, covariance_ned, congruence};
use crate::frames::{Vec3, ecef_to_enu_rotation, ecef_to_geodetic, geodetic_to_ecef, r_lgf_to_ecef};
use crate::sensor::{Sensor, body_to_ecef};
use crate::simulate::flat::ray_to_ellipsoid;
use crate::{Error, Result};

/// A planned flight line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    /// Flying height above ground (m).
    pub agl: f64,
    /// Half field of view: largest beam deflection θ from nadir (rad).
    pub half_fov: f64,
    /// True heading (rad).
    pub heading: f64,
    /// Place (rad); ground is the ellipsoid there.
    pub lat: f64,
    pub lon: f64,
    /// Number of beam angles across the swath (≥ 201).
    pub samples: usize,
}

/// One beam angle's result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SwathSample {
    pub beam_angle_deg: f64,
    /// 1σ east, north, up at the point (m).
    pub east: f64,
    pub north: f64,
    pub up: f64,
}

/// Minimum, mean and maximum of one σ across the swath (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    pub min: f64,
    pub mean: f64,
    pub max: f64,
}

impl Stats {
    fn of(v: impl Iterator<Item = f64> + Clone) -> Stats {
        let n = v.clone().count().max(1) as f64;
        Stats {
            min: v.clone().fold(f64::INFINITY, f64::min),
            mean: v.clone().sum::<f64>() / n,
            max: v.fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// The pre-analysis across the swath.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Precision {
    pub east: Stats,
    pub north: Stats,
    pub up: Stats,
    pub samples: Vec<SwathSample>,
}

/// Runs the pre-analysis for `plan` with `sensor`'s calibration and σ values.
pub fn pre_analysis(sensor: &Sensor, plan: &Plan) -> Result<Precision> {
    if !(plan.agl.is_finite() && plan.agl > 0.0) {
        return Err(Error::Usage(format!("--agl must be a positive height in metres, got {}", plan.agl)));
    }
    if !(plan.half_fov.is_finite() && plan.half_fov >= 0.0 && plan.half_fov < 75f64.to_radians()) {
        return Err(Error::Usage(format!(
            "--half-fov must be between 0° and 75°, got {:.3}°",
            plan.half_fov.to_degrees()
        )));
    }
    if plan.samples < 201 {
        return Err(Error::Usage(format!("--samples must be at least 201, got {}", plan.samples)));
    }
    let model = sensor.model();
    let st = &sensor.stochastic;
    let params = ParameterCovariance::from_sigmas([
        st.range_offset,
        st.scan_angle_offset,
        st.scan_angle_scale,
        st.boresight[0],
        st.boresight[1],
        st.boresight[2],
        st.lever_arm[0],
        st.lever_arm[1],
        st.lever_arm[2],
    ]);
    let reference = geodetic_to_ecef(plan.lat, plan.lon, plan.agl);
    let ang = [plan.lat, plan.lon, 0.0, 0.0, plan.heading];
    let (sin, cos) = (ang.map(f64::sin), ang.map(f64::cos));
    let r_l = r_lgf_to_ecef(plan.lat, plan.lon);
    let mut samples = Vec::with_capacity(plan.samples);
    for i in 0..plan.samples {
        let theta = plan.half_fov * (2.0 * i as f64 / (plan.samples - 1) as f64 - 1.0);
        // The recorded angle that gives beam angle θ, and the range to the ground.
        let scan = (theta / model.angle_factor - model.scan_angle_offset) / (1.0 + model.scan_angle_scale);
        let origin = reference + body_to_ecef(model.body_vector(-model.range_offset, scan), &sin, &cos);
        let tip = reference + body_to_ecef(model.body_vector(1.0 - model.range_offset, scan), &sin, &cos);
        let range = ray_to_ellipsoid(origin, tip - origin) - model.range_offset;
        let j = jacobian(&model, [0.0, 0.0, sin[4]], [1.0, 1.0, cos[4]], range, scan);
        let sig = ObservationSigmas {
            position: st.position,
            attitude: st.attitude,
            scan_angle: st.scan_angle,
            range: st.sigma_range(range),
        };
        let c_ned = covariance_ned(&j, &sig, &params);
        let point: Vec3 = reference + r_l * j.offset;
        let (plat, plon, _) = ecef_to_geodetic(&point);
        let c = congruence(&(ecef_to_enu_rotation(plat, plon) * r_l), &c_ned);
        samples.push(SwathSample {
            beam_angle_deg: theta.to_degrees(),
            east: c.m11.sqrt(),
            north: c.m22.sqrt(),
            up: c.m33.sqrt(),
        });
    }
    Ok(Precision {
        east: Stats::of(samples.iter().map(|s| s.east)),
        north: Stats::of(samples.iter().map(|s| s.north)),
        up: Stats::of(samples.iter().map(|s| s.up)),
        samples,
    })
}
