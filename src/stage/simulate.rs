//! A survey block with known truth, from a preset or a sim.toml (`rigor simulate`).

use std::path::{Path, PathBuf};

use super::Reporter;
use crate::simulate::config::PRESETS;
use crate::simulate::{SimConfig, SimSummary, Simulation, write_block};
use crate::{Error, Result};

/// The configuration of a preset or a file (default: the `strip` preset).
pub fn config(preset: Option<&str>, file: Option<&Path>) -> Result<SimConfig> {
    match (preset, file) {
        (_, Some(f)) => SimConfig::load(f),
        (Some(p), None) => SimConfig::preset(p),
        (None, None) => Err(Error::Usage(format!(
            "give --preset NAME ({}) or --config sim.toml",
            PRESETS.join(", ")
        ))),
    }
}

/// The files a simulation writes whatever its strips: `--config` may be none of them.
const BLOCK_FILES: [&str; 11] = [
    "sim.toml",
    "project.toml",
    "sensor.toml",
    "truth.json",
    "planes.json",
    "control_planes.csv",
    "control_outlines.csv",
    "control_points.csv",
    "truth/sensor.toml",
    "lab/range_targets.csv",
    "lab/scanner_angles.csv",
];

/// Before any work: `dir` is a folder (or missing), and `--config` is not a file the block
/// will overwrite (`rigor simulate --config sim/sim.toml -o sim`).
pub fn check_block_output(config: Option<&Path>, dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::Usage(format!(
            "-o {}: is a file; rigor writes a folder of files there",
            dir.display()
        )));
    }
    let Some(config) = config else {
        return Ok(());
    };
    let outputs: Vec<(String, PathBuf)> = BLOCK_FILES
        .iter()
        .map(|f| (format!("-o's {f}"), dir.join(f)))
        .collect();
    let outputs: Vec<(&str, &Path)> = outputs
        .iter()
        .map(|(n, p)| (n.as_str(), p.as_path()))
        .collect();
    crate::io::paths::check_distinct(&[("--config", config)], &outputs)
}

/// Simulates into `dir`, reporting each strip's progress as task `simulate <strip>`.
pub fn simulate(config: SimConfig, dir: &Path, reporter: &dyn Reporter) -> Result<SimSummary> {
    let sim = Simulation::new(config)?;
    crate::io::journal::create_dir_all(dir)?;
    let last = std::sync::Mutex::new(String::new());
    let summary = write_block(&sim, dir, &|name, done, total| {
        let task = format!("simulate {name}");
        let mut last = last.lock().unwrap_or_else(|e| e.into_inner());
        if *last != task {
            if !last.is_empty() {
                reporter.finish(&last);
            }
            *last = task.clone();
        }
        reporter.progress(&task, "pulses", done, total);
    });
    let last = last.into_inner().unwrap_or_else(|e| e.into_inner());
    if !last.is_empty() {
        reporter.finish(&last);
    }
    summary
}
