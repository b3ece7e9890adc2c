//! Lab calibration (`rigor calibrate`): the range offset from baseline targets, the scan-angle
//! offset and scale from known angles, each with σ, a residual plot, and optionally a sensor
//! file with the calibrated values.

use std::path::{Path, PathBuf};

use crate::calibrate::{LabLimits, range, scanner};
use crate::sensor::Sensor;
use crate::{Error, Result};

/// Where a calibration's results go.
#[derive(Debug, Clone, Default)]
pub struct CalibrationOutputs {
    /// The sensor file to start from (required for `write`; gives k for the scanner).
    pub sensor: Option<PathBuf>,
    /// Write the sensor file with the calibrated values and their σ here (may be `sensor`
    /// itself: an update in place).
    pub write: Option<PathBuf>,
    /// The residual plot (default: `<input stem>_residuals.png` beside the input).
    pub plot: Option<PathBuf>,
}

/// What a calibration found and wrote.
#[derive(Debug, Clone)]
pub struct Calibrated {
    pub json: serde_json::Value,
    /// The result as the CLI's table.
    pub table: String,
    pub warnings: Vec<String>,
    /// The sensor file written, if any.
    pub sensor_written: Option<PathBuf>,
    pub plot: PathBuf,
}

fn default_plot(input: &Path) -> PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "calibration".into());
    input.with_file_name(format!("{stem}_residuals.png"))
}

/// The lab limits, each a positive number.
pub fn lab_limits(max_range_error_m: f64, max_angle_error_deg: f64) -> Result<LabLimits> {
    for (flag, v) in [
        ("--max-range-error", max_range_error_m),
        ("--max-angle-error", max_angle_error_deg),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::Usage(format!(
                "{flag} {v}: expected a positive number"
            )));
        }
    }
    Ok(LabLimits {
        max_range_error_m,
        max_angle_error_deg,
        ..LabLimits::default()
    })
}

/// What a calibration gives before anything is written.
struct Found {
    json: serde_json::Value,
    table: String,
    warnings: Vec<String>,
}

/// Checks the outputs, writes the sensor file (with `apply`) and the plot.
fn finish(
    c: &CalibrationOutputs,
    input: &Path,
    found: Found,
    plot: &dyn Fn(&Path) -> Result<()>,
    apply: &dyn Fn(&mut Sensor) -> Result<()>,
) -> Result<Calibrated> {
    // Before anything is written: the lab file is never overwritten, the plot is not the
    // sensor file; `write` may be the `sensor` file (an update in place, atomic).
    let plot_path = c.plot.clone().unwrap_or_else(|| default_plot(input));
    crate::io::paths::check_extension("--plot", &plot_path, "a PNG picture", &["png"])?;
    let mut outputs = vec![("--plot", plot_path.as_path())];
    if let Some(out) = &c.write {
        crate::io::paths::check_extension("--write", out, "a sensor file (TOML)", &["toml"])?;
        outputs.push(("--write", out.as_path()));
    }
    crate::io::paths::check_distinct(&[("the lab file", input)], &outputs)?;
    if let Some(sensor) = &c.sensor {
        crate::io::paths::check_distinct(&[("--sensor", sensor)], &[("--plot", &plot_path)])?;
    }
    let sensor = match &c.sensor {
        Some(p) => Some(Sensor::load(p)?),
        None => None,
    };
    let mut written = None;
    if let (Some(out), Some(s)) = (&c.write, &sensor) {
        let mut s = s.clone();
        apply(&mut s)?;
        s.save(out)?;
        written = Some(out.clone());
    }
    plot(&plot_path)?;
    Ok(Calibrated {
        json: found.json,
        table: found.table,
        warnings: found.warnings,
        sensor_written: written,
        plot: plot_path,
    })
}

/// The range offset Δr (and with `scale` a range scale, a diagnosis only) from `targets`.
pub fn calibrate_range(
    targets: &Path,
    scale: bool,
    max_range_error_m: f64,
    outputs: &CalibrationOutputs,
) -> Result<Calibrated> {
    let limits = lab_limits(max_range_error_m, LabLimits::default().max_angle_error_deg)?;
    let shots = range::read_targets_within(targets, &limits)?;
    let cal = range::calibrate(targets, &shots, scale)?;
    let table = format!(
        "range calibration from {} ({} shots at {} targets)\n{}",
        targets.display(),
        cal.shots.len(),
        cal.to_json()["targets"],
        cal.fit.table("m")
    );
    let found = Found {
        json: cal.to_json(),
        table,
        warnings: cal.warnings.clone(),
    };
    finish(outputs, targets, found, &|p| cal.plot(p), &|s| cal.apply(s))
}

/// The scan-angle offset ΔΘ and scale Δs from `angles` (k from `angle_factor`, else from the
/// outputs' sensor).
pub fn calibrate_scanner(
    angles: &Path,
    angle_factor: Option<f64>,
    max_angle_error_deg: f64,
    outputs: &CalibrationOutputs,
) -> Result<Calibrated> {
    let k = match (&outputs.sensor, angle_factor) {
        (_, Some(k)) => k,
        (Some(p), None) => Sensor::load(p)?.angle_factor,
        (None, None) => {
            return Err(Error::Usage(
                "give --sensor FILE (its angle_factor k) or --angle-factor K".into(),
            ));
        }
    };
    let readings = scanner::read_angles(angles)?;
    let limits = lab_limits(LabLimits::default().max_range_error_m, max_angle_error_deg)?;
    let cal = scanner::calibrate_within(angles, &readings, k, &limits)?;
    let table = format!(
        "scan-angle calibration from {} ({} readings, k = {k})\n{}",
        angles.display(),
        cal.readings.len(),
        cal.fit.table("° (recorded)")
    );
    let found = Found {
        json: cal.to_json(),
        table,
        warnings: cal.warnings.clone(),
    };
    finish(outputs, angles, found, &|p| cal.plot(p), &|s| cal.apply(s))
}
