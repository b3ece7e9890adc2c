//! `rigor precision`: the precision pre-analysis of a planned flight (MODEL.md §7).

use std::path::PathBuf;

use anyhow::Result;

use crate::sensor::Sensor;
use crate::uncertainty::precision::{Plan, pre_analysis};

/// Predict a planned flight's point accuracy across the swath, before flying.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor precision --sensor sensor.toml --agl 1000 --half-fov 20 --heading 45 --json\n  rigor precision --sensor sensor.toml --agl 2000 --half-fov 30 --plot sigma.png"
)]
pub struct Args {
    /// Sensor file (TOML) with the σ values of the stochastic model.
    #[arg(long, value_name = "FILE")]
    sensor: PathBuf,
    /// Flying height above ground (m).
    #[arg(long)]
    agl: f64,
    /// Half field of view: the largest beam angle from nadir (degrees).
    #[arg(long)]
    half_fov: f64,
    /// True heading of the flight line (degrees).
    #[arg(long, default_value_t = 0.0)]
    heading: f64,
    /// Latitude of the survey (degrees).
    #[arg(long, default_value_t = 45.0, allow_hyphen_values = true)]
    lat: f64,
    /// Longitude of the survey (degrees).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    lon: f64,
    /// Beam angles across the swath (at least 201).
    #[arg(long, default_value_t = 201)]
    samples: usize,
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    json: bool,
    /// Draw σ east, north and up across the swath into this PNG.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    if let Some(plot) = &a.plot {
        crate::io::paths::check_extension("--plot", plot, "a PNG picture", &["png"])?;
        crate::io::paths::check_distinct(&[("--sensor", &a.sensor)], &[("--plot", plot)])?;
    }
    let sensor = Sensor::load(&a.sensor)?;
    if !(-90.0..=90.0).contains(&a.lat) {
        return Err(
            crate::Error::Usage(format!("--lat must be within ±90°, got {}", a.lat)).into(),
        );
    }
    let plan = Plan {
        agl: a.agl,
        half_fov: a.half_fov.to_radians(),
        heading: a.heading.to_radians(),
        lat: a.lat.to_radians(),
        lon: a.lon.to_radians(),
        samples: a.samples,
    };
    let p = pre_analysis(&sensor, &plan)?;
    if let Some(path) = &a.plot {
        super::plots::precision_swath(path, &p, &plan)?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&p)?);
        return Ok(());
    }
    println!(
        "Predicted 1σ point accuracy, {} m above ground, ±{}° beams, heading {}° ({} beam angles)",
        a.agl, a.half_fov, a.heading, a.samples
    );
    println!(
        "{:>8} {:>10} {:>10} {:>10}",
        "", "min (m)", "mean (m)", "max (m)"
    );
    for (name, s) in [("east", p.east), ("north", p.north), ("up", p.up)] {
        println!("{name:>8} {:>10.4} {:>10.4} {:>10.4}", s.min, s.mean, s.max);
    }
    let thu = crate::uncertainty::THU_FACTOR * (p.east.max.powi(2) + p.north.max.powi(2)).sqrt();
    println!(
        "95 % (cBLUE): THU ≤ {thu:.3} m, TVU ≤ {:.3} m",
        crate::uncertainty::TVU_FACTOR * p.up.max
    );
    if let Some(path) = &a.plot {
        println!("plot: {}", path.display());
    }
    Ok(())
}
