//! `rigor calibrate range|scanner`: lab calibration of the range offset and of the scan-angle
//! offset and scale, with σ, a residual plot, and optionally a sensor file with the new values.

use std::path::PathBuf;

use anyhow::Result;

use crate::calibrate::LabLimits;
use crate::stage::calibrate::{CalibrationOutputs, calibrate_range, calibrate_scanner};

/// Lab calibration: range offset from baseline targets, scan-angle offset and scale from known angles.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  rigor calibrate range --targets lab/range_targets.csv --sensor sensor.toml --write sensor.cal.toml\n  rigor calibrate scanner --angles lab/scanner_angles.csv --sensor sensor.toml --write sensor.cal.toml\n\n`rigor simulate` writes both files (from its true sensor) into lab/."
)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    Range(RangeArgs),
    Scanner(ScannerArgs),
}

/// Range offset Δr (r = r_obs + Δr) from targets at known distances.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor calibrate range --targets lab/range_targets.csv --sensor sensor.toml --write sensor.cal.toml\n\nCSV columns: target_id,true_distance_m,measured_range_m (any order; a target may be shot repeatedly)."
)]
struct RangeArgs {
    /// Targets CSV: target_id,true_distance_m,measured_range_m.
    #[arg(long, value_name = "FILE")]
    targets: PathBuf,
    /// Also estimate a range scale (a diagnosis: the sensor model has none, so --write is refused).
    #[arg(long)]
    scale: bool,
    /// Largest |measured − true| range (m) a reading may have before it is refused as a unit
    /// error (millimetres for metres) rather than a calibration.
    #[arg(long, value_name = "M", default_value_t = LabLimits::default().max_range_error_m)]
    max_range_error: f64,
    #[command(flatten)]
    common: Common,
}

/// Scan-angle offset ΔΘ and scale Δs (θ = k·((1 + Δs)·Θ_obs + ΔΘ)) from known beam angles.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor calibrate scanner --angles lab/scanner_angles.csv --sensor sensor.toml --write sensor.cal.toml\n  rigor calibrate scanner --angles angles.csv --angle-factor 2\n\nCSV columns: true_angle_deg (the true beam deflection θ), measured_angle_deg (the recorded encoder angle Θ_obs)."
)]
struct ScannerArgs {
    /// Angles CSV: true_angle_deg,measured_angle_deg.
    #[arg(long, value_name = "FILE")]
    angles: PathBuf,
    /// The angle factor k, when no --sensor gives it.
    #[arg(long, value_name = "K", conflicts_with = "sensor")]
    angle_factor: Option<f64>,
    /// Largest |k · recorded − true| angle (°) a reading may have before it is refused as a
    /// unit error (radians for degrees) rather than a calibration.
    #[arg(long, value_name = "DEG", default_value_t = LabLimits::default().max_angle_error_deg)]
    max_angle_error: f64,
    #[command(flatten)]
    common: Common,
}

#[derive(clap::Args)]
struct Common {
    /// The sensor file to start from (required for --write; gives k for the scanner).
    #[arg(long, value_name = "FILE")]
    sensor: Option<PathBuf>,
    /// Write the sensor file with the calibrated values and their σ here (atomic).
    #[arg(long, value_name = "FILE", requires = "sensor")]
    write: Option<PathBuf>,
    /// The residual plot (default: <input stem>_residuals.png beside the input).
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// Print the result as JSON instead of the table.
    #[arg(long)]
    json: bool,
}

impl Common {
    fn outputs(&self) -> CalibrationOutputs {
        CalibrationOutputs {
            sensor: self.sensor.clone(),
            write: self.write.clone(),
            plot: self.plot.clone(),
        }
    }
}

pub fn run(a: Args) -> Result<()> {
    let (c, json) = match &a.what {
        What::Range(r) => (
            calibrate_range(&r.targets, r.scale, r.max_range_error, &r.common.outputs())?,
            r.common.json,
        ),
        What::Scanner(s) => (
            calibrate_scanner(
                &s.angles,
                s.angle_factor,
                s.max_angle_error,
                &s.common.outputs(),
            )?,
            s.common.json,
        ),
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&c.json)?);
    } else {
        print!("{}", c.table);
        if let Some(out) = &c.sensor_written {
            println!("wrote {}", out.display());
        }
        println!("wrote {}", c.plot.display());
    }
    for w in &c.warnings {
        eprintln!("warning: {w}");
    }
    Ok(())
}
