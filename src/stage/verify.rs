//! Accuracy verification of a block (`rigor verify`, ADJUSTMENT.md §7), before and after the
//! adjustment: the outputs checked against the inputs before any work.

use std::path::{Path, PathBuf};

use super::Reporter;
use crate::project::Project;
use crate::verify::{Verification, VerifyOptions, verify};
use crate::{Error, Result};

/// Before any work: no file verify writes is one it reads (the project's files, the control
/// points, the tie planes, the strips before and after).
pub fn check_outputs(project: &Project, control_points: Option<&Path>) -> Result<()> {
    use crate::io::paths::strip_clouds;
    let out = &project.output_dir;
    let mut inputs = vec![("the tie planes".to_string(), out.join("planes.json"))];
    if let Some(c) = control_points {
        inputs.push(("--control-points".to_string(), c.to_path_buf()));
    }
    inputs.extend(strip_clouds(project, out, "point cloud"));
    inputs.extend(strip_clouds(
        project,
        &out.join("adjusted"),
        "adjusted point cloud",
    ));
    // The difference rasters diff_<A>_<B>_<before|after>.png/.tif: by name, not one per pair.
    let all = crate::io::paths::project_inputs(project);
    if let Some((what, p)) = all.iter().chain(&inputs).find(|(_, p)| {
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
        p.parent() == Some(out.as_path())
            && name.is_some_and(|n| {
                n.starts_with("diff_")
                    && [".png", ".tif"].iter().any(|e| n.ends_with(e))
                    && ["_before.", "_after."].iter().any(|s| n.contains(s))
            })
    }) {
        return Err(Error::Usage(format!(
            "{what} {} is named like a difference raster verify writes: rigor never overwrites an input; rename it",
            p.display()
        )));
    }
    let outputs: Vec<(String, PathBuf)> =
        ["verification.json", "verify_residuals.png", "verify_dh.png"]
            .iter()
            .map(|f| (format!("verify's {f}"), out.join(f)))
            .collect();
    crate::io::paths::check_project(project, &inputs, &outputs)
}

/// Verifies the block (`verification.json` and its pictures into the output folder), after
/// checking that no output is an input.
pub fn verify_block(
    project: &Project,
    opts: &VerifyOptions,
    reporter: &dyn Reporter,
) -> Result<Verification> {
    check_outputs(project, opts.control_points.as_deref())?;
    verify(project, opts, &|line| reporter.message(line))
}
