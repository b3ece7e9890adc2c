//! Elementary passive rotations and the rotation chains of MODEL.md §1.
//!
//! Passive: a positive angle turns the frame counter-clockwise seen from the axis tip, so the
//! matrix maps coordinates in the old frame to coordinates in the rotated one. Transposes map
//! back. Angles are in radians.

/// 3-vector in f64.
pub type Vec3 = nalgebra::Vector3<f64>;
/// 3×3 matrix in f64.
pub type Mat3 = nalgebra::Matrix3<f64>;

/// R_X(a) = [[1, 0, 0], [0, cos a, sin a], [0, −sin a, cos a]].
pub fn rot_x(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    Mat3::new(1.0, 0.0, 0.0, 0.0, c, s, 0.0, -s, c)
}

/// R_Y(b) = [[cos b, 0, −sin b], [0, 1, 0], [sin b, 0, cos b]].
pub fn rot_y(b: f64) -> Mat3 {
    let (s, c) = b.sin_cos();
    Mat3::new(c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c)
}

/// R_Z(g) = [[cos g, sin g, 0], [−sin g, cos g, 0], [0, 0, 1]].
pub fn rot_z(g: f64) -> Mat3 {
    let (s, c) = g.sin_cos();
    Mat3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)
}

/// R_X^T(a) = R_X(−a).
pub fn rot_x_t(a: f64) -> Mat3 {
    rot_x(-a)
}

/// R_Y^T(b) = R_Y(−b).
pub fn rot_y_t(b: f64) -> Mat3 {
    rot_y(-b)
}

/// R_Z^T(g) = R_Z(−g).
pub fn rot_z_t(g: f64) -> Mat3 {
    rot_z(-g)
}

/// Scanner body frame to IMU body frame: R_Z^T(E_Z) · R_Y^T(E_Y) · R_X^T(E_X) (boresight).
pub fn r_sbf_to_ibf(ex: f64, ey: f64, ez: f64) -> Mat3 {
    rot_z_t(ez) * rot_y_t(ey) * rot_x_t(ex)
}

/// IMU body frame to the local geodetic (NED) frame: R_Z^T(α) · R_Y^T(χ) · R_X^T(η),
/// roll η, pitch χ, true heading α.
pub fn r_ibf_to_lgf(roll: f64, pitch: f64, heading: f64) -> Mat3 {
    rot_z_t(heading) * rot_y_t(pitch) * rot_x_t(roll)
}

/// Local geodetic (NED) frame to ECEF: R_Z(−λ) · R_Y(φ + π/2).
pub fn r_lgf_to_ecef(lat: f64, lon: f64) -> Mat3 {
    rot_z(-lon) * rot_y(lat + std::f64::consts::FRAC_PI_2)
}

/// [`r_lgf_to_ecef`] multiplied out (the textbook NED-to-ECEF matrix), from the sines and
/// cosines of latitude and longitude that the hot path already has.
#[inline]
pub fn lgf_to_ecef_from_trig(sin_lat: f64, cos_lat: f64, sin_lon: f64, cos_lon: f64) -> Mat3 {
    let (sp, cp, sl, cl) = (sin_lat, cos_lat, sin_lon, cos_lon);
    Mat3::new(
        -sp * cl,
        -sl,
        -cp * cl,
        -sp * sl,
        cl,
        -cp * sl,
        cp,
        0.0,
        -sp,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(a: &Mat3, b: &Mat3, tol: f64) -> bool {
        (a - b).abs().max() < tol
    }

    #[test]
    fn elementary_rotations_are_orthogonal_and_transpose_is_inverse() {
        for &a in &[0.3, -1.2, 2.9] {
            for r in [rot_x(a), rot_y(a), rot_z(a)] {
                assert!(close(&(r * r.transpose()), &Mat3::identity(), 1e-15));
                assert!((r.determinant() - 1.0).abs() < 1e-15);
            }
            assert!(close(&rot_x_t(a), &rot_x(a).transpose(), 1e-16));
            assert!(close(&rot_y_t(a), &rot_y(a).transpose(), 1e-16));
            assert!(close(&rot_z_t(a), &rot_z(a).transpose(), 1e-16));
        }
    }

    #[test]
    fn passive_sense_quarter_turns() {
        // A passive +90° turn about Z: the old x axis is the new −y axis.
        let v = rot_z(FRAC_PI_2) * Vec3::new(1.0, 0.0, 0.0);
        assert!((v - Vec3::new(0.0, -1.0, 0.0)).norm() < 1e-15);
        let v = rot_x(FRAC_PI_2) * Vec3::new(0.0, 1.0, 0.0);
        assert!((v - Vec3::new(0.0, 0.0, -1.0)).norm() < 1e-15);
        let v = rot_y(FRAC_PI_2) * Vec3::new(0.0, 0.0, 1.0);
        assert!((v - Vec3::new(-1.0, 0.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn aerospace_senses() {
        // Heading 90° (east): body forward maps to LGF east (y).
        let f = r_ibf_to_lgf(0.0, 0.0, FRAC_PI_2) * Vec3::new(1.0, 0.0, 0.0);
        assert!((f - Vec3::new(0.0, 1.0, 0.0)).norm() < 1e-15);
        // Pitch up 10°: body forward gets a negative down (upward) component.
        let f = r_ibf_to_lgf(0.0, 10f64.to_radians(), 0.0) * Vec3::new(1.0, 0.0, 0.0);
        assert!(f.z < 0.0 && f.x > 0.0);
        // Roll right wing down 10°: body right (y) gets a positive down component.
        let r = r_ibf_to_lgf(10f64.to_radians(), 0.0, 0.0) * Vec3::new(0.0, 1.0, 0.0);
        assert!(r.z > 0.0);
    }

    #[test]
    fn lgf_to_ecef_is_the_textbook_ned_matrix() {
        let (lat, lon) = (0.7_f64, -2.1_f64);
        let textbook = lgf_to_ecef_from_trig(lat.sin(), lat.cos(), lon.sin(), lon.cos());
        assert!(close(&r_lgf_to_ecef(lat, lon), &textbook, 1e-15));
        // Down at the equator and prime meridian points to the Earth's centre (−X).
        let down = r_lgf_to_ecef(0.0, 0.0) * Vec3::new(0.0, 0.0, 1.0);
        assert!((down - Vec3::new(-1.0, 0.0, 0.0)).norm() < 1e-15);
    }
}
