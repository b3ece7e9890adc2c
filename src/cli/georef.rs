//! `rigor georef`: one strip from raw observations to LAS/LAZ.

use std::path::PathBuf;

use crate::crs::Crs;
use crate::georef::{GeorefJob, run as georef_run};
use crate::gpu::DeviceChoice;
use anyhow::Result;

/// Georeference one strip: trajectory + raw observations + sensor → LAS/LAZ 1.4.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor georef --trajectory L01.out --accuracy L01.smrmsg \\\n    --observations L01.obs --sensor sensor.toml --crs utm -o L01.laz\n  rigor georef ... --device gpu -o L01.laz\n  rigor georef --observations L01.csd --crs utm -o L01.laz   (Optech CSD: its own trajectory and boresight)"
)]
pub struct Args {
    /// Trajectory: SBET (*.out, binary) or CSV (*.csv). Required, except with an Optech CSD.
    #[arg(long, value_name = "FILE")]
    trajectory: Option<PathBuf>,
    /// Trajectory accuracy (smrmsg); per-epoch σ for the uncertainty.
    #[arg(long, value_name = "FILE")]
    accuracy: Option<PathBuf>,
    /// Raw laser observations: rigor binary, CSV, or Optech CSD (*.csd).
    #[arg(long, value_name = "FILE")]
    observations: PathBuf,
    /// Sensor file (TOML). Required, except with an Optech CSD, where it is optional and may
    /// hold only [stochastic] (the calibration is the CSD header's).
    #[arg(long, value_name = "FILE")]
    sensor: Option<PathBuf>,
    /// Output CRS: ecef, utm (zone from the data), utm:32N, EPSG:32632, EPSG:4978.
    #[arg(long, default_value = "utm")]
    crs: String,
    /// Strip number, written as each point's point source ID.
    #[arg(long, default_value_t = 1)]
    strip_id: u16,
    /// Skip the covariance propagation (no sigma_x … total_tvu extra bytes).
    #[arg(long)]
    no_uncertainty: bool,
    /// Draw mean THU and TVU per ground cell over the strip into this PNG.
    #[arg(long, value_name = "FILE")]
    precision_map: Option<PathBuf>,
    /// Where to compute: cpu (the f64 reference), gpu (any adapter, an error without one), or
    /// auto (a hardware GPU if present, else the CPU). Default: env RIGOR_DEVICE, else cpu.
    #[arg(long, value_name = "auto|cpu|gpu")]
    device: Option<DeviceChoice>,
    /// Output point cloud: .las, or .laz for compressed.
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
}

pub fn run(a: Args) -> Result<()> {
    let crs: Crs = a.crs.parse()?;
    super::check_point_cloud_name(&a.output)?;
    let job = GeorefJob {
        trajectory: a.trajectory,
        accuracy: a.accuracy,
        observations: a.observations,
        sensor: a.sensor,
        crs,
        output: a.output,
        strip_id: a.strip_id,
        uncertainty: !a.no_uncertainty,
        precision_map: a.precision_map,
        device: DeviceChoice::resolve(a.device)?,
        adjustment: None,
    };
    let bar = super::progress::bar("georef", "pulses");
    let report = georef_run(&job, &|done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })?;
    bar.finish_and_clear();
    if report.outside_trajectory > 0 {
        eprintln!(
            "warning: {} of {} pulses lie outside the trajectory's time span and were skipped (first: record {} of {})",
            report.outside_trajectory,
            report.pulses,
            report.first_outside_record.unwrap_or(0),
            job.observations.display()
        );
    }
    if let Some(map) = &job.precision_map {
        println!("precision map: {}", map.display());
    }
    println!(
        "{}: {} points in {} ({:.1} s, {:.2} M pulses/s)",
        job.output.display(),
        report.points_written,
        report.crs.name(),
        report.seconds,
        report.pulses as f64 / report.seconds.max(1e-9) / 1e6
    );
    Ok(())
}
