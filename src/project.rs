//! The project file (FORMATS.md "Project file"): a block of strips in one TOML file.
//!
//! Paths in the file are relative to the file itself, so a project folder can move as a whole;
//! [`Project::load`] resolves them. Unknown keys are errors, so a typo is not silently ignored.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::crs::Crs;
use crate::{Error, Result};

/// A block of strips, with paths resolved against the project file's folder.
#[derive(Debug, Clone)]
pub struct Project {
    pub path: PathBuf,
    pub sensor: PathBuf,
    pub crs: Crs,
    pub strips: Vec<Strip>,
    pub adjust: Adjust,
    /// Where georeferenced strips and results go.
    pub output_dir: PathBuf,
}

/// One flight line.
#[derive(Debug, Clone)]
pub struct Strip {
    pub name: String,
    pub trajectory: PathBuf,
    pub accuracy: Option<PathBuf>,
    /// Where its observations come from.
    pub source: StripSource,
}

/// A strip's observations: raw records, or a delivered LAS/LAZ strip whose observations are
/// recovered by the inverse model (MODEL.md §8, [`crate::delivered::source`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StripSource {
    /// `observations = "L01.obs"`: CSV or binary raw records.
    Observations(PathBuf),
    /// `points = "L01.laz"`, with `gps_week` when the strip's and the trajectory's time bases
    /// need it (one side in week seconds and the week not inferable by overlap).
    Delivered {
        points: PathBuf,
        gps_week: Option<u32>,
    },
}

impl Strip {
    /// The raw observation file, when the strip has one.
    pub fn observations(&self) -> Option<&Path> {
        match &self.source {
            StripSource::Observations(p) => Some(p),
            StripSource::Delivered { .. } => None,
        }
    }

    /// The delivered LAS/LAZ, when the strip is one.
    pub fn delivered(&self) -> Option<&Path> {
        match &self.source {
            StripSource::Delivered { points, .. } => Some(points),
            StripSource::Observations(_) => None,
        }
    }

    /// The file the strip's observations are read from (raw records or delivered points).
    pub fn input(&self) -> &Path {
        match &self.source {
            StripSource::Observations(p) => p,
            StripSource::Delivered { points, .. } => points,
        }
    }
}

/// The `[adjust]` table.
#[derive(Debug, Clone, Default)]
pub struct Adjust {
    pub estimate: Vec<String>,
    pub fixed_strip: Option<String>,
    pub control_planes: Option<PathBuf>,
    /// The control planes' outlines (`control_outlines`, README "Formats"); needs
    /// `control_planes`.
    pub control_outlines: Option<PathBuf>,
    pub control_points: Option<PathBuf>,
    pub prior_sigma: BTreeMap<String, f64>,
    /// Correlation time of the trajectory's errors (s), 0 when absent (README "Conventions").
    pub trajectory_correlation_s: f64,
    /// How strip corrections vary in time (`strip_corrections`; constant when absent).
    pub strip_corrections: crate::adjust::timeline::CorrectionModel,
    /// The gauss-markov knot spacing (s); None: the default from τ and the tie planes.
    pub knot_spacing_s: Option<f64>,
    /// Strips flown back to back share one trajectory error process
    /// (`strips_share_trajectory_error`; false when absent).
    pub strips_share_trajectory_error: bool,
    /// What the covariance counts of the trajectory error (`covariance_trajectory_error`;
    /// None: [`crate::adjust::timeline::ErrorCounted::default_for`] the correction model).
    pub covariance_trajectory_error: Option<crate::adjust::timeline::ErrorCounted>,
    /// Plane points per partition of the adjustment (`partition_points`; None: 65 536).
    pub partition_points: Option<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProject {
    sensor: String,
    crs: String,
    #[serde(default)]
    strip: Vec<RawStrip>,
    #[serde(default)]
    adjust: Option<RawAdjust>,
    #[serde(default)]
    output: Option<RawOutput>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStrip {
    name: String,
    trajectory: String,
    accuracy: Option<String>,
    observations: Option<String>,
    points: Option<String>,
    gps_week: Option<u32>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAdjust {
    #[serde(default)]
    estimate: Vec<String>,
    fixed_strip: Option<String>,
    control_planes: Option<String>,
    control_outlines: Option<String>,
    control_points: Option<String>,
    #[serde(default)]
    prior_sigma: BTreeMap<String, f64>,
    trajectory_correlation_s: Option<f64>,
    strip_corrections: Option<String>,
    knot_spacing_s: Option<f64>,
    #[serde(default)]
    strips_share_trajectory_error: bool,
    covariance_trajectory_error: Option<String>,
    partition_points: Option<u64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOutput {
    dir: String,
}

/// The parameter names the adjustment knows (FORMATS.md).
/// `, did you mean "…"?` when a valid parameter name is near `name`, else nothing.
pub fn did_you_mean(name: &str) -> String {
    crate::limits::nearest(name, PARAMETERS)
        .map(|n| format!(" (did you mean \"{n}\"?)"))
        .unwrap_or_default()
}

pub const PARAMETERS: [&str; 15] = [
    "scan_angle_offset",
    "scan_angle_scale",
    "range_offset",
    "boresight_x",
    "boresight_y",
    "boresight_z",
    "lever_arm_x",
    "lever_arm_y",
    "lever_arm_z",
    "strip_north",
    "strip_east",
    "strip_down",
    "strip_roll",
    "strip_pitch",
    "strip_heading",
];

impl Project {
    /// Reads and checks a project file.
    pub fn load(path: &Path) -> Result<Project> {
        let text = crate::io::input::read_text(path, crate::io::input::TEXT_CAP)?;
        let raw: RawProject =
            toml::from_str(&text).map_err(|e| Error::file(path, e.to_string()))?;
        let base = path.parent().unwrap_or(Path::new("")).to_path_buf();
        let rel = |s: &str| base.join(s);
        let crs: Crs = raw
            .crs
            .parse()
            .map_err(|e: Error| Error::file(path, format!("field 'crs': {e}")))?;
        if raw.strip.is_empty() {
            return Err(Error::file(
                path,
                "no [[strip]] table: a block needs strips",
            ));
        }
        let mut strips: Vec<Strip> = Vec::with_capacity(raw.strip.len());
        for (i, s) in raw.strip.iter().enumerate() {
            if s.name.is_empty() || strips.iter().any(|t| t.name == s.name) {
                return Err(Error::file(
                    path,
                    format!(
                        "strip {} field 'name': \"{}\" is empty or used twice",
                        i + 1,
                        s.name
                    ),
                ));
            }
            let source = match (&s.observations, &s.points) {
                (Some(o), None) => {
                    if s.gps_week.is_some() {
                        return Err(Error::file(
                            path,
                            format!(
                                "strip {} field 'gps_week': only a delivered strip (points = \"….laz\") has a GPS week to match; raw observations share the trajectory's time base",
                                s.name
                            ),
                        ));
                    }
                    StripSource::Observations(rel(o))
                }
                (None, Some(p)) => StripSource::Delivered {
                    points: rel(p),
                    gps_week: s.gps_week,
                },
                (Some(_), Some(_)) => {
                    return Err(Error::file(
                        path,
                        format!(
                            "strip {} fields 'observations' and 'points': give one of them, raw observations or a delivered LAS/LAZ, not both",
                            s.name
                        ),
                    ));
                }
                (None, None) => {
                    return Err(Error::file(
                        path,
                        format!(
                            "strip {} field 'observations': missing; give the raw observations (observations = \"….obs\") or a delivered LAS/LAZ (points = \"….laz\")",
                            s.name
                        ),
                    ));
                }
            };
            strips.push(Strip {
                name: s.name.clone(),
                trajectory: rel(&s.trajectory),
                accuracy: s.accuracy.as_deref().map(rel),
                source,
            });
        }
        let adjust = match raw.adjust {
            None => Adjust::default(),
            Some(a) => {
                for name in a.estimate.iter().chain(a.prior_sigma.keys()) {
                    if !PARAMETERS.contains(&name.as_str()) {
                        return Err(Error::file(
                            path,
                            format!(
                                "[adjust]: unknown parameter \"{name}\"{}: expected one of {}",
                                did_you_mean(name),
                                PARAMETERS.join(", ")
                            ),
                        ));
                    }
                }
                if let Some(f) = &a.fixed_strip
                    && !strips.iter().any(|s| &s.name == f)
                {
                    return Err(Error::file(
                        path,
                        format!("[adjust] field 'fixed_strip': no strip named \"{f}\""),
                    ));
                }
                let tau = a.trajectory_correlation_s.unwrap_or(0.0);
                if !(tau.is_finite() && tau >= 0.0) {
                    return Err(Error::file(
                        path,
                        format!(
                            "[adjust] field 'trajectory_correlation_s': {tau} is not a correlation time: give seconds ≥ 0 (0: trajectory errors independent per point)"
                        ),
                    ));
                }
                use crate::adjust::timeline::CorrectionModel;
                let model = match &a.strip_corrections {
                    None => CorrectionModel::Constant,
                    Some(m) => {
                        CorrectionModel::parse(m).map_err(|e| Error::file(path, e.to_string()))?
                    }
                };
                crate::adjust::timeline::check_settings(model, a.knot_spacing_s, tau)
                    .map_err(|e| Error::file(path, format!("[adjust] {e}")))?;
                let counted = match &a.covariance_trajectory_error {
                    None => None,
                    Some(c) => {
                        let counted = crate::adjust::timeline::ErrorCounted::parse(c)
                            .map_err(|e| Error::file(path, format!("[adjust] {e}")))?;
                        counted
                            .check(model)
                            .map_err(|e| Error::file(path, format!("[adjust] {e}")))?;
                        Some(counted)
                    }
                };
                if a.control_outlines.is_some() && a.control_planes.is_none() {
                    return Err(Error::file(
                        path,
                        "[adjust] control_outlines needs control_planes: the outlines are of control planes",
                    ));
                }
                if a.strips_share_trajectory_error && tau == 0.0 {
                    return Err(Error::file(
                        path,
                        "[adjust] strips_share_trajectory_error needs the trajectory error's correlation time: set trajectory_correlation_s (s, > 0)",
                    ));
                }
                let partition_points = match a.partition_points {
                    None => None,
                    Some(p) if (1..=1 << 40).contains(&p) => Some(p as usize),
                    Some(p) => {
                        return Err(Error::file(
                            path,
                            format!(
                                "[adjust] field 'partition_points': {p}: expected a count of plane points ≥ 1 (65536 when absent)"
                            ),
                        ));
                    }
                };
                Adjust {
                    partition_points,
                    strips_share_trajectory_error: a.strips_share_trajectory_error,
                    covariance_trajectory_error: counted,
                    trajectory_correlation_s: tau,
                    strip_corrections: model,
                    knot_spacing_s: a.knot_spacing_s,
                    estimate: a.estimate,
                    fixed_strip: a.fixed_strip,
                    control_planes: a.control_planes.as_deref().map(rel),
                    control_outlines: a.control_outlines.as_deref().map(rel),
                    control_points: a.control_points.as_deref().map(rel),
                    prior_sigma: a.prior_sigma,
                }
            }
        };
        Ok(Project {
            path: path.to_path_buf(),
            sensor: rel(&raw.sensor),
            crs,
            strips,
            adjust,
            output_dir: rel(raw.output.as_ref().map_or("out", |o| o.dir.as_str())),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, text: &str) -> PathBuf {
        let p = dir.join("project.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn paths_are_relative_to_the_file() {
        let d = tempfile::tempdir().unwrap();
        let p = write(
            d.path(),
            "sensor = \"s.toml\"\ncrs = \"utm\"\n[[strip]]\nname = \"L01\"\ntrajectory = \"a/L01.out\"\nobservations = \"L01.obs\"\n[output]\ndir = \"res\"\n",
        );
        let pr = Project::load(&p).unwrap();
        assert_eq!(pr.sensor, d.path().join("s.toml"));
        assert_eq!(pr.strips[0].trajectory, d.path().join("a/L01.out"));
        assert_eq!(pr.strips[0].accuracy, None);
        assert_eq!(pr.output_dir, d.path().join("res"));
    }

    #[test]
    fn unknown_key_and_parameter_are_named() {
        let d = tempfile::tempdir().unwrap();
        let base = "sensor = \"s.toml\"\ncrs = \"utm\"\n[[strip]]\nname = \"L01\"\ntrajectory = \"t\"\nobservations = \"o\"\n";
        let p = write(d.path(), &format!("{base}colour = 1\n"));
        let e = Project::load(&p).unwrap_err().to_string();
        assert!(e.contains("colour") && e.contains("project.toml"), "{e}");
        let p = write(
            d.path(),
            &format!("{base}[adjust]\nestimate = [\"boresight_q\"]\n"),
        );
        let e = Project::load(&p).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("boresight_q"),
            "{e}"
        );
    }

    #[test]
    fn a_strip_is_raw_observations_or_delivered_points_never_both() {
        let d = tempfile::tempdir().unwrap();
        let head = "sensor = \"s.toml\"\ncrs = \"utm\"\n";
        let p = write(
            d.path(),
            &format!(
                "{head}[[strip]]\nname = \"L01\"\ntrajectory = \"t1\"\nobservations = \"L01.obs\"\n[[strip]]\nname = \"L02\"\ntrajectory = \"t2\"\npoints = \"del/L02.laz\"\ngps_week = 2291\n[[strip]]\nname = \"L03\"\ntrajectory = \"t3\"\npoints = \"L03.las\"\n"
            ),
        );
        let pr = Project::load(&p).unwrap();
        assert_eq!(
            pr.strips[0].source,
            StripSource::Observations(d.path().join("L01.obs"))
        );
        assert_eq!(
            pr.strips[1].source,
            StripSource::Delivered {
                points: d.path().join("del/L02.laz"),
                gps_week: Some(2291)
            }
        );
        assert_eq!(
            pr.strips[2].delivered(),
            Some(d.path().join("L03.las").as_path())
        );
        assert_eq!(pr.strips[2].observations(), None);
        assert_eq!(pr.strips[0].input(), d.path().join("L01.obs"));
        let strip = "[[strip]]\nname = \"L07\"\ntrajectory = \"t\"\n";
        for (fields, want) in [
            ("observations = \"o\"\npoints = \"p.laz\"\n", "'points'"),
            ("", "'observations'"),
            ("observations = \"o\"\ngps_week = 2291\n", "'gps_week'"),
        ] {
            let p = write(d.path(), &format!("{head}{strip}{fields}"));
            let e = Project::load(&p).unwrap_err();
            let m = e.to_string();
            assert!(
                e.is_bad_input() && m.contains("L07") && m.contains(want),
                "{fields}: {m}"
            );
        }
    }

    #[test]
    fn trajectory_correlation_defaults_to_zero_and_must_be_a_time() {
        let d = tempfile::tempdir().unwrap();
        let base = "sensor = \"s.toml\"\ncrs = \"utm\"\n[[strip]]\nname = \"L01\"\ntrajectory = \"t\"\nobservations = \"o\"\n[adjust]\n";
        let p = write(d.path(), base);
        assert_eq!(
            Project::load(&p).unwrap().adjust.trajectory_correlation_s,
            0.0
        );
        let p = write(d.path(), &format!("{base}trajectory_correlation_s = 1.5\n"));
        assert_eq!(
            Project::load(&p).unwrap().adjust.trajectory_correlation_s,
            1.5
        );
        for bad in ["-1.0", "nan", "inf"] {
            let p = write(
                d.path(),
                &format!("{base}trajectory_correlation_s = {bad}\n"),
            );
            let e = Project::load(&p).unwrap_err();
            assert!(
                e.is_bad_input() && e.to_string().contains("trajectory_correlation_s"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn strip_corrections_and_knot_spacing_are_checked() {
        use crate::adjust::timeline::CorrectionModel;
        let d = tempfile::tempdir().unwrap();
        let base = "sensor = \"s.toml\"\ncrs = \"utm\"\n[[strip]]\nname = \"L01\"\ntrajectory = \"t\"\nobservations = \"o\"\n[adjust]\n";
        let p = write(d.path(), base);
        let a = Project::load(&p).unwrap().adjust;
        assert_eq!(
            (a.strip_corrections, a.knot_spacing_s),
            (CorrectionModel::Constant, None)
        );
        let p = write(
            d.path(),
            &format!(
                "{base}strip_corrections = \"gauss-markov\"\ntrajectory_correlation_s = 20.0\nknot_spacing_s = 2.5\n"
            ),
        );
        let a = Project::load(&p).unwrap().adjust;
        assert_eq!(
            (a.strip_corrections, a.knot_spacing_s),
            (CorrectionModel::GaussMarkov, Some(2.5))
        );
        for (bad, field) in [
            ("strip_corrections = \"spline\"\n", "strip_corrections"),
            (
                "strip_corrections = \"gauss-markov\"\n",
                "trajectory_correlation_s",
            ),
            (
                "strip_corrections = \"linear\"\nknot_spacing_s = 2.0\n",
                "knot_spacing_s",
            ),
            (
                "strip_corrections = \"gauss-markov\"\ntrajectory_correlation_s = 5.0\nknot_spacing_s = 0.0\n",
                "knot_spacing_s",
            ),
            (
                "strips_share_trajectory_error = true\n",
                "strips_share_trajectory_error",
            ),
        ] {
            let p = write(d.path(), &format!("{base}{bad}"));
            let e = Project::load(&p).unwrap_err();
            assert!(
                e.is_bad_input() && e.to_string().contains(field),
                "{bad}: {e}"
            );
        }
    }
}
