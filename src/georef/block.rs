//! Every raw strip of a block in one call (`rigor georef --project`), several at a time.
//!
//! One strip's pipeline ([`super::pipeline`]) already computes on every core, but its reader
//! and writer are one thread each and its start (trajectory load and checks) and end (the
//! final sync) leave cores idle; a second strip in flight fills those gaps. Each pipeline
//! keeps its own bounded memory, so `concurrent` strips need `concurrent` times one strip's
//! (about 120 MB). After a failure no further strip starts, the error is the first strip's in
//! block order, and the caller's journal removes every output.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use super::pipeline::{GeorefJob, GeorefReport, run as run_strip};
use crate::gpu::DeviceChoice;
use crate::project::{Project, StripSource};
use crate::{Error, Result};

/// What to georeference of a block, and how.
#[derive(Debug, Clone)]
pub struct BlockJob {
    /// Where `<strip>.laz` (or `.las`) go.
    pub output_dir: PathBuf,
    /// `"laz"` or `"las"`.
    pub extension: String,
    pub device: DeviceChoice,
    /// Strips in flight at once (at least 1).
    pub concurrent: usize,
}

/// Where a block run stands, for one progress display.
#[derive(Debug, Clone, Default)]
pub struct BlockProgress {
    /// Strips finished, and strips in the run.
    pub strips_done: usize,
    pub strips: usize,
    /// Pulses done over all strips, and the total (the strips' own counts as each starts,
    /// estimated from the file sizes before).
    pub pulses_done: u64,
    pub pulses_total: u64,
    /// Names of the strips in flight.
    pub running: Vec<String>,
}

/// The georeferencing job of the project's strip `index` (raw observations only), writing
/// `<dir>/<name>.<extension>` with point source ID `index + 1` and σ.
pub fn strip_job(
    project: &Project,
    index: usize,
    dir: &Path,
    extension: &str,
    device: DeviceChoice,
) -> Result<GeorefJob> {
    let s = &project.strips[index];
    let StripSource::Observations(observations) = &s.source else {
        return Err(Error::Internal(format!(
            "strip {} is delivered, not raw observations",
            s.name
        )));
    };
    let strip_id = u16::try_from(index + 1)
        .map_err(|_| Error::file(&project.path, "more than 65 535 strips"))?;
    Ok(GeorefJob {
        trajectory: Some(s.trajectory.clone()),
        accuracy: s.accuracy.clone(),
        observations: observations.clone(),
        sensor: Some(project.sensor.clone()),
        crs: project.crs.clone(),
        output: dir.join(format!("{}.{extension}", s.name)),
        strip_id,
        uncertainty: true,
        precision_map: None,
        device,
        adjustment: None,
        scale: None,
    })
}

/// Georeferences the project's raw strips (`indices`, block order), `job.concurrent` at a
/// time; returns each one's job and report in the same order.
pub fn run(
    project: &Project,
    indices: &[usize],
    job: &BlockJob,
    progress: &(dyn Fn(&BlockProgress) + Sync),
) -> Result<Vec<(GeorefJob, GeorefReport)>> {
    let jobs = indices
        .iter()
        .map(|&i| strip_job(project, i, &job.output_dir, &job.extension, job.device))
        .collect::<Result<Vec<_>>>()?;
    let n = jobs.len();
    // Until a strip reports its own count: a binary file's header count, else an estimate of
    // 60 bytes per CSV line.
    let estimate = |j: &GeorefJob| match crate::observations::summarize_binary(&j.observations) {
        Some(count) => count,
        None => std::fs::metadata(&j.observations).map_or(0, |m| m.len()) / 60,
    };
    let state = Mutex::new(State {
        done: vec![0; n],
        total: jobs.iter().map(estimate).collect(),
        running: vec![false; n],
        finished: 0,
    });
    let results: Vec<Mutex<Option<Result<GeorefReport>>>> =
        (0..n).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let show = |s: &State| {
        progress(&BlockProgress {
            strips_done: s.finished,
            strips: n,
            pulses_done: s.done.iter().sum(),
            pulses_total: s.total.iter().sum(),
            running: (0..n)
                .filter(|&k| s.running[k])
                .map(|k| name_of(&jobs[k]))
                .collect(),
        })
    };
    let lock = || state.lock().unwrap_or_else(|e| e.into_inner());
    std::thread::scope(|scope| {
        for _ in 0..job.concurrent.clamp(1, n.max(1)) {
            scope.spawn(|| {
                loop {
                    if failed.load(Ordering::Relaxed) {
                        return;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    if k >= n {
                        return;
                    }
                    {
                        let mut s = lock();
                        s.running[k] = true;
                        show(&s);
                    }
                    let report = run_strip(&jobs[k], &|done, total| {
                        let mut s = lock();
                        s.done[k] = done;
                        s.total[k] = total;
                        show(&s);
                    });
                    failed.fetch_or(report.is_err(), Ordering::Relaxed);
                    *results[k].lock().unwrap_or_else(|e| e.into_inner()) = Some(report);
                    let mut s = lock();
                    s.running[k] = false;
                    s.finished += 1;
                    s.total[k] = s.done[k];
                    show(&s);
                }
            });
        }
    });
    let results: Vec<_> = results
        .into_iter()
        .map(|r| r.into_inner().unwrap_or_else(|e| e.into_inner()))
        .collect();
    let mut out = Vec::with_capacity(n);
    for (j, r) in jobs.into_iter().zip(results) {
        match r {
            Some(Ok(report)) => out.push((j, report)),
            Some(Err(e)) => return Err(e),
            // Never started: a strip failed, and its error comes up in this loop.
            None => {}
        }
    }
    Ok(out)
}

struct State {
    done: Vec<u64>,
    total: Vec<u64>,
    running: Vec<bool>,
    finished: usize,
}

fn name_of(j: &GeorefJob) -> String {
    j.output
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned())
}
