//! A block as units of work that separate processes, on separate machines, can run: what
//! `rigor.distributed` submits to Dask and `rigor run-unit unit.json` runs from a job array.
//!
//! A unit is plain JSON naming the project file and what to do; its inputs and outputs are
//! files on storage every worker shares, so no point data travels with it. Between units the
//! intermediate results wait in `<output dir>/.units/` (the strips' patches as postcard, the
//! adjusted strips' corrections and covariance as JSON), which [`Unit::Finish`] removes.
//! [`plan`] gives the units of a block in waves: the units of one wave are independent of each
//! other, and each wave needs the ones before it. Every unit writes its files atomically and
//! gives the same files when run again, so a unit whose worker died is simply run again.
//!
//! Run one after the other, the plan gives the outputs of `rigor planes`, `rigor adjust`,
//! `rigor verify` and `rigor report`, byte for byte: the same functions run in the same order
//! on the same inputs, only their intermediate results go through files.

use std::path::{Path, PathBuf};

use serde_json::json;

use super::Reporter;
use super::adjust::{AdjustParams, AdjustedStripSpec, adjust_project_on, adjusted_strip_spec};
use super::planes::{PlanesParams, Prepared, StripPatches};
use crate::gpu::DeviceChoice;
use crate::io::atomic::write_atomic;
use crate::project::Project;
use crate::{Error, Result};

/// One unit of work on a block.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "unit", rename_all = "snake_case", deny_unknown_fields)]
pub enum Unit {
    /// Georeference strip `strip` (raw observations) into the output folder with σ, or give
    /// a delivered strip its σ.
    Georef { project: PathBuf, strip: usize },
    /// Check the block for plane extraction; note where the strips' point clouds are.
    PlanesPrepare { project: PathBuf },
    /// Extract strip `strip`'s patches (strip 0 sets the automatic cell size for the others).
    PlanesStrip { project: PathBuf, strip: usize },
    /// Match every strip's patches into tie planes; write planes.json.
    PlanesMatch { project: PathBuf },
    /// The block adjustment (the project's `[adjust]`): adjustment.json, the adjusted sensor,
    /// the histogram, and each strip's corrections for [`Unit::AdjustedStrip`].
    Adjust { project: PathBuf },
    /// Write adjusted strip `strip`.
    AdjustedStrip { project: PathBuf, strip: usize },
    /// Read strip `strip` of verification set `set` (0: before, 1: after the adjustment;
    /// nothing to do when the block has no such set).
    VerifyStrip {
        project: PathBuf,
        set: usize,
        strip: usize,
    },
    /// Verification before and after from the strips' passes: verification.json and its
    /// pictures.
    Verify { project: PathBuf },
    /// The HTML report.
    Report { project: PathBuf },
    /// Remove the intermediate results (`<output dir>/.units/`).
    Finish { project: PathBuf },
}

impl Unit {
    /// The project file the unit works on.
    pub fn project(&self) -> &Path {
        match self {
            Unit::Georef { project, .. }
            | Unit::PlanesPrepare { project }
            | Unit::PlanesStrip { project, .. }
            | Unit::PlanesMatch { project }
            | Unit::Adjust { project }
            | Unit::AdjustedStrip { project, .. }
            | Unit::VerifyStrip { project, .. }
            | Unit::Verify { project }
            | Unit::Report { project }
            | Unit::Finish { project } => project,
        }
    }

    /// A short name, unique within a block's plan (a task key).
    pub fn name(&self) -> String {
        match self {
            Unit::Georef { strip, .. } => format!("georef-{strip}"),
            Unit::PlanesPrepare { .. } => "planes-prepare".into(),
            Unit::PlanesStrip { strip, .. } => format!("planes-strip-{strip}"),
            Unit::PlanesMatch { .. } => "planes-match".into(),
            Unit::Adjust { .. } => "adjust".into(),
            Unit::AdjustedStrip { strip, .. } => format!("adjusted-strip-{strip}"),
            Unit::VerifyStrip { set, strip, .. } => format!("verify-strip-{set}-{strip}"),
            Unit::Verify { .. } => "verify".into(),
            Unit::Report { .. } => "report".into(),
            Unit::Finish { .. } => "finish".into(),
        }
    }

    /// Reads a unit from its JSON text (`source` names it in messages).
    pub fn from_json(text: &str, source: &Path) -> Result<Unit> {
        serde_json::from_str(text).map_err(|e| {
            Error::file(
                source,
                format!(
                    "not a unit of work: {e} (expected {{\"unit\": \"georef\", \"project\": \"block/project.toml\", \"strip\": 0}}, or see `rigor run-unit --plan`)"
                ),
            )
        })
    }
}

/// The units of the project's block, in waves: the units of a wave are independent, and each
/// wave needs all the waves before it.
pub fn plan(project: &Project) -> Vec<Vec<Unit>> {
    let p = || project.path.clone();
    let strips = 0..project.strips.len();
    let mut waves = vec![
        strips
            .clone()
            .map(|strip| Unit::Georef {
                project: p(),
                strip,
            })
            .collect(),
        vec![Unit::PlanesPrepare { project: p() }],
        vec![Unit::PlanesStrip {
            project: p(),
            strip: 0,
        }],
    ];
    if project.strips.len() > 1 {
        waves.push(
            strips
                .clone()
                .skip(1)
                .map(|strip| Unit::PlanesStrip {
                    project: p(),
                    strip,
                })
                .collect(),
        );
    }
    waves.push(vec![Unit::PlanesMatch { project: p() }]);
    waves.push(vec![Unit::Adjust { project: p() }]);
    waves.push(
        strips
            .map(|strip| Unit::AdjustedStrip {
                project: p(),
                strip,
            })
            .collect(),
    );
    waves.push(
        (0..2)
            .flat_map(|set| (0..project.strips.len()).map(move |strip| (set, strip)))
            .map(|(set, strip)| Unit::VerifyStrip {
                project: p(),
                set,
                strip,
            })
            .collect(),
    );
    waves.push(vec![Unit::Verify { project: p() }]);
    waves.push(vec![Unit::Report { project: p() }]);
    waves.push(vec![Unit::Finish { project: p() }]);
    waves
}

/// Where a block's intermediate results wait between units.
pub fn units_dir(project: &Project) -> PathBuf {
    project.output_dir.join(".units")
}

fn prepared_file(project: &Project) -> PathBuf {
    units_dir(project).join("planes_prepared.json")
}

fn patches_file(project: &Project, strip: usize) -> PathBuf {
    units_dir(project).join(format!("patches_{strip}.postcard"))
}

fn cell_file(project: &Project) -> PathBuf {
    units_dir(project).join("planes_cell.json")
}

fn adjusted_file(project: &Project, strip: usize) -> PathBuf {
    units_dir(project).join(format!("adjusted_{strip}.json"))
}

fn verify_file(project: &Project, set: usize, strip: usize) -> PathBuf {
    units_dir(project).join(format!("verify_{set}_{strip}.postcard"))
}

/// Removes the intermediate results whose names start with one of `prefixes` (`""`: all).
fn clear(project: &Project, prefixes: &[&str]) -> Result<()> {
    let dir = units_dir(project);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Ok(()); // none yet
    };
    for e in entries {
        let e = e.map_err(|e| Error::io(&dir, e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if e.path().is_file() && prefixes.iter().any(|p| name.starts_with(p)) {
            std::fs::remove_file(e.path()).map_err(|err| Error::io(e.path(), err))?;
        }
    }
    Ok(())
}

fn write_json(path: &Path, v: &impl serde::Serialize) -> Result<()> {
    let text = serde_json::to_string(v).map_err(|e| Error::Internal(e.to_string()))?;
    write_atomic(path, text.as_bytes())
}

/// Reads an intermediate result another unit wrote (missing: that unit has not run).
fn read_json<T: serde::de::DeserializeOwned>(path: &Path, from: &str) -> Result<T> {
    if !path.is_file() {
        return Err(Error::file(
            path,
            format!("missing: run the unit {from} of this block first"),
        ));
    }
    let text = crate::io::input::read_text(path, crate::io::input::JSON_CAP)?;
    serde_json::from_str(&text).map_err(|e| Error::file(path, e.to_string()))
}

fn check_strip(project: &Project, strip: usize) -> Result<()> {
    if strip < project.strips.len() {
        Ok(())
    } else {
        Err(Error::Usage(format!(
            "strip {strip}: {} has {} strips (0 to {})",
            project.path.display(),
            project.strips.len(),
            project.strips.len().saturating_sub(1)
        )))
    }
}

/// Runs one unit; returns what it did, as JSON (files written, counts, seconds).
pub fn run_unit(unit: &Unit, reporter: &dyn Reporter) -> Result<serde_json::Value> {
    run_unit_on(unit, reporter, None)
}

/// [`run_unit`] with the adjustment's partitions on other machines ([`Unit::Adjust`] only;
/// [`super::adjust::adjust_project_on`]).
pub fn run_unit_on(
    unit: &Unit,
    reporter: &dyn Reporter,
    remote: Option<&mut dyn crate::adjust::partition::Remote>,
) -> Result<serde_json::Value> {
    let start = std::time::Instant::now();
    let project = Project::load(unit.project())?;
    let project = &project;
    let out = &project.output_dir;
    let mut result = match unit {
        Unit::Georef { strip, .. } => {
            let device = DeviceChoice::resolve(None)?;
            let written =
                super::georef::georef_project_strip(project, *strip, out, "laz", device, reporter)?;
            json!({ "output": written.output })
        }
        Unit::PlanesPrepare { .. } => {
            let prepared = super::planes::prepare(project, &PlanesParams::default(), reporter)?;
            // A new block run: no intermediate result of an earlier one may stand in for a
            // unit of this one that was not run.
            clear(project, &[""])?;
            crate::io::journal::create_dir_all(&units_dir(project))?;
            write_json(&prepared_file(project), &prepared)?;
            json!({ "strips": prepared.files })
        }
        Unit::PlanesStrip { strip, .. } => {
            check_strip(project, *strip)?;
            let prepared: Prepared = read_json(&prepared_file(project), "planes_prepare")?;
            let cell = if *strip == 0 {
                None
            } else {
                Some(read_json::<f64>(&cell_file(project), "planes_strip 0")?)
            };
            let mut gpu = super::planes::moments_device(None, reporter)?;
            let patches =
                super::planes::strip_patches(project, *strip, &prepared, cell, gpu.as_mut())?;
            let bytes =
                postcard::to_stdvec(&patches).map_err(|e| Error::Internal(e.to_string()))?;
            write_atomic(&patches_file(project, *strip), &bytes)?;
            if *strip == 0 {
                write_json(&cell_file(project), &patches.cell_m)?;
            }
            json!({ "patches": patches.patches.len(), "cell_m": patches.cell_m })
        }
        Unit::PlanesMatch { .. } => {
            let prepared: Prepared = read_json(&prepared_file(project), "planes_prepare")?;
            let strips = (0..project.strips.len())
                .map(|i| read_patches(&patches_file(project, i)))
                .collect::<Result<Vec<_>>>()?;
            let o = super::planes::match_strips(
                project,
                &PlanesParams::default(),
                &prepared,
                strips,
                reporter,
            )?;
            reporter.message(&o.report);
            json!({ "planes_file": o.planes_file, "tie_planes": o.tie_planes })
        }
        Unit::Adjust { .. } => {
            let params = AdjustParams {
                write_strips: false,
                ..AdjustParams::default()
            };
            let o = adjust_project_on(project, &params, reporter, remote)?;
            let sensor = crate::sensor::Sensor::load(&project.sensor)?;
            let sensor_file = out.join("sensor.adjusted.toml");
            // The units after this one read what it writes, never an earlier run's.
            clear(project, &["adjusted_", "verify_"])?;
            crate::io::journal::create_dir_all(&units_dir(project))?;
            for k in 0..project.strips.len() {
                let spec = adjusted_strip_spec(&o, &sensor, &sensor_file, k)?;
                write_json(&adjusted_file(project, k), &spec)?;
            }
            json!({
                "sigma0": o.solution.sigma0,
                "iterations": o.solution.iterations,
                "converged": o.solution.converged,
            })
        }
        Unit::AdjustedStrip { strip, .. } => {
            check_strip(project, *strip)?;
            let spec: AdjustedStripSpec = read_json(&adjusted_file(project, *strip), "adjust")?;
            if spec.strip != *strip {
                return Err(Error::file(
                    adjusted_file(project, *strip),
                    format!(
                        "holds strip {}'s corrections, not strip {strip}'s",
                        spec.strip
                    ),
                ));
            }
            let output = super::adjust::write_adjusted_strip(project, &spec, None, reporter)?;
            json!({ "output": output })
        }
        Unit::VerifyStrip { set, strip, .. } => {
            check_strip(project, *strip)?;
            let opts = crate::verify::VerifyOptions::default();
            let prep = crate::verify::prepare(project, &opts)?;
            if *set >= prep.sets.len() {
                json!({ "skipped": format!("the block has no verification set {set}") })
            } else {
                let pass = crate::verify::strip_pass(&prep, &opts, *set, *strip, &|l| {
                    reporter.message(l)
                })?;
                let bytes =
                    postcard::to_stdvec(&pass).map_err(|e| Error::Internal(e.to_string()))?;
                crate::io::journal::create_dir_all(&units_dir(project))?;
                write_atomic(&verify_file(project, *set, *strip), &bytes)?;
                json!({ "set": prep.sets[*set].label, "members": pass.members.len() })
            }
        }
        Unit::Verify { .. } => {
            let opts = crate::verify::VerifyOptions::default();
            super::verify::check_outputs(project, None)?;
            let prep = crate::verify::prepare(project, &opts)?;
            let mut passes = Vec::new();
            for (s, set) in prep.sets.iter().enumerate() {
                passes.push(
                    (0..set.files.len())
                        .map(|k| read_postcard(&verify_file(project, s, k), "verify_strip"))
                        .collect::<Result<Vec<crate::verify::StripPass>>>()?,
                );
            }
            let v = crate::verify::merge(project, &opts, prep, passes, &|l| reporter.message(l))?;
            json!({ "written": v.written })
        }
        Unit::Report { .. } => {
            json!({ "report": super::report::write_report(project, None)? })
        }
        Unit::Finish { .. } => {
            let dir = units_dir(project);
            if dir.is_dir() {
                std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            }
            json!({ "removed": dir })
        }
    };
    result["unit"] = json!(unit.name());
    result["seconds"] = json!(start.elapsed().as_secs_f64());
    Ok(result)
}

fn read_patches(path: &Path) -> Result<StripPatches> {
    read_postcard(path, "planes_strip")
}

/// Reads an intermediate result in postcard that the units `from` wrote.
fn read_postcard<T: serde::de::DeserializeOwned>(path: &Path, from: &str) -> Result<T> {
    if !path.is_file() {
        return Err(Error::file(
            path,
            format!("missing: run the {from} units of this block first"),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    postcard::from_bytes(&bytes).map_err(|e| {
        Error::file(
            path,
            format!("not what a {from} unit writes ({e}): run it again"),
        )
    })
}
