//! `rigor demo`: simulate a small block, georeference every strip with uncertainty, extract
//! and match planes, adjust the block, compare the estimates with the truth, verify before and
//! after, and write the HTML report.

use std::path::PathBuf;

use anyhow::Result;

use crate::georef::{GeorefJob, run as georef_run};
use crate::gpu::DeviceChoice;
use crate::stage::adjust::{AdjustParams, adjust_project};
use crate::stage::planes::{PlanesParams, extract_planes};
use crate::stage::simulate::{check_block_output, config, simulate};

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
    let start = std::time::Instant::now();
    let terminal = super::progress::Terminal::default();
    check_block_output(a.config.as_deref(), &a.output)?;
    let cfg = config(Some(&a.preset), a.config.as_deref())?;
    let sim = simulate(cfg, &a.output, &terminal)?;
    println!(
        "simulated {} strips, {} pulses into {} ({:.1} s)",
        sim.strips.len(),
        sim.pulses(),
        a.output.display(),
        sim.seconds
    );
    let crs = sim.crs;
    // The demo takes a hardware GPU when there is one (RIGOR_DEVICE or --device override).
    let device = match a.device {
        Some(d) => d,
        None if std::env::var_os("RIGOR_DEVICE").is_some() => DeviceChoice::resolve(None)?,
        None => DeviceChoice::Auto,
    };
    let out = a.output.join("out");
    crate::io::journal::create_dir_all(&out)?;
    for (i, s) in sim.strips.iter().enumerate() {
        let job = GeorefJob {
            trajectory: Some(s.trajectory.clone()),
            accuracy: Some(s.accuracy.clone()),
            observations: s.observations.clone(),
            sensor: Some(a.output.join("sensor.toml")),
            crs: crs.clone(),
            output: out.join(format!("{}.laz", s.name)),
            strip_id: (i + 1) as u16,
            uncertainty: true,
            precision_map: Some(out.join(format!("{}_precision.png", s.name))),
            device,
            adjustment: None,
            scale: None,
        };
        let report =
            super::progress::with_bar(&format!("georef {}", s.name), "pulses", |progress| {
                georef_run(&job, progress)
            })?;
        println!(
            "georeferenced {}: {} points ({:.1} s)",
            job.output.display(),
            report.points_written,
            report.seconds
        );
    }
    println!("\nplanes: extraction and cross-strip matching");
    let project = crate::project::Project::load(&a.output.join("project.toml"))?;
    let planes = PlanesParams {
        device: Some(device),
        ..PlanesParams::default()
    };
    let p = extract_planes(&project, &planes, &terminal)?;
    print!("{}", p.report);
    println!("wrote {} ({:.1} s)", p.planes_file.display(), p.seconds);
    println!("\nblock adjustment (Gauss-Helmert, planes as ties, strip L01 fixed)");
    let params = AdjustParams {
        device: Some(device),
        ..AdjustParams::default()
    };
    let o = adjust_project(&project, &params, &terminal)?;
    print!(
        "{}",
        crate::adjust::report::summary(&o.set, &o.unknowns, &o.solution)
    );
    print!("{}", against_truth(&a.output, &o.json)?);
    println!("\nverification: tie planes, control points, strip differences, before and after");
    let v = crate::verify::verify(&project, &Default::default(), &|l| eprintln!("{l}"))?;
    print!("{}", v.summary());
    let report = crate::report::html::write_report(&project, &project.output_dir)?;
    let d = a.output.display();
    println!(
        "\ndone in {:.1} s. Where to look:",
        start.elapsed().as_secs_f64()
    );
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
    println!("\nreport: {}", report.display());
    Ok(())
}

/// The estimates beside the simulator's truth (only a simulation knows it).
fn against_truth(dir: &std::path::Path, adj: &serde_json::Value) -> crate::Result<String> {
    let path = dir.join("truth.json");
    let text = crate::io::input::read_text(&path, crate::io::input::JSON_CAP)?;
    let truth: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| crate::Error::file(&path, e.to_string()))?;
    let mut t = format!(
        "\n{:<24} {:>12} {:>12} {:>10} {:>8}\n",
        "estimate vs truth", "estimate", "truth", "σ", "z"
    );
    let mut row = |name: &str, v: &serde_json::Value, truth: Option<f64>| {
        let (e, s) = (v["value"].as_f64(), v["sigma"].as_f64());
        if let (Some(e), Some(s), Some(tr)) = (e, s, truth) {
            t.push_str(&format!(
                "{name:<24} {e:>12.6} {tr:>12.6} {s:>10.6} {:>8.2}\n",
                (e - tr) / s
            ));
        }
    };
    for (k, v) in adj["parameters"].as_object().into_iter().flatten() {
        row(k, v, truth["corrections"][k].as_f64());
    }
    for (s, params) in adj["strips"].as_object().into_iter().flatten() {
        for (k, v) in params.as_object().into_iter().flatten() {
            row(
                &format!("{s}.{k}"),
                v,
                truth["strips"][s]["corrections"][k].as_f64(),
            );
        }
    }
    t.push_str("(the demo also injects errors that are not estimated, e.g. boresight_x, range offset and strip attitudes, so z values beyond 3 show what those leave behind)\n");
    Ok(t)
}
