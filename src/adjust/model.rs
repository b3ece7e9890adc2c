//! The condition of one plane point (ADJUSTMENT.md §3) and its linearisation:
//!
//!   g = n·(x(l + v, p) − c) − δ = 0
//!
//! with the plane held as a unit normal n, a fixed point c (the centroid of its initial fit,
//! so that the plane unknowns are well conditioned) and an offset δ along n. The plane's
//! unknowns are two small rotations of n about the axes t₁, t₂ ⟂ n and a change of δ; t₁, t₂
//! are chosen anew after each update, so no parameterisation is singular for horizontal or
//! vertical planes.
//!
//! All partial derivatives come from the sensor model's analytic Jacobian
//! ([`crate::uncertainty::jacobian`](mod@crate::uncertainty::jacobian)), in NED at the trajectory point; one row vector
//! m = (R_ECEF^ENU R_LGF^ECEF)ᵀ n turns each NED partial into a scalar ∂g/∂·. The strip
//! corrections are constant offsets of the trajectory observations, so their partials are the
//! first six of D.

use crate::frames::{Vec3, lgf_to_ecef_from_trig};
use crate::sensor::{Sensor, SensorModel};
use crate::uncertainty::jacobian;

use super::tieset::{LocalFrame, PlanePoint};

/// A plane during the adjustment.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlaneState {
    pub normal: Vec3,
    /// Unit vectors ⟂ normal: the axes of the two rotation unknowns.
    pub t1: Vec3,
    pub t2: Vec3,
    pub centre: Vec3,
    /// Offset of the plane from `centre` along `normal` (m).
    pub offset: f64,
}

impl PlaneState {
    pub fn new(normal: Vec3, centre: Vec3) -> PlaneState {
        let normal = normal.normalize();
        let (t1, t2) = tangents(&normal);
        PlaneState {
            normal,
            t1,
            t2,
            centre,
            offset: 0.0,
        }
    }

    /// Applies the update (rotation about t₁, rotation about t₂, change of offset).
    pub fn update(&mut self, d: [f64; 3]) {
        let n = (self.normal + self.t1 * d[0] + self.t2 * d[1]).normalize();
        let (t1, t2) = tangents(&n);
        self.normal = n;
        self.t1 = t1;
        self.t2 = t2;
        self.offset += d[2];
    }

    /// Signed distance of a local point from the plane (m).
    #[inline]
    pub fn distance(&self, x: &Vec3) -> f64 {
        self.normal.dot(&(x - self.centre)) - self.offset
    }
}

/// Two unit vectors completing `n` to a right-handed frame.
fn tangents(n: &Vec3) -> (Vec3, Vec3) {
    let helper = if n.z.abs() < 0.9 {
        Vec3::z()
    } else {
        Vec3::x()
    };
    let t1 = n.cross(&helper).normalize();
    (t1, n.cross(&t1))
}

/// The current values of the block-wide corrections (SI, [`crate::uncertainty::PARAMETERS`]
/// order) applied to the sensor file.
pub fn corrected_sensor(base: &Sensor, c: &[f64; 9]) -> Sensor {
    let mut s = base.clone();
    s.range_offset += c[0];
    s.scan_angle_offset += c[1];
    s.scan_angle_scale += c[2];
    for k in 0..3 {
        s.boresight[k] += c[3 + k];
        s.lever_arm[k] += c[6 + k];
    }
    s
}

/// One point's linearised condition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// The Gauss-Helmert misclosure g(l + v, x) − D·v (m).
    pub misclosure: f64,
    /// g(l + v, x): the distance of the corrected point from the plane (m).
    pub distance: f64,
    /// ∂g/∂(rotation about t₁, rotation about t₂, offset).
    pub plane: [f64; 3],
    /// ∂g/∂p for the nine calibration parameters.
    pub calibration: [f64; 9],
    /// ∂g/∂l for the eight observations; the first six are also ∂g/∂(strip corrections).
    pub d: [f64; 8],
    /// 1 / (D C_ll Dᵀ) (1/m²).
    pub weight: f64,
}

/// The point of `p` under the current state, in the local frame, and its linearisation.
/// `strip` holds the strip's corrections (ΔN, ΔE, ΔD m; Δroll, Δpitch, Δheading rad), `v`
/// the observation residuals so far.
#[inline]
pub fn evaluate(
    model: &SensorModel,
    frame: &LocalFrame,
    strip: &[f64; 6],
    plane: &PlaneState,
    p: &PlanePoint,
    v: &[f32; 8],
) -> Row {
    let vf = v.map(f64::from);
    let att = [
        p.attitude[0] + strip[3] + vf[3],
        p.attitude[1] + strip[4] + vf[4],
        p.attitude[2] + strip[5] + vf[5],
    ];
    let j = jacobian(
        model,
        att.map(f64::sin),
        att.map(f64::cos),
        p.range + vf[7],
        p.scan + vf[6],
        p.along,
        true,
    );
    let [sl, cl, so, co] = p.lat_lon_trig;
    let m3 = frame.to_enu * lgf_to_ecef_from_trig(sl, cl, so, co);
    let shift = Vec3::new(strip[0] + vf[0], strip[1] + vf[1], strip[2] + vf[2]);
    let x = frame.to_enu * (Vec3::from(p.position) - frame.origin_ecef) + m3 * (shift + j.offset);
    let m = m3.transpose() * plane.normal;
    let rel = x - plane.centre;
    let distance = plane.normal.dot(&rel) - plane.offset;
    let d: [f64; 8] = std::array::from_fn(|i| m.dot(&j.obs[i]));
    let calibration: [f64; 9] = std::array::from_fn(|i| m.dot(&j.params[i]));
    let mut q = 0.0;
    let mut dv = 0.0;
    for i in 0..8 {
        let s = f64::from(p.sigma[i]);
        q += d[i] * d[i] * s * s;
        dv += d[i] * vf[i];
    }
    Row {
        misclosure: distance - dv,
        distance,
        plane: [plane.t1.dot(&rel), plane.t2.dot(&rel), -1.0],
        calibration,
        d,
        weight: 1.0 / q.max(1e-18),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::crs::Crs;
    use crate::frames::{geodetic_to_ecef, utm::UtmZone};

    /// A point 1000 m below a tilted aircraft, on a sloped plane through it.
    fn setup() -> (Sensor, LocalFrame, PlanePoint, PlaneState) {
        let sensor = Sensor::from_toml(
            "[scanner]\nangle_factor = 2.0\nrange_offset_m = 0.03\nscan_angle_offset_deg = 0.002\nscan_angle_scale = 5e-5\n[mounting]\nboresight_deg = [0.05, -0.03, 0.1]\nlever_arm_m = [0.3, -0.2, -1.1]\n",
        )
        .unwrap();
        let zone = UtmZone::new(32, true).unwrap();
        let (lat, lon) = (47.37f64.to_radians(), 8.54f64.to_radians());
        let g = zone.forward(lat, lon);
        let frame = LocalFrame::new(Crs::Utm(zone), [g.easting, g.northing, 400.0]).unwrap();
        let (plat, plon) = (lat + 2e-5, lon - 3e-5);
        let p = PlanePoint {
            plane: 0,
            strip: 0,
            index: 0,
            time: 0.0,
            position: geodetic_to_ecef(plat, plon, 1400.0).into(),
            lat_lon_trig: [plat.sin(), plat.cos(), plon.sin(), plon.cos()],
            attitude: [0.03, -0.02, 0.7],
            range: 1010.0,
            scan: 8f64.to_radians(),
            along: 0.0,
            sigma: [0.02, 0.02, 0.03, 3e-5, 3e-5, 8e-5, 2e-5, 0.02],
        };
        let x = frame.from_ecef(&super::super::tieset::nominal_point(&sensor.model(), &p));
        let n = Vec3::new(0.3, -0.2, 0.93).normalize();
        let plane = PlaneState::new(n, x + Vec3::new(3.0, -2.0, 0.0));
        (sensor, frame, p, plane)
    }

    #[test]
    fn partials_match_central_differences() {
        let (sensor, frame, p, plane) = setup();
        let strip = [0.01, -0.02, 0.03, 1e-5, -2e-5, 3e-5];
        let v = [0.0f32; 8];
        let row = evaluate(&sensor.model(), &frame, &strip, &plane, &p, &v);
        let g = |s: &Sensor, st: &[f64; 6], pl: &PlaneState, pp: &PlanePoint| {
            evaluate(&s.model(), &frame, st, pl, pp, &v).distance
        };
        // Calibration: central differences of the corrected sensor.
        let steps = [1e-3, 1e-6, 1e-5, 1e-6, 1e-6, 1e-6, 1e-3, 1e-3, 1e-3];
        for k in 0..9 {
            let mut c = [0.0; 9];
            c[k] = steps[k];
            let up = g(&corrected_sensor(&sensor, &c), &strip, &plane, &p);
            c[k] = -steps[k];
            let dn = g(&corrected_sensor(&sensor, &c), &strip, &plane, &p);
            let num = (up - dn) / (2.0 * steps[k]);
            assert!(
                (num - row.calibration[k]).abs() <= 1e-6 * num.abs().max(1.0),
                "calibration {k}: numeric {num} vs analytic {}",
                row.calibration[k]
            );
        }
        // Observations through the strip corrections (first six) and the point's own values.
        for k in 0..8 {
            let h = if k < 3 || k == 7 { 1e-3 } else { 1e-6 };
            let (mut a, mut b) = (p, p);
            let (mut sa, mut sb) = (strip, strip);
            match k {
                0..=5 => {
                    sa[k] += h;
                    sb[k] -= h;
                }
                6 => {
                    a.scan += h;
                    b.scan -= h;
                }
                _ => {
                    a.range += h;
                    b.range -= h;
                }
            }
            let num = (g(&sensor, &sa, &plane, &a) - g(&sensor, &sb, &plane, &b)) / (2.0 * h);
            assert!(
                (num - row.d[k]).abs() <= 1e-6 * num.abs().max(1.0),
                "observation {k}: numeric {num} vs analytic {}",
                row.d[k]
            );
        }
        // Plane unknowns: rotate the normal about t1, t2 and shift the offset.
        for k in 0..3 {
            let h = 1e-6;
            let mut d = [0.0; 3];
            d[k] = h;
            let mut up = plane;
            up.update(d);
            d[k] = -h;
            let mut dn = plane;
            dn.update(d);
            let num = (g(&sensor, &strip, &up, &p) - g(&sensor, &strip, &dn, &p)) / (2.0 * h);
            assert!(
                (num - row.plane[k]).abs() <= 1e-5 * num.abs().max(1.0),
                "plane {k}: numeric {num} vs analytic {}",
                row.plane[k]
            );
        }
    }

    /// ψ (a delivered point's recovered along-track angle) is carried: the condition's point
    /// is the forward model's with ψ, and ψ = 0 is the line scanner's exactly.
    #[test]
    fn the_along_track_angle_moves_the_point_as_the_forward_model_does() {
        let (sensor, frame, mut p, plane) = setup();
        let model = sensor.model();
        let r0 = evaluate(&model, &frame, &[0.0; 6], &plane, &p, &[0.0; 8]);
        p.along = 2e-6;
        let r1 = evaluate(&model, &frame, &[0.0; 6], &plane, &p, &[0.0; 8]);
        let x = frame.from_ecef(&super::super::tieset::nominal_point(&model, &p));
        assert!((r1.distance - plane.distance(&x)).abs() < 1e-9);
        // About r·ψ = 2 mm along the body x axis, seen along the plane's normal.
        let moved = (r1.distance - r0.distance).abs();
        assert!(moved > 1e-5 && moved < 2.1e-3, "{moved}");
    }

    #[test]
    fn weight_and_gauss_helmert_misclosure() {
        let (sensor, frame, p, plane) = setup();
        let strip = [0.0; 6];
        let v = [0.01f32, -0.01, 0.02, 1e-5, -1e-5, 2e-5, 1e-5, 0.015];
        let r0 = evaluate(&sensor.model(), &frame, &strip, &plane, &p, &[0.0; 8]);
        let r = evaluate(&sensor.model(), &frame, &strip, &plane, &p, &v);
        // g(l + v) − D v ≈ g(l): the model is linear in l to well below a micrometre here.
        assert!(
            (r.misclosure - r0.distance).abs() < 1e-6,
            "{} {}",
            r.misclosure,
            r0.distance
        );
        let q: f64 = (0..8)
            .map(|k| (r0.d[k] * f64::from(p.sigma[k])).powi(2))
            .sum();
        assert!((r0.weight * q - 1.0).abs() < 1e-12);
    }
}
