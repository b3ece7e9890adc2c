//! Covariance propagation C_XX = J C_ll Jᵀ + J_p C_pp J_pᵀ (MODEL.md §6) and its expression in
//! the output CRS's axes: σ_x, σ_y, σ_z and cBLUE's total_thu, total_tvu.

use nalgebra::SMatrix;

use super::jacobian::Jacobian;
use crate::frames::Mat3;
use crate::sensor::Sensor;

/// 1σ of one pulse's observations: position north, east, down (m), roll, pitch, heading (rad),
/// recorded scan angle (rad), range (m), along-track angle ψ (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObservationSigmas {
    pub position: [f64; 3],
    pub attitude: [f64; 3],
    pub scan_angle: f64,
    pub range: f64,
    pub along_track: f64,
}

/// The calibration parameters' uncertainty, in [`super::PARAMETERS`] order.
#[derive(Debug, Clone, PartialEq)]
pub enum ParameterCovariance {
    /// All parameters known exactly.
    None,
    /// Independent parameters with these 1σ.
    Sigmas([f64; 9]),
    /// A full covariance (e.g. from the block adjustment).
    Full(Box<SMatrix<f64, 9, 9>>),
    /// The block adjustment's joint covariance of the nine calibration parameters and one
    /// strip's six trajectory corrections (ΔN, ΔE, ΔD m; Δroll, Δpitch, Δheading rad), whose
    /// partials are the first six observation partials.
    WithStrip(Box<SMatrix<f64, 15, 15>>),
    /// The same for a strip whose corrections vary in time ([`KnotCovariance`]).
    WithKnots(Box<KnotCovariance>),
}

/// The block adjustment's joint covariance of the nine calibration parameters and a strip's
/// corrections at its knots, one 21 × 21 block per knot interval: (calibration, the six
/// corrections at the interval's left knot, at its right knot). A pulse at time t with the
/// right knot's weight α has the correction (1 − α) c_k + α c_{k+1}: its partials are the
/// first six observation partials times 1 − α and α.
#[derive(Debug, Clone, PartialEq)]
pub struct KnotCovariance {
    /// Knot times (GPS s, ascending; at least two).
    knots: Vec<f64>,
    /// One block per interval (`knots.len() − 1`).
    intervals: Vec<SMatrix<f64, 21, 21>>,
}

impl KnotCovariance {
    /// One 21 × 21 block per interval of `knots` (at least two, ascending).
    pub fn new(
        knots: Vec<f64>,
        intervals: Vec<SMatrix<f64, 21, 21>>,
    ) -> crate::Result<KnotCovariance> {
        if knots.len() < 2
            || intervals.len() != knots.len() - 1
            || !knots.windows(2).all(|w| w[0] < w[1])
        {
            return Err(crate::Error::Internal(format!(
                "knot covariance: {} blocks for {} knots (ascending, at least two, one block per interval)",
                intervals.len(),
                knots.len()
            )));
        }
        Ok(KnotCovariance { knots, intervals })
    }

    /// The blocks, one per knot interval.
    pub fn intervals(&self) -> &[SMatrix<f64, 21, 21>] {
        &self.intervals
    }
}

impl ParameterCovariance {
    /// From 1σ values: [`ParameterCovariance::None`] when all are zero.
    pub fn from_sigmas(s: [f64; 9]) -> Self {
        if s.iter().all(|&v| v == 0.0) {
            ParameterCovariance::None
        } else {
            ParameterCovariance::Sigmas(s)
        }
    }
}

/// Adds the upper triangle of a propagated 3×3 (the caller mirrors it).
#[inline]
fn add_full(c: &mut Mat3, full: &Mat3) {
    c.m11 += full[(0, 0)];
    c.m12 += full[(0, 1)];
    c.m13 += full[(0, 2)];
    c.m22 += full[(1, 1)];
    c.m23 += full[(1, 2)];
    c.m33 += full[(2, 2)];
}

#[inline]
fn add_outer(c: &mut Mat3, a: &crate::frames::Vec3, var: f64) {
    // Symmetric rank-one update: 6 distinct entries.
    let (x, y, z) = (a.x, a.y, a.z);
    c.m11 += var * x * x;
    c.m12 += var * x * y;
    c.m13 += var * x * z;
    c.m22 += var * y * y;
    c.m23 += var * y * z;
    c.m33 += var * z * z;
}

/// The laser point's covariance in the NED frame at the reference point (m²); `time`, the
/// pulse's GPS time, places it among the knots of [`ParameterCovariance::WithKnots`].
#[inline]
pub fn covariance_ned(
    j: &Jacobian,
    s: &ObservationSigmas,
    p: &ParameterCovariance,
    time: f64,
) -> Mat3 {
    let mut c = Mat3::zeros();
    c.m11 = s.position[0] * s.position[0];
    c.m22 = s.position[1] * s.position[1];
    c.m33 = s.position[2] * s.position[2];
    for i in 0..3 {
        add_outer(&mut c, &j.obs[3 + i], s.attitude[i] * s.attitude[i]);
    }
    add_outer(&mut c, &j.obs[6], s.scan_angle * s.scan_angle);
    add_outer(&mut c, &j.obs[7], s.range * s.range);
    if s.along_track != 0.0 {
        add_outer(&mut c, &j.obs[8], s.along_track * s.along_track);
    }
    match p {
        ParameterCovariance::None => {}
        ParameterCovariance::Sigmas(sig) => {
            for (a, s) in j.params.iter().zip(sig) {
                if *s != 0.0 {
                    add_outer(&mut c, a, s * s);
                }
            }
        }
        ParameterCovariance::Full(cpp) => {
            let jp = SMatrix::<f64, 3, 9>::from_columns(&j.params);
            add_full(&mut c, &(jp * cpp.as_ref() * jp.transpose()));
        }
        ParameterCovariance::WithStrip(cpp) => {
            let cols: [crate::frames::Vec3; 15] =
                std::array::from_fn(|k| if k < 9 { j.params[k] } else { j.obs[k - 9] });
            let jp = SMatrix::<f64, 3, 15>::from_columns(&cols);
            add_full(&mut c, &(jp * cpp.as_ref() * jp.transpose()));
        }
        ParameterCovariance::WithKnots(kc) => {
            let (k, a) = crate::adjust::timeline::locate(&kc.knots, time);
            let cols: [crate::frames::Vec3; 21] = std::array::from_fn(|i| match i {
                0..9 => j.params[i],
                9..15 => j.obs[i - 9] * (1.0 - a),
                _ => j.obs[i - 15] * a,
            });
            let jp = SMatrix::<f64, 3, 21>::from_columns(&cols);
            // `locate` gives an interval of the knots, and `new` one block per interval.
            add_full(&mut c, &(jp * kc.intervals[k] * jp.transpose()));
        }
    }
    c.m21 = c.m12;
    c.m31 = c.m13;
    c.m32 = c.m23;
    c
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
    /// σ of the along-track angle ψ (rad; 0 for a line scanner).
    pub along_track: f64,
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
            along_track: s.along_track,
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

/// What the LAS file carries per point.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PointSigma {
    /// 1σ along the output CRS's axes (m).
    pub sigma: [f64; 3],
    /// 1.7308 · √(σ_e² + σ_n²), 95 % (m).
    pub total_thu: f64,
    /// 1.96 · σ_u, 95 % (m).
    pub total_tvu: f64,
}

/// cBLUE's factor for the 95 % horizontal uncertainty from two equal-σ components.
pub const THU_FACTOR: f64 = 1.7308;
/// The 95 % factor for a one-dimensional normal error.
pub const TVU_FACTOR: f64 = 1.96;

/// C = Q C_ned Qᵀ.
#[inline]
pub fn congruence(q: &Mat3, c: &Mat3) -> Mat3 {
    q * c * q.transpose()
}

/// σ and THU/TVU from a covariance `cov`: `to_axes` maps its frame to the output CRS's axes,
/// `to_level` to the local (east, north, up) or grid axes used for THU/TVU (None: the output
/// axes are those).
#[inline]
pub fn point_sigma(cov: &Mat3, to_axes: Option<&Mat3>, to_level: Option<&Mat3>) -> PointSigma {
    let c = to_axes.map_or([cov.m11, cov.m22, cov.m33], |q| congruence_diagonal(q, cov));
    let level = to_level.map_or(c, |q| congruence_diagonal(q, cov));
    PointSigma {
        sigma: c.map(f64::sqrt),
        total_thu: THU_FACTOR * (level[0] + level[1]).sqrt(),
        total_tvu: TVU_FACTOR * level[2].sqrt(),
    }
}

/// The diagonal of [`congruence`], all σ and THU/TVU need: row i of Q times C times its
/// transpose, 36 multiplications instead of the full product's 54 (on every projected point).
#[inline]
pub fn congruence_diagonal(q: &Mat3, c: &Mat3) -> [f64; 3] {
    [0, 1, 2].map(|i| {
        let r = [q[(i, 0)], q[(i, 1)], q[(i, 2)]];
        let cr = [0, 1, 2].map(|j| c[(j, 0)] * r[0] + c[(j, 1)] * r[1] + c[(j, 2)] * r[2]);
        r[0] * cr[0] + r[1] * cr[1] + r[2] * cr[2]
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::Sensor;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;

    fn setup() -> (Jacobian, ObservationSigmas, SMatrix<f64, 21, 21>) {
        let s = Sensor::from_toml(
            "[scanner]\nangle_factor = 1.0\n[mounting]\nboresight_deg = [0.05, -0.03, 0.1]\nlever_arm_m = [0.3, -0.2, -1.1]\n",
        )
        .unwrap();
        let (roll, pitch, heading) = (2.1f64.to_radians(), -1.3f64.to_radians(), 0.6f64);
        let j = super::super::jacobian(
            &s.model(),
            [roll.sin(), pitch.sin(), heading.sin()],
            [roll.cos(), pitch.cos(), heading.cos()],
            1180.0,
            (-7.25f64).to_radians(),
            0.0,
            true,
        );
        let sig = ObservationSigmas {
            position: [0.02; 3],
            attitude: [1e-5; 3],
            scan_angle: 5e-6,
            range: 0.02,
            along_track: 0.0,
        };
        // A covariance of the calibration and two knots' corrections: parameter σ of a few
        // cm and 1e-4 rad, the knots strongly correlated with each other.
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let scale: [f64; 21] = std::array::from_fn(|i| match i {
            0 | 6..=8 | 9..=11 | 15..=17 => 0.03,
            2 => 1e-5,
            _ => 1e-4,
        });
        let common = SMatrix::<f64, 21, 21>::from_fn(|i, k| {
            // Knot k + 1's corrections share knot k's error, plus their own.
            let same = i == k || (i >= 15 && k == i - 6);
            if same { scale[i] } else { 0.0 }
        });
        let a = SMatrix::<f64, 21, 21>::from_fn(|i, _| scale[i] * rng.random_range(-0.3..0.3));
        let m = common + a;
        (j, sig, m * m.transpose())
    }

    /// A point at α between two knots gets the covariance of (1 − α) c_k + α c_{k+1}: at the
    /// knots exactly that knot's 15 × 15, and in between what a Monte Carlo of the knots'
    /// joint distribution gives (20 000 draws, 3 % on each variance).
    #[test]
    fn knot_covariance_interpolates_between_the_knots() {
        let (j, sig, c21) = setup();
        let kc = ParameterCovariance::WithKnots(Box::new(
            KnotCovariance::new(vec![100.0, 104.0], vec![c21]).unwrap(),
        ));
        for (time, right) in [(100.0, false), (104.0, true), (90.0, false), (110.0, true)] {
            let pick = |i: usize| {
                if i < 9 {
                    i
                } else if right {
                    i + 6
                } else {
                    i
                }
            };
            let c15 = SMatrix::<f64, 15, 15>::from_fn(|a, b| c21[(pick(a), pick(b))]);
            let want = covariance_ned(
                &j,
                &sig,
                &ParameterCovariance::WithStrip(Box::new(c15)),
                0.0,
            );
            let got = covariance_ned(&j, &sig, &kc, time);
            assert!(
                (got - want).abs().max() < 1e-12 * want.abs().max(),
                "t {time}: {got} vs {want}"
            );
        }
        let base = covariance_ned(&j, &sig, &ParameterCovariance::None, 0.0);
        let l = c21.cholesky().expect("SPD").l();
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let alpha = 0.3;
        let n = 20_000;
        let mut mc = Mat3::zeros();
        for _ in 0..n {
            let z = SMatrix::<f64, 21, 1>::from_fn(|_, _| rng.sample(StandardNormal));
            let e = l * z;
            let mut d = crate::frames::Vec3::zeros();
            for i in 0..9 {
                d += j.params[i] * e[i];
            }
            for i in 0..6 {
                d += j.obs[i] * ((1.0 - alpha) * e[9 + i] + alpha * e[15 + i]);
            }
            mc += d * d.transpose() / n as f64;
        }
        let got = covariance_ned(&j, &sig, &kc, 100.0 + 4.0 * alpha) - base;
        for i in 0..3 {
            let r = got[(i, i)] / mc[(i, i)];
            assert!(
                (r - 1.0).abs() < 0.03,
                "axis {i}: {} vs Monte Carlo {}",
                got[(i, i)],
                mc[(i, i)]
            );
        }
        // And it is not the end knots' envelope: the midpoint of two correlated knots is
        // better known than either end.
        let ends = [100.0, 104.0].map(|t| (covariance_ned(&j, &sig, &kc, t) - base).trace());
        let mid = (covariance_ned(&j, &sig, &kc, 102.0) - base).trace();
        assert!(mid < ends[0].max(ends[1]), "{mid} vs {ends:?}");
    }
}
