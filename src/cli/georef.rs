//! `rigor georef`: one strip from raw observations to LAS/LAZ, or every strip of a project.

use std::path::{Path, PathBuf};

use crate::crs::Crs;
use crate::georef::{GeorefJob, GeorefReport};
use crate::gpu::DeviceChoice;
use crate::project::Project;
use crate::stage::georef::{BlockParams, georef_block, georef_strip};
use anyhow::Result;

/// Georeference one strip: trajectory + raw observations + sensor → LAS/LAZ 1.4.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor georef --trajectory L01.out --accuracy L01.smrmsg \\\n    --observations L01.obs --sensor sensor.toml --crs utm -o L01.laz\n  rigor georef ... --device gpu -o L01.laz\n  rigor georef --observations L01.csd --crs utm -o L01.laz   (Optech CSD: its own trajectory and boresight)\n  rigor georef --project block/project.toml   (every strip, into the project's output folder)"
)]
pub struct Args {
    /// Georeference every strip of this project file (its sensor, CRS and strips) into its
    /// output folder, or into -o DIR, as <strip>.laz with σ; instead of the one-strip options.
    #[arg(long, value_name = "FILE", conflicts_with_all = [
        "trajectory", "accuracy", "observations", "sensor", "crs", "scale", "strip_id",
        "no_uncertainty", "precision_map",
    ])]
    project: Option<PathBuf>,
    /// With --project: write .las instead of .laz (delivered strips keep .laz).
    #[arg(long, requires = "project")]
    las: bool,
    /// With --project: strips in flight at once (default 2, or half the cores when more).
    #[arg(long, value_name = "N", requires = "project")]
    jobs: Option<usize>,
    /// Trajectory: SBET (*.out, binary) or CSV (*.csv). Required, except with an Optech CSD.
    #[arg(long, value_name = "FILE")]
    trajectory: Option<PathBuf>,
    /// Trajectory accuracy (smrmsg); per-epoch σ for the uncertainty.
    #[arg(long, value_name = "FILE")]
    accuracy: Option<PathBuf>,
    /// Raw laser observations: rigor binary, CSV, or Optech CSD (*.csd).
    #[arg(long, value_name = "FILE", required_unless_present = "project")]
    observations: Option<PathBuf>,
    /// Sensor file (TOML). Required, except with an Optech CSD, where it is optional and may
    /// hold only [stochastic] (the calibration is the CSD header's).
    #[arg(long, value_name = "FILE")]
    sensor: Option<PathBuf>,
    /// Output CRS: ecef (EPSG:4978), geographic (EPSG:4979: longitude, latitude, ellipsoidal
    /// height), utm (zone from the data), utm:32N, EPSG:32632; or through PROJ any other EPSG
    /// code (EPSG:2154, EPSG:28992, EPSG:2263 in US feet), a compound EPSG:<h>+<v> with a geoid
    /// height (EPSG:32632+5773), WKT or a PROJ string.
    #[arg(long)]
    crs: Option<String>,
    /// LAS coordinate scale in the CRS's units: one value for x, y and z, or x,y,z. Default
    /// 0.001 (1 mm); for geographic output 1e-9° in longitude and latitude (≈ 0.1 mm) and
    /// 0.0001 m in height, which one value replaces for longitude and latitude only.
    #[arg(long, value_name = "S[,S,S]")]
    scale: Option<String>,
    /// Strip number, written as each point's point source ID.
    #[arg(long)]
    strip_id: Option<u16>,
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
    /// Output point cloud: .las, or .laz for compressed; with --project, the folder for the
    /// strips (default: the project's output folder).
    #[arg(short, long, value_name = "FILE", required_unless_present = "project")]
    output: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    if let Some(project) = &a.project {
        return run_block(project, a.output.as_deref(), a.las, a.jobs, a.device);
    }
    let (Some(observations), Some(output)) = (a.observations, a.output) else {
        unreachable!("clap requires --observations and -o without --project");
    };
    let crs: Crs = a.crs.as_deref().unwrap_or("utm").parse()?;
    let scale = a
        .scale
        .as_deref()
        .map(|s| parse_scale(s, crs.is_geographic()))
        .transpose()?;
    let job = GeorefJob {
        trajectory: a.trajectory,
        accuracy: a.accuracy,
        observations,
        sensor: a.sensor,
        crs,
        output,
        strip_id: a.strip_id.unwrap_or(1),
        uncertainty: !a.no_uncertainty,
        precision_map: a.precision_map,
        device: DeviceChoice::resolve(a.device)?,
        adjustment: None,
        scale,
    };
    let report = georef_strip(&job, &super::progress::Terminal::default())?;
    print_report(&job, &report);
    Ok(())
}

/// The warnings and the summary line of one strip's run.
fn print_report(job: &GeorefJob, report: &GeorefReport) {
    if report.outside_trajectory > 0 {
        eprintln!(
            "warning: {} of {} pulses lie outside the trajectory's time span and were skipped (first: record {} of {})",
            report.outside_trajectory,
            report.pulses,
            report.first_outside_record.unwrap_or(0),
            job.observations.display()
        );
    }
    if report.in_trajectory_gaps > 0 {
        eprintln!(
            "warning: {} of {} pulses of {} fall in gaps of the trajectory and were dropped, not interpolated ([limits] skip_trajectory_gaps)",
            report.in_trajectory_gaps,
            report.pulses,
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
}

/// `rigor georef --project P [-o DIR]`: every strip of the block, several at a time.
fn run_block(
    path: &Path,
    dir: Option<&Path>,
    las: bool,
    jobs: Option<usize>,
    device: Option<DeviceChoice>,
) -> Result<()> {
    let project = Project::load(path)?;
    let params = BlockParams {
        dir: dir.map(Path::to_path_buf),
        las,
        jobs,
        device,
    };
    let pb = super::progress::bar("georef", "pulses");
    let outcome = georef_block(
        &project,
        &params,
        &|p| {
            pb.set_message(format!(
                "block {}/{} strips ({})",
                p.strips_done,
                p.strips,
                p.running.join(", ")
            ));
            pb.set_length(p.pulses_total);
            pb.set_position(p.pulses_done);
        },
        &super::progress::Terminal::default(),
    );
    pb.finish_and_clear();
    let o = outcome?;
    for (job, report) in &o.reports {
        print_report(job, report);
    }
    let pulses: u64 = o.reports.iter().map(|(_, r)| r.pulses).sum();
    let points: u64 = o.reports.iter().map(|(_, r)| r.points_written).sum();
    println!(
        "block {}: {} strips, {points} points in {} ({:.1} s, {:.2} M pulses/s, {} at a time)",
        project.path.display(),
        project.strips.len(),
        o.dir.display(),
        o.seconds,
        pulses as f64 / o.seconds.max(1e-9) / 1e6,
        o.concurrent
    );
    Ok(())
}

/// `--scale`: one positive number (all axes; longitude and latitude only for geographic
/// output, whose height keeps 0.1 mm) or three separated by commas.
fn parse_scale(s: &str, geographic: bool) -> crate::Result<[f64; 3]> {
    let bad = || {
        crate::Error::Usage(format!(
            "--scale {s}: expected one positive number or three separated by commas (x,y,z in \
             the CRS's units, e.g. 0.001 or 1e-9,1e-9,1e-4)"
        ))
    };
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>().map_err(|_| bad()))
        .collect::<crate::Result<_>>()?;
    if v.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
        return Err(bad());
    }
    match v[..] {
        [x] if geographic => Ok([x, x, 1e-4]),
        [x] => Ok([x; 3]),
        [x, y, z] => Ok([x, y, z]),
        _ => Err(bad()),
    }
}
