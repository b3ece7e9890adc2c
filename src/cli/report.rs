//! `rigor report`: one self-contained HTML page with the block's inputs, planes, adjustment,
//! verification and every picture.

use std::path::PathBuf;

use anyhow::Result;

use crate::project::Project;
use crate::report::html::render_report;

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
    let out = a
        .output
        .unwrap_or_else(|| project.output_dir.join("report.html"));
    crate::io::paths::check_extension("-o", &out, "an HTML page", &["html", "htm"])?;
    let inputs = crate::io::paths::project_inputs(&project);
    let inputs: Vec<(&str, &std::path::Path)> = inputs
        .iter()
        .map(|(n, p)| (n.as_str(), p.as_path()))
        .collect();
    crate::io::paths::check_distinct(&inputs, &[("-o", &out)])?;
    let html = render_report(&project, &project.output_dir)?;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        crate::io::journal::create_dir_all(parent)?;
    }
    crate::io::atomic::write_atomic(&out, html.as_bytes())?;
    println!("wrote {}", out.display());
    Ok(())
}
