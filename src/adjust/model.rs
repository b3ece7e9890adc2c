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
//! ([`crate::uncertainty::jacobian`]), in NED at the trajectory point; one row vector
//! m = (R_ECEF^ENU R_LGF^ECEF)ᵀ n turns each NED partial into a scalar ∂g/∂·. The strip
//! corrections are constant offsets of the trajectory observations, so their partials are the
//! first six of D.

use crate::frames::{Vec3, lgf_to_ecef_from_trig};
use crate::sensor::{Sensor, SensorModel};
use crate::uncertainty::jacobian;

use super::tieset::{LocalFrame, PlanePoint};

/// A plane during the adjustment.
#[derive(Debug, Clone, Copy, PartialEq)]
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
