//! Precision pre-analysis (MODEL.md §7): the accuracy a planned flight will give, before any
//! data exists. Straight, level flight at a height above flat ground (the ellipsoid at the
//! given place), beam angles equally spaced across the swath, the sensor file's σ values; per
//! beam angle the point's σ east, north and up from the full model of §6.

use serde::Serialize;

use super::jacobian::jacobian;
use super::propagate::{
    ObservationSigmas, ParameterCovariance, SigmaModel, congruence, covariance_ned,
};
use crate::frames::{
    Vec3, ecef_to_enu_rotation, ecef_to_geodetic, geodetic_to_ecef, r_lgf_to_ecef,
};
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

/// Most beam angles across the swath: one per 0.0015° at ±75°, far finer than any chart or
/// table needs, and about 11 MB of samples (the 10.9 GB seen at 10⁸ are ~110 bytes each).
pub const MAX_SAMPLES: usize = 100_001;

/// Runs the pre-analysis for `plan` with `sensor`'s calibration and σ values.
pub fn pre_analysis(sensor: &Sensor, plan: &Plan) -> Result<Precision> {
    if !(plan.agl.is_finite() && plan.agl > 0.0) {
        return Err(Error::Usage(format!(
            "--agl must be a positive height in metres, got {}",
            plan.agl
        )));
    }
    if !(plan.half_fov.is_finite() && plan.half_fov >= 0.0 && plan.half_fov < 75f64.to_radians()) {
        return Err(Error::Usage(format!(
            "--half-fov must be between 0° and 75°, got {:.3}°",
            plan.half_fov.to_degrees()
        )));
    }
    if !(201..=MAX_SAMPLES).contains(&plan.samples) {
        return Err(Error::Usage(format!(
            "--samples {}: expected 201 to {MAX_SAMPLES} beam angles",
            plan.samples
        )));
    }
    let model = sensor.model();
    let st = &sensor.stochastic;
    let params = SigmaModel::from_sensor(sensor).params;
    let reference = geodetic_to_ecef(plan.lat, plan.lon, plan.agl);
    let ang = [plan.lat, plan.lon, 0.0, 0.0, plan.heading];
    let (sin, cos) = (ang.map(f64::sin), ang.map(f64::cos));
    let r_l = r_lgf_to_ecef(plan.lat, plan.lon);
    let mut samples = Vec::with_capacity(plan.samples);
    for i in 0..plan.samples {
        let theta = plan.half_fov * (2.0 * i as f64 / (plan.samples - 1) as f64 - 1.0);
        // The recorded angle that gives beam angle θ, and the range to the ground.
        let scan =
            (theta / model.angle_factor - model.scan_angle_offset) / (1.0 + model.scan_angle_scale);
        let origin =
            reference + body_to_ecef(model.body_vector(-model.range_offset, scan), &sin, &cos);
        let tip = reference
            + body_to_ecef(
                model.body_vector(1.0 - model.range_offset, scan),
                &sin,
                &cos,
            );
        let range = ray_to_ellipsoid(origin, tip - origin) - model.range_offset;
        let j = jacobian(
            &model,
            [0.0, 0.0, sin[4]],
            [1.0, 1.0, cos[4]],
            range,
            scan,
            0.0,
            params != ParameterCovariance::None,
        );
        let sig = ObservationSigmas {
            position: st.position,
            attitude: st.attitude,
            scan_angle: st.scan_angle,
            range: st.sigma_range(range),
            along_track: st.along_track,
        };
        let c_ned = covariance_ned(&j, &sig, &params, 0.0);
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

#[cfg(test)]
mod tests {
    use super::*;

    const SENSOR: &str = "[scanner]\nangle_factor = 2.0\n[stochastic]\nrange_m = 0.03\nscan_angle_deg = 0.003\nposition_m = [0.04, 0.045, 0.07]\nattitude_deg = [0.004, 0.006, 0.015]\n";

    fn plan(agl: f64, heading_deg: f64) -> Plan {
        Plan {
            agl,
            half_fov: 30f64.to_radians(),
            heading: heading_deg.to_radians(),
            lat: 45f64.to_radians(),
            lon: 9f64.to_radians(),
            samples: 201,
        }
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b
    }

    /// Closed forms for level flight over flat ground, worked by hand from the Jacobian's
    /// cross products: at nadir u = (0, 0, H) in NED; at beam angle θ (left of a northbound
    /// track) u = (0, −H tan θ, H), range R = H / cos θ.
    #[test]
    fn agrees_with_closed_forms_at_1000_and_2000_m() {
        let s = Sensor::from_toml(SENSOR).unwrap();
        let st = &s.stochastic;
        let [sn, se, sd] = st.position;
        let [sr, sp, sh] = st.attitude;
        let (k, sa, srange) = (2.0, st.scan_angle, st.range);
        for agl in [1000.0, 2000.0] {
            let p = pre_analysis(&s, &plan(agl, 0.0)).unwrap();
            let nadir = p.samples[100];
            assert_eq!(nadir.beam_angle_deg, 0.0);
            let north = (sn * sn + (agl * sp).powi(2)).sqrt();
            let east = (se * se + (agl * sr).powi(2) + (agl * k * sa).powi(2)).sqrt();
            let up = (sd * sd + srange * srange).sqrt();
            assert!(rel(nadir.north, north) < 1e-6, "{} vs {north}", nadir.north);
            assert!(rel(nadir.east, east) < 1e-6, "{} vs {east}", nadir.east);
            assert!(rel(nadir.up, up) < 1e-6, "{} vs {up}", nadir.up);
            assert!(rel(p.north.min, north) < 1e-6 && rel(p.east.min, east) < 1e-6);

            // Swath edge, +30° (left of track = west): curvature of the ground and the turn of
            // the local vertical over ~1 km change these by well under 0.2 %.
            let edge = p.samples[200];
            let t = 30f64.to_radians();
            let r = agl / t.cos();
            let north = (sn * sn + (agl * sp).powi(2) + (agl * t.tan() * sh).powi(2)).sqrt();
            let east = (se * se
                + (srange * t.sin()).powi(2)
                + (k * sa * r * t.cos()).powi(2)
                + (agl * sr).powi(2))
            .sqrt();
            let up = (sd * sd
                + (srange * t.cos()).powi(2)
                + (k * sa * r * t.sin()).powi(2)
                + (agl * t.tan() * sr).powi(2))
            .sqrt();
            assert!(
                rel(edge.north, north) < 2e-3,
                "north {} vs {north}",
                edge.north
            );
            assert!(rel(edge.east, east) < 2e-3, "east {} vs {east}", edge.east);
            assert!(rel(edge.up, up) < 2e-3, "up {} vs {up}", edge.up);
        }
    }

    #[test]
    fn heading_rotates_along_and_across_track_at_nadir() {
        let s = Sensor::from_toml(SENSOR).unwrap();
        let st = &s.stochastic;
        let (h, a) = (1500.0, 30f64.to_radians());
        let along = h * st.attitude[1];
        let across = ((h * st.attitude[0]).powi(2) + (h * 2.0 * st.scan_angle).powi(2)).sqrt();
        let p = pre_analysis(&s, &plan(h, 30.0)).unwrap();
        let nadir = p.samples[100];
        let north =
            (st.position[0].powi(2) + (along * a.cos()).powi(2) + (across * a.sin()).powi(2))
                .sqrt();
        assert!(rel(nadir.north, north) < 1e-6, "{} vs {north}", nadir.north);
    }

    #[test]
    fn bad_plans_are_usage_errors() {
        let s = Sensor::from_toml(SENSOR).unwrap();
        for p in [
            Plan {
                agl: -5.0,
                ..plan(1000.0, 0.0)
            },
            Plan {
                samples: 10,
                ..plan(1000.0, 0.0)
            },
            Plan {
                half_fov: 2.0,
                ..plan(1000.0, 0.0)
            },
        ] {
            assert!(matches!(pre_analysis(&s, &p), Err(Error::Usage(_))));
        }
    }
}
