//! `rigor demo`'s whole job on a simulated block: simulate, georeference every strip with
//! uncertainty, extract and match planes, adjust, compare the estimates with the truth,
//! verify before and after, write the HTML report.

use std::path::PathBuf;

use super::adjust::{AdjustParams, adjust_project};
use super::planes::{PlanesParams, extract_planes};
use super::simulate::{check_block_output, config, simulate};
use super::{Reporter, with_progress};
use crate::georef::{GeorefJob, run as georef_run};
use crate::gpu::DeviceChoice;
use crate::{Error, Result};

/// What to run the demo on.
#[derive(Debug, Clone)]
pub struct DemoParams {
    /// The block's folder.
    pub output: PathBuf,
    /// A simulation preset (strip, demo, block, block6).
    pub preset: String,
    /// Where georeferencing runs (default: a hardware GPU when there is one).
    pub device: Option<DeviceChoice>,
    /// A sim.toml instead of the preset.
    pub config: Option<PathBuf>,
}

/// What the demo made.
#[derive(Debug, Clone)]
pub struct DemoOutcome {
    pub project: PathBuf,
    /// The HTML report.
    pub report: PathBuf,
    pub seconds: f64,
}

pub fn run_demo(a: &DemoParams, reporter: &dyn Reporter) -> Result<DemoOutcome> {
    let start = std::time::Instant::now();
    check_block_output(a.config.as_deref(), &a.output)?;
    let cfg = config(Some(&a.preset), a.config.as_deref())?;
    let sim = simulate(cfg, &a.output, reporter)?;
    reporter.message(&format!(
        "simulated {} strips, {} pulses into {} ({:.1} s)",
        sim.strips.len(),
        sim.pulses(),
        a.output.display(),
        sim.seconds
    ));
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
        let report = with_progress(
            reporter,
            &format!("georef {}", s.name),
            "pulses",
            |progress| georef_run(&job, progress),
        )?;
        reporter.message(&format!(
            "georeferenced {}: {} points ({:.1} s)",
            job.output.display(),
            report.points_written,
            report.seconds
        ));
    }
    reporter.message("\nplanes: extraction and cross-strip matching");
    let project = crate::project::Project::load(&a.output.join("project.toml"))?;
    let planes = PlanesParams {
        device: Some(device),
        ..PlanesParams::default()
    };
    let p = extract_planes(&project, &planes, reporter)?;
    reporter.message(p.report.trim_end());
    reporter.message(&format!(
        "wrote {} ({:.1} s)",
        p.planes_file.display(),
        p.seconds
    ));
    reporter.message("\nblock adjustment (Gauss-Helmert, planes as ties, strip L01 fixed)");
    let params = AdjustParams {
        device: Some(device),
        ..AdjustParams::default()
    };
    let o = adjust_project(&project, &params, reporter)?;
    let summary = crate::adjust::report::summary(&o.set, &o.unknowns, &o.solution);
    reporter.message(summary.trim_end());
    let truth = against_truth(&a.output, &o.json)?;
    reporter.message(truth.trim_end());
    reporter
        .message("\nverification: tie planes, control points, strip differences, before and after");
    let v = crate::verify::verify(&project, &Default::default(), &|l| reporter.message(l))?;
    print!("{}", v.summary());
    let report = crate::report::html::write_report(&project, &project.output_dir)?;
    Ok(DemoOutcome {
        project: project.path.clone(),
        report,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The estimates beside the simulator's truth (only a simulation knows it).
fn against_truth(dir: &std::path::Path, adj: &serde_json::Value) -> Result<String> {
    let path = dir.join("truth.json");
    let text = crate::io::input::read_text(&path, crate::io::input::JSON_CAP)?;
    let truth: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::file(&path, e.to_string()))?;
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
