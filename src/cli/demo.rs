//! `rigor demo`: simulate a small block, georeference every strip with uncertainty, extract
//! and match planes, adjust the block, compare the estimates with the truth, verify before and
//! after, and write the HTML report.

use std::path::PathBuf;

use anyhow::Result;

use crate::gpu::DeviceChoice;
use crate::stage::demo::{DemoParams, run_demo};

/// Run the whole chain on simulated data: simulate → georef with uncertainty → LAZ → planes.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor demo              # into ./rigor-demo\n  rigor demo -o /tmp/d --preset block6"
)]
pub struct Args {
    /// Output folder.
    #[arg(short, long, value_name = "DIR", default_value = "rigor-demo")]
    output: PathBuf,
    /// Simulation preset (strip, demo, block, block6).
    #[arg(long, default_value = "demo")]
    preset: String,
    /// Where georeferencing runs: auto (default: a hardware GPU if present), cpu or gpu.
    #[arg(long, value_name = "auto|cpu|gpu")]
    device: Option<DeviceChoice>,
    /// A sim.toml instead of the preset.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let params = DemoParams {
        output: a.output.clone(),
        preset: a.preset.clone(),
        device: a.device,
        config: a.config.clone(),
    };
    let o = run_demo(&params, &super::progress::Terminal::default())?;
    let d = a.output.display();
    println!("\ndone in {:.1} s. Where to look:", o.seconds);
    println!(
        "  {d}/out/L*.laz          georeferenced strips with sigma_x/y/z, total_thu/tvu (nominal sensor: the injected errors show as strip differences)"
    );
    println!(
        "  {d}/out/planes.json     tie planes matched across strips (input to the adjustment)"
    );
    println!("  {d}/out/L*_precision.png mean THU and TVU (95 %) per ground cell of each strip");
    println!("  {d}/truth/L*_points.las true returns (class, plane_id) to compare with");
    println!(
        "  {d}/truth.json          every injected error (boresight, lever arm, offsets per strip)"
    );
    println!("  {d}/planes.json         the scene's planes; control_*.csv surveyed control");
    println!("  {d}/project.toml        the block, ready for the adjustment");
    println!(
        "  {d}/out/adjustment.json parameters with σ, correlations, determinability, residuals before/after"
    );
    println!("  {d}/out/adjusted/L*.laz adjusted strips: post-adjustment σ, plane_id, residual");
    println!("  {d}/out/sensor.adjusted.toml, out/residuals_before_after.png");
    println!(
        "  {d}/out/verification.json tie-plane residuals, ΔH at control points, strip differences (PNG, GeoTIFF)"
    );
    println!("\nreport: {}", o.report.display());
    Ok(())
}
