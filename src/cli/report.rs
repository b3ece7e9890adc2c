//! `rigor report`: one self-contained HTML page with the block's inputs, planes, adjustment,
//! verification and every picture.

use std::path::PathBuf;

use anyhow::Result;

use crate::project::Project;
use crate::stage::report::write_report;

/// Gather a block's results into one self-contained HTML report.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor report --project sim/project.toml            # writes <output dir>/report.html\n  rigor report --project sim/project.toml -o r.html\n\nView it with any browser; headless: chromium --headless --no-sandbox --screenshot=shot.png --window-size=1200,3000 file://$PWD/r.html"
)]
pub struct Args {
    /// The project file (FORMATS.md \"Project file\").
    #[arg(long, value_name = "FILE")]
    project: PathBuf,
    /// Where to write the report (default: <output dir>/report.html).
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let project = Project::load(&a.project)?;
    let out = write_report(&project, a.output.as_deref())?;
    println!("wrote {}", out.display());
    Ok(())
}
