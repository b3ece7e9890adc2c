//! `rigor simulate`: a survey block with known truth, from a preset or a sim.toml.

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::simulate::config::PRESETS;
use crate::simulate::{SimConfig, SimSummary, Simulation, write_block};

/// Simulate a survey block with known truth: scene, flight, scanner, injected errors.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  rigor simulate --preset block6 -o sim/\n  rigor simulate --config sim.toml -o sim/\n\nPresets: strip (one strip), demo (3 strips + a cross strip), block (4 + cross, dense), block6 (4 + cross + one at a second height).\nThe configuration used is written as sim.toml in the output folder; copy it, edit the copy and pass it back with --config (to another folder, or from outside the folder: the block rewrites its own sim.toml)."
)]
pub struct Args {
    /// A named preset: strip, demo, block, block6.
    #[arg(long, conflicts_with = "config")]
    preset: Option<String>,
    /// A sim.toml (see the README, "Simulation").
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output folder (created when missing).
    #[arg(short, long, value_name = "DIR")]
    output: PathBuf,
}

/// The configuration of a preset or a file (default: the `strip` preset).
pub fn config(preset: Option<&str>, file: Option<&Path>) -> crate::Result<SimConfig> {
    match (preset, file) {
        (_, Some(f)) => SimConfig::load(f),
        (Some(p), None) => SimConfig::preset(p),
        (None, None) => Err(crate::Error::Usage(format!(
            "give --preset NAME ({}) or --config sim.toml",
            PRESETS.join(", ")
        ))),
    }
}

/// The files a simulation writes whatever its strips: `--config` may be none of them.
const BLOCK_FILES: [&str; 10] = [
    "sim.toml",
    "project.toml",
    "sensor.toml",
    "truth.json",
    "planes.json",
    "control_planes.csv",
    "control_points.csv",
    "truth/sensor.toml",
    "lab/range_targets.csv",
    "lab/scanner_angles.csv",
];

/// Before any work: `dir` is a folder (or missing), and `--config` is not a file the block
/// will overwrite (`rigor simulate --config sim/sim.toml -o sim`).
pub fn check_block_output(config: Option<&Path>, dir: &Path) -> crate::Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(crate::Error::Usage(format!(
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

/// Simulates into `dir` with a progress bar per strip (on a terminal only).
pub fn simulate(config: SimConfig, dir: &Path) -> crate::Result<SimSummary> {
    let sim = Simulation::new(config)?;
    crate::io::journal::create_dir_all(dir)?;
    let bar = super::progress::bar("simulate", "pulses");
    let summary = write_block(&sim, dir, &|name, done, total| {
        bar.set_message(format!("simulate {name}"));
        bar.set_length(total);
        bar.set_position(done);
    })?;
    bar.finish_and_clear();
    Ok(summary)
}

pub fn run(a: Args) -> Result<()> {
    check_block_output(a.config.as_deref(), &a.output)?;
    let cfg = config(a.preset.as_deref(), a.config.as_deref())?;
    let s = simulate(cfg, &a.output)?;
    let returns: u64 = s.strips.iter().map(|x| x.returns).sum();
    println!(
        "{}: {} strips, {} pulses, {} returns, {} scene planes ({:.1} s, {:.2} M pulses/s)",
        s.dir.display(),
        s.strips.len(),
        s.pulses(),
        returns,
        s.planes,
        s.seconds,
        s.pulses() as f64 / s.seconds.max(1e-9) / 1e6
    );
    println!(
        "  project.toml, sensor.toml (nominal), L*.out/.smrmsg/.obs, control_*.csv, planes.json"
    );
    println!("  truth.json and truth/ (true sensor, trajectories, points)");
    Ok(())
}
