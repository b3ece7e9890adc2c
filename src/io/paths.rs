//! Inputs are never overwritten: before any work, every output path is compared with every
//! input path and with the other outputs, as canonical paths (symbolic links and `..` resolved;
//! an output that does not exist yet is its canonical folder plus its name).

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// The canonical form of `path`, for a file that may not exist yet.
fn canonical(path: &Path) -> PathBuf {
    if let Ok(p) = path.canonicalize() {
        return p;
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    match (parent.canonicalize(), path.file_name()) {
        (Ok(dir), Some(name)) => dir.join(name),
        _ => path.to_path_buf(),
    }
}

/// Refuses (exit 2) an output that is one of the inputs or another output. `inputs` and
/// `outputs` pair each path with the option that names it, for the message.
pub fn check_distinct(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<()> {
    let ins: Vec<(&str, PathBuf)> = inputs.iter().map(|(n, p)| (*n, canonical(p))).collect();
    let mut seen: Vec<(&str, PathBuf)> = Vec::new();
    for (name, path) in outputs {
        let c = canonical(path);
        if let Some((input, _)) = ins.iter().find(|(_, p)| *p == c) {
            return Err(Error::Usage(format!(
                "{name} {} is the input {input}: rigor never overwrites an input; write the output elsewhere",
                path.display()
            )));
        }
        if let Some((other, _)) = seen.iter().find(|(_, p)| *p == c) {
            return Err(Error::Usage(format!(
                "{name} {} is also {other}: give each output its own file",
                path.display()
            )));
        }
        seen.push((name, c));
    }
    Ok(())
}

/// Refuses (exit 2) an output whose name says another kind of file than the one written, such
/// as a PNG named `.laz`: `extensions` are the accepted ones, lower case, without the dot.
pub fn check_extension(option: &str, path: &Path, kind: &str, extensions: &[&str]) -> Result<()> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    if ext.as_deref().is_some_and(|e| extensions.contains(&e)) {
        return Ok(());
    }
    Err(Error::Usage(format!(
        "{option} {}: rigor writes {kind} there, so the name must end in .{}",
        path.display(),
        extensions.join(" or .")
    )))
}

/// Every file a project reads: the project file, its sensor file, control files and each
/// strip's trajectory, accuracy and observations or delivered points.
pub fn project_inputs(project: &crate::project::Project) -> Vec<(String, PathBuf)> {
    use crate::project::StripSource;
    let mut v = vec![
        ("--project".to_string(), project.path.clone()),
        ("the project's sensor".to_string(), project.sensor.clone()),
    ];
    for c in [
        &project.adjust.control_planes,
        &project.adjust.control_outlines,
        &project.adjust.control_points,
    ]
    .into_iter()
    .flatten()
    {
        v.push(("a control file of the project".to_string(), c.clone()));
    }
    for s in &project.strips {
        let name = |what: &str| format!("strip {}'s {what}", s.name);
        v.push((name("trajectory"), s.trajectory.clone()));
        if let Some(a) = &s.accuracy {
            v.push((name("accuracy"), a.clone()));
        }
        match &s.source {
            StripSource::Observations(o) => v.push((name("observations"), o.clone())),
            StripSource::Delivered { points, .. } => v.push((name("points"), points.clone())),
        }
    }
    v
}

/// [`check_distinct`] for a verb on a project: the project's inputs and `more` against
/// `outputs`, each with the words that name it.
pub fn check_project(
    project: &crate::project::Project,
    more: &[(String, PathBuf)],
    outputs: &[(String, PathBuf)],
) -> Result<()> {
    let own = project_inputs(project);
    fn borrow(v: &[(String, PathBuf)]) -> Vec<(&str, &Path)> {
        v.iter().map(|(n, p)| (n.as_str(), p.as_path())).collect()
    }
    let mut ins = borrow(&own);
    ins.extend(borrow(more));
    check_distinct(&ins, &borrow(outputs))
}

/// Each strip's point cloud in `dir`, `<name>.laz` and `<name>.las`, named `what`.
pub fn strip_clouds(
    project: &crate::project::Project,
    dir: &Path,
    what: &str,
) -> Vec<(String, PathBuf)> {
    project
        .strips
        .iter()
        .flat_map(|s| {
            ["laz", "las"].map(|e| {
                (
                    format!("strip {}'s {what}", s.name),
                    dir.join(format!("{}.{e}", s.name)),
                )
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_file_by_another_spelling_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("a.laz");
        std::fs::write(&input, b"x").unwrap();
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        let other = dir.path().join("sub/../a.laz");
        let err = check_distinct(&[("--points", &input)], &[("-o", &other)]).unwrap_err();
        assert!(err.to_string().contains("--points"), "{err}");
        let fresh = dir.path().join("b.laz");
        let same = dir.path().join("sub/../b.laz");
        assert!(check_distinct(&[("--points", &input)], &[("-o", &fresh)]).is_ok());
        let err = check_distinct(
            &[("--points", &input)],
            &[("-o", &fresh), ("--report", &same)],
        )
        .unwrap_err();
        assert!(err.to_string().contains("-o"), "{err}");
    }
}
