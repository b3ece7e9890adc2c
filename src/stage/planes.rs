//! Plane extraction and matching of a block (`rigor planes`): planar patches per strip,
//! linked across strips into tie planes, written as planes.json. Strips without a point cloud
//! are georeferenced (or, delivered, given σ) first.

use std::path::{Path, PathBuf};

use super::{Reporter, with_progress};
use crate::delivered::source::{block_crs_of, time_match};
use crate::delivered::tpu::{BlockStrip, Rewrite, TpuJob, run_rewrite};
use crate::gpu::{DeviceChoice, Gpu, GpuMoments};
use crate::io::atomic::write_atomic;
use crate::planes::extract::auto_cell_size;
use crate::planes::{
    ExtractConfig, MatchConfig, StripInfo, extract_strip_on, match_block,
    matching::trajectory_direction, origin_of, read_control_outlines, read_control_planes,
    read_points_at, read_strip, write_with_plane_ids,
};
use crate::project::{Project, StripSource};
use crate::trajectory::Trajectory;
use crate::{Error, Result};

/// How to extract a block's planes.
#[derive(Debug, Clone, Default)]
pub struct PlanesParams {
    /// Where to write the tie planes (default: `<output dir>/planes.json`).
    pub output: Option<PathBuf>,
    /// Take `<dir>/<strip>.laz` or `.las` as they are instead of the project's output folder.
    pub las: Option<PathBuf>,
    /// Where strips that need georeferencing and the cells' moments are computed.
    pub device: Option<DeviceChoice>,
    /// Also write every strip again here with a `plane_id` extra dimension.
    pub write_las: Option<PathBuf>,
    /// Cell edge in metres (default: from the point density, ~12 points per cell).
    pub cell: Option<f64>,
}

/// Where [`prepare`] left a block: its strips' point clouds and where the planes go.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Prepared {
    /// Each strip's point cloud, in block order.
    pub files: Vec<PathBuf>,
    pub planes_file: PathBuf,
    /// The block's local origin (the first strip's LAS offset).
    pub origin: [f64; 3],
}

/// One strip's part of the extraction ([`strip_patches`]).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct StripPatches {
    pub info: StripInfo,
    /// The flight direction from the trajectory, when it has one.
    pub direction: Option<[f64; 2]>,
    pub patches: Vec<crate::planes::extract::Patch>,
    /// Each patch's mean GPS time (s; NaN without times).
    pub patch_times: Vec<f64>,
    /// The cell edge used (m).
    pub cell_m: f64,
    /// Time of the extraction itself (s).
    pub seconds: f64,
}

/// What [`extract_planes`] found and wrote.
#[derive(Debug, Clone)]
pub struct PlanesOutcome {
    /// The tie planes' JSON file.
    pub planes_file: PathBuf,
    /// Each strip's point cloud, in block order.
    pub strip_files: Vec<PathBuf>,
    pub tie_planes: usize,
    /// One strip's planes on a control plane ([`crate::planes::BlockPlanes::control_patches`]).
    pub control_patches: usize,
    pub patches: usize,
    /// Points read from all strips.
    pub points: usize,
    /// The cell edge used (m).
    pub cell_m: f64,
    /// The diversity report, as `rigor planes` prints it.
    pub report: String,
    pub seconds: f64,
}

/// An input of strip `s` (or the project's sensor) modified after `file` was written: then
/// `file` was made from other inputs.
fn stale_against(project: &Project, s: &crate::project::Strip, file: &Path) -> Option<PathBuf> {
    let written = std::fs::metadata(file).and_then(|m| m.modified()).ok()?;
    let mut inputs = vec![project.sensor.clone(), s.trajectory.clone()];
    inputs.extend(s.accuracy.clone());
    inputs.push(match &s.source {
        StripSource::Observations(o) => o.clone(),
        StripSource::Delivered { points, .. } => points.clone(),
    });
    inputs.into_iter().find(|i| {
        std::fs::metadata(i)
            .and_then(|m| m.modified())
            .is_ok_and(|m| m > written)
    })
}

/// A strip's point cloud must hold that strip's pulses: its GPS times within the span of the
/// strip's observations (another strip's file has other times).
fn check_span(s: &crate::project::Strip, file: &Path, span: Option<(f64, f64)>) -> Result<()> {
    let (StripSource::Observations(obs), Some((a, b))) = (&s.source, span) else {
        return Ok(());
    };
    let Some((x, y)) = crate::observations::summarize(obs)?.span else {
        return Ok(());
    };
    // Half a microsecond: GPS time in LAS is a double of the same seconds.
    if a < x - 5e-7 || b > y + 5e-7 {
        return Err(Error::file(
            file,
            format!(
                "holds points from {a:.6} s to {b:.6} s, but strip {}'s observations {} span {x:.6} s to {y:.6} s: it is another strip's point cloud, or made from other observations; delete it so that `rigor planes` georeferences the strip again",
                s.name,
                obs.display()
            ),
        ));
    }
    Ok(())
}

fn existing(dir: &Path, name: &str) -> Option<PathBuf> {
    ["laz", "las"]
        .iter()
        .map(|e| dir.join(format!("{name}.{e}")))
        .find(|p| p.is_file())
}

/// A delivered strip's points with σ into `<dir>/<name>.laz`: every record, field and VLR
/// kept, σ added (`rigor tpu`, with the block's checks: its CRS the project's, every point
/// inside its trajectory).
pub fn delivered_with_sigma(
    project: &Project,
    s: &crate::project::Strip,
    dir: &Path,
    reporter: &dyn Reporter,
) -> Result<PathBuf> {
    let StripSource::Delivered { points, gps_week } = &s.source else {
        return Err(Error::Internal(format!(
            "strip {} is not delivered",
            s.name
        )));
    };
    let job = TpuJob {
        points: points.clone(),
        trajectory: s.trajectory.clone(),
        accuracy: s.accuracy.clone(),
        sensor: project.sensor.clone(),
        gps_week: *gps_week,
        crs: None,
        max_along_track: None,
        output: dir.join(format!("{}.laz", s.name)),
    };
    let rewrite = Rewrite {
        block: Some(BlockStrip {
            name: &s.name,
            project_file: &project.path,
            project_crs: &project.crs,
        }),
        adjusted: None,
    };
    let report = with_progress(reporter, &format!("σ {}", s.name), "points", |progress| {
        run_rewrite(&job, &rewrite, progress)
    })?;
    let psi = &report.along_track;
    reporter.message(&format!(
        "delivered {} → {}: {} points with σ; along-track angle ψ {:+.6}° ± {:.6}° ({:+.6}° … {:+.6}°)",
        points.display(),
        job.output.display(),
        report.points,
        psi.mean_deg,
        psi.std_deg,
        psi.min_deg,
        psi.max_deg
    ));
    Ok(job.output)
}

/// Before any extraction: checks the project and the outputs, georeferences (or gives σ to)
/// the strips without a current point cloud; returns where everything is.
pub fn prepare(project: &Project, a: &PlanesParams, reporter: &dyn Reporter) -> Result<Prepared> {
    if let Err(e) = project
        .crs
        .require_metric_projected("plane extraction (it grids the ground)")
    {
        return Err(Error::file(&project.path, format!("field 'crs': {e}")));
    }
    if let Some(c) = a.cell
        && !(0.2..=50.0).contains(&c)
    {
        return Err(Error::Usage(format!("--cell {c}: expected 0.2 to 50 m")));
    }
    let dir = a.las.clone().unwrap_or_else(|| project.output_dir.clone());
    let out = a
        .output
        .clone()
        .unwrap_or_else(|| project.output_dir.join("planes.json"));
    // Before any work: the tie planes go to a JSON file that is none of the inputs, nor a
    // strip's point cloud.
    crate::io::paths::check_extension("-o", &out, "the tie planes as JSON", &["json"])?;
    let mut outputs = vec![("-o".to_string(), out.clone())];
    if let Some(w) = &a.write_las {
        outputs.extend(crate::io::paths::strip_clouds(
            project,
            w,
            "point cloud with plane_id (--write-las)",
        ));
    }
    crate::io::paths::check_project(
        project,
        &crate::io::paths::strip_clouds(project, &dir, "point cloud"),
        &outputs,
    )?;
    let mut files = Vec::new();
    let mut first_crs: Option<(String, crate::crs::Crs)> = None;
    for (i, s) in project.strips.iter().enumerate() {
        if let Some(points) = s.delivered() {
            // Before anything is written: a delivered strip stays in its own CRS.
            block_crs_of(points, &s.name, &project.crs, &project.path)?;
        }
        if let Some(p) = existing(&dir, &s.name) {
            match stale_against(project, s, &p) {
                Some(newer) if a.las.is_none() => {
                    reporter.message(&format!(
                        "{} is older than {}: georeferencing strip {} again",
                        p.display(),
                        newer.display(),
                        s.name
                    ));
                }
                stale => {
                    if let Some(newer) = stale {
                        reporter.warning(&format!(
                            "{} is older than {}, and --las uses it as it is",
                            p.display(),
                            newer.display()
                        ));
                    }
                    // Its CRS must be the project's (any one UTM zone for crs = "utm").
                    let crs = block_crs_of(&p, &s.name, &project.crs, &project.path)?;
                    if let Some((first, c)) = &first_crs
                        && *c != crs
                    {
                        return Err(Error::file(
                            &p,
                            format!(
                                "strip {}'s point cloud is in {} but strip {first}'s is in {}: a block's strips share one CRS; delete the files that are not the project's so that `rigor planes` georeferences them again",
                                s.name,
                                crs.name(),
                                c.name()
                            ),
                        ));
                    }
                    first_crs.get_or_insert((s.name.clone(), crs));
                    files.push(p);
                    continue;
                }
            }
        }
        if a.las.is_some() {
            return Err(Error::Usage(format!(
                "--las {}: no {}.laz or {}.las there",
                dir.display(),
                s.name,
                s.name
            )));
        }
        let device = DeviceChoice::resolve(a.device)?;
        let written =
            super::georef::georef_project_strip(project, i, &dir, "laz", device, reporter)?;
        files.push(written.output);
    }
    let origin = origin_of(&files[0])?;
    Ok(Prepared {
        files,
        planes_file: out,
        origin,
    })
}

/// Extracts the planes of a block (`rigor planes`): [`prepare`], [`strip_patches`] strip
/// after strip (the first one sets the automatic cell size), [`match_strips`].
pub fn extract_planes(
    project: &Project,
    a: &PlanesParams,
    reporter: &dyn Reporter,
) -> Result<PlanesOutcome> {
    let start = std::time::Instant::now();
    let prepared = prepare(project, a, reporter)?;
    let mut gpu = moments_device(a.device, reporter)?;
    // Strip after strip: read, extract, keep the patches and what matching needs; the points
    // go before the next strip is read, so memory follows the largest strip, not the block.
    let mut strips: Vec<StripPatches> = Vec::new();
    let mut cell = a.cell;
    for i in 0..project.strips.len() {
        let s = strip_patches(project, i, &prepared, cell, gpu.as_mut())?;
        cell = Some(s.cell_m);
        strips.push(s);
    }
    let mut o = match_strips(project, a, &prepared, strips, reporter)?;
    o.seconds = start.elapsed().as_secs_f64();
    Ok(o)
}

/// The GPU for the cells' moments, when the device choice gives one.
pub fn moments_device(
    device: Option<DeviceChoice>,
    reporter: &dyn Reporter,
) -> Result<Option<GpuMoments>> {
    let gpu = Gpu::for_choice(DeviceChoice::resolve(device)?)?
        .map(GpuMoments::with_default_chunk)
        .transpose()?;
    if let Some(g) = &gpu {
        reporter.message(&format!("cell moments on {}", g.gpu().info.name));
    }
    Ok(gpu)
}

/// Strip `i`'s patches (cell edge `cell`, or from its point density when `None`) and what
/// matching needs of it: the points themselves are gone when this returns.
pub fn strip_patches(
    project: &Project,
    i: usize,
    prepared: &Prepared,
    cell: Option<f64>,
    gpu: Option<&mut GpuMoments>,
) -> Result<StripPatches> {
    let (s, f) = match (project.strips.get(i), prepared.files.get(i)) {
        (Some(s), Some(f)) => (s, f),
        _ => {
            return Err(Error::Internal(format!(
                "no strip {i} in {}",
                project.path.display()
            )));
        }
    };
    let strip = read_strip(&s.name, f, prepared.origin)?;
    let span = strip.time_span();
    check_span(s, f, span)?;
    let t = std::time::Instant::now();
    let mut cfg = ExtractConfig::default();
    cfg.cell_m = match cell {
        Some(c) => c,
        None => auto_cell_size(&strip.xyz, &cfg),
    };
    let patches = extract_strip_on(&strip, &cfg, gpu)?;
    let seconds = t.elapsed().as_secs_f64();
    let info = StripInfo::of(&strip);
    let patch_times = strip.patch_times(&patches);
    drop(strip);
    // The flight direction from the trajectory over the strip's time span.
    let direction = if s.trajectory.is_file() {
        let t = Trajectory::load(&s.trajectory, None, None)?;
        // A delivered strip's GPS times in the trajectory's time base.
        let span = match (&s.source, span) {
            (StripSource::Delivered { points, gps_week }, Some((a, b))) => {
                let m = time_match(points, &t, *gps_week)?;
                Some((m.to_trajectory(a), m.to_trajectory(b)))
            }
            (_, span) => span,
        };
        trajectory_direction(&t, project.crs.clone(), span)
    } else {
        None
    };
    Ok(StripPatches {
        info,
        direction,
        patches,
        patch_times,
        cell_m: cfg.cell_m,
        seconds,
    })
}

/// Links the strips' patches into tie planes, reads the sampled points' coordinates and
/// writes planes.json (and, with `write_las`, the strips with `plane_id`).
pub fn match_strips(
    project: &Project,
    a: &PlanesParams,
    prepared: &Prepared,
    strips: Vec<StripPatches>,
    reporter: &dyn Reporter,
) -> Result<PlanesOutcome> {
    let start = std::time::Instant::now();
    let (files, out, origin) = (&prepared.files, &prepared.planes_file, prepared.origin);
    if strips.len() != project.strips.len() || files.len() != strips.len() {
        return Err(Error::Internal(format!(
            "{} strips' patches for the {} strips of {}",
            strips.len(),
            project.strips.len(),
            project.path.display()
        )));
    }
    let cell_m = strips.first().map_or(0.0, |s| s.cell_m);
    let secs: f64 = strips.iter().map(|s| s.seconds).sum();
    let mut infos = Vec::new();
    let mut patches = Vec::new();
    let mut directions = Vec::new();
    let mut times = Vec::new();
    for s in strips {
        if s.patch_times.len() != s.patches.len() {
            return Err(Error::Internal(format!(
                "strip {}: {} patch times for {} patches",
                s.info.name,
                s.patch_times.len(),
                s.patches.len()
            )));
        }
        infos.push(s.info);
        patches.push(s.patches);
        directions.push(s.direction);
        times.push(s.patch_times);
    }
    let strips = infos;
    let points: usize = strips.iter().map(|s| s.points).sum();
    reporter.message(&format!(
        "extracted {} patches from {} points in {:.2} s ({:.1} M points/s, cell {:.2} m)",
        patches.iter().map(Vec::len).sum::<usize>(),
        points,
        secs,
        points as f64 / secs.max(1e-9) / 1e6,
        cell_m
    ));
    let mut controls = match &project.adjust.control_planes {
        Some(p) => read_control_planes(p)?,
        None => Vec::new(),
    };
    if let Some(p) = &project.adjust.control_outlines {
        read_control_outlines(p, &mut controls)?;
    }
    let mut block = match_block(&strips, &patches, origin, controls, &MatchConfig::default());
    let counts: Vec<Vec<usize>> = patches
        .iter()
        .map(|ps| ps.iter().map(|p| p.points.len()).collect())
        .collect();
    let spans: Vec<Option<(f64, f64)>> = strips.iter().map(|s| s.span).collect();
    block.set_patch_times(&times, &counts, &spans);
    // Flight directions from the trajectories; the point cloud's long axis where a
    // trajectory is missing or has no dominant direction.
    for (i, s) in project.strips.iter().enumerate() {
        match directions[i] {
            Some(d) => block.set_flight_direction(i, d),
            None => reporter.message(&format!(
                "{}: flight direction from the point cloud's long axis (no usable trajectory {})",
                s.name,
                s.trajectory.display()
            )),
        }
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        crate::io::journal::create_dir_all(parent)?;
    }
    // The sampled points' coordinates: each strip streamed once more, only those kept.
    let mut sampled: Vec<std::collections::HashMap<u32, [f64; 3]>> = Vec::new();
    for (i, f) in files.iter().enumerate() {
        let want = block.sample_indices(i);
        let xyz = if want.is_empty() {
            Vec::new()
        } else {
            read_points_at(f, origin, &want)?
        };
        sampled.push(want.into_iter().zip(xyz).collect());
    }
    let doc = block.to_json(&|s, k| sampled[s][&k], &project.crs.to_string());
    write_atomic(
        out,
        serde_json::to_string(&doc)
            .map_err(|e| Error::Internal(e.to_string()))?
            .as_bytes(),
    )?;
    if let Some(dir) = &a.write_las {
        crate::io::journal::create_dir_all(dir)?;
        for (i, f) in files.iter().enumerate() {
            let ext = f.extension().and_then(|e| e.to_str()).unwrap_or("laz");
            let dst = dir.join(format!("{}.{ext}", strips[i].name));
            let ids = block.plane_ids(i, &patches[i], strips[i].points);
            write_with_plane_ids(f, &dst, &ids)?;
            reporter.message(&format!(
                "wrote {} ({} of {} points on tie planes or control patches)",
                dst.display(),
                ids.iter().filter(|&&k| k >= 0).count(),
                ids.len()
            ));
        }
    }
    Ok(PlanesOutcome {
        planes_file: out.clone(),
        strip_files: files.clone(),
        tie_planes: block.ties.len(),
        control_patches: block.control_patches.len(),
        patches: block.patches_per_strip.iter().sum(),
        points,
        cell_m,
        report: block.report(),
        seconds: start.elapsed().as_secs_f64(),
    })
}
