//! Accuracy verification of a block (ADJUSTMENT.md §7), before and after the adjustment:
//!
//! - [`planes`]: residuals at the tie planes of `planes.json` (min, max, RMS of dx, dy, dz and
//!   ds per plane, per strip and for the block);
//! - [`control`]: ΔH = H_LP − H_CP at control points, H_LP from a local TIN of last returns;
//! - [`diffmap`]: strip-to-strip height-difference rasters of the overlaps, as PNG and
//!   float32 GeoTIFF.
//!
//! "Before" strips are `<output dir>/<strip>.laz` (or `.las`), what `rigor georef` and
//! `rigor planes` write; "after" strips are `<output dir>/adjusted/<strip>.laz|las`, written by
//! the adjustment in the same point order. [`verify`] reports the sets it finds, reads each
//! strip once per set (memory: one strip's points at a time, plus one height grid per strip),
//! and writes `verification.json`, the rasters and the histograms atomically.

pub mod control;
pub mod diffmap;
pub mod planes;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::io::atomic::write_atomic;
use crate::io::las::{for_each_point, read_info};
use crate::project::Project;
use crate::report::pictures;
use crate::report::plot::histogram;
use crate::{Error, Result};

/// Count, sum, sum of squares, min and max of a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    pub count: usize,
    pub sum: f64,
    pub sum_sq: f64,
    pub min: f64,
    pub max: f64,
}

impl Default for Stats {
    fn default() -> Self {
        Stats {
            count: 0,
            sum: 0.0,
            sum_sq: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
        }
    }
}

impl Stats {
    pub fn push(&mut self, v: f64) {
        self.count += 1;
        self.sum += v;
        self.sum_sq += v * v;
        self.min = self.min.min(v);
        self.max = self.max.max(v);
    }

    /// The statistics of `values`.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Stats {
        let mut s = Stats::default();
        for v in values {
            s.push(v);
        }
        s
    }

    /// NaN when empty.
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else {
            self.sum / self.count as f64
        }
    }

    /// √(Σv²/n), NaN when empty.
    pub fn rms(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else {
            (self.sum_sq / self.count as f64).sqrt()
        }
    }

    /// The sample standard deviation (n − 1), NaN below two values.
    pub fn std(&self) -> f64 {
        if self.count < 2 {
            return f64::NAN;
        }
        let n = self.count as f64;
        ((self.sum_sq - self.sum * self.sum / n) / (n - 1.0))
            .max(0.0)
            .sqrt()
    }

    fn finite(v: f64) -> Value {
        if v.is_finite() { json!(v) } else { Value::Null }
    }

    /// `{"count", "min", "max", "mean", "rms", "std"}` in metres (null when empty).
    pub fn to_json(&self) -> Value {
        json!({
            "count": self.count,
            "min": Self::finite(self.min), "max": Self::finite(self.max),
            "mean": Self::finite(self.mean()), "rms": Self::finite(self.rms()),
            "std": Self::finite(self.std()),
        })
    }

    /// `{"min", "max", "rms", "mean"}` (residual components).
    pub fn to_json_min_max_rms(&self) -> Value {
        json!({
            "min": Self::finite(self.min), "max": Self::finite(self.max),
            "rms": Self::finite(self.rms()), "mean": Self::finite(self.mean()),
        })
    }
}

/// `dir/<name>.laz`, else `dir/<name>.las`, if either exists.
pub fn strip_file(dir: &Path, name: &str) -> Option<PathBuf> {
    ["laz", "las"]
        .iter()
        .map(|e| dir.join(format!("{name}.{e}")))
        .find(|p| p.is_file())
}

/// One set of strips: "before" or "after" the adjustment.
#[derive(Debug, Clone)]
pub struct StripSet {
    pub label: &'static str,
    /// (strip name, file) in project order.
    pub files: Vec<(String, PathBuf)>,
}

/// The sets present in the output folder: "before" (every strip required), then "after" when
/// `adjusted/` holds every strip. A partial `adjusted/` gives a warning and is left out.
pub fn strip_sets(project: &Project, warnings: &mut Vec<String>) -> Result<Vec<StripSet>> {
    let dir = &project.output_dir;
    let mut before = Vec::new();
    for s in &project.strips {
        match strip_file(dir, &s.name) {
            Some(p) => before.push((s.name.clone(), p)),
            None => {
                return Err(Error::file(
                    &project.path,
                    format!(
                        "strip {}: no {}.laz or {}.las in {}: run `rigor planes --project {}` (it georeferences the strips) first",
                        s.name,
                        s.name,
                        s.name,
                        dir.display(),
                        project.path.display()
                    ),
                ));
            }
        }
    }
    let mut sets = vec![StripSet {
        label: "before",
        files: before,
    }];
    let adj = dir.join("adjusted");
    if adj.is_dir() {
        let after: Vec<(String, Option<PathBuf>)> = project
            .strips
            .iter()
            .map(|s| (s.name.clone(), strip_file(&adj, &s.name)))
            .collect();
        if after.iter().all(|a| a.1.is_some()) {
            sets.push(StripSet {
                label: "after",
                files: after
                    .into_iter()
                    .map(|(n, p)| (n, p.expect("all some")))
                    .collect(),
            });
        } else {
            let missing: Vec<&str> = after
                .iter()
                .filter(|a| a.1.is_none())
                .map(|a| a.0.as_str())
                .collect();
            warnings.push(format!(
                "{} lacks strip(s) {}: the \"after\" set is left out",
                adj.display(),
                missing.join(", ")
            ));
        }
    }
    Ok(sets)
}

/// What [`verify`] does; the default draws the pictures and takes the project's control points.
#[derive(Debug, Clone)]
pub struct VerifyOptions {
    /// Control points CSV (default: the project's `[adjust] control_points`).
    pub control_points: Option<PathBuf>,
    /// Grid cell of the difference rasters (default: from the point density).
    pub cell_m: Option<f64>,
    pub control: control::ControlConfig,
    /// Write the PNGs (rasters, histograms).
    pub plots: bool,
    /// A tie plane whose member lies further than this RMS off its own plane is left out of
    /// the statistics (m; default [`DEFAULT_MAX_MEMBER_RMS_M`]).
    pub max_member_rms_m: Option<f64>,
}

impl Default for VerifyOptions {
    fn default() -> Self {
        VerifyOptions {
            control_points: None,
            cell_m: None,
            control: control::ControlConfig::default(),
            plots: true,
            max_member_rms_m: None,
        }
    }
}

/// Default of `VerifyOptions::max_member_rms_m`: five times a typical 3 cm point noise.
pub const DEFAULT_MAX_MEMBER_RMS_M: f64 = 0.15;

impl VerifyOptions {
    fn max_member_rms_m(&self) -> f64 {
        self.max_member_rms_m.unwrap_or(DEFAULT_MAX_MEMBER_RMS_M)
    }
}

/// The verification of one set of strips.
#[derive(Debug, Clone)]
pub struct SetResult {
    pub label: &'static str,
    pub files: Vec<(String, PathBuf)>,
    pub planes: Option<planes::PlaneStats>,
    pub control: Option<control::ControlStats>,
    pub diffs: Vec<diffmap::PairDiff>,
}

/// Everything [`verify`] found and wrote.
#[derive(Debug, Clone)]
pub struct Verification {
    pub sets: Vec<SetResult>,
    pub cell_m: f64,
    /// The CRS's EPSG code for the GeoTIFFs (None: "utm" without a zone).
    pub epsg: Option<u32>,
    pub warnings: Vec<String>,
    /// Files written (JSON first, then the pictures).
    pub written: Vec<PathBuf>,
    /// The pictures drawn, as verification.json lists them for the report
    /// ([`crate::report::pictures::entry`]).
    pub pictures: Vec<Value>,
}

/// Verifies the block of `project`: reads `<output dir>/planes.json` (if present), the control
/// points (if any) and the strips of every set; writes `<output dir>/verification.json` and,
/// with `plots`, `diff_<A>_<B>_<set>.png` and `.tif`, `verify_residuals.png`, `verify_dh.png`.
/// `progress` receives one line per step.
pub fn verify(
    project: &Project,
    opts: &VerifyOptions,
    progress: &dyn Fn(&str),
) -> Result<Verification> {
    let prepared = prepare(project, opts)?;
    let mut passes = Vec::new();
    for (s, set) in prepared.sets.iter().enumerate() {
        passes.push(
            (0..set.files.len())
                .map(|k| strip_pass(&prepared, opts, s, k, progress))
                .collect::<Result<Vec<_>>>()?,
        );
    }
    merge(project, opts, prepared, passes, progress)
}

/// What every pass of a verification shares, from the headers and the small inputs before
/// any point is read: the same for the same output folder, so each unit of work makes its
/// own.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub sets: Vec<StripSet>,
    pub planes_path: PathBuf,
    pub planes_file: Option<planes::PlanesFile>,
    pub control_path: Option<PathBuf>,
    pub control_points: Option<Vec<control::ControlPoint>>,
    pub grid: diffmap::Grid,
    /// Per set, per strip: its window of the grid (its header's extent).
    pub windows: Vec<Vec<diffmap::Grid>>,
    pub dcfg: diffmap::DiffConfig,
    pub warnings: Vec<String>,
}

/// One strip of one set, read once: what verification keeps of it.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct StripPass {
    /// (tie plane, member, its points) for the members of this strip.
    pub members: Vec<(usize, usize, Vec<[f64; 3]>)>,
    /// ΔH of each control point in this strip, or why there is none.
    pub dh: Option<Vec<std::result::Result<f64, control::Miss>>>,
    /// The strip's smooth-surface heights on its window ([`Prepared::windows`]).
    pub heights: Vec<f32>,
}

/// The sets, the tie planes, the control points and the block grid.
pub fn prepare(project: &Project, opts: &VerifyOptions) -> Result<Prepared> {
    if let Err(e) = project
        .crs
        .require_metric_projected("verification (it grids the ground)")
    {
        return Err(Error::file(&project.path, format!("field 'crs': {e}")));
    }
    let out = &project.output_dir;
    let mut warnings = Vec::new();
    let sets = strip_sets(project, &mut warnings)?;
    let planes_path = out.join("planes.json");
    let planes_file = if planes_path.is_file() {
        let p = planes::read_planes(&planes_path)?;
        if p.tie_planes.is_empty() {
            warnings.push(format!("{}: no tie planes", planes_path.display()));
        }
        Some(p)
    } else {
        warnings.push(format!(
            "no {}: tie-plane residuals left out (run `rigor planes` first)",
            planes_path.display()
        ));
        None
    };
    let control_path = opts
        .control_points
        .clone()
        .or_else(|| project.adjust.control_points.clone());
    let control_points = match &control_path {
        Some(p) => Some(control::read_control_points(p)?),
        None => None,
    };
    // One grid for every strip of every set, from the headers.
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let (mut count, mut area) = (0u64, 0.0);
    // The strip whose header spans the most, named when the grid is too large.
    let mut widest: Option<(f64, PathBuf)> = None;
    let mut extents = Vec::new();
    for set in &sets {
        for (_, f) in &set.files {
            let i = read_info(f)?;
            extents.push(([i.min[0], i.min[1]], [i.max[0], i.max[1]]));
            for k in 0..2 {
                lo[k] = lo[k].min(i.min[k]);
                hi[k] = hi[k].max(i.max[k]);
            }
            let a = (i.max[0] - i.min[0]) * (i.max[1] - i.min[1]);
            if widest.as_ref().is_none_or(|(w, _)| a > *w || a.is_nan()) {
                widest = Some((a, f.clone()));
            }
            if set.label == "before" {
                count += i.points;
                area += a;
            }
        }
    }
    let cell = match opts.cell_m {
        Some(c) => c,
        // The bounding boxes overestimate the area (strips lie askew), so the density is low.
        None => diffmap::DiffConfig::cell_for_density(count as f64 / area.max(1.0) * 1.5),
    };
    let dcfg = diffmap::DiffConfig {
        cell_m: cell,
        ..Default::default()
    };
    check_grid_memory(lo, hi, &extents, cell, widest.map(|w| w.1))?;
    let grid = diffmap::Grid::covering(lo, hi, cell);
    let mut extent = extents.iter();
    let windows = sets
        .iter()
        .map(|set| {
            set.files
                .iter()
                .zip(&mut extent)
                .map(|(_, (min, max))| grid.window(*min, *max))
                .collect()
        })
        .collect();
    Ok(Prepared {
        sets,
        planes_path,
        planes_file,
        control_path,
        control_points,
        grid,
        windows,
        dcfg,
        warnings,
    })
}

/// Reads strip `strip` of set `set` once, in chunks: only the sampled plane points, the
/// returns near control points and the grid's sums are kept.
pub fn strip_pass(
    prep: &Prepared,
    opts: &VerifyOptions,
    set: usize,
    strip: usize,
    progress: &dyn Fn(&str),
) -> Result<StripPass> {
    let (label, (name, file)) = match prep.sets.get(set).map(|s| (s.label, s.files.get(strip))) {
        Some((label, Some(f))) => (label, f),
        _ => {
            return Err(Error::Internal(format!(
                "verification has no strip {strip} in set {set}"
            )));
        }
    };
    progress(&format!("{label}: reading {}", file.display()));
    let planes_file = prep.planes_file.as_ref();
    let gathered = planes_file.map(planes::Gathered::new);
    let mut wanted = match (&gathered, planes_file) {
        (Some(g), Some(p)) => Some(g.wanted(p, name)),
        _ => None,
    };
    let mut near = prep
        .control_points
        .as_ref()
        .map(|pts| control::NearbyLastReturns::new(pts, opts.control.radius_m));
    let mut sums = diffmap::HeightSums::new(&prep.windows[set][strip]);
    let mut count = 0u64;
    for_each_point(file, |record, p, _| {
        if let Some(w) = wanted.as_mut() {
            w.add(record - 1, p);
        }
        count = record;
        // Noise is no surface: not in ΔH's TIN nor in the strips' heights.
        if p.is_noise() {
            return Ok(());
        }
        if let Some(n) = near.as_mut() {
            n.add(p);
        }
        sums.add(p);
        Ok(())
    })?;
    let mut members = Vec::new();
    if let (Some(w), Some(mut g), Some(p)) = (wanted, gathered, planes_file) {
        w.finish(&mut g, p, &prep.planes_path, name, file, count)?;
        for (t, plane) in p.tie_planes.iter().enumerate() {
            for (m, member) in plane.members.iter().enumerate() {
                if member.strip == *name {
                    members.push((t, m, std::mem::take(&mut g.points[t][m])));
                }
            }
        }
    }
    let dh = match (&prep.control_points, near) {
        (Some(pts), Some(near)) => Some(
            near.points
                .iter()
                .zip(pts)
                .map(|(nearby, cp)| {
                    control::tin_height(nearby, cp.x, cp.y, &opts.control).map(|h| h - cp.z)
                })
                .collect(),
        ),
        _ => None,
    };
    Ok(StripPass {
        members,
        dh,
        heights: sums.heights(&prep.dcfg),
    })
}

/// The statistics of every set from its strips' passes (`passes[set][strip]`), the pictures
/// and verification.json.
pub fn merge(
    project: &Project,
    opts: &VerifyOptions,
    prep: Prepared,
    passes: Vec<Vec<StripPass>>,
    progress: &dyn Fn(&str),
) -> Result<Verification> {
    let out = &project.output_dir;
    let Prepared {
        sets,
        planes_path,
        planes_file,
        control_path,
        control_points,
        grid,
        windows,
        dcfg,
        mut warnings,
    } = prep;
    if passes.len() != sets.len()
        || passes
            .iter()
            .zip(&sets)
            .any(|(p, s)| p.len() != s.files.len())
    {
        return Err(Error::Internal(
            "verification: the strips' passes do not match the sets".into(),
        ));
    }
    let mut results = Vec::new();
    let mut not_planar: Option<BTreeMap<u64, f64>> = None;
    for ((set, set_passes), windows) in sets.iter().zip(passes).zip(windows) {
        let mut gathered = planes_file.as_ref().map(planes::Gathered::new);
        let mut heights: Vec<(String, diffmap::Grid, Vec<f32>)> = Vec::new();
        let mut ctrl = control_points.as_ref().map(|pts| control::ControlStats {
            file: control_path.clone().expect("with points"),
            config: Some(opts.control),
            points: pts.clone(),
            dh: BTreeMap::new(),
        });
        for (((name, _), pass), window) in set.files.iter().zip(set_passes).zip(windows) {
            if let Some(g) = gathered.as_mut() {
                for (t, m, points) in pass.members {
                    if let Some(slot) = g.points.get_mut(t).and_then(|p| p.get_mut(m)) {
                        *slot = points;
                    }
                }
            }
            if let (Some(c), Some(dh)) = (ctrl.as_mut(), pass.dh) {
                c.dh.insert(name.clone(), dh);
            }
            if pass.heights.len() != window.cells() {
                return Err(Error::Internal(format!(
                    "verification: strip {name}'s heights do not fill its window"
                )));
            }
            heights.push((name.clone(), window, pass.heights));
        }
        let plane_stats = match (&planes_file, &gathered) {
            (Some(p), Some(g)) => {
                // Planarity is the surface's, not the adjustment's: judged on the first set.
                let bad = not_planar
                    .get_or_insert_with(|| planes::not_planar(p, g, opts.max_member_rms_m()));
                if set.label == sets[0].label {
                    for (id, rms) in bad.iter() {
                        warnings.push(format!(
                            "tie plane {id} of {}: a member lies {rms:.2} m RMS off its own plane (not planar: curved ground or a wrong patch); left out of the statistics",
                            planes_path.display()
                        ));
                    }
                }
                Some(planes::residuals(p, g, bad))
            }
            _ => None,
        };
        if let Some(c) = &ctrl {
            warnings.extend(c.warnings(set.label));
        }
        let mut diffs = Vec::new();
        for i in 0..heights.len() {
            for j in i + 1..heights.len() {
                if let Some(d) = diffmap::pair_diff(on(&heights[i]), on(&heights[j]), &grid, &dcfg)
                {
                    diffs.push(d);
                }
            }
        }
        results.push(SetResult {
            label: set.label,
            files: set.files.clone(),
            planes: plane_stats,
            control: ctrl,
            diffs,
        });
    }
    let mut v = Verification {
        sets: results,
        cell_m: dcfg.cell_m,
        epsg: project.crs.epsg(),
        warnings,
        written: Vec::new(),
        pictures: Vec::new(),
    };
    // The pictures first, so that verification.json lists exactly those of this run.
    if opts.plots {
        progress("drawing the pictures");
        v.plot(out)?;
    }
    let json_path = out.join("verification.json");
    let text = serde_json::to_string_pretty(&v.to_json(project))
        .map_err(|e| Error::Internal(e.to_string()))?;
    write_atomic(&json_path, text.as_bytes())?;
    v.written.insert(0, json_path);
    Ok(v)
}

/// A strip's heights as [`diffmap::pair_diff`] takes them.
fn on(h: &(String, diffmap::Grid, Vec<f32>)) -> diffmap::Heights<'_> {
    diffmap::Heights {
        name: &h.0,
        window: &h.1,
        values: &h.2,
    }
}

/// Most memory the difference grids may take: one strip's sums on its window and every
/// strip's heights on its window, of both sets (README "Limits"); a block beyond it needs a
/// coarser `--cell`.
pub const MAX_GRID_BYTES: f64 = 4.0 * (1u64 << 30) as f64;

/// Refuses cells of `cell` m whose sums and height rasters on the strips' windows (the header
/// `extents` of every strip of every set, within `lo`..`hi`) would take more than
/// [`MAX_GRID_BYTES`], or a window of more than [`crate::planes::MAX_CELLS`] cells, naming the
/// strip that spans the most and a cell that fits.
fn check_grid_memory(
    lo: [f64; 2],
    hi: [f64; 2],
    extents: &[([f64; 2], [f64; 2])],
    cell: f64,
    widest: Option<PathBuf>,
) -> Result<()> {
    let cells =
        |(a, b): &([f64; 2], [f64; 2])| ((b[0] - a[0]) / cell + 2.0) * ((b[1] - a[1]) / cell + 2.0);
    let total: f64 = extents.iter().map(cells).sum();
    let largest = extents.iter().map(cells).fold(0.0f64, f64::max);
    let bytes = total * 4.0 + largest * diffmap::SUMS_BYTES_PER_CELL as f64;
    let strips = extents.len();
    let (w, h) = ((hi[0] - lo[0]) / cell + 1.0, (hi[1] - lo[1]) / cell + 1.0);
    if bytes.is_finite() && bytes <= MAX_GRID_BYTES && largest <= crate::planes::MAX_CELLS as f64 {
        return Ok(());
    }
    let fits = (cell * (bytes / MAX_GRID_BYTES).sqrt() * 2.0).ceil() / 2.0;
    let hint = if fits.is_finite() && fits <= 50.0 {
        format!("give --cell {fits} or larger")
    } else {
        "a stray point or a wrong header? (--cell goes up to 50 m)".into()
    };
    let msg = format!(
        "the strips span {:.0} m × {:.0} m ({:.3e} cells of {cell} m): their {strips} windows of {:.3e} cells in all need {:.1} GB, more than {:.0} GB; {hint}",
        hi[0] - lo[0],
        hi[1] - lo[1],
        w * h,
        total,
        bytes / 1e9,
        MAX_GRID_BYTES / 1e9
    );
    Err(Error::Usage(match widest {
        Some(f) => format!(
            "{msg} (the widest strip, by its header's bounds: {})",
            f.display()
        ),
        None => msg,
    }))
}

impl Verification {
    /// The set labelled `label`.
    pub fn set(&self, label: &str) -> Option<&SetResult> {
        self.sets.iter().find(|s| s.label == label)
    }

    fn plot(&mut self, out: &Path) -> Result<()> {
        // A histogram of one set shows that set; of both, before and after.
        fn group<'a>(series: &[(&'a str, Vec<f64>)]) -> &'a str {
            match series {
                [(label, _)] => label,
                _ => "before_after",
            }
        }
        // One colour range per pair, from its "before" raster, so before and after compare.
        let mut range: BTreeMap<(String, String), f64> = BTreeMap::new();
        for set in &self.sets {
            for d in &set.diffs {
                let r = d.symmetric_range();
                range.entry((d.a.clone(), d.b.clone())).or_insert(r);
            }
        }
        for set in &self.sets {
            for d in &set.diffs {
                let path = out.join(format!("diff_{}_{}_{}.png", d.a, d.b, set.label));
                d.plot(&path, set.label, range[&(d.a.clone(), d.b.clone())])?;
                self.pictures.push(pictures::entry(&path, set.label)?);
                self.written.push(path);
                let tif = out.join(format!("diff_{}_{}_{}.tif", d.a, d.b, set.label));
                d.write_geotiff(&tif, self.epsg)?;
                self.written.push(tif);
            }
        }
        let ds: Vec<(&str, Vec<f64>)> = self
            .sets
            .iter()
            .filter_map(|s| s.planes.as_ref().map(|p| (s.label, p.all_ds.clone())))
            .filter(|(_, v)| !v.is_empty())
            .collect();
        if !ds.is_empty() {
            let path = out.join("verify_residuals.png");
            let series: Vec<(&str, &[f64])> = ds.iter().map(|(l, v)| (*l, v.as_slice())).collect();
            let cm: Vec<Vec<f64>> = series
                .iter()
                .map(|(_, v)| v.iter().map(|x| x * 100.0).collect())
                .collect();
            let series: Vec<(&str, &[f64])> = series
                .iter()
                .zip(&cm)
                .map(|((l, _), v)| (*l, v.as_slice()))
                .collect();
            histogram(
                &path,
                "Residuals at the tie planes: offset ds along the normal",
                "ds (cm)",
                &series,
                0,
            )?;
            self.pictures.push(pictures::entry(&path, group(&ds))?);
            self.written.push(path);
        }
        let dh: Vec<(&str, Vec<f64>)> = self
            .sets
            .iter()
            .filter_map(|s| {
                s.control
                    .as_ref()
                    .map(|c| (s.label, c.all().iter().map(|x| x * 100.0).collect()))
            })
            .filter(|(_, v): &(&str, Vec<f64>)| !v.is_empty())
            .collect();
        if !dh.is_empty() {
            let path = out.join("verify_dh.png");
            let series: Vec<(&str, &[f64])> = dh.iter().map(|(l, v)| (*l, v.as_slice())).collect();
            histogram(
                &path,
                "Heights at control points: ΔH = H_laser − H_control",
                "ΔH (cm)",
                &series,
                0,
            )?;
            self.pictures.push(pictures::entry(&path, group(&dh))?);
            self.written.push(path);
        }
        Ok(())
    }

    /// verification.json (README "verification.json").
    pub fn to_json(&self, project: &Project) -> Value {
        let mut sets = serde_json::Map::new();
        let mut summary = serde_json::Map::new();
        for s in &self.sets {
            let mut v = json!({
                "strips": s.files.iter().map(|(n, f)| (n.clone(), json!(f.display().to_string()))).collect::<serde_json::Map<_, _>>(),
                "tie_planes": s.planes.as_ref().map(|p| p.to_json()),
                "control": s.control.as_ref().map(|c| c.to_json()),
                "strip_differences": s.diffs.iter().map(|d| {
                    let mut j = d.to_json();
                    j["png"] = json!(format!("diff_{}_{}_{}.png", d.a, d.b, s.label));
                    j
                }).collect::<Vec<_>>(),
            });
            let mut sm = serde_json::Map::new();
            if let Some(p) = &s.planes {
                sm.insert("rms_ds_m".into(), Stats::finite(p.block.ds.rms()));
            }
            if let Some(c) = &s.control {
                let b = c.block();
                sm.insert("mean_dh_m".into(), Stats::finite(b.mean()));
                sm.insert("rms_dh_m".into(), Stats::finite(b.rms()));
            }
            let diffs = Stats::of(s.diffs.iter().flat_map(|d| {
                d.raster
                    .values
                    .iter()
                    .filter(|v| v.is_finite())
                    .map(|v| *v as f64)
            }));
            sm.insert("rms_strip_difference_m".into(), Stats::finite(diffs.rms()));
            v["summary"] = Value::Object(sm.clone());
            summary.insert(s.label.into(), Value::Object(sm));
            sets.insert(s.label.into(), v);
        }
        json!({
            "about": "rigor verify (ADJUSTMENT.md §7): tie-plane residuals (ds along the normal, dx/dy/dz its components, m), ΔH = H_laser − H_control at control points (m), strip-to-strip height differences h_b − h_a (m); per set of strips: before (<output dir>/<strip>.laz) and after (<output dir>/adjusted/<strip>.laz) the adjustment",
            "project": project.path.display().to_string(),
            "cell_m": self.cell_m,
            "summary": summary,
            "sets": sets,
            "warnings": self.warnings,
            "pictures": self.pictures,
        })
    }

    /// The human summary: block and per-strip tables per set, then the warnings.
    pub fn summary(&self) -> String {
        let mm = |v: f64| {
            if v.is_finite() {
                format!("{:.1}", v * 1e3)
            } else {
                "–".into()
            }
        };
        let mut s = String::new();
        for set in &self.sets {
            s.push_str(&format!("\n== {} ==\n", set.label));
            if let Some(p) = &set.planes {
                s.push_str(&format!(
                    "tie planes: {} of {} planes ({} not planar, {} without points); residuals in mm (min / max / RMS)\n",
                    p.planes.len().saturating_sub(p.excluded.len()),
                    p.planes.len() + p.skipped,
                    p.excluded.len(),
                    p.skipped
                ));
                s.push_str(&format!(
                    "{:<10} {:>7}  {:>22} {:>22} {:>22} {:>22}\n",
                    "strip", "points", "dx", "dy", "dz", "ds"
                ));
                let row = |name: &str, r: &planes::Residuals| {
                    let c =
                        |st: &Stats| format!("{} / {} / {}", mm(st.min), mm(st.max), mm(st.rms()));
                    format!(
                        "{:<10} {:>7}  {:>22} {:>22} {:>22} {:>22}\n",
                        name,
                        r.ds.count,
                        c(&r.dx),
                        c(&r.dy),
                        c(&r.dz),
                        c(&r.ds)
                    )
                };
                for (name, r) in &p.strips {
                    s.push_str(&row(name, r));
                }
                s.push_str(&row("block", &p.block));
            }
            if let Some(c) = &set.control {
                s.push_str(&format!(
                    "control points ({}): ΔH = H_laser − H_control in mm\n{:<10} {:>5} {:>8} {:>8} {:>8} {:>8}\n",
                    c.file.display(),
                    "strip",
                    "used",
                    "min",
                    "max",
                    "mean",
                    "RMS"
                ));
                let row = |name: &str, st: &Stats| {
                    format!(
                        "{:<10} {:>5} {:>8} {:>8} {:>8} {:>8}\n",
                        name,
                        st.count,
                        mm(st.min),
                        mm(st.max),
                        mm(st.mean()),
                        mm(st.rms())
                    )
                };
                for name in c.dh.keys() {
                    s.push_str(&row(name, &c.strip(name)));
                }
                s.push_str(&row("block", &c.block()));
                s.push_str(&format!(
                    "{} of {} control points used\n",
                    c.points.len() - c.unused().len(),
                    c.points.len()
                ));
            }
            if !set.diffs.is_empty() {
                s.push_str(&format!(
                    "strip differences h_b − h_a ({} m cells, smooth surfaces) in mm\n{:<16} {:>7} {:>8} {:>8} {:>8}\n",
                    self.cell_m, "pair", "cells", "mean", "median", "RMS"
                ));
                for d in &set.diffs {
                    s.push_str(&format!(
                        "{:<16} {:>7} {:>8} {:>8} {:>8}\n",
                        format!("{} − {}", d.b, d.a),
                        d.stats.count,
                        mm(d.stats.mean()),
                        mm(d.median),
                        mm(d.stats.rms())
                    ));
                }
            }
        }
        for w in &self.warnings {
            s.push_str(&format!("warning: {w}\n"));
        }
        s
    }
}
