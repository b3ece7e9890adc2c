//! The block's HTML report (`rigor report`): every result and picture of the output folder on
//! one page.

use std::path::{Path, PathBuf};

use crate::Result;
use crate::project::Project;
use crate::report::html::render_report;

/// Writes the report to `output` (default: `<output dir>/report.html`); returns its path.
pub fn write_report(project: &Project, output: Option<&Path>) -> Result<PathBuf> {
    let out = output.map_or_else(|| project.output_dir.join("report.html"), Path::to_path_buf);
    crate::io::paths::check_extension("-o", &out, "an HTML page", &["html", "htm"])?;
    let inputs = crate::io::paths::project_inputs(project);
    let inputs: Vec<(&str, &Path)> = inputs
        .iter()
        .map(|(n, p)| (n.as_str(), p.as_path()))
        .collect();
    crate::io::paths::check_distinct(&inputs, &[("-o", &out)])?;
    let html = render_report(project, &project.output_dir)?;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        crate::io::journal::create_dir_all(parent)?;
    }
    crate::io::atomic::write_atomic(&out, html.as_bytes())?;
    Ok(out)
}
