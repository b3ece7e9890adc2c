//! WGS84 geodetic (φ, λ, ellipsoidal h) ↔ ECEF, and the local east-north-up rotation.

use super::rotation::{Mat3, Vec3};

/// WGS84 semi-major axis (m).
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// WGS84 first eccentricity squared, f·(2 − f).
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// √(a² + b²): libm's overflow-safe `hypot` is several times slower, and no argument in these
/// formulas comes near 1e150.
#[inline]
pub(crate) fn hypot(a: f64, b: f64) -> f64 {
    (a * a + b * b).sqrt()
}

/// Prime-vertical radius N and meridian radius M at latitude `lat` (radians).
pub fn radii_of_curvature(lat: f64) -> (f64, f64) {
    let s = lat.sin();
    let w2 = 1.0 - WGS84_E2 * s * s;
    let n = WGS84_A / w2.sqrt();
    let m = WGS84_A * (1.0 - WGS84_E2) / (w2 * w2.sqrt());
    (n, m)
}

/// Geodetic latitude, longitude (radians) and ellipsoidal height (m) to ECEF (m).
pub fn geodetic_to_ecef(lat: f64, lon: f64, h: f64) -> Vec3 {
    let (sp, cp) = lat.sin_cos();
    let (sl, cl) = lon.sin_cos();
    let n = WGS84_A / (1.0 - WGS84_E2 * sp * sp).sqrt();
    Vec3::new(
        (n + h) * cp * cl,
        (n + h) * cp * sl,
        (n * (1.0 - WGS84_E2) + h) * sp,
    )
}

/// ECEF (m) to geodetic latitude, longitude (radians) and ellipsoidal height (m).
///
/// Vermeille's (2002) closed form: exact in f64 without iteration (one cube root, a few square
/// roots) everywhere outside the ellipsoid's evolute, a region within ~190 km of the Earth's
/// centre that no survey reaches. It is the hot path of projected output.
pub fn ecef_to_geodetic(x: &Vec3) -> (f64, f64, f64) {
    let e2 = WGS84_E2;
    let e4 = e2 * e2;
    let a2 = WGS84_A * WGS84_A;
    let rho2 = x.x * x.x + x.y * x.y;
    let p = rho2 / a2;
    let q = (1.0 - e2) / a2 * x.z * x.z;
    let r = (p + q - e4) / 6.0;
    let s = e4 * p * q / (4.0 * r * r * r);
    let t = (1.0 + s + (s * (2.0 + s)).sqrt()).cbrt();
    let u = r * (1.0 + t + 1.0 / t);
    let v = (u * u + e4 * q).sqrt();
    let w = e2 * (u + v - q) / (2.0 * v);
    let k = (u + v + w * w).sqrt() - w;
    let d = k * rho2.sqrt() / (k + e2);
    let dz = hypot(d, x.z);
    let lat = 2.0 * x.z.atan2(d + dz);
    let h = (k + e2 - 1.0) / k * dz;
    (lat, x.y.atan2(x.x), h)
}

/// Rotation from ECEF axes to local east-north-up axes at (lat, lon), radians.
pub fn ecef_to_enu_rotation(lat: f64, lon: f64) -> Mat3 {
    let (sp, cp) = lat.sin_cos();
    let (sl, cl) = lon.sin_cos();
    Mat3::new(-sl, cl, 0.0, -sp * cl, -sp * sl, cp, cp * cl, cp * sl, sp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_points() {
        // Equator, prime meridian, on the ellipsoid: x = a.
        let x = geodetic_to_ecef(0.0, 0.0, 0.0);
        assert!((x - Vec3::new(WGS84_A, 0.0, 0.0)).norm() < 1e-9);
        // North pole: z = b = a(1 − f).
        let x = geodetic_to_ecef(std::f64::consts::FRAC_PI_2, 0.3, 0.0);
        assert!((x.z - WGS84_A * (1.0 - WGS84_F)).abs() < 1e-9);
        assert!(x.x.hypot(x.y) < 1e-9);
        // EXAMPLES.md A: the nadir point at 45°N 9°E, h = 0.
        let x = geodetic_to_ecef(45f64.to_radians(), 9f64.to_radians(), 0.0);
        assert!((x - Vec3::new(4461971.8386, 706706.9124, 4487348.4089)).norm() < 1e-4);
    }

    #[test]
    fn inverse_is_exact_to_a_tenth_of_a_millimetre_from_minus_500_m_to_20_km() {
        let mut worst: f64 = 0.0;
        for i in 0..=180 {
            let lat = (-90.0 + i as f64).to_radians();
            for &lon_deg in &[-179.9, -45.0, 0.0, 13.0, 120.0] {
                let lon = f64::to_radians(lon_deg);
                for &h in &[-500.0, 0.0, 1234.5, 8000.0, 20_000.0] {
                    let x = geodetic_to_ecef(lat, lon, h);
                    let (la, lo, hh) = ecef_to_geodetic(&x);
                    let back = geodetic_to_ecef(la, lo, hh);
                    worst = worst.max((back - x).norm());
                    assert!((hh - h).abs() < 1e-4, "h {h} at lat {i}: {hh}");
                    let (n, _) = radii_of_curvature(lat);
                    assert!((la - lat).abs() * n < 1e-4);
                }
            }
        }
        println!("geodetic round trip: worst {:.3e} m", worst);
        assert!(worst < 1e-4, "round trip error {worst} m");
    }

    #[test]
    fn enu_rotation_maps_up_to_the_ellipsoid_normal() {
        let (lat, lon) = (0.8_f64, 0.2_f64);
        let r = ecef_to_enu_rotation(lat, lon);
        let up = Vec3::new(lat.cos() * lon.cos(), lat.cos() * lon.sin(), lat.sin());
        assert!((r * up - Vec3::new(0.0, 0.0, 1.0)).norm() < 1e-15);
        assert!((r * r.transpose() - Mat3::identity()).abs().max() < 1e-15);
    }
}
