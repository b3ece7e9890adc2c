//! The sensor file (FORMATS.md "Sensor file") and the functional model of MODEL.md §3 in f64.
//!
//! The file holds angles in degrees; [`Sensor`] holds them in radians. Unknown keys are an
//! error, so a typo cannot silently fall back to a default.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::frames::{Mat3, Vec3, r_sbf_to_ibf};
use crate::limits::Limits;
use crate::{Error, Result};

/// The instrument: scanner calibration, mounting and the stochastic model's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensor {
    /// k: beam deflection per unit of recorded scan angle (2 for a mirror encoder).
    pub angle_factor: f64,
    /// Δr (m).
    pub range_offset: f64,
    /// ΔΘ (rad, in recorded-angle units, before k).
    pub scan_angle_offset: f64,
    /// Δs (dimensionless).
    pub scan_angle_scale: f64,
    /// E_X, E_Y, E_Z (rad).
    pub boresight: [f64; 3],
    /// X_ref^SBF: the trajectory reference point in the scanner body frame (m).
    pub lever_arm: [f64; 3],
    /// 1σ values of the observations and parameters.
    pub stochastic: Stochastic,
    /// What counts as plausible input for this installation (the file's `[limits]`).
    pub limits: Limits,
}

/// 1σ values of the stochastic model (MODEL.md §6), SI units (m, rad).
#[derive(Debug, Clone, PartialEq)]
pub struct Stochastic {
    /// σ_r = range + range_ppm·1e-6·r (m).
    pub range: f64,
    pub range_ppm: f64,
    /// σ of the recorded (encoder) angle (rad).
    pub scan_angle: f64,
    /// σ of the along-track angle ψ (rad; MODEL.md §3, 0 for a line scanner).
    pub along_track: f64,
    /// Trajectory defaults when no accuracy file is given: north, east, down (m).
    pub position: [f64; 3],
    /// Roll, pitch, heading (rad).
    pub attitude: [f64; 3],
    /// Parameter uncertainties (zero = exactly known).
    pub boresight: [f64; 3],
    pub lever_arm: [f64; 3],
    pub range_offset: f64,
    pub scan_angle_offset: f64,
    pub scan_angle_scale: f64,
}

impl Stochastic {
    /// σ_r at range `r` (m).
    pub fn sigma_range(&self, r: f64) -> f64 {
        self.range + self.range_ppm * 1e-6 * r
    }
}

// ---- the file as written (degrees), strict ------------------------------------------------

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct SensorFile {
    scanner: ScannerSection,
    #[serde(default)]
    mounting: MountingSection,
    #[serde(default)]
    stochastic: StochasticSection,
    #[serde(default, skip_serializing_if = "Limits::is_default")]
    limits: Limits,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct ScannerSection {
    angle_factor: f64,
    #[serde(default)]
    range_offset_m: f64,
    #[serde(default)]
    scan_angle_offset_deg: f64,
    #[serde(default)]
    scan_angle_scale: f64,
}

#[derive(Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct MountingSection {
    #[serde(default)]
    boresight_deg: [f64; 3],
    #[serde(default)]
    lever_arm_m: [f64; 3],
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
struct StochasticSection {
    range_m: f64,
    range_ppm: f64,
    scan_angle_deg: f64,
    along_track_angle_deg: f64,
    position_m: [f64; 3],
    attitude_deg: [f64; 3],
    boresight_deg: [f64; 3],
    lever_arm_m: [f64; 3],
    range_offset_m: f64,
    scan_angle_offset_deg: f64,
    scan_angle_scale: f64,
}

impl Default for StochasticSection {
    fn default() -> Self {
        StochasticSection {
            range_m: 0.05,
            range_ppm: 0.0,
            scan_angle_deg: 0.0025,
            along_track_angle_deg: 0.0,
            position_m: [0.05, 0.05, 0.08],
            attitude_deg: [0.005, 0.005, 0.020],
            boresight_deg: [0.0; 3],
            lever_arm_m: [0.0; 3],
            range_offset_m: 0.0,
            scan_angle_offset_deg: 0.0,
            scan_angle_scale: 0.0,
        }
    }
}

fn rad3(d: [f64; 3]) -> [f64; 3] {
    d.map(f64::to_radians)
}

fn deg3(r: [f64; 3]) -> [f64; 3] {
    r.map(f64::to_degrees)
}

impl Sensor {
    /// Reads and validates a sensor TOML file.
    pub fn load(path: &Path) -> Result<Sensor> {
        let text = crate::io::input::read_text(path, crate::io::input::TEXT_CAP)?;
        Sensor::from_toml(&text).map_err(|message| Error::file(path, message))
    }

    /// Parses sensor TOML text; the error says which key is wrong and where.
    pub fn from_toml(text: &str) -> std::result::Result<Sensor, String> {
        let file: SensorFile = toml::from_str(text).map_err(|e| {
            format!(
                "{}(keys and defaults: see FORMATS.md \"Sensor file\"; `scanner.angle_factor` is required)",
                e
            )
        })?;
        let s = &file.stochastic;
        let sensor = Sensor {
            angle_factor: file.scanner.angle_factor,
            range_offset: file.scanner.range_offset_m,
            scan_angle_offset: file.scanner.scan_angle_offset_deg.to_radians(),
            scan_angle_scale: file.scanner.scan_angle_scale,
            boresight: rad3(file.mounting.boresight_deg),
            lever_arm: file.mounting.lever_arm_m,
            stochastic: Stochastic {
                range: s.range_m,
                range_ppm: s.range_ppm,
                scan_angle: s.scan_angle_deg.to_radians(),
                along_track: s.along_track_angle_deg.to_radians(),
                position: s.position_m,
                attitude: rad3(s.attitude_deg),
                boresight: rad3(s.boresight_deg),
                lever_arm: s.lever_arm_m,
                range_offset: s.range_offset_m,
                scan_angle_offset: s.scan_angle_offset_deg.to_radians(),
                scan_angle_scale: s.scan_angle_scale,
            },
            limits: file.limits,
        };
        sensor.validate()?;
        Ok(sensor)
    }

    fn validate(&self) -> std::result::Result<(), String> {
        let st = &self.stochastic;
        let finite = [
            ("scanner.angle_factor", self.angle_factor),
            ("scanner.range_offset_m", self.range_offset),
            ("scanner.scan_angle_offset_deg", self.scan_angle_offset),
            ("scanner.scan_angle_scale", self.scan_angle_scale),
        ];
        for (key, v) in finite {
            if !v.is_finite() {
                return Err(format!("`{key}` must be a finite number"));
            }
        }
        if self.angle_factor <= 0.0 {
            return Err(format!(
                "`scanner.angle_factor` must be positive (2 for a mirror encoder reading the mechanical angle, 1 for a beam angle), found {}",
                self.angle_factor
            ));
        }
        let sigmas = [
            ("stochastic.range_m", st.range),
            ("stochastic.range_ppm", st.range_ppm),
            ("stochastic.scan_angle_deg", st.scan_angle),
            ("stochastic.along_track_angle_deg", st.along_track),
            ("stochastic.range_offset_m", st.range_offset),
            ("stochastic.scan_angle_offset_deg", st.scan_angle_offset),
            ("stochastic.scan_angle_scale", st.scan_angle_scale),
        ]
        .into_iter()
        .chain(st.position.iter().map(|&v| ("stochastic.position_m", v)))
        .chain(st.attitude.iter().map(|&v| ("stochastic.attitude_deg", v)))
        .chain(
            st.boresight
                .iter()
                .map(|&v| ("stochastic.boresight_deg", v)),
        )
        .chain(st.lever_arm.iter().map(|&v| ("stochastic.lever_arm_m", v)));
        for (key, v) in sigmas {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "`{key}` is a standard deviation and must be ≥ 0, found {v}"
                ));
            }
        }
        for (key, v) in [
            ("mounting.boresight_deg", self.boresight),
            ("mounting.lever_arm_m", self.lever_arm),
        ] {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(format!("`{key}` must hold three finite numbers"));
            }
        }
        self.limits.validate()?;
        let arm = Vec3::from(self.lever_arm).norm();
        if arm > self.limits.max_lever_arm_m {
            return Err(format!(
                "`mounting.lever_arm_m` = {:?} is {arm:.3} m long, beyond the {} m that any installation has (the reference point sits within a few metres of the scanner): the lever arm is in metres, not millimetres; a larger one is set with `[limits] max_lever_arm_m`",
                self.lever_arm, self.limits.max_lever_arm_m
            ));
        }
        Ok(())
    }

    /// The sensor file text, in FORMATS.md's units.
    pub fn to_toml(&self) -> String {
        let st = &self.stochastic;
        let file = SensorFile {
            scanner: ScannerSection {
                angle_factor: self.angle_factor,
                range_offset_m: self.range_offset,
                scan_angle_offset_deg: self.scan_angle_offset.to_degrees(),
                scan_angle_scale: self.scan_angle_scale,
            },
            mounting: MountingSection {
                boresight_deg: deg3(self.boresight),
                lever_arm_m: self.lever_arm,
            },
            stochastic: StochasticSection {
                range_m: st.range,
                range_ppm: st.range_ppm,
                scan_angle_deg: st.scan_angle.to_degrees(),
                along_track_angle_deg: st.along_track.to_degrees(),
                position_m: st.position,
                attitude_deg: deg3(st.attitude),
                boresight_deg: deg3(st.boresight),
                lever_arm_m: st.lever_arm,
                range_offset_m: st.range_offset,
                scan_angle_offset_deg: st.scan_angle_offset.to_degrees(),
                scan_angle_scale: st.scan_angle_scale,
            },
            limits: self.limits,
        };
        toml::to_string(&file).expect("a sensor always serialises")
    }

    /// Writes the sensor file atomically (temporary file, then rename).
    /// Refuses to write a sensor that would not load back (a non-finite value, a σ < 0).
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate().map_err(|message| {
            Error::file(
                path,
                format!("not written: the sensor would be invalid: {message}"),
            )
        })?;
        crate::io::atomic::write_atomic(path, self.to_toml().as_bytes())
    }

    /// The precomputed functional model for this sensor.
    pub fn model(&self) -> SensorModel {
        SensorModel::new(self)
    }
}

/// MODEL.md §3 with the constant parts precomputed: beam angle, scanner-frame vector, and the
/// rotation chain into ECEF.
#[derive(Debug, Clone, Copy)]
pub struct SensorModel {
    pub angle_factor: f64,
    pub range_offset: f64,
    pub scan_angle_offset: f64,
    pub scan_angle_scale: f64,
    pub lever_arm: Vec3,
    /// R_Z^T(E_Z)·e_y: the E_Y rotation axis in the IMU body frame, for the boresight partials.
    pub boresight_y_axis: Vec3,
    /// R_SBF^IBF.
    pub r_sbf_to_ibf: Mat3,
}

impl SensorModel {
    pub fn new(sensor: &Sensor) -> SensorModel {
        let [ex, ey, ez] = sensor.boresight;
        SensorModel {
            angle_factor: sensor.angle_factor,
            range_offset: sensor.range_offset,
            scan_angle_offset: sensor.scan_angle_offset,
            scan_angle_scale: sensor.scan_angle_scale,
            lever_arm: Vec3::from(sensor.lever_arm),
            boresight_y_axis: crate::frames::rot_z_t(ez) * Vec3::new(0.0, 1.0, 0.0),
            r_sbf_to_ibf: r_sbf_to_ibf(ex, ey, ez),
        }
    }

    /// θ = k·((1 + Δs)·Θ_obs + ΔΘ), radians in and out.
    #[inline]
    pub fn beam_angle(&self, scan_angle_obs: f64) -> f64 {
        self.angle_factor
            * ((1.0 + self.scan_angle_scale) * scan_angle_obs + self.scan_angle_offset)
    }

    /// r = r_obs + Δr.
    #[inline]
    pub fn range(&self, range_obs: f64) -> f64 {
        range_obs + self.range_offset
    }

    /// The laser point relative to the reference point, in the IMU body frame:
    /// R_SBF^IBF · (X_P^SBF − X_ref^SBF) with X_P^SBF = (0, −r sin θ, r cos θ).
    #[inline]
    pub fn body_vector(&self, range_obs: f64, scan_angle_obs: f64) -> Vec3 {
        let r = self.range(range_obs);
        let (s, c) = self.beam_angle(scan_angle_obs).sin_cos();
        self.r_sbf_to_ibf * (Vec3::new(0.0, -r * s, r * c) - self.lever_arm)
    }

    /// [`body_vector`](Self::body_vector) with an along-track deflection ψ (rad, MODEL.md §3):
    /// X_P^SBF = r·(sin ψ, −sin θ cos ψ, cos θ cos ψ). ψ = 0 gives `body_vector` bit for bit.
    #[inline]
    pub fn body_vector_along(&self, range_obs: f64, scan_angle_obs: f64, along: f64) -> Vec3 {
        if along == 0.0 {
            return self.body_vector(range_obs, scan_angle_obs);
        }
        let r = self.range(range_obs);
        let (s, c) = self.beam_angle(scan_angle_obs).sin_cos();
        let (sp, cp) = along.sin_cos();
        self.r_sbf_to_ibf * (Vec3::new(r * sp, -r * s * cp, r * c * cp) - self.lever_arm)
    }

    /// The inverse of [`beam_angle`](Self::beam_angle) and [`range`](Self::range) (MODEL.md
    /// §8): the recorded observations (r_obs, Θ_obs, ψ) whose laser point lies at `body` (the
    /// point relative to the reference point in the IMU body frame, as `body_vector_along`
    /// returns it). Exact: `body_vector_along` of the result gives `body` back.
    #[inline]
    pub fn observations_of(&self, body: Vec3) -> RecoveredBeam {
        let v = self.r_sbf_to_ibf.transpose() * body + self.lever_arm;
        let r = v.norm();
        let along = if r > 0.0 {
            (v.x / r).clamp(-1.0, 1.0).asin()
        } else {
            0.0
        };
        let theta = (-v.y).atan2(v.z);
        RecoveredBeam {
            range_obs: r - self.range_offset,
            scan_angle_obs: (theta / self.angle_factor - self.scan_angle_offset)
                / (1.0 + self.scan_angle_scale),
            along_track: along,
            beam_angle: theta,
        }
    }
}

/// Observations recovered from a delivered point by [`SensorModel::observations_of`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RecoveredBeam {
    /// r_obs = |v| − Δr (m).
    pub range_obs: f64,
    /// Θ_obs = (θ/k − ΔΘ)/(1 + Δs) (rad).
    pub scan_angle_obs: f64,
    /// ψ = asin(v_x / |v|) (rad).
    pub along_track: f64,
    /// θ = atan2(−v_y, v_z) (rad), the corrected beam angle.
    pub beam_angle: f64,
}

/// Rotates an IMU-body vector into ECEF through R_LGF^ECEF · R_IBF^LGF, given the sines and
/// cosines of [lat, lon, roll, pitch, heading]. Applies the five elementary rotations to the
/// vector one by one (R_X^T(η), R_Y^T(χ), R_Z^T(α), R_Y(φ + π/2), R_Z(−λ)), which is the same
/// product as the matrices of MODEL.md §1 at a fraction of the cost.
#[inline]
pub fn body_to_ecef(v: Vec3, sin: &[f64; 5], cos: &[f64; 5]) -> Vec3 {
    let [s_lat, s_lon, s_roll, s_pitch, s_head] = *sin;
    let [c_lat, c_lon, c_roll, c_pitch, c_head] = *cos;
    // R_X^T(η)
    let (x, y, z) = (
        v.x,
        c_roll * v.y - s_roll * v.z,
        s_roll * v.y + c_roll * v.z,
    );
    // R_Y^T(χ)
    let (x, z) = (c_pitch * x + s_pitch * z, -s_pitch * x + c_pitch * z);
    // R_Z^T(α): now north, east, down
    let (n, e, d) = (c_head * x - s_head * y, s_head * x + c_head * y, z);
    // R_Y(φ + π/2): cos = −sin φ, sin = cos φ
    let (x, z) = (-s_lat * n - c_lat * d, c_lat * n - s_lat * d);
    // R_Z(−λ)
    Vec3::new(c_lon * x - s_lon * e, s_lon * x + c_lon * e, z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{r_ibf_to_lgf, r_lgf_to_ecef};

    const EXAMPLE: &str = r#"
[scanner]
angle_factor = 2.0
range_offset_m = 0.03
scan_angle_offset_deg = 0.002
scan_angle_scale = 5e-05

[mounting]
boresight_deg = [0.05, -0.03, 0.1]
lever_arm_m = [0.3, -0.2, -1.1]

[stochastic]
range_m = 0.02
range_ppm = 20.0
"#;

    #[test]
    fn parses_with_defaults_and_round_trips() {
        let s = Sensor::from_toml(EXAMPLE).unwrap();
        assert_eq!(s.angle_factor, 2.0);
        assert!((s.scan_angle_offset - 0.002f64.to_radians()).abs() < 1e-18);
        assert_eq!(s.stochastic.position, [0.05, 0.05, 0.08]);
        assert!((s.stochastic.attitude[2] - 0.02f64.to_radians()).abs() < 1e-18);
        assert!((s.stochastic.sigma_range(1000.0) - 0.04).abs() < 1e-15);
        let back = Sensor::from_toml(&s.to_toml()).unwrap();
        for (a, b) in back.boresight.iter().zip(s.boresight) {
            assert!((a - b).abs() < 1e-18);
        }
        assert_eq!(back.lever_arm, s.lever_arm);
    }

    #[test]
    fn unknown_key_and_missing_angle_factor_are_errors() {
        let typo = EXAMPLE.replace("range_ppm", "range_pmm");
        let err = Sensor::from_toml(&typo).unwrap_err();
        assert!(err.contains("range_pmm"), "{err}");
        let err = Sensor::from_toml("[scanner]\nrange_offset_m = 0.1\n").unwrap_err();
        assert!(err.contains("angle_factor"), "{err}");
        let err = Sensor::from_toml("[scanner]\nangle_factor = 2\n[stochastic]\nrange_m = -1\n")
            .unwrap_err();
        assert!(err.contains("range_m"), "{err}");
    }

    #[test]
    fn elementwise_rotation_equals_the_matrix_chain() {
        let (lat, lon, roll, pitch, head) = (0.91, 0.13, 0.036, -0.022, 0.646);
        let v = Vec3::new(12.0, -340.0, 1180.0);
        let ang = [lat, lon, roll, pitch, head];
        let sin = ang.map(f64::sin);
        let cos = ang.map(f64::cos);
        let chain = r_lgf_to_ecef(lat, lon) * r_ibf_to_lgf(roll, pitch, head) * v;
        assert!((body_to_ecef(v, &sin, &cos) - chain).norm() < 1e-9);
    }
}
