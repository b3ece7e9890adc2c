//! Scan-angle calibration: the beam is set to (or measured at) known deflection angles and the
//! encoder reading is recorded.
//!
//! Convention (README "Conventions"): `true_angle_deg` is the true beam deflection θ of
//! MODEL.md §3 (degrees from the scanner's z axis, positive towards the left wing, as the LAS
//! scan angle field); `measured_angle_deg` is the recorded encoder angle Θ_obs, as the
//! observation files hold it. With the angle factor k of the sensor file,
//!
//! ```text
//! θ = k·((1 + Δs)·Θ_obs + ΔΘ)   ⇒   θ/k − Θ_obs = ΔΘ + Δs·Θ_obs + v
//! ```
//!
//! a linear model in ΔΘ (degrees, recorded units, before k, as `scan_angle_offset_deg`) and Δs
//! (dimensionless); residuals v are in recorded degrees. The regressor Θ_obs carries the
//! encoder noise too, but its effect on the fit is Δs times that noise (10⁻⁴ of it), far below
//! the σ.

use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, DVector};
use serde_json::{Value, json};

use super::CopiedReadings;
use super::LabLimits;
use super::{Estimate, Fit, least_squares, scatter};
use crate::io::csv::{CsvLines, parse_f64, split_fields};
use crate::report::plot::{Series, line_chart};
use crate::sensor::Sensor;
use crate::{Error, Result};

/// The columns of an angles file.
pub const COLUMNS: [&str; 2] = ["true_angle_deg", "measured_angle_deg"];

/// Readings of true angles further apart than this cannot be equal (degrees).
const DUPLICATE_DEG: f64 = 0.05;

/// One reading.
#[derive(Debug, Clone, PartialEq)]
pub struct AngleReading {
    /// 1-based line of the file.
    pub line: u64,
    /// True beam deflection θ (degrees).
    pub true_angle_deg: f64,
    /// Recorded encoder angle Θ_obs (degrees).
    pub measured_angle_deg: f64,
}

/// Reads and checks an angles CSV.
pub fn read_angles(path: &Path) -> Result<Vec<AngleReading>> {
    let (mut lines, cols) = CsvLines::with_header(path, &COLUMNS, &[])?;
    let (it, im) = (
        cols.index[0].expect("required"),
        cols.index[1].expect("required"),
    );
    let mut out = Vec::new();
    let mut copies = CopiedReadings::new(DUPLICATE_DEG);
    while let Some((n, line)) = lines.next_line()? {
        let f = split_fields(path, n, line, cols.width)?;
        let t = parse_f64(path, n, COLUMNS[0], f[it])?;
        let m = parse_f64(path, n, COLUMNS[1], f[im])?;
        for (field, v) in [(COLUMNS[0], t), (COLUMNS[1], m)] {
            if v.abs() >= 180.0 {
                return Err(Error::record(
                    path,
                    n,
                    field,
                    format!("{v}°: a deflection angle lies within ±180°"),
                ));
            }
        }
        // Repeated readings at one angle may be equal; the same reading for true angles far
        // apart is a copy error.
        if let Some((first, t0)) = copies.check(n, m, t) {
            return Err(Error::record(
                path,
                n,
                COLUMNS[1],
                format!(
                    "{m}° is also the reading on line {first}, for a true angle of {t0}° (here {t}°): a duplicated value? fix one of them"
                ),
            ));
        }
        out.push(AngleReading {
            line: n,
            true_angle_deg: t,
            measured_angle_deg: m,
        });
    }
    Ok(out)
}

/// A scan-angle calibration.
#[derive(Debug, Clone)]
pub struct ScannerCalibration {
    pub path: PathBuf,
    pub readings: Vec<AngleReading>,
    /// The angle factor k used.
    pub angle_factor: f64,
    /// Unknowns `scan_angle_offset_deg` (recorded units) and `scan_angle_scale`; residuals in
    /// recorded degrees.
    pub fit: Fit,
    pub warnings: Vec<String>,
}

/// Estimates ΔΘ and Δs from `readings` of `path` with angle factor `k` and the default
/// [`LabLimits`].
pub fn calibrate(path: &Path, readings: &[AngleReading], k: f64) -> Result<ScannerCalibration> {
    calibrate_within(path, readings, k, &LabLimits::default())
}

/// [`calibrate`], refusing a reading whose beam angle k·Θ misses its true angle by more than
/// `limits.max_angle_error_deg` (radians for degrees, or the wrong k).
pub fn calibrate_within(
    path: &Path,
    readings: &[AngleReading],
    k: f64,
    limits: &LabLimits,
) -> Result<ScannerCalibration> {
    if !(k.is_finite() && k > 0.0) {
        return Err(Error::Usage(format!(
            "angle factor {k}: expected a positive number (2 for a mirror encoder, 1 when the record holds the beam angle)"
        )));
    }
    for r in readings {
        let miss = k * r.measured_angle_deg - r.true_angle_deg;
        if miss.abs() > limits.max_angle_error_deg {
            return Err(Error::record(
                path,
                r.line,
                COLUMNS[1],
                format!(
                    "{}° recorded is a beam angle of {:.4}° (k = {k}), {miss:.3}° from the true {}°, beyond the {}° a scan-angle offset can be (--max-angle-error): both columns must be degrees; radians in one of them, or the wrong angle factor?",
                    r.measured_angle_deg,
                    k * r.measured_angle_deg,
                    r.true_angle_deg,
                    limits.max_angle_error_deg
                ),
            ));
        }
    }
    let mut distinct: Vec<f64> = readings.iter().map(|r| r.true_angle_deg).collect();
    distinct.sort_by(f64::total_cmp);
    distinct.dedup();
    if distinct.len() < 2 {
        return Err(Error::file(
            path,
            format!(
                "{} reading(s) at {} distinct true angle(s): offset and scale need two or more angles (and more readings than 2); measure across the field of view",
                readings.len(),
                distinct.len()
            ),
        ));
    }
    let names = ["scan_angle_offset_deg", "scan_angle_scale"];
    let a = DMatrix::from_fn(readings.len(), 2, |i, j| {
        if j == 0 {
            1.0
        } else {
            readings[i].measured_angle_deg
        }
    });
    let y = DVector::from_fn(readings.len(), |i, _| {
        readings[i].true_angle_deg / k - readings[i].measured_angle_deg
    });
    let fit = least_squares(&names, &a, &y, path)?;
    let mut warnings = Vec::new();
    // A wrong k shows as a scale of order 1 (k = 2 taken for 1: Δs ≈ −0.5).
    let s = fit.parameters[1].value;
    if s.abs() > 0.05 {
        warnings.push(format!(
            "scale {s:.4} is far from 0: is the angle factor k = {k} right (true angle / measured angle ≈ {:.3})?",
            k * (1.0 + s)
        ));
    }
    for (r, v) in readings.iter().zip(&fit.residuals) {
        if v.abs() > 4.0 * fit.sigma0 && fit.redundancy >= 10 {
            warnings.push(format!(
                "{} line {}: residual {:.2} m° is {:.1} σ̂0: a blunder?",
                path.display(),
                r.line,
                v * 1e3,
                v.abs() / fit.sigma0
            ));
        }
    }
    Ok(ScannerCalibration {
        path: path.to_path_buf(),
        readings: readings.to_vec(),
        angle_factor: k,
        fit,
        warnings,
    })
}

impl ScannerCalibration {
    /// ΔΘ (degrees, recorded units) with σ.
    pub fn offset(&self) -> &Estimate {
        &self.fit.parameters[0]
    }

    /// Δs with σ.
    pub fn scale(&self) -> &Estimate {
        &self.fit.parameters[1]
    }

    /// Writes ΔΘ, Δs and their σ into `sensor`; its angle factor must be the one used.
    pub fn apply(&self, sensor: &mut Sensor) -> Result<()> {
        if sensor.angle_factor != self.angle_factor {
            return Err(Error::Usage(format!(
                "the sensor's angle factor {} differs from the k = {} of the calibration",
                sensor.angle_factor, self.angle_factor
            )));
        }
        sensor.scan_angle_offset = self.offset().value.to_radians();
        sensor.scan_angle_scale = self.scale().value;
        sensor.stochastic.scan_angle_offset = self.offset().sigma.to_radians();
        sensor.stochastic.scan_angle_scale = self.scale().sigma;
        Ok(())
    }

    /// Residuals (millidegrees of recorded angle) against the true beam angle.
    pub fn plot(&self, path: &Path) -> Result<()> {
        let (o, s) = (self.offset(), self.scale());
        let title = format!(
            "Scan angle: ΔΘ = {:.2} ± {:.2} m°, Δs = {:.1} ± {:.1} ppm, σ̂0 = {:.2} m°",
            o.value * 1e3,
            o.sigma * 1e3,
            s.value * 1e6,
            s.sigma * 1e6,
            self.fit.sigma0 * 1e3
        );
        let xs = self.readings.iter().map(|r| r.true_angle_deg);
        let lo = xs.clone().fold(f64::INFINITY, f64::min);
        let hi = xs.fold(f64::NEG_INFINITY, f64::max);
        line_chart(
            path,
            &title,
            "true beam angle θ (°)",
            "residual, recorded angle (m°)",
            &[
                Series::new(
                    "readings",
                    scatter(
                        self.readings
                            .iter()
                            .zip(&self.fit.residuals)
                            .map(|(r, v)| (r.true_angle_deg, v * 1e3)),
                    ),
                ),
                Series::new("zero", vec![(lo, 0.0), (hi, 0.0)]),
            ],
        )
    }

    /// The result as JSON.
    pub fn to_json(&self) -> Value {
        json!({
            "kind": "scanner",
            "file": self.path.display().to_string(),
            "readings": self.readings.len(),
            "angle_factor": self.angle_factor,
            "model": "true_angle/k − measured = scan_angle_offset_deg + scan_angle_scale·measured (degrees, recorded units)",
            "parameters": self.fit.parameters,
            "correlation": self.fit.correlation,
            "sigma0_deg": self.fit.sigma0,
            "redundancy": self.fit.redundancy,
            "warnings": self.warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_readings_give_the_model_back() {
        // θ = k((1 + Δs)Θ + ΔΘ) exactly, k = 2, ΔΘ = 0.003°, Δs = 4e-5, plus ±1e-4° alternating.
        let (k, d0, s) = (2.0, 0.003, 4e-5);
        let readings: Vec<AngleReading> = (0..41)
            .map(|i| {
                let m = -10.0 + 0.5 * i as f64;
                let e = if i % 2 == 0 { 1e-4 } else { -1e-4 };
                AngleReading {
                    line: i + 2,
                    true_angle_deg: k * ((1.0 + s) * m + d0) + e,
                    measured_angle_deg: m,
                }
            })
            .collect();
        let c = calibrate(Path::new("a.csv"), &readings, k).unwrap();
        assert!((c.offset().value - d0).abs() < 3.0 * c.offset().sigma);
        assert!((c.scale().value - s).abs() < 3.0 * c.scale().sigma);
        assert!(c.offset().sigma < 2e-5 && c.scale().sigma < 2e-6);
        let one = &readings[..1];
        let e = calibrate(Path::new("a.csv"), one, k).unwrap_err();
        assert!(e.is_bad_input() && e.to_string().contains("a.csv"), "{e}");
    }
}
