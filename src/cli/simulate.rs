//! `rigor simulate`: a survey block with known truth, from a preset or a sim.toml.

use std::path::PathBuf;

use anyhow::Result;

use crate::stage::simulate::{check_block_output, config, simulate};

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

pub fn run(a: Args) -> Result<()> {
    check_block_output(a.config.as_deref(), &a.output)?;
    let cfg = config(a.preset.as_deref(), a.config.as_deref())?;
    let s = simulate(cfg, &a.output, &super::progress::Terminal::default())?;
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
