//! ∂X_P/∂l and ∂X_P/∂p in closed form, in the local geodetic frame (NED) at the reference point.
//!
//! Every rotation derivative is a cross product: for a passive chain R = R_Z^T R_Y^T R_X^T,
//! ∂(R v)/∂angle = a × (R v), where a is the rotation's axis carried through the rotations
//! that follow it (R K_a Rᵀ = K_(R a)). So with u = R_IBF^LGF R_SBF^IBF (X_P^SBF − X_ref^SBF),
//! the NED vector from the reference point to the laser point,
//!
//! - roll:    (B e_x) × u,   pitch: (R_Z^T(α) e_y) × u,   heading: e_z × u,
//! - E_X: (B S e_x) × u,  E_Y: (B R_Z^T(E_Z) e_y) × u,  E_Z: (B e_z) × u,
//!
//! with B = R_IBF^LGF and S = R_SBF^IBF. The beam terms are B S ∂X_P^SBF/∂θ and ∂/∂r, the lever
//! arm −B S, and the position offsets the identity. ECEF partials are R_LGF^ECEF times these.

use crate::frames::{Mat3, Vec3};
use crate::sensor::SensorModel;

/// Observation order (MODEL.md §6): position north, east, down (m), roll, pitch, heading (rad),
/// recorded scan angle (rad), range (m), along-track angle ψ (rad, MODEL.md §3).
pub const OBSERVATIONS: [&str; 9] = [
    "north",
    "east",
    "down",
    "roll",
    "pitch",
    "heading",
    "scan_angle",
    "range",
    "along_track",
];

/// Parameter order: Δr (m), ΔΘ (rad), Δs (1), E_X, E_Y, E_Z (rad), lever arm x, y, z (m).
pub const PARAMETERS: [&str; 9] = [
    "range_offset",
    "scan_angle_offset",
    "scan_angle_scale",
    "boresight_x",
    "boresight_y",
    "boresight_z",
    "lever_arm_x",
    "lever_arm_y",
    "lever_arm_z",
];

/// The laser point's offset from the reference point and its partial derivatives, all in the
/// NED frame at the reference point. `obs[i]` is ∂X/∂l_i, `params[j]` is ∂X/∂p_j.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jacobian {
    pub offset: Vec3,
    pub obs: [Vec3; 9],
    pub params: [Vec3; 9],
}

/// The body-to-NED rotation B = R_Z^T(α) R_Y^T(χ) R_X^T(η) from sines and cosines of
/// (roll, pitch, heading).
#[inline]
pub fn body_to_ned(sin: [f64; 3], cos: [f64; 3]) -> Mat3 {
    let [sr, sp, sh] = sin;
    let [cr, cp, ch] = cos;
    Mat3::new(
        cp * ch,
        sr * sp * ch - cr * sh,
        cr * sp * ch + sr * sh,
        cp * sh,
        sr * sp * sh + cr * ch,
        cr * sp * sh - sr * ch,
        -sp,
        sr * cp,
        cr * cp,
    )
}

/// The Jacobian for one pulse with recorded scan angle `scan_obs` (rad), range `range_obs` and
/// along-track angle `along` (rad; 0 for a line scanner's records), attitude given by the sines
/// and cosines of (roll, pitch, heading). The parameter partials
/// are computed only when `parameters` is true (zero otherwise): most runs treat the
/// calibration as exact, and they are a third of the work.
#[inline]
pub fn jacobian(
    model: &SensorModel,
    att_sin: [f64; 3],
    att_cos: [f64; 3],
    range_obs: f64,
    scan_obs: f64,
    along: f64,
    parameters: bool,
) -> Jacobian {
    let k = model.angle_factor;
    let theta = model.beam_angle(scan_obs);
    let r = model.range(range_obs);
    let (st, ct) = theta.sin_cos();
    // ψ = 0 leaves (sin ψ, cos ψ) = (0, 1) exactly, so line-scanner results are unchanged.
    let (sp, cp) = if along == 0.0 {
        (0.0, 1.0)
    } else {
        along.sin_cos()
    };
    let b = body_to_ned(att_sin, att_cos);
    let bs = b * model.r_sbf_to_ibf;
    let u = bs * (Vec3::new(r * sp, -r * st * cp, r * ct * cp) - model.lever_arm);
    let d_theta = bs * Vec3::new(0.0, -r * ct * cp, -r * st * cp);
    let d_range = bs * Vec3::new(sp, -st * cp, ct * cp);
    let d_along = bs * Vec3::new(r * cp, r * st * sp, -r * ct * sp);
    let pitch_axis = Vec3::new(-att_sin[2], att_cos[2], 0.0);
    let ez = Vec3::new(0.0, 0.0, 1.0);
    let obs = [
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
        ez,
        b.column(0).into_owned().cross(&u),
        pitch_axis.cross(&u),
        ez.cross(&u),
        d_theta * (k * (1.0 + model.scan_angle_scale)),
        d_range,
        d_along,
    ];
    if !parameters {
        return Jacobian {
            offset: u,
            obs,
            params: [Vec3::zeros(); 9],
        };
    }
    let ey_boresight = b * model.boresight_y_axis;
    let params = [
        d_range,
        d_theta * k,
        d_theta * (k * scan_obs),
        bs.column(0).into_owned().cross(&u),
        ey_boresight.cross(&u),
        b.column(2).into_owned().cross(&u),
        -bs.column(0).into_owned(),
        -bs.column(1).into_owned(),
        -bs.column(2).into_owned(),
    ];
    Jacobian {
        offset: u,
        obs,
        params,
    }
}

#[cfg(test)]
mod tests {
    //! Checks the analytic Jacobian against forward-mode dual numbers through an independent
    //! implementation of MODEL.md §3 written with the matrices of §1.
    use super::*;
    use crate::sensor::Sensor;
    use std::ops::{Add, Mul, Neg, Sub};

    /// A dual number a + b ε, ε² = 0: exact first derivatives.
    #[derive(Clone, Copy, Debug)]
    struct D(f64, f64);
    impl Add for D {
        type Output = D;
        fn add(self, o: D) -> D {
            D(self.0 + o.0, self.1 + o.1)
        }
    }
    impl Sub for D {
        type Output = D;
        fn sub(self, o: D) -> D {
            D(self.0 - o.0, self.1 - o.1)
        }
    }
    impl Mul for D {
        type Output = D;
        fn mul(self, o: D) -> D {
            D(self.0 * o.0, self.0 * o.1 + self.1 * o.0)
        }
    }
    impl Neg for D {
        type Output = D;
        fn neg(self) -> D {
            D(-self.0, -self.1)
        }
    }
    fn c(v: f64) -> D {
        D(v, 0.0)
    }
    fn sin(a: D) -> D {
        D(a.0.sin(), a.1 * a.0.cos())
    }
    fn cos(a: D) -> D {
        D(a.0.cos(), -a.1 * a.0.sin())
    }
    type M = [[D; 3]; 3];
    type V = [D; 3];
    fn mm(a: &M, b: &M) -> M {
        let mut o = [[c(0.0); 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                o[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
            }
        }
        o
    }
    fn mv(a: &M, v: &V) -> V {
        [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
    }
    // Transposed elementary rotations of MODEL.md §1.
    fn rxt(a: D) -> M {
        let (s, k) = (sin(a), cos(a));
        [[c(1.0), c(0.0), c(0.0)], [c(0.0), k, -s], [c(0.0), s, k]]
    }
    fn ryt(a: D) -> M {
        let (s, k) = (sin(a), cos(a));
        [[k, c(0.0), s], [c(0.0), c(1.0), c(0.0)], [-s, c(0.0), k]]
    }
    fn rzt(a: D) -> M {
        let (s, k) = (sin(a), cos(a));
        [[k, -s, c(0.0)], [s, k, c(0.0)], [c(0.0), c(0.0), c(1.0)]]
    }

    /// X_P in NED relative to the unperturbed reference point; x = 9 observations then
    /// 9 parameter corrections, each a dual. The beam is R_X^T(θ)·R_Y^T(ψ)·(0, 0, r) as
    /// MODEL.md §3 writes it, multiplied out here by the matrices.
    fn model(s: &Sensor, l: [D; 9], p: [D; 9]) -> V {
        let k = c(s.angle_factor);
        let theta =
            k * ((c(1.0 + s.scan_angle_scale) + p[2]) * l[6] + c(s.scan_angle_offset) + p[1]);
        let r = l[7] + c(s.range_offset) + p[0];
        let xs = mv(&mm(&rxt(theta), &ryt(l[8])), &[c(0.0), c(0.0), r]);
        let lever = [0, 1, 2].map(|i| c(s.lever_arm[i]) + p[6 + i]);
        let q = [xs[0] - lever[0], xs[1] - lever[1], xs[2] - lever[2]];
        let rs = mm(
            &mm(
                &rzt(c(s.boresight[2]) + p[5]),
                &ryt(c(s.boresight[1]) + p[4]),
            ),
            &rxt(c(s.boresight[0]) + p[3]),
        );
        let rb = mm(&mm(&rzt(l[5]), &ryt(l[4])), &rxt(l[3]));
        let u = mv(&mm(&rb, &rs), &q);
        [l[0] + u[0], l[1] + u[1], l[2] + u[2]]
    }

    #[test]
    fn analytic_jacobian_matches_dual_numbers_to_1e_9_relative() {
        let s = Sensor::from_toml(
            "[scanner]\nangle_factor = 2.0\nrange_offset_m = 0.03\nscan_angle_offset_deg = 0.002\nscan_angle_scale = 5e-5\n[mounting]\nboresight_deg = [0.05, -0.03, 0.1]\nlever_arm_m = [0.3, -0.2, -1.1]\n",
        )
        .unwrap();
        let m = s.model();
        for &(roll, pitch, heading, scan_deg, range, along_deg) in &[
            (2.1f64, -1.3f64, 37.0f64, -7.25f64, 1180.25, 0.0f64),
            (0.0, 0.0, 0.0, 0.0, 1500.0, 0.0),
            (-3.0, 2.0, 200.0, 15.0, 830.0, 0.0),
            (10.0, 5.0, 301.0, 20.0, 2400.0, 0.0),
            (2.1, -1.3, 37.0, -7.25, 1180.25, 7.0),
            (-3.0, 2.0, 200.0, 15.0, 5000.0, -0.004),
        ] {
            let (roll, pitch, heading, scan, along) = (
                roll.to_radians(),
                pitch.to_radians(),
                heading.to_radians(),
                scan_deg.to_radians(),
                along_deg.to_radians(),
            );
            let j = jacobian(
                &m,
                [roll.sin(), pitch.sin(), heading.sin()],
                [roll.cos(), pitch.cos(), heading.cos()],
                range,
                scan,
                along,
                true,
            );
            let base = [0.0, 0.0, 0.0, roll, pitch, heading, scan, range, along];
            let value = model(&s, base.map(c), [c(0.0); 9]);
            for (v, o) in value.iter().zip(j.offset.iter()) {
                assert!((v.0 - o).abs() < 1e-9);
            }
            for which in 0..18 {
                let l = std::array::from_fn(|i| D(base[i], (which == i) as u8 as f64));
                let p = std::array::from_fn(|i| D(0.0, (which == 9 + i) as u8 as f64));
                let x = model(&s, l, p);
                let dual = Vec3::new(x[0].1, x[1].1, x[2].1);
                let analytic = if which < 9 {
                    j.obs[which]
                } else {
                    j.params[which - 9]
                };
                let err = (dual - analytic).norm() / dual.norm().max(1e-300);
                assert!(
                    err < 1e-9,
                    "column {which}: analytic {analytic:?} dual {dual:?} (relative {err:e})"
                );
            }
        }
    }
}
