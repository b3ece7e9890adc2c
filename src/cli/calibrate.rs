//! `rigor calibrate range|scanner`: lab calibration of the range offset and of the scan-angle
//! offset and scale, with σ, a residual plot, and optionally a sensor file with the new values.

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::calibrate::{LabLimits, range, scanner};
use crate::sensor::Sensor;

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

fn default_plot(input: &Path) -> PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "calibration".into());
    input.with_file_name(format!("{stem}_residuals.png"))
}

fn finish(
    c: &Common,
    input: &Path,
    json: serde_json::Value,
    table: String,
    warnings: &[String],
    plot: &dyn Fn(&Path) -> crate::Result<()>,
    apply: &dyn Fn(&mut Sensor) -> crate::Result<()>,
) -> Result<()> {
    // Before anything is written: the lab file is never overwritten, the plot is not the
    // sensor file; `--write` may be the `--sensor` file (an update in place, atomic).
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
        Some(p) => Some((p, Sensor::load(p)?)),
        None => None,
    };
    if let (Some(out), Some((_, s))) = (&c.write, &sensor) {
        let mut s = s.clone();
        apply(&mut s)?;
        s.save(out)?;
    }
    plot(&plot_path)?;
    if c.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json)
                .map_err(|e| crate::Error::Internal(e.to_string()))?
        );
    } else {
        print!("{table}");
        if let Some(out) = &c.write {
            println!("wrote {}", out.display());
        }
        println!("wrote {}", plot_path.display());
    }
    for w in warnings {
        eprintln!("warning: {w}");
    }
    Ok(())
}

/// The lab limits from the flags, each a positive number.
fn lab_limits(max_range_error_m: f64, max_angle_error_deg: f64) -> crate::Result<LabLimits> {
    for (flag, v) in [
        ("--max-range-error", max_range_error_m),
        ("--max-angle-error", max_angle_error_deg),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(crate::Error::Usage(format!(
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

pub fn run(a: Args) -> Result<()> {
    match a.what {
        What::Range(r) => {
            let limits = lab_limits(r.max_range_error, LabLimits::default().max_angle_error_deg)?;
            let shots = range::read_targets_within(&r.targets, &limits)?;
            let cal = range::calibrate(&r.targets, &shots, r.scale)?;
            let table = format!(
                "range calibration from {} ({} shots at {} targets)\n{}",
                r.targets.display(),
                cal.shots.len(),
                cal.to_json()["targets"],
                cal.fit.table("m")
            );
            finish(
                &r.common,
                &r.targets,
                cal.to_json(),
                table,
                &cal.warnings,
                &|p| cal.plot(p),
                &|s| cal.apply(s),
            )
        }
        What::Scanner(s) => {
            let k = match (&s.common.sensor, s.angle_factor) {
                (_, Some(k)) => k,
                (Some(p), None) => Sensor::load(p)?.angle_factor,
                (None, None) => {
                    return Err(crate::Error::Usage(
                        "give --sensor FILE (its angle_factor k) or --angle-factor K".into(),
                    )
                    .into());
                }
            };
            let readings = scanner::read_angles(&s.angles)?;
            let limits = lab_limits(LabLimits::default().max_range_error_m, s.max_angle_error)?;
            let cal = scanner::calibrate_within(&s.angles, &readings, k, &limits)?;
            let table = format!(
                "scan-angle calibration from {} ({} readings, k = {k})\n{}",
                s.angles.display(),
                cal.readings.len(),
                cal.fit.table("° (recorded)")
            );
            finish(
                &s.common,
                &s.angles,
                cal.to_json(),
                table,
                &cal.warnings,
                &|p| cal.plot(p),
                &|sn| cal.apply(sn),
            )
        }
    }
}
