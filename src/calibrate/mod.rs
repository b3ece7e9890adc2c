//! Lab calibration of the scanner (MODEL.md §2–3): the range offset Δr from targets at known
//! distances ([`range`]), and the scan-angle offset ΔΘ and scale Δs from known beam angles
//! ([`scanner`]).
//!
//! Both are linear Gauss-Markov models y = A·x + v with equal weights; the a-posteriori σ̂0
//! (from the residuals and the redundancy) scales the cofactor matrix (AᵀA)⁻¹, so the σ of the
//! parameters follow from the scatter of the data themselves, not from a claimed noise level.
//! [`least_squares`] solves them (nalgebra; two or three unknowns need no sparse solver).

pub mod range;
pub mod scanner;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::{Error, Result};

/// What a lab reading may differ from the truth before it is a unit error rather than a
/// calibration: lab offsets are millimetres to centimetres and hundredths of a degree, so a
/// reading metres or degrees off is millimetres read as metres, radians read as degrees, or a
/// corrupt line. `rigor calibrate` sets these with `--max-range-error` and `--max-angle-error`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabLimits {
    /// Largest |measured − true| range (m).
    pub max_range_error_m: f64,
    /// Largest lab distance (m).
    pub max_distance_m: f64,
    /// Largest |k · recorded − true| angle (°).
    pub max_angle_error_deg: f64,
}

impl Default for LabLimits {
    fn default() -> Self {
        LabLimits {
            max_range_error_m: 2.0,
            max_distance_m: 10_000.0,
            max_angle_error_deg: 2.0,
        }
    }
}

/// One estimated parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Estimate {
    /// Name with unit, e.g. `range_offset_m`.
    pub name: String,
    pub value: f64,
    /// 1σ, scaled by σ̂0.
    pub sigma: f64,
}

/// The result of a linear least-squares fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fit {
    pub parameters: Vec<Estimate>,
    /// Correlation matrix of the parameters, row-major (`parameters.len()`²).
    pub correlation: Vec<Vec<f64>>,
    /// σ̂0: the RMS residual corrected for the redundancy (in the unit of the observations).
    pub sigma0: f64,
    /// Observations minus unknowns.
    pub redundancy: usize,
    /// Residuals v = y − A·x̂ per observation, in the unit of the observations.
    pub residuals: Vec<f64>,
}

/// Solves y = A·x + v by least squares with equal weights. `names` name the columns of `a`.
/// Errors (bad input of the file `path`) when there is no redundancy or the unknowns cannot
/// be separated.
pub fn least_squares(
    names: &[&str],
    a: &DMatrix<f64>,
    y: &DVector<f64>,
    path: &std::path::Path,
) -> Result<Fit> {
    let (n, u) = a.shape();
    if n <= u {
        return Err(Error::file(
            path,
            format!(
                "{n} observation(s) for {u} unknown(s) ({}): at least {} are needed for a fit with σ; add measurements",
                names.join(", "),
                u + 1
            ),
        ));
    }
    let normal = a.transpose() * a;
    let rhs = a.transpose() * y;
    let chol = normal.clone().cholesky().ok_or_else(|| {
        Error::file(
            path,
            format!(
                "the unknowns {} cannot be separated by these data (singular normal matrix): measure at more distinct values",
                names.join(", ")
            ),
        )
    })?;
    let x = chol.solve(&rhs);
    let q = chol.inverse();
    // A near-singular system passes Cholesky but gives meaningless σ: check the conditioning.
    let cond = normal.norm() * q.norm();
    if !cond.is_finite() || cond > 1e14 {
        return Err(Error::file(
            path,
            format!(
                "the unknowns {} cannot be separated by these data (condition {cond:.1e}): measure at more distinct values",
                names.join(", ")
            ),
        ));
    }
    let v = y - a * &x;
    let redundancy = n - u;
    let sigma0 = (v.norm_squared() / redundancy as f64).sqrt();
    let parameters = names
        .iter()
        .enumerate()
        .map(|(i, name)| Estimate {
            name: name.to_string(),
            value: x[i],
            sigma: sigma0 * q[(i, i)].sqrt(),
        })
        .collect();
    let correlation = (0..u)
        .map(|i| {
            (0..u)
                .map(|j| q[(i, j)] / (q[(i, i)] * q[(j, j)]).sqrt())
                .collect()
        })
        .collect();
    Ok(Fit {
        parameters,
        correlation,
        sigma0,
        redundancy,
        residuals: v.iter().copied().collect(),
    })
}

impl Fit {
    /// The estimate named `name`.
    pub fn get(&self, name: &str) -> Option<&Estimate> {
        self.parameters.iter().find(|p| p.name == name)
    }

    /// A readable table: parameter, value, σ, value/σ; then σ̂0, redundancy and correlations.
    pub fn table(&self, unit_of_residuals: &str) -> String {
        let mut s = format!(
            "{:<26} {:>14} {:>12} {:>9}\n",
            "parameter", "value", "σ", "value/σ"
        );
        for p in &self.parameters {
            s.push_str(&format!(
                "{:<26} {:>14.6e} {:>12.3e} {:>9.1}\n",
                p.name,
                p.value,
                p.sigma,
                p.value / p.sigma
            ));
        }
        s.push_str(&format!(
            "σ̂0 = {:.4e} {unit_of_residuals}, redundancy {}\n",
            self.sigma0, self.redundancy
        ));
        for i in 0..self.parameters.len() {
            for j in i + 1..self.parameters.len() {
                s.push_str(&format!(
                    "correlation {} / {}: {:+.3}\n",
                    self.parameters[i].name, self.parameters[j].name, self.correlation[i][j]
                ));
            }
        }
        s
    }
}

/// Points of a scatter plot as one [`crate::report::plot::Series`]: NaN between the points, so
/// each is drawn as a dot.
pub(crate) fn scatter(points: impl IntoIterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for p in points {
        if !out.is_empty() {
            out.push((f64::NAN, f64::NAN));
        }
        out.push(p);
    }
    out
}

/// The readings of a calibration file so far, to catch a value copied onto the wrong line:
/// repeated shots at one target may give the same reading, the same reading for truths further
/// apart than the tolerance cannot.
struct CopiedReadings {
    seen: std::collections::HashMap<u64, (u64, f64)>,
    tolerance: f64,
}

impl CopiedReadings {
    fn new(tolerance: f64) -> Self {
        CopiedReadings {
            seen: Default::default(),
            tolerance,
        }
    }

    /// Records `reading` (with its `truth`, on `line`); the first line with the same reading
    /// and that line's truth when the two truths differ by more than the tolerance.
    fn check(&mut self, line: u64, reading: f64, truth: f64) -> Option<(u64, f64)> {
        let &mut (first, t0) = self.seen.entry(reading.to_bits()).or_insert((line, truth));
        ((t0 - truth).abs() > self.tolerance).then_some((first, t0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_fit_matches_the_closed_form() {
        // y = 2 + 3x with residuals +1, -1, -1, +1 at x = 0, 1, 2, 3: orthogonal to 1 and x
        // only for the right combination; closed form from the textbook formulas.
        let xs = [0.0, 1.0, 2.0, 3.0];
        let e = [0.1, -0.1, -0.1, 0.1];
        let a = DMatrix::from_fn(4, 2, |i, j| if j == 0 { 1.0 } else { xs[i] });
        let y = DVector::from_fn(4, |i, _| 2.0 + 3.0 * xs[i] + e[i]);
        let f = least_squares(&["a", "b"], &a, &y, "t.csv".as_ref()).unwrap();
        // e is orthogonal to (1,1,1,1) and to x = (0,1,2,3): 0.1·(0 − 1 − 2 + 3) = 0.
        assert!((f.parameters[0].value - 2.0).abs() < 1e-12);
        assert!((f.parameters[1].value - 3.0).abs() < 1e-12);
        let s0 = (4.0 * 0.01_f64 / 2.0).sqrt();
        assert!((f.sigma0 - s0).abs() < 1e-12);
        // σ(b) = σ0 / sqrt(Σ(x − x̄)²) = σ0 / sqrt(5).
        assert!((f.parameters[1].sigma - s0 / 5f64.sqrt()).abs() < 1e-12);
        // corr(a, b) = −x̄ / sqrt(mean(x²)) = −1.5 / sqrt(3.5).
        assert!((f.correlation[0][1] + 1.5 / 3.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn no_redundancy_and_singular_systems_are_errors() {
        let a = DMatrix::from_element(2, 2, 1.0);
        let y = DVector::from_element(2, 1.0);
        assert!(least_squares(&["a", "b"], &a, &y, "t.csv".as_ref()).is_err());
        let a = DMatrix::from_element(5, 2, 1.0);
        let y = DVector::from_element(5, 1.0);
        let e = least_squares(&["a", "b"], &a, &y, "t.csv".as_ref()).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("cannot be separated"),
            "{e}"
        );
    }

    /// A reading repeated for the same truth is fine; the same reading for a truth beyond the
    /// tolerance names the line it was first seen on.
    #[test]
    fn copied_readings_are_caught_repeats_are_not() {
        let mut c = CopiedReadings::new(0.5);
        assert_eq!(c.check(2, 101.25, 100.0), None);
        assert_eq!(c.check(3, 101.25, 100.2), None);
        assert_eq!(c.check(4, 99.0, 98.0), None);
        assert_eq!(c.check(5, 101.25, 150.0), Some((2, 100.0)));
    }
}
