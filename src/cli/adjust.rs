//! `rigor adjust`: the block adjustment of a project (ADJUSTMENT.md), or its pre-analysis for
//! a planned block.

use std::path::PathBuf;

use anyhow::Result;

use crate::adjust::report::summary;
use crate::adjust::timeline::{CorrectionModel, ErrorCounted};
use crate::gpu::DeviceChoice;
use crate::project::Project;
use crate::stage::adjust::{AdjustParams, PreAnalysisParams, adjust_project, pre_analysis};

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
    /// What the parameters' covariance counts of the trajectory error with gauss-markov
    /// corrections: knot-residual (what the knots leave of it) or process (the whole
    /// process, conservative). Default: the project's [adjust] covariance_trajectory_error,
    /// else knot-residual under gauss-markov and process otherwise.
    #[arg(long, value_name = "WHAT")]
    covariance_trajectory_error: Option<String>,
    /// Parameters to estimate, comma-separated (default: the project's [adjust] estimate).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    estimate: Option<Vec<String>>,
    /// Plane points per partition of the iterations (default: the project's
    /// partition_points, else 65536): what one machine keeps with rigor.distributed; the
    /// result depends on it only by rounding.
    #[arg(long, value_name = "POINTS")]
    partition_points: Option<usize>,
    /// With --pre-analysis: where the simulated block and the prediction go (default: a
    /// temporary folder, removed afterwards; the prediction is printed and written to
    /// ./pre_analysis.json).
    #[arg(short, long, value_name = "DIR")]
    output: Option<PathBuf>,
}

impl Args {
    /// The stage's parameters; the model name checked before any work.
    fn params(&self) -> crate::Result<AdjustParams> {
        let strip_corrections = match &self.strip_corrections {
            Some(m) => Some(CorrectionModel::parse(m).map_err(|_| {
                crate::Error::Usage(format!(
                    "--strip-corrections {m}: expected constant, linear or gauss-markov"
                ))
            })?),
            None => None,
        };
        let covariance_trajectory_error = match &self.covariance_trajectory_error {
            Some(c) => Some(ErrorCounted::parse(c).map_err(|_| {
                crate::Error::Usage(format!(
                    "--covariance-trajectory-error {c}: expected process or knot-residual"
                ))
            })?),
            None => None,
        };
        Ok(AdjustParams {
            planes: self.planes.clone(),
            device: self.device,
            write_strips: !self.no_strips,
            max_iterations: self.max_iterations,
            snooping: self.snooping,
            trajectory_correlation: self.trajectory_correlation,
            strip_corrections,
            knot_spacing: self.knot_spacing,
            covariance_trajectory_error,
            estimate: self.estimate.clone(),
            partition_points: self.partition_points,
        })
    }
}

pub fn run(a: Args) -> Result<()> {
    let params = a.params()?;
    let terminal = super::progress::Terminal::default();
    if a.pre_analysis {
        let p = PreAnalysisParams {
            config: a.config.clone().expect("clap requires --config"),
            output: a.output.clone(),
            adjust: params,
        };
        let (path, doc) = pre_analysis(&p, &terminal)?;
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
        return Ok(());
    }
    let project = Project::load(a.project.as_deref().expect("clap requires --project"))?;
    let outcome = adjust_project(&project, &params, &terminal)?;
    print!(
        "{}",
        summary(&outcome.set, &outcome.unknowns, &outcome.solution)
    );
    Ok(())
}
