//! `rigor adjust`: the block adjustment of a project (ADJUSTMENT.md), or its pre-analysis for
//! a planned block.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Result;
use serde_json::{Map, json};

use crate::adjust::gauss_helmert::Solution;
use crate::adjust::report::{adjusted_sensor, strip_covariance, summary, to_json};
use crate::adjust::timeline::CorrectionModel;
use crate::adjust::unknowns::UnknownsParams;
use crate::adjust::{
    Accumulator, CpuAccumulator, GpuAccumulator, Settings, TieSet, Unknowns, adjust,
};
use crate::delivered::tpu::{BlockStrip, Rewrite, TpuJob, run_rewrite};
use crate::georef::pipeline::{StripAdjustment, TrajectoryCorrection};
use crate::georef::{GeorefJob, run as georef_run};
use crate::gpu::DeviceChoice;
use crate::io::atomic::write_atomic;
use crate::project::{Project, StripSource};
use crate::report::plot::histogram;
use crate::sensor::Sensor;
use crate::uncertainty::ParameterCovariance;

/// Adjust a block: calibration and per-strip corrections from tie planes (Gauss-Helmert),
/// with σ, correlations, determinability, blunder rejection, and adjusted strips.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  rigor adjust --project sim/project.toml\n  rigor adjust --pre-analysis --config sim.toml --estimate scan_angle_offset,boresight_y\n\nReads <output dir>/planes.json (made by `rigor planes` when missing). Writes adjustment.json, sensor.adjusted.toml, residuals_before_after.png and adjusted/<strip>.laz (|.las) with post-adjustment σ, plane_id and residual into the project's output folder."
)]
pub struct Args {
    /// The project file (FORMATS.md "Project file").
    #[arg(long, value_name = "FILE", required_unless_present = "pre_analysis")]
    project: Option<PathBuf>,
    /// Tie planes (default: <output dir>/planes.json).
    #[arg(long, value_name = "FILE")]
    planes: Option<PathBuf>,
    /// Where strips are georeferenced and the normal equations accumulated: auto, cpu or gpu
    /// (default: env RIGOR_DEVICE, else cpu).
    #[arg(long, value_name = "auto|cpu|gpu")]
    device: Option<DeviceChoice>,
    /// Skip writing the adjusted strips.
    #[arg(long)]
    no_strips: bool,
    /// Most iterations.
    #[arg(long, default_value_t = 12)]
    max_iterations: usize,
    /// Data-snooping threshold on normalised residuals.
    #[arg(long, default_value_t = 3.5)]
    snooping: f64,
    /// Predict parameter precision for a planned block (needs --config).
    #[arg(long, requires = "config")]
    pre_analysis: bool,
    /// The planned block as a sim.toml (with --pre-analysis).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Correlation time of the trajectory's errors in seconds (first-order Gauss-Markov; the
    /// σ come from the smrmsg): the parameters' covariance then accounts for the errors the
    /// points of a strip share. 0: independent per point. Default: the project's [adjust]
    /// trajectory_correlation_s, else 0.
    #[arg(long, value_name = "SECONDS")]
    trajectory_correlation: Option<f64>,
    /// How strip corrections vary in time: constant, linear or gauss-markov (default: the
    /// project's [adjust] strip_corrections, else constant).
    #[arg(long, value_name = "MODEL")]
    strip_corrections: Option<String>,
    /// Gauss-markov knot spacing in seconds (default: the project's knot_spacing_s, else
    /// from the correlation time and the tie planes).
    #[arg(long, value_name = "SECONDS")]
    knot_spacing: Option<f64>,
    /// Parameters to estimate, comma-separated (default: the project's [adjust] estimate).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    estimate: Option<Vec<String>>,
    /// With --pre-analysis: where the simulated block and the prediction go (default: a
    /// temporary folder, removed afterwards; the prediction is printed and written to
    /// ./pre_analysis.json).
    #[arg(short, long, value_name = "DIR")]
    output: Option<PathBuf>,
}

/// Everything an adjustment run produced.
pub struct Outcome {
    pub set: TieSet,
    pub unknowns: Unknowns,
    pub solution: Solution,
    pub json: serde_json::Value,
}

impl Args {
    /// The defaults for a project (what `rigor adjust --project P` does).
    pub(super) fn for_project(project: PathBuf, device: Option<DeviceChoice>) -> Args {
        Args {
            project: Some(project),
            planes: None,
            device,
            no_strips: false,
            max_iterations: 12,
            snooping: 3.5,
            pre_analysis: false,
            config: None,
            estimate: None,
            output: None,
            trajectory_correlation: None,
            strip_corrections: None,
            knot_spacing: None,
        }
    }
}

pub fn run(a: Args) -> Result<()> {
    // Before any work: a typo must not silently adjust one unknown fewer.
    for name in a.estimate.iter().flatten() {
        if !crate::project::PARAMETERS.contains(&name.as_str()) {
            return Err(crate::Error::Usage(format!(
                "--estimate: unknown parameter \"{name}\"{}: the parameters are {}",
                crate::project::did_you_mean(name),
                crate::project::PARAMETERS.join(", ")
            ))
            .into());
        }
    }
    if a.pre_analysis {
        return pre_analysis(&a);
    }
    let project = Project::load(a.project.as_deref().expect("clap requires --project"))?;
    let outcome = adjust_project(&project, &a)?;
    print!(
        "{}",
        summary(&outcome.set, &outcome.unknowns, &outcome.solution)
    );
    Ok(())
}

fn settings(a: &Args, project: &Project) -> crate::Result<Settings> {
    if !(1..=100).contains(&a.max_iterations) {
        return Err(crate::Error::Usage(format!(
            "--max-iterations {}: expected 1 to 100",
            a.max_iterations
        )));
    }
    if !(a.snooping.is_finite() && a.snooping >= 2.0) {
        return Err(crate::Error::Usage(format!(
            "--snooping {}: expected a threshold ≥ 2 (3.5 is usual)",
            a.snooping
        )));
    }
    let tau = a
        .trajectory_correlation
        .unwrap_or(project.adjust.trajectory_correlation_s);
    if !(tau.is_finite() && tau >= 0.0) {
        return Err(crate::Error::Usage(format!(
            "--trajectory-correlation {tau}: expected a correlation time in seconds, ≥ 0 (0: errors independent per point)"
        )));
    }
    Ok(Settings {
        max_iterations: a.max_iterations,
        snooping: a.snooping,
        trajectory_correlation_s: tau,
        ..Settings::default()
    })
}

/// The adjustment of a project, with all its outputs.
pub(super) fn adjust_project(project: &Project, a: &Args) -> Result<Outcome> {
    let start = std::time::Instant::now();
    let out = &project.output_dir;
    let planes = a.planes.clone().unwrap_or_else(|| out.join("planes.json"));
    check_outputs(project, &planes, !a.no_strips)?;
    // Before any work: the options that pick the unknowns.
    let model = match &a.strip_corrections {
        Some(m) => CorrectionModel::parse(m).map_err(|_| {
            crate::Error::Usage(format!(
                "--strip-corrections {m}: expected constant, linear or gauss-markov"
            ))
        })?,
        None => project.adjust.strip_corrections,
    };
    let settings = settings(a, project)?;
    let knot_spacing = a.knot_spacing.or(project.adjust.knot_spacing_s);
    crate::adjust::timeline::check_settings(
        model,
        knot_spacing,
        settings.trajectory_correlation_s,
    )?;
    if !planes.is_file() {
        println!("{} missing: extracting planes first", planes.display());
        super::planes::run(super::planes::Args {
            project: project.path.clone(),
            output: Some(planes.clone()),
            las: None,
            device: a.device,
            cell: None,
            write_las: None,
        })?;
    }
    let mut set = TieSet::load(project, &planes, &|s| {
        eprintln!("gathering plane points of {s}")
    })?;
    let estimate = a
        .estimate
        .clone()
        .unwrap_or_else(|| project.adjust.estimate.clone());
    let strip_names = set.strip_names.clone();
    let unknowns = Unknowns::for_tie_set(
        &mut set,
        &UnknownsParams {
            estimate: &estimate,
            fixed_strip: project.adjust.fixed_strip.as_deref(),
            prior_sigma: &project.adjust.prior_sigma,
            strip_corrections: model,
            knot_spacing_s: knot_spacing,
            correlation_s: settings.trajectory_correlation_s,
            across_strips: project.adjust.strips_share_trajectory_error,
        },
    )?;
    let sensor = Sensor::load(&project.sensor)?;
    println!(
        "adjusting {} plane points of {} tie planes ({} with control) in {} strips: {} unknowns",
        set.points.len(),
        set.planes.len(),
        set.control_count(),
        strip_names.len(),
        unknowns.len()
    );
    let constant = unknowns.timeline.model == CorrectionModel::Constant;
    if !constant {
        let knots: usize = unknowns.timeline.knots.iter().map(Vec::len).sum();
        println!(
            "strip corrections: {}, {knots} knots in {} strips",
            unknowns.timeline.model.name(),
            strip_names.len()
        );
    }
    let mut accumulator: Box<dyn Accumulator> =
        match crate::gpu::Gpu::for_choice(DeviceChoice::resolve(a.device)?)? {
            Some(_) if !constant => {
                println!(
                    "accumulating on the CPU: the GPU kernel takes constant strip corrections only"
                );
                Box::new(CpuAccumulator)
            }
            Some(gpu) => {
                println!("accumulating the normal equations on {}", gpu.info.name);
                Box::new(GpuAccumulator::new(gpu)?)
            }
            None => Box::new(CpuAccumulator),
        };
    let solution = adjust(
        &set,
        &sensor,
        &unknowns,
        &settings,
        &mut *accumulator,
        &|it, s0| eprintln!("iteration {it}: σ̂0 = {s0:.3}"),
    )?;
    crate::io::journal::create_dir_all(out)?;
    let adjusted = adjusted_sensor(&sensor, &unknowns, &solution);
    let sensor_out = out.join("sensor.adjusted.toml");
    adjusted.save(&sensor_out)?;
    let hist = out.join("residuals_before_after.png");
    residual_histogram(&hist, &solution)?;
    let mut extra = Map::new();
    extra.insert("project".into(), json!(project.path.display().to_string()));
    extra.insert("planes_file".into(), json!(planes.display().to_string()));
    extra.insert(
        "sensor_adjusted".into(),
        json!(sensor_out.display().to_string()),
    );
    extra.insert(
        "pictures".into(),
        json!([crate::report::pictures::entry(&hist, "before_after")?]),
    );
    let doc = to_json(&set, &unknowns, &solution, extra);
    let json_path = out.join("adjustment.json");
    write_atomic(
        &json_path,
        serde_json::to_string_pretty(&doc)
            .map_err(|e| crate::Error::Internal(e.to_string()))?
            .as_bytes(),
    )?;
    println!(
        "wrote {}, {}, {}",
        json_path.display(),
        sensor_out.display(),
        hist.display()
    );
    if !a.no_strips {
        write_adjusted_strips(
            project,
            &set,
            &unknowns,
            &solution,
            &sensor,
            &sensor_out,
            a.device,
        )?;
    }
    println!("adjustment done in {:.1} s", start.elapsed().as_secs_f64());
    Ok(Outcome {
        set,
        unknowns,
        solution,
        json: doc,
    })
}

/// Before any work: the tie planes are a JSON file (made when missing), and no output is an
/// input: the project's files, the tie planes, the strips' point clouds.
fn check_outputs(project: &Project, planes: &Path, strips: bool) -> crate::Result<()> {
    if planes.is_dir() {
        return Err(crate::Error::Usage(format!(
            "--planes {}: is a folder; give the tie planes' JSON file (what `rigor planes` writes)",
            planes.display()
        )));
    }
    let out = &project.output_dir;
    let mut inputs = vec![("--planes".to_string(), planes.to_path_buf())];
    inputs.extend(crate::io::paths::strip_clouds(project, out, "point cloud"));
    let mut outputs: Vec<(String, PathBuf)> = [
        "sensor.adjusted.toml",
        "residuals_before_after.png",
        "adjustment.json",
    ]
    .iter()
    .map(|f| (format!("the adjustment's {f}"), out.join(f)))
    .collect();
    if strips {
        outputs.extend(crate::io::paths::strip_clouds(
            project,
            &out.join("adjusted"),
            "adjusted point cloud",
        ));
    }
    crate::io::paths::check_project(project, &inputs, &outputs)
}

/// Histograms of the tie-plane distances before and after.
fn residual_histogram(path: &Path, s: &Solution) -> crate::Result<()> {
    let used = || s.points.iter().filter(|p| !p.rejected);
    let before: Vec<f64> = used().map(|p| f64::from(p.before)).collect();
    let after: Vec<f64> = used().map(|p| f64::from(p.after)).collect();
    histogram(
        path,
        "Distance of plane points from their tie plane",
        "distance along the plane normal (m)",
        &[("before adjustment", &before), ("after adjustment", &after)],
        60,
    )
}

/// Re-georeferences every strip with the adjusted sensor and the strip's corrections, with
/// post-adjustment σ, `plane_id` and `residual`, into <output dir>/adjusted/. A delivered
/// strip's records are kept, x, y, z re-computed from their recovered observations.
fn write_adjusted_strips(
    project: &Project,
    set: &TieSet,
    u: &Unknowns,
    s: &Solution,
    sensor: &Sensor,
    sensor_file: &Path,
    device: Option<DeviceChoice>,
) -> Result<()> {
    let dir = project.output_dir.join("adjusted");
    crate::io::journal::create_dir_all(&dir)?;
    for (k, strip) in project.strips.iter().enumerate() {
        let ext = if project
            .output_dir
            .join(format!("{}.las", strip.name))
            .is_file()
        {
            "las"
        } else {
            "laz"
        };
        let mut tags: Vec<(u64, i32, f32)> = set
            .points
            .iter()
            .zip(&s.points)
            .filter(|(p, _)| p.strip as usize == k)
            .map(|(p, r)| {
                let id = set.planes[p.plane as usize].id as i32;
                (
                    u64::from(p.index),
                    if r.rejected { -2 } else { id },
                    r.after,
                )
            })
            .collect();
        tags.sort_by_key(|t| t.0);
        tags.dedup_by_key(|t| t.0);
        let adjustment = Arc::new(StripAdjustment {
            trajectory_correction: TrajectoryCorrection {
                times: u.timeline.knots[k].clone(),
                values: s.knots[k].clone(),
            },
            parameter_covariance: Some(ParameterCovariance::WithStrip(Box::new(strip_covariance(
                sensor, u, s, k,
            )))),
            tags,
        });
        let output = dir.join(format!("{}.{ext}", strip.name));
        let observations = match &strip.source {
            StripSource::Observations(o) => o.clone(),
            StripSource::Delivered { points, gps_week } => {
                let job = TpuJob {
                    points: points.clone(),
                    trajectory: strip.trajectory.clone(),
                    accuracy: strip.accuracy.clone(),
                    // Recovered with the calibration the points were made with.
                    sensor: project.sensor.clone(),
                    gps_week: *gps_week,
                    crs: None,
                    max_along_track: None,
                    output,
                };
                let rewrite = Rewrite {
                    block: Some(BlockStrip {
                        name: &strip.name,
                        project_file: &project.path,
                        project_crs: &project.crs,
                    }),
                    adjusted: Some((sensor_file, &adjustment)),
                };
                super::progress::with_bar(
                    &format!("adjusted {}", strip.name),
                    "points",
                    |progress| run_rewrite(&job, &rewrite, progress),
                )?;
                println!(
                    "wrote {} (delivered records, adjusted)",
                    job.output.display()
                );
                continue;
            }
        };
        let job = GeorefJob {
            trajectory: Some(strip.trajectory.clone()),
            accuracy: strip.accuracy.clone(),
            observations,
            sensor: Some(sensor_file.to_path_buf()),
            crs: set.frame.crs.clone(),
            output,
            strip_id: (k + 1) as u16,
            uncertainty: true,
            precision_map: None,
            device: DeviceChoice::resolve(device)?,
            adjustment: Some(adjustment),
            scale: None,
        };
        super::progress::with_bar(&format!("adjusted {}", strip.name), "pulses", |progress| {
            georef_run(&job, progress)
        })?;
        println!("wrote {}", job.output.display());
    }
    Ok(())
}

/// Simulates the planned block, extracts its planes and predicts the parameters' σ from one
/// linearisation (a-priori σ0 = 1): what the block will determine, before flying.
fn pre_analysis(a: &Args) -> Result<()> {
    let path = a.output.as_ref().map_or_else(
        || PathBuf::from("pre_analysis.json"),
        |d| d.join("pre_analysis.json"),
    );
    if let Some(d) = &a.output {
        super::simulate::check_block_output(a.config.as_deref(), d)?;
    }
    if let Some(c) = &a.config {
        crate::io::paths::check_distinct(&[("--config", c)], &[("the prediction", &path)])?;
    }
    let cfg = super::simulate::config(None, a.config.as_deref())?;
    let (dir, temporary) = match &a.output {
        Some(d) => (d.clone(), false),
        // Hidden and named after this process, so that a later run sweeps it after a SIGKILL.
        None => (
            crate::io::temps::create_folder(&std::env::temp_dir(), "rigor-pre-analysis")?,
            true,
        ),
    };
    let result = (|| -> Result<serde_json::Value> {
        super::simulate::simulate(cfg, &dir)?;
        let project = Project::load(&dir.join("project.toml"))?;
        let args = Args {
            no_strips: true,
            max_iterations: 1,
            snooping: a.snooping,
            estimate: a.estimate.clone(),
            trajectory_correlation: a.trajectory_correlation,
            strip_corrections: a.strip_corrections.clone(),
            knot_spacing: a.knot_spacing,
            ..Args::for_project(project.path.clone(), a.device)
        };
        let o = adjust_project(&project, &args)?;
        Ok(prediction(&o))
    })();
    if temporary {
        crate::io::temps::remove_folder(&dir);
    }
    let doc = result?;
    write_atomic(
        &path,
        serde_json::to_string_pretty(&doc)
            .map_err(|e| crate::Error::Internal(e.to_string()))?
            .as_bytes(),
    )?;
    println!(
        "{:<28} {:>14} {:>10}  determinability",
        "parameter", "predicted σ", "σ/prior"
    );
    for d in doc["parameters"].as_array().into_iter().flatten() {
        println!(
            "{:<28} {:>14.6} {:>10.3}  {}",
            d["parameter"].as_str().unwrap_or(""),
            d["predicted_sigma"].as_f64().unwrap_or(f64::NAN),
            d["posterior_to_prior"].as_f64().unwrap_or(f64::NAN),
            d["reason"].as_str().unwrap_or("")
        );
    }
    println!("wrote {}", path.display());
    Ok(())
}

/// The predicted σ (a-priori σ0 = 1) and determinability of every unknown.
fn prediction(o: &Outcome) -> serde_json::Value {
    let s = &o.solution;
    let n = s.x.len();
    let det = o.json["determinability"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let params: Vec<serde_json::Value> = o
        .unknowns
        .list
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let unit = k.unit();
            let sigma = s.cofactor[i * n + i].max(0.0).sqrt();
            json!({
                "parameter": det.get(i).map(|d| d["parameter"].clone()).unwrap_or_default(),
                "unit": unit.suffix().trim_start_matches('_'),
                "predicted_sigma": unit.report(sigma),
                "prior_sigma": unit.report(k.prior_sigma),
                "posterior_to_prior": sigma / k.prior_sigma,
                "reason": det.get(i).map(|d| d["reason"].clone()).unwrap_or_default(),
            })
        })
        .collect();
    json!({
        "about": "pre-analysis: predicted 1σ of each estimated parameter for the planned block (a-priori σ0 = 1, one linearisation of a simulated block)",
        "parameters": params,
        "correlations": o.json["correlations"],
        "diversity": o.json["diversity"],
        "tie_planes": o.set.planes.len(),
        "plane_points": o.set.points.len(),
    })
}
