//! `rigor planes`: extract planar patches per strip, link them across strips into tie planes,
//! write planes.json and print the diversity report.

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::crs::Crs;
use crate::georef::{GeorefJob, run as georef_run};
use crate::gpu::DeviceChoice;
use crate::io::atomic::write_atomic;
use crate::planes::{
    ExtractConfig, MatchConfig, StripPoints, extract_block, match_block, origin_of,
    read_control_planes, read_strip,
};
use crate::project::Project;

/// Find planes in every strip of a block and link them into tie planes for the adjustment.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor simulate --preset demo -o sim && rigor planes --project sim/project.toml\n\nStrips without <output dir>/<name>.laz (or .las) are georeferenced first (with uncertainty)."
)]
pub struct Args {
    /// The project file (FORMATS.md \"Project file\").
    #[arg(long, value_name = "FILE")]
    pub(super) project: PathBuf,
    /// Where to write the tie planes (default: <output dir>/planes.json).
    #[arg(short, long, value_name = "FILE")]
    pub(super) output: Option<PathBuf>,
    /// Take <DIR>/<strip>.laz or .las instead of the project's output folder.
    #[arg(long, value_name = "DIR")]
    pub(super) las: Option<PathBuf>,
    /// Where strips that need georeferencing are computed: auto, cpu or gpu (default: env
    /// RIGOR_DEVICE, else cpu).
    #[arg(long, value_name = "auto|cpu|gpu")]
    pub(super) device: Option<DeviceChoice>,
    /// Cell edge in metres (default: from the point density, ~12 points per cell).
    #[arg(long, value_name = "M")]
    pub(super) cell: Option<f64>,
}

fn existing(dir: &Path, name: &str) -> Option<PathBuf> {
    ["laz", "las"]
        .iter()
        .map(|e| dir.join(format!("{name}.{e}")))
        .find(|p| p.is_file())
}

pub fn run(a: Args) -> Result<()> {
    let start = std::time::Instant::now();
    let project = Project::load(&a.project)?;
    if matches!(project.crs, Crs::Ecef) {
        return Err(crate::Error::file(
            &project.path,
            "field 'crs': plane extraction grids the ground and needs a map CRS (utm), not ecef",
        )
        .into());
    }
    if let Some(c) = a.cell
        && !(0.2..=50.0).contains(&c)
    {
        return Err(crate::Error::Usage(format!("--cell {c}: expected 0.2 to 50 m")).into());
    }
    let dir = a.las.clone().unwrap_or_else(|| project.output_dir.clone());
    let mut files = Vec::new();
    for (i, s) in project.strips.iter().enumerate() {
        if let Some(p) = existing(&dir, &s.name) {
            files.push(p);
            continue;
        }
        if a.las.is_some() {
            return Err(crate::Error::Usage(format!(
                "--las {}: no {}.laz or {}.las there",
                dir.display(),
                s.name,
                s.name
            ))
            .into());
        }
        std::fs::create_dir_all(&dir).map_err(|e| crate::Error::io(&dir, e))?;
        let job = GeorefJob {
            trajectory: s.trajectory.clone(),
            accuracy: s.accuracy.clone(),
            observations: s.observations.clone(),
            sensor: project.sensor.clone(),
            crs: project.crs,
            output: dir.join(format!("{}.laz", s.name)),
            strip_id: (i + 1) as u16,
            uncertainty: true,
            precision_map: None,
            device: DeviceChoice::resolve(a.device)?,
            adjustment: None,
        };
        let bar = super::progress::bar(&format!("georef {}", s.name), "pulses");
        georef_run(&job, &|done, total| {
            bar.set_length(total);
            bar.set_position(done);
        })?;
        bar.finish_and_clear();
        println!("georeferenced {}", job.output.display());
        files.push(job.output);
    }
    let origin = origin_of(&files[0])?;
    let strips: Vec<StripPoints> = project
        .strips
        .iter()
        .zip(&files)
        .map(|(s, f)| read_strip(&s.name, f, origin))
        .collect::<crate::Result<_>>()?;
    let mut cfg = ExtractConfig::default();
    if let Some(c) = a.cell {
        cfg.cell_m = c;
    }
    let t = std::time::Instant::now();
    let (patches, cfg) = extract_block(&strips, &cfg, a.cell.is_none())?;
    let points: usize = strips.iter().map(|s| s.xyz.len()).sum();
    let secs = t.elapsed().as_secs_f64();
    println!(
        "extracted {} patches from {} points in {:.2} s ({:.1} M points/s, cell {:.2} m)",
        patches.iter().map(Vec::len).sum::<usize>(),
        points,
        secs,
        points as f64 / secs.max(1e-9) / 1e6,
        cfg.cell_m
    );
    let controls = match &project.adjust.control_planes {
        Some(p) => read_control_planes(p)?,
        None => Vec::new(),
    };
    let block = match_block(&strips, &patches, origin, controls, &MatchConfig::default());
    let out = a
        .output
        .unwrap_or_else(|| project.output_dir.join("planes.json"));
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| crate::Error::io(parent, e))?;
    }
    let doc = block.to_json(&strips, &project.crs.to_string());
    write_atomic(
        &out,
        serde_json::to_string(&doc)
            .map_err(|e| crate::Error::Internal(e.to_string()))?
            .as_bytes(),
    )?;
    print!("{}", block.report());
    println!(
        "wrote {} ({:.1} s)",
        out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
