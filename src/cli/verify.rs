//! `rigor verify`: accuracy verification of a block (ADJUSTMENT.md §7), before and after the
//! adjustment.

use std::path::PathBuf;

use anyhow::Result;

use crate::project::Project;
use crate::stage::verify::verify_block;
use crate::verify::VerifyOptions;

/// Check a block's accuracy: tie-plane residuals, ΔH at control points, strip differences.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor simulate --preset demo -o sim && rigor planes --project sim/project.toml\n  rigor verify --project sim/project.toml\n\nReads <output dir>/<strip>.laz (before) and, when present, <output dir>/adjusted/<strip>.laz (after),\n<output dir>/planes.json and the control points; writes <output dir>/verification.json,\ndiff_<A>_<B>_before.png / _after.png, verify_residuals.png and verify_dh.png."
)]
pub struct Args {
    /// The project file (FORMATS.md \"Project file\").
    #[arg(long, value_name = "FILE")]
    project: PathBuf,
    /// Control points CSV `id,x,y,z,sigma_z` (default: the project's [adjust] control_points).
    #[arg(long, value_name = "FILE")]
    control_points: Option<PathBuf>,
    /// Cell edge of the difference rasters in metres (default: from the point density).
    #[arg(long, value_name = "M")]
    cell: Option<f64>,
    /// Laser points within this distance of a control point form its TIN (m).
    #[arg(long, value_name = "M", default_value_t = 3.0)]
    radius: f64,
    /// Print verification.json on stdout instead of the tables.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<()> {
    if let Some(c) = a.cell
        && !(0.2..=50.0).contains(&c)
    {
        return Err(crate::Error::Usage(format!("--cell {c}: expected 0.2 to 50 m")).into());
    }
    if !(0.5..=50.0).contains(&a.radius) {
        return Err(
            crate::Error::Usage(format!("--radius {}: expected 0.5 to 50 m", a.radius)).into(),
        );
    }
    let project = Project::load(&a.project)?;
    let mut opts = VerifyOptions {
        control_points: a.control_points,
        cell_m: a.cell,
        ..Default::default()
    };
    opts.control.radius_m = a.radius;
    opts.control.max_edge_m = a.radius;
    let quiet = a.json;
    let v = verify_block(&project, &opts, &Lines { quiet })?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&v.to_json(&project))
                .map_err(|e| crate::Error::Internal(e.to_string()))?
        );
    } else {
        print!("{}", v.summary());
        for f in &v.written {
            println!("wrote {}", f.display());
        }
    }
    Ok(())
}

/// Verification's progress lines on stderr (none with --json).
struct Lines {
    quiet: bool,
}

impl crate::stage::Reporter for Lines {
    fn message(&self, text: &str) {
        if !self.quiet {
            eprintln!("{text}");
        }
    }
}
