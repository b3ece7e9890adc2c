//! `rigor planes`: extract planar patches per strip, link them across strips into tie planes,
//! write planes.json and print the diversity report.

use std::path::PathBuf;

use anyhow::Result;

use crate::gpu::DeviceChoice;
use crate::project::Project;
use crate::stage::planes::{PlanesParams, extract_planes};

/// Find planes in every strip of a block and link them into tie planes for the adjustment.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor simulate --preset demo -o sim && rigor planes --project sim/project.toml\n\nStrips without <output dir>/<name>.laz (or .las) are georeferenced first (with uncertainty); a delivered strip (points = \"L01.laz\") is written there as its points with σ, every record and field kept (what `rigor tpu` writes)."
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
    /// Where strips that need georeferencing and the per-cell moments of the extraction are
    /// computed: auto, cpu or gpu (default: env RIGOR_DEVICE, else cpu).
    #[arg(long, value_name = "auto|cpu|gpu")]
    pub(super) device: Option<DeviceChoice>,
    /// Also write every strip again as <DIR>/<strip>.laz (or .las, as read) with a `plane_id`
    /// extra dimension (i32: the tie plane's id in planes.json, -1 for none).
    #[arg(long, value_name = "DIR")]
    pub(super) write_las: Option<PathBuf>,
    /// Cell edge in metres (default: from the point density, ~12 points per cell).
    #[arg(long, value_name = "M")]
    pub(super) cell: Option<f64>,
}

pub fn run(a: Args) -> Result<()> {
    let project = Project::load(&a.project)?;
    let params = PlanesParams {
        output: a.output,
        las: a.las,
        device: a.device,
        write_las: a.write_las,
        cell: a.cell,
    };
    let o = extract_planes(&project, &params, &super::progress::Terminal::default())?;
    print!("{}", o.report);
    println!("wrote {} ({:.1} s)", o.planes_file.display(), o.seconds);
    Ok(())
}
