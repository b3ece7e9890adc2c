//! Range calibration on a baseline: targets at known distances, ranged (usually several times
//! each) by the scanner.
//!
//! MODEL.md §3: r = r_obs + Δr. Each shot gives y = true_distance − measured_range = Δr + v
//! (metres). With `with_scale`, a range scale m is estimated too (y = Δr + m·measured + v): the
//! sensor model has no range scale, so it is a diagnosis (is there one?) and is never written
//! to a sensor file.
//!
//! CSV (FORMATS-style: header matched case-insensitively, any column order, `#` comments):
//! `target_id,true_distance_m,measured_range_m`. A target id may appear on several lines
//! (repeated shots, identical readings included) but always with the same true distance; the
//! same reading for targets more than 0.5 m apart is an error (a duplicated value), as is any
//! non-finite or non-positive distance.

use std::collections::HashMap;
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

/// The columns of a targets file.
pub const COLUMNS: [&str; 3] = ["target_id", "true_distance_m", "measured_range_m"];

/// Two targets whose true distances differ by more than this cannot give the same reading.
const DUPLICATE_M: f64 = 0.5;

/// One shot at a target.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeShot {
    /// 1-based line of the file.
    pub line: u64,
    pub target_id: String,
    pub true_distance: f64,
    pub measured_range: f64,
}

/// Reads and checks a targets CSV with the default [`LabLimits`].
pub fn read_targets(path: &Path) -> Result<Vec<RangeShot>> {
    read_targets_within(path, &LabLimits::default())
}

/// Reads and checks a targets CSV: every distance within `limits.max_distance_m`, every
/// reading within `limits.max_range_error_m` of its target's distance.
pub fn read_targets_within(path: &Path, limits: &LabLimits) -> Result<Vec<RangeShot>> {
    let (mut lines, cols) = CsvLines::with_header(path, &COLUMNS, &[])?;
    let idx = |k: usize| cols.index[k].expect("required column");
    let mut shots: Vec<RangeShot> = Vec::new();
    let mut first_of: HashMap<String, usize> = HashMap::new();
    let mut copies = CopiedReadings::new(DUPLICATE_M);
    while let Some((n, line)) = lines.next_line()? {
        let f = split_fields(path, n, line, cols.width)?;
        let id = f[idx(0)].to_string();
        if id.is_empty() {
            return Err(Error::record(
                path,
                n,
                COLUMNS[0],
                "is empty: name the target",
            ));
        }
        let true_distance = parse_f64(path, n, COLUMNS[1], f[idx(1)])?;
        let measured_range = parse_f64(path, n, COLUMNS[2], f[idx(2)])?;
        for (field, v) in [(COLUMNS[1], true_distance), (COLUMNS[2], measured_range)] {
            if v <= 0.0 {
                return Err(Error::record(
                    path,
                    n,
                    field,
                    format!("{v} m: a distance must be positive"),
                ));
            }
        }
        for (field, v) in [(COLUMNS[1], true_distance), (COLUMNS[2], measured_range)] {
            if v > limits.max_distance_m {
                return Err(Error::record(
                    path,
                    n,
                    field,
                    format!(
                        "{v} m is beyond any lab or baseline distance ({} m): metres are expected; millimetres, or a corrupt line?",
                        limits.max_distance_m
                    ),
                ));
            }
        }
        // Repeated shots may give the same reading; the same reading for targets metres apart
        // is a copy error.
        if let Some((first, d)) = copies.check(n, measured_range, true_distance) {
            return Err(Error::record(
                path,
                n,
                COLUMNS[2],
                format!(
                    "{measured_range} m is also the reading on line {first}, for a target at {d} m (here {true_distance} m): a duplicated value? fix one of them"
                ),
            ));
        }
        if let Some(&k) = first_of.get(&id) {
            let other = &shots[k];
            if other.true_distance != true_distance {
                return Err(Error::record(
                    path,
                    n,
                    COLUMNS[1],
                    format!(
                        "target {id} has true distance {true_distance} m here but {} m on line {}: one target, one distance",
                        other.true_distance, other.line
                    ),
                ));
            }
        } else {
            first_of.insert(id.clone(), shots.len());
        }
        let error = measured_range - true_distance;
        if error.abs() > limits.max_range_error_m {
            return Err(Error::record(
                path,
                n,
                COLUMNS[2],
                format!(
                    "{measured_range} m misses the true distance {true_distance} m by {error:.3} m, beyond the {} m a range offset can be (--max-range-error): both columns must be metres; millimetres in one of them, or a corrupt line?",
                    limits.max_range_error_m
                ),
            ));
        }
        shots.push(RangeShot {
            line: n,
            target_id: id,
            true_distance,
            measured_range,
        });
    }
    Ok(shots)
}

/// A range calibration.
#[derive(Debug, Clone)]
pub struct RangeCalibration {
    pub path: PathBuf,
    pub shots: Vec<RangeShot>,
    pub with_scale: bool,
    /// Unknowns `range_offset_m` and, with the scale, `range_scale`; residuals in metres.
    pub fit: Fit,
    /// Things the user should know (all targets at one distance, large residuals, ...).
    pub warnings: Vec<String>,
}

/// Estimates Δr (and the scale) from `shots` read from `path`.
pub fn calibrate(path: &Path, shots: &[RangeShot], with_scale: bool) -> Result<RangeCalibration> {
    let mut distances: Vec<f64> = shots.iter().map(|s| s.true_distance).collect();
    distances.sort_by(f64::total_cmp);
    distances.dedup();
    let mut warnings = Vec::new();
    if with_scale && distances.len() < 2 {
        return Err(Error::file(
            path,
            format!(
                "a range scale needs targets at two or more distances; all {} shot(s) are at {} m: add targets or drop --scale",
                shots.len(),
                distances.first().copied().unwrap_or(f64::NAN)
            ),
        ));
    }
    if !with_scale && distances.len() == 1 && shots.len() > 1 {
        warnings.push(format!(
            "all targets are at {} m: a range-dependent error cannot be seen; use targets at several distances",
            distances[0]
        ));
    }
    let names: &[&str] = if with_scale {
        &["range_offset_m", "range_scale"]
    } else {
        &["range_offset_m"]
    };
    let a = DMatrix::from_fn(shots.len(), names.len(), |i, j| {
        if j == 0 { 1.0 } else { shots[i].measured_range }
    });
    let y = DVector::from_fn(shots.len(), |i, _| {
        shots[i].true_distance - shots[i].measured_range
    });
    let fit = least_squares(names, &a, &y, path)?;
    for (s, v) in shots.iter().zip(&fit.residuals) {
        if v.abs() > 4.0 * fit.sigma0 && fit.redundancy >= 10 {
            warnings.push(format!(
                "{} line {} (target {}): residual {:.1} mm is {:.1} σ̂0: a blunder?",
                path.display(),
                s.line,
                s.target_id,
                v * 1e3,
                v.abs() / fit.sigma0
            ));
        }
    }
    Ok(RangeCalibration {
        path: path.to_path_buf(),
        shots: shots.to_vec(),
        with_scale,
        fit,
        warnings,
    })
}

impl RangeCalibration {
    /// Δr with σ.
    pub fn range_offset(&self) -> &Estimate {
        &self.fit.parameters[0]
    }

    /// Writes Δr and its σ into `sensor` (`[scanner] range_offset_m`, `[stochastic]
    /// range_offset_m`). Refused with a scale: the sensor model has none, and the offset of a
    /// fit with a scale is not the offset of the model.
    pub fn apply(&self, sensor: &mut Sensor) -> Result<()> {
        if self.with_scale {
            return Err(Error::Usage(
                "the sensor model has no range scale (MODEL.md §3: r = r_obs + Δr): calibrate without --scale to write Δr".into(),
            ));
        }
        let e = self.range_offset();
        sensor.range_offset = e.value;
        sensor.stochastic.range_offset = e.sigma;
        Ok(())
    }

    /// Residuals (mm) against the true distance, one dot per shot, with the mean per target.
    pub fn plot(&self, path: &Path) -> Result<()> {
        let mut per_target: Vec<(f64, f64, usize)> = Vec::new();
        for (s, v) in self.shots.iter().zip(&self.fit.residuals) {
            match per_target.iter_mut().find(|t| t.0 == s.true_distance) {
                Some(t) => {
                    t.1 += v;
                    t.2 += 1;
                }
                None => per_target.push((s.true_distance, *v, 1)),
            }
        }
        per_target.sort_by(|a, b| a.0.total_cmp(&b.0));
        let e = self.range_offset();
        let scale = match self.fit.parameters.get(1) {
            Some(m) => format!(", scale {:.1} ± {:.1} ppm", m.value * 1e6, m.sigma * 1e6),
            None => String::new(),
        };
        let title = format!(
            "Range calibration: Δr = {:.2} ± {:.2} mm{scale}, σ̂0 = {:.1} mm ({} shots)",
            e.value * 1e3,
            e.sigma * 1e3,
            self.fit.sigma0 * 1e3,
            self.shots.len()
        );
        let (lo, hi) = (
            per_target.first().map_or(0.0, |t| t.0),
            per_target.last().map_or(1.0, |t| t.0),
        );
        line_chart(
            path,
            &title,
            "true distance (m)",
            "residual: true − calibrated range (mm)",
            &[
                Series::new(
                    "shots",
                    scatter(
                        self.shots
                            .iter()
                            .zip(&self.fit.residuals)
                            .map(|(s, v)| (s.true_distance, v * 1e3)),
                    ),
                ),
                Series::new(
                    "mean per target",
                    per_target
                        .iter()
                        .map(|t| (t.0, t.1 / t.2 as f64 * 1e3))
                        .collect(),
                ),
                Series::new("zero", vec![(lo, 0.0), (hi, 0.0)]),
            ],
        )
    }

    /// The result as JSON.
    pub fn to_json(&self) -> Value {
        json!({
            "kind": "range",
            "file": self.path.display().to_string(),
            "shots": self.shots.len(),
            "targets": self.shots.iter().map(|s| s.target_id.as_str()).collect::<std::collections::BTreeSet<_>>().len(),
            "model": if self.with_scale { "true = measured + range_offset_m + range_scale·measured" } else { "true = measured + range_offset_m" },
            "parameters": self.fit.parameters,
            "correlation": self.fit.correlation,
            "sigma0_m": self.fit.sigma0,
            "redundancy": self.fit.redundancy,
            "warnings": self.warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(text: &str) -> (tempfile::TempDir, PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("targets.csv");
        std::fs::write(&p, text).unwrap();
        (d, p)
    }

    #[test]
    fn bad_files_name_line_and_field() {
        let h = "target_id,true_distance_m,measured_range_m\n";
        let (_d, p) = write(&format!("{h}T1,10,9.97\nT1,11,10.97\n"));
        let e = read_targets(&p).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("true_distance_m"), "{e}");
        let (_d, p) = write(&format!("{h}T1,10,9.97\nT2,20,9.97\n"));
        let e = read_targets(&p).unwrap_err().to_string();
        assert!(
            e.contains("line 3") && e.contains("measured_range_m") && e.contains("line 2"),
            "{e}"
        );
        let (_d, p) = write(&format!("{h}T1,10,9.97\nT1,10,9.97\n"));
        assert_eq!(read_targets(&p).unwrap().len(), 2);
        let (_d, p) = write(&format!("{h}T1,NaN,9.97\n"));
        let e = read_targets(&p).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("true_distance_m"), "{e}");
        let (_d, p) = write("target,distance\n");
        let e = read_targets(&p).unwrap_err().to_string();
        assert!(e.contains("missing column"), "{e}");
        // One distance, one shot: no redundancy.
        let (_d, p) = write(&format!("{h}T1,10,9.97\n"));
        let shots = read_targets(&p).unwrap();
        let e = calibrate(&p, &shots, false).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("targets.csv"),
            "{e}"
        );
        // A scale from one distance.
        let (_d, p) = write(&format!("{h}T1,10,9.97\nT1,10,9.98\nT1,10,9.96\n"));
        let shots = read_targets(&p).unwrap();
        let e = calibrate(&p, &shots, true).unwrap_err().to_string();
        assert!(e.contains("two or more distances"), "{e}");
        let c = calibrate(&p, &shots, false).unwrap();
        assert!((c.range_offset().value - 0.03).abs() < 1e-12);
        assert_eq!(c.warnings.len(), 1);
    }
}
