//! Georeferencing (`rigor georef`): one strip from its files, with the checks of its inputs
//! and outputs; or every strip of a block in one call (`--project`): the raw strips several
//! at a time ([`crate::georef::block`]), then the delivered strips given σ.

use std::path::{Path, PathBuf};

use super::Reporter;
use crate::georef::block::{self, BlockJob, BlockProgress};
use crate::georef::{GeorefJob, GeorefReport};
use crate::gpu::DeviceChoice;
use crate::project::Project;
use crate::{Error, Result};

/// A point cloud output must be named `.las` or `.laz` (the extension picks the compression).
pub fn check_point_cloud_name(path: &Path) -> Result<()> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    if matches!(ext.as_deref(), Some("las" | "laz")) {
        Ok(())
    } else {
        Err(Error::Usage(format!(
            "-o {}: the point cloud's file name must end in .las or .laz",
            path.display()
        )))
    }
}

/// Georeferences one strip (`rigor georef`): its outputs checked against its inputs first,
/// the PROJ operation and any missing grid reported, progress as task "georef".
pub fn georef_strip(job: &GeorefJob, reporter: &dyn Reporter) -> Result<GeorefReport> {
    check_point_cloud_name(&job.output)?;
    let mut inputs = vec![("--observations", job.observations.as_path())];
    for (option, path) in [
        ("--trajectory", &job.trajectory),
        ("--accuracy", &job.accuracy),
        ("--sensor", &job.sensor),
    ] {
        if let Some(p) = path {
            inputs.push((option, p.as_path()));
        }
    }
    let mut outputs = vec![("-o", job.output.as_path())];
    if let Some(map) = &job.precision_map {
        crate::io::paths::check_extension("--precision-map", map, "a PNG picture", &["png"])?;
        outputs.push(("--precision-map", map.as_path()));
    }
    crate::io::paths::check_distinct(&inputs, &outputs)?;
    if let Ok(frame) = crate::georef::output::OutputFrame::new(job.crs.clone().resolve(0.0, 0.0))
        && let Some((op, accuracy, missing)) = frame.operation()
    {
        reporter.message(&format!(
            "PROJ: {op}{}",
            accuracy.map_or(String::new(), |a| format!(" (accuracy {a} m)"))
        ));
        if !missing.is_empty() {
            reporter.warning(&format!(
                "more accurate transformations need the grid(s) {}, which are not installed; with them PROJ would likely choose another one (and other coordinates)",
                missing.join(", ")
            ));
        }
    }
    super::with_progress(reporter, "georef", "pulses", |progress| {
        crate::georef::run(job, progress)
    })
}

/// One strip of a project written by [`georef_project_strip`].
#[derive(Debug)]
pub struct ProjectStrip {
    pub output: PathBuf,
    /// The georeferencing report of a raw strip (a delivered strip has none).
    pub report: Option<GeorefReport>,
}

/// The project's strip `index` into `<dir>/<name>.<extension>` with σ: raw observations
/// georeferenced (progress as task `georef <name>`), a delivered strip given its σ (always
/// `.laz`). Refuses, before any work, an output that is one of the project's inputs.
pub fn georef_project_strip(
    project: &Project,
    index: usize,
    dir: &Path,
    extension: &str,
    device: DeviceChoice,
    reporter: &dyn Reporter,
) -> Result<ProjectStrip> {
    let s = project.strips.get(index).ok_or_else(|| {
        Error::Usage(format!(
            "strip {index}: {} has {} strips (0 to {})",
            project.path.display(),
            project.strips.len(),
            project.strips.len().saturating_sub(1)
        ))
    })?;
    let ext = if s.delivered().is_some() {
        "laz"
    } else {
        extension
    };
    let output = dir.join(format!("{}.{ext}", s.name));
    crate::io::paths::check_project(
        project,
        &[],
        &[(format!("strip {}'s point cloud", s.name), output)],
    )?;
    crate::io::journal::create_dir_all(dir)?;
    if s.delivered().is_some() {
        let output = super::planes::delivered_with_sigma(project, s, dir, reporter)?;
        return Ok(ProjectStrip {
            output,
            report: None,
        });
    }
    let job = block::strip_job(project, index, dir, extension, device)?;
    let report = super::with_progress(reporter, &format!("georef {}", s.name), "pulses", |p| {
        crate::georef::run(&job, p)
    })?;
    reporter.message(&format!("georeferenced {}", job.output.display()));
    Ok(ProjectStrip {
        output: job.output,
        report: Some(report),
    })
}

/// How to georeference a block.
#[derive(Debug, Clone, Default)]
pub struct BlockParams {
    /// Where the strips' point clouds go (default: the project's output folder).
    pub dir: Option<PathBuf>,
    /// `.las` instead of `.laz` (delivered strips keep `.laz`).
    pub las: bool,
    /// Strips in flight at once (default 2, or half the cores when more).
    pub jobs: Option<usize>,
    pub device: Option<DeviceChoice>,
}

/// What [`georef_block`] did.
#[derive(Debug)]
pub struct BlockOutcome {
    /// Each raw strip's job and report, in block order.
    pub reports: Vec<(GeorefJob, GeorefReport)>,
    /// The delivered strips' point clouds with σ.
    pub delivered: Vec<PathBuf>,
    pub dir: PathBuf,
    /// Strips that were in flight at once.
    pub concurrent: usize,
    pub seconds: f64,
}

/// Georeferences every strip of the project; `progress` follows the raw strips.
pub fn georef_block(
    project: &Project,
    p: &BlockParams,
    progress: &(dyn Fn(&BlockProgress) + Sync),
    reporter: &dyn Reporter,
) -> Result<BlockOutcome> {
    let start = std::time::Instant::now();
    let dir = p
        .dir
        .as_deref()
        .map_or_else(|| project.output_dir.clone(), Path::to_path_buf);
    if dir.is_file() || dir.extension().is_some_and(|e| e == "las" || e == "laz") {
        return Err(Error::Usage(format!(
            "-o {}: with --project, -o is the folder for the strips' point clouds",
            dir.display()
        )));
    }
    if p.jobs == Some(0) {
        return Err(Error::Usage("--jobs 0: expected at least 1".into()));
    }
    let extension = if p.las { "las" } else { "laz" };
    let outputs: Vec<(String, PathBuf)> = project
        .strips
        .iter()
        .map(|s| {
            let ext = if s.delivered().is_some() {
                "laz"
            } else {
                extension
            };
            (
                format!("strip {}'s point cloud", s.name),
                dir.join(format!("{}.{ext}", s.name)),
            )
        })
        .collect();
    crate::io::paths::check_project(project, &[], &outputs)?;
    crate::io::journal::create_dir_all(&dir)?;
    let raw: Vec<usize> = (0..project.strips.len())
        .filter(|&i| project.strips[i].delivered().is_none())
        .collect();
    let cores = rayon::current_num_threads();
    let job = BlockJob {
        output_dir: dir.clone(),
        extension: extension.into(),
        device: DeviceChoice::resolve(p.device)?,
        concurrent: p.jobs.unwrap_or(if cores >= 4 { cores / 2 } else { 2 }),
    };
    let reports = block::run(project, &raw, &job, progress)?;
    let mut delivered = Vec::new();
    for s in project.strips.iter().filter(|s| s.delivered().is_some()) {
        delivered.push(super::planes::delivered_with_sigma(
            project, s, &dir, reporter,
        )?);
    }
    Ok(BlockOutcome {
        reports,
        delivered,
        dir,
        concurrent: job.concurrent.min(raw.len().max(1)),
        seconds: start.elapsed().as_secs_f64(),
    })
}
