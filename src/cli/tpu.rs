//! `rigor tpu`: σ for a delivered LAS/LAZ strip from the trajectory and calibration it was made
//! with.

use std::path::PathBuf;

use crate::crs::Crs;
use crate::delivered::{TpuJob, tpu};
use anyhow::Result;

/// Total propagated uncertainty of a delivered strip: every point back to its observations
/// (MODEL.md §8), its covariance propagated, σ and THU/TVU added as extra bytes.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor tpu --points L01.laz --trajectory L01.out --accuracy L01.smrmsg \\\n    --sensor sensor.toml -o L01_tpu.laz\n\nThe output keeps every point, field and VLR of the input (LAS 1.4, point format 6–10) and adds sigma_x, sigma_y, sigma_z, total_thu and total_tvu (float32, metres, in the input's CRS), replacing fields of those names. LAS times in adjusted standard GPS time are matched to an SBET in week seconds without --gps-week."
)]
pub struct Args {
    /// The delivered strip: LAS/LAZ 1.2–1.4 with GPS time.
    #[arg(long, value_name = "FILE")]
    points: PathBuf,
    /// The trajectory the points were made with: SBET (binary) or CSV (*.csv).
    #[arg(long, value_name = "FILE")]
    trajectory: PathBuf,
    /// Trajectory accuracy (smrmsg): per-epoch σ.
    #[arg(long, value_name = "FILE")]
    accuracy: Option<PathBuf>,
    /// The sensor file (TOML) with the calibration the points were made with and the σ.
    #[arg(long, value_name = "FILE")]
    sensor: PathBuf,
    /// GPS week of whichever side counts week seconds; only needed when the times cannot tell
    /// it (a trajectory longer than half a week).
    #[arg(long, value_name = "N")]
    gps_week: Option<u32>,
    /// CRS of the points when the LAS file carries none (ecef, utm:32N, EPSG:32632, …).
    #[arg(long)]
    crs: Option<String>,
    /// Largest along-track angle |ψ| accepted, degrees (default max(5 σ_ψ, 0.05°) plus the
    /// coordinates' quantisation at the point's range).
    #[arg(long, value_name = "DEG")]
    max_along_track: Option<f64>,
    /// Also write the run's report (time bases, ψ statistics, ranges) as JSON.
    #[arg(long, value_name = "FILE")]
    report: Option<PathBuf>,
    /// Output point cloud: .las, or .laz for compressed.
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
}

pub fn run(a: Args) -> Result<()> {
    crate::stage::georef::check_point_cloud_name(&a.output)?;
    if let Some(d) = a.max_along_track
        && !(d.is_finite() && d > 0.0 && d < 90.0)
    {
        return Err(crate::Error::Usage(format!(
            "--max-along-track {d}: expected degrees between 0 and 90"
        ))
        .into());
    }
    let mut outputs = vec![("-o", a.output.as_path())];
    if let Some(r) = &a.report {
        outputs.push(("--report", r.as_path()));
    }
    let mut inputs = vec![
        ("--points", a.points.as_path()),
        ("--trajectory", a.trajectory.as_path()),
        ("--sensor", a.sensor.as_path()),
    ];
    if let Some(acc) = &a.accuracy {
        inputs.push(("--accuracy", acc.as_path()));
    }
    crate::io::paths::check_distinct(&inputs, &outputs)?;
    let crs = a.crs.as_deref().map(str::parse::<Crs>).transpose()?;
    if matches!(crs, Some(Crs::UtmAuto)) {
        return Err(crate::Error::Usage(
            "--crs utm: name the zone of the points (utm:32N, EPSG:32632)".into(),
        )
        .into());
    }
    let job = TpuJob {
        points: a.points,
        trajectory: a.trajectory,
        accuracy: a.accuracy,
        sensor: a.sensor,
        gps_week: a.gps_week,
        crs,
        max_along_track: a.max_along_track.map(f64::to_radians),
        output: a.output,
    };
    let report = super::progress::with_bar("tpu", "points", |progress| tpu::run(&job, progress))?;
    if report.outside_trajectory > 0 {
        eprintln!(
            "warning: {} of {} points lie outside the trajectory's time span: written with NaN σ (first: record {} of {})",
            report.outside_trajectory,
            report.points,
            report.first_outside_record.unwrap_or(0),
            job.points.display()
        );
    }
    if report.in_trajectory_gaps > 0 {
        eprintln!(
            "warning: {} of {} points fall in gaps of the trajectory: written with NaN σ, not interpolated ([limits] skip_trajectory_gaps)",
            report.in_trajectory_gaps, report.points
        );
    }
    let psi = &report.along_track;
    println!(
        "{}: {} points, {} ({}), σ from {} ({} → {}){}",
        job.output.display(),
        report.points,
        report.crs,
        report.strip_time_base,
        job.trajectory.display(),
        report.trajectory_time_base,
        if report.week_inferred {
            "week matched by overlap"
        } else {
            "week given or implied"
        },
        if report.replaced_fields.is_empty() {
            String::new()
        } else {
            format!("; replaced {}", report.replaced_fields.join(", "))
        }
    );
    println!(
        "along-track angle ψ: mean {:+.5}°, std {:.5}°, range {:+.5}° … {:+.5}° over {} scan lines{}",
        psi.mean_deg,
        psi.std_deg,
        psi.min_deg,
        psi.max_deg,
        psi.scan_lines,
        if psi.period > 1 {
            format!(
                "; repeats every {} lines ({:.0} % of the line-to-line variance): {}",
                psi.period,
                100.0 * psi.period_explains,
                psi.period_means_deg
                    .iter()
                    .map(|m| format!("{m:+.5}°"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        } else {
            String::new()
        }
    );
    if psi.mean_deg.abs() > 0.001 || psi.period > 1 {
        eprintln!(
            "note: a systematic along-track angle means the calibration given is not the one these points were made with, or the scanner deflects along track by design (a polygon's facets, a Palmer scanner)"
        );
    }
    println!(
        "recovered ranges {:.2} … {:.2} m; forward model vs input ≤ {:.1e} m ({:.1} s, {:.2} M points/s)",
        report.range_m[0],
        report.range_m[1],
        report.max_round_trip_m,
        report.seconds,
        report.points as f64 / report.seconds.max(1e-9) / 1e6
    );
    if let Some(path) = &a.report {
        let text = serde_json::to_string_pretty(&report)?;
        crate::io::atomic::write_atomic(path, text.as_bytes())?;
        println!("report: {}", path.display());
    }
    Ok(())
}
