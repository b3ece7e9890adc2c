//! The block adjustment of a project with all its outputs (`rigor adjust`), and the
//! pre-analysis of a planned block.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_json::{Map, json};

use super::planes::PlanesParams;
use super::simulate::{check_block_output, config, simulate};
use super::{Reporter, with_progress};
use crate::adjust::gauss_helmert::Solution;
use crate::adjust::gauss_helmert::{Block, check_tie_set, drive};
use crate::adjust::partition::{self, Remote};
use crate::adjust::report::{adjusted_sensor, strip_covariance_at, strip_knot_covariance, to_json};
use crate::adjust::timeline::{CorrectionModel, ErrorCounted};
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
use crate::uncertainty::propagate::KnotCovariance;
use crate::{Error, Result};

/// How to adjust a block.
#[derive(Debug, Clone)]
pub struct AdjustParams {
    /// Tie planes (default: `<output dir>/planes.json`, extracted first when missing).
    pub planes: Option<PathBuf>,
    /// Where strips are georeferenced and the normal equations accumulated.
    pub device: Option<DeviceChoice>,
    /// Write the adjusted strips into `<output dir>/adjusted/`.
    pub write_strips: bool,
    /// Most iterations (1 to 100).
    pub max_iterations: usize,
    /// Data-snooping threshold on normalised residuals (≥ 2).
    pub snooping: f64,
    /// Correlation time of the trajectory's errors (s; default: the project's).
    pub trajectory_correlation: Option<f64>,
    /// How strip corrections vary in time (default: the project's).
    pub strip_corrections: Option<CorrectionModel>,
    /// Gauss-Markov knot spacing (s; default: the project's, else automatic).
    pub knot_spacing: Option<f64>,
    /// What the covariance counts of the trajectory error (default: the project's, else
    /// [`ErrorCounted::default_for`] the correction model).
    pub covariance_trajectory_error: Option<ErrorCounted>,
    /// Parameters to estimate (default: the project's `[adjust] estimate`).
    pub estimate: Option<Vec<String>>,
    /// Plane points per partition (default: the project's `partition_points`, else
    /// [`crate::adjust::gauss_helmert::PARTITION_POINTS`]).
    pub partition_points: Option<usize>,
}

impl Default for AdjustParams {
    fn default() -> Self {
        AdjustParams {
            planes: None,
            device: None,
            write_strips: true,
            max_iterations: 12,
            snooping: 3.5,
            trajectory_correlation: None,
            strip_corrections: None,
            knot_spacing: None,
            covariance_trajectory_error: None,
            estimate: None,
            partition_points: None,
        }
    }
}

/// A pre-analysis: the planned block and how it would be adjusted.
#[derive(Debug, Clone)]
pub struct PreAnalysisParams {
    /// The planned block as a sim.toml.
    pub config: PathBuf,
    /// Where the simulated block and the prediction go (default: a temporary folder, and
    /// `./pre_analysis.json`).
    pub output: Option<PathBuf>,
    /// The adjustment's options (`write_strips` and `max_iterations` are overridden).
    pub adjust: AdjustParams,
}

/// Before any work: a typo must not silently adjust one unknown fewer.
fn check_estimate<'a>(names: impl IntoIterator<Item = &'a String>) -> Result<()> {
    for name in names {
        if !crate::project::PARAMETERS.contains(&name.as_str()) {
            return Err(Error::Usage(format!(
                "--estimate: unknown parameter \"{name}\"{}: the parameters are {}",
                crate::project::did_you_mean(name),
                crate::project::PARAMETERS.join(", ")
            )));
        }
    }
    Ok(())
}

/// Everything an adjustment run produced.
pub struct Outcome {
    pub set: TieSet,
    pub unknowns: Unknowns,
    pub solution: Solution,
    pub json: serde_json::Value,
}

fn settings(a: &AdjustParams, project: &Project) -> Result<Settings> {
    if !(1..=100).contains(&a.max_iterations) {
        return Err(Error::Usage(format!(
            "--max-iterations {}: expected 1 to 100",
            a.max_iterations
        )));
    }
    if !(a.snooping.is_finite() && a.snooping >= 2.0) {
        return Err(Error::Usage(format!(
            "--snooping {}: expected a threshold ≥ 2 (3.5 is usual)",
            a.snooping
        )));
    }
    let tau = a
        .trajectory_correlation
        .unwrap_or(project.adjust.trajectory_correlation_s);
    if !(tau.is_finite() && tau >= 0.0) {
        return Err(Error::Usage(format!(
            "--trajectory-correlation {tau}: expected a correlation time in seconds, ≥ 0 (0: errors independent per point)"
        )));
    }
    let partition_points = a
        .partition_points
        .or(project.adjust.partition_points)
        .unwrap_or(crate::adjust::gauss_helmert::PARTITION_POINTS);
    if partition_points == 0 {
        return Err(Error::Usage(
            "partition_points 0: expected a count of plane points ≥ 1".into(),
        ));
    }
    Ok(Settings {
        max_iterations: a.max_iterations,
        snooping: a.snooping,
        trajectory_correlation_s: tau,
        partition_points,
        ..Settings::default()
    })
}

/// The adjustment of a project, with all its outputs.
pub fn adjust_project(
    project: &Project,
    a: &AdjustParams,
    reporter: &dyn Reporter,
) -> Result<Outcome> {
    adjust_project_on(project, a, reporter, None)
}

/// [`adjust_project`] with the iterations' partitions on other machines (`remote`, which
/// loads them from `<output dir>/.units/partitions/`; removed afterwards), or in this process
/// (None).
pub fn adjust_project_on(
    project: &Project,
    a: &AdjustParams,
    reporter: &dyn Reporter,
    remote: Option<&mut dyn Remote>,
) -> Result<Outcome> {
    let start = std::time::Instant::now();
    check_estimate(a.estimate.iter().flatten())?;
    let out = &project.output_dir;
    let planes = a.planes.clone().unwrap_or_else(|| out.join("planes.json"));
    check_outputs(project, &planes, a.write_strips)?;
    // Before any work: the options that pick the unknowns.
    let model = a
        .strip_corrections
        .unwrap_or(project.adjust.strip_corrections);
    let settings = settings(a, project)?;
    let knot_spacing = a.knot_spacing.or(project.adjust.knot_spacing_s);
    crate::adjust::timeline::check_settings(
        model,
        knot_spacing,
        settings.trajectory_correlation_s,
    )?;
    let counted = a
        .covariance_trajectory_error
        .or(project.adjust.covariance_trajectory_error)
        .unwrap_or_else(|| ErrorCounted::default_for(model));
    counted.check(model)?;
    if !planes.is_file() {
        reporter.message(&format!(
            "{} missing: extracting planes first",
            planes.display()
        ));
        let o = super::planes::extract_planes(
            project,
            &PlanesParams {
                output: Some(planes.clone()),
                device: a.device,
                ..PlanesParams::default()
            },
            reporter,
        )?;
        reporter.message(&format!(
            "{}wrote {} ({:.1} s)",
            o.report,
            o.planes_file.display(),
            o.seconds
        ));
    }
    let mut set = TieSet::load(project, &planes, &|s| {
        reporter.message(&format!("gathering plane points of {s}"))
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
            knot_residual: counted == ErrorCounted::KnotResidual,
        },
    )?;
    let sensor = Sensor::load(&project.sensor)?;
    let patches = set.control_patch_count();
    reporter.message(&format!(
        "adjusting {} plane points of {} tie planes and {} control patches ({} with control) in {} strips: {} unknowns",
        set.points.len(),
        set.planes.len() - patches,
        patches,
        set.control_count(),
        strip_names.len(),
        unknowns.len()
    ));
    let constant = unknowns.timeline.model == CorrectionModel::Constant;
    if !constant {
        let knots: usize = unknowns.timeline.knots.iter().map(Vec::len).sum();
        reporter.message(&format!(
            "strip corrections: {}, {knots} knots in {} strips",
            unknowns.timeline.model.name(),
            strip_names.len()
        ));
    }
    let progress = |it: usize, s0: f64| reporter.message(&format!("iteration {it}: σ̂0 = {s0:.3}"));
    let solution = match remote {
        Some(remote) => solve_remote(
            project, &set, &sensor, &unknowns, &settings, remote, &progress, reporter,
        )?,
        None => {
            let mut accumulator = accumulator(a, reporter)?;
            adjust(
                &set,
                &sensor,
                &unknowns,
                &settings,
                &mut *accumulator,
                &progress,
            )?
        }
    };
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
            .map_err(|e| Error::Internal(e.to_string()))?
            .as_bytes(),
    )?;
    reporter.message(&format!(
        "wrote {}, {}, {}",
        json_path.display(),
        sensor_out.display(),
        hist.display()
    ));
    let outcome = Outcome {
        set,
        unknowns,
        solution,
        json: doc,
    };
    if a.write_strips {
        for k in 0..project.strips.len() {
            let spec = adjusted_strip_spec(&outcome, &sensor, &sensor_out, k)?;
            write_adjusted_strip(project, &spec, a.device, reporter)?;
        }
    }
    reporter.message(&format!(
        "adjustment done in {:.1} s",
        start.elapsed().as_secs_f64()
    ));
    Ok(outcome)
}

/// Where pass A runs in this process: the GPU when there is one.
fn accumulator(a: &AdjustParams, reporter: &dyn Reporter) -> Result<Box<dyn Accumulator>> {
    Ok(
        match crate::gpu::Gpu::for_choice(DeviceChoice::resolve(a.device)?)? {
            Some(gpu) => {
                reporter.message(&format!(
                    "accumulating the normal equations on {}",
                    gpu.info.name
                ));
                Box::new(GpuAccumulator::new(gpu)?)
            }
            None => Box::new(CpuAccumulator),
        },
    )
}

/// The iterations with the partitions on other machines: the partitions written to
/// `<output dir>/.units/partitions/` for them to load, removed when done (or failed).
#[allow(clippy::too_many_arguments)]
fn solve_remote(
    project: &Project,
    set: &TieSet,
    sensor: &Sensor,
    unknowns: &Unknowns,
    settings: &Settings,
    remote: &mut dyn Remote,
    progress: &dyn Fn(usize, f64),
    reporter: &dyn Reporter,
) -> Result<Solution> {
    check_tie_set(set, unknowns)?;
    let dir = super::units::units_dir(project).join("partitions");
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    }
    crate::io::journal::create_dir_all(&dir)?;
    let mut run = || -> Result<Solution> {
        let mut files = Vec::new();
        for (k, leaf) in partition::leaves(set, sensor, unknowns, settings)
            .iter()
            .enumerate()
        {
            let file = dir.join(format!("partition_{k:05}.bin"));
            leaf.save(&file)?;
            files.push(file);
        }
        reporter.message(&format!(
            "{} partitions of about {} plane points on the workers",
            files.len(),
            settings.partition_points
        ));
        remote.start(&files)?;
        drive(&Block::of(set), unknowns, settings, remote, progress)
    };
    let solution = run();
    let removed = std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e));
    let solution = solution?;
    removed?;
    Ok(solution)
}

/// Before any work: the tie planes are a JSON file (made when missing), and no output is an
/// input: the project's files, the tie planes, the strips' point clouds.
fn check_outputs(project: &Project, planes: &Path, strips: bool) -> Result<()> {
    if planes.is_dir() {
        return Err(Error::Usage(format!(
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
fn residual_histogram(path: &Path, s: &Solution) -> Result<()> {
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

/// What writing one adjusted strip needs of an adjustment: plain values, so that another
/// process (`rigor run-unit`) can write the strip.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdjustedStripSpec {
    /// The strip's index in the project.
    pub strip: usize,
    /// The strip's corrections at its knots (GPS time; ΔN, ΔE, ΔD m, Δroll, Δpitch, Δheading
    /// rad).
    pub knot_times: Vec<f64>,
    pub knot_values: Vec<[f64; 6]>,
    /// The joint covariance of the calibration and the strip's corrections, row by row:
    /// 15 × 15 for a strip of one knot, else one 21 × 21 block per knot interval
    /// (calibration, the left knot's corrections, the right knot's;
    /// [`crate::adjust::report::strip_knot_covariance`]).
    pub covariance: Vec<f64>,
    /// (LAS point index, tie plane id or -2 for a blunder, residual m), by index.
    pub tags: Vec<(u64, i32, f32)>,
    /// The adjusted sensor file.
    pub sensor_file: PathBuf,
    /// The CRS of the adjustment's frame.
    pub crs: String,
}

/// Strip `k`'s part of the adjustment `o` (`sensor`: the sensor it started from;
/// `sensor_file`: the adjusted one written).
pub fn adjusted_strip_spec(
    o: &Outcome,
    sensor: &Sensor,
    sensor_file: &Path,
    k: usize,
) -> Result<AdjustedStripSpec> {
    let (set, u, s) = (&o.set, &o.unknowns, &o.solution);
    if k >= u.timeline.knots.len() {
        return Err(Error::Internal(format!("no strip {k} in the adjustment")));
    }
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
    let covariance = match strip_knot_covariance(sensor, u, s, k)? {
        Some(kc) => kc
            .intervals()
            .iter()
            .flat_map(|c| (0..441).map(|i| c[(i / 21, i % 21)]))
            .collect(),
        None => {
            let c = strip_covariance_at(sensor, u, s, k, 0)?;
            (0..225).map(|i| c[(i / 15, i % 15)]).collect()
        }
    };
    Ok(AdjustedStripSpec {
        strip: k,
        knot_times: u.timeline.knots[k].clone(),
        knot_values: s.knots[k].clone(),
        covariance,
        tags,
        sensor_file: sensor_file.to_path_buf(),
        crs: set.frame.crs.to_string(),
    })
}

/// Re-georeferences the project's strip `spec.strip` with the adjusted sensor and the strip's
/// corrections, with post-adjustment σ, `plane_id` and `residual`, into
/// `<output dir>/adjusted/`; returns the file written. A delivered strip's records are kept,
/// x, y, z re-computed from their recovered observations.
pub fn write_adjusted_strip(
    project: &Project,
    spec: &AdjustedStripSpec,
    device: Option<DeviceChoice>,
    reporter: &dyn Reporter,
) -> Result<PathBuf> {
    let k = spec.strip;
    let strip = project
        .strips
        .get(k)
        .ok_or_else(|| Error::Internal(format!("no strip {k} in {}", project.path.display())))?;
    let intervals = spec.knot_times.len().saturating_sub(1);
    let expected = if intervals == 0 { 225 } else { 441 * intervals };
    if spec.covariance.len() != expected || spec.knot_times.len() != spec.knot_values.len() {
        return Err(Error::Internal(format!(
            "strip {}'s adjustment: {} covariance values ({expected} expected), {} knot times for {} values",
            strip.name,
            spec.covariance.len(),
            spec.knot_times.len(),
            spec.knot_values.len()
        )));
    }
    let crs: crate::crs::Crs = spec
        .crs
        .parse()
        .map_err(|e| Error::Internal(format!("the adjustment's CRS {:?}: {e}", spec.crs)))?;
    let sensor_file = spec.sensor_file.as_path();
    let dir = project.output_dir.join("adjusted");
    crate::io::journal::create_dir_all(&dir)?;
    let ext = if project
        .output_dir
        .join(format!("{}.las", strip.name))
        .is_file()
    {
        "las"
    } else {
        "laz"
    };
    let parameter_covariance = if intervals == 0 {
        ParameterCovariance::WithStrip(Box::new(nalgebra::SMatrix::<f64, 15, 15>::from_row_slice(
            &spec.covariance,
        )))
    } else {
        ParameterCovariance::WithKnots(Box::new(KnotCovariance::new(
            spec.knot_times.clone(),
            spec.covariance
                .chunks_exact(441)
                .map(nalgebra::SMatrix::<f64, 21, 21>::from_row_slice)
                .collect(),
        )?))
    };
    let adjustment = Arc::new(StripAdjustment {
        trajectory_correction: TrajectoryCorrection {
            times: spec.knot_times.clone(),
            values: spec.knot_values.clone(),
        },
        parameter_covariance: Some(parameter_covariance),
        tags: spec.tags.clone(),
    });
    let output = dir.join(format!("{}.{ext}", strip.name));
    crate::io::paths::check_project(
        project,
        &[],
        &[(
            format!("strip {}'s adjusted point cloud", strip.name),
            output.clone(),
        )],
    )?;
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
            with_progress(
                reporter,
                &format!("adjusted {}", strip.name),
                "points",
                |progress| run_rewrite(&job, &rewrite, progress),
            )?;
            reporter.message(&format!(
                "wrote {} (delivered records, adjusted)",
                job.output.display()
            ));
            return Ok(job.output);
        }
    };
    let job = GeorefJob {
        trajectory: Some(strip.trajectory.clone()),
        accuracy: strip.accuracy.clone(),
        observations,
        sensor: Some(sensor_file.to_path_buf()),
        crs,
        output,
        strip_id: (k + 1) as u16,
        uncertainty: true,
        precision_map: None,
        device: DeviceChoice::resolve(device)?,
        adjustment: Some(adjustment),
        scale: None,
    };
    with_progress(
        reporter,
        &format!("adjusted {}", strip.name),
        "pulses",
        |progress| georef_run(&job, progress),
    )?;
    reporter.message(&format!("wrote {}", job.output.display()));
    Ok(job.output)
}

/// Simulates the planned block, extracts its planes and predicts the parameters' σ from one
/// linearisation (a-priori σ0 = 1): what the block will determine, before flying. Writes the
/// prediction to `<output>/pre_analysis.json` (without `output`: `./pre_analysis.json`, the
/// block in a temporary folder removed afterwards) and returns it with its path.
pub fn pre_analysis(
    p: &PreAnalysisParams,
    reporter: &dyn Reporter,
) -> Result<(PathBuf, serde_json::Value)> {
    check_estimate(p.adjust.estimate.iter().flatten())?;
    let path = p.output.as_ref().map_or_else(
        || PathBuf::from("pre_analysis.json"),
        |d| d.join("pre_analysis.json"),
    );
    if let Some(d) = &p.output {
        check_block_output(Some(&p.config), d)?;
    }
    crate::io::paths::check_distinct(&[("--config", &p.config)], &[("the prediction", &path)])?;
    let cfg = config(None, Some(&p.config))?;
    let (dir, temporary) = match &p.output {
        Some(d) => (d.clone(), false),
        // Hidden and named after this process, so that a later run sweeps it after a SIGKILL.
        None => (
            crate::io::temps::create_folder(&std::env::temp_dir(), "rigor-pre-analysis")?,
            true,
        ),
    };
    let result = (|| -> Result<serde_json::Value> {
        simulate(cfg, &dir, reporter)?;
        let project = Project::load(&dir.join("project.toml"))?;
        let params = AdjustParams {
            write_strips: false,
            max_iterations: 1,
            ..p.adjust.clone()
        };
        let o = adjust_project(&project, &params, reporter)?;
        Ok(prediction(&o))
    })();
    if temporary {
        crate::io::temps::remove_folder(&dir);
    }
    let doc = result?;
    write_atomic(
        &path,
        serde_json::to_string_pretty(&doc)
            .map_err(|e| Error::Internal(e.to_string()))?
            .as_bytes(),
    )?;
    Ok((path, doc))
}

/// The predicted σ (a-priori σ0 = 1) and determinability of every unknown.
fn prediction(o: &Outcome) -> serde_json::Value {
    let s = &o.solution;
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
            let sigma = s.cofactor.variance(i).max(0.0).sqrt();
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
