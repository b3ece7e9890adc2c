//! Every strip of a block georeferenced in one call (`rigor georef --project`): the raw
//! strips several at a time ([`crate::georef::block`]), then the delivered strips given σ.

use std::path::{Path, PathBuf};

use super::Reporter;
use crate::georef::block::{self, BlockJob, BlockProgress};
use crate::georef::{GeorefJob, GeorefReport};
use crate::gpu::DeviceChoice;
use crate::project::Project;
use crate::{Error, Result};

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
